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

Both device paths agree with numpy's float64 evaluation to float32 rounding
(tests/test_evaluation.py reads the kernel's buffer back).
"""
from __future__ import annotations

import numpy as np

from .surfaces import Surface

MODES = ("vertex", "compute", "host")
KERNELS = {"flag": "flag.comp"}     # surface name -> compute shader (shaders_glsl/)
VERTEX_FROM_FLAG = 1                # common.glsl's VERTEX_SOURCE values
VERTEX_SOURCES = {"flag": VERTEX_FROM_FLAG}     # surface name -> VERTEX_SOURCE
LOCAL_SIZE = 64                     # local_size_x of every kernel
PARAMETER_BYTES = 48                # the kernels' std140 parameter block


def device_evaluable(surface: Surface) -> bool:
    """Whether the device can evaluate this surface (the vertex shader and a kernel know it)."""
    return surface.name in KERNELS


def parameters(surface: Surface, m: int, n: int) -> np.ndarray:
    """The parameter block for ``surface`` on an (m + 1) × (n + 1) grid: shape
    (4 floats), motion (phase first), grid (M, N, vertex count as uint32)."""
    block = np.zeros(PARAMETER_BYTES // 4, np.float32)
    if surface.name == "flag":
        block[0:4] = surface.W, surface.H, surface.D, surface.K     # shape
        block[4] = surface.phase                                    # motion.x
    else:
        raise ValueError(f"no device evaluation for surface {surface.name!r}")
    block[8:11].view(np.uint32)[:] = m, n, (m + 1) * (n + 1)       # grid
    return block
