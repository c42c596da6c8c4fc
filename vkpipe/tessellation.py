"""Automatic tessellation: the coarsest grid whose chord deviation on screen is ≤ tolerance.

The rule (docs/accuracy.md has the full statement and its measurements):

    e(M, N) = ⅛ (Δu²·A + 2·Δu·Δv·B + Δv²·C),   Δu = 1/M, Δv = 1/N

with A, B, C the maxima over a sample grid of the surface of

    |n·r_uu|·G,  |n·r_uv|·G,  |n·r_vv|·G          (pixels per parameter²)

where n·r_uu, … are the normal components of the WORLD-space second
derivatives (the model's linear part applied, n the world normal; only the
normal component moves a point off the surface, the tangential part slides
it within it) and G is the exact first-order screen displacement, in pixels,
of a unit displacement along n at that point:

    G = f/z · |(m_x + t_x m_z, m_y + t_y m_z)|,   f = (height/2)/tan(fov/2),

z the point's view depth, m its normal in view space, (t_x, t_y) = (x, y)/z
clamped to the frustum's half-extents (a point outside the view is not seen;
no drawn pixel is magnified more than one at the frustum's edge).
So a chord deviation along the view ray (which moves nothing on screen)
costs nothing, one across it costs f/z, magnified by 1/cos of the angle off
the optical axis; each point is scaled by its own depth, not the object's
nearest one. Points behind the near plane (not drawn) or beyond the far plane
are left out, so an object reaching through the near plane is sized by what
is drawn: G ≤ f/near·(1/cos), and the count stays finite (the "clamp").
(M, N) minimizes the vertex count (M+1)(N+1) subject to e ≤ tolerance.

Many objects at once (``choose_tessellations``): objects of one surface whose
model matrices differ only by their translation (10,000 copies of a sphere)
share their samples in view space, so each object costs only what depends on
its translation. Each maximum is exact, not estimated, and found without
evaluating every sample: objects are binned by their direction from the eye,
a bound of every sample's k·G holds for all objects of a bin, and only the
samples whose bound reaches a value already attained are evaluated (module
notes at ``_maxima_pruned``). Every step is elementwise arithmetic or an exact
maximum, so an object gets the same bits alone or among 100,000 others: one
object is the same computation with K = 1.
"""
from __future__ import annotations

import functools
import math
from collections import OrderedDict
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .surfaces import Surface

__all__ = ["TessellationChoice", "TessellationChoices", "choose_tessellation", "choose_tessellations",
           "chord_error_coefficients", "screen_error_coefficients", "world_bounding_sphere", "error_bound_px"]

# Sample grid for the second-derivative maxima (surfaces with faster
# oscillation, the flag with a large K, ask for more via sample_counts()).
_SAMPLES_U = 129
_SAMPLES_V = 65
# How many M values the optimizer tries (dense near the smallest, then geometric).
_DENSE = 1024
_GEOMETRIC = 4096
# The optimizer runs side by side for the objects with at most this many dense candidates.
_SIDE_BY_SIDE = 256
# ... the first this many of them before the rest: most objects need no more.
_WINDOW = 16
# Direction bins: at least this wide in t = (x, y)/z, and wide enough to hold about
# _PER_BIN objects each (a bin's shared work is worth it only over several objects).
_BIN = 0.05
_PER_BIN = 8
# Samples per quantity a bin evaluates first, where its bound peaks (their values set the bar).
_PROBES = 8
# Relative margin of the pruning bounds over their own rounding errors.
_SLACK = 1e-9
# Objects x samples evaluated in one numpy pass (bounds the temporaries' memory).
_CHUNK = 1 << 15
# Batches of more objects than this are not cached (the key alone is 128 bytes an object).
_CACHED_BATCH = 20_000


@dataclass(frozen=True)
class TessellationChoice:
    """The grid chosen for one object, and why."""

    m: int
    n: int
    estimated_error_px: float     # the bound e(m, n) at the chosen grid
    pixels_per_unit: float        # the largest screen scale G over the drawn samples (0 outside the frustum)
    reason: str                   # "auto", "clamped" or "outside frustum"


class TessellationChoices(NamedTuple):
    """The grids chosen for K objects (``choose_tessellations``): the fields of
    TessellationChoice as arrays (read-only), object by object."""

    m: np.ndarray                   # (K,) int64
    n: np.ndarray                   # (K,) int64
    estimated_error_px: np.ndarray  # (K,) float64
    pixels_per_unit: np.ndarray     # (K,) float64
    reason: tuple[str, ...]

    def choice(self, index: int) -> TessellationChoice:
        return TessellationChoice(int(self.m[index]), int(self.n[index]), float(self.estimated_error_px[index]),
                                  float(self.pixels_per_unit[index]), self.reason[index])


def world_bounding_sphere(surface: Surface, model: np.ndarray) -> tuple[np.ndarray, float]:
    """World (centre, radius): the model sphere scaled by the largest singular value."""
    model = np.asarray(model, dtype=np.float64)
    centre, radius = _model_sphere(surface, np.ascontiguousarray(model[:3, :3]).tobytes())
    return centre + model[:3, 3], radius


@functools.lru_cache(maxsize=256)
def _model_sphere(surface: Surface, linear_bytes: bytes) -> tuple[np.ndarray, float]:
    """The bounding sphere's centre after the linear part (not translated) and its
    world radius. Written out elementwise: an object gets the same bits alone or in
    a batch."""
    linear = np.frombuffer(linear_bytes, dtype=np.float64).reshape(3, 3)
    centre, radius = surface.bounding_sphere()
    c = [float(x) for x in centre]
    centre_w = np.array([linear[i, 0] * c[0] + linear[i, 1] * c[1] + linear[i, 2] * c[2] for i in range(3)])
    centre_w.setflags(write=False)
    return centre_w, float(radius * np.linalg.norm(linear, 2))


def chord_error_coefficients(surface: Surface, model: np.ndarray) -> tuple[float, float, float]:
    """(A, B, C): max over a grid of |n·r_uu|, |n·r_uv|, |n·r_vv| in world space (no projection)."""
    model = np.asarray(model, dtype=np.float64)
    _, _, k, _ = _linear_samples(surface, np.ascontiguousarray(model[:3, :3]).tobytes())
    return float(k[:, 0].max()), float(k[:, 1].max()), float(k[:, 2].max())


@functools.lru_cache(maxsize=32)
def _linear_samples(surface: Surface, linear_bytes: bytes
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple[int, int]]:
    """Positions after the model's linear part (not translated) (S, 3), unit world
    normals (S, 3) and |n·r_uu|, |n·r_uv|, |n·r_vv| (S, 3) on the sample grid, and its
    shape (rows along v, columns along u); S = rows × columns, u fastest. Objects
    that differ only by their translation share these. Cached: a scene re-rendered
    asks again every frame."""
    model = np.zeros((4, 4))
    model[:3, :3] = np.frombuffer(linear_bytes, dtype=np.float64).reshape(3, 3)
    linear = model[:3, :3]         # the same (strided) layout as always
    su, sv = surface.sample_counts(_SAMPLES_U, _SAMPLES_V)
    u, v = (g.ravel() for g in np.meshgrid(np.linspace(0.0, 1.0, su), np.linspace(0.0, 1.0, sv)))
    n = surface.normal(u, v) @ np.linalg.inv(linear)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    k = np.stack([np.abs(np.sum((d2 @ linear.T) * n, axis=-1)) for d2 in surface.second_derivatives(u, v)],
                 axis=1)
    p = surface.position(u, v) @ linear.T
    for a in (p, n, k):
        a.setflags(write=False)
    return p, n, k, (sv, su)


@dataclass(frozen=True, eq=False)
class _ViewSamples:
    """The samples of one surface and linear part, rotated into view space but not
    translated: an object with view-space translation (e_x, e_y, −Z) has its sample s
    at (x_s + e_x, y_s + e_y) and view depth w_s + Z."""

    x: np.ndarray          # (S,)
    y: np.ndarray
    w: np.ndarray          # depth offsets (−z)
    mx: np.ndarray         # view-space unit normals
    my: np.ndarray
    mz: np.ndarray
    k: np.ndarray          # (4, S): |n·r_uu|, |n·r_uv|, |n·r_vv| and 1 (for G itself)
    beta: np.ndarray       # |m_z|
    # A centre of the sample cloud (x, y, depth offset) and the cloud's largest distances
    # from it across and along the view axis, a little enlarged (bounds only).
    centre: tuple[float, float, float]
    radius_xy: float
    radius_w: float
    finite: bool           # every value above finite (else nothing is pruned)


@functools.lru_cache(maxsize=32)
def _view_samples(surface: Surface, linear_bytes: bytes, rotation_bytes: bytes) -> _ViewSamples:
    p, n, k, _ = _linear_samples(surface, linear_bytes)
    r = np.frombuffer(rotation_bytes, dtype=np.float64).reshape(3, 3)
    with np.errstate(all="ignore"):
        px, py, pz = (np.ascontiguousarray(p[:, i]) for i in range(3))
        nx, ny, nz = (np.ascontiguousarray(n[:, i]) for i in range(3))
        x = px * r[0, 0] + py * r[0, 1] + pz * r[0, 2]
        y = px * r[1, 0] + py * r[1, 1] + pz * r[1, 2]
        w = -(px * r[2, 0] + py * r[2, 1] + pz * r[2, 2])
        mx = nx * r[0, 0] + ny * r[0, 1] + nz * r[0, 2]
        my = nx * r[1, 0] + ny * r[1, 1] + nz * r[1, 2]
        mz = nx * r[2, 0] + ny * r[2, 1] + nz * r[2, 2]
        kk = np.empty((4, len(x)))
        kk[:3] = k.T
        kk[3] = 1.0
        arrays = (x, y, w, mx, my, mz, kk)
        finite = bool(all(np.isfinite(a).all() for a in arrays))
        if finite:
            centre = tuple(float(0.5 * (a.min() + a.max())) for a in (x, y, w))
            radius_xy = float(np.sqrt((x - centre[0]) ** 2 + (y - centre[1]) ** 2).max())
            radius_w = float(np.abs(w - centre[2]).max())
            spread = max(radius_xy, radius_w, *(abs(c) for c in centre))
            finite = math.isfinite(spread)
            # Rounding of the positions (and of the translation added to them) stays far inside this.
            grow = 1e-12 * spread + 1e-300
            radius_xy, radius_w = radius_xy * (1.0 + _SLACK) + grow, radius_w * (1.0 + _SLACK) + grow
        else:
            centre, radius_xy, radius_w = (0.0, 0.0, 0.0), math.inf, math.inf
    beta = np.abs(mz)
    for a in arrays + (beta,):
        a.setflags(write=False)
    return _ViewSamples(x, y, w, mx, my, mz, kk, beta, centre, radius_xy, radius_w, finite)


class _Frame(NamedTuple):
    """What the maxima depend on besides the samples and the objects."""
    focal: float           # f, pixels per unit at depth 1
    t_max: tuple[float, float]
    near: float
    far: float


def _maxima(vs: _ViewSamples, index: np.ndarray | None, ex: np.ndarray, ey: np.ndarray, depth: np.ndarray,
            frame: _Frame, plain: np.ndarray | None = None) -> np.ndarray:
    """(K, 4): for each object (view-space translation ex, ey and depth offset
    ``depth``), the maxima of |n·r_uu|·G, |n·r_uv|·G, |n·r_vv|·G and G over its drawn
    samples among ``index`` (None: all); −1 where none is drawn. This is the rule's
    arithmetic: any subset containing the maximizers gives the same bits.
    ``plain`` marks objects known to lie inside the frustum's box of directions
    and between the planes: for them the clamps and the depth test change nothing
    and are skipped."""
    if index is None:
        x, y, w, mx, my, mz, k = vs.x, vs.y, vs.w, vs.mx, vs.my, vs.mz, vs.k
    else:
        x, y, w, mx, my, mz = (a[index] for a in (vs.x, vs.y, vs.w, vs.mx, vs.my, vs.mz))
        k = vs.k[:, index]
    count = len(x)
    out = np.empty((len(ex), 4))
    rows = max(1, _CHUNK // max(count, 1))
    t_x, t_y = frame.t_max
    for start in range(0, len(ex), rows):
        part = slice(start, start + rows)
        simple = plain is not None and bool(plain[part].all())
        z = w[None, :] + depth[part, None]
        tx = x[None, :] + ex[part, None]
        tx /= z
        ty = y[None, :] + ey[part, None]
        ty /= z
        if not simple:
            np.clip(tx, -t_x, t_x, out=tx)
            np.clip(ty, -t_y, t_y, out=ty)
        tx *= mz
        tx += mx                  # m_x + t_x m_z
        ty *= mz
        ty += my
        tx *= tx
        ty *= ty
        tx += ty
        np.sqrt(tx, out=tx)
        g = np.divide(frame.focal, z)
        g *= tx                   # G = f/z · |(m_x + t_x m_z, m_y + t_y m_z)|
        if simple:
            drawn, every = None, True
        else:
            drawn = (z >= frame.near) & (z <= frame.far)
            every = bool(drawn.all())
        for j in range(4):
            kg = g if j == 3 else k[j][None, :] * g
            if not every:
                kg = np.where(drawn, kg, -1.0)
            out[part, j] = kg.max(axis=1) if count else -1.0
    return out


def _maxima_pruned(vs: _ViewSamples, ex: np.ndarray, ey: np.ndarray, depth: np.ndarray,
                   frame: _Frame) -> np.ndarray:
    """The same as _maxima over all samples, evaluating only samples that can be a maximum.

    For an object with reference direction t_c (its cloud centre's (x, y)/z), drawn
    samples no nearer than z_lo and every |t_s − t_c| ≤ ρ (bounded from the cloud's
    radii), and a bin centre t_b with |t_c − t_b| ≤ h, each drawn sample obeys

        k·G ≤ k·f/z_lo · (|m_xy + t̂ m_z| + (h + ρ)·|m_z|),   t̂ = t_b clamped

    (the clamp onto the frustum's box never moves points apart). The bin's objects
    share the bracket, computed once per bin; a bin evaluates its objects exactly at
    the samples where the bracket peaks (a value each object attains), then exactly
    at every sample whose bound reaches that value for some object of the bin. The
    true maximum is among them, and an exact maximum of a superset is the same value.
    Objects for which a bound is not finite are evaluated at every sample."""
    count = len(ex)
    out = np.empty((count, 4))
    if not vs.finite or count < _PER_BIN or len(vs.x) <= _PROBES:
        return _maxima(vs, None, ex, ey, depth, frame)
    cx, cy, cw = vs.centre
    t_x, t_y = frame.t_max
    zc = depth + cw
    z_lo = np.maximum(frame.near, zc - vs.radius_w)
    tcx, tcy = (cx + ex) / zc, (cy + ey) / zc
    rho = (vs.radius_xy + np.hypot(tcx, tcy) * vs.radius_w) / z_lo * (1.0 + _SLACK)
    scale = frame.focal / z_lo * (1.0 + _SLACK)
    # Every value of such an object is at most this: where it is finite, so are they all
    # (no inf or NaN that only some subsets of the samples would meet).
    ceiling = scale * float(vs.k.max()) * 2.0 * (1.0 + np.hypot(tcx, tcy) + rho)
    usable = (zc > 0.0) & (z_lo > 0.0) & np.isfinite(ceiling)
    # Every sample's direction within the clamps' box and depth between the planes (margins
    # over rounding): the clamps and the depth test would change nothing.
    inside = 1.0 - 1e-6
    plain = ((np.abs(tcx) + rho < t_x * inside) & (np.abs(tcy) + rho < t_y * inside)
             & (zc - vs.radius_w > frame.near / inside) & (zc + vs.radius_w < frame.far * inside))
    rest = np.flatnonzero(~usable)
    if len(rest):
        out[rest] = _maxima(vs, None, ex[rest], ey[rest], depth[rest], frame)
    objects = np.flatnonzero(usable)
    if not len(objects):
        return out
    # Bins about _PER_BIN objects each over the directions the objects span.
    span = max(float(np.ptp(tcx[objects])), _BIN) * max(float(np.ptp(tcy[objects])), _BIN)
    width = max(_BIN, math.sqrt(span * _PER_BIN / len(objects)))
    half_diagonal = width * math.sqrt(0.5) * (1.0 + _SLACK)
    keys = np.stack([np.floor(tcx[objects] / width), np.floor(tcy[objects] / width)], axis=1)
    _, which = np.unique(keys, axis=0, return_inverse=True)
    which = which.reshape(-1)
    order = np.argsort(which, kind="stable")
    bounds = np.flatnonzero(np.diff(which[order])) + 1
    for members in np.split(objects[order], bounds):
        first = members[0]
        tbx = (math.floor(float(tcx[first]) / width) + 0.5) * width
        tby = (math.floor(float(tcy[first]) / width) + 0.5) * width
        tbx, tby = min(max(tbx, -t_x), t_x), min(max(tby, -t_y), t_y)
        ax = vs.mx + tbx * vs.mz
        ay = vs.my + tby * vs.mz
        ax *= ax
        ay *= ay
        ax += ay
        bracket = np.sqrt(ax, out=ax)
        bracket += (half_diagonal + float(rho[members].max())) * vs.beta
        bound = vs.k * bracket                              # (4, S): k·G ≤ bound · scale
        probes = np.unique(np.argpartition(bound, -_PROBES, axis=1)[:, -_PROBES:])
        bx, by, bd, bp = ex[members], ey[members], depth[members], plain[members]
        attained = _maxima(vs, probes, bx, by, bd, frame, bp)
        # Where a probe is drawn, the maximum is at least its value; where none is, nothing is known.
        floor = np.where(attained >= 0.0, attained / scale[members, None] * (1.0 - _SLACK), 0.0)
        # A value of 0 cannot be beaten by a sample bounded by 0: such samples need no look.
        lowest = floor.min(axis=0)
        keep = np.zeros(bound.shape[1], bool)
        for j in range(4):
            if lowest[j] > 0.0:
                keep |= bound[j] >= lowest[j]
            elif np.all(attained[:, j] >= 0.0):
                keep |= bound[j] > 0.0
            else:
                keep[:] = True
                break
        candidates = np.flatnonzero(keep)
        out[members] = np.maximum(attained, _maxima(vs, candidates, bx, by, bd, frame, bp))
    return out


def screen_error_coefficients(surface: Surface, model: np.ndarray, view: np.ndarray, fov_degrees: float,
                              height_px: int, near: float, far: float, aspect: float | None = None
                              ) -> tuple[tuple[float, float, float], float]:
    """((A, B, C) in pixels per parameter², G_max) over the samples with view depth in
    [near, far]; ((0, 0, 0), 0) if there are none. ``aspect`` (width/height)
    bounds the horizontal magnification; without it only the vertical one is."""
    model = np.asarray(model, dtype=np.float64)
    view = np.asarray(view, dtype=np.float64)
    with np.errstate(all="ignore"):
        maxima = _screen_maxima(surface, model[None], view, _frame(fov_degrees, height_px, near, far, aspect))[0]
    if maxima[3] < 0.0:
        return (0.0, 0.0, 0.0), 0.0
    return (float(maxima[0]), float(maxima[1]), float(maxima[2])), float(maxima[3])


def _frame(fov_degrees: float, height_px: int, near: float, far: float, aspect: float | None) -> _Frame:
    half = math.tan(math.radians(fov_degrees) / 2.0)
    return _Frame((height_px / 2.0) / half, (math.inf if aspect is None else half * aspect, half),
                  float(near), float(far))


def _view_translations(models: np.ndarray, view: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(e_x, e_y, Z): each model's translation in view space, Z its depth (−z)."""
    t = models[:, :3, 3]
    e = [t[:, 0] * view[i, 0] + t[:, 1] * view[i, 1] + t[:, 2] * view[i, 2] + view[i, 3] for i in range(3)]
    return e[0], e[1], -e[2]


def _screen_maxima(surface: Surface, models: np.ndarray, view: np.ndarray, frame: _Frame) -> np.ndarray:
    """(K, 4) maxima (see _maxima) for models (K, 4, 4), grouped by linear part."""
    out = np.empty((len(models), 4))
    rotation = np.ascontiguousarray(view[:3, :3]).tobytes()
    ex, ey, depth = _view_translations(models, view)
    for linear_bytes, rows in _by_linear_part(models):
        vs = _view_samples(surface, linear_bytes, rotation)
        out[rows] = _maxima_pruned(vs, ex[rows], ey[rows], depth[rows], frame)
    return out


def _by_linear_part(models: np.ndarray) -> list[tuple[bytes, np.ndarray]]:
    linear = np.ascontiguousarray(models[:, :3, :3]).reshape(len(models), 9)
    if len(models) == 1 or not (linear.view(np.uint64) != linear[0].view(np.uint64)).any():
        return [(linear[0].tobytes(), np.arange(len(models)))]
    groups: dict[bytes, list[int]] = {}
    for row, key in enumerate(linear):
        groups.setdefault(key.tobytes(), []).append(row)
    return [(key, np.asarray(rows)) for key, rows in groups.items()]


def error_bound_px(coeffs: tuple[float, float, float], m: float, n: float,
                   pixels_per_unit: float) -> float:
    """e(m, n) = ⅛(A/m² + 2B/(mn) + C/n²)·pixels_per_unit (1 for screen coefficients)."""
    a, b, c = coeffs
    return 0.125 * (a / (m * m) + 2.0 * b / (m * n) + c / (n * n)) * pixels_per_unit


def _outside_frustum(centres_view: np.ndarray, radius: float, fov_degrees: float,
                     near: float, far: float, aspect: float | None) -> np.ndarray:
    """(K,) bool: each bounding sphere (view-space centres (K, 3)) lies outside a plane."""
    x, y, z = centres_view[:, 0], centres_view[:, 1], centres_view[:, 2]
    depth = -z
    outside = (depth + radius < near) | (depth - radius > far)
    # Side planes through the eye; signed distance of the centre > radius = outside.
    half = math.radians(fov_degrees) / 2.0
    outside |= np.abs(y) * math.cos(half) + z * math.sin(half) > radius
    if aspect is not None:
        half_x = math.atan(math.tan(half) * aspect)
        outside |= np.abs(x) * math.cos(half_x) + z * math.sin(half_x) > radius
    return outside


def _m_candidates(lo: int, hi: float) -> np.ndarray:
    """Every integer in [lo, hi] if there are few, else the first _DENSE ones and
    _GEOMETRIC geometrically spaced ones (duplicates are harmless to an argmin,
    so no sort)."""
    hi = max(float(lo), min(hi, 1e12))
    if hi - lo < _DENSE + _GEOMETRIC:
        return np.arange(lo, math.floor(hi) + 1, dtype=np.float64)
    dense = np.arange(lo, lo + _DENSE, dtype=np.float64)
    geometric = np.round(np.geomspace(lo, hi, _GEOMETRIC))
    cand = np.concatenate([dense, geometric])
    return cand[cand <= hi]


def _grid_for_candidates(a, b, c, tol: float, m: np.ndarray, nmin: int) -> np.ndarray:
    """The smallest feasible N for each candidate M (broadcasting a, b, c against m).
    For each M it is the root of c y² + 2b x y − (tol − a x²) = 0 in y = 1/N, x = 1/M
    (written in the cancellation-free form)."""
    x = 1.0 / m
    rem = tol - a * x * x
    y = rem / (b * x + np.sqrt(b * b * x * x + c * rem))
    n = np.maximum(nmin, np.ceil(1.0 / y * (1.0 - 1e-12)))
    # Rounding may leave an N one short of feasible.
    return np.where(0.125 * (a / (m * m) + 2.0 * b / (m * n) + c / (n * n)) * 8.0 > tol, n + 1.0, n)


def _optimal_grids(a: np.ndarray, b: np.ndarray, c: np.ndarray, tol: float,
                   mmin: int, nmin: int) -> tuple[np.ndarray, np.ndarray]:
    """Minimize (M+1)(N+1) subject to a/M² + 2b/(MN) + c/N² ≤ tol (a, b, c in px), for
    arrays of objects. Those with few candidates are solved side by side, the rest
    one by one, with the same arithmetic."""
    m = np.full(len(a), float(mmin))
    n = np.full(len(a), float(nmin))
    at_minimum = 0.125 * (a / (mmin * mmin) + 2.0 * b / (mmin * nmin) + c / (nmin * nmin)) * 8.0 <= tol
    only_u = ~at_minimum & (b == 0.0) & (c == 0.0)
    m[only_u] = np.maximum(mmin, np.ceil(np.sqrt(a[only_u] / tol)))
    only_v = ~at_minimum & ~only_u & (a == 0.0) & (b == 0.0)
    n[only_v] = np.maximum(nmin, np.ceil(np.sqrt(c[only_v] / tol)))
    general = np.flatnonzero(~(at_minimum | only_u | only_v))
    if not len(general):
        return m, n
    a, b, c = a[general], b[general], c[general]
    mlo = np.maximum(mmin, np.floor(np.sqrt(a / tol)) + 1.0)
    square = np.sqrt((a + 2.0 * b + c) / tol) + 1.0     # M = N = square is feasible
    hi = np.maximum(mlo, np.minimum(square * square, 1e12))
    few = hi - mlo < _SIDE_BY_SIDE
    rows = np.flatnonzero(few)
    for width in (_WINDOW, _SIDE_BY_SIDE):
        if not len(rows):
            break
        cand = mlo[rows, None] + np.arange(width, dtype=np.float64)
        last = np.floor(hi[rows])
        ns = _grid_for_candidates(a[rows, None], b[rows, None], c[rows, None], tol, cand, nmin)
        cost = np.where(cand <= last[:, None], (cand + 1.0) * (ns + 1.0), np.inf)
        # Past the window every candidate costs at least (M+1)(nmin+1): once that exceeds
        # the cheapest in the window, none of them can win (or tie: the first minimum wins).
        low = cost.min(axis=1)
        done = (last < mlo[rows] + width) | (np.isfinite(low) & ((mlo[rows] + width + 1.0) * (nmin + 1.0) > low))
        best = np.argmin(cost[done], axis=1)
        picked = general[rows[done]]
        m[picked] = cand[done][np.arange(len(best)), best]
        n[picked] = ns[done][np.arange(len(best)), best]
        rows = rows[~done]
    for row in np.flatnonzero(~few):
        cand = _m_candidates(int(mlo[row]), float(square[row] * square[row]))
        ns = _grid_for_candidates(float(a[row]), float(b[row]), float(c[row]), tol, cand, nmin)
        best = int(np.argmin((cand + 1.0) * (ns + 1.0)))
        m[general[row]], n[general[row]] = cand[best], ns[best]
    return m, n


def _clamped_grids(coeffs: np.ndarray, mmin: int, nmin: int, max_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    """For each row of coeffs (K, 3) the grid with the smallest error bound among those
    with (M+1)(N+1) ≤ max_vertices."""
    mmax = max_vertices // (nmin + 1) - 1
    m = _m_candidates(mmin, float(mmax))
    n = np.floor(max_vertices / (m + 1.0)) - 1.0
    ok = n >= nmin
    m, n = m[ok], n[ok]
    out_m, out_n = np.empty(len(coeffs)), np.empty(len(coeffs))
    rows = max(1, _CHUNK // len(m))
    for start in range(0, len(coeffs), rows):
        a, b, c = (coeffs[start:start + rows, j, None] for j in range(3))
        error = 0.125 * (a / (m * m) + 2.0 * b / (m * n) + c / (n * n)) * 1.0
        best = np.argmin(error, axis=1)
        out_m[start:start + rows], out_n[start:start + rows] = m[best], n[best]
    return out_m, out_n


def choose_tessellation(surface: Surface, model: np.ndarray, view: np.ndarray,
                        fov_degrees: float, height_px: int, near: float, far: float,
                        tolerance_px: float, *, max_vertices: int,
                        aspect: float | None = None) -> TessellationChoice:
    """Pick (M, N) so the projected chord deviation is ≤ ``tolerance_px``.

    ``aspect`` (width/height) is an optional extra: with it the left and right
    frustum planes are tested too, without it only near, far, top and bottom.
    Raises ValueError if even the minimum grid exceeds ``max_vertices``.
    The answer is cached by its inputs: a scene re-rendered from the same
    camera (every frame of a benchmark) asks again for every object.
    """
    if not tolerance_px > 0.0:
        raise ValueError(f"tolerance must be > 0 pixels, got {tolerance_px}")
    return _choose_cached(surface, np.asarray(model, dtype=np.float64).tobytes(),
                          np.asarray(view, dtype=np.float64).tobytes(), float(fov_degrees),
                          int(height_px), float(near), float(far), float(tolerance_px),
                          int(max_vertices), None if aspect is None else float(aspect))


@functools.lru_cache(maxsize=4096)
def _choose_cached(surface: Surface, model_bytes: bytes, view_bytes: bytes, fov_degrees: float,
                   height_px: int, near: float, far: float, tolerance_px: float, max_vertices: int,
                   aspect: float | None) -> TessellationChoice:
    models = np.frombuffer(model_bytes, dtype=np.float64).reshape(1, 4, 4)
    view = np.frombuffer(view_bytes, dtype=np.float64).reshape(4, 4)
    return _choose(surface, models, view, fov_degrees, height_px, near, far, tolerance_px, max_vertices,
                   aspect).choice(0)


def choose_tessellations(surface: Surface, models: np.ndarray, view: np.ndarray,
                         fov_degrees: float, height_px: int, near: float, far: float,
                         tolerance_px: float, *, max_vertices: int,
                         aspect: float | None = None) -> TessellationChoices:
    """``choose_tessellation`` for each of ``models`` ((K, 4, 4), one surface), all at
    once: the same choices, bit for bit, at a fraction of the cost per object when
    many share a linear part (translated copies). Cached by its inputs (batches of
    up to 20,000 objects)."""
    if not tolerance_px > 0.0:
        raise ValueError(f"tolerance must be > 0 pixels, got {tolerance_px}")
    models = np.ascontiguousarray(models, dtype=np.float64).reshape(-1, 4, 4)
    view = np.ascontiguousarray(view, dtype=np.float64)
    args = (float(fov_degrees), int(height_px), float(near), float(far), float(tolerance_px), int(max_vertices),
            None if aspect is None else float(aspect))
    if len(models) > _CACHED_BATCH:
        return _choose(surface, models, view, *args)
    key = (surface, models.tobytes(), view.tobytes(), args)
    found = _batches.get(key)
    if found is None:
        found = _batches[key] = _choose(surface, models, view, *args)
        while len(_batches) > 4:
            _batches.popitem(last=False)
    else:
        _batches.move_to_end(key)
    return found


_batches: OrderedDict = OrderedDict()


def _choose(surface: Surface, models: np.ndarray, view: np.ndarray, fov_degrees: float, height_px: int,
            near: float, far: float, tolerance_px: float, max_vertices: int,
            aspect: float | None) -> TessellationChoices:
    count = len(models)
    mmin, nmin = surface.min_segments
    if (mmin + 1) * (nmin + 1) > max_vertices:
        raise ValueError(f"max_vertices={max_vertices} is below the minimum "
                         f"{mmin} x {nmin} grid of a {surface.name}")
    m = np.full(count, float(mmin))
    n = np.full(count, float(nmin))
    error = np.zeros(count)
    g_max = np.zeros(count)
    reason = np.full(count, "outside frustum", dtype=object)
    # Extreme shapes (a tube radius of 1e-308, a huge magnification) can overflow the
    # coefficients or make a normal 0/0: such a surface gets the finest grid allowed.
    with np.errstate(all="ignore"):
        centres = np.empty((count, 3))
        for linear_bytes, rows in _by_linear_part(models) if count else ():
            centre, radius = _model_sphere(surface, linear_bytes)
            world = centre + models[rows, :3, 3]
            centres[rows] = np.stack([world[:, 0] * view[i, 0] + world[:, 1] * view[i, 1]
                                      + world[:, 2] * view[i, 2] + view[i, 3] for i in range(3)], axis=1)
            inside = ~_outside_frustum(centres[rows], radius, fov_degrees, near, far, aspect)
            reason[rows[inside]] = "auto"
        seen = np.flatnonzero(reason == "auto")
        if not len(seen):
            return _frozen_choices(m, n, error, g_max, reason)
        maxima = _screen_maxima(surface, models[seen], view, _frame(fov_degrees, height_px, near, far, aspect))
        coeffs = maxima[:, :3].copy()
        g = maxima[:, 3].copy()
        for row in np.flatnonzero(g <= 0.0):
            # No sample lies between the planes, but the bounding sphere reaches in:
            # size the surface as if all of it were at the near plane.
            g[row] = (height_px / 2.0) / (math.tan(math.radians(fov_degrees) / 2.0) * near)
            coeffs[row] = [g[row] * k for k in chord_error_coefficients(surface, models[seen[row]])]
        a, b, c = (0.125 * coeffs[:, j] for j in range(3))
        tol = float(tolerance_px)
        # (M+1)(N+1) > sqrt(a/tol), sqrt(c/tol) and 2b/tol: past max_vertices the optimum is
        # clamped anyway, and the optimizer's square roots and ceilings would overflow.
        extreme = (~(np.isfinite(a) & np.isfinite(b) & np.isfinite(c) & np.isfinite(g))
                   | (np.maximum(a, c) / tol > float(max_vertices) ** 2) | (2.0 * b / tol > max_vertices))
        regular = np.flatnonzero(~extreme)
        if len(regular):
            mr, nr = _optimal_grids(a[regular], b[regular], c[regular], tol, mmin, nmin)
            m[seen[regular]], n[seen[regular]] = mr, nr
            over = regular[(mr + 1.0) * (nr + 1.0) > max_vertices]
            if len(over):
                m[seen[over]], n[seen[over]] = _clamped_grids(coeffs[over], mmin, nmin, max_vertices)
                reason[seen[over]] = "clamped"
        wild = np.flatnonzero(extreme)
        if len(wild):
            # A huge stand-in for inf or NaN keeps the clamped grid's trade-off between u and v.
            coeffs[wild] = np.where(np.isfinite(coeffs[wild]), coeffs[wild], 1e300)
            m[seen[wild]], n[seen[wild]] = _clamped_grids(coeffs[wild], mmin, nmin, max_vertices)
            g[wild] = np.where(np.isfinite(g[wild]), g[wild], 1e300)
            reason[seen[wild]] = "clamped"
        ms, ns = m[seen], n[seen]
        error[seen] = 0.125 * (coeffs[:, 0] / (ms * ms) + 2.0 * coeffs[:, 1] / (ms * ns)
                               + coeffs[:, 2] / (ns * ns)) * 1.0
        g_max[seen] = g
    return _frozen_choices(m, n, error, g_max, reason)


def _frozen_choices(m, n, error, g_max, reason) -> TessellationChoices:
    arrays = (m.astype(np.int64), n.astype(np.int64), error, g_max)
    for a in arrays:
        a.setflags(write=False)
    return TessellationChoices(*arrays, tuple(reason.tolist()))
