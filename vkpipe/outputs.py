"""Output files of a render: which files a path means, their bytes, and writing them.

    from vkpipe.outputs import parse_aovs, check_output, render_outputs, write_outputs
    aovs = parse_aovs("depth,normal")                 # ("depth", "normal")
    check_output("out.exr", aovs)                     # fails fast, before anything renders
    files = render_outputs(renderer, scene, "out.exr", aovs)   # {Path: bytes}, nothing written yet
    write_outputs(files)                              # each file atomically

The extension picks the format (docs/scene-format.md, "Output files"):

- ``.png``: 8-bit (``[image] bits = 8``, the default) is exactly the bytes of
  ``Renderer.render`` through ``imageio.encode_png``; 16-bit (``bits = 16``)
  is encoded from the float colour of ``Renderer.render_layers``, sRGB-encoded
  on the CPU when ``[image] srgb``. Each AOV goes to its own EXR file beside
  the PNG: ``out.png`` with ``--aov depth`` also writes ``out.depth.exr``
  (float32, exact values; channel names as in the EXR layers, vkpipe.exr).
- ``.exr``: linear float32 colour (premultiplied by its alpha with ``[image]
  alpha``) and every AOV as layers of one file (vkpipe.exr names the channels).

Encoding and writing are apart so that a Dask worker encodes and the client
writes (no shared output folder); nothing here imports OpenEXR until an EXR
is encoded.
"""
from __future__ import annotations

import difflib
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .aovs import AOV_NAMES
from .errors import SceneError
from .imageio import check_output_path, encode_png, write_atomically

if TYPE_CHECKING:
    from .scene_types import Scene

OUTPUT_SUFFIXES = (".png", ".exr")
EXR_INSTALL_HINT = "pip install 'vkpipe[exr]'"


def parse_aovs(text: str | Sequence[str] | None) -> tuple[str, ...]:
    """``"depth,normal"`` (the ``--aov`` option) or a sequence of names -> the names, in the
    order given; an unknown, empty or repeated name is a SceneError with a did-you-mean."""
    if text is None:
        return ()
    names = [part.strip() for part in text.split(",")] if isinstance(text, str) else list(text)
    if isinstance(text, str) and not text.strip():
        raise SceneError(f"--aov needs one or more of {', '.join(AOV_NAMES)}, got {text!r}")
    seen: list[str] = []
    for name in names:
        if not isinstance(name, str) or name not in AOV_NAMES:
            close = difflib.get_close_matches(name, AOV_NAMES, n=1) if isinstance(name, str) else []
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise SceneError(f"--aov: unknown AOV {name!r}; the AOVs are {', '.join(AOV_NAMES)}{hint}")
        if name in seen:
            raise SceneError(f"--aov: {name!r} is named twice")
        seen.append(name)
    return tuple(seen)


def aov_path(path: str | os.PathLike, aov: str) -> Path:
    """The file an AOV of a PNG output goes to: ``out.png`` -> ``out.depth.exr``."""
    out = Path(path)
    return out.with_name(f"{out.stem}.{aov}.exr")


def output_files(path: str | os.PathLike, aovs: Sequence[str] = ()) -> list[Path]:
    """Every file a render to ``path`` with ``aovs`` writes, the image first."""
    out = Path(path)
    aovs = parse_aovs(aovs)
    if out.suffix.lower() == ".png":
        return [out] + [aov_path(out, name) for name in aovs]
    return [out]


def check_output(path: str | os.PathLike, aovs: Sequence[str] = ()) -> None:
    """Fail fast (SceneError, before anything renders) on an output that cannot be written:
    not .png or .exr, a missing or read-only folder, a folder in a file's place, an unknown
    AOV, or an EXR to write (the .exr itself or a PNG's AOV files) without OpenEXR."""
    out = check_output_path(path, OUTPUT_SUFFIXES)
    for extra in output_files(out, aovs)[1:]:
        if extra.is_dir():
            raise SceneError(f"output {str(extra)!r} (the {extra.stem.rsplit('.', 1)[-1]} AOV) is a folder")
    if out.suffix.lower() == ".exr" or aovs:
        from .exr import require_openexr

        # Name the file that needs OpenEXR: a PNG's first AOV file, not the PNG.
        require_openexr(str(out if out.suffix.lower() == ".exr" else aov_path(out, parse_aovs(aovs)[0])))


def render_outputs(renderer: Any, scene: "Scene | str | os.PathLike", path: str | os.PathLike,
                   aovs: Sequence[str] = (), *, stats: dict | None = None) -> dict[Path, bytes]:
    """Render ``scene`` with ``renderer`` (a vkpipe.Renderer) and encode every file a render
    to ``path`` writes (:func:`output_files`): {path: bytes}, nothing written. ``stats`` is
    passed to the render (the colour's, for --stats)."""
    if not hasattr(scene, "image"):
        from .scene import load_scene

        scene = load_scene(scene)
    out, aovs = Path(path), parse_aovs(aovs)
    suffix = out.suffix.lower()
    if suffix == ".png" and _bits(scene) == 8:
        # Exactly the bytes of `vkpipe render` before AOVs and 16 bits existed.
        files = {out: encode_png(renderer.render(scene, stats=stats))}
        if aovs:
            layers = renderer.render_layers(scene, aovs)
            files.update(encode_aov_files(out, layers, aovs))
        return files
    if suffix not in OUTPUT_SUFFIXES:
        raise SceneError(f"output {str(out)!r} must end in {' or '.join(OUTPUT_SUFFIXES)}")
    layers = renderer.render_layers(scene, aovs, stats=stats)
    return encode_layers(scene, out, layers, aovs)


def reference_outputs(scene: "Scene | str | os.PathLike", path: str | os.PathLike, aovs: Sequence[str] = (),
                      supersample: int = 1) -> dict[Path, bytes]:
    """As :func:`render_outputs`, from the exact ray-cast reference (vkpipe.reference):
    ``supersample`` x ``supersample`` rays per pixel for the colour, one ray through each
    pixel centre for the AOVs. An 8-bit PNG holds the pixels of write_reference_png."""
    from .reference.layers import reference_aovs, reference_colour
    from .reference.render import render_reference, to_uint8

    if not hasattr(scene, "image"):
        from .scene import load_scene

        scene = load_scene(scene)
    out, aovs = Path(path), parse_aovs(aovs)
    suffix = out.suffix.lower()
    if suffix not in OUTPUT_SUFFIXES:
        raise SceneError(f"output {str(out)!r} must end in {' or '.join(OUTPUT_SUFFIXES)}")
    if suffix == ".png" and _bits(scene) == 8:
        files = {out: encode_png(to_uint8(render_reference(scene, supersample)))}
        if aovs:
            files.update(encode_aov_files(out, reference_aovs(scene, aovs), aovs))
        return files
    layers = {"color": reference_colour(scene, supersample), **reference_aovs(scene, aovs)}
    return encode_layers(scene, out, layers, aovs)


def encode_layers(scene: "Scene", path: str | os.PathLike, layers: Mapping[str, np.ndarray],
                  aovs: Sequence[str] = ()) -> dict[Path, bytes]:
    """The files of a render to ``path`` from its float ``layers`` (render_layers' dict:
    "color" linear float (H, W, 3|4) and the AOVs): a 16-bit or 8-bit PNG (8-bit: the
    colour rounded as an R8G8B8A8 target stores it) with one EXR per AOV, or one EXR."""
    out, aovs = Path(path), parse_aovs(aovs)
    suffix = out.suffix.lower()
    if suffix == ".exr":
        from .exr import encode_exr, premultiplied

        if np.asarray(layers["color"]).shape[-1] == 4:
            # EXR colour is premultiplied by its alpha; the PNGs keep the straight RGBA.
            layers = {**layers, "color": premultiplied(layers["color"], scene.image.background)}
        return {out: encode_exr(layers, aovs)}
    if suffix != ".png":
        raise SceneError(f"output {str(out)!r} must end in {' or '.join(OUTPUT_SUFFIXES)}")
    colour = np.asarray(layers["color"])
    bits = _bits(scene)
    encoded = quantize(colour, bits, bool(scene.image.srgb))
    files = {out: encode_png(encoded)}
    files.update(encode_aov_files(out, layers, aovs))
    return files


def encode_aov_files(path: str | os.PathLike, layers: Mapping[str, np.ndarray],
                     aovs: Sequence[str]) -> dict[Path, bytes]:
    """One EXR per AOV beside a PNG output (:func:`aov_path`)."""
    if not aovs:
        return {}
    from .exr import encode_exr

    return {aov_path(path, name): encode_exr(layers, (name,), colour=False) for name in aovs}


def quantize(colour: np.ndarray, bits: int, srgb: bool) -> np.ndarray:
    """Linear float colour (H, W, 3|4) -> uint8 or uint16 samples: clamped to [0, 1], the
    colour channels sRGB-encoded (IEC 61966-2-1, in float64) when ``srgb``, alpha never,
    then rounded to the nearest of 2^bits - 1 levels (as a UNORM target rounds)."""
    if bits not in (8, 16):
        raise ValueError(f"bits must be 8 or 16, got {bits}")
    values = np.clip(np.asarray(colour, np.float64), 0.0, 1.0)
    if srgb:
        rgb = values[..., :3]
        values[..., :3] = np.where(rgb <= 0.0031308, 12.92 * rgb, 1.055 * np.power(rgb, 1.0 / 2.4) - 0.055)
    values = np.nan_to_num(values, nan=0.0)
    top = (1 << bits) - 1
    return np.floor(values * top + 0.5).astype(np.uint8 if bits == 8 else np.uint16)


def write_outputs(files: Mapping[str | os.PathLike, bytes]) -> list[Path]:
    """Write each file atomically (a temporary beside it, then a rename): a failure leaves
    no half-written file (one already written stays whole). Returns the paths, in order."""
    written = []
    for path, data in files.items():
        written.append(write_atomically(Path(path), lambda handle, data=data: handle.write(data)))
    return written


def _bits(scene: "Scene") -> int:
    return int(getattr(scene.image, "bits", 8))
