"""Automatic tessellation: the coarsest grid whose chord deviation on screen is ≤ tolerance.

The rule (docs/surfaces.md has the full statement):

    e(M, N) = ⅛ (Δu²·A + 2·Δu·Δv·B + Δv²·C) · pixels_per_unit,   Δu = 1/M, Δv = 1/N

with A, B, C the maxima over a sample grid of |n·r_uu|, |n·r_uv|, |n·r_vv|,
the normal components of the WORLD-space second derivatives (the model's
linear part applied, n the world normal). Only the normal component moves
a point off the surface; the tangential part (e.g. r_uv at the sphere's
poles) merely slides it within the surface, which is no chord deviation.
pixels_per_unit = (height_px/2) / (tan(fov/2)·z_min), z_min the nearest
view-space depth of the world bounding sphere, clamped to ≥ near.
(M, N) minimizes the vertex count (M+1)(N+1) subject to e ≤ tolerance.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from .surfaces import Surface

__all__ = ["TessellationChoice", "choose_tessellation", "chord_error_coefficients",
           "world_bounding_sphere", "error_bound_px"]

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
    pixels_per_unit: float        # projected scale used (0 for an object outside the frustum)
    reason: str                   # "auto", "clamped" or "outside frustum"


def world_bounding_sphere(surface: Surface, model: np.ndarray) -> tuple[np.ndarray, float]:
    """World (centre, radius): the model sphere scaled by the largest singular value."""
    centre, radius = surface.bounding_sphere()
    model = np.asarray(model, dtype=np.float64)
    centre_w = model[:3, :3] @ centre + model[:3, 3]
    return centre_w, float(radius * np.linalg.norm(model[:3, :3], 2))


def chord_error_coefficients(surface: Surface, model: np.ndarray) -> tuple[float, float, float]:
    """(A, B, C): max over a grid of |n·r_uu|, |n·r_uv|, |n·r_vv| in world space."""
    linear = np.array(model, dtype=np.float64)[:3, :3]
    return _coefficients(surface, linear.tobytes())


@functools.lru_cache(maxsize=256)
def _coefficients(surface: Surface, linear_bytes: bytes) -> tuple[float, float, float]:
    # Cached: a scene re-rendered with the same objects asks again every frame.
    linear = np.frombuffer(linear_bytes, dtype=np.float64).reshape(3, 3)
    su, sv = surface.sample_counts(_SAMPLES_U, _SAMPLES_V)
    u, v = np.meshgrid(np.linspace(0.0, 1.0, su), np.linspace(0.0, 1.0, sv))
    n = surface.normal(u, v) @ np.linalg.inv(linear)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    coeffs = []
    for d2 in surface.second_derivatives(u, v):
        coeffs.append(float(np.max(np.abs(np.sum((d2 @ linear.T) * n, axis=-1)))))
    return coeffs[0], coeffs[1], coeffs[2]


def error_bound_px(coeffs: tuple[float, float, float], m: float, n: float,
                   pixels_per_unit: float) -> float:
    """e(m, n) = ⅛(A/m² + 2B/(mn) + C/n²)·pixels_per_unit."""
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
    hi = max(float(lo), min(hi, 1e12))
    dense = np.arange(lo, lo + _DENSE, dtype=np.float64)
    geometric = np.round(np.geomspace(lo, hi, _GEOMETRIC))
    cand = np.unique(np.concatenate([dense, geometric]))
    return cand[cand <= max(hi, lo)]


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
    """
    if not tolerance_px > 0.0:
        raise ValueError(f"tolerance must be > 0 pixels, got {tolerance_px}")
    mmin, nmin = surface.min_segments
    if (mmin + 1) * (nmin + 1) > max_vertices:
        raise ValueError(f"max_vertices={max_vertices} is below the minimum "
                         f"{mmin} x {nmin} grid of a {surface.name}")
    centre_w, radius_w = world_bounding_sphere(surface, model)
    centre_v = (np.asarray(view, dtype=np.float64) @ np.append(centre_w, 1.0))[:3]
    if _outside_frustum(centre_v, radius_w, fov_degrees, near, far, aspect):
        return TessellationChoice(mmin, nmin, 0.0, 0.0, "outside frustum")

    # An object reaching through the near plane is sized as if at the near plane:
    # nothing closer than that is drawn.
    z_min = max(-float(centre_v[2]) - radius_w, near)
    ppu = (height_px / 2.0) / (math.tan(math.radians(fov_degrees) / 2.0) * z_min)
    coeffs = chord_error_coefficients(surface, model)
    a, b, c = (0.125 * ppu * k for k in coeffs)
    m, n = _optimal_grid(a, b, c, float(tolerance_px), mmin, nmin)
    reason = "auto"
    if (m + 1) * (n + 1) > max_vertices:
        m, n = _clamped_grid(coeffs, ppu, mmin, nmin, max_vertices)
        reason = "clamped"
    return TessellationChoice(m, n, float(error_bound_px(coeffs, m, n, ppu)), float(ppu), reason)
