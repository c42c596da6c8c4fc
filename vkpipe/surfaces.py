"""Parametric surfaces r(u, v) over the unit square, and their tessellation.

Each surface is defined once, in its own file of ``vkpipe.shapes`` (the
``Surface`` classes are re-exported here). This module builds one from its
scene-file name and parameters (``make_surface``, which validates them) and
samples it into a mesh.

``tessellate`` samples an (M+1) × (N+1) grid (seam and pole vertices
duplicated so that (u, v) is continuous) into 2·M·N triangles whose winding
(p1 − p0) × (p2 − p0) points along the oriented normal.
"""
from __future__ import annotations

import dataclasses
import difflib
import functools
import math
import threading
from collections import OrderedDict
from collections.abc import Iterator, Mapping
from types import MappingProxyType

import numpy as np

from .errors import SceneError
from .shapes import SHAPES
from .shapes.base import PI, TWO_PI, Surface  # noqa: F401  (re-exported)
from .shapes.cone import Cone
from .shapes.cylinder import Cylinder
from .shapes.flag import Flag
from .shapes.mobius import Mobius
from .shapes.plane import Plane
from .shapes.sphere import Sphere
from .shapes.torus import Torus

__all__ = [
    "Surface", "Sphere", "Torus", "Flag", "Plane", "Cylinder", "Mobius", "Cone",
    "SURFACES", "SURFACE_PARAMS", "make_surface", "Mesh", "tessellate",
]

# Every surface class by its scene-file name: the shape registry itself (live).
SURFACES: Mapping[str, type[Surface]] = SHAPES


class _ParameterDefaults(Mapping):
    """Parameter names and defaults per surface, read from the registry when asked
    (so a registered shape appears too)."""

    def __getitem__(self, name: str) -> Mapping[str, float]:
        return MappingProxyType({key: spec.default for key, spec in SHAPES[name].parameters.items()})

    def __iter__(self) -> Iterator[str]:
        return iter(SHAPES)

    def __len__(self) -> int:
        return len(SHAPES)


# Parameter names and defaults per surface, as the scene file spells them.
SURFACE_PARAMS: Mapping[str, Mapping[str, float]] = _ParameterDefaults()


def _hint(word: str, choices) -> str | None:
    close = difflib.get_close_matches(word, list(choices), n=1)
    return f"did you mean {close[0]!r}?" if close else None


def make_surface(name: str, params: Mapping[str, float]) -> Surface:
    """Build a surface from its scene-file name and parameters (defaults fill the rest).

    Raises ``SceneError`` (without a key path; the scene loader adds it) for an
    unknown surface or parameter, a non-number, NaN/inf, or a length ≤ 0 (the
    parameters declared ``positive``; the others may be zero or negative).
    """
    cls = SHAPES.get(name)
    if cls is None:
        raise SceneError(f"unknown surface {name!r}; expected one of {', '.join(SHAPES)}",
                         hint=_hint(name, SHAPES))
    if cls.object_keys:
        raise SceneError(f"surface {name!r} is defined by {', '.join(cls.object_keys)}, not by parameters "
                         f"alone: make it with {cls.__name__}(...)")
    schema = cls.parameters
    values: dict[str, float] = {}
    for key, value in params.items():
        spec = schema.get(key)
        if spec is None:
            raise SceneError(f"unknown parameter {key!r} for surface {name!r}; "
                             f"expected one of {', '.join(schema)}", hint=_hint(key, schema))
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise SceneError(f"{name} parameter {key!r} must be a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise SceneError(f"{name} parameter {key!r} must be finite, got {value}")
        if spec.positive and value <= 0.0:
            raise SceneError(f"{name} parameter {key!r} must be > 0, got {value:g}")
        values[key] = value
    return cls(**values)


@dataclasses.dataclass(frozen=True, eq=False)
class Mesh:
    """A tessellated surface: float32 vertex attributes and uint32 triangle indices.

    Vertex k = j·(M+1) + i sits at (u, v) = (i/M, j/N). ``eq=False`` because
    element-wise array comparison has no single truth value.
    """

    positions: np.ndarray   # (V, 3) float32
    normals: np.ndarray     # (V, 3) float32, unit
    uvs: np.ndarray         # (V, 2) float32
    indices: np.ndarray     # (3T,) uint32
    m: int
    n: int

    @property
    def vertex_count(self) -> int:
        return int(self.positions.shape[0])

    @property
    def triangle_count(self) -> int:
        return int(self.indices.shape[0] // 3)

    def interleaved(self) -> np.ndarray:
        """(V, 8) float32 rows px, py, pz, nx, ny, nz, u, v: the 32-byte vertex layout."""
        base = self.positions.base
        if (base is not None and base.shape == (self.vertex_count, 8) and self.normals.base is base
                and self.uvs.base is base):
            return base          # tessellate() already wrote the attributes interleaved
        out = np.empty((self.vertex_count, 8), dtype=np.float32)
        out[:, 0:3] = self.positions
        out[:, 3:6] = self.normals
        out[:, 6:8] = self.uvs
        return out


# Bytes each grid cache below may hold: a grid of a few million vertices is made
# once, drawn, and its arrays must not outlive its mesh (the memory is handed back).
GRID_CACHE_BYTES = 32 << 20


def _cache_bounded_by_bytes(max_bytes: int):
    """An LRU cache for functions that return read-only arrays (or tuples of them),
    bounded by the bytes it keeps rather than by entry count; a result larger than
    the bound is returned without being kept."""
    def wrap(function):
        entries: OrderedDict = OrderedDict()
        held = 0
        lock = threading.Lock()

        @functools.wraps(function)
        def cached(*args):
            nonlocal held
            with lock:
                entry = entries.get(args)
                if entry is not None:
                    entries.move_to_end(args)
                    return entry[0]
            value = function(*args)
            size = sum(a.nbytes for a in (value if isinstance(value, tuple) else (value,)))
            if size <= max_bytes:
                with lock:
                    if args not in entries:
                        entries[args] = (value, size)
                        held += size
                    while held > max_bytes:
                        held -= entries.popitem(last=False)[1][1]
            return value

        def cache_clear() -> None:
            nonlocal held
            with lock:
                entries.clear()
                held = 0

        cached.cache_clear = cache_clear
        cached.cache_bytes = lambda: held
        return cached
    return wrap


@_cache_bounded_by_bytes(GRID_CACHE_BYTES)
def grid_indices(m: int, n: int, flip: bool) -> np.ndarray:
    # Re-tessellating an animated surface reuses the same topology every frame.
    i = np.arange(m, dtype=np.uint32)
    j = np.arange(n, dtype=np.uint32)
    a = (j[:, None] * np.uint32(m + 1) + i[None, :]).ravel()
    b = a + np.uint32(1)
    d = a + np.uint32(m + 1)
    c = d + np.uint32(1)
    # (a, b, c) winds as r_u × r_v: (p_b − p_a) ≈ r_u Δu, (p_c − p_a) ≈ r_u Δu + r_v Δv.
    tris = np.stack([a, c, b, a, d, c] if flip else [a, b, c, a, c, d], axis=-1)
    out = tris.reshape(-1)
    out.flags.writeable = False
    return out


def tessellate(surface: Surface, m: int, n: int) -> Mesh:
    """Sample ``surface`` on an (m+1) × (n+1) grid into 2·m·n triangles."""
    m, n = int(m), int(n)
    if m < 1 or n < 1:
        raise ValueError(f"tessellation needs m, n >= 1, got {m} x {n}")
    if (m + 1) * (n + 1) > 2 ** 32:
        raise ValueError(f"tessellation {m} x {n} has too many vertices for uint32 indices")
    uu, vv, uvs = _grid(m, n)
    # Attributes go straight into the interleaved vertex layout (float64 -> float32
    # on assignment), so uploading needs no further copy.
    vertices = np.empty((uu.size, 8), dtype=np.float32)
    if type(surface).write_grid is Surface.write_grid:
        vertices[:, 0:3] = surface.position(uu, vv)     # the cached (u, v) of every vertex
        vertices[:, 3:6] = surface.normal(uu, vv)
    else:
        surface.write_grid(vertices, m, n)      # its own evaluation on the grid's rows and columns
    vertices[:, 6:8] = uvs
    indices = grid_indices(m, n, surface.orientation < 0)
    return Mesh(vertices[:, 0:3], vertices[:, 3:6], vertices[:, 6:8], indices, m, n)


@_cache_bounded_by_bytes(GRID_CACHE_BYTES)
def _grid(m: int, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(u, v) of every vertex (u varies fastest) and the same as float32 pairs."""
    uu, vv = np.meshgrid(np.linspace(0.0, 1.0, m + 1), np.linspace(0.0, 1.0, n + 1))
    uu, vv = uu.ravel(), vv.ravel()
    for array in (uu, vv):
        array.flags.writeable = False
    uvs = np.stack([uu, vv], axis=-1).astype(np.float32)
    uvs.flags.writeable = False
    return uu, vv, uvs
