"""Exact analytic reference renderer (numpy ray casting): the truth for image tests
and accuracy benchmarks.

Written from the scene contract only, deliberately sharing no code with
vkpipe's surfaces, transforms, tessellation or renderer, so that agreement
between the two is evidence rather than a tautology. One ray per pixel
through the pixel centre (or through a sub-pixel offset, for supersampling),
near/far planes clip on view depth like a rasterizer, contract Phong and NPR
shading with two-sided lighting, colour clamped to [0, 1].

Single surfaces: raycast_sphere, raycast_flag. Whole scenes: raycast_scene
(and cast_scene, which also returns alpha) with RayObject (any surface of
vkpipe.reference.geometry, model transform T R S, culling, phong or npr,
checker or image texture, opacity composited back to front in exact ray
order). Surfaces, transforms and all-hit intersections live in geometry.py,
lights, materials, textures and the shading formulas in shade.py; whole
contract Scenes are rendered by vkpipe.reference.render_reference. ``compare``
(a render against a reference image and mask) is vkpipe.compare's
``compare_with_reference``, re-exported.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Sequence

import numpy as np

from ..compare import compare_with_reference as compare, silhouette_band  # noqa: F401  (re-exported)
from ..shapes import Surface
from ..shapes.flag import flag_ray_roots
from .geometry import (  # noqa: F401  (re-exported)
    CLOSED, Hits, Transform, bounding_sphere, intersect_surface, model_matrix, rotation_matrix,
)
from .shade import (  # noqa: F401  (re-exported)
    CHECKER_A, CHECKER_B, SHADERS, RayLight, RayMaterial, bilinear, checker_cells, checker_colour,
    checker_index, checker_interior, lights_or_default, normalize, shade_npr, shade_phong, shader_for,
    texture_colour,
)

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


def camera_basis(cam: RayCamera) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(u, v, w): right, up, backward (w points from lookat to the eye)."""
    w = normalize(np.asarray(cam.eye, float) - np.asarray(cam.lookat, float))
    u = normalize(np.cross(np.asarray(cam.vup, float), w))
    return u, np.cross(w, u), w


Window = tuple[int, int, int, int]   # (row0, row1, col0, col1), half-open, in pixels


def full_window(cam: RayCamera) -> Window:
    return 0, cam.height, 0, cam.width


def camera_rays(cam: RayCamera, offset: tuple[float, float] = (0.0, 0.0), window: Window | None = None
                ) -> tuple[np.ndarray, np.ndarray]:
    """Origins (H,W,3) and unit directions (H,W,3) through pixel centres, row 0 on top.

    ``offset`` (dx, dy) in pixels moves every ray off the centre: right and down.
    ``window`` (row0, row1, col0, col1) limits them to those rows and columns
    (the arrays are then (row1 - row0, col1 - col0, 3)); each ray is computed by
    the same element-wise arithmetic as in the whole image, so a tile's rays are
    bit-identical to the whole image's."""
    r0, r1, c0, c1 = full_window(cam) if window is None else window
    u, v, w = camera_basis(cam)
    t = np.tan(np.radians(cam.fov) / 2.0)
    aspect = cam.width / cam.height
    x = 2.0 * (np.arange(c0, c1) + 0.5 + offset[0]) / cam.width - 1.0
    y = 1.0 - 2.0 * (np.arange(r0, r1) + 0.5 + offset[1]) / cam.height
    d = (-w + (x[None, :, None] * t * aspect) * u
         + (y[:, None, None] * t) * v)
    d = normalize(d)
    o = np.broadcast_to(np.asarray(cam.eye, float), d.shape).copy()
    return o, d


def _depth_range(cam: RayCamera, dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ray-parameter interval whose view depth (along -w) lies in [near, far]."""
    _, _, w = camera_basis(cam)
    dz = dirs @ -w  # > 0 for every camera ray since fov < 180
    return cam.near / dz, cam.far / dz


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


def intersect_flag(o: np.ndarray, d: np.ndarray, tmin: np.ndarray, tmax: np.ndarray,
                   W: float = 2.0, H: float = 1.2, D: float = 0.1, K: float = 10.0,
                   phase: float = 0.0, translate: Vec = (0.0, 0.0, 0.0)) -> np.ndarray:
    """Smallest t in [tmin, tmax] where ray (N,3) o + t d hits the flag; NaN on a miss.

    The first of :func:`vkpipe.shapes.flag.flag_ray_roots` (every root, each bisected to double
    precision on a piece where f is monotone, so none can be missed).
    """
    return flag_ray_roots(o, d, tmin, tmax, W, H, D, K, phase, translate)[:, 0]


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


@dataclass
class RayObject:
    """One scene object, as the contract's [[object]] (M = T R S).

    cull None means the contract's default: "back" for closed surfaces,
    "none" for open ones. texture, if given, replaces material.texture.
    """
    surface: str
    params: dict = field(default_factory=dict)
    material: RayMaterial = field(default_factory=RayMaterial)
    cull: str | None = None  # "back" | "front" | "none"
    opacity: float = 1.0
    shading: str = "phong"  # "phong" | "npr", or a shading model's name (its reference's)
    texture: tuple | None = None
    scale: float | Vec = (1.0, 1.0, 1.0)
    rotate: tuple[Vec, float] = ((0.0, 1.0, 0.0), 0.0)
    translate: Vec = (0.0, 0.0, 0.0)
    # The shape itself, for one that its name and params do not make (a formula, a mesh).
    shape: Surface | None = None

    def geometry(self) -> "str | Surface":
        return self.surface if self.shape is None else self.shape

    def culling(self) -> str:
        closed = self.surface in CLOSED if self.shape is None else self.shape.closed
        c = self.cull or ("back" if closed else "none")
        if c not in ("back", "front", "none"):
            raise ValueError(f"cull must be back, front or none, got {c!r}")
        return c

    def shade_material(self) -> RayMaterial:
        return self.material if self.texture is None else replace(self.material, texture=tuple(self.texture))

    def transform(self) -> Transform:
        return Transform.from_srt(self.scale, self.rotate, self.translate)

    def world_bounds(self) -> tuple[np.ndarray, float]:
        """World (centre, radius) of a sphere containing the object."""
        centre, radius = bounding_sphere(self.geometry(), self.params)
        tr = self.transform()
        return tr.point_to_world(centre), float(radius * np.linalg.norm(tr.linear, 2))


def object_hits(obj: RayObject, o: np.ndarray, d: np.ndarray, tmin: np.ndarray,
                tmax: np.ndarray, eye: Vec) -> Hits:
    """Every hit of rays (N,3) on obj within [tmin, tmax] that survives its culling."""
    h = intersect_surface(obj.geometry(), obj.params, o, d, tmin, tmax, obj.transform(), eye)
    cull = obj.culling()
    if cull == "back":
        return h.keep(h.front)
    if cull == "front":
        return h.keep(~h.front)
    return h


def shade_hits(obj: RayObject, cam: RayCamera, lights: Sequence[RayLight] | None,
               p: np.ndarray, n: np.ndarray, uv: np.ndarray, front: np.ndarray) -> np.ndarray:
    """obj's shading (:func:`shader_for`) at world points p with oriented normals n."""
    return shader_for(obj.shading)(p, n, cam.eye, lights, obj.shade_material(), front, uv)


def screen_rect(cam: RayCamera, obj: RayObject, offset: tuple[float, float] = (0.0, 0.0)
                ) -> tuple[int, int, int, int] | None:
    """Pixel rectangle (i0, i1, j0, j1), inclusive, whose rays (moved by ``offset``)
    can meet obj: its bounding sphere's projection plus a pixel of margin; the
    whole image if the sphere reaches the eye plane, None if it is empty or
    lies beyond the near or far plane."""
    centre, radius = obj.world_bounds()
    u, v, w = camera_basis(cam)
    rel = centre - np.asarray(cam.eye, float)
    xv, yv, depth = float(rel @ u), float(rel @ v), float(-(rel @ w))
    W, H = cam.width, cam.height
    if depth + radius < cam.near or depth - radius > cam.far:
        return None
    if depth - radius <= 1e-9 * max(1.0, radius):
        return 0, W - 1, 0, H - 1
    t = np.tan(np.radians(cam.fov) / 2.0)

    def extent(c: float, scale: float) -> tuple[float, float]:
        alpha, beta = np.arctan2(c, depth), np.arcsin(radius / np.hypot(c, depth))
        return np.tan(alpha - beta) / scale, np.tan(alpha + beta) / scale

    x_lo, x_hi = extent(xv, t * W / H)
    y_lo, y_hi = extent(yv, t)
    i0 = max(0, int(np.floor((x_lo + 1) * W / 2 - 0.5 - offset[0])) - 1)
    i1 = min(W - 1, int(np.ceil((x_hi + 1) * W / 2 - 0.5 - offset[0])) + 1)
    j0 = max(0, int(np.floor((1 - y_hi) * H / 2 - 0.5 - offset[1])) - 1)
    j1 = min(H - 1, int(np.ceil((1 - y_lo) * H / 2 - 0.5 - offset[1])) + 1)
    if i0 > i1 or j0 > j1:
        return None
    return i0, i1, j0, j1


def screen_rows(cam: RayCamera, obj: RayObject, offset: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """Flat pixel indices (sorted) of :func:`screen_rect`."""
    return window_rows(screen_rect(cam, obj, offset), full_window(cam))


def window_rows(rect: tuple[int, int, int, int] | None, window: Window) -> np.ndarray:
    """Flat indices (sorted) within ``window`` (row-major, its own width) of the
    pixels of ``rect`` (i0, i1, j0, j1 inclusive, as :func:`screen_rect`) inside it."""
    if rect is None:
        return np.zeros(0, np.int64)
    r0, r1, c0, c1 = window
    i0, i1, j0, j1 = max(rect[0], c0), min(rect[1], c1 - 1), max(rect[2], r0), min(rect[3], r1 - 1)
    if i0 > i1 or j0 > j1:
        return np.zeros(0, np.int64)
    return (np.arange(j0 - r0, j1 - r0 + 1)[:, None] * (c1 - c0) + np.arange(i0 - c0, i1 - c0 + 1)[None, :]).ravel()


def rays_at(cam: RayCamera, px: np.ndarray, py: np.ndarray) -> np.ndarray:
    """Unit ray directions (N,3) through image points (px, py) in pixels from the
    top-left corner (pixel (i, j) has its centre at (i + ½, j + ½))."""
    u, v, w = camera_basis(cam)
    t = np.tan(np.radians(cam.fov) / 2.0)
    x = (2.0 * np.asarray(px, float) / cam.width - 1.0) * t * cam.width / cam.height
    y = (1.0 - 2.0 * np.asarray(py, float) / cam.height) * t
    return normalize(-w + x[:, None] * u + y[:, None] * v)


def covered_at(cam: RayCamera, objects: Sequence[RayObject], px: np.ndarray, py: np.ndarray) -> np.ndarray:
    """Whether the ray through each image point (px, py) (pixels) hits any object
    (within near/far, after culling): the exact coverage, at any sub-pixel point."""
    px, py = np.asarray(px, float).ravel(), np.asarray(py, float).ravel()
    out = np.zeros(px.size, bool)
    eye = np.asarray(cam.eye, float)
    for ob in objects:
        rect = screen_rect(cam, ob)
        if rect is None:
            continue
        i0, i1, j0, j1 = rect
        sel = np.nonzero(~out & (px >= i0) & (px < i1 + 1) & (py >= j0) & (py < j1 + 1))[0]
        if not sel.size:
            continue
        d = rays_at(cam, px[sel], py[sel])
        tmin, tmax = _depth_range(cam, d)
        h = object_hits(ob, np.broadcast_to(eye, d.shape), d, tmin, tmax, cam.eye)
        out[sel] = h.valid.any(axis=1)
    return out


@dataclass
class SceneCast:
    """One ray per pixel: colour (H,W,3), alpha (H,W), mask (H,W) any surviving
    hit, uv (H,W,2) of the nearest opaque hit (NaN elsewhere)."""
    colour: np.ndarray
    alpha: np.ndarray
    mask: np.ndarray
    uv: np.ndarray


def cast_scene(cam: RayCamera, lights: Sequence[RayLight] | None, objects: Sequence[RayObject],
               background: Vec = (0.0, 0.0, 0.0), *, offset: tuple[float, float] = (0.0, 0.0),
               background_alpha: float = 1.0, window: Window | None = None,
               rects: Sequence[tuple[int, int, int, int] | None] | None = None) -> SceneCast:
    """Ray cast a scene through pixel centres moved by ``offset`` (pixels).

    ``window`` (row0, row1, col0, col1) casts only the rays of that tile (the
    result is the tile's shape): every ray is traced on its own, so a tile is
    bit-identical to the same pixels of the whole image, and memory scales with
    the tile, not the image. ``rects`` are the objects' :func:`screen_rect` for
    this ``offset``, when the caller has them (one per object, for many tiles).

    Near/far clip on view depth, per-object culling ("back" drops hits seen
    from the back, "front" those seen from the front). The nearest surviving
    opaque hit (opacity >= 1) is shaded; every surviving translucent hit
    nearer than it is composited over it back to front in exact t order,
    c = src a + dst (1 - a), and alpha = a + alpha_dst (1 - a) (the blend of
    the renderer: src alpha ONE, dst ONE_MINUS_SRC_ALPHA). Opaque hits have
    alpha 1, the background ``background_alpha``. Back-face hits are lit with
    the flipped normal. Each object is intersected only with the rays of its
    screen rectangle (:func:`screen_rows`).
    """
    window = full_window(cam) if window is None else window
    if rects is None:
        rects = [screen_rect(cam, ob, offset) for ob in objects]
    _, d = camera_rays(cam, offset, window)
    d = d.reshape(-1, 3)
    tmin, tmax = _depth_range(cam, d)
    eye = np.asarray(cam.eye, float)
    N = len(d)
    near_t, near_obj, near_k = np.full(N, np.inf), np.full(N, -1), np.zeros(N, np.int64)
    cast: list[tuple[np.ndarray, Hits] | None] = []
    for i, ob in enumerate(objects):
        rows = window_rows(rects[i], window)
        if not rows.size:
            cast.append(None)
            continue
        h = object_hits(ob, np.broadcast_to(eye, (rows.size, 3)), d[rows], tmin[rows], tmax[rows], cam.eye)
        cast.append((rows, h))
        if ob.opacity >= 1.0:
            tt = np.where(h.valid, h.t, np.inf)
            k = np.argmin(tt, axis=1)
            best = tt[np.arange(rows.size), k]
            better = best < near_t[rows]  # ties: the earlier object wins
            near_t[rows[better]] = best[better]
            near_obj[rows[better]] = i
            near_k[rows[better]] = k[better]

    col = np.empty((N, 3))
    col[:] = np.clip(np.asarray(background, float), 0.0, 1.0)
    alpha = np.full(N, float(background_alpha))
    uv_img = np.full((N, 2), np.nan)
    for i, item in enumerate(cast):
        if item is None or objects[i].opacity < 1.0:
            continue
        rows, h = item
        local = np.nonzero(near_obj[rows] == i)[0]
        if local.size:
            g, k = rows[local], near_k[rows[local]]
            col[g] = shade_hits(objects[i], cam, lights, h.p[local, k], h.n[local, k],
                                h.uv[local, k], h.front[local, k])
            uv_img[g] = h.uv[local, k]
            alpha[g] = 1.0
    mask = near_obj >= 0

    # Translucent layers: (pixel, t, colour, alpha) per hit, composited far to near.
    g_all, t_all, c_all, a_all = [], [], [], []
    for i, item in enumerate(cast):
        if item is None or objects[i].opacity >= 1.0:
            continue
        rows, h = item
        sel = h.valid & (h.t < near_t[rows][:, None])
        local, k = np.nonzero(sel)
        if not local.size:
            continue
        g_all.append(rows[local])
        t_all.append(h.t[local, k])
        c_all.append(shade_hits(objects[i], cam, lights, h.p[local, k], h.n[local, k],
                                h.uv[local, k], h.front[local, k]))
        a_all.append(np.full(local.size, float(objects[i].opacity)))
    if g_all:
        g, t, c, a = (np.concatenate(x) for x in (g_all, t_all, c_all, a_all))
        order = np.lexsort((-t, g))  # per pixel, far first; stable for equal t
        g, c, a = g[order], c[order], a[order]
        mask[g] = True
        start = np.r_[0, np.nonzero(np.diff(g))[0] + 1]
        rank = np.arange(g.size) - np.repeat(start, np.diff(np.r_[start, g.size]))
        for j in range(int(rank.max()) + 1):
            s = rank == j
            gj, aj = g[s], a[s]
            col[gj] = c[s] * aj[:, None] + col[gj] * (1.0 - aj[:, None])
            alpha[gj] = aj + alpha[gj] * (1.0 - aj)

    shape = (window[1] - window[0], window[3] - window[2])
    return SceneCast(col.reshape(shape + (3,)), alpha.reshape(shape), mask.reshape(shape),
                     uv_img.reshape(shape + (2,)))


def raycast_scene(cam: RayCamera, lights: Sequence[RayLight] | None, objects: Sequence[RayObject],
                  background: Vec = (0.0, 0.0, 0.0), return_uv: bool = False):
    """Image (H,W,3) and mask (H,W) of a scene; with return_uv also uv (H,W,2).

    See :func:`cast_scene` (one ray through each pixel centre). mask: any
    surviving hit. uv: the nearest opaque hit's (u, v), NaN elsewhere.
    """
    res = cast_scene(cam, lights, objects, background)
    return (res.colour, res.mask, res.uv) if return_uv else (res.colour, res.mask)
