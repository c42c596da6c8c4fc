"""Automatic tessellation: the coarsest grid whose chord deviation on screen is ≤ tolerance.

The rule (docs/accuracy.md has the full statement and its measurements):

    e(M, N) = ⅛ (Δu²·A + 2·Δu·Δv·B + Δv²·C),   Δu = 1/M, Δv = 1/N

with A, B, C the maxima over a sample grid of the surface of

    |n·r_uu|·G,  |n·r_uv|·G,  |n·r_vv|·G          (pixels per parameter²)

where n·r_uu, … are the normal components of the WORLD-space second
derivatives (the model's linear part applied, n the world normal; only the
normal component moves a point off the surface, the tangential part slides
it within it) and G is the exact first-order screen displacement, in pixels,
of a unit displacement along n at that point:

    G = f/z · |(m_x + t_x m_z, m_y + t_y m_z)|,   f = (height/2)/tan(fov/2),

z the point's view depth, m its normal in view space, (t_x, t_y) = (x, y)/z
clamped to the frustum's half-extents (a point outside the view is not seen;
no drawn pixel is magnified more than one at the frustum's edge).
So a chord deviation along the view ray (which moves nothing on screen)
costs nothing, one across it costs f/z, magnified by 1/cos of the angle off
the optical axis; each point is scaled by its own depth, not the object's
nearest one. Points behind the near plane (not drawn) or beyond the far plane
are left out, so an object reaching through the near plane is sized by what
is drawn: G ≤ f/near·(1/cos), and the count stays finite (the "clamp").
(M, N) minimizes the vertex count (M+1)(N+1) subject to e ≤ tolerance.

"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from .surfaces import Surface

__all__ = ["TessellationChoice", "choose_tessellation", "chord_error_coefficients",
           "screen_error_coefficients", "world_bounding_sphere", "error_bound_px"]

# Sample grid for the second-derivative maxima (surfaces with faster
# oscillation, the flag with a large K, ask for more via sample_counts()).
_SAMPLES_U = 129
_SAMPLES_V = 65
# How many M values the optimizer tries (dense near the smallest, then geometric).
_DENSE = 1024
_GEOMETRIC = 4096


@dataclass(frozen=True)
class TessellationChoice:
    """The grid chosen for one object, and why."""

    m: int
    n: int
    estimated_error_px: float     # the bound e(m, n) at the chosen grid
    pixels_per_unit: float        # the largest screen scale G over the drawn samples (0 outside the frustum)
    reason: str                   # "auto", "clamped" or "outside frustum"


def world_bounding_sphere(surface: Surface, model: np.ndarray) -> tuple[np.ndarray, float]:
    """World (centre, radius): the model sphere scaled by the largest singular value.
    (Cached by its inputs: the renderer asks for every object every frame.)"""
    centre, radius = _world_bounding_sphere(surface, np.asarray(model, dtype=np.float64).tobytes())
    return centre.copy(), radius


@functools.lru_cache(maxsize=4096)
def _world_bounding_sphere(surface: Surface, model_bytes: bytes) -> tuple[np.ndarray, float]:
    model = np.frombuffer(model_bytes, dtype=np.float64).reshape(4, 4)
    centre, radius = surface.bounding_sphere()
    centre_w = model[:3, :3] @ centre + model[:3, 3]
    return centre_w, float(radius * np.linalg.norm(model[:3, :3], 2))


def chord_error_coefficients(surface: Surface, model: np.ndarray) -> tuple[float, float, float]:
    """(A, B, C): max over a grid of |n·r_uu|, |n·r_uv|, |n·r_vv| in world space (no projection)."""
    _, _, k, _ = _samples(surface, np.asarray(model, dtype=np.float64).tobytes())
    return float(k[:, 0].max()), float(k[:, 1].max()), float(k[:, 2].max())


def _samples(surface: Surface, model_bytes: bytes
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple[int, int]]:
    """World positions (S, 3), unit world normals (S, 3) and |n·r_uu|, |n·r_uv|, |n·r_vv|
    (S, 3) on the sample grid, and its shape (rows along v, columns along u); S =
    rows × columns, u fastest. Only the translation is applied here: objects that
    differ by it (10,000 translated spheres) share the rest, cached."""
    model = np.frombuffer(model_bytes, dtype=np.float64).reshape(4, 4)
    positions, n, k, shape = _linear_samples(surface, np.ascontiguousarray(model[:3, :3]).tobytes())
    p = positions + model[:3, 3]
    p.setflags(write=False)
    return p, n, k, shape


@functools.lru_cache(maxsize=32)
def _linear_samples(surface: Surface, linear_bytes: bytes
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple[int, int]]:
    """_samples for the model's linear part alone (positions not yet translated).
    Cached: a scene re-rendered asks again every frame."""
    model = np.zeros((4, 4))
    model[:3, :3] = np.frombuffer(linear_bytes, dtype=np.float64).reshape(3, 3)
    linear = model[:3, :3]         # the same (strided) layout _samples always used
    su, sv = surface.sample_counts(_SAMPLES_U, _SAMPLES_V)
    u, v = (g.ravel() for g in np.meshgrid(np.linspace(0.0, 1.0, su), np.linspace(0.0, 1.0, sv)))
    n = surface.normal(u, v) @ np.linalg.inv(linear)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    k = np.stack([np.abs(np.sum((d2 @ linear.T) * n, axis=-1)) for d2 in surface.second_derivatives(u, v)],
                 axis=1)
    p = surface.position(u, v) @ linear.T
    for a in (p, n, k):
        a.setflags(write=False)
    return p, n, k, (sv, su)


def screen_scale(points_view: np.ndarray, normals_view: np.ndarray, focal_px: float,
                 t_max: tuple[float, float] = (math.inf, math.inf)) -> np.ndarray:
    """G: pixels moved on screen per world unit of displacement along the normal, to
    first order: points and unit normals in view space (depth z = −z_view; module
    doc). (t_x, t_y) = (x, y)/z is clamped to ±t_max, the frustum's half-extents:
    a point outside the view is not seen, and the largest magnification any
    drawn pixel has is that at the frustum's edge."""
    z = -points_view[:, 2]
    tx = np.clip(points_view[:, 0] / z, -t_max[0], t_max[0])
    ty = np.clip(points_view[:, 1] / z, -t_max[1], t_max[1])
    m = normals_view
    return focal_px / z * np.hypot(m[:, 0] + tx * m[:, 2], m[:, 1] + ty * m[:, 2])


def screen_error_coefficients(surface: Surface, model: np.ndarray, view: np.ndarray, fov_degrees: float,
                              height_px: int, near: float, far: float, aspect: float | None = None
                              ) -> tuple[tuple[float, float, float], float]:
    """((A, B, C) in pixels per parameter², G_max) over the samples with view depth in
    [near, far]; ((0, 0, 0), 0) if there are none. ``aspect`` (width/height)
    bounds the horizontal magnification; without it only the vertical one is."""
    p, n, k, _ = _samples(surface, np.asarray(model, dtype=np.float64).tobytes())
    view = np.asarray(view, dtype=np.float64)
    rot, shift = view[:3, :3], view[:3, 3]
    q = p @ rot.T + shift
    z = -q[:, 2]
    drawn = (z >= near) & (z <= far)
    if not drawn.any():
        return (0.0, 0.0, 0.0), 0.0
    half = math.tan(math.radians(fov_degrees) / 2.0)
    focal = (height_px / 2.0) / half
    t_max = (math.inf if aspect is None else half * aspect, half)
    # The same rows as q[drawn] etc., 4x faster (numpy's boolean indexing of 2-D arrays
    # is slow), and no copy at all when every sample is drawn: this runs per object.
    if drawn.all():
        q_drawn, n_drawn, k_drawn = q, n, k
    else:
        q_drawn, n_drawn, k_drawn = (a.compress(drawn, axis=0) for a in (q, n, k))
    g = screen_scale(q_drawn, n_drawn @ rot.T, focal, t_max)
    kg = k_drawn * g[:, None]
    return (float(kg[:, 0].max()), float(kg[:, 1].max()), float(kg[:, 2].max())), float(g.max())


def error_bound_px(coeffs: tuple[float, float, float], m: float, n: float,
                   pixels_per_unit: float) -> float:
    """e(m, n) = ⅛(A/m² + 2B/(mn) + C/n²)·pixels_per_unit (1 for screen coefficients)."""
    a, b, c = coeffs
    return 0.125 * (a / (m * m) + 2.0 * b / (m * n) + c / (n * n)) * pixels_per_unit


def _outside_frustum(centre_view: np.ndarray, radius: float, fov_degrees: float,
                     near: float, far: float, aspect: float | None) -> bool:
    depth = -float(centre_view[2])
    if depth + radius < near or depth - radius > far:
        return True
    # Side planes through the eye; signed distance of the centre > radius = outside.
    half = math.radians(fov_degrees) / 2.0
    x, y, z = (float(c) for c in centre_view)
    if abs(y) * math.cos(half) + z * math.sin(half) > radius:
        return True
    if aspect is not None:
        half_x = math.atan(math.tan(half) * aspect)
        if abs(x) * math.cos(half_x) + z * math.sin(half_x) > radius:
            return True
    return False


def _cost(m: np.ndarray, n: np.ndarray) -> np.ndarray:
    return (m + 1.0) * (n + 1.0)


def _m_candidates(lo: int, hi: float) -> np.ndarray:
    """Every integer in [lo, hi] if there are few, else the first _DENSE ones and
    _GEOMETRIC geometrically spaced ones (duplicates are harmless to an argmin,
    so no sort: this runs per object per frame)."""
    hi = max(float(lo), min(hi, 1e12))
    if hi - lo < _DENSE + _GEOMETRIC:
        return np.arange(lo, math.floor(hi) + 1, dtype=np.float64)
    dense = np.arange(lo, lo + _DENSE, dtype=np.float64)
    geometric = np.round(np.geomspace(lo, hi, _GEOMETRIC))
    cand = np.concatenate([dense, geometric])
    return cand[cand <= hi]


def _optimal_grid(a: float, b: float, c: float, tol: float,
                  mmin: int, nmin: int) -> tuple[int, int]:
    """Minimize (M+1)(N+1) subject to a/M² + 2b/(MN) + c/N² ≤ tol (a, b, c in px)."""
    if error_bound_px((a, b, c), mmin, nmin, 8.0) <= tol:
        return mmin, nmin
    if b == 0.0 and c == 0.0:
        return max(mmin, math.ceil(math.sqrt(a / tol))), nmin
    if a == 0.0 and b == 0.0:
        return mmin, max(nmin, math.ceil(math.sqrt(c / tol)))
    # For each M the smallest N is the root of c y² + 2b x y − (tol − a x²) = 0
    # in y = 1/N, x = 1/M (written in the cancellation-free form).
    mlo = max(mmin, math.floor(math.sqrt(a / tol)) + 1)
    square = math.sqrt((a + 2.0 * b + c) / tol) + 1.0     # M = N = square is feasible
    m = _m_candidates(mlo, square * square)
    x = 1.0 / m
    rem = tol - a * x * x
    y = rem / (b * x + np.sqrt(b * b * x * x + c * rem))
    n = np.maximum(nmin, np.ceil(1.0 / y * (1.0 - 1e-12)))
    # Rounding may leave an N one short of feasible.
    n = np.where(error_bound_px((a, b, c), m, n, 8.0) > tol, n + 1.0, n)
    k = int(np.argmin(_cost(m, n)))
    return int(m[k]), int(n[k])


def _clamped_grid(coeffs: tuple[float, float, float], ppu: float, mmin: int, nmin: int,
                  max_vertices: int) -> tuple[int, int]:
    """The grid with the smallest error bound among those with (M+1)(N+1) ≤ max_vertices."""
    mmax = max_vertices // (nmin + 1) - 1
    m = _m_candidates(mmin, float(mmax))
    n = np.floor(max_vertices / (m + 1.0)) - 1.0
    ok = n >= nmin
    m, n = m[ok], n[ok]
    k = int(np.argmin(error_bound_px(coeffs, m, n, ppu)))
    return int(m[k]), int(n[k])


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
    model = np.frombuffer(model_bytes, dtype=np.float64).reshape(4, 4)
    view = np.frombuffer(view_bytes, dtype=np.float64).reshape(4, 4)
    mmin, nmin = surface.min_segments
    if (mmin + 1) * (nmin + 1) > max_vertices:
        raise ValueError(f"max_vertices={max_vertices} is below the minimum "
                         f"{mmin} x {nmin} grid of a {surface.name}")
    centre_w, radius_w = world_bounding_sphere(surface, model)
    centre_v = (view @ np.append(centre_w, 1.0))[:3]
    if _outside_frustum(centre_v, radius_w, fov_degrees, near, far, aspect):
        return TessellationChoice(mmin, nmin, 0.0, 0.0, "outside frustum")

    # Extreme shapes (a tube radius of 1e-308, a huge magnification) can overflow the
    # coefficients or make a normal 0/0: such a surface gets the finest grid allowed.
    with np.errstate(all="ignore"):
        coeffs, g_max = screen_error_coefficients(surface, model, view, fov_degrees, height_px, near, far,
                                                  aspect)
        if g_max == 0.0:
            # No sample lies between the planes, but the bounding sphere reaches in:
            # size the surface as if all of it were at the near plane.
            g_max = (height_px / 2.0) / (math.tan(math.radians(fov_degrees) / 2.0) * near)
            coeffs = tuple(g_max * k for k in chord_error_coefficients(surface, model))
    a, b, c = (0.125 * k for k in coeffs)
    tol = float(tolerance_px)
    # (M+1)(N+1) > sqrt(a/tol), sqrt(c/tol) and 2b/tol: past max_vertices the optimum is
    # clamped anyway, and the optimizer's square roots and ceilings would overflow.
    if not all(math.isfinite(k) for k in (a, b, c, g_max)) or \
            max(a, c) / tol > float(max_vertices) ** 2 or 2.0 * b / tol > max_vertices:
        # A huge stand-in for inf or NaN keeps the clamped grid's trade-off between u and v.
        coeffs = tuple(k if math.isfinite(k) else 1e300 for k in coeffs)
        with np.errstate(all="ignore"):
            m, n = _clamped_grid(coeffs, 1.0, mmin, nmin, max_vertices)
            error = float(error_bound_px(coeffs, m, n, 1.0))
        return TessellationChoice(m, n, error, float(g_max) if math.isfinite(g_max) else 1e300, "clamped")
    m, n = _optimal_grid(a, b, c, tol, mmin, nmin)
    reason = "auto"
    if (m + 1) * (n + 1) > max_vertices:
        m, n = _clamped_grid(coeffs, 1.0, mmin, nmin, max_vertices)
        reason = "clamped"
    return TessellationChoice(m, n, float(error_bound_px(coeffs, m, n, 1.0)), float(g_max), reason)
