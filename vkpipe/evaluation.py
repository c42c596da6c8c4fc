"""Surfaces evaluated on the device: a compute kernel per surface writes the
interleaved vertex buffer (px py pz nx ny nz u v) that surfaces.tessellate
would have written, from the surface's parameters alone.

Measured on W3 (the animated 200 x 100 flag, docs/performance.md): numpy
evaluation plus the write into the mapped vertex buffer takes ~2.5 ms of a
frame, the kernel ~0.1 ms of device time and no Python work, so the renderer
evaluates every surface that has a kernel on the device (``Renderer(
gpu_tessellation=False)`` keeps numpy, for comparison). Positions agree with
numpy's float64 evaluation to float32 rounding (tests/test_evaluation.py).
"""
from __future__ import annotations

import numpy as np

from .surfaces import Surface

KERNELS = {"flag": "flag.comp"}     # surface name -> compute shader (shaders_glsl/)
LOCAL_SIZE = 256                    # local_size_x of every kernel
PARAMETER_BYTES = 48                # the kernels' std140 parameter block


def kernel_for(surface: Surface) -> str | None:
    return KERNELS.get(surface.name)


def parameters(surface: Surface, m: int, n: int) -> np.ndarray:
    """The kernel's parameter block for ``surface`` on an (m + 1) × (n + 1) grid."""
    block = np.zeros(PARAMETER_BYTES // 4, np.float32)
    if surface.name == "flag":
        block[0:4] = surface.W, surface.H, surface.D, surface.K     # shape
        block[4] = surface.phase                                    # motion.x
    else:
        raise ValueError(f"no device kernel for surface {surface.name!r}")
    block[8:11].view(np.uint32)[:] = m, n, (m + 1) * (n + 1)       # grid
    return block
