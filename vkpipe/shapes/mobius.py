"""The Möbius band: a strip given half a turn while going once around a circle."""
from __future__ import annotations

import numpy as np

from .base import PI, TWO_PI, Parameter, Surface, _stack
from .roots import ball_span, compact, inner_breaks, piece_roots, real_quadratic


class Mobius(Surface):
    """Möbius band: [(R + s cos πu) cos 2πu, (R + s cos πu) sin 2πu, s sin πu], s = (v − ½)·width.

    The centre line is the circle of radius R in the xy plane; the straight
    segment across the strip (length ``width``) turns half a turn about the
    tangent while going once around, so the edge v = 1 at u = 1 meets v = 0
    at u = 0. The band is not orientable: orientation is +1 (r_u × r_v) and
    the normal flips across the seam u = 0 ≡ 1.
    """

    name = "mobius"
    parameters = {"radius": Parameter(1.0, positive=True), "width": Parameter(0.4, positive=True)}
    closed = False
    orientation = 1
    min_grid = (3, 1)
    order = 60
    shading_kind = 6              # shaders_glsl/shapes/mobius.glsl

    def _parts(self, u, v):
        a, c = TWO_PI * u, PI * u
        s = (v - 0.5) * self.width
        return a, c, s, self.radius + s * np.cos(c)

    def _position(self, u, v):
        a, c, s, rho = self._parts(u, v)
        return _stack(rho * np.cos(a), rho * np.sin(a), s * np.sin(c))

    def _derivatives(self, u, v):
        a, c, s, rho = self._parts(u, v)
        ca, sa, cc, sc = np.cos(a), np.sin(a), np.cos(c), np.sin(c)
        w = self.width
        rho_u, rho_v = -PI * s * sc, w * cc
        ru = _stack(rho_u * ca - TWO_PI * rho * sa, rho_u * sa + TWO_PI * rho * ca, PI * s * cc)
        rv = _stack(rho_v * ca, rho_v * sa, w * sc)
        return ru, rv

    def _second_derivatives(self, u, v):
        a, c, s, rho = self._parts(u, v)
        ca, sa, cc, sc = np.cos(a), np.sin(a), np.cos(c), np.sin(c)
        w = self.width
        rho_u, rho_v = -PI * s * sc, w * cc
        rho_uu, rho_uv = -PI * PI * s * cc, -PI * w * sc
        k = TWO_PI * TWO_PI
        ruu = _stack(rho_uu * ca - 2 * TWO_PI * rho_u * sa - k * rho * ca,
                     rho_uu * sa + 2 * TWO_PI * rho_u * ca - k * rho * sa,
                     -PI * PI * s * sc)
        ruv = _stack(rho_uv * ca - TWO_PI * rho_v * sa,
                     rho_uv * sa + TWO_PI * rho_v * ca,
                     PI * w * cc)
        # s is linear in v and rho linear in s, so r is linear in v.
        rvv = _stack(0.0 * u, 0.0 * u, 0.0 * u)
        return ruu, ruv, rvv

    def shading_values(self):
        return (float(self.radius), float(self.width), 0.0, 0.0), 0.0

    def bounding_sphere(self):
        # |r|² = R² + 2Rs cos πu + s², largest at |s| = width/2, cos πu = ±1.
        return np.zeros(3), float(self.radius + self.width / 2)

    def reference_roots(self, o, d, smin, smax):
        """All (<= 3) hits of the Möbius band of docs/surfaces.md (s = (v − ½)·width).

        The band lies on the cubic surface F = y (x² + y² + z² − R²) − 2 z (x² + y²)
        − 2 R x z = 0 (eliminate u from r(u, s); F also holds the rest of each
        ruling and the z axis). On the ray q0 + τ d (q0 the closest approach to the
        origin) F is a cubic in τ; its derivative's roots (closed form) cut the
        span inside the bounding sphere |q| <= R + width/2 into monotone pieces,
        each solved by bracketed Newton. A root is a hit iff the point lies on
        the band: residual off its ruling ~0 and |s| <= width/2.
        """
        R, w = float(self.radius), float(self.width)
        s0, ta, tb, live = ball_span(o, d, smin, smax, (R + 0.5 * w) * (1.0 + 1e-9))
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

        crit = real_quadratic(3.0 * c3, 2.0 * c2, c1)
        breaks = np.sort(np.concatenate([ta[:, None], inner_breaks(crit, ta, tb), tb[:, None]], axis=1), axis=1)
        tau = compact(piece_roots(f, breaks, live, df=df), 3)
        s = tau + s0[:, None]
        rows, j = np.nonzero(np.isfinite(s))
        q = o[rows] + s[rows, j, None] * d[rows]
        _, band_s, res = mobius_coords(q, R)
        on_band = (res <= 1e-7 * (R + w)) & (np.abs(band_s) <= 0.5 * w * (1.0 + 1e-12))
        keep = np.zeros(s.shape, bool)
        keep[rows, j] = on_band
        return compact(np.where(keep, s, np.nan), 3)

    def reference_geometry(self, q):
        """Normal r_u × r_v (orientation +1, so it flips across the seam u = 0 ≡ 1) and (u, v)."""
        R, w = self.radius, self.width
        u, s, _ = mobius_coords(q, R)
        phi, th = np.pi * u, 2 * np.pi * u
        cp, sp, ct, st = np.cos(phi), np.sin(phi), np.cos(th), np.sin(th)
        rho = R + s * cp
        rho_u = -np.pi * s * sp
        ru = np.stack([rho_u * ct - 2 * np.pi * rho * st, rho_u * st + 2 * np.pi * rho * ct,
                       np.pi * s * cp], axis=1)
        rv = w * np.stack([cp * ct, cp * st, sp], axis=1)
        return np.cross(ru, rv), np.stack([u, s / w + 0.5], axis=1)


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
