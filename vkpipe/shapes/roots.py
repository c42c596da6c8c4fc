"""Exact root finding for the shapes' reference intersectors.

Every shape's ``reference_roots`` solves its ray equation by a method that
cannot miss a root: closed form (sphere, cylinder, cone, plane), or a split of
the span into pieces on which the function is monotone, found in closed form,
each piece then solved by bracketed Newton iteration that falls back to
bisection (torus: a quartic, flag: z − D sin(K u), Möbius band: a cubic).
Every root is converged to |Δs| ≤ 1e-15·(1 + |s|) (or bisected to a bracket
that narrow). Roots are returned as (N, K) arrays, sorted per ray, NaN-padded.
"""
from __future__ import annotations

from typing import Callable

import numpy as np

__all__ = ["piece_roots", "bracketed_newton", "compact", "slab", "within", "quadratic_pair",
           "real_quadratic", "inner_breaks", "ball_span", "azimuth"]

BISECT_STEPS = 80  # an interval <= 40 halved 80 times is far below 1e-12
NEWTON_STEPS = 100  # cap for the bracketed Newton iteration (bisection steps included)
NEWTON_TOL = 1e-15  # relative step (or bracket) size at which a root counts as converged


def piece_roots(f: Callable[[np.ndarray, np.ndarray], np.ndarray], breaks: np.ndarray,
                live: np.ndarray, steps: int = BISECT_STEPS,
                df: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None) -> np.ndarray:
    """All roots of f on rows whose sorted `breaks` (N,M) cut it into monotone pieces.

    f(t, rows) evaluates row `rows[i]` at t[i]. A piece holds a root iff f
    changes sign strictly across it (then solved) or f is exactly 0 at a break.
    Without `df` each root is bisected `steps` times; with the derivative
    `df` it is found by bracketed Newton iteration (:func:`bracketed_newton`).
    Returns (N, 2M-1) roots sorted per row, duplicates removed, NaN-padded.
    """
    N, M = breaks.shape
    fb = f(breaks.ravel(), np.repeat(np.arange(N), M)).reshape(N, M)
    fa_, fb_ = fb[:, :-1], fb[:, 1:]
    change = live[:, None] & (np.sign(fa_) * np.sign(fb_) < 0)
    rows, k = np.nonzero(change)
    a, b, fa = breaks[rows, k], breaks[rows, k + 1], fa_[rows, k]
    if df is not None:
        root = bracketed_newton(f, df, rows, a, b, fa)
    else:
        for _ in range(steps):
            m = 0.5 * (a + b)
            fm = f(m, rows)
            same = np.sign(fm) == np.sign(fa)
            a, fa = np.where(same, m, a), np.where(same, fm, fa)
            b = np.where(same, b, m)
        root = 0.5 * (a + b)
    roots = np.full((N, 2 * M - 1), np.nan)
    roots[rows, k] = root
    roots[:, M - 1:] = np.where(live[:, None] & (fb == 0), breaks, np.nan)
    roots = np.sort(roots, axis=1)  # NaN last
    dup = np.zeros_like(roots, bool)
    dup[:, 1:] = roots[:, 1:] == roots[:, :-1]
    roots[dup] = np.nan
    return np.sort(roots, axis=1)


def bracketed_newton(f, df, rows: np.ndarray, a: np.ndarray, b: np.ndarray, fa: np.ndarray,
                     steps: int = NEWTON_STEPS, tol: float = NEWTON_TOL) -> np.ndarray:
    """The root in each bracket [a, b] (f(a), f(b) of opposite signs, f monotone on it).

    Each step evaluates f and f' at the iterate, shrinks the bracket to the
    side that keeps the sign change, and takes the Newton step if it lands
    strictly inside the new bracket, else the bracket's midpoint; so it can
    never leave the piece, and converges at least as fast as bisection (in
    practice quadratically, 4-8 steps). A row is done when f is exactly 0, the
    step is below tol·(1 + |x|), or the bracket is that narrow.
    """
    a, b, fa = a.copy(), b.copy(), fa.copy()
    x = 0.5 * (a + b)
    out = x.copy()
    active = np.arange(len(rows))
    for _ in range(steps):
        if not active.size:
            break
        xa, aa, ba, fa_a = x[active], a[active], b[active], fa[active]
        r = rows[active]
        fx = f(xa, r)
        same = np.sign(fx) == np.sign(fa_a)
        aa = np.where(same, xa, aa)
        fa_a = np.where(same, fx, fa_a)
        ba = np.where(same, ba, xa)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            xn = xa - fx / df(xa, r)
        newton = np.isfinite(xn) & (xn > aa) & (xn < ba)
        xn = np.where(newton, xn, 0.5 * (aa + ba))
        scale = tol * (1.0 + np.abs(xa))
        exact = fx == 0
        done = exact | (np.abs(xn - xa) <= scale) | (ba - aa <= scale)
        out[active] = np.where(exact, xa, xn)
        x[active], a[active], b[active], fa[active] = xn, aa, ba, fa_a
        active = active[~done]
    return out


def compact(roots: np.ndarray, width: int) -> np.ndarray:
    """The ``width`` smallest roots per row (NaN last), NaN-padded to that width."""
    out = np.sort(roots, axis=1)[:, :width]
    if out.shape[1] < width:
        out = np.concatenate([out, np.full((out.shape[0], width - out.shape[1]), np.nan)], axis=1)
    return out


def slab(a: np.ndarray, b: np.ndarray, lo: float, hi: float) -> tuple[np.ndarray, np.ndarray]:
    """t interval where lo <= a + b t <= hi (empty interval as (inf, -inf))."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t0, t1 = (lo - a) / b, (hi - a) / b
    inside = (a >= lo) & (a <= hi)
    par = b == 0
    return (np.where(par, np.where(inside, -np.inf, np.inf), np.minimum(t0, t1)),
            np.where(par, np.where(inside, np.inf, -np.inf), np.maximum(t0, t1)))


def within(s: np.ndarray, smin: np.ndarray, smax: np.ndarray) -> np.ndarray:
    """Which roots s (N, K) are finite and within their row's [smin, smax]."""
    return np.isfinite(s) & (s >= smin[:, None]) & (s <= smax[:, None])


def quadratic_pair(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Real roots of a s^2 + 2 b s + c (a > 0 where valid), (N, 2), NaN if none."""
    disc = b * b - a * c
    ok = (disc >= 0) & (a > 0)
    sq = np.sqrt(np.where(ok, disc, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.stack([(-b - sq) / a, (-b + sq) / a], axis=1)
    return np.where(ok[:, None], s, np.nan)


def real_quadratic(A: np.ndarray, B: np.ndarray, C: np.ndarray) -> np.ndarray:
    """Real roots of A x² + B x + C (A may be 0), (N, 2), NaN where none; cancellation-free."""
    disc = B * B - 4.0 * A * C
    ok = disc >= 0
    sq = np.sqrt(np.where(ok, disc, 0.0))
    q = -0.5 * (B + np.where(B >= 0, sq, -sq))
    with np.errstate(divide="ignore", invalid="ignore"):
        r1, r2 = q / A, C / q
    out = np.stack([r1, r2], axis=1)
    return np.where(ok[:, None] & np.isfinite(out), out, np.nan)


def inner_breaks(x: np.ndarray, ta: np.ndarray, tb: np.ndarray) -> np.ndarray:
    """Candidate breaks (N, K) strictly inside (ta, tb), others moved to tb."""
    return np.where(np.isfinite(x) & (x > ta[:, None]) & (x < tb[:, None]), x, tb[:, None])


def ball_span(o, d, smin, smax, radius, centre=(0.0, 0.0, 0.0)):
    """(s0, ta, tb, live): the unit ray o + (s0 + τ) d crosses the ball for τ in [ta, tb]
    (clipped to [smin, smax]); s0 = the ray's closest approach to the centre."""
    oc = o - np.asarray(centre, float)
    b = np.sum(oc * d, axis=1)
    q0 = oc - b[:, None] * d
    half2 = radius * radius - np.sum(q0 * q0, axis=1)
    half = np.sqrt(np.maximum(half2, 0.0))
    s0 = -b
    ta, tb = np.maximum(smin - s0, -half), np.minimum(smax - s0, half)
    live = (half2 > 0) & (ta < tb)
    return s0, np.where(live, ta, 0.0), np.where(live, tb, 0.0), live


def azimuth(q: np.ndarray) -> np.ndarray:
    """u = atan2(y, x) / 2π in [0, 1) of points q (M, 3)."""
    return np.mod(np.arctan2(q[:, 1], q[:, 0]) / (2 * np.pi), 1.0)
