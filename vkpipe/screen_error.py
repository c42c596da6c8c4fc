"""The screen-space error of a surface's chords: what the auto rule of
vkpipe.tessellation measures, sampled and maximized.

For a surface under a model and a camera, the maxima over a sample grid of

    |n·r_uu|·G,  |n·r_uv|·G,  |n·r_vv|·G  and  G          (pixels per parameter²)

where n·r_uu, … are the normal components of the WORLD-space second
derivatives (the model's linear part applied, n the world normal; only the
normal component moves a point off the surface, the tangential part slides
it within it) and G is the exact first-order screen displacement, in pixels,
of a unit displacement along n at that point:

    G = f/z · |(m_x + t_x m_z, m_y + t_y m_z)|,   f = (height/2)/tan(fov/2),

z the point's view depth, m its normal in view space, (t_x, t_y) = (x, y)/z
clamped to the frustum's half-extents (a point outside the view is not seen;
no drawn pixel is magnified more than one at the frustum's edge). Points
behind the near plane (not drawn) or beyond the far plane are left out.

Many objects at once: objects of one surface whose model matrices differ only
by their translation (10,000 copies of a sphere) share their samples in view
space, so each object costs only what depends on its translation. Each maximum
is exact, not estimated, and found without evaluating every sample: objects
are binned by their direction from the eye, a bound of every sample's k·G
holds for all objects of a bin, and only the samples whose bound reaches a
value already attained are evaluated (notes at ``pruned_maxima``). Every step
is elementwise arithmetic or an exact maximum, so an object gets the same bits
alone or among 100,000 others: one object is the same computation with K = 1.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .shapes.base import Surface

__all__ = ["ViewFrame", "by_linear_part", "chord_error_coefficients", "pruned_maxima", "sample_maxima",
           "screen_error_coefficients", "screen_maxima", "view_frame", "CHUNK"]

# Sample grid for the second-derivative maxima (surfaces with faster
# oscillation, the flag with a large K, ask for more via sample_counts()).
_SAMPLES_U = 129
_SAMPLES_V = 65
# Direction bins: at least this wide in t = (x, y)/z, and wide enough to hold about
# _PER_BIN objects each (a bin's shared work is worth it only over several objects).
_BIN = 0.05
_PER_BIN = 8
# Samples per quantity a bin evaluates first, where its bound peaks (their values set the bar).
_PROBES = 8
# Relative margin of the pruning bounds over their own rounding errors.
_SLACK = 1e-9
# Objects x samples evaluated in one numpy pass (bounds the temporaries' memory).
CHUNK = 1 << 15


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


class ViewFrame(NamedTuple):
    """What the maxima depend on besides the samples and the objects."""
    focal: float           # f, pixels per unit at depth 1
    t_max: tuple[float, float]
    near: float
    far: float


def sample_maxima(vs: _ViewSamples, index: np.ndarray | None, ex: np.ndarray, ey: np.ndarray, depth: np.ndarray,
            frame: ViewFrame, plain: np.ndarray | None = None) -> np.ndarray:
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
    rows = max(1, CHUNK // max(count, 1))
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


def pruned_maxima(vs: _ViewSamples, ex: np.ndarray, ey: np.ndarray, depth: np.ndarray,
                   frame: ViewFrame) -> np.ndarray:
    """The same as sample_maxima over all samples, evaluating only samples that can be a maximum.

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
        return sample_maxima(vs, None, ex, ey, depth, frame)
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
        out[rest] = sample_maxima(vs, None, ex[rest], ey[rest], depth[rest], frame)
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
        attained = sample_maxima(vs, probes, bx, by, bd, frame, bp)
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
        out[members] = np.maximum(attained, sample_maxima(vs, candidates, bx, by, bd, frame, bp))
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
        maxima = screen_maxima(surface, model[None], view, view_frame(fov_degrees, height_px, near, far, aspect))[0]
    if maxima[3] < 0.0:
        return (0.0, 0.0, 0.0), 0.0
    return (float(maxima[0]), float(maxima[1]), float(maxima[2])), float(maxima[3])


def view_frame(fov_degrees: float, height_px: int, near: float, far: float, aspect: float | None) -> ViewFrame:
    half = math.tan(math.radians(fov_degrees) / 2.0)
    return ViewFrame((height_px / 2.0) / half, (math.inf if aspect is None else half * aspect, half),
                  float(near), float(far))


def _view_translations(models: np.ndarray, view: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(e_x, e_y, Z): each model's translation in view space, Z its depth (−z)."""
    t = models[:, :3, 3]
    e = [t[:, 0] * view[i, 0] + t[:, 1] * view[i, 1] + t[:, 2] * view[i, 2] + view[i, 3] for i in range(3)]
    return e[0], e[1], -e[2]


def screen_maxima(surface: Surface, models: np.ndarray, view: np.ndarray, frame: ViewFrame) -> np.ndarray:
    """(K, 4) maxima (see sample_maxima) for models (K, 4, 4), grouped by linear part."""
    out = np.empty((len(models), 4))
    rotation = np.ascontiguousarray(view[:3, :3]).tobytes()
    ex, ey, depth = _view_translations(models, view)
    for linear_bytes, rows in by_linear_part(models):
        vs = _view_samples(surface, linear_bytes, rotation)
        out[rows] = pruned_maxima(vs, ex[rows], ey[rows], depth[rows], frame)
    return out


def by_linear_part(models: np.ndarray) -> list[tuple[bytes, np.ndarray]]:
    linear = np.ascontiguousarray(models[:, :3, :3]).reshape(len(models), 9)
    if len(models) == 1 or not (linear.view(np.uint64) != linear[0].view(np.uint64)).any():
        return [(linear[0].tobytes(), np.arange(len(models)))]
    groups: dict[bytes, list[int]] = {}
    for row, key in enumerate(linear):
        groups.setdefault(key.tobytes(), []).append(row)
    return [(key, np.asarray(rows)) for key, rows in groups.items()]


# -- the outline: what a surface shaded from its exact normals needs of its triangles ----

def _matches(a: np.ndarray, b: np.ndarray, scale: float) -> bool:
    with np.errstate(all="ignore"):
        return bool(np.all(np.linalg.norm(a - b, axis=-1) <= 1e-7 * scale))


@functools.lru_cache(maxsize=64)
def surface_sides(surface: Surface) -> tuple[str | None, str | None, tuple[bool, bool, bool, bool]]:
    """How the sides of the parameter square meet: (u seam, v seam, open sides). A seam
    is "wrap" where r(0, ·) = r(1, ·) (the sphere's and torus's u), "flip" where
    r(0, v) = r(1, 1 − v) (the Möbius band), None where the side is not glued. The open
    sides (u = 0, u = 1, v = 0, v = 1) are those neither glued nor shrunk to a point (a
    pole, an apex): the surface's boundary, drawn as an outline whichever way it faces."""
    _, radius = surface.bounding_sphere()
    scale = float(radius) if math.isfinite(radius) and radius > 0.0 else 1.0
    t = np.linspace(0.0, 1.0, 33)
    zero, one = np.zeros_like(t), np.ones_like(t)
    u0, u1, u1_flipped = surface.position(zero, t), surface.position(one, t), surface.position(one, t[::-1])
    v0, v1 = surface.position(t, zero), surface.position(t, one)
    u_seam = "wrap" if _matches(u0, u1, scale) else "flip" if _matches(u0, u1_flipped, scale) else None
    v_seam = "wrap" if _matches(v0, v1, scale) else None
    point = [_matches(side, side[:1], scale) for side in (u0, u1, v0, v1)]
    sides = (u_seam is None and not point[0], u_seam is None and not point[1],
             v_seam is None and not point[2], v_seam is None and not point[3])
    return u_seam, v_seam, sides


@functools.lru_cache(maxsize=32)
def _edge_samples(surface: Surface, linear_bytes: bytes) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The samples on the open sides: their indices (E,), the chord's displacement per
    unit of ⅛Δ² (E, 3) after the model's linear part, not translated (the second
    derivative along the side less its part along the side, which slides the chord
    along itself), and the quantity each bounds (E,): 0 (A, a side of constant v, whose
    chords run along u) or 2 (C)."""
    linear = np.frombuffer(linear_bytes, dtype=np.float64).reshape(3, 3)
    su, sv = surface.sample_counts(_SAMPLES_U, _SAMPLES_V)
    _, _, (u_open0, u_open1, v_open0, v_open1) = surface_sides(surface)
    index, which = [], []
    columns, rows = np.arange(su), np.arange(sv)
    for is_open, picked, slot in ((v_open0, columns, 0), (v_open1, (sv - 1) * su + columns, 0),
                                  (u_open0, rows * su, 2), (u_open1, rows * su + su - 1, 2)):
        if is_open:
            index.append(picked)
            which.append(np.full(len(picked), slot))
    if not index:
        empty = np.zeros(0, np.intp)
        return empty, np.zeros((0, 3)), empty
    index, which = np.concatenate(index), np.concatenate(which)
    u, v = np.linspace(0.0, 1.0, su)[index % su], np.linspace(0.0, 1.0, sv)[index // su]
    ru, rv = (d @ linear.T for d in surface.derivatives(u, v))
    ruu, _, rvv = (d @ linear.T for d in surface.second_derivatives(u, v))
    along = np.where(which[:, None] == 0, ru, rv)
    second = np.where(which[:, None] == 0, ruu, rvv)
    with np.errstate(all="ignore"):
        unit = along / np.linalg.norm(along, axis=1, keepdims=True)
        delta = second - np.sum(second * unit, axis=1, keepdims=True) * unit
    delta = np.where(np.isfinite(delta), delta, 0.0)
    for a in (index, delta, which):
        a.setflags(write=False)
    return index, delta, which


def _dilate(a: np.ndarray, half: int, axis: int, seam: str | None) -> np.ndarray:
    """a (K, rows, columns) bool, each True spread ``half`` samples both ways along
    ``axis`` (1: v, 2: u), across the seam where the side is glued (the first and last
    samples of a glued direction are the same points)."""
    count = a.shape[axis]
    if half <= 0 or count < 2:
        return a
    half = min(half, count - 1)
    if seam is None:
        shape = list(a.shape)
        shape[axis] = half
        before = after = np.zeros(shape, bool)
    else:
        before = np.take(a, np.arange(count - 1 - half, count - 1), axis=axis)
        after = np.take(a, np.arange(1, half + 1), axis=axis)
        if seam == "flip":        # across the Möbius band's seam v runs the other way
            before, after = before[:, ::-1], after[:, ::-1]
    padded = np.concatenate([before, a, after], axis=axis).astype(np.int32)
    total = np.cumsum(padded, axis=axis)
    zero_shape = list(total.shape)
    zero_shape[axis] = 1
    total = np.concatenate([np.zeros(zero_shape, np.int32), total], axis=axis)
    upper = np.take(total, np.arange(2 * half + 1, 2 * half + 1 + count), axis=axis)
    lower = np.take(total, np.arange(0, count), axis=axis)
    return upper > lower


def _screen_scale(px: np.ndarray, py: np.ndarray, z: np.ndarray, dx, dy, dz, frame: ViewFrame) -> np.ndarray:
    """f/z·|(d_x + t_x d_z, d_y + t_y d_z)| at view-space points (px, py, depth z) for the
    view-space displacements d, t clamped to the frustum; −1 where the point is not drawn."""
    t_x, t_y = frame.t_max
    with np.errstate(all="ignore"):
        tx = np.clip(px / z, -t_x, t_x)
        ty = np.clip(py / z, -t_y, t_y)
        g = frame.focal / z * np.hypot(dx + tx * dz, dy + ty * dz)
    return np.where((z >= frame.near) & (z <= frame.far) & np.isfinite(g), g, -1.0)


def outline_maxima(surface: Surface, models: np.ndarray, view: np.ndarray, frame: ViewFrame,
                   windows: np.ndarray) -> np.ndarray:
    """(K, 3): the maxima of |n·r_uu|·G, |n·r_uv|·G, |n·r_vv|·G over the samples of each
    object that can lie on its outline on screen, for models (K, 4, 4) and ``windows``
    (K, 2): the half-widths, in samples along u and v, of one cell of its grid.

    A sample can lie on the outline when the outline passes through a cell around it:
    the sign of n·(p − eye) changes within ``windows`` of it (a contour, where the
    surface turns away), or it lies on an open side of the parameter square (the
    surface's boundary; there the chord's whole displacement across the side counts,
    not only its normal part), and a cell around it reaches into the view (an outline
    outside the image moves no pixel of it). Everywhere else a displacement of the
    triangles moves no covered pixel. 0 where no such sample is drawn."""
    models = np.asarray(models, np.float64)
    out = np.zeros((len(models), 3))
    rotation = np.ascontiguousarray(view[:3, :3])
    ex, ey, depth = _view_translations(models, view)
    u_seam, v_seam, _ = surface_sides(surface)
    windows = np.asarray(windows, np.int64).reshape(len(models), 2)
    for linear_bytes, rows in by_linear_part(models):
        vs = _view_samples(surface, linear_bytes, rotation.tobytes())
        _, _, _, (sv, su) = _linear_samples(surface, linear_bytes)
        index, delta, which = _edge_samples(surface, linear_bytes)
        dview = delta @ rotation.T
        size = len(vs.x)
        step = max(1, (4 * CHUNK) // max(size, 1))
        for start in range(0, len(rows), step):
            part = rows[start:start + step]
            px = vs.x[None, :] + ex[part, None]
            py = vs.y[None, :] + ey[part, None]
            z = vs.w[None, :] + depth[part, None]
            facing = vs.mx[None, :] * px + vs.my[None, :] * py - vs.mz[None, :] * z   # m·p, eye at 0
            g = _screen_scale(px, py, z, vs.mx[None, :], vs.my[None, :], vs.mz[None, :], frame)
            t_x, t_y = frame.t_max
            with np.errstate(all="ignore"):
                seen = (np.abs(px) <= t_x * z) & (np.abs(py) <= t_y * z) & (g >= 0.0)
            masks = [(facing >= 0.0), (facing <= 0.0), seen]
            masks = [mask.reshape(-1, sv, su) for mask in masks]
            near, reach = np.zeros_like(masks[0]), np.zeros_like(masks[0])
            for (hu, hv) in {tuple(w) for w in windows[part].tolist()}:
                same = np.flatnonzero((windows[part, 0] == hu) & (windows[part, 1] == hv))
                spread = [_dilate(_dilate(mask[same], hu, 2, u_seam), hv, 1, v_seam) for mask in masks]
                near[same] = spread[0] & spread[1] & spread[2]
                reach[same] = spread[2]
            near, reach = near.reshape(len(part), -1), reach.reshape(len(part), -1)
            g = np.where(near, g, -1.0)
            for j in range(3):
                out[part, j] = np.maximum(0.0, (vs.k[j][None, :] * g).max(axis=1))
            if len(index):
                ge = _screen_scale(px[:, index], py[:, index], z[:, index], dview[:, 0], dview[:, 1],
                                   dview[:, 2], frame)
                ge = np.where(reach[:, index], ge, -1.0)
                for slot in (0, 2):
                    mine = which == slot
                    if mine.any():
                        out[part, slot] = np.maximum(out[part, slot], ge[:, mine].max(axis=1))
    return out
