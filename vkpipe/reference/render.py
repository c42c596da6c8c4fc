"""render_reference: a whole contract Scene ray cast exactly (the truth for accuracy).

    from vkpipe.reference import render_reference
    image = render_reference(scene)                 # float (H, W, 3|4) in [0, 1]
    image = render_reference(scene, supersample=4)  # 4×4 rays per pixel, box filter
    write_reference_png(scene, "ref.png")           # any size, bounded memory

Every ray is traced on its own, so the image is traced in square tiles
(``TILE`` px) with the same result to the bit at every tile size: the working
memory is a tile's, whatever the image size. ``trace_scene`` still returns
whole-image float arrays (8 bytes a channel); ``reference_bands`` and
``write_reference_png`` hold one band of 8-bit rows at a time, so a 16384²
reference needs tens of MB, not tens of GB.

What is exact and what is a choice (docs/accuracy.md has the measurements):

- Geometry: exact intersections with every contract surface
  (vkpipe.reference.geometry), analytic normals and (u, v).
- Shading: ``phong`` and ``npr`` are the contract's formulas evaluated at the
  exact hit point. ``gouraud`` and ``flat`` are rasterization methods (a
  colour interpolated across a triangle, a triangle's face normal); they have
  no meaning on the continuous surface, so they are rendered as ``phong``,
  the continuous-surface truth: their error against this reference is the
  method's own deviation, which is what an accuracy comparison wants. Each
  shading model's ``reference`` (vkpipe.shading) names its truth.
- ``interpolation = "affine"`` is a rasterization failure mode too: the
  reference always uses the exact (u, v) of the hit.
- Textures: the checker is evaluated exactly at (u, v). Image textures are
  sampled bilinearly at the exact (u, v) from the full-resolution image
  (repeat addressing, texel centres at (i + ½)/w, row 0 at v = 0); the
  renderer's mipmapping (a filter footprint) is not modelled.
- Transparency: every translucent hit in front of the nearest opaque one is
  composited in exact per-ray depth order (the renderer sorts per object).
- Near/far planes clip on view depth, exactly as the rasterizer's depth range
  (no far plane with ``depth_mode = "reversed_infinite"``).
- ``[image] transparency`` (sorted, unsorted, oit, peel) and
  ``normal_transform = "model"`` choose a rasterizer method or its known
  failure; the reference is the truth they approximate, exact compositing and
  the inverse-transpose normals, whatever they say.
- ``[image] alpha``: background alpha 0, opaque hits 1, translucent layers
  blended like the renderer (a + α_dst (1 − a)). ``samples`` is ignored; use
  ``supersample``. ``srgb``: the linear result is sRGB-encoded at the end
  (after the box filter), as an sRGB target stores it.
- ``supersample = k``: k × k rays per pixel on a regular grid at offsets
  (i + ½)/k − ½, averaged with equal weights (a box filter over the pixel:
  the area average that MSAA approximates with its 4 samples). For odd k the
  middle ray is the pixel centre.
"""
from __future__ import annotations

import os
import struct
import time
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np

from ..compare import to_uint8  # noqa: F401  (re-exported: the UNORM rounding, one definition)
from ..errors import SceneError
from ..shading import MODELS
from .raycast import RayCamera, RayLight, RayMaterial, RayObject, cast_scene, screen_rect

__all__ = ["ReferenceImage", "TILE", "reference_bands", "render_reference", "scene_to_rays", "trace_scene",
           "srgb_encode", "to_uint8", "write_reference_png"]


@dataclass
class ReferenceImage:
    """The result of :func:`trace_scene`.

    image: float (H, W, 3|4) in [0, 1], box-filtered over the k×k rays (what
    ``render_reference`` returns); centre: the same from the rays through the
    pixel centres alone (odd k; for even k it is None) and centre_mask its hit
    mask; coverage: (H, W) the fraction of rays with a hit; sample_masks: (k, k, H, W) bool per ray, the
    hit mask of ray (i, j) at offset ((i + ½)/k − ½, (j + ½)/k − ½) (only with
    keep_samples); seconds: the time it took.
    """

    image: np.ndarray
    centre: np.ndarray | None
    centre_mask: np.ndarray | None
    coverage: np.ndarray
    supersample: int
    sample_masks: np.ndarray | None
    seconds: float


def srgb_encode(linear: np.ndarray) -> np.ndarray:
    """The sRGB transfer function (IEC 61966-2-1) applied to values in [0, 1]."""
    c = np.clip(linear, 0.0, 1.0)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * np.power(c, 1.0 / 2.4) - 0.055)


def _texels(path: str, cache: dict) -> np.ndarray:
    if path not in cache:
        from ..imageio import read_image

        cache[path] = read_image(path)[:, :, :3].astype(np.float64) / 255.0
    return cache[path]


def scene_to_rays(scene) -> tuple[RayCamera, list[RayLight], list[RayObject], tuple]:
    """(camera, lights, objects, background) of a vkpipe.scene.Scene for the ray caster."""
    image, cam = scene.image, scene.camera
    # depth_mode = "reversed_infinite" draws everything beyond the near plane.
    far = float("inf") if getattr(image, "depth_mode", "") == "reversed_infinite" else cam.far
    camera = RayCamera(eye=tuple(cam.eye), lookat=tuple(cam.lookat), vup=tuple(cam.vup), fov=cam.fov,
                       near=cam.near, far=far, width=image.width, height=image.height)
    lights = [RayLight(position=None if li.position is None else tuple(li.position),
                       direction=None if li.direction is None else tuple(li.direction),
                       Le=tuple(li.Le), La=tuple(li.La)) for li in scene.lights]
    cache: dict = {}
    objects = []
    for obj in scene.objects:
        mat = obj.material
        if mat.texture is None:
            texture = None
        elif mat.texture == "checker":
            texture = ("checker", int(mat.checker[0]), int(mat.checker[1]))
        else:
            texture = ("image", _texels(mat.texture, cache))
        objects.append(RayObject(
            surface=obj.surface, params=dict(obj.params),
            material=RayMaterial(kd=tuple(mat.kd), ks=tuple(mat.ks), ka=tuple(mat.ka),
                                 shininess=float(mat.shininess), texture=texture),
            cull=obj.cull, opacity=float(mat.opacity),
            shading=MODELS[mat.shading].reference,   # gouraud, flat: the phong truth
            scale=tuple(obj.scale), rotate=(tuple(obj.rotate.axis), float(obj.rotate.angle)),
            translate=tuple(obj.translate),
            # A built-in is made again from its name and parameters; a shape defined by
            # more than parameters (a formula, a mesh) is passed as it is.
            shape=obj.shape if obj.shape.object_keys else None))
    return camera, lights, objects, tuple(image.background)


TILE = 256
"""Side in pixels of the square tiles the reference is traced in: a tile's
working set (rays, every hit of every object on them, accumulators) is a few
tens of MB whatever the image size."""


@dataclass
class _Tracer:
    """A scene ready to trace tile by tile: the rays' inputs and each object's
    screen rectangle for each of the k × k sub-pixel offsets (computed once, not
    per tile)."""

    camera: RayCamera
    lights: list
    objects: list
    background: tuple
    alpha_out: bool
    srgb: bool
    k: int
    offsets: list[tuple[float, float]]
    rects: list[list]

    @staticmethod
    def of(scene, supersample: int) -> "_Tracer":
        k = int(supersample)
        if k < 1:
            raise ValueError(f"supersample must be >= 1, got {supersample}")
        camera, lights, objects, background = scene_to_rays(scene)
        steps = (np.arange(k) + 0.5) / k - 0.5
        offsets = [(float(dx), float(dy)) for dy in steps for dx in steps]    # row by row, as j, i
        rects = [[screen_rect(camera, ob, offset) for ob in objects] for offset in offsets]
        return _Tracer(camera, lights, objects, background, bool(scene.image.alpha), bool(scene.image.srgb),
                       k, offsets, rects)

    def finish(self, rgba: np.ndarray) -> np.ndarray:
        rgb = rgba[..., :3]
        if self.srgb:
            rgb = srgb_encode(rgb)
        out = np.concatenate([rgb, rgba[..., 3:]], axis=2) if self.alpha_out else rgb
        return np.clip(out, 0.0, 1.0)

    def tile(self, window: tuple[int, int, int, int], keep_samples: bool = False) -> dict:
        """image, coverage, centre, centre_mask, masks of one tile (see ReferenceImage)."""
        k = self.k
        h, w = window[1] - window[0], window[3] - window[2]
        acc = np.zeros((h, w, 4))
        coverage = np.zeros((h, w))
        centre = centre_mask = None
        masks = np.zeros((k, k, h, w), bool) if keep_samples else None
        for index, offset in enumerate(self.offsets):
            j, i = divmod(index, k)
            res = cast_scene(self.camera, self.lights, self.objects, self.background, offset=offset,
                             background_alpha=0.0 if self.alpha_out else 1.0, window=window,
                             rects=self.rects[index])
            rgba = np.concatenate([res.colour, res.alpha[..., None]], axis=2)
            acc += rgba
            coverage += res.mask
            if masks is not None:
                masks[j, i] = res.mask
            if k % 2 == 1 and i == j == k // 2:
                centre, centre_mask = rgba, res.mask
        n = k * k
        return {"image": self.finish(acc / n), "coverage": coverage / n,
                "centre": None if centre is None else self.finish(centre), "centre_mask": centre_mask,
                "masks": masks}


def _windows(width: int, rows: tuple[int, int], tile: int):
    for c0 in range(0, width, tile):
        yield rows[0], rows[1], c0, min(c0 + tile, width)


def _check_tile(tile: int) -> int:
    tile = int(tile)
    if tile < 1:
        raise ValueError(f"tile must be >= 1, got {tile}")
    return tile


def trace_scene(scene, supersample: int = 1, *, keep_samples: bool = False, tile: int = TILE) -> ReferenceImage:
    """Ray cast ``scene`` with supersample × supersample rays per pixel; see the module doc.

    Traced in ``tile`` × ``tile`` tiles, so the working memory beyond the
    returned arrays is bounded; every ray is traced on its own, so the result is
    bit-identical for every tile size. The returned float arrays are the whole
    image's (8 bytes per channel per pixel and more); for images too large for
    them, :func:`write_reference_png` streams 8-bit rows to a PNG instead."""
    start = time.perf_counter()
    tracer = _Tracer.of(scene, supersample)
    tile = _check_tile(tile)
    k, H, W = tracer.k, scene.image.height, scene.image.width
    channels = 4 if tracer.alpha_out else 3
    image = np.empty((H, W, channels))
    coverage = np.empty((H, W))
    centre = np.empty((H, W, channels)) if k % 2 == 1 else None
    centre_mask = np.empty((H, W), bool) if k % 2 == 1 else None
    masks = np.empty((k, k, H, W), bool) if keep_samples else None
    for r0 in range(0, H, tile):
        for window in _windows(W, (r0, min(r0 + tile, H)), tile):
            r0_, r1, c0, c1 = window
            part = tracer.tile(window, keep_samples)
            image[r0_:r1, c0:c1] = part["image"]
            coverage[r0_:r1, c0:c1] = part["coverage"]
            if centre is not None:
                centre[r0_:r1, c0:c1] = part["centre"]
                centre_mask[r0_:r1, c0:c1] = part["centre_mask"]
            if masks is not None:
                masks[:, :, r0_:r1, c0:c1] = part["masks"]
    return ReferenceImage(image=image, centre=centre, centre_mask=centre_mask, coverage=coverage,
                          supersample=k, sample_masks=masks, seconds=time.perf_counter() - start)


def reference_bands(scene, supersample: int = 1, *, tile: int = TILE) -> Iterator[tuple[int, np.ndarray]]:
    """(row0, uint8 rows (h, W, 3|4)) of the reference, top to bottom, ``tile``
    rows at a time: the 8-bit image of :func:`render_reference` (to_uint8),
    bit-identical, in memory bounded by the width × ``tile`` whatever the height.
    Bad arguments raise here, before the first band is asked for."""
    tracer = _Tracer.of(scene, supersample)
    tile = _check_tile(tile)
    H, W = scene.image.height, scene.image.width
    channels = 4 if tracer.alpha_out else 3

    def bands() -> Iterator[tuple[int, np.ndarray]]:
        for r0 in range(0, H, tile):
            r1 = min(r0 + tile, H)
            band = np.empty((r1 - r0, W, channels), np.uint8)
            for window in _windows(W, (r0, r1), tile):
                band[:, window[2]:window[3]] = to_uint8(tracer.tile(window)["image"])
            yield r0, band

    return bands()


def write_reference_png(scene, path: str | os.PathLike, supersample: int = 1, *, tile: int = TILE) -> Path:
    """Render the reference straight into an 8-bit PNG at ``path``, ``tile`` rows
    at a time (each filtered "Up" and deflated as it comes), so memory stays
    bounded at any image size (16384² included). Written to a temporary file and
    renamed, as vkpipe.imageio.write_png; the pixels are those of
    ``to_uint8(render_reference(scene, supersample))``."""
    from ..imageio import PNG_COMPRESS_LEVEL, check_output_path, write_atomically

    out = check_output_path(path)
    bands = reference_bands(scene, supersample, tile=tile)     # bad arguments fail before a file exists
    H, W = scene.image.height, scene.image.width
    channels = 4 if scene.image.alpha else 3

    def write(handle) -> None:
        handle.write(_PNG_SIGNATURE)
        handle.write(_png_chunk(b"IHDR", struct.pack(">IIBBBBB", W, H, 8, 6 if channels == 4 else 2, 0, 0, 0)))
        compressor = zlib.compressobj(PNG_COMPRESS_LEVEL, zlib.DEFLATED, 15, 9, zlib.Z_RLE)
        above = np.zeros(W * channels, np.uint8)    # "Up" of the first row: the row above is zeros
        pending = bytearray()
        for _, band in bands:
            rows = band.reshape(len(band), W * channels)
            filtered = np.empty((len(rows), W * channels + 1), np.uint8)
            filtered[:, 0] = 2
            np.subtract(rows[0], above, out=filtered[0, 1:])
            np.subtract(rows[1:], rows[:-1], out=filtered[1:, 1:])
            above = rows[-1].copy()
            pending += compressor.compress(filtered)
            if len(pending) >= _IDAT_BYTES:
                handle.write(_png_chunk(b"IDAT", bytes(pending)))
                pending.clear()
        pending += compressor.flush()
        handle.write(_png_chunk(b"IDAT", bytes(pending)))
        handle.write(_png_chunk(b"IEND", b""))

    return write_atomically(out, write)


_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_IDAT_BYTES = 1 << 20     # IDAT chunks of about this size: few chunks, little held back


def _png_chunk(kind: bytes, body: bytes) -> bytes:
    return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))


def render_reference(scene, supersample: int = 1) -> np.ndarray:
    """Float image (H, W, 3), or (H, W, 4) with ``[image] alpha``, in [0, 1]: the exact
    render of a vkpipe.scene.Scene, with supersample × supersample rays per pixel."""
    return trace_scene(scene, supersample).image

