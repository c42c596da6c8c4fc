"""Exact AOVs: the rasterizer's depth, normal and uv refined to the continuous surface.

``Renderer.render_layers(..., exact=True)`` calls :func:`refine_layers` after
its AOV pass. The raster's values are those of the tessellated surface, off by
the chord error (a fraction of a pixel on screen, but depth along a grazing ray
and normals between vertices show it). Here each covered pixel's ray through
its centre is intersected with the exact surface of the object the raster saw
there (its ``id``), with the reference's intersectors (vkpipe.reference: every
root, converged to double precision), after the object's culling and within
the near/far planes. The object's FIRST root along the ray is taken, searched
between the near plane and ``REFINE_TOLERANCE`` of the object's size beyond the
raster depth: the visible part of the continuous surface, also where a
chord-cut sheet puts the raster depth nearer a hidden farther root (near a
silhouette, or both sides of a cull = "none" surface). Its view depth, the
unit normal of the side facing the camera and (u, v) replace the raster's.
Where the exact surface has no root there (a silhouette pixel the tessellation
covers and the surface does not), the raster's values stay. Meshes are
triangles in both, so exact already: they are left as they are.

Without an ``id`` layer each covered pixel (finite depth, else a non-zero
normal) is matched against every object whose screen rectangle holds it, and
the nearest first root wins; with ``uv`` alone nothing tells a
covered pixel, and the raster's uv stay.
"""
from __future__ import annotations

from collections.abc import MutableMapping

import numpy as np

from .reference.layers import scene_geometry, surface_hits
from .reference.raycast import screen_rect

REFINE_TOLERANCE = 0.5
"""A root farther than this fraction of the object's world bounding radius beyond the
raster depth is another part of the surface, not the one the raster drew. Generous:
along a grazing ray the chord error of a coarse grid shows many times over (a 12 x 6
sphere's raster depth is off by a quarter of its radius a pixel inside the silhouette)."""
EXACT_AOVS = ("depth", "normal", "uv")


def refine_layers(scene, layers: MutableMapping[str, np.ndarray]) -> None:
    """Replace, in place, ``layers``' depth, normal and uv (those present) of every
    covered pixel by the exact surface's along that pixel's ray (see the module doc).
    ``layers`` is render_layers' dict; "color" and "id" are read only."""
    present = [name for name in EXACT_AOVS if name in layers]
    if not present:
        return
    cam, objects = scene_geometry(scene)
    raster_depth = layers.get("depth")
    ids = layers.get("id")
    H, W = cam.height, cam.width
    if ids is not None:
        owner = np.asarray(ids).reshape(-1)
    else:
        if raster_depth is not None:
            covered = np.isfinite(raster_depth).reshape(-1)
        elif "normal" in layers:
            covered = np.any(layers["normal"] != 0, axis=2).reshape(-1)
        else:
            return
        owner = None
    flat_depth = None if raster_depth is None else np.asarray(raster_depth, np.float64).reshape(-1)
    score = np.full(H * W, np.inf)          # depth of the first root chosen so far
    chosen_depth = np.full(H * W, np.nan)
    chosen_normal = np.full((H * W, 3), np.nan)
    chosen_uv = np.full((H * W, 2), np.nan)
    for index, obj in enumerate(objects):
        if obj.shape is not None and not obj.shape.gridded:
            continue                          # a mesh: the raster's triangles are the surface
        if owner is not None:
            pixels = np.nonzero(owner == index)[0]
        else:
            pixels = _in_rect(screen_rect(cam, obj), W, covered)
        if not pixels.size:
            continue
        rows, columns = np.divmod(pixels, W)
        if flat_depth is not None:
            # The visible exact surface is this object's FIRST root along the ray, not the
            # root nearest the raster depth: a chord-cut sheet can put the raster depth
            # between two roots, nearer the hidden one. Roots beyond raster + tolerance
            # are another part of the surface (a silhouette pixel the exact surface misses),
            # and the intersector searches [near, raster + tolerance] alone.
            tolerance = REFINE_TOLERANCE * obj.world_bounds()[1]
            raster = flat_depth[pixels]
            hits = surface_hits(cam, obj, columns, rows, (np.full_like(raster, -np.inf), raster + tolerance))
        else:
            hits = surface_hits(cam, obj, columns, rows)
        nearest = np.where(np.isfinite(hits.depth), hits.depth, np.inf)
        slot = np.argmin(nearest, axis=1)
        best = nearest[np.arange(slot.size), slot]
        take = np.nonzero(np.isfinite(best) & (best < score[pixels]))[0]
        where, slot = pixels[take], slot[take]
        score[where] = best[take]
        chosen_depth[where] = hits.depth[take, slot]
        chosen_normal[where] = hits.normal[take, slot]
        chosen_uv[where] = hits.uv[take, slot]
    found = np.isfinite(chosen_depth)
    for name, values in (("depth", chosen_depth), ("normal", chosen_normal), ("uv", chosen_uv)):
        if name in layers:
            layer = layers[name]
            flat = layer.reshape(H * W, -1)
            flat[found] = values[found].reshape(-1, flat.shape[1]).astype(layer.dtype)
            if not np.shares_memory(flat, layer):
                layers[name] = flat.reshape(layer.shape)


def _in_rect(rect, width: int, covered: np.ndarray) -> np.ndarray:
    """Flat indices of the covered pixels inside ``rect`` (screen_rect's, inclusive)."""
    if rect is None:
        return np.zeros(0, np.int64)
    i0, i1, j0, j1 = rect
    rows, columns = np.divmod(np.nonzero(covered)[0], width)
    inside = (columns >= i0) & (columns <= i1) & (rows >= j0) & (rows <= j1)
    return rows[inside] * width + columns[inside]
