"""The seed tessellation of the formula reference (vkpipe.shapes.formula_reference): a
fine grid of cells over the unit square with a chord-error bound each, the quadtree of
their grown boxes that finds every cell a ray may meet, and cells cut in four with their
bounds evaluated afresh. The method and its guarantees: formula_reference's doc.
"""
from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

__all__ = ["SAFETY", "MAX_CELLS", "MAX_CELLS_AT_ONCE", "Cells", "Tessellation", "TooMany", "candidates",
           "level_cells", "split", "tessellation"]

SAFETY = 2.0            # the chord-error bound's factor over the sampled second derivatives
MAX_CELLS = 1 << 17     # the finest tessellation: at most this many cells
MAX_CELLS_AT_ONCE = 1 << 18   # (ray, cell) pairs examined at once, at most (unless one ray needs more)
_TARGET = 1e-3          # chord error aimed at, relative to the bounding radius
_MIN_SIDE, _MAX_SIDE = 16, 1024
_CACHE: "OrderedDict[tuple, Tessellation]" = OrderedDict()
_CACHE_SIZE = 8


@dataclass(frozen=True)
class Tessellation:
    nu: int
    nv: int
    corners: np.ndarray          # (nu + 1, nv + 1, 3) r at the grid points
    reach: np.ndarray            # (nu, nv) chord-error bound ε per cell, plus rounding
    second: np.ndarray           # (nu, nv, 3) bounds of |r_uu|, |r_uv|, |r_vv| per cell
    boxes: list                  # per quadtree level, coarse to fine: (lo, hi), each (a, b, 3)
    factors: list                # per level after the first: (fu, fv), the split into children
    scale: float                 # the bounding radius (and centre distance): lengths' unit
    floor: float                 # what rounding adds to every chord-error bound
    centre: np.ndarray


def _second_norms(shape, u, v) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """|r_uu|, |r_uv|, |r_vv| at (u, v); NaN where one is not finite (a rim where a
    derivative is infinite, like sqrt's at 0): the finite samples near it stand in."""
    ruu, ruv, rvv = shape.second_derivatives(u, v)
    with np.errstate(over="ignore", invalid="ignore"):
        norms = tuple(np.linalg.norm(x, axis=-1) for x in (ruu, ruv, rvv))
    return tuple(np.where(np.isfinite(x), x, np.nan) for x in norms)


def _chord_bound(hu, hv, nuu, nuv, nvv) -> np.ndarray:
    """SAFETY × the distance within which the surface over an hu × hv cell lies from its
    two triangles, given bounds of |r_uu|, |r_uv|, |r_vv| on it.

    In cell coordinates (a, b) in [0, 1]² (u = u0 + a hu, v = v0 + b hv) each triangle is
    the right isosceles one, whose smallest enclosing ball has R² = ½, and the second
    derivative along a unit direction e is at most eᵀ [[A, C], [C, B]] e ≤ λ, its largest
    eigenvalue (A = hu² |r_uu|, B = hv² |r_vv|, C = hu hv |r_uv|). Linear interpolation
    at a simplex's vertices errs by at most ½ λ R² (Waldron's bound; for a vector-valued
    r, take it along every unit vector w): λ / 4."""
    a, b, c = hu * hu * nuu, hv * hv * nvv, hu * hv * nuv
    largest = 0.5 * (a + b) + np.sqrt(0.25 * (a - b) ** 2 + c * c)
    return SAFETY * 0.25 * largest


def _largest(samples: np.ndarray, axis: int) -> np.ndarray:
    """The largest finite sample along ``axis`` (0 where there is none)."""
    filled = np.where(np.isnan(samples), -np.inf, samples)
    return np.maximum(filled.max(axis=axis), 0.0)


def _choose_grid(shape, radius: float) -> tuple[int, int]:
    """(nu, nv), powers of two, with a chord error near _TARGET · radius."""
    g = np.linspace(0.0, 1.0, 65)
    muu, muv, mvv = (float(_largest(x.ravel(), 0)) for x in _second_norms(shape, g[:, None], g[None, :]))
    eps = 2.0 * _TARGET * max(radius, 1e-12) / SAFETY   # ε = ½ h² |r''|  →  h = sqrt(2 ε / |r''|)

    def count(m2: float) -> int:
        if not (m2 > 0 and math.isfinite(m2)):
            return _MIN_SIDE
        k = math.ceil(math.sqrt(m2 / eps))
        return int(min(_MAX_SIDE, max(_MIN_SIDE, 1 << max(0, (k - 1).bit_length()))))

    nu, nv = count(muu + muv), count(mvv + muv)
    while nu * nv > MAX_CELLS:
        if nu >= nv:
            nu //= 2
        else:
            nv //= 2
    return nu, nv


def tessellation(shape, grid: tuple[int, int] | None) -> Tessellation:
    key = (shape, grid)
    try:
        hit = _CACHE.get(key)
    except TypeError:             # an unhashable shape: no caching
        key, hit = None, None
    if hit is not None:
        _CACHE.move_to_end(key)
        return hit
    centre, radius = shape.bounding_sphere()
    centre, radius = np.asarray(centre, float), float(radius)
    nu, nv = grid if grid is not None else _choose_grid(shape, radius)
    if nu & (nu - 1) or nv & (nv - 1):
        raise ValueError(f"the seed grid must be powers of two, got {nu} x {nv}")
    uu, vv = np.linspace(0.0, 1.0, nu + 1), np.linspace(0.0, 1.0, nv + 1)
    corners = shape.position(uu[:, None], vv[None, :])
    hu, hv = 1.0 / nu, 1.0 / nv
    # Second derivatives: the largest of the four corners and the centre of each cell.
    n_corner = _second_norms(shape, uu[:, None], vv[None, :])
    n_centre = _second_norms(shape, (uu[:-1] + hu / 2)[:, None], (vv[:-1] + hv / 2)[None, :])
    cell = [_largest(np.stack([c[:-1, :-1], c[1:, :-1], c[:-1, 1:], c[1:, 1:], m]), 0)
            for c, m in zip(n_corner, n_centre)]
    margin = _chord_bound(hu, hv, *cell)
    scale = radius + float(np.linalg.norm(centre)) + 1e-300
    floor = 1e-9 * scale
    margin = np.where(np.isfinite(margin), margin, np.inf)
    quad = np.stack([corners[:-1, :-1], corners[1:, :-1], corners[:-1, 1:], corners[1:, 1:]])
    grow = (margin + floor)[..., None]
    lo, hi = quad.min(axis=0) - grow, quad.max(axis=0) + grow
    boxes, factors = [(lo, hi)], []
    while lo.shape[0] > 1 or lo.shape[1] > 1:
        a, b = lo.shape[:2]
        fu, fv = (2 if a > 1 else 1), (2 if b > 1 else 1)
        lo = lo.reshape(a // fu, fu, b // fv, fv, 3).min(axis=(1, 3))
        hi = hi.reshape(a // fu, fu, b // fv, fv, 3).max(axis=(1, 3))
        boxes.append((lo, hi))
        factors.append((fu, fv))
    boxes.reverse()
    factors.reverse()
    tess = Tessellation(nu, nv, corners, margin + floor, np.stack(cell, axis=-1), boxes, factors, scale, floor, centre)
    if key is not None:
        _CACHE[key] = tess
        while len(_CACHE) > _CACHE_SIZE:
            _CACHE.popitem(last=False)
    return tess


def _box_hit(o, inv_d, smin, smax, lo, hi) -> np.ndarray:
    """Which rays (rows; ``inv_d`` = 1 / d, huge for d = 0) cross the box [lo, hi] for
    some s in [smin, smax]."""
    with np.errstate(over="ignore", invalid="ignore"):
        t0 = (lo - o) * inv_d
        t1 = (hi - o) * inv_d
    near = np.minimum(t0, t1).max(axis=1)
    far = np.maximum(t0, t1, out=t1).min(axis=1)
    return np.maximum(near, smin) <= np.minimum(far, smax)


def candidates(tess: Tessellation, o, d, smin, smax, limit: bool
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(ray, i, j): every cell whose box ray crosses within [smin, smax] (with ``limit``,
    TooMany where the pairs would exceed MAX_CELLS_AT_ONCE)."""
    # A zero component as the tiniest of its sign: a ray parallel to a slab is inside it
    # or not, with no 0 / 0.
    with np.errstate(divide="ignore"):
        inv_d = 1.0 / np.where(d == 0, np.copysign(1e-300, d), d)
    lo, hi = tess.boxes[0]
    ray = np.nonzero(_box_hit(o, inv_d, smin, smax, lo[0, 0], hi[0, 0]))[0]
    node = np.zeros(ray.size, np.int64)          # i * (nodes along v) + j, at each level
    width = 1
    for (fu, fv), (lo, hi) in zip(tess.factors, tess.boxes[1:]):
        k = fu * fv
        if limit and ray.size * k > MAX_CELLS_AT_ONCE:
            raise TooMany
        i, j = np.divmod(node, width)
        width = hi.shape[1]
        child = ((i * fu)[:, None] + np.repeat(np.arange(fu), fv)[None, :]) * width \
            + (j * fv)[:, None] + np.tile(np.arange(fv), fu)[None, :]
        ray, node = np.repeat(ray, k), child.ravel()
        lo_flat, hi_flat = lo.reshape(-1, 3), hi.reshape(-1, 3)
        keep = _box_hit(o[ray], inv_d[ray], smin[ray], smax[ray], lo_flat[node], hi_flat[node])
        ray, node = ray[keep], node[keep]
    i, j = np.divmod(node, width)
    return ray, i, j


@dataclass
class Cells:
    """Parameter rectangles [u0, u0 + hu] × [v0, v0 + hv], one per (ray, cell) pair, with
    r at their corners (n, 4, 3: (0, 0), (1, 0), (0, 1), (1, 1)) and chord-error bound."""
    ray: np.ndarray
    u0: np.ndarray
    v0: np.ndarray
    hu: np.ndarray
    hv: np.ndarray
    corners: np.ndarray
    reach: np.ndarray
    second: np.ndarray           # (n, 3) bounds of |r_uu|, |r_uv|, |r_vv|

    FIELDS = ("ray", "u0", "v0", "hu", "hv", "corners", "reach", "second")

    def take(self, sel) -> "Cells":
        return Cells(*(getattr(self, f)[sel] for f in self.FIELDS))


def level_cells(tess: Tessellation, ray, i, j) -> Cells:
    C = tess.corners
    n = ray.size
    hu, hv = np.full(n, 1.0 / tess.nu), np.full(n, 1.0 / tess.nv)
    return Cells(ray, i * hu, j * hv, hu, hv,
                  np.stack([C[i, j], C[i + 1, j], C[i, j + 1], C[i + 1, j + 1]], axis=1), tess.reach[i, j],
                  tess.second[i, j])


def split(shape, cells: Cells, floor: float) -> Cells:
    """Each cell cut in four, with its corners and chord-error bound evaluated afresh
    (r on the parent's 3 × 3 grid, the second derivatives there and at the four centres)."""
    n = cells.ray.size
    half_u, half_v = cells.hu / 2, cells.hv / 2
    grid = np.array([0.0, 1.0, 2.0])
    gu = (cells.u0[:, None, None] + grid[None, :, None] * half_u[:, None, None]) + 0.0 * grid[None, None, :]
    gv = (cells.v0[:, None, None] + grid[None, None, :] * half_v[:, None, None]) + 0.0 * grid[None, :, None]
    points = shape.position(gu, gv)                                         # (n, 3, 3, 3)
    at_grid = _second_norms(shape, gu, gv)                                  # each (n, 3, 3)
    centre = np.array([0.5, 1.5])
    cu = (cells.u0[:, None, None] + centre[None, :, None] * half_u[:, None, None]) + 0.0 * centre[None, None, :]
    cv = (cells.v0[:, None, None] + centre[None, None, :] * half_v[:, None, None]) + 0.0 * centre[None, :, None]
    at_centre = _second_norms(shape, cu, cv)                                # each (n, 2, 2)
    # Children in the order (a, b) = (0, 0), (1, 0), (0, 1), (1, 1), as Cells' corners.
    ca, cb = np.array([0, 1, 0, 1]), np.array([0, 0, 1, 1])
    corners = np.stack([points[:, ca + da, cb + db] for da, db in ((0, 0), (1, 0), (0, 1), (1, 1))], axis=2)
    bounds = [_largest(np.stack([g[:, ca, cb], g[:, ca + 1, cb], g[:, ca, cb + 1], g[:, ca + 1, cb + 1],
                                 m[:, ca, cb]]), 0) for g, m in zip(at_grid, at_centre)]
    hu, hv = np.repeat(half_u, 4), np.repeat(half_v, 4)
    u0 = np.repeat(cells.u0, 4) + np.tile(ca, n) * hu
    v0 = np.repeat(cells.v0, 4) + np.tile(cb, n) * hv
    second = np.stack([x.reshape(-1) for x in bounds], axis=1)
    margin = _chord_bound(hu, hv, *second.T)
    reach = np.where(np.isfinite(margin), margin, np.inf) + floor
    return Cells(np.repeat(cells.ray, 4), u0, v0, hu, hv, corners.reshape(-1, 4, 3), reach, second)


class TooMany(Exception):
    """A chunk of rays meets more than MAX_CELLS_AT_ONCE cells at once."""
