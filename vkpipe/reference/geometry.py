"""Surfaces of the reference ray caster: model transforms and exact ray
intersections that return EVERY hit along a ray (needed for transparency).

Written from the scene contract only: it imports nothing from vkpipe's
surfaces, transforms, tessellation or renderer, so agreement between the two
is evidence rather than a tautology. A world ray o + t d is taken to model
space with the inverse of M = T·R·S without renormalizing, so the ray
parameter t is the same in both spaces; normals go back with the inverse
transpose. In model space each surface is solved on the unit-speed ray
q(s) = o' + s d' (s = t |d'|) by a method that cannot miss a root: closed form
(sphere, cylinder, cone, plane), or a split of the span into pieces on which the
function is monotone, found in closed form, each piece then solved by
bracketed Newton iteration that falls back to bisection (torus: a quartic,
flag: z − D sin(K u), Möbius band: a cubic). Rays that miss a surface's
bounding sphere are dropped before any root finding.

Accuracy: every root is converged to |Δs| ≤ 1e-15·(1 + |s|) (or bisected to a
bracket that narrow); hit points, normals and (u, v) are then evaluated in
closed form in float64, so the geometry is exact far below 1/255 of a pixel's
colour (tests/test_reference.py measures it).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

# The contract's parameter table is data, not rasterizer code: sharing it keeps
# the reference independent of vkpipe.surfaces while the two cannot drift apart.
from ..scene import CLOSED_SURFACES, SURFACE_PARAMETERS

SURFACE_DEFAULTS = SURFACE_PARAMETERS
CLOSED = CLOSED_SURFACES        # used by raycast.py's cull defaults

Vec = Sequence[float]

BISECT_STEPS = 80  # an interval <= 40 halved 80 times is far below 1e-12
NEWTON_STEPS = 100  # cap for the bracketed Newton iteration (bisection steps included)
NEWTON_TOL = 1e-15  # relative step (or bracket) size at which a root counts as converged


def _normalize(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.divide(v, n, out=np.zeros_like(v, dtype=np.float64), where=n > 0)


# --------------------------------------------------------------------------
# Transforms (own helpers, independent of vkpipe.transforms)

def rotation_matrix(axis: Vec, angle_deg: float) -> np.ndarray:
    """Right-handed rotation by angle_deg about axis (Rodrigues), 3x3."""
    k = np.asarray(axis, float)
    nk = np.linalg.norm(k)
    if not nk > 0:
        raise ValueError("rotation axis must be non-zero")
    k = k / nk
    th = np.radians(angle_deg)
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.cos(th) * np.eye(3) + np.sin(th) * kx + (1.0 - np.cos(th)) * np.outer(k, k)


def _scale3(scale: float | Vec) -> np.ndarray:
    s = np.broadcast_to(np.asarray(scale, float), (3,)).copy()
    if np.any(s == 0) or not np.all(np.isfinite(s)):
        raise ValueError(f"scale must be finite and non-zero, got {s}")
    return s


def model_matrix(scale: float | Vec = 1.0, rotate: tuple[Vec, float] = ((0.0, 1.0, 0.0), 0.0),
                 translate: Vec = (0.0, 0.0, 0.0)) -> np.ndarray:
    """M = T · R · S as a 4x4 matrix (column vectors)."""
    m = np.eye(4)
    m[:3, :3] = rotation_matrix(*rotate) @ np.diag(_scale3(scale))
    m[:3, 3] = np.asarray(translate, float)
    return m


@dataclass(frozen=True)
class Transform:
    """p_world = linear @ p_model + offset, with inverse = linear^-1 in closed form."""
    linear: np.ndarray
    inverse: np.ndarray
    offset: np.ndarray

    @staticmethod
    def from_srt(scale: float | Vec = 1.0, rotate: tuple[Vec, float] = ((0.0, 1.0, 0.0), 0.0),
                 translate: Vec = (0.0, 0.0, 0.0)) -> "Transform":
        s, rot = _scale3(scale), rotation_matrix(*rotate)
        # (R S)^-1 = S^-1 R^T: exact, no general matrix inversion.
        return Transform(rot @ np.diag(s), np.diag(1.0 / s) @ rot.T, np.asarray(translate, float))

    @staticmethod
    def identity() -> "Transform":
        return Transform(np.eye(3), np.eye(3), np.zeros(3))

    def ray_to_model(self, o: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rows o, d in world -> model; d is NOT renormalized (same t)."""
        return (o - self.offset) @ self.inverse.T, d @ self.inverse.T

    def point_to_world(self, q: np.ndarray) -> np.ndarray:
        return q @ self.linear.T + self.offset

    def normal_to_world(self, n: np.ndarray) -> np.ndarray:
        """Unit world normal from a model normal: inverse transpose of M."""
        return _normalize(n @ self.inverse)


# --------------------------------------------------------------------------
# Root finding on monotone pieces (shared by the flag and the torus)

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


def _compact(roots: np.ndarray, width: int) -> np.ndarray:
    out = np.sort(roots, axis=1)[:, :width]
    if out.shape[1] < width:
        out = np.concatenate([out, np.full((out.shape[0], width - out.shape[1]), np.nan)], axis=1)
    return out


def _slab(a: np.ndarray, b: np.ndarray, lo: float, hi: float) -> tuple[np.ndarray, np.ndarray]:
    """t interval where lo <= a + b t <= hi (empty interval as (inf, -inf))."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t0, t1 = (lo - a) / b, (hi - a) / b
    inside = (a >= lo) & (a <= hi)
    par = b == 0
    return (np.where(par, np.where(inside, -np.inf, np.inf), np.minimum(t0, t1)),
            np.where(par, np.where(inside, np.inf, -np.inf), np.maximum(t0, t1)))


# --------------------------------------------------------------------------
# Model-space roots: s (N, K) sorted, NaN-padded, within [smin, smax]

def _in(s: np.ndarray, smin: np.ndarray, smax: np.ndarray) -> np.ndarray:
    return np.isfinite(s) & (s >= smin[:, None]) & (s <= smax[:, None])


def _quadratic_pair(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Real roots of a s^2 + 2 b s + c (a > 0 where valid), (N, 2), NaN if none."""
    disc = b * b - a * c
    ok = (disc >= 0) & (a > 0)
    sq = np.sqrt(np.where(ok, disc, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.stack([(-b - sq) / a, (-b + sq) / a], axis=1)
    return np.where(ok[:, None], s, np.nan)


def _real_quadratic(A: np.ndarray, B: np.ndarray, C: np.ndarray) -> np.ndarray:
    """Real roots of A x² + B x + C (A may be 0), (N, 2), NaN where none; cancellation-free."""
    disc = B * B - 4.0 * A * C
    ok = disc >= 0
    sq = np.sqrt(np.where(ok, disc, 0.0))
    q = -0.5 * (B + np.where(B >= 0, sq, -sq))
    with np.errstate(divide="ignore", invalid="ignore"):
        r1, r2 = q / A, C / q
    out = np.stack([r1, r2], axis=1)
    return np.where(ok[:, None] & np.isfinite(out), out, np.nan)


def _inner_breaks(x: np.ndarray, ta: np.ndarray, tb: np.ndarray) -> np.ndarray:
    """Candidate breaks (N, K) strictly inside (ta, tb), others moved to tb."""
    return np.where(np.isfinite(x) & (x > ta[:, None]) & (x < tb[:, None]), x, tb[:, None])


def _ball_span(o, d, smin, smax, radius, centre=(0.0, 0.0, 0.0)):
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


def roots_sphere(o, d, smin, smax, radius=1.0):
    s = _quadratic_pair(np.ones(len(o)), np.sum(o * d, axis=1), np.sum(o * o, axis=1) - radius ** 2)
    return np.where(_in(s, smin, smax), s, np.nan)


def roots_cylinder(o, d, smin, smax, radius=1.0, height=2.0):
    a = d[:, 0] ** 2 + d[:, 1] ** 2
    s = _quadratic_pair(a, o[:, 0] * d[:, 0] + o[:, 1] * d[:, 1], o[:, 0] ** 2 + o[:, 1] ** 2 - radius ** 2)
    z = o[:, 2:3] + s * d[:, 2:3]
    ok = _in(s, smin, smax) & (np.abs(z) <= height / 2)
    return _compact(np.where(ok, s, np.nan), 2)


def roots_cone(o, d, smin, smax, radius=1.0, height=2.0):
    """The cone r(u, v) = [R (1 − v) cos 2πu, R (1 − v) sin 2πu, (v − ½) h]: the quadric
    x² + y² = (R/2 − k z)², k = R/h, cut to |z| <= h/2 (the other nappe lies above
    the apex). Closed form, with the cancellation-free quadratic (a ray along a
    generator makes the leading coefficient 0)."""
    k = radius / height
    a0 = radius / 2 - k * o[:, 2]
    qa = d[:, 0] ** 2 + d[:, 1] ** 2 - (k * d[:, 2]) ** 2
    qb = 2.0 * (o[:, 0] * d[:, 0] + o[:, 1] * d[:, 1] + a0 * k * d[:, 2])
    qc = o[:, 0] ** 2 + o[:, 1] ** 2 - a0 * a0
    s = _real_quadratic(qa, qb, qc)
    z = o[:, 2:3] + s * d[:, 2:3]
    ok = _in(s, smin, smax) & (np.abs(z) <= height / 2)
    return _compact(np.where(ok, s, np.nan), 2)


def roots_plane(o, d, smin, smax, width=2.0, height=2.0):
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (-o[:, 1] / d[:, 1])[:, None]
        q = o[:, None, :] + s[..., None] * d[:, None, :]
        u, v = q[..., 0] / width + 0.5, 0.5 - q[..., 2] / height
    ok = _in(s, smin, smax) & (u >= 0) & (u <= 1) & (v >= 0) & (v <= 1)
    return np.where(ok, s, np.nan)


def roots_torus(o, d, smin, smax, R=1.0, r=0.3):
    """All (<= 4) roots of f = (|q|² + R² − r²)² − 4 R² (x² + y²) on the ray.

    With s = s0 + τ (s0 the closest approach of the ray to the centre, so
    q0 = q(s0) ⊥ d and |q|² = |q0|² + τ²) f is the depressed quartic
    τ⁴ + p τ² + k τ + c, p = 2 g − 4R² e, k = −8 R² (q0x dx + q0y dy),
    c = g² − 4 R² (q0x² + q0y²), g = |q0|² + R² − r², e = dx² + dy². f'' =
    12 τ² + 2p has closed-form roots; they cut the span into pieces where f'
    is monotone, so each holds at most one root of f' (found by bracketed
    Newton with f''); those cut the span into pieces where f is monotone, and
    bracketed Newton with f' finds every root of f. The span is the ray inside
    the bounding sphere |q| <= R + r (f >= 0 outside it), clipped to [smin, smax].
    """
    s0, ta, tb, live = _ball_span(o, d, smin, smax, (R + r) * (1.0 + 1e-9))
    q0 = o + s0[:, None] * d
    g = np.sum(q0 * q0, axis=1) + R * R - r * r
    e = d[:, 0] ** 2 + d[:, 1] ** 2
    p = 2.0 * g - 4.0 * R * R * e
    k = -8.0 * R * R * (q0[:, 0] * d[:, 0] + q0[:, 1] * d[:, 1])
    c = g * g - 4.0 * R * R * (q0[:, 0] ** 2 + q0[:, 1] ** 2)

    def f(t, rows):
        t2 = t * t
        return (t2 + p[rows]) * t2 + k[rows] * t + c[rows]

    def df(t, rows):
        return (4.0 * t * t + 2.0 * p[rows]) * t + k[rows]

    def ddf(t, rows):
        return 12.0 * t * t + 2.0 * p[rows]

    w = np.sqrt(np.maximum(-p, 0.0) / 6.0)
    br1 = np.sort(np.concatenate([ta[:, None], _inner_breaks(np.stack([-w, w], 1), ta, tb),
                                  tb[:, None]], axis=1), axis=1)
    t1 = piece_roots(df, br1, live, df=ddf)
    br2 = np.sort(np.concatenate([ta[:, None], _inner_breaks(t1, ta, tb), tb[:, None]], axis=1), axis=1)
    return _compact(piece_roots(f, br2, live, df=df), 4) + s0[:, None]


def flag_roots(o, d, smin, smax, W=2.0, H=1.2, D=0.1, K=10.0, phase=0.0,
               translate: Vec = (0.0, 0.0, 0.0)) -> np.ndarray:
    """All roots in [smin, smax] of the flag r(u,v) = [uW, vH, D sin(Ku + phase)] + translate.

    Along a ray x and z are linear in t, so a hit is a root of
    f(t) = z(t) - tz - D sin(theta(t)), theta = K (x(t) - tx)/W + phase, also
    linear in t. The span (u, v in [0, 1]) is split at the critical points of
    f (cos theta = dz/(D theta')), found in closed form: f is monotone between
    them, so each piece holds at most one root and none can be missed.
    Works for any (non-unit too) d. Returns (N, K') sorted, NaN-padded.
    """
    tx, ty, tz = (float(x) for x in translate)
    ta, tb = np.asarray(smin, float).copy(), np.asarray(smax, float).copy()
    for axis, lo, hi in ((0, tx, tx + W), (1, ty, ty + H)):  # u and v in [0, 1]
        s0, s1 = _slab(o[:, axis], d[:, axis], lo, hi)
        ta, tb = np.maximum(ta, s0), np.minimum(tb, s1)
    live = np.isfinite(ta) & np.isfinite(tb) & (ta <= tb)
    ta, tb = np.where(live, ta, 0.0), np.where(live, tb, 0.0)

    th0 = K * (o[:, 0] - tx) / W + phase
    th1 = K * d[:, 0] / W

    def f(t, rows):
        return o[rows, 2] + t * d[rows, 2] - tz - D * np.sin(th0[rows] + th1[rows] * t)

    def df(t, rows):
        return d[rows, 2] - D * th1[rows] * np.cos(th0[rows] + th1[rows] * t)

    # Critical points theta* = +-acos(c) + 2 pi n, for the few n that can lie in
    # the theta span, which is at most |K| because u spans at most [0, 1].
    with np.errstate(divide="ignore", invalid="ignore"):
        c = d[:, 2] / (D * th1)
    has_crit = live & np.isfinite(c) & (np.abs(c) <= 1)
    alpha = np.arccos(np.clip(np.nan_to_num(c), -1.0, 1.0))
    th_lo = np.minimum(th0 + th1 * ta, th0 + th1 * tb)
    n0 = np.floor((th_lo - np.pi) / (2 * np.pi))
    ns = n0[:, None] + np.arange(int(np.ceil(abs(K) / (2 * np.pi))) + 3)[None, :]
    cand = np.concatenate([alpha[:, None] + 2 * np.pi * ns, -alpha[:, None] + 2 * np.pi * ns], axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        tc = (cand - th0[:, None]) / th1[:, None]
    keep = has_crit[:, None] & (tc > ta[:, None]) & (tc < tb[:, None])
    breaks = np.sort(np.concatenate([ta[:, None], np.where(keep, tc, tb[:, None]), tb[:, None]], axis=1), axis=1)
    roots = piece_roots(f, breaks, live, df=df)
    width = max(1, int(np.isfinite(roots).sum(axis=1).max(initial=0)))
    return roots[:, :width]


def roots_flag(o, d, smin, smax, W=2.0, H=1.2, D=0.1, K=10.0, phase=0.0):
    return flag_roots(o, d, smin, smax, W, H, D, K, phase)


def mobius_coords(q: np.ndarray, R: float = 1.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(u in [0, 1), s, residual) of points q (M,3) on or near the ruled surface
    r(u, s) = [(R + s cos πu) cos 2πu, (R + s cos πu) sin 2πu, s sin πu].

    The azimuth θ of q fixes 2πu up to the sign of R + s cos πu, so φ = πu is
    θ/2 or θ/2 + π/2 (mod π); for each, s is the projection of q − (R, 0) in
    the half plane of azimuth 2φ onto the ruling (cos φ, sin φ) and the
    residual the distance off it. The candidate with the smaller residual
    wins; (φ + π, −s) is the same point, which brings φ into [0, π).
    """
    theta = np.arctan2(q[:, 1], q[:, 0])
    best = None
    for phi in (0.5 * theta, 0.5 * theta + 0.5 * np.pi):
        rho = q[:, 0] * np.cos(2 * phi) + q[:, 1] * np.sin(2 * phi)
        cp, sp = np.cos(phi), np.sin(phi)
        s = (rho - R) * cp + q[:, 2] * sp
        res = np.abs(q[:, 2] * cp - (rho - R) * sp)
        if best is None:
            best = [phi, s, res]
        else:
            take = res < best[2]
            best = [np.where(take, phi, best[0]), np.where(take, s, best[1]), np.minimum(res, best[2])]
    phi, s, res = best
    wrap = phi < 0
    phi, s = np.where(wrap, phi + np.pi, phi), np.where(wrap, -s, s)
    wrap = phi >= np.pi
    phi, s = np.where(wrap, phi - np.pi, phi), np.where(wrap, -s, s)
    return phi / np.pi, s, res


def roots_mobius(o, d, smin, smax, radius=1.0, width=0.4):
    """All (<= 3) hits of the Möbius band of docs/surfaces.md (s = (v − ½)·width).

    The band lies on the cubic surface F = y (x² + y² + z² − R²) − 2 z (x² + y²)
    − 2 R x z = 0 (eliminate u from r(u, s); F also holds the rest of each
    ruling and the z axis). On the ray q0 + τ d (q0 the closest approach to the
    origin) F is a cubic in τ; its derivative's roots (closed form) cut the
    span inside the bounding sphere |q| <= R + width/2 into monotone pieces,
    each solved by bracketed Newton. A root is a hit iff the point lies on
    the band: residual off its ruling ~0 and |s| <= width/2.
    """
    R, w = float(radius), float(width)
    s0, ta, tb, live = _ball_span(o, d, smin, smax, (R + 0.5 * w) * (1.0 + 1e-9))
    q0 = o + s0[:, None] * d
    x0, y0, z0 = q0[:, 0], q0[:, 1], q0[:, 2]
    dx, dy, dz = d[:, 0], d[:, 1], d[:, 2]
    e = dx * dx + dy * dy
    k = x0 * dx + y0 * dy
    h = x0 * x0 + y0 * y0
    a0 = np.sum(q0 * q0, axis=1) - R * R
    c3 = dy - 2.0 * dz * e
    c2 = y0 - 2.0 * (z0 * e + 2.0 * k * dz) - 2.0 * R * dx * dz
    c1 = dy * a0 - 2.0 * (2.0 * k * z0 + h * dz) - 2.0 * R * (x0 * dz + z0 * dx)
    c0 = y0 * a0 - 2.0 * z0 * h - 2.0 * R * x0 * z0

    def f(t, rows):
        return ((c3[rows] * t + c2[rows]) * t + c1[rows]) * t + c0[rows]

    def df(t, rows):
        return (3.0 * c3[rows] * t + 2.0 * c2[rows]) * t + c1[rows]

    crit = _real_quadratic(3.0 * c3, 2.0 * c2, c1)
    breaks = np.sort(np.concatenate([ta[:, None], _inner_breaks(crit, ta, tb), tb[:, None]], axis=1), axis=1)
    tau = _compact(piece_roots(f, breaks, live, df=df), 3)
    s = tau + s0[:, None]
    rows, j = np.nonzero(np.isfinite(s))
    q = o[rows] + s[rows, j, None] * d[rows]
    _, band_s, res = mobius_coords(q, R)
    on_band = (res <= 1e-7 * (R + w)) & (np.abs(band_s) <= 0.5 * w * (1.0 + 1e-12))
    keep = np.zeros(s.shape, bool)
    keep[rows, j] = on_band
    return _compact(np.where(keep, s, np.nan), 3)


# --------------------------------------------------------------------------
# Model-space geometry at hit points q (M,3): oriented normal (r_u x r_v
# direction; outward on closed surfaces) and texture coordinates (u, v)

def _azimuth(q: np.ndarray) -> np.ndarray:
    return np.mod(np.arctan2(q[:, 1], q[:, 0]) / (2 * np.pi), 1.0)


def geom_sphere(q, radius=1.0):
    v = np.arccos(np.clip(q[:, 2] / radius, -1.0, 1.0)) / np.pi
    return q / radius, np.stack([_azimuth(q), v], axis=1)


def geom_torus(q, R=1.0, r=0.3):
    rxy = np.hypot(q[:, 0], q[:, 1])
    centre = np.stack([R * q[:, 0] / rxy, R * q[:, 1] / rxy, np.zeros(len(q))], axis=1)
    n = q - centre  # from the tube's centre circle: (cos u cos v, sin u cos v, sin v) r
    v = np.mod(np.arctan2(q[:, 2], rxy - R) / (2 * np.pi), 1.0)
    return n, np.stack([_azimuth(q), v], axis=1)


def geom_cylinder(q, radius=1.0, height=2.0):
    n = np.stack([q[:, 0], q[:, 1], np.zeros(len(q))], axis=1) / radius
    return n, np.stack([_azimuth(q), q[:, 2] / height + 0.5], axis=1)


def geom_plane(q, width=2.0, height=2.0):
    n = np.broadcast_to([0.0, 1.0, 0.0], q.shape).copy()
    return n, np.stack([q[:, 0] / width + 0.5, 0.5 - q[:, 2] / height], axis=1)


def geom_flag(q, W=2.0, H=1.2, D=0.1, K=10.0, phase=0.0):
    u = q[:, 0] / W
    n = np.stack([-K * D * np.cos(K * u + phase), np.zeros_like(u), np.full_like(u, W)], axis=1)
    return n, np.stack([u, q[:, 1] / H], axis=1)


def geom_cone(q, radius=1.0, height=2.0):
    """Outward normal [h cos 2πu, h sin 2πu, R] (the same along each generator) and (u, v)."""
    rho = np.hypot(q[:, 0], q[:, 1])
    with np.errstate(divide="ignore", invalid="ignore"):
        c, s = np.where(rho > 0, q[:, 0] / rho, 1.0), np.where(rho > 0, q[:, 1] / rho, 0.0)
    n = np.stack([height * c, height * s, np.full(len(q), radius)], axis=1)
    return n, np.stack([_azimuth(q), q[:, 2] / height + 0.5], axis=1)


def geom_mobius(q, radius=1.0, width=0.4):
    """Normal r_u × r_v (orientation +1, so it flips across the seam u = 0 ≡ 1) and (u, v)."""
    R, w = radius, width
    u, s, _ = mobius_coords(q, R)
    phi, th = np.pi * u, 2 * np.pi * u
    cp, sp, ct, st = np.cos(phi), np.sin(phi), np.cos(th), np.sin(th)
    rho = R + s * cp
    rho_u = -np.pi * s * sp
    ru = np.stack([rho_u * ct - 2 * np.pi * rho * st, rho_u * st + 2 * np.pi * rho * ct,
                   np.pi * s * cp], axis=1)
    rv = w * np.stack([cp * ct, cp * st, sp], axis=1)
    return np.cross(ru, rv), np.stack([u, s / w + 0.5], axis=1)


ROOTS = {"sphere": roots_sphere, "torus": roots_torus, "cylinder": roots_cylinder,
         "plane": roots_plane, "flag": roots_flag, "mobius": roots_mobius, "cone": roots_cone}
GEOMETRY = {"sphere": geom_sphere, "torus": geom_torus, "cylinder": geom_cylinder,
            "plane": geom_plane, "flag": geom_flag, "mobius": geom_mobius, "cone": geom_cone}


def bounding_sphere(surface: str, params: dict | None = None) -> tuple[np.ndarray, float]:
    """Model-space (centre, radius) of a sphere that contains the whole surface."""
    p = surface_params(surface, params)
    if surface == "sphere":
        return np.zeros(3), p["radius"]
    if surface == "torus":
        return np.zeros(3), p["R"] + p["r"]
    if surface == "flag":
        return (np.array([p["W"] / 2, p["H"] / 2, 0.0]),
                float(np.sqrt((p["W"] / 2) ** 2 + (p["H"] / 2) ** 2 + p["D"] ** 2)))
    if surface == "plane":
        return np.zeros(3), float(np.hypot(p["width"] / 2, p["height"] / 2))
    if surface in ("cylinder", "cone"):
        return np.zeros(3), float(np.hypot(p["radius"], p["height"] / 2))
    return np.zeros(3), p["radius"] + p["width"] / 2      # mobius


def surface_params(surface: str, params: dict | None) -> dict[str, float]:
    if surface not in SURFACE_DEFAULTS:
        raise ValueError(f"unknown surface {surface!r}; known: {sorted(SURFACE_DEFAULTS)}")
    p = dict(SURFACE_DEFAULTS[surface])
    for k, v in (params or {}).items():
        if k not in p:
            raise ValueError(f"{surface} has no parameter {k!r}; known: {sorted(p)}")
        p[k] = float(v)
    return p


@dataclass
class Hits:
    """Every hit of N rays, K slots per ray (slot j of a ray: its j-th hit by t).

    t (N,K) NaN where no hit; p (N,K,3) world points; n (N,K,3) unit world
    oriented normals; uv (N,K,2); front (N,K): n . (eye - p) > 0.
    Unused slots hold NaN (t, p, n, uv) and False (front).
    """
    t: np.ndarray
    p: np.ndarray
    n: np.ndarray
    uv: np.ndarray
    front: np.ndarray

    @property
    def valid(self) -> np.ndarray:
        return np.isfinite(self.t)

    def keep(self, sel: np.ndarray) -> "Hits":
        """The hits where sel (N,K) is True, the others emptied (slots not re-sorted)."""
        sel = sel & self.valid
        nan = np.nan
        return Hits(np.where(sel, self.t, nan), np.where(sel[..., None], self.p, nan),
                    np.where(sel[..., None], self.n, nan), np.where(sel[..., None], self.uv, nan),
                    self.front & sel)


def intersect_surface(surface: str, params: dict | None, o: np.ndarray, d: np.ndarray,
                      tmin: np.ndarray, tmax: np.ndarray, transform: Transform | None = None,
                      eye: Vec | None = None) -> Hits:
    """All hits with t in [tmin, tmax] of world rays o + t d (N,3) on a transformed surface.

    `eye` decides front/back (n . (eye - p) > 0); default: each ray's origin.
    """
    p = surface_params(surface, params)
    tr = transform or Transform.identity()
    o, d = np.asarray(o, float), np.asarray(d, float)
    tmin, tmax = np.asarray(tmin, float), np.asarray(tmax, float)
    om, dm = tr.ray_to_model(o, d)
    L = np.linalg.norm(dm, axis=1)
    dn = dm / L[:, None]
    # Only rays that cross the bounding sphere within [tmin, tmax] can hit.
    centre, radius = bounding_sphere(surface, p)
    _, _, _, near = _ball_span(om, dn, tmin * L, tmax * L, radius * (1.0 + 1e-9) + 1e-12, centre)
    live = np.nonzero(near)[0]
    s_live = ROOTS[surface](om[live], dn[live], tmin[live] * L[live], tmax[live] * L[live], **p)
    s = np.full((len(o), max(1, s_live.shape[1])), np.nan)
    s[live, :s_live.shape[1]] = s_live
    t = s / L[:, None]
    ok = np.isfinite(t) & (t >= tmin[:, None]) & (t <= tmax[:, None])
    t = np.where(ok, t, np.nan)
    N, K = t.shape
    pw = np.full((N, K, 3), np.nan)
    nw = np.full((N, K, 3), np.nan)
    uv = np.full((N, K, 2), np.nan)
    rows, k = np.nonzero(ok)
    q = om[rows] + s[rows, k, None] * dn[rows]
    nm, uv[rows, k] = GEOMETRY[surface](q, **p)
    nw[rows, k] = tr.normal_to_world(nm)
    pw[rows, k] = o[rows] + t[rows, k, None] * d[rows]
    e = o[rows] if eye is None else np.asarray(eye, float)
    front = np.zeros((N, K), bool)
    front[rows, k] = np.sum(nw[rows, k] * (e - pw[rows, k]), axis=1) > 0
    return Hits(t, pw, nw, uv, front)
