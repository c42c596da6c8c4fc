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

A formula surface (vkpipe.shapes.formula: ``formulas``, ``values()``) has no kernel of
its own: vkpipe/formula_glsl.py generates one from its expressions, which
vkpipe/runtime_shaders.py compiles at run time (cached on disk; without a compiler
and without a cached module numpy evaluates it). Its device mode is ``"compute"``
whatever the renderer's (there is no generated vertex shader: on W3 the compute
kernel and the vertex shader draw the flag equally fast, docs/performance.md, and a
kernel is one generated module instead of one per shading model). Only a formula
its scene animates (a bound constant, or frame / t in r) gets that mode, from its first
frame on: a still formula is tessellated once by numpy, exactly as without a compiler,
so its render does not depend on a compiler being installed (and pays for no
compilation), and which path draws a frame depends on its scene alone.
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np

from . import gpu_layout
from .shapes.base import Surface

MODES = ("vertex", "compute", "host")
LOCAL_SIZE = 64                     # local_size_x of every kernel


def device_evaluable(surface: Surface) -> bool:
    """Whether the device can evaluate this surface (it names a kernel and a vertex source)."""
    return surface.device_kernel is not None


def is_formula(surface: Surface) -> bool:
    """Whether ``surface`` is given by formula expressions (a kernel can be generated for it)."""
    formulas = getattr(surface, "formulas", None)
    return isinstance(formulas, tuple) and len(formulas) == 3 and callable(getattr(surface, "values", None))


def evaluation_mode(surface: Surface, requested: str, animated: bool = False) -> str:
    """Where ``surface``'s vertices are computed when the renderer asks for ``requested``
    (one of MODES): as asked for a surface with a kernel and a vertex source of its own;
    ``"compute"`` for an ``animated`` formula (its object's parameters change from frame
    to frame) unless ``"host"`` is asked; else ``"host"``. A still formula is tessellated
    once by numpy and compiles nothing. The choice depends on the scene alone, never on
    the frames rendered before, so a frame renders the same wherever it is rendered."""
    if surface.device_kernel is not None:
        return requested
    if animated and requested != "host" and is_formula(surface):
        return "compute"
    return "host"


@lru_cache(maxsize=64)
def _formula_source(texts: tuple[str, ...], variables: tuple[str, ...]) -> str | None:
    from . import formula_glsl       # only for formulas: a plain render does not load the generator

    try:
        return formula_glsl.kernel_source(texts, variables)
    except formula_glsl.Unsupported:
        return None


def formula_kernel_source(surface: Surface) -> str | None:
    """The generated compute shader of a formula surface (vkpipe/formula_glsl.py), or None
    for a surface that is not a formula or one float32 cannot evaluate (numpy does)."""
    if not is_formula(surface):
        return None
    formulas = surface.formulas      # type: ignore[attr-defined]
    return _formula_source(tuple(f.text for f in formulas), tuple(formulas[0].variables))


def parameter_bytes(surface: Surface) -> int:
    """The size of ``surface``'s kernel parameter block (``parameters``)."""
    if surface.device_kernel is not None:
        return gpu_layout.FLAG_PARAMETER_BYTES
    return _formula_block(surface).nbytes


def _formula_block(surface: Surface) -> np.ndarray:
    from . import formula_glsl

    names = formula_glsl.value_names(surface.formulas[0].variables)     # type: ignore[attr-defined]
    block = gpu_layout.formula_parameters(formula_glsl.value_vectors(len(names)))
    values = surface.values()                                           # type: ignore[attr-defined]
    block["values"][:len(names)] = [values.get(name, 0.0) for name in names]
    block["grid"]["flipped"] = 1 if surface.orientation < 0 else 0
    return block


def parameters(surface: Surface, m: int, n: int) -> np.ndarray:
    """The kernel's parameter block for ``surface`` on an (m + 1) × (n + 1) grid, as
    float32 words: for a shape with a kernel of its own gpu_layout.FLAG_PARAMETERS' 12
    words, shape and motion (the shape's ``device_values``), grid (M, N, vertex count as
    uint32); for a formula its Formula block (gpu_layout.formula_parameter_dtype): grid
    (M, N, vertex count, flipped) and the values its kernel reads."""
    if surface.device_kernel is None:
        if not is_formula(surface):
            raise ValueError(f"no device evaluation for surface {surface.name!r}")
        block = _formula_block(surface)
        grid = block["grid"]
        grid["m"], grid["n"], grid["vertex_count"] = m, n, (m + 1) * (n + 1)
        return block.reshape(1).view(np.float32)
    block = gpu_layout.flag_parameters()
    block["shape"], block["motion"] = surface.device_values()
    grid = block["grid"]
    grid["m"], grid["n"], grid["vertex_count"] = m, n, (m + 1) * (n + 1)
    return block.reshape(1).view(np.float32)
