"""Automatic tessellation: the coarsest grid whose chord deviation on screen is ≤ tolerance.

The rule (docs/accuracy.md has the full statement and its measurements):

    e(M, N) = ⅛ (Δu²·A + 2·Δu·Δv·B + Δv²·C),   Δu = 1/M, Δv = 1/N

with A, B, C the maxima over a sample grid of the surface of |n·r_uu|·G,
|n·r_uv|·G and |n·r_vv|·G, G the screen displacement in pixels of a unit
displacement along the normal (vkpipe.screen_error measures them). So a chord
deviation along the view ray (which moves nothing on screen) costs nothing, one
across it costs f/z, magnified by 1/cos of the angle off the optical axis; each
point is scaled by its own depth, not the object's nearest one. Points behind
the near plane (not drawn) or beyond the far plane are left out, so an object
reaching through the near plane is sized by what is drawn: G ≤ f/near·(1/cos),
and the count stays finite (the "clamp"). (M, N) minimizes the vertex count
(M+1)(N+1) subject to e ≤ tolerance, at least the shape's ``min_grid``.

Many objects at once (``choose_tessellations``) give each object the same bits
as alone, at a fraction of the cost when many share a linear part (see
vkpipe.screen_error).
"""
from __future__ import annotations

import functools
import math
from collections import OrderedDict
from dataclasses import dataclass
from typing import NamedTuple, Sequence

import numpy as np

from .screen_error import (  # noqa: F401  (chord_error_coefficients, screen_error_coefficients re-exported)
    CHUNK, by_linear_part, chord_error_coefficients, screen_error_coefficients, screen_maxima,
    view_frame,
)
from .shapes.base import Surface

__all__ = ["TessellationChoice", "TessellationChoices", "choose_tessellation", "choose_tessellations",
           "chord_error_coefficients", "screen_error_coefficients", "world_bounding_sphere", "error_bound_px",
           "outside_frustum"]


# How many M values the optimizer tries (dense near the smallest, then geometric).
_DENSE = 1024
_GEOMETRIC = 4096
# The optimizer runs side by side for the objects with at most this many dense candidates.
_SIDE_BY_SIDE = 256
# ... the first this many of them before the rest: most objects need no more.
_WINDOW = 16
# Batches of more objects than this are not cached (the key alone is 128 bytes an object).
_CACHED_BATCH = 20_000


@dataclass(frozen=True)
class TessellationChoice:
    """The grid chosen for one object, and why."""

    m: int
    n: int
    estimated_error_px: float     # the bound e(m, n) at the chosen grid
    pixels_per_unit: float        # the largest screen scale G over the drawn samples (0 outside the frustum)
    reason: str                   # "auto", "clamped" or "outside frustum"


class TessellationChoices(NamedTuple):
    """The grids chosen for K objects (``choose_tessellations``): the fields of
    TessellationChoice as arrays (read-only), object by object."""

    m: np.ndarray                   # (K,) int64
    n: np.ndarray                   # (K,) int64
    estimated_error_px: np.ndarray  # (K,) float64
    pixels_per_unit: np.ndarray     # (K,) float64
    reason: tuple[str, ...]

    def choice(self, index: int) -> TessellationChoice:
        return TessellationChoice(int(self.m[index]), int(self.n[index]), float(self.estimated_error_px[index]),
                                  float(self.pixels_per_unit[index]), self.reason[index])


def world_bounding_sphere(surface: Surface, model: np.ndarray) -> tuple[np.ndarray, float]:
    """World (centre, radius): the model sphere scaled by the largest singular value."""
    model = np.asarray(model, dtype=np.float64)
    centre, radius = _model_sphere(surface, np.ascontiguousarray(model[:3, :3]).tobytes())
    return centre + model[:3, 3], radius


@functools.lru_cache(maxsize=256)
def _model_sphere(surface: Surface, linear_bytes: bytes) -> tuple[np.ndarray, float]:
    """The bounding sphere's centre after the linear part (not translated) and its
    world radius. Written out elementwise: an object gets the same bits alone or in
    a batch."""
    linear = np.frombuffer(linear_bytes, dtype=np.float64).reshape(3, 3)
    centre, radius = surface.bounding_sphere()
    c = [float(x) for x in centre]
    centre_w = np.array([linear[i, 0] * c[0] + linear[i, 1] * c[1] + linear[i, 2] * c[2] for i in range(3)])
    centre_w.setflags(write=False)
    return centre_w, float(radius * np.linalg.norm(linear, 2))




# Frustum culling of objects drawn whole (``outside_frustum``) widens each sphere by
# this fraction of its radius and its distance from the eye: the drawn triangles
# have float32 vertices, so they may stand out of the exact surface by a rounding error.
FRUSTUM_MARGIN = 1e-5


def _sphere_values(shape) -> tuple[tuple[float, float, float], float]:
    centre, radius = shape.bounding_sphere()
    return tuple(float(x) for x in centre), float(radius)


# (A mesh keeps its own sphere: caching it here would keep its arrays alive.)
_gridded_sphere = functools.lru_cache(maxsize=1024)(_sphere_values)


def outside_frustum(shapes: Sequence, models: np.ndarray, largest_scale: np.ndarray, view: np.ndarray,
                    fov_degrees: float, near: float, far: float, aspect: float | None) -> np.ndarray:
    """(K,) bool: the world bounding sphere of each of ``shapes`` (K shapes, their
    (K, 4, 4) model matrices and each linear part's largest singular value) lies
    outside the view frustum, so nothing of it can be drawn. Conservative: the
    sphere is widened by FRUSTUM_MARGIN; a sphere that overflows is never outside."""
    count = len(shapes)
    if count == 0:
        return np.zeros(0, bool)
    # One bounding sphere per distinct shape instance (many objects share one).
    by_id: dict[int, tuple] = {}
    for shape in shapes:
        if id(shape) not in by_id:
            by_id[id(shape)] = _gridded_sphere(shape) if shape.gridded else _sphere_values(shape)
    spheres = [by_id[id(shape)] for shape in shapes]
    centres = np.array([sphere[0] for sphere in spheres], np.float64).reshape(count, 3)
    radii = np.array([sphere[1] for sphere in spheres], np.float64)
    models = np.asarray(models, np.float64)
    with np.errstate(all="ignore"):
        world = (models[:, :3, 0] * centres[:, 0:1] + models[:, :3, 1] * centres[:, 1:2]
                 + models[:, :3, 2] * centres[:, 2:3] + models[:, :3, 3])
        centres_view = np.stack([world[:, 0] * view[i, 0] + world[:, 1] * view[i, 1]
                                 + world[:, 2] * view[i, 2] + view[i, 3] for i in range(3)], axis=1)
        radius = radii * np.asarray(largest_scale, np.float64)
        radius = radius + FRUSTUM_MARGIN * (radius + np.linalg.norm(centres_view, axis=1))
        outside = _outside_frustum(centres_view, radius, fov_degrees, near, far, aspect)
    return outside & np.isfinite(radius) & np.isfinite(centres_view).all(axis=1)


def error_bound_px(coeffs: tuple[float, float, float], m: float, n: float,
                   pixels_per_unit: float) -> float:
    """e(m, n) = ⅛(A/m² + 2B/(mn) + C/n²)·pixels_per_unit (1 for screen coefficients)."""
    a, b, c = coeffs
    return 0.125 * (a / (m * m) + 2.0 * b / (m * n) + c / (n * n)) * pixels_per_unit


def _outside_frustum(centres_view: np.ndarray, radius, fov_degrees: float,
                     near: float, far: float, aspect: float | None) -> np.ndarray:
    """(K,) bool: each bounding sphere (view-space centres (K, 3), one radius or (K,)
    radii) lies outside a plane."""
    x, y, z = centres_view[:, 0], centres_view[:, 1], centres_view[:, 2]
    depth = -z
    outside = (depth + radius < near) | (depth - radius > far)
    # Side planes through the eye; signed distance of the centre > radius = outside.
    half = math.radians(fov_degrees) / 2.0
    outside |= np.abs(y) * math.cos(half) + z * math.sin(half) > radius
    if aspect is not None:
        half_x = math.atan(math.tan(half) * aspect)
        outside |= np.abs(x) * math.cos(half_x) + z * math.sin(half_x) > radius
    return outside


def _m_candidates(lo: int, hi: float) -> np.ndarray:
    """Every integer in [lo, hi] if there are few, else the first _DENSE ones and
    _GEOMETRIC geometrically spaced ones (duplicates are harmless to an argmin,
    so no sort)."""
    hi = max(float(lo), min(hi, 1e12))
    if hi - lo < _DENSE + _GEOMETRIC:
        return np.arange(lo, math.floor(hi) + 1, dtype=np.float64)
    dense = np.arange(lo, lo + _DENSE, dtype=np.float64)
    geometric = np.round(np.geomspace(lo, hi, _GEOMETRIC))
    cand = np.concatenate([dense, geometric])
    return cand[cand <= hi]


def _grid_for_candidates(a, b, c, tol: float, m: np.ndarray, nmin: int) -> np.ndarray:
    """The smallest feasible N for each candidate M (broadcasting a, b, c against m).
    For each M it is the root of c y² + 2b x y − (tol − a x²) = 0 in y = 1/N, x = 1/M
    (written in the cancellation-free form)."""
    x = 1.0 / m
    rem = tol - a * x * x
    y = rem / (b * x + np.sqrt(b * b * x * x + c * rem))
    n = np.maximum(nmin, np.ceil(1.0 / y * (1.0 - 1e-12)))
    # Rounding may leave an N one short of feasible.
    return np.where(0.125 * (a / (m * m) + 2.0 * b / (m * n) + c / (n * n)) * 8.0 > tol, n + 1.0, n)


def _optimal_grids(a: np.ndarray, b: np.ndarray, c: np.ndarray, tol: float,
                   mmin: int, nmin: int) -> tuple[np.ndarray, np.ndarray]:
    """Minimize (M+1)(N+1) subject to a/M² + 2b/(MN) + c/N² ≤ tol (a, b, c in px), for
    arrays of objects. Those with few candidates are solved side by side, the rest
    one by one, with the same arithmetic."""
    m = np.full(len(a), float(mmin))
    n = np.full(len(a), float(nmin))
    at_minimum = 0.125 * (a / (mmin * mmin) + 2.0 * b / (mmin * nmin) + c / (nmin * nmin)) * 8.0 <= tol
    only_u = ~at_minimum & (b == 0.0) & (c == 0.0)
    m[only_u] = np.maximum(mmin, np.ceil(np.sqrt(a[only_u] / tol)))
    only_v = ~at_minimum & ~only_u & (a == 0.0) & (b == 0.0)
    n[only_v] = np.maximum(nmin, np.ceil(np.sqrt(c[only_v] / tol)))
    general = np.flatnonzero(~(at_minimum | only_u | only_v))
    if not len(general):
        return m, n
    a, b, c = a[general], b[general], c[general]
    mlo = np.maximum(mmin, np.floor(np.sqrt(a / tol)) + 1.0)
    square = np.sqrt((a + 2.0 * b + c) / tol) + 1.0     # M = N = square is feasible
    hi = np.maximum(mlo, np.minimum(square * square, 1e12))
    few = hi - mlo < _SIDE_BY_SIDE
    rows = np.flatnonzero(few)
    for width in (_WINDOW, _SIDE_BY_SIDE):
        if not len(rows):
            break
        cand = mlo[rows, None] + np.arange(width, dtype=np.float64)
        last = np.floor(hi[rows])
        ns = _grid_for_candidates(a[rows, None], b[rows, None], c[rows, None], tol, cand, nmin)
        cost = np.where(cand <= last[:, None], (cand + 1.0) * (ns + 1.0), np.inf)
        # Past the window every candidate costs at least (M+1)(nmin+1): once that exceeds
        # the cheapest in the window, none of them can win (or tie: the first minimum wins).
        low = cost.min(axis=1)
        done = (last < mlo[rows] + width) | (np.isfinite(low) & ((mlo[rows] + width + 1.0) * (nmin + 1.0) > low))
        best = np.argmin(cost[done], axis=1)
        picked = general[rows[done]]
        m[picked] = cand[done][np.arange(len(best)), best]
        n[picked] = ns[done][np.arange(len(best)), best]
        rows = rows[~done]
    for row in np.flatnonzero(~few):
        cand = _m_candidates(int(mlo[row]), float(square[row] * square[row]))
        ns = _grid_for_candidates(float(a[row]), float(b[row]), float(c[row]), tol, cand, nmin)
        best = int(np.argmin((cand + 1.0) * (ns + 1.0)))
        m[general[row]], n[general[row]] = cand[best], ns[best]
    return m, n


def _clamped_grids(coeffs: np.ndarray, mmin: int, nmin: int, max_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """For each row of coeffs (K, 3) the grid with the smallest error bound among those
    with (M+1)(N+1) ≤ max_vertices."""
    mmax = max_vertices // (nmin + 1) - 1
    m = _m_candidates(mmin, float(mmax))
    n = np.floor(max_vertices / (m + 1.0)) - 1.0
    ok = n >= nmin
    m, n = m[ok], n[ok]
    out_m, out_n = np.empty(len(coeffs)), np.empty(len(coeffs))
    rows = max(1, CHUNK // len(m))
    for start in range(0, len(coeffs), rows):
        a, b, c = (coeffs[start:start + rows, j, None] for j in range(3))
        error = 0.125 * (a / (m * m) + 2.0 * b / (m * n) + c / (n * n)) * 1.0
        best = np.argmin(error, axis=1)
        out_m[start:start + rows], out_n[start:start + rows] = m[best], n[best]
    return out_m, out_n


def choose_tessellation(surface: Surface, model: np.ndarray, view: np.ndarray,
                        fov_degrees: float, height_px: int, near: float, far: float,
                        tolerance_px: float, *, max_vertices: int,
                        aspect: float | None = None) -> TessellationChoice:
    """Pick (M, N) so the projected chord deviation is ≤ ``tolerance_px``.

    ``aspect`` (width/height) is an optional extra: with it the left and right
    frustum planes are tested too, without it only near, far, top and bottom.
    Raises ValueError if even the minimum grid exceeds ``max_vertices``.
    The answer is cached by its inputs: a scene re-rendered from the same
    camera (every frame of a benchmark) asks again for every object.
    """
    if not tolerance_px > 0.0:
        raise ValueError(f"tolerance must be > 0 pixels, got {tolerance_px}")
    return _choose_cached(surface, np.asarray(model, dtype=np.float64).tobytes(),
                          np.asarray(view, dtype=np.float64).tobytes(), float(fov_degrees),
                          int(height_px), float(near), float(far), float(tolerance_px),
                          int(max_vertices), None if aspect is None else float(aspect))


@functools.lru_cache(maxsize=4096)
def _choose_cached(surface: Surface, model_bytes: bytes, view_bytes: bytes, fov_degrees: float,
                   height_px: int, near: float, far: float, tolerance_px: float, max_vertices: int,
                   aspect: float | None) -> TessellationChoice:
    models = np.frombuffer(model_bytes, dtype=np.float64).reshape(1, 4, 4)
    view = np.frombuffer(view_bytes, dtype=np.float64).reshape(4, 4)
    return _choose(surface, models, view, fov_degrees, height_px, near, far, tolerance_px, max_vertices,
                   aspect).choice(0)


def choose_tessellations(surface: Surface, models: np.ndarray, view: np.ndarray,
                         fov_degrees: float, height_px: int, near: float, far: float,
                         tolerance_px: float, *, max_vertices: int,
                         aspect: float | None = None) -> TessellationChoices:
    """``choose_tessellation`` for each of ``models`` ((K, 4, 4), one surface), all at
    once: the same choices, bit for bit, at a fraction of the cost per object when
    many share a linear part (translated copies). Cached by its inputs (batches of
    up to 20,000 objects)."""
    if not tolerance_px > 0.0:
        raise ValueError(f"tolerance must be > 0 pixels, got {tolerance_px}")
    models = np.ascontiguousarray(models, dtype=np.float64).reshape(-1, 4, 4)
    view = np.ascontiguousarray(view, dtype=np.float64)
    args = (float(fov_degrees), int(height_px), float(near), float(far), float(tolerance_px), int(max_vertices),
            None if aspect is None else float(aspect))
    if len(models) > _CACHED_BATCH:
        return _choose(surface, models, view, *args)
    key = (surface, models.tobytes(), view.tobytes(), args)
    found = _batches.get(key)
    if found is None:
        found = _batches[key] = _choose(surface, models, view, *args)
        while len(_batches) > 4:
            _batches.popitem(last=False)
    else:
        _batches.move_to_end(key)
    return found


_batches: OrderedDict = OrderedDict()


def _choose(surface: Surface, models: np.ndarray, view: np.ndarray, fov_degrees: float, height_px: int,
            near: float, far: float, tolerance_px: float, max_vertices: int,
            aspect: float | None) -> TessellationChoices:
    count = len(models)
    mmin, nmin = surface.min_grid
    if (mmin + 1) * (nmin + 1) > max_vertices:
        raise ValueError(f"max_vertices={max_vertices} is below the minimum "
                         f"{mmin} x {nmin} grid of a {surface.name}")
    m = np.full(count, float(mmin))
    n = np.full(count, float(nmin))
    error = np.zeros(count)
    g_max = np.zeros(count)
    reason = np.full(count, "outside frustum", dtype=object)
    # Extreme shapes (a tube radius of 1e-308, a huge magnification) can overflow the
    # coefficients or make a normal 0/0: such a surface gets the finest grid allowed.
    with np.errstate(all="ignore"):
        centres = np.empty((count, 3))
        for linear_bytes, rows in by_linear_part(models) if count else ():
            centre, radius = _model_sphere(surface, linear_bytes)
            world = centre + models[rows, :3, 3]
            centres[rows] = np.stack([world[:, 0] * view[i, 0] + world[:, 1] * view[i, 1]
                                      + world[:, 2] * view[i, 2] + view[i, 3] for i in range(3)], axis=1)
            inside = ~_outside_frustum(centres[rows], radius, fov_degrees, near, far, aspect)
            reason[rows[inside]] = "auto"
        seen = np.flatnonzero(reason == "auto")
        if not len(seen):
            return _frozen_choices(m, n, error, g_max, reason)
        maxima = screen_maxima(surface, models[seen], view, view_frame(fov_degrees, height_px, near, far, aspect))
        coeffs = maxima[:, :3].copy()
        g = maxima[:, 3].copy()
        for row in np.flatnonzero(g <= 0.0):
            # No sample lies between the planes, but the bounding sphere reaches in:
            # size the surface as if all of it were at the near plane.
            g[row] = (height_px / 2.0) / (math.tan(math.radians(fov_degrees) / 2.0) * near)
            coeffs[row] = [g[row] * k for k in chord_error_coefficients(surface, models[seen[row]])]
        a, b, c = (0.125 * coeffs[:, j] for j in range(3))
        tol = float(tolerance_px)
        # (M+1)(N+1) > sqrt(a/tol), sqrt(c/tol) and 2b/tol: past max_vertices the optimum is
        # clamped anyway, and the optimizer's square roots and ceilings would overflow.
        extreme = (~(np.isfinite(a) & np.isfinite(b) & np.isfinite(c) & np.isfinite(g))
                   | (np.maximum(a, c) / tol > float(max_vertices) ** 2) | (2.0 * b / tol > max_vertices))
        regular = np.flatnonzero(~extreme)
        if len(regular):
            mr, nr = _optimal_grids(a[regular], b[regular], c[regular], tol, mmin, nmin)
            m[seen[regular]], n[seen[regular]] = mr, nr
            over = regular[(mr + 1.0) * (nr + 1.0) > max_vertices]
            if len(over):
                m[seen[over]], n[seen[over]] = _clamped_grids(coeffs[over], mmin, nmin, max_vertices)
                reason[seen[over]] = "clamped"
        wild = np.flatnonzero(extreme)
        if len(wild):
            # A huge stand-in for inf or NaN keeps the clamped grid's trade-off between u and v.
            coeffs[wild] = np.where(np.isfinite(coeffs[wild]), coeffs[wild], 1e300)
            m[seen[wild]], n[seen[wild]] = _clamped_grids(coeffs[wild], mmin, nmin, max_vertices)
            g[wild] = np.where(np.isfinite(g[wild]), g[wild], 1e300)
            reason[seen[wild]] = "clamped"
        ms, ns = m[seen], n[seen]
        error[seen] = 0.125 * (coeffs[:, 0] / (ms * ms) + 2.0 * coeffs[:, 1] / (ms * ns)
                               + coeffs[:, 2] / (ns * ns)) * 1.0
        g_max[seen] = g
    return _frozen_choices(m, n, error, g_max, reason)


def _frozen_choices(m, n, error, g_max, reason) -> TessellationChoices:
    arrays = (m.astype(np.int64), n.astype(np.int64), error, g_max)
    for a in arrays:
        a.setflags(write=False)
    return TessellationChoices(*arrays, tuple(reason.tolist()))
