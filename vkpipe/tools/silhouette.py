"""How far a render's silhouette lies from the true one, in pixels.

The accuracy sweep's bound on ``auto`` tessellation (docs/accuracy.md): from
every pixel whose coverage differs from the exact reference, rays in the image
plane find the nearest point where an object's exact coverage changes
(``vkpipe.reference.raycast.covered_at``).
"""
from __future__ import annotations

import math

import numpy as np

from ..reference.raycast import covered_at


def _distance_to_change(cam, objects, px, py, state, *, max_px, directions, step, refine):
    """Per point, the distance (px) to the nearest point where the exact coverage by
    ``objects`` differs from ``state`` (smallest over ``directions`` rays in the
    image plane, marched in ``step`` and bisected ``refine`` times); inf beyond max_px."""
    angle = 2.0 * np.pi * np.arange(directions) / directions
    dirs = np.stack([np.cos(angle), np.sin(angle)], axis=1)
    steps = step * np.arange(1, int(math.ceil(max_px / step)) + 1)
    P = px.size
    qx = px[:, None, None] + steps[None, None, :] * dirs[None, :, 0, None]
    qy = py[:, None, None] + steps[None, None, :] * dirs[None, :, 1, None]
    changed = covered_at(cam, objects, qx, qy).reshape(P, directions, steps.size) != state[:, None, None]
    found = changed.any(axis=2)
    hi = steps[np.argmax(changed, axis=2)]
    pp, kk = np.nonzero(found)
    hi = hi[pp, kk]
    lo = hi - step
    for _ in range(refine):
        mid = 0.5 * (lo + hi)
        c = covered_at(cam, objects, px[pp] + mid * dirs[kk, 0], py[pp] + mid * dirs[kk, 1]) != state[pp]
        hi, lo = np.where(c, mid, hi), np.where(c, lo, mid)
    dist = np.full((P, directions), np.inf)
    dist[pp, kk] = hi
    return dist.min(axis=1)


def silhouette_deviation(cam, objects, reference_mask: np.ndarray, render_mask: np.ndarray, *,
                         max_px: float = 10.0, directions: int = 16, step: float = 0.25,
                         refine: int = 7, chunk: int = 4096) -> tuple[float, int]:
    """(a lower bound of the largest silhouette displacement in px, the number of
    coverage-mismatched pixels), from the exact coverage of each object.

    A pixel the render misses lies inside every object that covers its centre
    in the reference, so each of those objects' meshes is displaced inward by at
    least the distance from the pixel centre to that object's own true
    silhouette: the pixel counts the largest of those. A pixel the render covers
    but the reference does not lies outside every object, so some mesh sticks
    out by at least the distance to the nearest object: the pixel counts the
    smallest of those. Each distance is the smallest over ``directions`` rays of
    the first point where that object's exact coverage changes, marched in
    ``step`` px and bisected ``refine`` times (0.25 / 2^7 = 0.002 px); for a
    straight silhouette the ray set overestimates by at most 1/cos(π/16) − 1 =
    2 %. ``inf`` where a change lies beyond ``max_px``."""
    ref = np.asarray(reference_mask, bool)
    j, i = np.nonzero(ref != np.asarray(render_mask, bool))
    if not j.size:
        return 0.0, 0
    kw = dict(max_px=max_px, directions=directions, step=step, refine=refine)
    worst = 0.0
    for s in range(0, j.size, chunk):
        px, py = i[s:s + chunk] + 0.5, j[s:s + chunk] + 0.5
        missed = ref[j[s:s + chunk], i[s:s + chunk]]
        inside = np.zeros(px.size)            # missed pixels: max over covering objects
        outside = np.full(px.size, np.inf)    # extra pixels: min over all objects
        for ob in objects:
            covers = covered_at(cam, [ob], px, py)
            sel = np.nonzero(missed & covers)[0]
            if sel.size:
                d = _distance_to_change(cam, [ob], px[sel], py[sel], np.ones(sel.size, bool), **kw)
                inside[sel] = np.maximum(inside[sel], d)
            sel = np.nonzero(~missed)[0]
            if sel.size:
                d = _distance_to_change(cam, [ob], px[sel], py[sel], np.zeros(sel.size, bool), **kw)
                outside[sel] = np.minimum(outside[sel], d)
        worst = max(worst, float(np.max(np.where(missed, inside, outside))))
    return worst, int(j.size)

