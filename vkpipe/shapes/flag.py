"""The flag: a sine wave along u, the one surface the device can also evaluate."""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from ..gpu_layout import VERTEX_FROM_FLAG
from ..limits import MAX_FLAG_K, MAX_SIZE
from .base import TWO_PI, Parameter, Surface, _stack, _uv
from .roots import piece_roots, slab


class Flag(Surface):
    """The seed's flag [u W, v H, D sin(K u + phase)]; r_u × r_v ∝ [−KD cos, 0, W] (+z)."""

    name = "flag"
    # The amplitude, wave number and phase may be zero or negative.
    parameters = {"W": Parameter(2.0, positive=True), "H": Parameter(1.2, positive=True),
                  "D": Parameter(0.1, magnitude=MAX_SIZE), "K": Parameter(10.0, magnitude=MAX_FLAG_K),
                  "phase": Parameter(0.0)}
    closed = False
    orientation = 1
    min_grid = (1, 1)
    # shaders_glsl/flag.glsl, run by this kernel and by the vertex shader.
    device_kernel = "flag.comp"
    vertex_source = VERTEX_FROM_FLAG
    order = 30
    shading_kind = 7              # shaders_glsl/shapes/flag.glsl (flag.glsl's flag_point)

    def sample_counts(self, su, sv):
        # At least 32 samples per wave of sin(K u) so its peaks are not missed.
        return max(su, math.ceil(32.0 * abs(self.K) / TWO_PI) + 1), sv

    def _position(self, u, v):
        return _stack(u * self.W, v * self.H, self.D * np.sin(self.K * u + self.phase))

    def _derivatives(self, u, v):
        zero = 0.0 * u
        ru = _stack(self.W + zero, zero, self.K * self.D * np.cos(self.K * u + self.phase))
        rv = _stack(zero, self.H + zero, zero)
        return ru, rv

    def _second_derivatives(self, u, v):
        zero = 0.0 * u
        ruu = _stack(zero, zero, -self.K * self.K * self.D * np.sin(self.K * u + self.phase))
        return ruu, _stack(zero, zero, zero), _stack(zero, zero, zero)

    def normal(self, u, v):
        # Closed form of normalize(r_u × r_v) = normalize([−K D cos(K u + φ), 0, W]) · H/H:
        # never degenerate (W > 0); the same formula as shaders_glsl/flag.glsl, which the
        # vertex shader evaluates for an animated flag.
        u, v = _uv(u, v)
        slope = -self.K * self.D * np.cos(self.K * u + self.phase)
        inverse_length = 1.0 / np.sqrt(slope * slope + self.W * self.W)
        n = np.empty(u.shape + (3,))
        n[..., 0] = slope * inverse_length
        n[..., 1] = 0.0
        n[..., 2] = self.W * inverse_length
        return n

    def bounding_sphere(self):
        centre = np.array([self.W / 2.0, self.H / 2.0, 0.0])
        return centre, float(math.sqrt((self.W / 2) ** 2 + (self.H / 2) ** 2 + self.D ** 2))

    def device_values(self):
        """shape = (W, H, D, K), motion = (phase, 0, 0, 0): flag.glsl's surface_shape and phase."""
        return (self.W, self.H, self.D, self.K), (self.phase, 0.0, 0.0, 0.0)

    def shading_values(self):
        """(W, H, D, K) and the phase reduced into [−π, π] (in float64: the same surface,
        and float32's sin(K u + phase) keeps its precision for a phase that grows with time)."""
        return (self.W, self.H, self.D, self.K), math.remainder(self.phase, TWO_PI)

    def reference_roots(self, o, d, smin, smax):
        return flag_ray_roots(o, d, smin, smax, self.W, self.H, self.D, self.K, self.phase)

    def reference_geometry(self, q):
        W, H, D, K, phase = self.W, self.H, self.D, self.K, self.phase
        u = q[:, 0] / W
        n = np.stack([-K * D * np.cos(K * u + phase), np.zeros_like(u), np.full_like(u, W)], axis=1)
        return n, np.stack([u, q[:, 1] / H], axis=1)


def flag_ray_roots(o, d, smin, smax, W=2.0, H=1.2, D=0.1, K=10.0, phase=0.0,
                   translate: Sequence[float] = (0.0, 0.0, 0.0)) -> np.ndarray:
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
        s0, s1 = slab(o[:, axis], d[:, axis], lo, hi)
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
