"""The open cylinder about the z axis (no caps)."""
from __future__ import annotations

import math

import numpy as np

from .base import TWO_PI, Parameter, Surface, _stack
from .roots import azimuth, compact, quadratic_pair, within


class Cylinder(Surface):
    """[R cos 2πu, R sin 2πu, (v − ½) height], no caps; r_u × r_v outward."""

    name = "cylinder"
    parameters = {"radius": Parameter(1.0, positive=True), "height": Parameter(2.0, positive=True)}
    closed = False
    orientation = 1
    min_grid = (3, 1)
    order = 50
    shading_kind = 3              # shaders_glsl/shapes/cylinder.glsl

    def _position(self, u, v):
        a = TWO_PI * u
        return _stack(self.radius * np.cos(a), self.radius * np.sin(a), (v - 0.5) * self.height)

    def _derivatives(self, u, v):
        a, zero = TWO_PI * u, 0.0 * u
        ru = (TWO_PI * self.radius) * _stack(-np.sin(a), np.cos(a), zero)
        return ru, _stack(zero, zero, self.height + zero)

    def _second_derivatives(self, u, v):
        a, zero = TWO_PI * u, 0.0 * u
        ruu = (-TWO_PI * TWO_PI * self.radius) * _stack(np.cos(a), np.sin(a), zero)
        z = _stack(zero, zero, zero)
        return ruu, z, z.copy()

    def shading_values(self):
        return (float(self.radius), float(self.height), 0.0, 0.0), 0.0

    def bounding_sphere(self):
        return np.zeros(3), float(math.hypot(self.radius, self.height / 2))

    def reference_bounding_sphere(self):
        # The reference's own arithmetic (numpy's hypot), kept so its images stay the same.
        return np.zeros(3), float(np.hypot(self.radius, self.height / 2))

    def reference_roots(self, o, d, smin, smax):
        radius, height = self.radius, self.height
        a = d[:, 0] ** 2 + d[:, 1] ** 2
        s = quadratic_pair(a, o[:, 0] * d[:, 0] + o[:, 1] * d[:, 1], o[:, 0] ** 2 + o[:, 1] ** 2 - radius ** 2)
        z = o[:, 2:3] + s * d[:, 2:3]
        ok = within(s, smin, smax) & (np.abs(z) <= height / 2)
        return compact(np.where(ok, s, np.nan), 2)

    def reference_geometry(self, q):
        n = np.stack([q[:, 0], q[:, 1], np.zeros(len(q))], axis=1) / self.radius
        return n, np.stack([azimuth(q), q[:, 2] / self.height + 0.5], axis=1)
