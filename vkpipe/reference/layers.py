"""The reference's layers: linear colour and the AOVs of ``Renderer.render_layers``,
exact, by ray casting the continuous surfaces.

    from vkpipe.reference.layers import reference_layers
    layers = reference_layers(scene, ("depth", "normal", "id", "uv"))

The AOVs are those of the nearest surface on the ray through each pixel centre,
whatever its opacity (after culling and the near/far planes), as the
rasterizer's AOV pass defines them:

- ``depth`` (H, W) float32: view-space distance along −w, t·(d·−w) for the unit
  ray direction d; +inf where the ray meets nothing;
- ``normal`` (H, W, 3) float32: the world-space unit normal of the side facing
  the camera (the outward normal, flipped where the back is seen; a mesh's
  interpolated normal, flipped where its triangle's winding faces away); 0
  where empty;
- ``id`` (H, W) int32: the index in ``scene.objects``; −1 where empty (equal t:
  the earlier object, as the colour's tie rule);
- ``uv`` (H, W, 2) float32: the hit's (u, v); 0 where empty.

``color`` is the reference image (vkpipe.reference.render) before the sRGB
encoding, so linear as render_layers' float colour, clamped to [0, 1] as the
reference's shading is. Traced in tiles, so memory follows the tile.
:func:`surface_hits` is the per-object intersector vkpipe.aov_exact refines the
rasterizer's AOVs with.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from ..aovs import AOV_NAMES, AOVS, check_aovs
from ..shading import MODELS
from .raycast import RayCamera, RayObject, _depth_range, camera_basis, object_hits, rays_at, screen_rect
from .render import TILE, _Tracer, _windows

RAY_CHUNK = 1 << 16
"""Rays intersected with one object at a time: the hit arrays stay a few tens of MB."""


def scene_geometry(scene) -> tuple[RayCamera, list[RayObject]]:
    """The camera and every object of a vkpipe Scene as the ray caster's, geometry only
    (no texture is read): what the AOVs need."""
    image, cam = scene.image, scene.camera
    far = float("inf") if getattr(image, "depth_mode", "") == "reversed_infinite" else cam.far
    camera = RayCamera(eye=tuple(cam.eye), lookat=tuple(cam.lookat), vup=tuple(cam.vup), fov=cam.fov,
                       near=cam.near, far=far, width=image.width, height=image.height)
    objects = [RayObject(surface=obj.surface, params=dict(obj.params), cull=obj.cull,
                         opacity=float(obj.material.opacity), shading=MODELS[obj.material.shading].reference,
                         scale=tuple(obj.scale), rotate=(tuple(obj.rotate.axis), float(obj.rotate.angle)),
                         translate=tuple(obj.translate), shape=obj.shape if obj.shape.object_keys else None)
               for obj in scene.objects]
    return camera, objects


@dataclasses.dataclass
class SurfaceHits:
    """Every hit (after culling) of N pixel-centre rays on one object, K slots per ray
    sorted by t: depth (N, K) view distance, NaN in unused slots; normal (N, K, 3) unit,
    facing the camera; uv (N, K, 2)."""
    depth: np.ndarray
    normal: np.ndarray
    uv: np.ndarray


def surface_hits(cam: RayCamera, obj: RayObject, columns: np.ndarray, rows: np.ndarray,
                 depth_window: tuple[np.ndarray, np.ndarray] | None = None) -> SurfaceHits:
    """Every hit of the rays through the centres of pixels (columns, rows) on ``obj``, within
    the near/far planes, after its culling (vkpipe.reference.raycast.object_hits).
    ``depth_window`` (low, high), one pair per ray, narrows each ray to the view depths
    between them (less root finding where only those are wanted)."""
    columns, rows = np.asarray(columns).ravel(), np.asarray(rows).ravel()
    _, _, w = camera_basis(cam)
    eye = np.asarray(cam.eye, float)
    parts = []
    for start in range(0, columns.size, RAY_CHUNK):
        part = slice(start, start + RAY_CHUNK)
        d = rays_at(cam, columns[part] + 0.5, rows[part] + 0.5)
        tmin, tmax = _depth_range(cam, d)
        if depth_window is not None:
            along = d @ -w
            tmin = np.maximum(tmin, np.asarray(depth_window[0], float)[part] / along)
            tmax = np.minimum(tmax, np.asarray(depth_window[1], float)[part] / along)
        h = object_hits(obj, np.broadcast_to(eye, d.shape), d, tmin, tmax, cam.eye)
        depth = h.t * (d @ -w)[:, None]
        normal = np.where(h.front[..., None], h.n, -h.n)
        parts.append(SurfaceHits(depth, normal, h.uv))
    if not parts:
        return SurfaceHits(np.zeros((0, 1)), np.zeros((0, 1, 3)), np.zeros((0, 1, 2)))
    width = max(p.depth.shape[1] for p in parts)

    def joined(name: str, tail: tuple[int, ...]) -> np.ndarray:
        out = []
        for p in parts:
            a = getattr(p, name)
            pad = np.full((a.shape[0], width - a.shape[1]) + tail, np.nan)
            out.append(np.concatenate([a, pad], axis=1))
        return np.concatenate(out)

    return SurfaceHits(joined("depth", ()), joined("normal", (3,)), joined("uv", (2,)))


def nearest_surfaces(scene, window: tuple[int, int, int, int] | None = None) -> dict[str, np.ndarray]:
    """depth, normal, id, uv (float64; id int) of the nearest surface on each pixel-centre
    ray of ``window`` (row0, row1, col0, col1; default the whole image)."""
    cam, objects = scene_geometry(scene)
    r0, r1, c0, c1 = (0, cam.height, 0, cam.width) if window is None else window
    h, w = r1 - r0, c1 - c0
    depth, normal, uv = (AOVS[name].empty_layer(h, w).astype(np.float64) for name in ("depth", "normal", "uv"))
    ids = AOVS["id"].empty_layer(h, w).astype(np.int64)
    for index, obj in enumerate(objects):
        rect = screen_rect(cam, obj)
        if rect is None:
            continue
        i0, i1, j0, j1 = max(rect[0], c0), min(rect[1], c1 - 1), max(rect[2], r0), min(rect[3], r1 - 1)
        if i0 > i1 or j0 > j1:
            continue
        jj, ii = np.meshgrid(np.arange(j0, j1 + 1), np.arange(i0, i1 + 1), indexing="ij")
        jj, ii = jj.ravel(), ii.ravel()
        hits = surface_hits(cam, obj, ii, jj)
        near = np.where(np.isfinite(hits.depth), hits.depth, np.inf)
        k = np.argmin(near, axis=1)
        best = near[np.arange(k.size), k]
        local_r, local_c = jj - r0, ii - c0
        better = best < depth[local_r, local_c]        # equal depth: the earlier object stays
        sel = np.nonzero(better)[0]
        rr, cc, ks = local_r[sel], local_c[sel], k[sel]
        depth[rr, cc] = best[sel]
        normal[rr, cc] = hits.normal[sel, ks]
        uv[rr, cc] = hits.uv[sel, ks]
        ids[rr, cc] = index
    return {"depth": depth, "normal": normal, "id": ids, "uv": uv}


def reference_aovs(scene, aovs: Sequence[str] = AOV_NAMES, *, tile: int = TILE) -> dict[str, np.ndarray]:
    """The asked AOVs of the whole image (dtypes of render_layers), traced tile by tile."""
    aovs = check_aovs(aovs)
    H, W = scene.image.height, scene.image.width
    out = {name: np.empty((H, W) + AOVS[name].shape, AOVS[name].dtype) for name in aovs}
    if not aovs:
        return out
    for r0 in range(0, H, tile):
        for window in _windows(W, (r0, min(r0 + tile, H)), tile):
            part = nearest_surfaces(scene, window)
            for name in aovs:
                out[name][window[0]:window[1], window[2]:window[3]] = part[name]
    return out


def reference_colour(scene, supersample: int = 1, *, tile: int = TILE) -> np.ndarray:
    """The reference image (render_reference) before its sRGB encoding: linear, float32."""
    tracer = dataclasses.replace(_Tracer.of(scene, supersample), srgb=False)
    H, W = scene.image.height, scene.image.width
    image = np.empty((H, W, 4 if tracer.alpha_out else 3), np.float32)
    for r0 in range(0, H, tile):
        for window in _windows(W, (r0, min(r0 + tile, H)), tile):
            image[window[0]:window[1], window[2]:window[3]] = tracer.tile(window)["image"]
    return image


def reference_layers(scene, aovs: Sequence[str] = (), supersample: int = 1) -> dict[str, np.ndarray]:
    """render_layers' dict, from the exact reference: "color" (linear, ``supersample`` ×
    ``supersample`` rays per pixel) and the AOVs asked (one ray per pixel centre)."""
    layers = {"color": reference_colour(scene, supersample)}
    layers.update(reference_aovs(scene, aovs))
    return layers
