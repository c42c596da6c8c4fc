"""The sphere of radius R about the origin."""
from __future__ import annotations

import numpy as np

from .base import PI, TWO_PI, Parameter, Surface, _stack, _uv
from .roots import azimuth, quadratic_pair, within


class Sphere(Surface):
    """R [cos 2πu sin πv, sin 2πu sin πv, cos πv]; r_u × r_v points inward."""

    name = "sphere"
    parameters = {"radius": Parameter(1.0, positive=True)}
    closed = True
    orientation = -1
    min_grid = (3, 2)
    order = 10
    shading_kind = 1              # shaders_glsl/shapes/sphere.glsl

    def _position(self, u, v):
        a, b = TWO_PI * u, PI * v
        return self.radius * _stack(np.cos(a) * np.sin(b), np.sin(a) * np.sin(b), np.cos(b))

    def _derivatives(self, u, v):
        a, b = TWO_PI * u, PI * v
        ca, sa, cb, sb = np.cos(a), np.sin(a), np.cos(b), np.sin(b)
        R = self.radius
        ru = (TWO_PI * R) * _stack(-sa * sb, ca * sb, 0.0 * u)
        rv = (PI * R) * _stack(ca * cb, sa * cb, -sb)
        return ru, rv

    def _second_derivatives(self, u, v):
        a, b = TWO_PI * u, PI * v
        ca, sa, cb, sb = np.cos(a), np.sin(a), np.cos(b), np.sin(b)
        R, zero = self.radius, 0.0 * u
        ruu = (-TWO_PI * TWO_PI * R) * _stack(ca * sb, sa * sb, zero)
        ruv = (TWO_PI * PI * R) * _stack(-sa * cb, ca * cb, zero)
        rvv = (-PI * PI * R) * _stack(ca * sb, sa * sb, cb)
        return ruu, ruv, rvv

    def normal(self, u, v):
        # −(r_u × r_v) ∝ sin(πv)·r, so the outward normal is r/R, poles included.
        u, v = _uv(u, v)
        a, b = TWO_PI * u, PI * v
        return _stack(np.cos(a) * np.sin(b), np.sin(a) * np.sin(b), np.cos(b))

    def bounding_sphere(self):
        return np.zeros(3), float(self.radius)

    def shading_values(self):
        return (float(self.radius), 0.0, 0.0, 0.0), 0.0

    def reference_roots(self, o, d, smin, smax):
        s = quadratic_pair(np.ones(len(o)), np.sum(o * d, axis=1), np.sum(o * o, axis=1) - self.radius ** 2)
        return np.where(within(s, smin, smax), s, np.nan)

    def reference_geometry(self, q):
        radius = self.radius
        v = np.arccos(np.clip(q[:, 2] / radius, -1.0, 1.0)) / np.pi
        return q / radius, np.stack([azimuth(q), v], axis=1)
