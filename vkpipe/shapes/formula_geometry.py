"""What a formula surface computes from its exact derivatives: the limit normal at
degenerate points, the checks of a sampled grid, the enclosed volume, the bounds.

Kept apart from ``formula.py`` (the shape and its input) so that each stays short;
every function takes the surface's jets (vkpipe.formulas.Derivatives, one per
coordinate) or a callable that evaluates them, and works on whole arrays.
"""
from __future__ import annotations

import math
from typing import Callable, Sequence

import numpy as np

# Relative size below which |r_u × r_v| counts as vanished (base.Surface uses the same).
DEGENERATE = 1e-10
# Parameter steps of the last resort of the limit normal: the cross product at points
# stepped into the square, the smallest step that gives a non-degenerate one.
NUDGES = (1e-6, 1e-4, 1e-3, 1e-2, 0.1)
# A closed surface enclosing less than this fraction of its area × radius has no outside.
MIN_VOLUME = 1e-9


def cross(a: Sequence, b: Sequence) -> list:
    """a × b of vectors given as three components (arrays that broadcast together)."""
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def dot(a: Sequence, b: Sequence):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _usable(c: Sequence, scale2) -> np.ndarray:
    """Where the vector c (components) is finite and not vanishing relative to scale2."""
    length2 = dot(c, c)
    with np.errstate(invalid="ignore", over="ignore"):
        return np.isfinite(length2) & np.isfinite(scale2) & (length2 > DEGENERATE * DEGENERATE * scale2) \
            & (scale2 > 0)


def _unit(c: Sequence, sign: float) -> np.ndarray:
    c = np.stack(np.broadcast_arrays(*c), axis=-1)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        return sign * c / np.sqrt(np.einsum("...k,...k->...", c, c))[..., None]


def limit_normals(jets2: Callable, jets1: Callable, u: np.ndarray, v: np.ndarray,
                  orientation: int) -> np.ndarray:
    """The unit normal at points (u, v) (1-D) where orientation · r_u × r_v vanishes or
    is not finite: its limit from inside the square.

    With s_u = +1 for u < ½ else −1 (toward the middle; s_v likewise), the cross product
    c = r_u × r_v near the point is c + h (c_u δu + c_v δv) + O(h²), where
    c_u = r_uu × r_v + r_u × r_uv and c_v = r_uv × r_v + r_u × r_vv are exact (second
    derivatives). Where c = 0 the limit along the direction (δu, δv) is therefore the
    direction of c_u δu + c_v δv, tried for (0, s_v) (a pole or apex row), then (s_u, 0)
    (a collapsing column), then (s_u, s_v). Where that term vanishes too (a pinch of
    higher order, an infinite derivative), c itself is taken at the nearest point
    stepped into the square by one of NUDGES, in the same three directions. What is
    left (a point amid a degenerate patch wider than the largest step) gets +z·orientation
    so that no normal is NaN or zero."""
    n = np.full(u.shape + (3,), np.nan)
    todo = np.ones(u.shape, dtype=bool)
    su, sv = np.where(u < 0.5, 1.0, -1.0), np.where(v < 0.5, 1.0, -1.0)
    jets = jets2(u, v)
    ru, rv = [j.u for j in jets], [j.v for j in jets]
    ruu, ruv, rvv = [j.uu for j in jets], [j.uv for j in jets], [j.vv for j in jets]
    with np.errstate(all="ignore"):
        cu = [a + b for a, b in zip(cross(ruu, rv), cross(ru, ruv))]
        cv = [a + b for a, b in zip(cross(ruv, rv), cross(ru, rvv))]
        norm = [np.sqrt(dot(x, x)) for x in (ru, rv, ruu, ruv, rvv)]
        scale2 = ((norm[2] + norm[3]) * norm[1] + norm[0] * (norm[3] + norm[4])) ** 2
        for du, dv in ((0.0, sv), (su, 0.0), (su, sv)):
            term = [du * a + dv * b for a, b in zip(cu, cv)]
            ok = todo & _usable(term, scale2)
            if ok.any():
                n[ok] = _unit([np.broadcast_to(t, u.shape)[ok] for t in term], orientation)
                todo &= ~ok
    for h in NUDGES:
        for du, dv in ((0.0, sv), (su, 0.0), (su, sv)):
            if not todo.any():
                return n
            index = np.nonzero(todo)[0]
            un = np.clip(u[index] + h * np.broadcast_to(du, u.shape)[index], 0.0, 1.0)
            vn = np.clip(v[index] + h * np.broadcast_to(dv, v.shape)[index], 0.0, 1.0)
            jets = jets1(un, vn)
            with np.errstate(all="ignore"):
                c = cross([j.u for j in jets], [j.v for j in jets])
                scale2 = dot([j.u for j in jets], [j.u for j in jets]) * dot([j.v for j in jets],
                                                                               [j.v for j in jets])
                ok = _usable(c, scale2)
            if ok.any():
                n[index[ok]] = _unit([np.broadcast_to(x, un.shape)[ok] for x in c], orientation)
                todo[index[ok]] = False
    n[todo] = (0.0, 0.0, float(orientation))
    return n


def unit_normals(jets: Sequence, orientation: int) -> tuple[list, np.ndarray]:
    """orientation · r_u × r_v normalized, as three component arrays of the broadcast
    shape, and where it is degenerate (vanishing or not finite; those entries are junk)."""
    ru, rv = [j.u for j in jets], [j.v for j in jets]
    with np.errstate(all="ignore"):
        c = cross(ru, rv)
        length2 = dot(c, c)
        scale2 = dot(ru, ru) * dot(rv, rv)
        bad = ~(length2 > (DEGENERATE * DEGENERATE) * scale2) | ~(scale2 > 0) | ~np.isfinite(length2)
        inverse = orientation / np.sqrt(length2)
        return [x * inverse for x in c], np.asarray(bad)


def degenerate(jets: Sequence) -> np.ndarray:
    """Where r_u × r_v vanishes (relative to |r_u||r_v|) or is not finite."""
    ru, rv = [j.u for j in jets], [j.v for j in jets]
    with np.errstate(all="ignore"):
        c = cross(ru, rv)
        length2, scale2 = dot(c, c), dot(ru, ru) * dot(rv, rv)
        return np.asarray(~(length2 > (DEGENERATE * DEGENERATE) * scale2) | ~(scale2 > 0)
                          | ~np.isfinite(length2))


def signed_volume(points: Sequence, jets: Sequence, weights: np.ndarray) -> tuple[float, float]:
    """(V, A): the volume ∮ r·n dA / 3 the surface encloses, with n dA = r_u × r_v du dv
    (the divergence theorem), and its area, by the quadrature ``weights`` on the grid
    (points where a derivative is not finite are left out)."""
    with np.errstate(all="ignore"):
        c = cross([j.u for j in jets], [j.v for j in jets])
        integrand, density = dot(points, c), np.sqrt(dot(c, c))
        keep = np.isfinite(integrand) & np.isfinite(density)
    volume = float(np.sum(np.where(keep, integrand, 0.0) * weights)) / 3.0
    area = float(np.sum(np.where(keep, density, 0.0) * weights))
    return volume, area


def _largest(components: Sequence) -> float:
    """A bound of |a| over the grid from each component's largest finite magnitude."""
    return math.sqrt(sum(float(np.max(np.abs(a), where=np.isfinite(a), initial=0.0)) ** 2
                         for a in components))


def bounding_sphere(points: Sequence, ru: Sequence, rv: Sequence, du: float, dv: float
                    ) -> tuple[np.ndarray, float]:
    """A sphere holding the whole surface from its values ``points`` (three components
    that broadcast to the grid) on a grid of steps (du, dv) and the derivatives there:
    every point of a grid cell is within |r_u| du/2 + |r_v| dv/2 of a corner; the margin
    takes the largest sampled |r_u|, |r_v| (bounded by their components' maxima) and
    doubles it for their growth between samples."""
    lo = np.array([float(np.min(x)) for x in points])
    hi = np.array([float(np.max(x)) for x in points])
    centre = (lo + hi) / 2.0
    reach = math.sqrt(float(np.max(sum((x - c) ** 2 for x, c in zip(points, centre)))))
    return centre, reach + _largest(ru) * du + _largest(rv) * dv


def oscillation_samples(profile: np.ndarray, axis: int, per_wave: int) -> int:
    """Samples along ``axis`` of ``profile`` (second-derivative components on a probe
    grid) for ``per_wave`` samples per oscillation: a wave is two sign changes of a
    component minus its mean, the most of any row, component or derivative."""
    centred = profile - profile.mean(axis=axis, keepdims=True)
    signs = np.signbit(centred)
    changes = np.count_nonzero(np.diff(signs, axis=axis), axis=axis)
    return int(per_wave * (int(changes.max(initial=0)) + 1) / 2) + 1
