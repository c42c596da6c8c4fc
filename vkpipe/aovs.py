"""The AOVs (arbitrary output variables) of a render, defined once: each one's name,
channels, dtype, value where no surface is, EXR channel names, and whether the
exact refinement (vkpipe/aov_exact.py) replaces the raster's values.

The rasterizer's AOV pass (aov_pass.py), the reference (reference/layers.py), the
EXR writer (exr.py) and the output files (outputs.py) all read these. Each AOV is of
the nearest surface at each pixel centre, whatever its opacity:

    depth    (H, W) float32     view-space distance along -w, scene units; +inf where empty
    normal   (H, W, 3) float32  world-space unit normal of the side facing the camera; 0 where empty
    id       (H, W) int32       index of the object in scene.objects; -1 where empty
    uv       (H, W, 2) float32  the (u, v) the vertex carries for textures; 0 where empty
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np


@dataclass(frozen=True)
class Aov:
    name: str
    channels: int                  # the layer's last axis; 1: an (H, W) layer
    dtype: type
    empty: float                   # every channel's value where no surface is
    exr_channels: tuple[str, ...]  # one per channel, as Blender and Nuke read them (vkpipe/exr.py)
    exact: bool                    # refined to the continuous surface by vkpipe/aov_exact.py

    @property
    def shape(self) -> tuple[int, ...]:
        """The layer's shape after (H, W)."""
        return () if self.channels == 1 else (self.channels,)

    def empty_layer(self, height: int, width: int) -> np.ndarray:
        """A layer of this AOV with no surface anywhere."""
        return np.full((height, width) + self.shape, self.empty, self.dtype)


AOVS: dict[str, Aov] = {aov.name: aov for aov in (
    Aov("depth", 1, np.float32, float("inf"), ("Z",), exact=True),
    Aov("normal", 3, np.float32, 0.0, ("N.X", "N.Y", "N.Z"), exact=True),
    Aov("id", 1, np.int32, -1, ("id",), exact=False),
    Aov("uv", 2, np.float32, 0.0, ("uv.U", "uv.V"), exact=True),
)}
AOV_NAMES: tuple[str, ...] = tuple(AOVS)
EXACT_AOVS: frozenset[str] = frozenset(name for name, aov in AOVS.items() if aov.exact)


def unknown_aov(name: object) -> str:
    """The one-line message for an AOV name that is none of AOV_NAMES."""
    return f"unknown AOV {name!r}: the AOVs are {', '.join(AOV_NAMES)}"


def check_aovs(aovs: Sequence[str] | str) -> tuple[str, ...]:
    """The asked-for AOV names, each once in the order given; ValueError for an unknown one."""
    names = (aovs,) if isinstance(aovs, str) else tuple(aovs)
    for name in names:
        if name not in AOV_NAMES:
            raise ValueError(unknown_aov(name))
    return tuple(dict.fromkeys(names))
