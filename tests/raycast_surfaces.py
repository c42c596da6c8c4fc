"""Surfaces of the reference ray caster: model transforms and exact ray
intersections that return EVERY hit along a ray (needed for transparency).

Written from the scene contract only (no vkpipe imports). A world ray
o + t d is taken to model space with the inverse of M = T·R·S without
renormalizing, so the ray parameter t is the same in both spaces; normals go
back with the inverse transpose. In model space each surface is solved on the
unit-speed ray q(s) = o' + s d' (s = t |d'|) by a method that cannot miss a
root: closed form (sphere, cylinder, plane) or a split into monotone pieces
found exactly, each bisected to double precision (torus, flag).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

Vec = Sequence[float]

# Contract parameters and their defaults, per surface.
SURFACE_DEFAULTS: dict[str, dict[str, float]] = {
    "sphere": {"radius": 1.0},
    "torus": {"R": 1.0, "r": 0.3},
    "flag": {"W": 2.0, "H": 1.2, "D": 0.1, "K": 10.0, "phase": 0.0},
    "plane": {"width": 2.0, "height": 2.0},
    "cylinder": {"radius": 1.0, "height": 2.0},
}
CLOSED = {"sphere", "torus"}

BISECT_STEPS = 80  # an interval <= 40 halved 80 times is far below 1e-12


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
                live: np.ndarray, steps: int = BISECT_STEPS) -> np.ndarray:
    """All roots of f on rows whose sorted `breaks` (N,M) cut it into monotone pieces.

    f(t, rows) evaluates row `rows[i]` at t[i]. A piece holds a root iff f
    changes sign strictly across it (bisected) or f is exactly 0 at a break.
    Returns (N, 2M-1) roots sorted per row, duplicates removed, NaN-padded.
    """
    N, M = breaks.shape
    fb = f(breaks.ravel(), np.repeat(np.arange(N), M)).reshape(N, M)
    fa_, fb_ = fb[:, :-1], fb[:, 1:]
    change = live[:, None] & (np.sign(fa_) * np.sign(fb_) < 0)
    rows, k = np.nonzero(change)
    a, b, fa = breaks[rows, k], breaks[rows, k + 1], fa_[rows, k]
    for _ in range(steps):
        m = 0.5 * (a + b)
        fm = f(m, rows)
        same = np.sign(fm) == np.sign(fa)
        a, fa = np.where(same, m, a), np.where(same, fm, fa)
        b = np.where(same, b, m)
    roots = np.full((N, 2 * M - 1), np.nan)
    roots[rows, k] = 0.5 * (a + b)
    roots[:, M - 1:] = np.where(live[:, None] & (fb == 0), breaks, np.nan)
    roots = np.sort(roots, axis=1)  # NaN last
    dup = np.zeros_like(roots, bool)
    dup[:, 1:] = roots[:, 1:] == roots[:, :-1]
    roots[dup] = np.nan
    return np.sort(roots, axis=1)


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


def roots_sphere(o, d, smin, smax, radius=1.0):
    s = _quadratic_pair(np.ones(len(o)), np.sum(o * d, axis=1), np.sum(o * o, axis=1) - radius ** 2)
    return np.where(_in(s, smin, smax), s, np.nan)


def roots_cylinder(o, d, smin, smax, radius=1.0, height=2.0):
    a = d[:, 0] ** 2 + d[:, 1] ** 2
    s = _quadratic_pair(a, o[:, 0] * d[:, 0] + o[:, 1] * d[:, 1], o[:, 0] ** 2 + o[:, 1] ** 2 - radius ** 2)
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
    """All (<= 4) roots of f = (|q|^2 + R^2 - r^2)^2 - 4 R^2 (x^2 + y^2) on the ray.

    f is a quartic in s (|d| = 1). f'' is a quadratic with closed-form roots
    s = -b +- sqrt((b^2 - c + 2 R^2 e) / 3) (b = o.d, c = |o|^2 + R^2 - r^2,
    e = dx^2 + dy^2); they cut the span into pieces where f' is monotone, so
    bisection finds every root of f'; those cut it into pieces where f is
    monotone, and bisection finds every root of f. The span is the ray inside
    the bounding sphere |q| <= R + r (f >= 0 on it), clipped to [smin, smax].
    """
    b = np.sum(o * d, axis=1)
    rho = (R + r) * (1.0 + 1e-9)
    disc = b * b - (np.sum(o * o, axis=1) - rho * rho)
    sq = np.sqrt(np.maximum(disc, 0.0))
    ta, tb = np.maximum(smin, -b - sq), np.minimum(smax, -b + sq)
    live = (disc > 0) & (ta < tb)
    ta, tb = np.where(live, ta, 0.0), np.where(live, tb, 0.0)
    c = np.sum(o * o, axis=1) + R * R - r * r
    e = d[:, 0] ** 2 + d[:, 1] ** 2

    def parts(s, rows):
        q = o[rows] + s[:, None] * d[rows]
        return q, np.sum(q * q, axis=1) + R * R - r * r

    def f(s, rows):
        q, g = parts(s, rows)
        return g * g - 4 * R * R * (q[:, 0] ** 2 + q[:, 1] ** 2)

    def df(s, rows):
        q, g = parts(s, rows)
        dr = d[rows]
        return 4 * g * (s + b[rows]) - 8 * R * R * (q[:, 0] * dr[:, 0] + q[:, 1] * dr[:, 1])

    def inner(x):  # candidate breaks strictly inside (ta, tb), else tb
        return np.where(np.isfinite(x) & (x > ta[:, None]) & (x < tb[:, None]), x, tb[:, None])

    w = np.sqrt(np.maximum(b * b - c + 2 * R * R * e, 0.0) / 3.0)
    s2 = np.stack([-b - w, -b + w], axis=1)
    br1 = np.sort(np.concatenate([ta[:, None], inner(s2), tb[:, None]], axis=1), axis=1)
    s1 = piece_roots(df, br1, live)
    br2 = np.sort(np.concatenate([ta[:, None], inner(s1), tb[:, None]], axis=1), axis=1)
    return _compact(piece_roots(f, br2, live), 4)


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
    roots = piece_roots(f, breaks, live)
    width = max(1, int(np.isfinite(roots).sum(axis=1).max(initial=0)))
    return roots[:, :width]


def roots_flag(o, d, smin, smax, W=2.0, H=1.2, D=0.1, K=10.0, phase=0.0):
    return flag_roots(o, d, smin, smax, W, H, D, K, phase)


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


ROOTS = {"sphere": roots_sphere, "torus": roots_torus, "cylinder": roots_cylinder,
         "plane": roots_plane, "flag": roots_flag}
GEOMETRY = {"sphere": geom_sphere, "torus": geom_torus, "cylinder": geom_cylinder,
            "plane": geom_plane, "flag": geom_flag}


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
    s = ROOTS[surface](om, dn, tmin * L, tmax * L, **p)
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
