"""Which path shades each opaque object: forward, or deferred (a visibility pass, then
each covered pixel shaded once from the exact surface, vkpipe/deferred.py).

Pure numpy, part of the frame plan (vkpipe/plan.py calls ``choose_paths`` after the
grids are chosen). The rule (docs/accuracy.md, "Choosing the path"):

- an object can go deferred (``eligible``) when it is opaque, its shading model has a
  deferred fragment shader (phong, npr), its shape has an exact device surface
  (``shape.shading_kind`` > 0: the built-in parametric shapes) and its texture
  coordinates are perspective-correct; every other object is drawn forward;
- ``[image] path = "forward"``: all forward; ``"deferred"``: every eligible object;
- ``"auto"``: forward with MSAA (samples > 1); else an eligible object goes deferred
  when its estimated pixels per triangle, on its forward grid, are below
  ``CROSSOVER_PIXELS_PER_TRIANGLE``, and those objects of the frame together cover
  at least ``MIN_DEFERRED_PIXELS`` estimated pixels; both measured on lavapipe
  (benchmarks/path_crossover.py, benchmarks/results/path_crossover.md).

The estimate is Cauchy's: a convex body's projected area, averaged over directions,
is a quarter of its surface area, so an object of world surface area S whose centre
lies at view depth Z covers about (f/Z)²·S/4 pixels (f the focal length in pixels),
and about half of a closed surface's 2·m·n triangles face the camera (an open one
shows both of its sides, each once). Either way

    pixels per triangle ≈ (f/Z)²·S / (4·m·n),

capped by the image: an object never covers more pixels than the image has.

The choice is made on the forward grid, then (``tessellation = "auto"``) a deferred
object's grid is reduced to what its outline needs (vkpipe/grid_choice.py,
``outline_grids``): its shading no longer comes from the triangles. The reduced grid
does not feed back into the choice, so the path of an object is a function of the
scene and the camera alone, and planning the same frame twice gives the same plan.
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .grid_choice import OUTSIDE_FRUSTUM, Grid, outline_grids
from .matrices import CameraMatrices, ObjectBatch
from .shading import MODELS

__all__ = ["CROSSOVER_PIXELS_PER_TRIANGLE", "MAX_DEFERRED", "MIN_DEFERRED_PIXELS", "PATHS", "PathChoice", "choose_paths", "eligible", "estimates",
           "estimates_of", "pixels_per_triangle", "surface_area"]

PATHS = ("forward", "deferred")
# Deferred objects a frame: the 8-bit stencil's references 1..255 (vkpipe/deferred.py).
MAX_DEFERRED = 255
# Below this many estimated pixels per triangle (on the forward grid) "auto" shades an
# eligible object deferred. Measured on lavapipe with the depth+stencil deferred pass
# (benchmarks/path_crossover.py, benchmarks/results/path_crossover.md: sphere, torus and
# flag, 64² to 1024², 64 to 262,144 triangles): from 256² up deferred ÷ forward frame
# time is mostly 0.5-1.0 below 2.3 pixels per triangle, 0.8-1.2 at 5.4 and above 1 from
# 9 on (1.2-7 at 20 and more). The least total loss over all points came at 14 (within
# 2 % from 3.5 to 22, a noisy, flat optimum); 3 keeps the clear wins and none of the
# mixed points.
CROSSOVER_PIXELS_PER_TRIANGLE = 3.0
# ... and only when those objects of a frame together cover at least this many estimated
# pixels: the deferred pass's per-frame costs (two more passes) need them.
# At 64² and 128² (objects of at most 4,600 estimated pixels) deferred is 0.89-2.15x
# forward's frame even on sub-pixel triangles; from 256² (11,000 and more) it wins
# there as often as it loses. With the floor the rule loses 16.0 ms over all the
# points against 17.6 ms without it (25.7 ms never deferred).
MIN_DEFERRED_PIXELS = 16_384
# Samples per direction of the surface-area quadrature (midpoints; the built-in shapes'
# areas come out within 0.2 % of their closed forms; a finer one cost an animated
# frame ~0.7 ms, every frame a new shape).
_AREA_SAMPLES = (32, 16)


@dataclass(frozen=True)
class PathChoice:
    """The frame's paths and grids, by row of scene.objects."""
    paths: list[str]                          # "forward" or "deferred"
    grids: list[Grid]                         # the grids to draw (deferred auto ones reduced)
    pixels_per_triangle: list[float | None]   # the estimate on the forward grid (None: not estimated)


def eligible(obj, shape, model) -> bool:
    """Whether the object can be shaded by the deferred pass."""
    material = obj.material
    return (model is not None and getattr(model, "deferred_fragment", None) is not None
            and getattr(shape, "shading_kind", 0) != 0 and shape.gridded
            and material.opacity >= 1.0 and material.interpolation != "affine")


@functools.lru_cache(maxsize=256)
def _area(shape, linear_bytes: bytes) -> float:
    linear = np.frombuffer(linear_bytes, dtype=np.float64).reshape(3, 3)
    su, sv = _AREA_SAMPLES
    u, v = (g.ravel() for g in np.meshgrid((np.arange(su) + 0.5) / su, (np.arange(sv) + 0.5) / sv))
    ru, rv = shape.derivatives(u, v)
    element = np.cross(ru @ linear.T, rv @ linear.T)
    with np.errstate(all="ignore"):
        area = float(np.sqrt(np.einsum("ij,ij->i", element, element)).sum()) / (su * sv)
    return area if math.isfinite(area) else math.inf


def surface_area(shape, linear: np.ndarray) -> float:
    """World surface area of the shape under the model's linear part (3, 3)."""
    return _area(shape, np.ascontiguousarray(np.asarray(linear, np.float64)[:3, :3]).tobytes())


_IDENTITY = np.eye(3).tobytes()


def estimates(shapes: Sequence, models: np.ndarray, camera: CameraMatrices, grids: Sequence[tuple[int, int]],
              width: int, height: int) -> np.ndarray:
    """(K,) the estimated on-screen pixels per triangle facing the camera (module notes)
    of K objects: their shapes, model matrices (K, 4, 4) and grids (m, n). All at once:
    a linear part that is a rotation times a uniform scale s (the common case) scales the
    shape's own area by s²; any other is integrated (cached by shape and linear part)."""
    count = len(shapes)
    models = np.asarray(models, np.float64).reshape(count, 4, 4)
    by_id: dict[int, tuple] = {}
    for shape in shapes:
        if id(shape) not in by_id:
            centre, _ = shape.bounding_sphere()
            by_id[id(shape)] = (np.asarray(centre, np.float64), _area(shape, _IDENTITY))
    centres = np.array([by_id[id(shape)][0] for shape in shapes], np.float64).reshape(count, 3)
    areas = np.array([by_id[id(shape)][1] for shape in shapes], np.float64)
    linear = models[:, :3, :3]
    with np.errstate(all="ignore"):
        gram = np.einsum("kji,kjl->kil", linear, linear)
        s2 = np.trace(gram, axis1=1, axis2=2) / 3.0
        similar = np.all(np.abs(gram - s2[:, None, None] * np.eye(3)) <= 1e-9 * s2[:, None, None], axis=(1, 2))
        areas = areas * s2
        for row in np.flatnonzero(~similar).tolist():
            areas[row] = surface_area(shapes[row], linear[row])
        world = np.einsum("kij,kj->ki", linear, centres) + models[:, :3, 3]
        depth = -(world @ camera.view[2, :3] + camera.view[2, 3])
        scale = camera.pixels_per_unit / depth
        pixels = np.minimum(scale * scale * areas / 4.0, float(width) * float(height))
        triangles = np.maximum(1.0, np.array([m * n for m, n in grids], np.float64).reshape(count))
        result = pixels / triangles
    # The eye inside or behind the centre, or a value that overflows: large on screen.
    return np.where((depth > 0.0) & np.isfinite(result), result, np.inf)


def pixels_per_triangle(shape, model: np.ndarray, camera: CameraMatrices, m: int, n: int,
                        width: int, height: int) -> float:
    """The estimate of ``estimates`` for one object."""
    return float(estimates([shape], np.asarray(model, np.float64)[None], camera, [(m, n)], width, height)[0])


def choose_paths(scene, camera: CameraMatrices, shapes: Sequence, batch: ObjectBatch,
                 grids: list[Grid]) -> PathChoice:
    """Each object's path, and its grid (reduced for a deferred ``auto`` one)."""
    image = scene.image
    path = getattr(image, "path", "auto")
    count = len(scene.objects)
    paths = ["forward"] * count
    estimate: list[float | None] = [None] * count
    if path == "forward" or (path == "auto" and image.samples > 1):
        return PathChoice(paths, list(grids), estimate)
    # Eligibility by material and shape class (many objects share both).
    known: dict = {}
    rows = []
    for row, (obj, shape, grid) in enumerate(zip(scene.objects, shapes, grids)):
        if grid[2] == OUTSIDE_FRUSTUM:
            continue
        key = (id(obj.material), type(shape))
        able = known.get(key)
        if able is None:
            able = known[key] = eligible(obj, shape, MODELS.get(obj.material.shading))
        if able:
            rows.append(row)
    if path == "deferred":
        for row in rows:
            paths[row] = "deferred"
    elif rows:
        values = estimates_of(scene, camera, shapes, batch, grids, rows)
        covered = 0.0
        for row, value in zip(rows, values.tolist()):
            estimate[row] = value
            if value < CROSSOVER_PIXELS_PER_TRIANGLE:
                paths[row] = "deferred"
                covered += value * max(1, grids[row][0] * grids[row][1])
        if covered < MIN_DEFERRED_PIXELS:
            paths = ["forward"] * count
    # The stencil tells at most MAX_DEFERRED objects apart: the rest go forward (file order),
    # before any grid is reduced.
    chosen = [row for row in range(count) if paths[row] == "deferred"]
    for row in chosen[MAX_DEFERRED:]:
        paths[row] = "forward"
    reduce = [row for row in range(count) if paths[row] == "deferred"
              and scene.objects[row].tessellation == "auto" and grids[row][2] in ("auto", "budget")]
    grids = list(grids)
    if reduce:
        outline_grids(scene, camera, shapes, batch, reduce, grids)
    return PathChoice(paths, grids, estimate)


def estimates_of(scene, camera: CameraMatrices, shapes: Sequence, batch: ObjectBatch, grids: Sequence,
                 rows: list[int]) -> np.ndarray:
    """``estimates`` for these rows of the scene's objects, on their grids."""
    index = np.asarray(rows, np.intp)
    return estimates([shapes[row] for row in rows], batch.model[index], camera,
                     [(grids[row][0], grids[row][1]) for row in rows], scene.image.width, scene.image.height)
