"""The cone: the cylinder tapered to a point, open at its base."""
from __future__ import annotations

import math

import numpy as np

from .base import TWO_PI, Parameter, Surface, _stack, _uv
from .roots import azimuth, compact, real_quadratic, within


class Cone(Surface):
    """[R (1 − v) cos 2πu, R (1 − v) sin 2πu, (v − ½) height], open base; r_u × r_v outward.

    The cylinder tapered to a point: axis z, base circle of radius R at
    z = −height/2 (v = 0, no cap), apex at z = +height/2 (v = 1). At the apex
    r_u = 0 and r_u × r_v vanishes; the normal there is the limit along each
    generator, which is the same as everywhere on that generator:
    normalize([h cos 2πu, h sin 2πu, R]). The apex vertices are duplicated
    per u, each with its own generator's normal (a cone has no single normal
    at its tip).
    """

    name = "cone"
    parameters = {"radius": Parameter(1.0, positive=True), "height": Parameter(2.0, positive=True)}
    closed = False
    orientation = 1
    min_grid = (3, 1)
    order = 70
    shading_kind = 4              # shaders_glsl/shapes/cone.glsl

    def _position(self, u, v):
        a, rho = TWO_PI * u, self.radius * (1.0 - v)
        return _stack(rho * np.cos(a), rho * np.sin(a), (v - 0.5) * self.height)

    def _derivatives(self, u, v):
        a, R = TWO_PI * u, self.radius
        ca, sa = np.cos(a), np.sin(a)
        ru = (TWO_PI * R) * (1.0 - v)[..., None] * _stack(-sa, ca, 0.0 * u)
        rv = _stack(-R * ca, -R * sa, self.height + 0.0 * u)
        return ru, rv

    def _second_derivatives(self, u, v):
        a, R, zero = TWO_PI * u, self.radius, 0.0 * u
        ca, sa = np.cos(a), np.sin(a)
        ruu = (-TWO_PI * TWO_PI * R) * (1.0 - v)[..., None] * _stack(ca, sa, zero)
        ruv = (TWO_PI * R) * _stack(sa, -ca, zero)
        return ruu, ruv, _stack(zero, zero, zero)

    def normal(self, u, v):
        # r_u × r_v = 2πR(1 − v)·[h cos 2πu, h sin 2πu, R]: the direction does not
        # depend on v, so this is exact everywhere and the limit at the apex.
        u, v = _uv(u, v)
        a = TWO_PI * u
        h, R = self.height, self.radius
        return _stack(h * np.cos(a), h * np.sin(a), R + 0.0 * v) / math.hypot(h, R)

    def shading_values(self):
        return (float(self.radius), float(self.height), 0.0, 0.0), 0.0

    def bounding_sphere(self):
        # The smallest sphere through the base circle and the apex, centred on
        # the axis at z = c: R² + (c + h/2)² = (h/2 − c)² gives c = −R²/(2h).
        # A flat cone (R ≥ h) fits in the base circle's own sphere instead.
        R, h = self.radius, self.height
        if R >= h:
            return np.array([0.0, 0.0, -h / 2.0]), float(R)
        c = -R * R / (2.0 * h)
        return np.array([0.0, 0.0, c]), float(h / 2.0 - c)

    def reference_bounding_sphere(self):
        # The reference's own (looser) sphere about the origin through the base
        # circle, kept so its images stay the same.
        return np.zeros(3), float(np.hypot(self.radius, self.height / 2))

    def reference_roots(self, o, d, smin, smax):
        """The quadric x² + y² = (R/2 − k z)², k = R/h, cut to |z| <= h/2 (the other
        nappe lies above the apex). Closed form, with the cancellation-free quadratic
        (a ray along a generator makes the leading coefficient 0)."""
        radius, height = self.radius, self.height
        k = radius / height
        a0 = radius / 2 - k * o[:, 2]
        qa = d[:, 0] ** 2 + d[:, 1] ** 2 - (k * d[:, 2]) ** 2
        qb = 2.0 * (o[:, 0] * d[:, 0] + o[:, 1] * d[:, 1] + a0 * k * d[:, 2])
        qc = o[:, 0] ** 2 + o[:, 1] ** 2 - a0 * a0
        s = real_quadratic(qa, qb, qc)
        z = o[:, 2:3] + s * d[:, 2:3]
        ok = within(s, smin, smax) & (np.abs(z) <= height / 2)
        return compact(np.where(ok, s, np.nan), 2)

    def reference_geometry(self, q):
        """Outward normal [h cos 2πu, h sin 2πu, R] (the same along each generator) and (u, v)."""
        radius, height = self.radius, self.height
        rho = np.hypot(q[:, 0], q[:, 1])
        with np.errstate(divide="ignore", invalid="ignore"):
            c, s = np.where(rho > 0, q[:, 0] / rho, 1.0), np.where(rho > 0, q[:, 1] / rho, 0.0)
        n = np.stack([height * c, height * s, np.full(len(q), radius)], axis=1)
        return n, np.stack([azimuth(q), q[:, 2] / height + 0.5], axis=1)
