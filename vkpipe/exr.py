"""OpenEXR files of a render's float layers (the ``exr`` extra: OpenEXR 3.x).

One scanline part, ZIP compression (lossless), every channel 32-bit float
(FLOAT), so nothing is quantized on the way. The channel names follow the
OpenEXR conventions that Blender and Nuke read:

    colour   R G B (A)       linear, as the shaders compute it (never sRGB-encoded); with A,
                             premultiplied by it (EXR's convention, :func:`premultiplied`)
    depth    Z               view-space distance along -w, scene units; +inf where empty
    normal   N.X N.Y N.Z     world-space unit normal (the side facing the camera); 0 where empty
    id       id              object index in the scene (an integer, exact in float32), -1 where empty
    uv       uv.U uv.V       the surface parameters (u, v); 0 where empty

``Z`` is the standard depth channel (Nuke shows it as depth.Z, Blender reads it
as the Z pass); ``N`` is the normal layer of Nuke, Arnold and RenderMan.
OpenEXR is imported inside the functions: a plain ``import vkpipe`` and a PNG
render never load it.
"""
from __future__ import annotations

import io
import os
from collections.abc import Mapping, Sequence

import numpy as np

from .aovs import AOVS, unknown_aov
from .errors import SceneError

# The channels of each layer, in the order of the layer's last axis (vkpipe/aovs.py).
CHANNELS: dict[str, tuple[str, ...]] = {name: aov.exr_channels for name, aov in AOVS.items()}
COLOUR_CHANNELS = ("R", "G", "B", "A")
INSTALL_HINT = "pip install 'vkpipe[exr]'"


def _openexr(what: str):
    try:
        import OpenEXR
    except ImportError:
        raise SceneError(f"{what} needs OpenEXR, which is not installed ({INSTALL_HINT})") from None
    return OpenEXR


def require_openexr(path: str = "an EXR output") -> None:
    """SceneError (one line, naming the install command) unless OpenEXR can be imported."""
    _openexr(f"writing {path!r}" if path != "an EXR output" else "an EXR output")


def premultiplied(colour: np.ndarray, background) -> np.ndarray:
    """An RGBA render over ``background`` (its [image] colour, alpha 0) as the premultiplied
    RGBA an EXR holds: RGB - (1 - A) * background. Exact for the blending of every
    transparency mode and the MSAA resolve: each "over" (src, dst) keeps RGB = P + (1 - A) *
    background with P the premultiplied colour, from the clear (background, 0) on."""
    values = np.asarray(colour, np.float64)
    if values.ndim != 3 or values.shape[2] != 4:
        raise ValueError(f"premultiplied needs an RGBA colour (H, W, 4), got {values.shape}")
    out = values.copy()
    out[..., :3] -= (1.0 - values[..., 3:4]) * np.asarray(background, np.float64)
    return out.astype(np.float32)


def exr_channels(layers: Mapping[str, np.ndarray], aovs: Sequence[str] = (), *,
                 colour: bool = True) -> dict[str, np.ndarray]:
    """The EXR channels {name: float32 (H, W)} of ``layers`` (render_layers' dict): the
    colour's R G B (A) when ``colour``, then each AOV of ``aovs`` by :data:`CHANNELS`."""
    channels: dict[str, np.ndarray] = {}
    if colour:
        rgb = np.asarray(layers["color"], np.float32)
        if rgb.ndim != 3 or rgb.shape[2] not in (3, 4):
            raise ValueError(f"color must be (H, W, 3|4), got {rgb.shape}")
        for index in range(rgb.shape[2]):
            channels[COLOUR_CHANNELS[index]] = rgb[:, :, index]
    for aov in aovs:
        if aov not in CHANNELS:
            raise ValueError(unknown_aov(aov))
        if aov not in layers:
            raise ValueError(f"the layers hold no {aov!r} AOV")
        values = np.asarray(layers[aov]).astype(np.float32)
        if values.ndim == 2:
            values = values[:, :, None]
        names = CHANNELS[aov]
        if values.ndim != 3 or values.shape[2] != len(names):
            raise ValueError(f"{aov} must be (H, W, {len(names)}), got {np.asarray(layers[aov]).shape}")
        for index, name in enumerate(names):
            channels[name] = values[:, :, index]
    shapes = {array.shape for array in channels.values()}
    if len(shapes) != 1:
        raise ValueError(f"the layers differ in size: {sorted(shapes)}")
    return {name: np.ascontiguousarray(array) for name, array in channels.items()}


def encode_exr(layers: Mapping[str, np.ndarray], aovs: Sequence[str] = (), *, colour: bool = True) -> bytes:
    """The bytes of a one-part scanline EXR (ZIP, FLOAT channels) of :func:`exr_channels`."""
    OpenEXR = _openexr("an EXR output")
    channels = exr_channels(layers, aovs, colour=colour)
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    stream = io.BytesIO()
    # One thread: the bytes are the same either way, and a worker process already has
    # lavapipe's threads to share the cores with.
    OpenEXR.File(header, channels, num_threads=1).write(stream)
    return stream.getvalue()


def read_exr(source) -> dict[str, np.ndarray]:
    """{channel name: float32 (H, W)} of an EXR file (a path, bytes or a binary stream)."""
    OpenEXR = _openexr("reading an EXR")
    if isinstance(source, (bytes, bytearray)):
        source = io.BytesIO(bytes(source))
    elif isinstance(source, os.PathLike):
        source = os.fspath(source)
    exr_file = OpenEXR.File(source, separate_channels=True)
    return {name: np.asarray(channel.pixels) for name, channel in exr_file.channels().items()}


def read_layers(source) -> dict[str, np.ndarray]:
    """An EXR written by :func:`encode_exr` back as render_layers' dict ("color" when it has
    R G B, and each AOV whose channels it holds; id as int32)."""
    channels = read_exr(source)
    layers: dict[str, np.ndarray] = {}
    present = [name for name in COLOUR_CHANNELS if name in channels]
    if present[:3] == ["R", "G", "B"]:
        layers["color"] = np.stack([channels[name] for name in present], axis=2)
    for aov, names in CHANNELS.items():
        if all(name in channels for name in names):
            stacked = np.stack([channels[name] for name in names], axis=2)
            layers[aov] = stacked[:, :, 0] if len(names) == 1 else stacked
    for aov in AOVS.values():
        if aov.name in layers:
            layers[aov.name] = layers[aov.name].astype(aov.dtype, copy=False)
    return layers
