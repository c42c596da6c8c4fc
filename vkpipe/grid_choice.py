"""Each object's grid for one frame, within the scene's memory budget.

Pure numpy (no Vulkan): the frame plan (vkpipe/plan.py) calls it before
anything is allocated, so a scene that does not fit is refused up front.
"""
from __future__ import annotations

from collections import OrderedDict
from typing import Sequence

import numpy as np

from . import screen_error, tessellation
from .errors import SceneError
from .matrices import CameraMatrices, ObjectBatch
from .scene import INDEX_BYTES, MAX_VERTEX_BYTES, VERTEX_BYTES, fixed_tessellations, format_bytes, mesh_bytes

# An m × n grid has (m + 1)(n + 1) vertices and fewer quads: at most this many bytes a vertex.
GRID_BYTES_PER_VERTEX = VERTEX_BYTES + 6 * INDEX_BYTES
# An `auto` grid is also held to this many vertices per image pixel (part of its
# memory budget): a tolerance or field of view that asks for more (1e-9 px) would
# make triangles far below the rasterizer's 1/256-pixel grid, changing nothing seen.
AUTO_VERTICES_PER_PIXEL = 16
OUTSIDE_FRUSTUM = "outside frustum"     # the reason of an object that is not drawn
# A deferred object's interior (``outline_grids``) is held to this many tolerances: there
# its triangles only give the start of the exact surface's refinement along the ray.
INTERIOR_FACTOR = 4.0
# The outline rule evaluates every sample of every object (no pruning): past this many
# deferred objects of one surface in a frame they keep their forward grids.
OUTLINE_OBJECTS = 512
# Rounds of the outline rule (each a grid checked against its own cells: outline_grids).
ROUNDS = 3
BISECTIONS = 6            # ... then of a bisection on the grid's scale where no round passes
MESH = "mesh"                           # the reason of a shape that brings its own triangles

# (m, n, reason, estimated error in pixels or None): reason "fixed", "auto",
# "budget", "minimum", MESH, OUTSIDE_FRUSTUM, ... (tessellation.choose_tessellations).
# A mesh (``shape.gridded`` False) has no grid: (0, 0, MESH or OUTSIDE_FRUSTUM, None).
Grid = tuple[int, int, str, "float | None"]


def choose_grids(scene, camera: CameraMatrices, shapes: Sequence, batch: ObjectBatch) -> list[Grid]:
    """(m, n, reason, estimated error) per object, within the scene's memory budget.

    Every object whose world bounding sphere lies outside the view frustum gets
    reason OUTSIDE_FRUSTUM (it is not drawn): a fixed grid keeps its (m, n), a
    mesh (0, 0), an auto one its minimum grid. Fixed grids and meshes (their
    ``nbytes``) count once per distinct mesh, seen or not, as the loader counts them; if they alone exceed the budget
    the scene is refused (SceneError, naming the largest). What is left is
    shared by the `auto` objects: each gets its own choice if all fit, else
    the budget is split max-min fairly (objects asking for less than an even
    share keep their choice, the rest share what remains evenly) and those
    get the finest grid that fits their share, reason "budget". An auto grid
    is also held to AUTO_VERTICES_PER_PIXEL vertices per image pixel."""
    image = scene.image
    budget = image.memory_budget
    fixed_bytes, problem = fixed_tessellations(scene.objects, budget, f"{format_bytes(budget)} memory "
                                               "budget ([image] memory_budget)")
    if problem is not None:       # (scene.py refuses this when loading; a Scene made in code)
        index, message = problem
        largest = shapes[_row_of(scene.objects, index)]
        if largest.gridded:
            raise SceneError(message, file=scene.source, key_path=f"object[{index}].tessellation",
                             hint='use fewer segments, tessellation = "auto", or a larger memory_budget')
        # (The loader's words and key path for a mesh, vkpipe/scene_budget.py.)
        raise SceneError(f"the mesh of {largest.triangle_count} triangles and {largest.vertex_count} vertices "
                         f"needs {format_bytes(largest.nbytes)}: {message}", file=scene.source,
                         key_path=f"object[{index}].file",
                         hint="use a mesh with fewer triangles, or raise [image] memory_budget")
    grids: list = [None] * len(shapes)
    autos: list[int] = []
    whole: list[int] = []         # drawn as they are: fixed grids and meshes
    for row, (obj, shape) in enumerate(zip(scene.objects, shapes)):
        if not shape.gridded:
            grids[row] = (0, 0, MESH, None)
            whole.append(row)
        elif obj.tessellation == "auto":
            autos.append(row)
        else:
            grids[row] = (*obj.tessellation, "fixed", None)
            whole.append(row)
    if whole:
        rows = np.asarray(whole, np.intp)
        outside = tessellation.outside_frustum([shapes[row] for row in whole], batch.model[rows],
                                               batch.largest_scale[rows], camera.view, scene.camera.fov,
                                               scene.camera.near, camera.far, image.width / image.height)
        for row in rows[outside].tolist():
            m, n, _, _ = grids[row]
            grids[row] = (m, n, OUTSIDE_FRUSTUM, None)
    if not autos:
        return grids
    left = budget - fixed_bytes
    pixel_cap = AUTO_VERTICES_PER_PIXEL * image.width * image.height
    cap = min(MAX_VERTEX_BYTES // VERTEX_BYTES, pixel_cap, left // GRID_BYTES_PER_VERTEX)
    demands: dict[int, int] = {}
    _auto_grids(scene, camera, shapes, batch, autos, cap, grids)
    for row in autos:
        m, n, reason, _ = grids[row]
        if reason != OUTSIDE_FRUSTUM:
            demands[row] = mesh_bytes(m, n)
    if sum(demands.values()) <= left:
        return grids
    minimum = sum(mesh_bytes(*shapes[row].min_grid) for row in demands)
    if minimum > left:
        raise SceneError(f"is {format_bytes(budget)}, but even the smallest grids of the {len(demands)} "
                         f"auto objects need {format_bytes(minimum)} beside the fixed ones' "
                         f"{format_bytes(fixed_bytes)}", file=scene.source, key_path="image.memory_budget",
                         hint="use fewer objects or a larger memory_budget")
    # Max-min fair shares: the smallest demands are met first.
    order = sorted(demands, key=demands.__getitem__)
    for position, row in enumerate(order):
        share = left // (len(order) - position)
        if demands[row] <= share:
            left -= demands[row]
            continue
        _auto_grids(scene, camera, shapes, batch, order[position:],
                    min(cap, share // GRID_BYTES_PER_VERTEX), grids)
        break
    return grids


def _row_of(objects, index: int) -> int:
    """The row in ``objects`` of the object with this ``index``."""
    return next((row for row, obj in enumerate(objects) if obj.index == index), 0)


def _auto_grids(scene, camera: CameraMatrices, shapes: Sequence, batch: ObjectBatch, rows: list[int],
                max_vertices: int, grids: list) -> None:
    """grids[row] = (m, n, reason, estimated error) for these auto objects, the
    objects of equal surfaces (shape and parameters) chosen in one call (the
    same choices as one by one)."""
    by_surface: dict = {}
    for row in rows:
        by_surface.setdefault(shapes[row], []).append(row)
    for same in by_surface.values():
        surface = shapes[same[0]]
        mmin, nmin = surface.min_grid
        choices = tessellation.choose_tessellations(
            surface, batch.model[same], camera.view, scene.camera.fov, scene.image.height, scene.camera.near,
            camera.far, scene.image.tolerance, max_vertices=max(max_vertices, (mmin + 1) * (nmin + 1)),
            aspect=scene.image.width / scene.image.height)
        # The renderer's vertex caps are all the memory budget (its share, the pixel cap).
        reasons = ["budget" if reason == "clamped" else reason for reason in choices.reason]
        for row, m, n, reason, error in zip(same, choices.m.tolist(), choices.n.tolist(), reasons,
                                            choices.estimated_error_px.tolist()):
            grids[row] = (m, n, reason, error)


def outline_grids(scene, camera: CameraMatrices, shapes: Sequence, batch: ObjectBatch, rows: list[int],
                  grids: list) -> None:
    """grids[row] for these deferred `auto` objects: the cheapest grid whose outline
    (contours and open sides, screen_error.outline_maxima) keeps within the tolerance,
    and whose interior keeps within INTERIOR_FACTOR tolerances; never more vertices
    than the forward grid already in grids[row].

    Which samples can lie on the outline depends on the grid's cell, the grid on
    them: starting from the forward grid, two rounds (cells of the forward grid, then
    of the grid they give) and a check of the result against its own cells; where
    the check fails, the forward grid stays."""
    image = scene.image
    tol = float(image.tolerance)
    frame = screen_error.view_frame(scene.camera.fov, image.height, scene.camera.near, camera.far,
                                    image.width / image.height)
    by_surface: dict = {}
    for row in rows:
        by_surface.setdefault(shapes[row], []).append(row)
    for surface, same in by_surface.items():
        if len(same) > OUTLINE_OBJECTS:
            continue
        same = np.asarray(same, np.intp)
        models = np.ascontiguousarray(batch.model[same])
        start = tuple((grids[row][0], grids[row][1]) for row in same.tolist())
        key = (surface, models.tobytes(), np.ascontiguousarray(camera.view).tobytes(), frame, tol, start)
        found = _outlines.get(key)
        if found is None:
            found = _outlines[key] = _outline_choice(surface, models, camera.view, frame, tol, start)
            while len(_outlines) > 8:
                _outlines.popitem(last=False)
        else:
            _outlines.move_to_end(key)
        for row, choice in zip(same.tolist(), found):
            if choice is not None:
                grids[row] = (choice[0], choice[1], grids[row][2], choice[2])


# The outline choices of the last few frames, by their inputs: a steady frame asks again.
_outlines: OrderedDict = OrderedDict()


def _outline_choice(surface, models: np.ndarray, view: np.ndarray, frame, tol: float,
                    start: tuple) -> list:
    """Per object, (m, n, error) of its outline grid, or None where its forward grid stays."""
    su, sv = surface.sample_counts(screen_error._SAMPLES_U, screen_error._SAMPLES_V)
    mmin, nmin = surface.min_grid
    m0 = np.array([grid[0] for grid in start], np.float64)
    n0 = np.array([grid[1] for grid in start], np.float64)
    with np.errstate(all="ignore"):
        forward = screen_error.screen_maxima(surface, models, view, frame)
        interior = np.maximum(forward[:, :3], 0.0) / INTERIOR_FACTOR

        def coefficients(m, n):
            windows = np.stack([np.ceil((su - 1) / m), np.ceil((sv - 1) / n)], axis=1)
            return np.maximum(screen_error.outline_maxima(surface, models, view, frame, windows), interior)

        def solve(c):
            # (Coefficients the forward rule would clamp keep the forward grid.)
            good = np.isfinite(c).all(axis=1) & (c.max(axis=1) < 1e12 * tol)
            c = np.where(good[:, None], c, 0.0)
            m, n = tessellation._optimal_grids(0.125 * c[:, 0], 0.125 * c[:, 1], 0.125 * c[:, 2], tol, mmin, nmin)
            return np.where(good, m, m0), np.where(good, n, n0)

        def passes(m, n):
            check = coefficients(m, n)
            error = tessellation.error_bound_px((check[:, 0], check[:, 1], check[:, 2]), m, n, 1.0)
            return (error <= tol * (1.0 + 1e-9)) & np.isfinite(error), error

        # Rounds from the forward grid; each grid is checked against its own cells, and the
        # cheapest that passes is kept.
        best_m, best_n, best_error = m0.copy(), n0.copy(), np.full(len(models), np.nan)
        m, n = m0, n0
        first = None
        for _ in range(ROUNDS):
            m, n = solve(coefficients(m, n))
            ok, error = passes(m, n)
            first = (m, n, ok) if first is None else first
            better = ok & ((m + 1.0) * (n + 1.0) < (best_m + 1.0) * (best_n + 1.0))
            best_m, best_n = np.where(better, m, best_m), np.where(better, n, best_n)
            best_error = np.where(better, error, best_error)
        # Where the first round's grid fails its check, bisect on the grid's scale between
        # it and the best grid so far (the forward one if none passed): the cheapest scale
        # whose grid passes.
        lost = ~first[2]
        if lost.any():
            low = np.minimum(1.0, np.maximum(first[0] / m0, first[1] / n0))
            high = np.maximum(best_m / m0, best_n / n0)
            for _ in range(BISECTIONS):
                mid = np.sqrt(low * high)
                m, n = np.maximum(mmin, np.ceil(m0 * mid)), np.maximum(nmin, np.ceil(n0 * mid))
                ok, error = passes(m, n)
                ok &= lost
                take = ok & ((m + 1.0) * (n + 1.0) < (best_m + 1.0) * (best_n + 1.0))
                best_m, best_n = np.where(take, m, best_m), np.where(take, n, best_n)
                best_error = np.where(take, error, best_error)
                high, low = np.where(ok, mid, high), np.where(ok, low, mid)
        keep = np.isfinite(best_error) & (forward[:, 3] > 0.0)
    return [(int(best_m[k]), int(best_n[k]), float(best_error[k])) if keep[k] else None
            for k in range(len(models))]
