"""The plane: a width × height rectangle in the xz plane, facing +y."""
from __future__ import annotations

import math

import numpy as np

from .base import Parameter, Surface, _stack, _uv
from .roots import within


class Plane(Surface):
    """[(u − ½) width, 0, (½ − v) height]; r_u × r_v = +y·width·height."""

    name = "plane"
    parameters = {"width": Parameter(2.0, positive=True), "height": Parameter(2.0, positive=True)}
    closed = False
    orientation = 1
    min_grid = (1, 1)
    order = 40
    shading_kind = 5              # shaders_glsl/shapes/plane.glsl

    def _position(self, u, v):
        return _stack((u - 0.5) * self.width, 0.0 * u, (0.5 - v) * self.height)

    def _derivatives(self, u, v):
        zero = 0.0 * u
        return _stack(self.width + zero, zero, zero), _stack(zero, zero, -self.height + zero)

    def _second_derivatives(self, u, v):
        z = _stack(0.0 * u, 0.0 * u, 0.0 * u)
        return z, z.copy(), z.copy()

    def normal(self, u, v):
        u, _ = _uv(u, v)
        return _stack(0.0 * u, 1.0 + 0.0 * u, 0.0 * u)

    def shading_values(self):
        return (float(self.width), float(self.height), 0.0, 0.0), 0.0

    def bounding_sphere(self):
        return np.zeros(3), float(math.hypot(self.width / 2, self.height / 2))

    def reference_bounding_sphere(self):
        # The reference's own arithmetic (numpy's hypot), kept so its images stay the same.
        return np.zeros(3), float(np.hypot(self.width / 2, self.height / 2))

    def reference_roots(self, o, d, smin, smax):
        width, height = self.width, self.height
        with np.errstate(divide="ignore", invalid="ignore"):
            s = (-o[:, 1] / d[:, 1])[:, None]
            q = o[:, None, :] + s[..., None] * d[:, None, :]
            u, v = q[..., 0] / width + 0.5, 0.5 - q[..., 2] / height
        ok = within(s, smin, smax) & (u >= 0) & (u <= 1) & (v >= 0) & (v <= 1)
        return np.where(ok, s, np.nan)

    def reference_geometry(self, q):
        n = np.broadcast_to([0.0, 1.0, 0.0], q.shape).copy()
        return n, np.stack([q[:, 0] / self.width + 0.5, 0.5 - q[:, 2] / self.height], axis=1)
