"""Exact analytic reference renderer (numpy ray casting) for image tests.

Written from docs/the scene contract only, deliberately sharing no code with
vkpipe (transforms, surfaces, shading), so that agreement between the two is
evidence rather than a tautology. One ray per pixel through the pixel centre,
near/far planes clip on view depth like a rasterizer, contract Phong shading
with two-sided lighting, colour clamped to [0, 1].
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

Vec = Sequence[float]


@dataclass
class RayCamera:
    eye: Vec = (0.0, 0.0, 5.0)
    lookat: Vec = (0.0, 0.0, 0.0)
    vup: Vec = (0.0, 1.0, 0.0)
    fov: float = 40.0  # vertical, degrees
    near: float = 1.0
    far: float = 20.0
    width: int = 640
    height: int = 480


@dataclass
class RayLight:
    position: Vec | None = None
    direction: Vec | None = None  # toward the light
    Le: Vec = (1.0, 1.0, 1.0)
    La: Vec = (0.1, 0.1, 0.1)


@dataclass
class RayMaterial:
    kd: Vec = (0.8, 0.3, 0.2)
    ks: Vec = (0.5, 0.5, 0.5)
    ka: Vec = (0.2, 0.2, 0.2)
    shininess: float = 50.0


def _normalize(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    # A zero vector (e.g. L + V = 0) stays zero instead of becoming NaN.
    return np.divide(v, n, out=np.zeros_like(v, dtype=np.float64), where=n > 0)


def camera_basis(cam: RayCamera) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(u, v, w): right, up, backward (w points from lookat to the eye)."""
    w = _normalize(np.asarray(cam.eye, float) - np.asarray(cam.lookat, float))
    u = _normalize(np.cross(np.asarray(cam.vup, float), w))
    return u, np.cross(w, u), w


def camera_rays(cam: RayCamera) -> tuple[np.ndarray, np.ndarray]:
    """Origins (H,W,3) and unit directions (H,W,3) through pixel centres, row 0 on top."""
    u, v, w = camera_basis(cam)
    t = np.tan(np.radians(cam.fov) / 2.0)
    aspect = cam.width / cam.height
    x = 2.0 * (np.arange(cam.width) + 0.5) / cam.width - 1.0
    y = 1.0 - 2.0 * (np.arange(cam.height) + 0.5) / cam.height
    d = (-w + (x[None, :, None] * t * aspect) * u
         + (y[:, None, None] * t) * v)
    d = _normalize(d)
    o = np.broadcast_to(np.asarray(cam.eye, float), d.shape).copy()
    return o, d


def _depth_range(cam: RayCamera, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ray-parameter interval whose view depth (along -w) lies in [near, far]."""
    _, _, w = camera_basis(cam)
    dz = dirs @ -w  # > 0 for every camera ray since fov < 180
    return cam.near / dz, cam.far / dz


def _lights(lights: Sequence[RayLight] | None, eye: Vec) -> list[RayLight]:
    # Mirrors the scene contract: no lights means one point light at the eye.
    if not lights:
        return [RayLight(position=tuple(eye))]
    for li in lights:
        if (li.position is None) == (li.direction is None):
            raise ValueError("RayLight needs exactly one of position / direction")
    return list(lights)


def shade_phong(points: np.ndarray, normals: np.ndarray, eye: Vec,
                lights: Sequence[RayLight] | None, material: RayMaterial,
                front_facing: np.ndarray) -> np.ndarray:
    """Contract Phong formula summed over lights, two-sided, clamped to [0, 1].

    `normals` are the surface's oriented normals; where `front_facing` is
    False the flipped normal is used.
    """
    p = np.asarray(points, float)
    n = _normalize(np.asarray(normals, float))
    n = np.where(np.asarray(front_facing)[..., None], n, -n)
    V = _normalize(np.asarray(eye, float) - p)
    kd, ks, ka = (np.asarray(c, float) for c in (material.kd, material.ks, material.ka))
    col = np.zeros(p.shape, float)
    for li in _lights(lights, eye):
        if li.position is not None:
            L = _normalize(np.asarray(li.position, float) - p)
        else:
            L = np.broadcast_to(_normalize(np.asarray(li.direction, float)), p.shape)
        Hv = _normalize(L + V)
        ndl = np.maximum(np.sum(n * L, axis=-1, keepdims=True), 0.0)
        ndh = np.maximum(np.sum(n * Hv, axis=-1, keepdims=True), 0.0)
        col += ka * np.asarray(li.La, float) + (kd * ndl + ks * ndh ** material.shininess) * np.asarray(li.Le, float)
    return np.clip(col, 0.0, 1.0)


def _compose(cam: RayCamera, hit: np.ndarray, colours: np.ndarray,
             background: Vec) -> tuple[np.ndarray, np.ndarray]:
    img = np.empty((cam.height * cam.width, 3))
    img[:] = np.clip(np.asarray(background, float), 0.0, 1.0)
    img[hit] = colours
    return img.reshape(cam.height, cam.width, 3), hit.reshape(cam.height, cam.width)


def raycast_sphere(cam: RayCamera, lights: Sequence[RayLight] | None,
                   material: RayMaterial, centre: Vec = (0.0, 0.0, 0.0),
                   radius: float = 1.0, background: Vec = (0.0, 0.0, 0.0)
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Image (H,W,3) and coverage mask (H,W) of a sphere, closed form."""
    o, d = (a.reshape(-1, 3) for a in camera_rays(cam))
    tmin, tmax = _depth_range(cam, d)
    c = np.asarray(centre, float)
    b = np.sum(d * (o - c), axis=1)
    disc = b * b - (np.sum((o - c) ** 2, axis=1) - radius * radius)
    s = np.sqrt(np.maximum(disc, 0.0))
    t1, t2 = -b - s, -b + s
    ok1 = (disc >= 0) & (t1 >= tmin) & (t1 <= tmax)
    # If the near hit is clipped (near plane or eye inside), the far one may show.
    ok2 = (disc >= 0) & (t2 >= tmin) & (t2 <= tmax)
    t = np.where(ok1, t1, t2)
    hit = ok1 | ok2
    p = o[hit] + t[hit, None] * d[hit]
    n = (p - c) / radius
    front = np.sum(n * (o[hit] - p), axis=1) > 0
    return _compose(cam, hit, shade_phong(p, n, cam.eye, lights, material, front), background)


def _slab(a: np.ndarray, b: np.ndarray, lo: float, hi: float) -> tuple[np.ndarray, np.ndarray]:
    """t interval where lo <= a + b t <= hi (empty interval as (inf, -inf))."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t0, t1 = (lo - a) / b, (hi - a) / b
    inside = (a >= lo) & (a <= hi)
    par = b == 0
    return (np.where(par, np.where(inside, -np.inf, np.inf), np.minimum(t0, t1)),
            np.where(par, np.where(inside, np.inf, -np.inf), np.maximum(t0, t1)))


def intersect_flag(o: np.ndarray, d: np.ndarray, tmin: np.ndarray, tmax: np.ndarray,
                   W: float = 2.0, H: float = 1.2, D: float = 0.1, K: float = 10.0,
                   phase: float = 0.0, translate: Vec = (0.0, 0.0, 0.0)) -> np.ndarray:
    """Smallest t in [tmin, tmax] where ray (N,3) o + t d hits the flag; NaN on a miss.

    Along a ray x and z are linear in t, so the hit is a root of
    f(t) = z(t) - tz - D sin(theta(t)), theta = K (x(t) - tx)/W + phase, also
    linear in t. Instead of sampling, split [ta, tb] at the critical points of
    f (cos theta = dz/(D theta')), found in closed form: f is monotone between
    them, so each piece holds at most one root and none can be missed; then
    bisect the first piece with a sign change to double precision.
    """
    tx, ty, tz = (float(x) for x in translate)
    ta, tb = np.asarray(tmin, float).copy(), np.asarray(tmax, float).copy()
    for axis, lo, hi in ((0, tx, tx + W), (1, ty, ty + H)):  # u and v in [0, 1]
        s0, s1 = _slab(o[:, axis], d[:, axis], lo, hi)
        ta, tb = np.maximum(ta, s0), np.minimum(tb, s1)
    live = np.isfinite(ta) & np.isfinite(tb) & (ta <= tb)
    ta, tb = np.where(live, ta, 0.0), np.where(live, tb, 0.0)

    th0 = K * (o[:, 0] - tx) / W + phase
    th1 = K * d[:, 0] / W

    def f(t: np.ndarray, i: slice | np.ndarray = slice(None)) -> np.ndarray:
        oi, di = o[i], d[i]
        return oi[:, 2] + t * di[:, 2] - tz - D * np.sin(th0[i] + th1[i] * t)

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

    N, M = breaks.shape
    fb = f(breaks.ravel(), np.repeat(np.arange(N), M)).reshape(N, M)
    change = (fb[:, :-1] * fb[:, 1:] <= 0) & live[:, None]
    hit = change.any(axis=1)
    k = np.argmax(change, axis=1)
    idx = np.nonzero(hit)[0]
    a, b = breaks[idx, k[idx]], breaks[idx, k[idx] + 1]
    fa = fb[idx, k[idx]]
    b = np.where(fa == 0, a, b)  # root exactly at the left end: collapse the bracket
    for _ in range(80):  # interval <= far/2^80: far below 1e-12
        m = 0.5 * (a + b)
        fm = f(m, idx)
        same = np.sign(fm) == np.sign(fa)
        a, fa = np.where(same, m, a), np.where(same, fm, fa)
        b = np.where(same, b, m)
    t = np.full(N, np.nan)
    t[idx] = np.where(fa == 0, a, 0.5 * (a + b))
    return t


def raycast_flag(cam: RayCamera, lights: Sequence[RayLight] | None,
                 material: RayMaterial, W: float = 2.0, H: float = 1.2,
                 D: float = 0.1, K: float = 10.0, phase: float = 0.0,
                 translate: Vec = (0.0, 0.0, 0.0), background: Vec = (0.0, 0.0, 0.0)
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Image and mask of the flag r(u,v) = [uW, vH, D sin(Ku + phase)] + translate."""
    o, d = (a.reshape(-1, 3) for a in camera_rays(cam))
    tmin, tmax = _depth_range(cam, d)
    t = intersect_flag(o, d, tmin, tmax, W, H, D, K, phase, translate)
    hit = np.isfinite(t)
    p = o[hit] + t[hit, None] * d[hit]
    uu = (p[:, 0] - float(translate[0])) / W
    # dr/du x dr/dv direction: the flag's front faces +z.
    n = np.stack([-K * D * np.cos(K * uu + phase), np.zeros_like(uu), np.full_like(uu, W)], axis=1)
    front = np.sum(n * (o[hit] - p), axis=1) > 0
    return _compose(cam, hit, shade_phong(p, n, cam.eye, lights, material, front), background)


def compare(render_rgb_uint8: np.ndarray, ref_image: np.ndarray, ref_mask: np.ndarray,
            *, band: int = 1, background: Vec | None = None) -> dict:
    """Compare a rendered image with a reference (image, mask).

    The render may be uint8 (divided by 255) or float in [0, 1]; RGBA drops A.
    Render coverage: pixels differing from the background by > 1/255 in any
    channel (so a surface shaded exactly the background colour reads as
    uncovered). `background` defaults to the reference's colour outside its
    mask, else black. The silhouette band: pixels whose (2 band + 1)^2
    neighbourhood in ref_mask is not uniform (image borders padded by edge).

    Returns: mean_abs_error / max_abs_error (per channel, [0, 1] units) over
    pixels covered in both and outside the band (0.0 if none), iou of render
    coverage vs ref_mask (1.0 if both empty), and the counts n_compared,
    n_ref, n_render, n_band, n_intersection, n_union.
    """
    r = np.asarray(render_rgb_uint8)[..., :3]
    r = r.astype(np.float64) / 255.0 if r.dtype == np.uint8 else r.astype(np.float64)
    ref = np.asarray(ref_image, float)[..., :3]
    m = np.asarray(ref_mask, bool)
    if r.shape != ref.shape or m.shape != ref.shape[:2]:
        raise ValueError(f"shape mismatch: render {r.shape}, ref {ref.shape}, mask {m.shape}")
    if background is None:
        background = ref[~m][0] if (~m).any() else (0.0, 0.0, 0.0)
    covered = np.any(np.abs(r - np.asarray(background, float)) > 1.0 / 255.0, axis=-1)

    Hh, Ww = m.shape
    pad = np.pad(m, band, mode="edge")
    lo, hi = m.copy(), m.copy()
    for dy in range(2 * band + 1):
        for dx in range(2 * band + 1):
            win = pad[dy:dy + Hh, dx:dx + Ww]
            lo &= win
            hi |= win
    in_band = lo != hi

    sel = covered & m & ~in_band
    err = np.abs(r - ref)[sel]
    inter, union = int((covered & m).sum()), int((covered | m).sum())
    return {
        "mean_abs_error": float(err.mean()) if err.size else 0.0,
        "max_abs_error": float(err.max()) if err.size else 0.0,
        "iou": inter / union if union else 1.0,
        "n_compared": int(sel.sum()),
        "n_ref": int(m.sum()),
        "n_render": int(covered.sum()),
        "n_band": int(in_band.sum()),
        "n_intersection": inter,
        "n_union": union,
    }
