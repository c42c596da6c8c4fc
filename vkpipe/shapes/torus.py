"""The torus about the z axis: centre circle of radius R, tube of radius r."""
from __future__ import annotations

import numpy as np

from .base import TWO_PI, Parameter, Surface, _stack
from .roots import azimuth, ball_span, compact, inner_breaks, piece_roots


class Torus(Surface):
    """[(R + r cos 2πv) cos 2πu, (R + r cos 2πv) sin 2πu, r sin 2πv]; r_u × r_v outward."""

    name = "torus"
    parameters = {"R": Parameter(1.0, positive=True), "r": Parameter(0.3, positive=True)}
    closed = True
    orientation = 1
    min_grid = (3, 3)
    order = 20
    shading_kind = 2              # shaders_glsl/shapes/torus.glsl

    def _position(self, u, v):
        a, b = TWO_PI * u, TWO_PI * v
        rho = self.R + self.r * np.cos(b)
        return _stack(rho * np.cos(a), rho * np.sin(a), self.r * np.sin(b))

    def _derivatives(self, u, v):
        a, b = TWO_PI * u, TWO_PI * v
        ca, sa, cb, sb = np.cos(a), np.sin(a), np.cos(b), np.sin(b)
        rho = self.R + self.r * cb
        ru = TWO_PI * _stack(-rho * sa, rho * ca, 0.0 * u)
        rv = (TWO_PI * self.r) * _stack(-sb * ca, -sb * sa, cb)
        return ru, rv

    def _second_derivatives(self, u, v):
        a, b = TWO_PI * u, TWO_PI * v
        ca, sa, cb, sb = np.cos(a), np.sin(a), np.cos(b), np.sin(b)
        rho, zero, k = self.R + self.r * cb, 0.0 * u, TWO_PI * TWO_PI
        ruu = -k * _stack(rho * ca, rho * sa, zero)
        ruv = (k * self.r) * _stack(sb * sa, -sb * ca, zero)
        rvv = (-k * self.r) * _stack(cb * ca, cb * sa, sb)
        return ruu, ruv, rvv

    def shading_values(self):
        return (float(self.R), float(self.r), 0.0, 0.0), 0.0

    def bounding_sphere(self):
        return np.zeros(3), float(self.R + self.r)

    def reference_roots(self, o, d, smin, smax):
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
        R, r = self.R, self.r
        s0, ta, tb, live = ball_span(o, d, smin, smax, (R + r) * (1.0 + 1e-9))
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
        br1 = np.sort(np.concatenate([ta[:, None], inner_breaks(np.stack([-w, w], 1), ta, tb),
                                      tb[:, None]], axis=1), axis=1)
        t1 = piece_roots(df, br1, live, df=ddf)
        br2 = np.sort(np.concatenate([ta[:, None], inner_breaks(t1, ta, tb), tb[:, None]], axis=1), axis=1)
        return compact(piece_roots(f, br2, live, df=df), 4) + s0[:, None]

    def reference_geometry(self, q):
        R = self.R
        rxy = np.hypot(q[:, 0], q[:, 1])
        centre = np.stack([R * q[:, 0] / rxy, R * q[:, 1] / rxy, np.zeros(len(q))], axis=1)
        n = q - centre  # from the tube's centre circle: (cos u cos v, sin u cos v, sin v) r
        v = np.mod(np.arctan2(q[:, 2], rxy - R) / (2 * np.pi), 1.0)
        return n, np.stack([azimuth(q), v], axis=1)
