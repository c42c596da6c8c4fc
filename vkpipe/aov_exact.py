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

The exact AOVs follow the continuous surface, so their coverage may differ from
the colour's at silhouettes: a coarse grid's polygon lies inside the surface's
outline, and the empty pixels between them are filled ring by ring (with an
``id`` layer): an empty pixel beside an object's pixels is intersected with
that object, and its first root gives it depth, normal, uv and id (the nearest
object's where several border it), until a ring finds no root (at most
``RINGS``). Pixels the raster covers beyond the surface's outline keep the
raster's values, so the exact coverage is the raster's grown to the surface's.

Without an ``id`` layer each covered pixel (finite depth, else a non-zero
normal) is matched against every object whose screen rectangle holds it, and
the nearest first root wins; with ``uv`` alone nothing tells a covered pixel,
and the raster's uv stay.
"""
from __future__ import annotations

from collections.abc import MutableMapping

import numpy as np

from .aovs import AOV_NAMES, EXACT_AOVS as REFINED_AOVS
from .reference.layers import scene_geometry, surface_hits
from .reference.raycast import screen_rect

REFINE_TOLERANCE = 0.5
"""A root farther than this fraction of the object's world bounding radius beyond the
raster depth is another part of the surface, not the one the raster drew. Generous:
along a grazing ray the chord error of a coarse grid shows many times over (a 12 x 6
sphere's raster depth is off by a quarter of its radius a pixel inside the silhouette)."""
RINGS = 64
"""At most this many rings of empty pixels around each object's pixels are searched for
its exact surface; a ring that finds none ends the search. A coarse grid's outline lies
up to a chord's sagitta inside the surface's, which grows with the image: 4 pixels for a
12 x 6 sphere at 320 x 240, 7 at 640 x 480."""
EXACT_AOVS = tuple(name for name in AOV_NAMES if name in REFINED_AOVS)    # depth, normal, uv


def refine_layers(scene, layers: MutableMapping[str, np.ndarray], rings: int = RINGS) -> None:
    """Replace, in place, ``layers``' depth, normal and uv (those present) of every
    covered pixel by the exact surface's along that pixel's ray, and with an ``id``
    layer fill up to ``rings`` rings of empty pixels around each object with its exact
    surface (see the module doc). "color" is read only; "id" changes only where a
    ring fills an empty pixel."""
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
    chosen = _Chosen(H * W)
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
        window = None
        if flat_depth is not None:
            # The visible exact surface is this object's first root along the ray, not the
            # root nearest the raster depth: a chord-cut sheet can put the raster depth
            # between two roots, nearer the hidden one. Roots beyond raster + tolerance
            # are another part of the surface (a silhouette pixel the exact surface misses).
            raster = flat_depth[pixels]
            window = (np.full_like(raster, -np.inf), raster + REFINE_TOLERANCE * obj.world_bounds()[1])
        chosen.offer(pixels, surface_hits(cam, obj, columns, rows, window))
    found = np.isfinite(chosen.depth)
    _store(layers, found, chosen, H * W)
    if ids is not None:
        _fill_rings(cam, objects, layers, rings)


class _Chosen:
    """Per flat pixel: the nearest first root offered so far (NaN: none)."""

    def __init__(self, size: int):
        self.depth = np.full(size, np.nan)
        self.normal = np.full((size, 3), np.nan)
        self.uv = np.full((size, 2), np.nan)
        self.id = np.full(size, -1, np.int64)

    def offer(self, pixels: np.ndarray, hits, index: int = -1) -> None:
        """Each pixel's first root in ``hits`` (surface_hits of those pixels' rays) where it
        is nearer than the one chosen so far."""
        nearest = np.where(np.isfinite(hits.depth), hits.depth, np.inf)
        slot = np.argmin(nearest, axis=1)
        best = nearest[np.arange(slot.size), slot]
        so_far = np.where(np.isfinite(self.depth[pixels]), self.depth[pixels], np.inf)
        take = np.nonzero(np.isfinite(best) & (best < so_far))[0]
        where, slot = pixels[take], slot[take]
        self.depth[where] = best[take]
        self.normal[where] = hits.normal[take, slot]
        self.uv[where] = hits.uv[take, slot]
        self.id[where] = index


def _store(layers: MutableMapping[str, np.ndarray], found: np.ndarray, chosen: _Chosen, size: int,
           names: tuple[str, ...] = EXACT_AOVS) -> None:
    """Write ``chosen``'s values of the ``found`` pixels into the layers present."""
    for name in names:
        if name in layers:
            layer = layers[name]
            flat = layer.reshape(size, -1)
            flat[found] = getattr(chosen, name)[found].reshape(-1, flat.shape[1]).astype(layer.dtype)
            if not np.shares_memory(flat, layer):
                layers[name] = flat.reshape(layer.shape)


def _fill_rings(cam, objects, layers: MutableMapping[str, np.ndarray], rings: int) -> None:
    """Empty pixels (id -1) beside an object's pixels take its exact surface's first root
    on their ray: up to ``rings`` rings outward, stopping when a ring finds nothing."""
    H, W = cam.height, cam.width
    for _ in range(rings):
        ids = layers["id"].reshape(H, W)
        empty = ids < 0
        chosen = _Chosen(H * W)
        for index, obj in enumerate(objects):
            if obj.shape is not None and not obj.shape.gridded:
                continue                      # a mesh's raster coverage is its surface's
            pixels = np.nonzero((_beside(ids == index) & empty).reshape(-1))[0]
            if pixels.size:
                rows, columns = np.divmod(pixels, W)
                chosen.offer(pixels, surface_hits(cam, obj, columns, rows), index)
        found = chosen.id >= 0
        if not found.any():
            return
        _store(layers, found, chosen, H * W, EXACT_AOVS + ("id",))


def _beside(mask: np.ndarray) -> np.ndarray:
    """The pixels within one pixel (8-neighbourhood) of ``mask``'s, ``mask``'s included."""
    H, W = mask.shape
    padded = np.pad(mask, 1)
    near = np.zeros_like(mask)
    for dy in (0, 1, 2):
        for dx in (0, 1, 2):
            near |= padded[dy:dy + H, dx:dx + W]
    return near


def _in_rect(rect, width: int, covered: np.ndarray) -> np.ndarray:
    """Flat indices of the covered pixels inside ``rect`` (screen_rect's, inclusive)."""
    if rect is None:
        return np.zeros(0, np.int64)
    i0, i1, j0, j1 = rect
    rows, columns = np.divmod(np.nonzero(covered)[0], width)
    inside = (columns >= i0) & (columns <= i1) & (rows >= j0) & (rows <= j1)
    return rows[inside] * width + columns[inside]
