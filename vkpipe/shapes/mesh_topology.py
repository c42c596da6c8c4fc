"""What a triangle mesh's arrays say about it as a whole, in numpy over all its
triangles at once: face cross products and the enclosed volume, vertices that
are one point, whether the mesh is closed, area-weighted vertex normals.

Vertices are *one point* (``weld``) when their positions agree to within a cell
of 2⁻¹⁶ of the mesh's largest extent: a file's seams repeat a vertex for its
other texture coordinate or normal, and where those copies were computed apart
(cos 2π is not exactly cos 0) they differ by rounding. Two grids of such cells,
the second shifted by half a cell, are joined (a pair near a cell boundary of
one is inside a cell of the other), so no rounding difference far below the
cell splits a point.
"""
from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = ["triangles", "weld", "is_closed", "smooth_normals", "unit_or_z", "once"]

WELD_CELL = 2.0 ** -16           # of the largest extent
_JOIN_ROUNDS = 8                 # label propagation rounds between the two grids


def triangles(positions: np.ndarray, indices: np.ndarray) -> tuple[np.ndarray, float]:
    """((p1 − p0) × (p2 − p0) of every triangle, (T, 3) float64: twice its area times its
    unit normal; six times the signed volume the triangles enclose)."""
    centre = (np.array([float(positions[:, k].min()) for k in range(3)]) + positions.max(axis=0)) / 2
    x, y, z = (positions[:, k] - centre[k] for k in range(3))      # float64, centred
    f = indices.reshape(-1, 3).T
    x0, y0, z0 = x[f[0]], y[f[0]], z[f[0]]
    ax, ay, az = x[f[1]] - x0, y[f[1]] - y0, z[f[1]] - z0
    bx, by, bz = x[f[2]] - x0, y[f[2]] - y0, z[f[2]] - z0
    cross = np.stack([ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx], axis=1)
    volume6 = float(x0 @ cross[:, 0] + y0 @ cross[:, 1] + z0 @ cross[:, 2])
    return cross, volume6


def _cells(cell: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(order, starts, group of each sorted row) of integer cell coordinates (V, 3)."""
    c = cell.astype(np.int64)
    key = (c[:, 0] << 34) | (c[:, 1] << 17) | c[:, 2]      # each coordinate is at most 2^16 + 1
    order = np.argsort(key, kind="stable")
    ordered = key[order]
    first = np.ones(len(key), dtype=bool)
    first[1:] = ordered[1:] != ordered[:-1]
    return order, np.flatnonzero(first), np.cumsum(first) - 1


def weld(positions: np.ndarray) -> np.ndarray | None:
    """For each vertex, the smallest index of the vertices that are one point with it (see
    the module's text); None when every vertex is a point of its own."""
    v = len(positions)
    # Column by column: numpy reduces a (V, 3) array along axis 0 many times slower.
    low = np.array([float(positions[:, k].min()) for k in range(3)])
    extent = max(float(positions[:, k].max()) - low[k] for k in range(3))
    if extent == 0.0:
        return np.zeros(v, dtype=np.int64)
    scaled = (positions - low) / (extent * WELD_CELL)
    grids = [_cells(np.rint(scaled)), _cells(np.floor(scaled))]      # boundaries at k + ½, at k
    if all(len(starts) == v for _, starts, _ in grids):
        return None                      # no cell of either grid holds two vertices
    label = np.arange(v, dtype=np.int64)
    for _ in range(_JOIN_ROUNDS):
        before = label
        for order, starts, group in grids:
            smallest = np.minimum.reduceat(label[order], starts)
            joined = np.empty_like(label)
            joined[order] = smallest[group]
            label = joined
        if np.array_equal(label, before):
            break
    return None if np.array_equal(label, np.arange(v)) else label


def _pairing(a: np.ndarray, b: np.ndarray, vertex_count: int) -> tuple[bool, np.ndarray | None]:
    """For the edges a[k] -> b[k]: (every edge is there exactly twice, running opposite
    ways; if not, the vertices of the edges there once, or None where another fault is:
    an edge three times, or twice the same way, which no welding undoes)."""
    a, b = a.astype(np.uint64), b.astype(np.uint64)
    # Each edge once by its ends (low, high), times two, plus 1 where it runs low -> high:
    # sorted, a closed and consistent mesh gives the pairs 2k, 2k + 1 and nothing else.
    key = (np.minimum(a, b) * np.uint64(vertex_count) + np.maximum(a, b)) * np.uint64(2) + (a < b)
    key.sort()
    even, odd = key[0::2], key[1::2]
    if (len(key) > 0 and len(key) % 2 == 0 and not (even & np.uint64(1)).any()
            and bool(np.array_equal(odd, even + np.uint64(1)))):
        return True, None
    edge = key >> np.uint64(1)
    first = np.ones(len(key), dtype=bool)
    first[1:] = edge[1:] != edge[:-1]
    starts = np.flatnonzero(first)
    runs = np.diff(np.append(starts, len(key)))
    twice = starts[runs == 2]
    if (runs > 2).any() or (key[twice] == key[twice + 1]).any():
        return False, None
    once_ = edge[starts[runs == 1]]
    n = np.uint64(vertex_count)
    # Their vertices, sorted and each once: marked in a table (np.unique hashes or sorts
    # millions of ends where a triangle soup has every edge once).
    loose = np.zeros(vertex_count, dtype=bool)
    loose[(once_ // n).astype(np.intp)] = True
    loose[(once_ % n).astype(np.intp)] = True
    return False, np.flatnonzero(loose).astype(np.int64)


def is_closed(indices: np.ndarray, positions: np.ndarray, volume6: float,
              ids: Callable[[], np.ndarray | None]) -> bool:
    """Watertight and consistently wound, by point, fronts outward.

    Only the vertices of edges that one triangle has (*loose* ones) are welded (by
    ``ids()``, from ``weld``, where that is all of them); an edge between two other
    vertices is the same before and after, so only the edges touching a loose vertex
    are paired again. A triangle with two corners at one point (a pole's fan,
    collapsed by welding) is an edge, not a face: it is left out."""
    if volume6 <= 0.0:
        return False
    v = len(positions)
    f = indices.reshape(-1, 3)
    a, b = f.reshape(-1), f[:, [1, 2, 0]].reshape(-1)
    closed, loose = _pairing(a, b, v)
    if closed or loose is None:
        return closed
    if len(loose) == v:
        welded = ids()
    else:
        label = weld(positions[loose])
        welded = None
        if label is not None:
            welded = np.arange(v, dtype=np.int64)
            welded[loose] = loose[label]
    if welded is None:
        return False
    w = welded[f]
    face = (w[:, 0] != w[:, 1]) & (w[:, 1] != w[:, 2]) & (w[:, 2] != w[:, 0])
    is_loose = np.zeros(v, dtype=bool)
    is_loose[loose] = True
    again = np.repeat(face, 3) & (is_loose[a] | is_loose[b])
    return bool(again.any()) and _pairing(welded[a[again]], welded[b[again]], v)[0]


def smooth_normals(indices: np.ndarray, cross: np.ndarray, vertex_count: int,
                   ids: Callable[[], np.ndarray | None]) -> np.ndarray:
    """Area-weighted vertex normals over the triangles sharing each vertex, or, in a
    triangle soup, each vertex's point (``ids()``); +z where no triangle of non-zero
    area is. float32, unit length."""
    soup = np.bincount(indices, minlength=vertex_count).max() <= 1
    welded = ids() if soup else None
    weld_them = welded is not None
    at = (welded[indices] if weld_them else indices).reshape(-1, 3)
    n = np.empty((vertex_count, 3))
    for k in range(3):
        w = cross[:, k]
        n[:, k] = (np.bincount(at[:, 0], w, vertex_count) + np.bincount(at[:, 1], w, vertex_count)
                   + np.bincount(at[:, 2], w, vertex_count))
    return unit_or_z(n[welded] if weld_them else n)


def unit_or_z(n: np.ndarray) -> np.ndarray:
    """The rows of ``n`` (float64, changed in place) at unit length as float32; +z for a
    zero row."""
    length = np.sqrt(np.einsum("ij,ij->i", n, n))
    zero = ~(length > 0.0)
    n[zero] = (0.0, 0.0, 1.0)
    length[zero] = 1.0
    return (n / length[:, None]).astype(np.float32)


def once(make: Callable[[], Any]) -> Callable[[], Any]:
    """``make``, called at most once: its value is kept."""
    kept: list = []

    def value() -> Any:
        if not kept:
            kept.append(make())
        return kept[0]
    return value
