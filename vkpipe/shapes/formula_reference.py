"""Exact ray intersection of a surface known only through r(u, v) and its derivatives:
the reference of formula surfaces (``FormulaSurface.reference_hits`` calls
:func:`formula_hits`). Steps 1 and 2 and the cuts of step 3 are in
vkpipe.shapes.formula_cells.

The method, for model-space unit rays q(s) = o + s d:

1. **A fine tessellation with a chord-error bound.** The unit square is cut into
   nu × nv cells (powers of two, picked from the second derivatives so that the
   bound below is about 10⁻³ of the bounding radius, at most ``MAX_CELLS``). On
   a cell of size hu × hv the surface lies within ε = λ / 4 of its two
   triangles, λ the largest eigenvalue of [[hu² |r_uu|, hu hv |r_uv|],
   [hu hv |r_uv|, hv² |r_vv|]] (the bound of linear interpolation on a simplex,
   ½ λ R², with R² = ½ for a triangle in cell coordinates: ``formula_cells``),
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
   crosses one triangle at an incidence cosine above ``SAFETY`` times how far
   the unit normal can turn over the cell (from the second-derivative bounds):
   then it meets every tangent plane of the patch at an angle, so once. A
   kept cell that is not clean (a grazing ray, a near miss, a silhouette where
   two hits can share a cell) is cut in four, each part's corners and bound
   evaluated afresh (the bound shrinks as h²), down to ``_MAX_DEPTH`` cuts
   (1/256 of the cell), except where one ray has over 64 such cells at once (a
   ray through a pole or an apex, where many cells meet and none is ever clean):
   those seed as they are. Every clean cell, and every cell still kept at the
   last cut, seeds Newton from its two triangles (the crossing's (u, v) and s, or the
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

import numpy as np

from . import formula_cells
from .formula_cells import (MAX_CELLS, SAFETY, Cells, Tessellation, TooMany, candidates, level_cells, split,
                            tessellation)

__all__ = ["formula_hits", "MAX_CELLS", "SAFETY"]

_NEWTON_STEPS = 60      # near-tangent (double) roots converge linearly: leave room
_STEP_TOL = 1e-13
_HALVINGS = 40         # steps halved in a row before a seed is given up
_RESIDUAL_TOL = 1e-12
_SAME_POINT = 1e-9
_SAME_HIT = 1e-6
_SAME_UV = 1e-5
_DOMAIN_TOL = 1e-12
_RAYS_PER_CHUNK = 2048
_SUB = 3                # extra seeds per side of an uncertain cell
# A crossing is clean (one hit in the cell) when the ray's incidence cosine also exceeds
# _CURVED times the chord error over the cell's shortest edge.
_CURVED = 4.0
_MAX_DEPTH = 8          # an unsure cell is cut in four at most this many times
_MAX_UNSURE = 64        # unsure cells of one ray cut at once, at most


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
    with np.errstate(invalid="ignore", over="ignore"):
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
        with np.errstate(invalid="ignore", over="ignore"):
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


def _examine(cells: Cells, o, d):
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
    # One hit at most where the ray meets every tangent plane of the patch at an angle:
    # where its incidence cosine exceeds SAFETY times how far the unit normal turns over
    # the cell, |n_u| hu + |n_v| hv, |n_u| ≤ (|r_uu| |r_v| + |r_u| |r_uv|) / |r_u × r_v|
    # (first derivatives from the corners, second from the bounds).
    ru = 0.5 * (np.linalg.norm(p10 - p00, axis=1) + np.linalg.norm(p11 - p01, axis=1)) / cells.hu
    rv = 0.5 * (np.linalg.norm(p01 - p00, axis=1) + np.linalg.norm(p11 - p10, axis=1)) / cells.hv
    area = 0.5 * np.linalg.norm(np.cross(p11 - p00, p01 - p10), axis=1) / (cells.hu * cells.hv)
    nuu, nuv, nvv = cells.second.T
    with np.errstate(divide="ignore", invalid="ignore"):
        turn = ((nuu * rv + ru * nuv) * cells.hu + (nuv * rv + ru * nvv) * cells.hv) / area
    clean = (x1 ^ x2) & (cos >= SAFETY * turn) & (_CURVED * cells.reach <= cos * edge)
    return kept, clean, np.stack([uv1, uv2], axis=1), np.stack([s1, s2], axis=1)


def _grid_seeds(cells: Cells, o, d):
    """_SUB × _SUB seeds spread over each cell: (uv, s, ray)."""
    f = (np.arange(_SUB) + 0.5) / _SUB
    fu, fv = np.repeat(f, _SUB), np.tile(f, _SUB)
    u = (cells.u0[:, None] + fu[None, :] * cells.hu[:, None]).ravel()
    v = (cells.v0[:, None] + fv[None, :] * cells.hv[:, None]).ravel()
    # s: the ray's point nearest the cell's centre.
    mid = cells.corners.mean(axis=1)
    s = np.repeat(np.einsum("ij,ij->i", mid - o[cells.ray], d[cells.ray]), _SUB * _SUB)
    return np.stack([u, v], axis=1), s, np.repeat(cells.ray, _SUB * _SUB)


def _roots_of_chunk(shape, tess: Tessellation, o, d, smin, smax, limit: bool = True):
    """(ray, s, uv) of every hit of a chunk of rays, deduplicated and sorted by (ray, s);
    with ``limit``, TooMany where the cells at some step would exceed MAX_CELLS_AT_ONCE."""
    h = (1.0 / tess.nu, 1.0 / tess.nv)
    scale = tess.scale + float(np.max(np.linalg.norm(o - tess.centre, axis=1), initial=0.0))
    cells = level_cells(tess, *candidates(tess, o, d, smin, smax, limit))
    # Bracketing: a cell the ray meets but not cleanly (grazing, or near a silhouette,
    # where it can hold several hits) is cut in four until each part is clean or missed.
    seeded, seeds_uv, seeds_s = [], [], []
    for depth in range(_MAX_DEPTH + 1):
        if limit and cells.ray.size > formula_cells.MAX_CELLS_AT_ONCE:
            raise TooMany
        kept, clean, uv, s = _examine(cells, o, d)
        unsure = kept & ~clean
        if depth == _MAX_DEPTH:         # the last cut: every kept cell seeds
            unsure[:] = False
        else:
            # A ray near a degenerate point (a pole, an apex: many cells meet there and
            # none is ever clean) has its unsure cells seeded as they are, not cut.
            crowded = np.bincount(cells.ray[unsure], minlength=len(o)) > _MAX_UNSURE
            unsure &= ~crowded[cells.ray]
        take = kept & ~unsure
        seeded.append(cells.take(take))
        seeds_uv.append(uv[take])
        seeds_s.append(s[take])
        if not np.any(unsure):
            break
        cells = split(shape, cells.take(unsure), tess.floor)
    seeded = Cells(*(np.concatenate([getattr(c, f) for c in seeded]) for f in Cells.FIELDS))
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
        tess = tessellation(shape, None if grid is None else (int(grid[0]), int(grid[1])))
        chunks = [(start, min(n_rays, start + _RAYS_PER_CHUNK)) for start in range(0, n_rays, _RAYS_PER_CHUNK)]
        while chunks:
            start, stop = chunks.pop()
            try:
                r, s, uv = _roots_of_chunk(shape, tess, o[start:stop], d[start:stop], smin[start:stop],
                                           smax[start:stop], limit=stop - start > 1)
            except TooMany:        # memory stays bounded: half the rays at a time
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
