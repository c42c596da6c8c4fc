"""scene -> FramePlan: what one frame draws, in which order, with which data.

Pure numpy: nothing here imports Vulkan (tests/test_plan.py plans every test
scene with no device). The renderer (vkpipe/renderer.py) gives each draw item
its device resources (mesh buffers, texture, pipeline) and has the pass
objects (vkpipe/forward.py, oit.py, peel.py) record the plan.

Planning is two steps where the device knows something the scene does not:
``Planner.plan(scene)`` chooses the grids (within the memory budget), the
matrices, materials, programs, passes and sort order; ``cull_clusters(plan,
bounds)`` then keeps the triangle clusters that face the camera, given each
draw item's cluster bounds (kept beside the mesh buffers on the device).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from . import clusters, evaluation, folding, gpu_layout, path_choice, surfaces
from .errors import SceneError
from .frame_stats import ObjectStats
from .gpu_layout import PASS_COLOUR, SURFACE_CONSTANTS, TEXTURE_CHECKER, TEXTURE_IMAGE, TEXTURE_NONE
from .grid_choice import OUTSIDE_FRUSTUM, choose_grids
from .matrices import REVERSED_DEPTH_MODES, CameraMatrices, Memo, ObjectBatch, camera_matrices, object_batch
from .scene import MAX_LIGHTS, Scene
from .shading import MODELS
from .transparency import MODES, Translucency

MULTISAMPLED_PREFIX = "multisampled_"   # vkpipe.shaders.MULTISAMPLED_PREFIX (the plan imports no shader module)
DEFERRED_VERTEX = "deferred.vert"       # the deferred shading pass's vertex stage: its screen rectangle
TEXTURE_MODES = {None: TEXTURE_NONE, "checker": TEXTURE_CHECKER}   # anything else is a file: TEXTURE_IMAGE
# One step of a UNORM depth format: the depth peel's tolerance (stored depth is rounded).
DEPTH_STEPS = {"d16": 1.0 / 65535, "d24": 1.0 / 16777215}




@dataclass(eq=False, slots=True)
class MeshSource:
    """Where a draw's vertices come from: a surface on an m × n grid, evaluated
    on the host (numpy), by a compute kernel or in the vertex shader; or a
    triangle mesh's own arrays (``shape.gridded`` False: m = n = 0, "host")."""
    shape: surfaces.Surface
    m: int
    n: int
    evaluation: str                # "vertex", "compute" or "host" (vkpipe/evaluation.py)
    clustered: bool                # indices in cluster order, for cluster culling
    vertex_source: int             # common.glsl VERTEX_SOURCE: 0 the buffer, else the shader evaluates


@dataclass(eq=False, slots=True)
class DrawItem:
    """One visible object: what to draw, how, and in which pass.

    Its ObjectData block (matrices, material) is ``plan.object_data[slot]``."""
    obj: object                    # the SceneObject
    row: int                       # its position in scene.objects
    slot: int                      # its position among the visible objects (ObjectData, draw order in file)
    mesh: MeshSource
    texture_mode: int              # TEXTURE_MODES, or TEXTURE_IMAGE: obj.material.texture is a file
    program: tuple[str, str]       # (vertex, fragment) SPIR-V names: its shading model's program
    specialization: tuple[int, ...]   # gpu_layout.SURFACE_CONSTANTS' words
    translucent: bool              # drawn by the transparency mode's passes (opacity < 1)
    # One draw per entry: (obj.cull,), or ("front", "back") for a two-sided
    # object drawn twice (front faces culled first: its far side goes first).
    culls: tuple[str, ...]
    front_face_ccw: bool           # False when the model mirrors: the winding flips on screen
    sort_depth: float = 0.0        # view depth of its bounding sphere's centre (sorted mode only)
    # Cluster culling's indirect draw commands for the object's own cull (None:
    # the whole mesh); set by cull_clusters.
    clusters: np.ndarray | None = None
    # The deferred path (vkpipe/deferred.py): the shading pass's (vertex, fragment) program
    # (None: drawn forward), and the pixels (x0, y0, x1, y1) its bounding sphere may cover.
    deferred_program: tuple[str, str] | None = None
    screen_rect: tuple[int, int, int, int] | None = None

    @property
    def material(self):
        return self.obj.material


@dataclass(eq=False)
class FramePlan:
    """Everything a frame draws, before any device resource is chosen."""
    scene: Scene
    camera: CameraMatrices
    batch: ObjectBatch
    translucency: Translucency
    items: list[DrawItem]          # the visible objects, by slot
    opaque: list[DrawItem]         # file order, drawn forward
    translucent: list[DrawItem]    # in the order of the transparency mode
    object_data: np.ndarray        # (len(items),) gpu_layout.OBJECT_DATA: ObjectData by slot
    frame_data: np.ndarray         # () gpu_layout.FRAME_DATA: the FrameData block
    objects: list[ObjectStats] = field(default_factory=list)    # stats per scene object, file order
    deferred: list[DrawItem] = field(default_factory=list)      # opaque, shaded once a pixel; file order

    @property
    def reversed_z(self) -> bool:
        return self.scene.image.depth_mode in REVERSED_DEPTH_MODES

    @property
    def reads_files(self) -> bool:
        """Whether an object's texture is an image file (read again every render:
        the file may have changed)."""
        return not all(TEXTURE_MODES.get(m) is not None for m in {o.material.texture for o in self.scene.objects})

    @property
    def draw_count(self) -> int:
        return sum(len(item.culls) for item in self.opaque + self.translucent + self.deferred)


def check_limits(scene: Scene) -> None:
    """What scene.py refuses when loading, checked again for a Scene changed in code."""
    if len(scene.lights) > MAX_LIGHTS:
        raise SceneError(f"has {len(scene.lights)} lights; at most {MAX_LIGHTS} are supported",
                         file=scene.source, key_path="light")
    mode = MODES.get(scene.image.transparency)
    if mode is None:        # the loader's message, for a mode unregistered since (or never registered)
        listed = ", ".join(f'"{name}"' for name in MODES)
        raise SceneError(f'must be one of {listed}, got "{scene.image.transparency}"', file=scene.source,
                         key_path="image.transparency")
    if mode.single_sample and scene.image.samples != 1:
        raise SceneError(f'transparency = "{scene.image.transparency}" is not supported with '
                         f"samples = {scene.image.samples}", file=scene.source, key_path="image.transparency")


def image_path(scene: Scene) -> str:
    """``[image] path``: "forward", "deferred" or "auto"."""
    return getattr(scene.image, "path", "auto")


class Planner:
    """``plan(scene)`` per frame. Holds what planning memoizes across frames (the
    camera and object matrices, pipeline constants) and decides constant folding,
    whose choices depend on the frames before (vkpipe/folding.py)."""

    def __init__(self, *, fold_constants: bool = True, surface_evaluation: str = "vertex",
                 cluster_culling: bool = True) -> None:
        if surface_evaluation not in evaluation.MODES:
            raise ValueError(f"surface_evaluation must be one of {evaluation.MODES}, got {surface_evaluation!r}")
        self.folding = folding.ConstantFolding(fold_constants)
        self.surface_evaluation = surface_evaluation
        self.cluster_culling = cluster_culling
        self.camera_matrices = Memo(8)
        self.object_matrices = Memo(2)      # ObjectBatch by the objects' transforms (~0.5 KB an object)
        # Pipeline constants by what they are made of: a pure function, so kept across
        # frames (an animation's frames mostly repeat them).
        self.pipeline_constants = Memo(256)

    def forget(self) -> None:
        """Drop what a failed frame may have left half-updated (memos, folding's history)."""
        self.camera_matrices.entries.clear()
        self.object_matrices.entries.clear()
        self.folding = folding.ConstantFolding(self.folding.enabled, self.folding.limit)

    def plan(self, scene: Scene) -> FramePlan:
        """The frame's plan. The grids are all chosen (and checked against the
        memory budget) first; the matrices and ObjectData blocks are computed for
        all objects at once. What is left per object is its mesh source and
        pipeline constants."""
        check_limits(scene)
        image = scene.image
        objects = scene.objects
        camera = self.camera_matrices.get((scene.camera, image.width, image.height, image.depth_mode),
                                          lambda: camera_matrices(scene))
        transform_key = (tuple((o.scale, o.rotate, o.translate) for o in objects), image.normal_transform)
        batch = self.object_matrices.get(transform_key, lambda: object_batch(objects, image.normal_transform))
        shapes = [obj.shape for obj in objects]     # made once per object (scene.SceneObject.shape)
        grids = choose_grids(scene, camera, shapes, batch)
        # Which objects the deferred pass shades, and their grids (vkpipe/path_choice.py).
        paths = path_choice.choose_paths(scene, camera, shapes, batch, grids)
        translucency = MODES[image.transparency]
        items, per_object = self._items(scene, camera, batch, shapes, paths, translucency)
        object_data = _object_data(items, batch, camera)
        deferred = [item for item in items if item.deferred_program is not None]
        opaque = [item for item in items if not item.translucent and item.deferred_program is None]
        translucent = [item for item in items if item.translucent]
        if deferred:
            _screen_rects(deferred, shapes, batch, camera, image.width, image.height)
            # The rectangle in NDC for deferred.vert: ObjectData.normal_matrix's fourth column.
            rects = np.array([item.screen_rect for item in deferred], np.float64)
            size = np.array([image.width, image.height] * 2, np.float64)
            gpu_layout.words(object_data, "normal_matrix", "normal_matrix")[
                np.asarray([item.slot for item in deferred])[:, None], np.arange(12, 16)] = 2.0 * rects / size - 1.0
        if translucency.back_to_front and translucent:
            _sort_depths(translucent, shapes, batch, camera)
            translucent.sort(key=lambda item: -item.sort_depth)   # stable: ties keep file order
        return FramePlan(scene=scene, camera=camera, batch=batch, translucency=translucency, items=items,
                         opaque=opaque, translucent=translucent, object_data=object_data,
                         frame_data=frame_data(scene, camera), objects=per_object, deferred=deferred)

    def _items(self, scene: Scene, camera: CameraMatrices, batch: ObjectBatch, shapes,
               paths: path_choice.PathChoice, translucency: Translucency
               ) -> tuple[list[DrawItem], list[ObjectStats]]:
        frame_constants = self.folding.frame_constants(scene, camera.window_to_world)
        animated = _animated_shapes(scene)
        directional = sum(1 << i for i, light in enumerate(scene.lights) if light.position is None)
        light_count = len(scene.lights)
        # Objects that share their constants share one tuple object (the renderer
        # keys its pipeline states on its identity).
        specializations: dict = {}
        translucent_specializations: dict = {}
        deferred_specializations: dict = {}
        programs: dict = {}
        per_object: list[ObjectStats] = []
        items: list[DrawItem] = []
        for row, (obj, shape, (m, n, reason, error_px)) in enumerate(zip(scene.objects, shapes, paths.grids)):
            visible = reason != OUTSIDE_FRUSTUM
            gridded = shape.gridded
            triangles = 2 * m * n if gridded else shape.triangle_count
            stats: ObjectStats = {
                "index": obj.index, "surface": obj.surface, "m": m, "n": n,
                "triangles": triangles if visible else 0, "reason": reason,
                # (None where the rule gives no finite bound: JSON has no infinity.)
                "estimated_error_px": (round(float(error_px), 4) if error_px is not None
                                       and math.isfinite(error_px) else None)}
            per_object.append(stats)
            if not visible:
                continue
            mode = evaluation.evaluation_mode(shape, self.surface_evaluation, obj.index in animated)
            stats["evaluated_on"] = mode
            # Cluster bounds need the vertices on the host, and fixed ones. A mesh's
            # clusters are its own (clusters.spatial_order), a grid's its blocks; a
            # translucent mesh keeps the file's triangle order (the order its
            # overlapping faces blend in), so it is drawn whole.
            clustered = (mode == "host" and self.cluster_culling and obj.cull != "none"
                         and (clusters.cluster_shape(m, n) is not None if gridded
                              else clusters.worth_clustering(triangles) and obj.material.opacity >= 1.0))
            vertex_source = shape.vertex_source if mode == "vertex" else 0
            material = obj.material
            texture_mode = TEXTURE_MODES.get(material.texture, TEXTURE_IMAGE)
            key = (texture_mode, material.interpolation == "affine", self.folding.material_constants(obj),
                   vertex_source)
            specialization = specializations.get(key)
            if specialization is None:
                specialization = specializations[key] = self.pipeline_constants.get(
                    (light_count, directional, frame_constants, key), lambda: folding.pipeline_constants(
                        {"LIGHT_COUNT": light_count, "TEXTURE_MODE": texture_mode, "AFFINE_TEXTURE": key[1],
                         "DIRECTIONAL_LIGHTS": directional, "PASS": PASS_COLOUR, "VERTEX_SOURCE": vertex_source},
                        frame_constants, key[2]))
            translucent = material.opacity < 1.0
            culls: tuple[str, ...] = (obj.cull,)
            if translucent:
                if translucency.pass_kind != PASS_COLOUR:
                    replaced = translucent_specializations.get(id(specialization))
                    if replaced is None:
                        replaced = translucent_specializations[id(specialization)] = SURFACE_CONSTANTS.replace(
                            specialization, PASS=translucency.pass_kind)
                    specialization = replaced
                if translucency.two_sided_back_first and obj.cull == "none":
                    culls = ("front", "back")
            program_key = (material.shading, texture_mode != TEXTURE_NONE)
            program = programs.get(program_key)
            if program is None:
                model = MODELS.get(material.shading)
                if model is None:   # the loader's message, for a model unregistered since it loaded
                    listed = ", ".join(f'"{name}"' for name in MODELS)
                    raise SceneError(f'must be one of {listed}, got "{material.shading}"', file=scene.source,
                                     key_path=f"object[{obj.index}].material.shading")
                program = programs[program_key] = model.program(program_key[1])
            deferred_program = None
            if paths.paths[row] == "deferred":
                estimate = paths.pixels_per_triangle[row]
                if estimate is not None and math.isfinite(estimate):
                    stats["pixels_per_triangle"] = round(estimate, 4)
                fragment = MODELS[material.shading].deferred_fragment
                # With MSAA the per-sample variants (vkpipe/deferred.py).
                deferred_program = ((DEFERRED_VERTEX, fragment) if scene.image.samples == 1 else
                                    (f"{MULTISAMPLED_PREFIX}{DEFERRED_VERTEX}", f"{MULTISAMPLED_PREFIX}{fragment}"))
                kind = shape.shading_kind
                deferred = deferred_specializations.get((id(specialization), kind))
                if deferred is None:
                    deferred = deferred_specializations[(id(specialization), kind)] = SURFACE_CONSTANTS.replace(
                        specialization, SURFACE_KIND=kind)
                specialization = deferred
                stats["path"] = "deferred"
            items.append(DrawItem(
                obj=obj, row=row, slot=len(items),
                mesh=MeshSource(shape, m, n, mode, clustered, vertex_source), texture_mode=texture_mode,
                program=program, specialization=specialization, translucent=translucent,
                culls=culls, front_face_ccw=not batch.mirrored[row], deferred_program=deferred_program))
        return items, per_object


def _animated_shapes(scene: Scene) -> set[int]:
    """The indices of the objects whose shape an animation changes (a bound parameter)."""
    if scene.animation is None:
        return set()
    return {index for index, bindings in scene.animation.bindings.objects.items()
            if any(binding.part == "params" for binding in bindings)}


def _object_data(items: list[DrawItem], batch: ObjectBatch, camera: CameraMatrices) -> np.ndarray:
    """The ObjectData blocks of the visible objects, computed as one stack: each
    distinct material's values once, the matrices for all objects at once."""
    count = len(items)
    if count == 0:
        return gpu_layout.object_data(0)
    index = np.asarray([item.row for item in items], np.intp)
    slots: dict[int, int] = {}
    materials: list = []
    which = []
    for item in items:
        material = item.obj.material
        slot = slots.get(id(material))
        if slot is None:
            slot = slots[id(material)] = len(materials)
            materials.append(material)
        which.append(slot)
    table = gpu_layout.object_data(len(materials))
    for name in ("kd", "ks", "ka"):
        table[name][:, :3] = [getattr(material, name) for material in materials]
    table["params"]["shininess"] = [material.shininess for material in materials]
    table["params"]["opacity"] = [material.opacity for material in materials]
    table["texture_params"]["checker"] = [material.checker for material in materials]
    data = np.repeat(table, count) if len(materials) == 1 else table[np.asarray(which, np.intp)]
    gpu_layout.words(data, "mvp", "normal_matrix")[:] = batch.blocks(camera)[index]
    data["texture_params"]["object_index"] = index
    for item in items:
        if item.deferred_program is not None:
            data["surface_shape"][item.slot], data["params"]["phase"][item.slot] = item.mesh.shape.shading_values()
        elif item.mesh.vertex_source:
            surface_shape, motion = item.mesh.shape.device_values()
            data["surface_shape"][item.slot] = surface_shape
            data["params"]["phase"][item.slot] = motion[0]
    return data


def _screen_rects(items: list[DrawItem], shapes, batch: ObjectBatch, camera: CameraMatrices,
                  width: int, height: int) -> None:
    """Each item's ``screen_rect``: the pixels of the window rectangle that holds its world
    bounding sphere's projection (bounded by the planes through the eye tangent to the
    sphere), a pixel wider each side; the whole window where the sphere reaches the eye's
    plane."""
    rows = np.asarray([item.row for item in items], np.intp)
    model = batch.model[rows]
    spheres = [shapes[row].bounding_sphere() for row in rows.tolist()]
    centres = np.array([centre for centre, _ in spheres], np.float64).reshape(len(rows), 3)
    world = np.einsum("nij,nj->ni", model[:, :3, :3], centres) + model[:, :3, 3]
    radii = np.array([radius for _, radius in spheres], np.float64) * batch.largest_scale[rows]
    view = world @ camera.view[:3, :3].T + camera.view[:3, 3]        # the camera looks down -z
    depth = -view[:, 2]
    # Window position of the view-space direction (x, y, -1): x and y separately.
    view_to_window = np.linalg.inv(camera.view @ camera.window_to_world)

    def window(axis: int, slopes: np.ndarray) -> np.ndarray:
        points = np.zeros(slopes.shape + (4,))
        points[..., axis], points[..., 2], points[..., 3] = slopes, -1.0, 1.0
        projected = points @ view_to_window.T
        return projected[..., axis] / projected[..., 3]

    limits = []
    with np.errstate(all="ignore"):
        square = depth * depth - radii * radii
        for axis in (0, 1):
            c = view[:, axis]
            root = np.sqrt(np.maximum(c * c + square, 0.0))
            # The tangent lines' slopes c'/d of the circle (c, d), radius r, seen from the origin.
            slopes = np.stack([(c * depth - radii * root) / square, (c * depth + radii * root) / square], axis=1)
            limits.append(np.sort(window(axis, slopes), axis=1))
    near = ~(square > 1e-12 * depth * depth) | ~(depth > 0)
    for index, item in enumerate(items):
        (x_low, x_high), (y_low, y_high) = limits[0][index], limits[1][index]
        if near[index] or not np.isfinite([x_low, x_high, y_low, y_high]).all():
            item.screen_rect = (0, 0, width, height)
            continue
        x0, x1 = int(max(0, math.floor(x_low) - 1)), int(min(width, math.ceil(x_high) + 1))
        y0, y1 = int(max(0, math.floor(y_low) - 1)), int(min(height, math.ceil(y_high) + 1))
        item.screen_rect = (x0, y0, max(x0, x1), max(y0, y1))


def _sort_depths(items: list[DrawItem], shapes, batch: ObjectBatch, camera: CameraMatrices) -> None:
    """Each item's view depth of its bounding sphere's centre. Only the centre is
    needed: the world radius would cost an SVD per frame for an animated surface."""
    rows = [item.row for item in items]
    model = batch.model[np.asarray(rows, np.intp)]
    centres = np.array([shapes[row].bounding_sphere()[0] for row in rows], np.float64).reshape(len(rows), 3)
    world = (model[:, :3, 0] * centres[:, 0:1] + model[:, :3, 1] * centres[:, 1:2]
             + model[:, :3, 2] * centres[:, 2:3] + model[:, :3, 3])
    view = camera.view
    depths = -(view[2, 0] * world[:, 0] + view[2, 1] * world[:, 1] + view[2, 2] * world[:, 2] + view[2, 3])
    for item, depth in zip(items, depths.tolist()):
        item.sort_depth = depth


def frame_data(scene: Scene, camera: CameraMatrices) -> np.ndarray:
    """The FrameData block: eye, light count and lights, the depth peel's
    tolerance and direction, and the window-to-world matrix."""
    data = gpu_layout.frame_data()
    data["eye"][:3] = scene.camera.eye
    data["counts"]["light_count"] = len(scene.lights)
    lights = data["lights"]
    for i, light in enumerate(scene.lights):
        lights["position"][i] = (*folding.light_vector(light), 1.0 if light.position is not None else 0.0)
        lights["Le"][i, :3] = light.Le
        lights["La"][i, :3] = light.La
    # The peel's tolerance and depth direction (shaders_glsl/output.glsl).
    data["depth_peel"]["step"] = DEPTH_STEPS.get(scene.image.depth, 0.0)
    data["depth_peel"]["direction"] = -1.0 if scene.image.depth_mode in REVERSED_DEPTH_MODES else 1.0
    data["window_to_world"] = camera.window_to_world.T      # column by column, as GLSL reads a mat4
    return data


def cull_clusters(plan: FramePlan, bounds: Sequence[clusters.Clusters | None]) -> None:
    """Step two: each item's kept clusters (``item.clusters``) from its mesh's
    cluster bounds (``bounds[slot]``, None: drawn whole), and the triangles
    drawn in its stats where culling dropped some."""
    eye = np.asarray(plan.scene.camera.eye, np.float64)
    batch, pixels_per_unit = plan.batch, plan.camera.pixels_per_unit
    for item, cluster_bounds in zip(plan.items, bounds):
        if cluster_bounds is None:
            continue
        row = item.row
        eye_object = batch.linear_inverse[row] @ (eye - batch.model[row, :3, 3])
        singular = np.linalg.svd(batch.model[row, :3, :3], compute_uv=False)
        dropped = clusters.facing_away(cluster_bounds, eye_object, item.obj.cull, pixels_per_unit=pixels_per_unit,
                                       scale_range=(float(singular.min()), float(singular.max())))
        item.clusters = clusters.draw_commands(cluster_bounds, dropped) if dropped.any() else None
        if item.clusters is not None:
            plan.objects[row]["triangles_drawn"] = int(item.clusters[:, 0].sum()) // 3
