"""A triangle mesh as a shape: ``surface = "mesh"`` with ``file`` and ``normals``.

    MeshShape(positions, indices, normals=None, uvs=None)     # numpy in
    MeshShape.from_file("models/knot.ply", normals="file")     # OBJ, PLY, STL, glTF/GLB

A mesh brings its own triangles (``gridded = False``): there is no r(u, v), so
the parametric methods raise TypeError, and tessellation does not apply. What
the renderer and the reference read are the arrays below, all read-only:

- ``positions`` (V, 3) float32, ``normals`` (V, 3) float32 of unit length,
  ``uvs`` (V, 2) float32 (zeros where none were given; ``has_uvs`` says),
  ``indices`` (3T,) uint32, three per triangle.
- A triangle's front is where it is counter-clockwise, its face normal
  (p1 − p0) × (p2 − p0).
- ``closed``: watertight (every edge shared by exactly two triangles, vertices
  matched by point: vkpipe.shapes.mesh_topology.weld) and consistently wound
  with a positive enclosed volume, i.e. the fronts face outward. The scene's
  cull default is "back" for a closed mesh, else "none".

Normals (``normals=``): an array (V, 3) is normalized (a zero one is replaced
by the computed smooth normal there); None or "smooth" computes them
area-weighted: at each vertex, the sum of (p1 − p0) × (p2 − p0) (twice the
area times the unit face normal) over the triangles that share the vertex,
normalized. Vertices kept apart (a UV seam, a hard edge) keep their own
normals; but a triangle soup, where no two triangles share a vertex (as STL
files are), is summed by point instead, else "smooth" would be
flat. "flat" gives each triangle its own three vertices with its face normal
(the mesh then has 3T vertices, none shared). A vertex no triangle of non-zero
area touches gets +z.

Two meshes are equal when their content digest is (``digest``: sha256 of the
arrays, or of the file's bytes and the normals rule for a file).
"""
from __future__ import annotations

import hashlib
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ..errors import SceneError
from ..gpu_layout import INDEX_BYTES, VERTEX_BYTES
from ..limits import MAX_MAGNITUDE
from . import mesh_files
from .base import Surface
from .mesh_topology import is_closed, once, smooth_normals, triangles, unit_or_z, weld

__all__ = ["MeshShape", "NORMALS"]

NORMALS = mesh_files.NORMALS        # the values of the ``normals`` key: "file", "smooth", "flat"
_NO_RUV = "a mesh has no r(u, v): it brings its own triangles"


def _error(key: str, message: str) -> SceneError:
    return SceneError(message, key_path=key)


def _shown(row: np.ndarray) -> str:
    return "[" + ", ".join(f"{float(x):g}" for x in row) + "]"


def _readonly(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


def _real_array(key: str, value: ArrayLike, width: int, what: str, count: int | None) -> np.ndarray:
    """``value`` as a C-contiguous (count, width) float32 copy whose entries are finite
    and at most MAX_MAGNITUDE; SceneError at ``key`` otherwise."""
    try:
        raw = np.asarray(value)
    except (TypeError, ValueError) as e:
        raise _error(key, f"must be an array of numbers: {e}") from None
    if raw.dtype.kind not in "iuf":
        raise _error(key, f"must be an array of numbers, got dtype {raw.dtype}")
    rows = "V" if count is None else str(count)
    if raw.ndim != 2 or raw.shape[1] != width or (count is not None and raw.shape[0] != count):
        raise _error(key, f"must be an array of shape ({rows}, {width}), got shape {raw.shape}")
    with np.errstate(over="ignore", invalid="ignore"):      # past float32: inf, caught below
        array = np.array(raw, dtype=np.float32, order="C")
    # One pass for both: NaN fails every comparison, so "not within" catches it too.
    bad = ~(np.abs(array) <= MAX_MAGNITUDE).all(axis=1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        name = what.split()[-1]
        if np.isfinite(raw[i].astype(np.float64)).all():
            raise _error(key, f"has {what} over {MAX_MAGNITUDE:g} in magnitude: {name} {i} = {_shown(raw[i])}")
        raise _error(key, f"has {what} that is NaN or infinite: {name} {i} = {_shown(raw[i])}")
    return array


def _index_array(value: ArrayLike, vertex_count: int) -> np.ndarray:
    try:
        raw = np.asarray(value)
    except (TypeError, ValueError) as e:
        raise _error("indices", f"must be an array of integers: {e}") from None
    if raw.size == 0:
        raise _error("indices", "is empty: the mesh has no triangles")
    if raw.dtype.kind not in "iu":
        raise _error("indices", f"must be an array of integers, got dtype {raw.dtype}")
    if raw.ndim == 2 and raw.shape[1] != 3 or raw.ndim > 2:
        raise _error("indices", f"must have shape (T, 3) or (3T,), got shape {raw.shape}")
    flat = raw.reshape(-1)
    if flat.size % 3:
        raise _error("indices", f"must hold three indices per triangle, got {flat.size} "
                     f"(not a multiple of 3)")
    low, high = flat.min(), flat.max()
    if low < 0 or high >= vertex_count:
        i = int(np.flatnonzero((flat < 0) | (flat >= vertex_count))[0])
        raise _error("indices", f"has an index out of range: index {i} is {int(flat[i])}, "
                     f"with {vertex_count} vertices")
    return np.array(flat, dtype=np.uint32)


class MeshShape(Surface):
    """A triangle mesh (see the module's text); bad input raises SceneError with the
    argument's name as key path ("positions", "indices", "normals", "uvs").

    ``positions`` (V, 3); ``indices`` (T, 3) or (3T,) integers; ``normals`` (V, 3), None
    or "smooth", or "flat"; ``uvs`` (V, 2), v = 0 at the image's top row. ``digest`` is
    for a loader that has a content key already (a file's bytes): by default it is the
    sha256 of the arrays."""

    name = "mesh"
    parameters = {}
    object_keys = ("file", "normals")
    gridded = False
    closed = False          # the class's value; each mesh says its own
    orientation = 1
    min_grid = (1, 1)
    order = 90

    positions: np.ndarray
    normals: np.ndarray
    uvs: np.ndarray
    indices: np.ndarray
    has_uvs: bool
    digest: str
    _sphere = None          # (centre, radius), computed when first asked

    def __init__(self, positions: ArrayLike, indices: ArrayLike, normals: ArrayLike | str | None = None,
                 uvs: ArrayLike | None = None, *, digest: str | None = None) -> None:
        p = _real_array("positions", positions, 3, "a vertex", None)
        if len(p) == 0:
            raise _error("positions", "is empty: the mesh has no vertices")
        v = len(p)
        idx = _index_array(indices, v)
        mode = "smooth" if normals is None else normals
        given = None
        if isinstance(mode, str):
            if mode not in ("smooth", "flat"):
                raise _error("normals", f'must be an array (V, 3), "smooth" or "flat", got {mode!r}')
        else:
            given = _real_array("normals", normals, 3, "a normal", v)
            mode = "given"
        uv = None if uvs is None else _real_array("uvs", uvs, 2, "a texture coordinate", v)
        cross, volume6 = triangles(p, idx)
        if not (np.einsum("ij,ij->i", cross, cross) > 0.0).any():
            raise _error("indices", f"has no triangle of non-zero area (all {len(cross)} are degenerate)")
        ids = once(lambda: weld(p))
        closed = is_closed(idx, p, volume6, ids)
        if mode == "flat":
            n = np.repeat(unit_or_z(cross.copy()), 3, axis=0)
            p, uv = p[idx], (None if uv is None else uv[idx])
            idx = np.arange(len(idx), dtype=np.uint32)
        elif mode == "smooth":
            n = smooth_normals(idx, cross, v, ids)
        else:
            n64 = given.astype(np.float64)
            length = np.sqrt(np.einsum("ij,ij->i", n64, n64))
            zero = ~(length > 0.0)
            if zero.any():
                n64[zero] = smooth_normals(idx, cross, v, ids)[zero]
                length[zero] = 1.0
            n = (n64 / length[:, None]).astype(np.float32)
        self._set(p, idx, n, uv, closed, digest)

    def _set(self, positions: np.ndarray, indices: np.ndarray, normals: np.ndarray, uvs: np.ndarray | None,
             closed: bool, digest: str | None) -> None:
        setattr_ = object.__setattr__
        setattr_(self, "positions", _readonly(np.ascontiguousarray(positions, dtype=np.float32)))
        setattr_(self, "indices", _readonly(np.ascontiguousarray(indices, dtype=np.uint32)))
        setattr_(self, "normals", _readonly(np.ascontiguousarray(normals, dtype=np.float32)))
        setattr_(self, "has_uvs", uvs is not None)
        if uvs is None:
            uvs = np.zeros((len(positions), 2), dtype=np.float32)
        setattr_(self, "uvs", _readonly(np.ascontiguousarray(uvs, dtype=np.float32)))
        setattr_(self, "closed", bool(closed))
        if digest is None:
            h = hashlib.sha256(b"vkpipe mesh arrays\0")
            for a in (self.positions, self.indices, self.normals, self.uvs):
                h.update(a.data)
            h.update(b"uv" if self.has_uvs else b"no uv")
            digest = h.hexdigest()
        setattr_(self, "digest", digest)
        setattr_(self, "_sphere", None)

    @classmethod
    def _trusted(cls, state: dict[str, Any]) -> "MeshShape":
        shape = cls.__new__(cls)
        shape._set(state["positions"], state["indices"], state["normals"],
                   state["uvs"] if state["has_uvs"] else None, state["closed"], state["digest"])
        return shape

    def __reduce__(self):
        return (MeshShape._trusted, ({key: getattr(self, key) for key in
                                      ("positions", "indices", "normals", "uvs", "has_uvs", "closed", "digest")},))

    @classmethod
    def from_file(cls, path: str, normals: str = "file") -> "MeshShape":
        """The mesh of an OBJ, PLY, STL or glTF/GLB file (see vkpipe.shapes.mesh_files),
        cached by the file's content and ``normals``; SceneError with key path "file"
        (or "normals") for bad input."""
        return mesh_files.load(path, normals, cls)

    @classmethod
    def from_object(cls, reader, path: str, table: Mapping[str, object], params: dict[str, float],
                    owner: tuple[str, int]) -> tuple["MeshShape", dict[str, float]]:
        if "file" not in table:
            raise reader.error(f"{path}.file", "is required for surface = \"mesh\"",
                               hint='file = "models/name.ply" (OBJ, PLY, STL, glTF or GLB)')
        normals = mesh_files.normals_rule(table.get("normals", "file"))
        if isinstance(normals, SceneError):
            raise reader.error(f"{path}.normals", normals.message, hint=normals.hint)
        # Objects of one scene naming the same file share one read (10,000 of them would
        # otherwise read and hash it 10,000 times).
        made = reader.shapes.setdefault(cls, {})
        key = (reader.base_dir, table["file"], normals) if isinstance(table["file"], str) else None
        shape = made.get(key) if key is not None else None
        if shape is None:
            try:
                shape = mesh_files.load(table["file"], normals, cls, base_dir=reader.base_dir)
            except SceneError as error:
                raise reader.error(f"{path}.{error.key_path or 'file'}", error.message, hint=error.hint) from None
            if key is not None:
                made[key] = shape
        return shape, params

    def with_params(self, params: Mapping[str, float]) -> "MeshShape":
        return self

    @classmethod
    def from_params(cls, params: Mapping[str, float]) -> "MeshShape":
        raise TypeError("a mesh is made from arrays (MeshShape(positions, indices)) or a file "
                        "(MeshShape.from_file), not from parameters")

    @property
    def triangle_count(self) -> int:
        return len(self.indices) // 3

    @property
    def vertex_count(self) -> int:
        return len(self.positions)

    @property
    def nbytes(self) -> int:
        """The device memory the mesh takes: its vertices and its indices."""
        return self.vertex_count * VERTEX_BYTES + len(self.indices) * INDEX_BYTES

    def _values(self) -> tuple:
        return (self.digest,)

    def __repr__(self) -> str:
        return (f"MeshShape(triangles={self.triangle_count}, vertices={self.vertex_count}, "
                f"closed={self.closed}, digest={self.digest[:12]!r})")

    def bounding_sphere(self) -> tuple[np.ndarray, float]:
        """The box centre and the distance to the farthest vertex (a hair more, for
        rounding): contains every vertex, so every triangle."""
        if self._sphere is None:
            # Column by column: numpy reduces a (V, 3) array along axis 0 many times slower.
            columns = [self.positions[:, k] for k in range(3)]
            centre = np.array([(float(c.min()) + float(c.max())) / 2 for c in columns])
            d = self.positions - centre
            radius = float(np.sqrt(np.einsum("ij,ij->i", d, d).max())) * (1 + 1e-6) + 1e-30
            object.__setattr__(self, "_sphere", (centre, radius))
        centre, radius = self._sphere
        return centre.copy(), radius

    def reference_hits(self, o: np.ndarray, d: np.ndarray, smin: np.ndarray, smax: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        from .mesh_reference import mesh_hits
        return mesh_hits(self, o, d, smin, smax)

    def reference_roots(self, o: np.ndarray, d: np.ndarray, smin: np.ndarray, smax: np.ndarray) -> np.ndarray:
        return self.reference_hits(o, d, smin, smax)[0]

    def reference_geometry(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        raise TypeError("a mesh's normals and (u, v) come with its hits (reference_hits), "
                        "not from a point alone")

    def _position(self, u, v):
        raise TypeError(_NO_RUV)

    def _derivatives(self, u, v):
        raise TypeError(_NO_RUV)

    def _second_derivatives(self, u, v):
        raise TypeError(_NO_RUV)
