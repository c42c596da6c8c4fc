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
  ``CROSSOVER_PIXELS_PER_TRIANGLE``, measured on lavapipe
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

__all__ = ["CROSSOVER_PIXELS_PER_TRIANGLE", "PATHS", "PathChoice", "choose_paths", "eligible",
           "pixels_per_triangle", "surface_area"]

PATHS = ("forward", "deferred")
# Below this many estimated pixels per triangle (on the forward grid) "auto" shades an
# eligible object deferred. Measured on lavapipe (benchmarks/path_crossover.py,
# benchmarks/results/path_crossover.md): with the present shading pass deferred is
# slower than forward at every measured point down to 0.085 pixels per triangle but a
# few within the noise, so the threshold that loses the least frame time is 0: "auto"
# draws forward, and "deferred" is chosen by name.
CROSSOVER_PIXELS_PER_TRIANGLE = 0.0
# Samples per direction of the surface-area quadrature (midpoints; the built-in shapes'
# areas come out within 0.1 % of their closed forms).
_AREA_SAMPLES = (96, 48)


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


def pixels_per_triangle(shape, model: np.ndarray, camera: CameraMatrices, m: int, n: int,
                        width: int, height: int) -> float:
    """The estimated on-screen pixels per triangle facing the camera (module notes)."""
    model = np.asarray(model, np.float64)
    centre, _ = shape.bounding_sphere()
    world = model[:3, :3] @ np.asarray(centre, np.float64) + model[:3, 3]
    depth = -(camera.view[2, :3] @ world + camera.view[2, 3])
    if not depth > 0.0:
        return math.inf          # the eye inside or behind: large on screen
    scale = camera.pixels_per_unit / depth
    with np.errstate(all="ignore"):
        pixels = min(scale * scale * surface_area(shape, model[:3, :3]) / 4.0, float(width) * float(height))
    return float(pixels / max(1, m * n)) if math.isfinite(pixels) else math.inf


def choose_paths(scene, camera: CameraMatrices, shapes: Sequence, batch: ObjectBatch,
                 grids: list[Grid]) -> PathChoice:
    """Each object's path, and its grid (reduced for a deferred ``auto`` one)."""
    image = scene.image
    path = getattr(image, "path", "auto")
    count = len(scene.objects)
    paths = ["forward"] * count
    estimates: list[float | None] = [None] * count
    if path == "forward" or (path == "auto" and image.samples > 1):
        return PathChoice(paths, list(grids), estimates)
    for row, (obj, shape, grid) in enumerate(zip(scene.objects, shapes, grids)):
        if grid[2] == OUTSIDE_FRUSTUM or not eligible(obj, shape, MODELS.get(obj.material.shading)):
            continue
        if path == "deferred":
            paths[row] = "deferred"
            continue
        estimate = pixels_per_triangle(shape, batch.model[row], camera, grid[0], grid[1],
                                       image.width, image.height)
        estimates[row] = estimate
        if estimate < CROSSOVER_PIXELS_PER_TRIANGLE:
            paths[row] = "deferred"
    reduce = [row for row in range(count) if paths[row] == "deferred"
              and scene.objects[row].tessellation == "auto" and grids[row][2] in ("auto", "budget")]
    grids = list(grids)
    if reduce:
        outline_grids(scene, camera, shapes, batch, reduce, grids)
    return PathChoice(paths, grids, estimates)
