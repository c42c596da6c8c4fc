"""Surfaces evaluated on the device instead of tessellated by numpy.

An animated surface changes every frame. Three ways to get its vertices, all
selectable (``Renderer(surface_evaluation=...)``) and measured on W3, the
animated 200 x 100 flag (docs/performance.md, `make bench-steady`):

- ``"vertex"`` (default): the vertex shader evaluates r(u, v) and its normal
  from each vertex's (u, v) and the object's parameters (shaders_glsl/flag.glsl
  via vertex.glsl); the vertex buffer is a static grid, so a frame needs no
  tessellation, no upload and no re-recording — only a uniform changes.
- ``"compute"``: a compute kernel (shaders_glsl/flag.comp, the same flag.glsl)
  writes the interleaved vertex buffer before the draws; a dispatch and a
  barrier per frame.
- ``"host"``: numpy (surfaces.tessellate) writes the mapped vertex buffer.

A shape is evaluable on the device when its definition names a kernel
(``Surface.device_kernel``) and the vertex shader's source (``vertex_source``,
common.glsl's VERTEX_SOURCE) and gives the values they read (``device_values``):
today the flag. Both device paths agree with numpy's float64 evaluation to
float32 rounding (tests/test_evaluation.py reads the kernel's buffer back).
"""
from __future__ import annotations

import numpy as np

from . import gpu_layout
from .shapes.base import Surface

MODES = ("vertex", "compute", "host")
LOCAL_SIZE = 64                     # local_size_x of every kernel


def device_evaluable(surface: Surface) -> bool:
    """Whether the device can evaluate this surface (it names a kernel and a vertex source)."""
    return surface.device_kernel is not None


def parameters(surface: Surface, m: int, n: int) -> np.ndarray:
    """The kernels' parameter block (gpu_layout.FLAG_PARAMETERS) for ``surface`` on an
    (m + 1) × (n + 1) grid, as its 12 float32 words: shape and motion (the shape's
    ``device_values``), grid (M, N, vertex count as uint32)."""
    if surface.device_kernel is None:
        raise ValueError(f"no device evaluation for surface {surface.name!r}")
    block = gpu_layout.flag_parameters()
    block["shape"], block["motion"] = surface.device_values()
    grid = block["grid"]
    grid["m"], grid["n"], grid["vertex_count"] = m, n, (m + 1) * (n + 1)
    return block.reshape(1).view(np.float32)
