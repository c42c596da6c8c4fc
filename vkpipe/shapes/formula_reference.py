"""Exact ray intersection of a surface known only through r(u, v) and its derivatives:
the reference of formula surfaces (``FormulaSurface.reference_hits`` calls
:func:`formula_hits`).

The method, for model-space unit rays q(s) = o + s d:

1. **A fine tessellation with a chord-error bound.** The unit square is cut into
   nu × nv cells (powers of two, picked from the second derivatives so that the
   bound below is about 10⁻³ of the bounding radius, at most ``MAX_CELLS``). On
   a cell of size hu × hv the surface lies within ε = λ / 4 of its two
   triangles, λ the largest eigenvalue of [[hu² |r_uu|, hu hv |r_uv|],
   [hu hv |r_uv|, hv² |r_vv|]] (the bound of linear interpolation on a simplex,
   ½ λ R², with R² = ½ for a triangle in cell coordinates: ``_chord_bound``),
   each |r_··| the largest of its exact values at the cell's four corners and
   centre, times ``SAFETY`` (2). Each cell's box is the box of its corners grown by ε (and a
   rounding floor); each node of a quadtree over the cells holds the union of
   its children's boxes.
2. **Every cell a ray may meet.** The rays descend the quadtree level by level,
   vectorized over (ray, node) pairs, keeping the children whose box the ray
   crosses within [smin, smax]. A ray that meets the surface over a cell meets
   that cell's box, so every hit's cell is found (this is the bracket: a hit can
   only be lost if the second derivatives exceed twice their sampled maxima
   inside a cell).
3. **Bracketing and seeds.** Möller–Trumbore against each candidate cell's two
   triangles, and the distance from the ray to the quad's boundary: a ray that
   neither crosses the triangles nor passes within ε of them cannot meet the
   surface over the cell, which is dropped. A crossing is *clean* when the ray
   crosses one triangle at an incidence cosine above 4 ε / (shortest edge): two
   hits in one cell need the surface to turn by about that much inside it. A
   kept cell that is not clean (a grazing ray, a near miss, a silhouette where
   two hits can share a cell) is cut in four, each part's corners and bound
   evaluated afresh (the bound shrinks as h²), down to ``_MAX_DEPTH`` cuts
   (1/256 of the cell). Every clean cell, and every cell still kept at the last
   cut, seeds Newton from its two triangles (the crossing's (u, v) and s, or the
   nearest point of the triangle); a cell whose seeds converge to no hit in or
   next to it gets 3 × 3 more seeds spread over it.
4. **Newton on (u, v, s)** for F = r(u, v) − o − s d with the exact Jacobian
   [r_u, r_v, −d] (Cramer's rule; the (u, v) step capped at four cells, the
   iterate kept within one cell of the square), until the step is below 10⁻¹³
   (parameter units, and of the scene scale in s). A root counts if
   |F| ≤ 10⁻¹² of the scale: on the surface to rounding (a vanishing step alone
   would drop the ill-conditioned roots of a ray along a straight line of the
   surface; a looser residual would accept rays that pass that close without
   meeting it). Roots outside [0, 1]² (beyond 10⁻¹²) or [smin, smax] are
   dropped; two on one ray are one hit if they are the same point (10⁻⁹ of the
   scale: a seam, u = 0 and u = 1) or nearly the same point and (u, v) (10⁻⁶
   and 10⁻⁵: one ill-conditioned root found twice).

Guarantees: every hit in [smin, smax] whose cell obeys the bound of step 1 and
that is transversal enough to be clean within ``_MAX_DEPTH`` cuts is returned,
once, to double precision, with (u, v) in [0, 1]² and the
oriented unit normal ``shape.normal(u, v)`` (the limit normal where r_u × r_v
vanishes). Works with any object of the Surface API (position, derivatives,
second_derivatives, normal, bounding_sphere), built-in shapes included, which
is how tests/test_formula_reference.py checks it against their closed forms.
"""
from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

__all__ = ["formula_hits", "MAX_CELLS", "SAFETY"]

SAFETY = 2.0            # the chord-error bound's factor over the sampled second derivatives
MAX_CELLS = 1 << 17     # the finest tessellation: at most this many cells
_TARGET = 1e-3          # chord error aimed at, relative to the bounding radius
_MIN_SIDE, _MAX_SIDE = 16, 1024
_NEWTON_STEPS = 60      # near-tangent (double) roots converge linearly: leave room
_STEP_TOL = 1e-13
_HALVINGS = 40         # steps halved in a row before a seed is given up
_RESIDUAL_TOL = 1e-12
_SAME_POINT = 1e-9
_SAME_HIT = 1e-6
_SAME_UV = 1e-5
_DOMAIN_TOL = 1e-12
_RAYS_PER_CHUNK = 2048
_MAX_CELLS_AT_ONCE = 1 << 18   # (ray, cell) pairs examined at once, at most (unless one ray needs more)
_SUB = 3                # extra seeds per side of an uncertain cell
# A crossing is clean (one hit in the cell) when the ray's incidence cosine exceeds
# _CURVED times the chord error over the cell's shortest edge (two hits in one cell need
# the surface to turn by about that much) and _GRAZING.
_CURVED = 4.0
_MAX_DEPTH = 8          # an unsure cell is cut in four at most this many times
_CACHE: "OrderedDict[tuple, _Tessellation]" = OrderedDict()
_CACHE_SIZE = 8


@dataclass(frozen=True)
class _Tessellation:
    nu: int
    nv: int
    corners: np.ndarray          # (nu + 1, nv + 1, 3) r at the grid points
    reach: np.ndarray            # (nu, nv) chord-error bound ε per cell, plus rounding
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


def _tessellation(shape, grid: tuple[int, int] | None) -> _Tessellation:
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
    tess = _Tessellation(nu, nv, corners, margin + floor, boxes, factors, scale, floor, centre)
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


def _candidates(tess: _Tessellation, o, d, smin, smax, limit: bool
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(ray, i, j): every cell whose box ray crosses within [smin, smax] (with ``limit``,
    _TooMany where the pairs would exceed _MAX_CELLS_AT_ONCE)."""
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
        if limit and ray.size * k > _MAX_CELLS_AT_ONCE:
            raise _TooMany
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


def _triangle_seeds(o, d, a, b, c, pa, pb, pc):
    """Möller–Trumbore of rays (o, d) against triangles (a, b, c) with parameter
    points (pa, pb, pc): (uv seed, s seed, crossed cleanly, |cos| of incidence)."""
    e1, e2 = b - a, c - a
    pvec = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, pvec)
    tvec = o - a
    qvec = np.cross(tvec, e1)
    area = np.linalg.norm(np.cross(e1, e2), axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        b1 = np.einsum("ij,ij->i", tvec, pvec) / det
        b2 = np.einsum("ij,ij->i", d, qvec) / det
        cos = np.abs(det) / area
    ok = np.isfinite(b1) & np.isfinite(b2)
    crossed = ok & (b1 >= 0) & (b2 >= 0) & (b1 + b2 <= 1)
    b1 = np.where(ok, np.clip(b1, 0.0, 1.0), 1.0 / 3.0)
    b2 = np.where(ok, np.clip(b2, 0.0, 1.0), 1.0 / 3.0)
    total = b1 + b2
    over = total > 1
    with np.errstate(divide="ignore", invalid="ignore"):
        b1, b2 = np.where(over, b1 / total, b1), np.where(over, b2 / total, b2)
    point = a + b1[:, None] * e1 + b2[:, None] * e2
    s = np.einsum("ij,ij->i", point - o, d)
    uv = pa + b1[:, None] * (pb - pa) + b2[:, None] * (pc - pa)
    return uv, s, crossed, np.where(np.isfinite(cos), cos, 0.0)


def _newton(shape, o, d, uv, s, cell_h: tuple[float, float], scale: float):
    """Newton on (u, v, s) from each seed; (uv, s, converged). Where r or its derivatives
    are not finite at an iterate (beyond a rim where a derivative is infinite), the step
    that led there is halved instead."""
    u, v, s = uv[:, 0].copy(), uv[:, 1].copy(), s.copy()
    hu, hv = cell_h
    cap = 4.0 * max(hu, hv)
    last = np.stack([u, v, s], axis=1)         # the last iterate where everything was finite
    halvings = np.zeros(u.size, np.int64)
    failed = np.zeros(u.size, bool)
    active = np.arange(u.size)
    for _ in range(_NEWTON_STEPS):
        if not active.size:
            break
        ua, va, sa = u[active], v[active], s[active]
        oa, da = o[active], d[active]
        f = shape.position(ua, va) - oa - sa[:, None] * da
        ru, rv = shape.derivatives(ua, va)
        # Cramer's rule for [r_u r_v −d] (Δu, Δv, Δs) = −f.
        w = -da
        c_vw, c_wu, c_uv = np.cross(rv, w), np.cross(w, ru), np.cross(ru, rv)
        det = np.einsum("ij,ij->i", ru, c_vw)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            du = -np.einsum("ij,ij->i", f, c_vw) / det
            dv = -np.einsum("ij,ij->i", f, c_wu) / det
            ds = -np.einsum("ij,ij->i", f, c_uv) / det
            step = np.hypot(du, dv)
            shrink = np.where(step > cap, cap / step, 1.0)
        bad = ~(np.isfinite(du) & np.isfinite(dv) & np.isfinite(ds) & np.isfinite(f).all(axis=1))
        du, dv, ds = (np.where(bad, 0.0, x * shrink) for x in (du, dv, ds))
        # A bad iterate goes halfway back to the last good one; a good one is remembered.
        back = 0.5 * (last[active] + np.stack([ua, va, sa], axis=1))
        last[active[~bad]] = np.stack([ua, va, sa], axis=1)[~bad]
        halvings[active] = np.where(bad, halvings[active] + 1, 0)
        u[active] = np.where(bad, back[:, 0], np.clip(ua + du, -hu, 1.0 + hu))
        v[active] = np.where(bad, back[:, 1], np.clip(va + dv, -hv, 1.0 + hv))
        s[active] = np.where(bad, back[:, 2], sa + ds)
        small = ~bad & (np.abs(du) + np.abs(dv) <= _STEP_TOL) & (np.abs(ds) <= _STEP_TOL * scale)
        exact = ~bad & np.all(f == 0, axis=1)
        stuck = halvings[active] > _HALVINGS
        failed[active[stuck]] = True
        active = active[~(small | exact | stuck)]
    with np.errstate(invalid="ignore", over="ignore"):
        residual = np.linalg.norm(shape.position(u, v) - o - s[:, None] * d, axis=1)
    # Converged: on the surface to rounding. (A looser residual would accept a ray that
    # passes that close to the surface without meeting it; a vanishing step would drop
    # the ill-conditioned roots of a ray along a straight line of the surface.)
    converged = ~failed & (residual <= _RESIDUAL_TOL * scale) & np.isfinite(s)
    return np.stack([u, v], axis=1), s, converged


def _line_segment_distance(o, d, a, b) -> np.ndarray:
    """Distance between the lines o + s d (unit d) and the segments [a, b], row by row."""
    w, e = a - o, b - a
    w_perp = w - np.einsum("ij,ij->i", w, d)[:, None] * d
    e_perp = e - np.einsum("ij,ij->i", e, d)[:, None] * d
    length2 = np.einsum("ij,ij->i", e_perp, e_perp)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.clip(-np.einsum("ij,ij->i", w_perp, e_perp) / length2, 0.0, 1.0)
    t = np.where(length2 > 0, t, 0.0)
    return np.linalg.norm(w_perp + t[:, None] * e_perp, axis=1)


@dataclass
class _Cells:
    """Parameter rectangles [u0, u0 + hu] × [v0, v0 + hv], one per (ray, cell) pair, with
    r at their corners (n, 4, 3: (0, 0), (1, 0), (0, 1), (1, 1)) and chord-error bound."""
    ray: np.ndarray
    u0: np.ndarray
    v0: np.ndarray
    hu: np.ndarray
    hv: np.ndarray
    corners: np.ndarray
    reach: np.ndarray

    def take(self, sel) -> "_Cells":
        return _Cells(*(getattr(self, f)[sel] for f in
                        ("ray", "u0", "v0", "hu", "hv", "corners", "reach")))


def _level_cells(tess: _Tessellation, ray, i, j) -> _Cells:
    C = tess.corners
    n = ray.size
    hu, hv = np.full(n, 1.0 / tess.nu), np.full(n, 1.0 / tess.nv)
    return _Cells(ray, i * hu, j * hv, hu, hv,
                  np.stack([C[i, j], C[i + 1, j], C[i, j + 1], C[i + 1, j + 1]], axis=1), tess.reach[i, j])


def _split(shape, cells: _Cells, floor: float) -> _Cells:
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
    # Children in the order (a, b) = (0, 0), (1, 0), (0, 1), (1, 1), as _Cells' corners.
    ca, cb = np.array([0, 1, 0, 1]), np.array([0, 0, 1, 1])
    corners = np.stack([points[:, ca + da, cb + db] for da, db in ((0, 0), (1, 0), (0, 1), (1, 1))], axis=2)
    bounds = [_largest(np.stack([g[:, ca, cb], g[:, ca + 1, cb], g[:, ca, cb + 1], g[:, ca + 1, cb + 1],
                                 m[:, ca, cb]]), 0) for g, m in zip(at_grid, at_centre)]
    hu, hv = np.repeat(half_u, 4), np.repeat(half_v, 4)
    u0 = np.repeat(cells.u0, 4) + np.tile(ca, n) * hu
    v0 = np.repeat(cells.v0, 4) + np.tile(cb, n) * hv
    margin = _chord_bound(hu, hv, *(x.reshape(-1) for x in bounds))
    reach = np.where(np.isfinite(margin), margin, np.inf) + floor
    return _Cells(np.repeat(cells.ray, 4), u0, v0, hu, hv, corners.reshape(-1, 4, 3), reach)


def _examine(cells: _Cells, o, d):
    """Which cells the ray can meet (kept), which of those it crosses cleanly (one hit,
    for Newton from the crossing), and two seeds per cell, from its two triangles."""
    p00, p10, p01, p11 = (cells.corners[:, k] for k in range(4))
    base = np.stack([cells.u0, cells.v0], axis=1)
    q10, q01 = np.stack([cells.hu, 0.0 * cells.hv], axis=1), np.stack([0.0 * cells.hu, cells.hv], axis=1)
    q00, q10, q01, q11 = base, base + q10, base + q01, base + q10 + q01
    orr, drr = o[cells.ray], d[cells.ray]
    uv1, s1, x1, c1 = _triangle_seeds(orr, drr, p00, p10, p11, q00, q10, q11)
    uv2, s2, x2, c2 = _triangle_seeds(orr, drr, p00, p11, p01, q00, q11, q01)
    sides = ((p00, p10), (p10, p11), (p11, p01), (p01, p00))
    gap = np.minimum.reduce([_line_segment_distance(orr, drr, a, b) for a, b in sides])
    edge = np.minimum.reduce([np.linalg.norm(b - a, axis=1) for a, b in sides])
    # Not crossing the two triangles, the ray passes the quad nearest at its boundary:
    # farther than the chord error, it cannot meet the surface over the cell.
    kept = x1 | x2 | (gap <= cells.reach)
    cos = np.where(x1, c1, np.where(x2, c2, 0.0))
    # Two hits in one cell need the surface to turn by about reach / edge within it.
    clean = (x1 ^ x2) & (_CURVED * cells.reach <= cos * edge)
    return kept, clean, np.stack([uv1, uv2], axis=1), np.stack([s1, s2], axis=1)


def _grid_seeds(cells: _Cells, o, d):
    """_SUB × _SUB seeds spread over each cell: (uv, s, ray)."""
    f = (np.arange(_SUB) + 0.5) / _SUB
    fu, fv = np.repeat(f, _SUB), np.tile(f, _SUB)
    u = (cells.u0[:, None] + fu[None, :] * cells.hu[:, None]).ravel()
    v = (cells.v0[:, None] + fv[None, :] * cells.hv[:, None]).ravel()
    # s: the ray's point nearest the cell's centre.
    mid = cells.corners.mean(axis=1)
    s = np.repeat(np.einsum("ij,ij->i", mid - o[cells.ray], d[cells.ray]), _SUB * _SUB)
    return np.stack([u, v], axis=1), s, np.repeat(cells.ray, _SUB * _SUB)


class _TooMany(Exception):
    """A chunk of rays meets more than _MAX_CELLS_AT_ONCE cells at once."""


def _roots_of_chunk(shape, tess: _Tessellation, o, d, smin, smax, limit: bool = True):
    """(ray, s, uv) of every hit of a chunk of rays, deduplicated and sorted by (ray, s);
    with ``limit``, _TooMany where the cells at some step would exceed _MAX_CELLS_AT_ONCE."""
    h = (1.0 / tess.nu, 1.0 / tess.nv)
    scale = tess.scale + float(np.max(np.linalg.norm(o - tess.centre, axis=1), initial=0.0))
    cells = _level_cells(tess, *_candidates(tess, o, d, smin, smax, limit))
    # Bracketing: a cell the ray meets but not cleanly (grazing, or near a silhouette,
    # where it can hold several hits) is cut in four until each part is clean or missed.
    seeded, seeds_uv, seeds_s = [], [], []
    for depth in range(_MAX_DEPTH + 1):
        if limit and cells.ray.size > _MAX_CELLS_AT_ONCE:
            raise _TooMany
        kept, clean, uv, s = _examine(cells, o, d)
        last = depth == _MAX_DEPTH
        take = kept if last else kept & clean
        seeded.append(cells.take(take))
        seeds_uv.append(uv[take])
        seeds_s.append(s[take])
        unsure = kept & ~clean
        if last or not np.any(unsure):
            break
        cells = _split(shape, cells.take(unsure), tess.floor)
    seeded = _Cells(*(np.concatenate([getattr(c, f) for c in seeded])
                      for f in ("ray", "u0", "v0", "hu", "hv", "corners", "reach")))
    uv = np.concatenate(seeds_uv).reshape(-1, 2)
    s = np.concatenate(seeds_s).reshape(-1)
    pair = np.repeat(np.arange(seeded.ray.size), 2)
    rr = seeded.ray[pair]
    uv, s, conv = _newton(shape, o[rr], d[rr], uv, s, h, scale)
    found_uv, found_s, found_ray = [uv[conv]], [s[conv]], [rr[conv]]
    # A cell whose own seeds found nothing in or next to it: seed it all over.
    cu, cv = seeded.u0[pair] + seeded.hu[pair] / 2, seeded.v0[pair] + seeded.hv[pair] / 2
    near = conv & (np.abs(uv[:, 0] - cu) <= 1.5 * seeded.hu[pair]) & (np.abs(uv[:, 1] - cv) <= 1.5 * seeded.hv[pair])
    served = np.zeros(seeded.ray.size, bool)
    served[pair[near]] = True
    if not np.all(served):
        uvg, sg, rg = _grid_seeds(seeded.take(~served), o, d)
        uvg, sg, cg = _newton(shape, o[rg], d[rg], uvg, sg, h, scale)
        found_uv.append(uvg[cg])
        found_s.append(sg[cg])
        found_ray.append(rg[cg])
    uv, s, ray = np.concatenate(found_uv), np.concatenate(found_s), np.concatenate(found_ray)
    inside = np.all((uv >= -_DOMAIN_TOL) & (uv <= 1.0 + _DOMAIN_TOL), axis=1) \
        & (s >= smin[ray]) & (s <= smax[ray])
    uv, s, ray = np.clip(uv[inside], 0.0, 1.0), s[inside], ray[inside]
    order = np.lexsort((s, ray))
    uv, s, ray = uv[order], s[order], ray[order]
    same = np.zeros(s.size, bool)
    # One hit: the same point (a seam: u = 0 and u = 1), or nearly the same point and
    # (u, v) (an ill-conditioned root found twice, a little apart).
    gap, uv_gap = s[1:] - s[:-1], np.abs(uv[1:] - uv[:-1]).max(axis=1, initial=0.0)
    same[1:] = (ray[1:] == ray[:-1]) & ((gap <= _SAME_POINT * scale)
                                        | ((gap <= _SAME_HIT * scale) & (uv_gap <= _SAME_UV)))
    return ray[~same], s[~same], uv[~same]


def formula_hits(shape, o: np.ndarray, d: np.ndarray, smin: np.ndarray, smax: np.ndarray, *,
                 grid: tuple[int, int] | None = None
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every hit in [smin, smax] of the model-space unit rays o + s d (N, 3 each) on
    ``shape`` (any object of the Surface API): s (N, K) sorted per ray and NaN-padded,
    the unit oriented normal (N, K, 3) and (u, v) (N, K, 2), NaN in unused slots.

    ``grid`` (nu, nv), powers of two, fixes the seed tessellation (default: chosen
    from the second derivatives, see the module doc)."""
    o, d = np.asarray(o, float).reshape(-1, 3), np.asarray(d, float).reshape(-1, 3)
    smin = np.broadcast_to(np.asarray(smin, float), (len(o),))
    smax = np.broadcast_to(np.asarray(smax, float), (len(o),))
    n_rays = len(o)
    rays, ss, uvs = [], [], []
    if n_rays:
        tess = _tessellation(shape, None if grid is None else (int(grid[0]), int(grid[1])))
        chunks = [(start, min(n_rays, start + _RAYS_PER_CHUNK)) for start in range(0, n_rays, _RAYS_PER_CHUNK)]
        while chunks:
            start, stop = chunks.pop()
            try:
                r, s, uv = _roots_of_chunk(shape, tess, o[start:stop], d[start:stop], smin[start:stop],
                                           smax[start:stop], limit=stop - start > 1)
            except _TooMany:        # memory stays bounded: half the rays at a time
                middle = (start + stop) // 2
                chunks += [(start, middle), (middle, stop)]
                continue
            rays.append(r + start)
            ss.append(s)
            uvs.append(uv)
    ray = np.concatenate(rays) if rays else np.zeros(0, np.int64)
    s = np.concatenate(ss) if ss else np.zeros(0)
    uv = np.concatenate(uvs) if uvs else np.zeros((0, 2))
    order = np.lexsort((s, ray))         # chunks may come back out of order
    ray, s, uv = ray[order], s[order], uv[order]
    counts = np.bincount(ray, minlength=n_rays)
    width = max(1, int(counts.max(initial=0)))
    start_of = np.concatenate([[0], np.cumsum(counts)[:-1]])
    slot = np.arange(ray.size) - start_of[ray]
    s_out = np.full((n_rays, width), np.nan)
    n_out = np.full((n_rays, width, 3), np.nan)
    uv_out = np.full((n_rays, width, 2), np.nan)
    s_out[ray, slot] = s
    uv_out[ray, slot] = uv
    if ray.size:
        n_out[ray, slot] = shape.normal(uv[:, 0], uv[:, 1])
    return s_out, n_out, uv_out
