"""Scene -> draw list -> Vulkan frame -> numpy image.

The renderer owns one Vulkan device for its whole life and reuses the shader
modules, pipelines (one per distinct state), targets (one per size and
format) and uploaded meshes (keyed by surface, parameters and tessellation)
across renders.
"""
from __future__ import annotations

import contextlib
import dataclasses
import math
import os
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import vulkan as vk

from . import clusters, evaluation, folding, surfaces, tessellation, transforms
from .errors import DeviceError, SceneError
from .scene import (INDEX_BYTES, MAX_LIGHTS, MAX_VERTEX_BYTES, SINGLE_SAMPLE_TRANSPARENCY, VERTEX_BYTES, Scene,
                    fixed_tessellations, format_bytes, mesh_bytes)
from .vk import Device, Instance
from .meshes import DeviceEvaluation, MeshBuffers, MeshCache
from .vk.compute import ComputeKernel
from .vk.device import release_freed_memory
from .vk.memory import Buffer
from .vk.pipeline import DescriptorLayout, GraphicsPipeline, PipelineCache, PipelineState, ShaderModule
from .vk.target import OffscreenTarget, Timestamps, depth_format, forget_uses
from .vk.texture import Sampler, Texture
from .vk.transparency import ACCUMULATION_FORMAT, REVEALAGE_FORMAT, OitTargets, PeelTargets
from .passes import COMPOSITE_PROGRAM, PASS_COLOUR, PASS_OIT, PASS_PEEL, TransparencyPasses

FRAME_UBO_BYTES = 32 + MAX_LIGHTS * 48 + 16 + 64   # eye, counts, lights, depth_peel, window_to_world
OBJECT_UBO_BYTES = 288                # 3 mat4 + 6 vec4, std140
TEXTURE_CACHE_SIZE = 32
SURFACE_CACHE_SIZE = 4096
# shading -> (vertex shader, fragment shader)
SHADING_PROGRAMS = {
    "phong": ("surface.vert", "phong.frag"),
    "flat": ("surface.vert", "flat.frag"),
    "npr": ("surface.vert", "npr.frag"),
    "gouraud": ("gouraud.vert", "gouraud.frag"),
}
# Textured materials use the variants compiled with -DTEXTURED (spirv/textured/),
# the only ones that interpolate texture coordinates.
TEXTURED_PROGRAMS = {shading: tuple(f"textured/{name}" for name in program)
                     for shading, program in SHADING_PROGRAMS.items()}
SHADERS = tuple(sorted({name for programs in (SHADING_PROGRAMS, TEXTURED_PROGRAMS)
                        for program in programs.values() for name in program}
                       | set(COMPOSITE_PROGRAM) | set(evaluation.KERNELS.values())))
TEXTURE_MODES = {None: 0, "checker": 1}   # anything else is an image file (mode 2)
# One step of a UNORM depth format: the depth peel's tolerance (stored depth is rounded).
DEPTH_STEP = {vk.VK_FORMAT_D16_UNORM: 1.0 / 65535, vk.VK_FORMAT_X8_D24_UNORM_PACK32: 1.0 / 16777215,
              vk.VK_FORMAT_D24_UNORM_S8_UINT: 1.0 / 16777215}
REVERSED_DEPTH_MODES = ("reversed", "reversed_infinite")
COMMAND_BYTES = 4 * clusters.DRAW_COMMAND_WORDS    # one VkDrawIndexedIndirectCommand
# An m × n grid has (m + 1)(n + 1) vertices and fewer quads: at most this many bytes a vertex.
GRID_BYTES_PER_VERTEX = VERTEX_BYTES + 6 * INDEX_BYTES
# An `auto` grid is also held to this many vertices per image pixel (part of its
# memory budget): a tolerance or field of view that asks for more (1e-9 px) would
# make triangles far below the rasterizer's 1/256-pixel grid, changing nothing seen.
AUTO_VERTICES_PER_PIXEL = 16


def pipeline_cache_path(device: Device) -> Path | None:
    """Where this device's pipeline cache persists between processes, or None
    when disabled (``VKPIPE_PIPELINE_CACHE=0``). Keyed by device, driver
    version and vkpipe version, so an upgrade never reads a stale cache."""
    if os.environ.get("VKPIPE_PIPELINE_CACHE", "1") == "0":
        return None
    from . import __version__

    base = os.environ.get("VKPIPE_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "vkpipe")
    props = device.properties
    uuid = bytes(vk.ffi.buffer(props.pipelineCacheUUID, 16)).hex()
    name = (f"pipelines-{props.vendorID:04x}-{props.deviceID:04x}-{props.driverVersion:x}-{uuid}"
            f"-vkpipe{__version__}.bin")
    return Path(base) / name


def spirv_dir() -> Path:
    """The folder the shaders are read from (vkpipe.shaders: $VKPIPE_SPIRV_DIR, the
    package data, or a checkout's spirv/); a Path for any package on disk."""
    from .shaders import spirv_dir as locate

    return locate()  # type: ignore[return-value]


@dataclass(eq=False)
class _TextureEntry:
    """An uploaded texture and the descriptor set that samples it."""
    texture: Texture
    descriptor_set: object


@dataclass(eq=False)
class _Draw:
    """One draw call: a mesh with a pipeline state and its object data."""
    mesh: MeshBuffers
    state: PipelineState
    object_data: np.ndarray        # (72,) float32, the ObjectData block
    texture_set: object
    slot: int = 0                  # index of its ObjectData in the object buffer
    # Cluster culling: the runs of kept clusters as indirect draw commands (None:
    # the whole mesh) and where they sit in the indirect buffer (set per frame).
    draw_commands: np.ndarray | None = None
    indirect_slot: int = 0
    count_slot: int = 0


@dataclass(eq=False)
class _Frame:
    """What one frame records: the target, the draws split by pass, the clears."""
    target: OffscreenTarget
    opaque: list[_Draw]
    translucent: list[_Draw]
    evaluations: list[DeviceEvaluation]   # kernels that write vertex buffers before the draws
    transparency: str
    clear_color: tuple[float, float, float, float]
    clear_depth: float
    near_depth: float              # the depth of the near plane (0, or 1 reversed)
    peel_layers: int


@dataclass(eq=False)
class _LastFrame:
    """What the previous render drew, kept to resubmit when the same scene comes again."""
    scene: Scene
    reusable: bool                 # no image texture to re-check, no cluster bounds due
    per_object: list[dict]
    opaque: list[_Draw]
    translucent: list[_Draw]
    evaluations: list[DeviceEvaluation]


@dataclass(eq=False)
class _Prepared:
    """One visible object: what to draw and where its bounding sphere sits in view space."""
    obj: object
    mesh: MeshBuffers
    object_data: np.ndarray | None     # its (72,) ObjectData row (set with every object's, in one stack)
    texture_set: object
    view_depth: float
    mirrored: bool
    specialization: tuple[int, ...]    # constant_id 0, 1, …: see folding.specialization
    draw_commands: np.ndarray | None   # cluster culling's indirect draws (None: the whole mesh)


class _Memo:
    """A bounded cache of values derived from immutable scene parts (camera and
    object matrices): an animation that moves only some things does not
    recompute the rest every frame. Oldest entries go first."""

    def __init__(self, size: int) -> None:
        self.size = size
        self.entries: OrderedDict = OrderedDict()

    def get(self, key, make):
        value = self.entries.get(key)
        if value is None:
            value = self.entries[key] = make()
            if len(self.entries) > self.size:
                self.entries.popitem(last=False)
        return value


@dataclass(eq=False)
class _CameraMatrices:
    """The matrices of one camera and image size (memoized, never modified)."""
    view: np.ndarray
    projection: np.ndarray
    view_projection: np.ndarray
    window_to_world: np.ndarray
    far: float                   # where objects stop being drawn (inf with an infinite far plane)
    pixels_per_unit: float       # focal length in pixels: a length L at view distance z spans L·this/z


@dataclass(eq=False)
class _ObjectBatch:
    """The matrices of every object of a scene, stacked (memoized, never modified).
    Made with elementwise numpy over the stack: 10,000 objects cost what a few
    did one by one, and an object's matrices do not depend on its neighbours."""
    model: np.ndarray            # (N, 4, 4)
    normal: np.ndarray           # (N, 4, 4): the ObjectData normal_matrix
    linear_inverse: np.ndarray   # (N, 3, 3): inverse of the model's linear part
    mirrored: np.ndarray         # (N,) bool: det < 0, the winding flips on screen
    # The first 48 words of each ObjectData block for the last camera seen (an
    # animation that moves nothing but a surface reuses them every frame).
    _blocks: tuple | None = None

    def blocks(self, camera: _CameraMatrices) -> np.ndarray:
        """(N, 48) float32: view-projection · model, model and normal matrix,
        each column-major as GLSL reads a mat4."""
        if self._blocks is not None and self._blocks[0] is camera:
            return self._blocks[1]
        count = len(self.model)
        blocks = np.empty((count, 48), np.float32)
        # GLSL matrices are column-major: the transpose of the row-major numpy matrix.
        blocks[:, 0:16] = _matmul4(camera.view_projection, self.model).transpose(0, 2, 1).reshape(count, 16)
        blocks[:, 16:32] = self.model.transpose(0, 2, 1).reshape(count, 16)
        blocks[:, 32:48] = self.normal.transpose(0, 2, 1).reshape(count, 16)
        blocks.flags.writeable = False
        self._blocks = (camera, blocks)
        return blocks


def _camera_matrices(scene: Scene) -> _CameraMatrices:
    image, camera = scene.image, scene.camera
    reversed_z = image.depth_mode in REVERSED_DEPTH_MODES
    infinite_far = image.depth_mode == "reversed_infinite"
    view = transforms.look_at(camera.eye, camera.lookat, camera.vup)
    projection = transforms.perspective(camera.fov, image.width / image.height, camera.near,
                                        camera.far, reversed_z=reversed_z, infinite_far=infinite_far)
    # With an infinite far plane nothing is clipped at `far`: do not cull objects beyond it.
    return _frozen(_CameraMatrices(view=view, projection=projection, view_projection=projection @ view,
                           window_to_world=transforms.window_to_world(view, projection, image.width, image.height),
                           far=math.inf if infinite_far else camera.far,
                           pixels_per_unit=abs(float(projection[1, 1])) * image.height / 2))


def _object_batch(objects, normal_transform: str) -> _ObjectBatch:
    """M = T · R · S for every object (transforms.model_matrices), its
    normal matrix (the inverse transpose of M's linear part) and winding."""
    count = len(objects)
    scale = np.array([o.scale for o in objects], np.float64).reshape(count, 3)
    axis = np.array([o.rotate.axis for o in objects], np.float64).reshape(count, 3)
    translate = np.array([o.translate for o in objects], np.float64).reshape(count, 3)
    with np.errstate(all="ignore"):
        largest = np.abs(axis).max(axis=1, initial=0.0)
    for what, bad in (("rotate.axis", ~(largest > 0) | ~np.isfinite(largest)),
                      ("scale", ~np.isfinite(scale).all(axis=1) | (scale == 0).any(axis=1)),
                      ("translate", ~np.isfinite(translate).all(axis=1))):
        if bad.any():     # scene.py refuses these; a Scene changed in code is checked here
            obj = objects[int(np.flatnonzero(bad)[0])]
            raise SceneError("must be finite and non-zero", key_path=f"object[{obj.index}].{what}")
    model = transforms.model_matrices(scale, axis, np.array([o.rotate.angle for o in objects], np.float64),
                                      translate)
    linear = model[:, :3, :3]
    inverse = np.linalg.inv(linear)
    normal = np.zeros((count, 4, 4))
    # "model" is the seed's known failure, kept selectable to show it: under
    # non-uniform scaling M itself tilts normals off the surface.
    normal[:, :3, :3] = linear if normal_transform == "model" else inverse.transpose(0, 2, 1)
    normal[:, 3, 3] = 1.0
    det = (linear[:, 0, 0] * (linear[:, 1, 1] * linear[:, 2, 2] - linear[:, 1, 2] * linear[:, 2, 1])
           - linear[:, 0, 1] * (linear[:, 1, 0] * linear[:, 2, 2] - linear[:, 1, 2] * linear[:, 2, 0])
           + linear[:, 0, 2] * (linear[:, 1, 0] * linear[:, 2, 1] - linear[:, 1, 1] * linear[:, 2, 0]))
    return _frozen(_ObjectBatch(model=model, normal=normal, linear_inverse=inverse, mirrored=det < 0))


def _matmul4(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a @ b for (…, 4, 4) stacks, as a fixed sum of four products, so every
    matrix of a stack gets the same bits whatever the stack's size."""
    return (a[..., :, 0:1] * b[..., 0:1, :] + a[..., :, 1:2] * b[..., 1:2, :]
            + a[..., :, 2:3] * b[..., 2:3, :] + a[..., :, 3:4] * b[..., 3:4, :])


def _frozen(record):
    """The record with its arrays made read-only: memoized values are shared by every frame."""
    for value in vars(record).values():
        if isinstance(value, np.ndarray):
            value.flags.writeable = False
    return record


def _with_pass(specialization: tuple[int, ...], pass_kind: int) -> tuple[int, ...]:
    """The same constants with PASS (constant_id folding.PASS_ID) replaced."""
    at = folding.PASS_ID
    return specialization[:at] + (pass_kind,) + specialization[at + 1:]


def _check_limits(scene: Scene) -> None:
    if len(scene.lights) > MAX_LIGHTS:
        raise SceneError(f"has {len(scene.lights)} lights; at most {MAX_LIGHTS} are supported",
                         file=scene.source, key_path="light")
    # scene.py refuses this when loading; a Scene changed in code is checked here.
    if scene.image.transparency in SINGLE_SAMPLE_TRANSPARENCY and scene.image.samples != 1:
        raise SceneError(f'transparency = "{scene.image.transparency}" is not supported with '
                         f"samples = {scene.image.samples}", file=scene.source, key_path="image.transparency")


def _material_path(obj) -> str:
    return f"material.{obj.material.name}" if obj.material.name else f"object[{obj.index}].material"


class Renderer(TransparencyPasses):
    """Renders scenes on one Vulkan device: ``with Renderer() as r: image = r.render(scene)``.

    ``device`` is a substring of the Vulkan device name (default: lavapipe,
    else the first device); ``validation`` turns the Khronos validation layer
    on (default: the ``VKPIPE_VALIDATION`` environment variable).
    ``fold_constants`` compiles values that stay put across renders (material,
    lights, eye) into the pipelines (vkpipe/folding.py); False reads them all
    from uniform buffers. ``surface_evaluation`` is where the surfaces that can
    be evaluated on the device get their vertices: "vertex" (in the vertex
    shader), "compute" (a kernel writes the vertex buffer) or "host" (numpy);
    see vkpipe/evaluation.py.
    ``cluster_culling`` skips blocks of triangles that all face the culled way
    (vkpipe/clusters.py); False draws every triangle of a culled object.
    ``direct_readback`` reads the colour image in place (True) or copies it to
    a readback buffer (False); default: in place on a CPU device (lavapipe).

    Threads: one Renderer may be shared; its renders take turns (a lock held
    for the whole render, and by ``close()``, which waits for a render in
    flight), so each returns its own scene's image. Renderers of their own
    render in parallel (each has its device and queue).

    Errors: after an exception from ``render()`` (a shader that cannot be
    loaded, memory that cannot be allocated, ...) the next render is right;
    if a submission, the wait for it or the device itself failed, every later
    call raises DeviceError. The grids of a scene are chosen within
    ``[image] memory_budget`` before anything is allocated.
    """

    def __init__(self, device: str | None = None, *, validation: bool | None = None,
                 fold_constants: bool = True, surface_evaluation: str = "vertex",
                 cluster_culling: bool = True, direct_readback: bool | None = None) -> None:
        if surface_evaluation not in evaluation.MODES:
            raise ValueError(f"surface_evaluation must be one of {evaluation.MODES}, got {surface_evaluation!r}")
        self._stack = contextlib.ExitStack()
        # Held by every render and by close(): a renderer's command buffer, fence,
        # buffers and caches are one frame's state, so threads take turns.
        self._lock = threading.Lock()
        self._unusable: str | None = None     # why every render raises (closed, device lost)
        self.folding = folding.ConstantFolding(fold_constants)
        self.surface_evaluation = surface_evaluation
        self.cluster_culling = cluster_culling
        self.direct_readback = direct_readback
        try:
            self._open(device, validation)
        except vk.VkError as error:
            self._stack.close()
            raise DeviceError(f"Vulkan driver failure: {type(error).__name__}") from None
        except BaseException:
            self._stack.close()
            raise

    def _open(self, device_name: str | None, validation: bool | None) -> None:
        stack = self._stack
        self.instance = stack.enter_context(Instance(validation=validation, lavapipe_only=device_name is None))
        self.device = stack.enter_context(Device(self.instance, self.instance.choose_device(device_name)))
        # Shader modules are made when a pipeline first needs them (a cold start
        # uses two of the fifteen), and destroyed after every pipeline.
        self.shaders: dict[str, ShaderModule] = {}
        stack.callback(self._close_shaders)
        self.layout = stack.enter_context(DescriptorLayout(self.device))
        self.pipeline_cache = stack.enter_context(PipelineCache(self.device, pipeline_cache_path(self.device)))
        # Reads the transparency passes' inputs (closed after the sets that use it).
        self.pass_sampler = stack.enter_context(Sampler(self.device))
        self.frame_buffer = stack.enter_context(
            Buffer(self.device, FRAME_UBO_BYTES, vk.VK_BUFFER_USAGE_UNIFORM_BUFFER_BIT))
        alignment = int(self.device.limits.minUniformBufferOffsetAlignment)
        self.object_stride = -(-OBJECT_UBO_BYTES // alignment) * alignment
        self.object_buffer: Buffer | None = None
        self.object_capacity = 0
        # Frame start, passes start (after device evaluation), passes end, frame end.
        self.timestamps = Timestamps(self.device, 4)
        stack.callback(self.timestamps.close)
        self.command_buffer = self.device.allocate_command_buffer()
        stack.callback(self.device.free_command_buffer, self.command_buffer)
        # Closed before the pipelines' device goes away: the ExitStack unwinds in reverse.
        self.pipelines: dict[PipelineState, GraphicsPipeline] = {}
        self.targets: dict[tuple, OffscreenTarget] = {}
        self.camera_matrices = _Memo(8)
        self.object_matrices = _Memo(2)      # _ObjectBatch by the objects' transforms (~0.5 KB an object)
        self._surfaces: dict[tuple, surfaces.Surface] = {}
        # The transparency modes' extra images, one set kept (like the target).
        self.oit_targets: OitTargets | None = None
        self.peel_targets: PeelTargets | None = None
        # Cluster culling's indirect draw commands and their counts (grown on demand).
        self.indirect_buffer: Buffer | None = None
        self.count_buffer: Buffer | None = None
        self.cluster_culling = self.cluster_culling and self.device.indirect_count
        self.mesh_cache = MeshCache(self.device, self._shader, self.pipeline_cache.handle,
                                    surface_evaluation=self.surface_evaluation,
                                    cluster_culling=self.cluster_culling)
        self._recorded = None                        # what the command buffer holds (see _record)
        self._last_frame: _LastFrame | None = None
        self.recordings = 0                          # command buffers recorded so far
        self.textures: OrderedDict[tuple, _TextureEntry] = OrderedDict()
        self.texture_uploads = 0      # image files uploaded so far (the cache's misses)
        stack.callback(self._close_cached)
        self._ensure_object_capacity(16)
        # Bound for objects without an image texture, so set 1 is always valid.
        self.white_texture = self._texture_entry(np.full((1, 1, 4), 255, np.uint8))
        stack.callback(self._close_texture_entry, self.white_texture)

    @staticmethod
    def _read_spirv(name: str) -> bytes:
        from .shaders import read_spirv

        return read_spirv(name)

    # -- public ---------------------------------------------------------------
    @property
    def device_name(self) -> str:
        return self.device.physical.name

    @property
    def validation_messages(self) -> list[str]:
        return self.instance.validation_errors()

    def render(self, scene: Scene, *, stats: dict | None = None) -> np.ndarray:
        """Render ``scene``; returns uint8 (H, W, 3), or (H, W, 4) with ``[image] alpha``.

        If ``stats`` is a dict it is filled with the timings and the
        tessellation chosen per object (the CLI's ``--stats``). Renders from
        several threads take turns. After an exception the next render is
        right again, or, when the device can no longer be trusted, every
        later call raises DeviceError."""
        with self._lock:
            if self._unusable is not None:
                raise DeviceError(self._unusable)
            try:
                return self._render(scene, stats)
            except BaseException as error:
                self._recover(error)
                if isinstance(error, (vk.VkError, vk.VkException)):
                    raise DeviceError(f"Vulkan driver failure while rendering: {type(error).__name__}") from None
                raise

    def _recover(self, error: BaseException) -> None:
        """Drop every piece of cross-frame state the failed render may have left
        half-updated, so the next render starts from what a fresh renderer knows
        (pipelines, shaders, textures and meshes are kept where complete: each
        is stored only once made). If the device is lost, or a submission or
        the wait for it failed, nothing can be trusted: every later call raises."""
        self._last_frame = None
        self._recorded = None
        self.camera_matrices.entries.clear()
        self.object_matrices.entries.clear()
        self.folding = folding.ConstantFolding(self.folding.enabled, self.folding.limit)
        if isinstance(error, vk.VkErrorDeviceLost) and self.device.lost is None:
            self.device.lost = "the Vulkan device was lost (VkErrorDeviceLost); create a new Renderer"
        if self.device.lost is None:
            try:
                self.device.wait_idle()
            except BaseException:
                pass         # wait_idle has marked the device lost
        if self.device.lost is not None:
            self._unusable = self.device.lost
            return
        try:
            self.mesh_cache.abandon_frame()
        except BaseException as failure:      # what is left cannot be vouched for
            self._unusable = (f"this Renderer could not recover from a failed render "
                              f"({type(failure).__name__}); create a new Renderer")

    def close(self) -> None:
        """Release the device and everything on it; waits for a render in another
        thread to finish first. Later renders raise DeviceError."""
        with self._lock:
            self._unusable = "this Renderer is closed"
            self._stack.close()
        release_freed_memory()

    def __enter__(self) -> "Renderer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- frame ----------------------------------------------------------------
    def _render(self, scene: Scene, stats: dict | None) -> np.ndarray:
        start = time.perf_counter()
        _check_limits(scene)
        image = scene.image
        reversed_z = image.depth_mode in REVERSED_DEPTH_MODES
        color_format = vk.VK_FORMAT_R8G8B8A8_SRGB if image.srgb else vk.VK_FORMAT_R8G8B8A8_UNORM
        depth = depth_format(self.device, image.depth)
        timing = {"tessellate_ms": 0.0, "upload_ms": 0.0}
        last = self._last_frame
        if last is not None and last.scene is scene and last.reusable:
            # The same (immutable) scene as the previous render: its draw list,
            # uniform data and meshes are all still in place. (Not with image
            # textures, re-checked every render: the file may have changed; nor
            # while a mesh's cluster bounds are due: made on its second frame.)
            # Re-dispatching the same kernels keeps the recorded commands valid.
            per_object, opaque, translucent, evaluations = (last.per_object, last.opaque, last.translucent,
                                                            last.evaluations)
        else:
            self._last_frame = None
            prepared, per_object, window_to_world = self._prepare_all(scene, timing)
            evaluations = self.mesh_cache.frame_evaluations
            base_state = PipelineState(
                vertex_shader="", fragment_shader="", color_format=color_format, depth_format=depth,
                depth_compare="greater" if reversed_z else "less", samples=image.samples)
            opaque, translucent = self._draw_lists(prepared, base_state, image.transparency)
            self._write_draw_commands(opaque + translucent)
            self._write_frame_data(scene, depth, reversed_z, window_to_world)
            self._write_object_data(prepared)
            reusable = (all(TEXTURE_MODES.get(m) is not None for m in {o.material.texture for o in scene.objects})
                        and not any(item.mesh.cluster_triangles is not None for item in prepared))
            self._last_frame = _LastFrame(scene, reusable, per_object, opaque, translucent, evaluations)
        target = self._target(image.width, image.height, color_format, depth, image.samples)
        frame = _Frame(target=target, opaque=opaque, translucent=translucent, evaluations=evaluations,
                       transparency=image.transparency,
                       clear_color=(*image.background, 0.0 if image.alpha else 1.0),
                       clear_depth=0.0 if reversed_z else 1.0, near_depth=1.0 if reversed_z else 0.0,
                       peel_layers=image.peel_layers)
        self._record(frame)
        submit_start = time.perf_counter()
        self.device.submit_and_wait(self.command_buffer)
        submit_end = time.perf_counter()
        offsets = self.timestamps.offsets_ms() if stats is not None else None
        peel_layers_drawn = None
        if image.transparency == "peel" and translucent:
            peel_layers_drawn = self.peel_targets.layers_drawn(image.peel_layers)
        read_start = time.perf_counter()
        result = target.read(4 if image.alpha else 3)
        end = time.perf_counter()
        if stats is not None:
            stats.update({
                "device": self.device_name,
                "width": image.width, "height": image.height, "samples": image.samples,
                "triangles": sum(o["triangles"] for o in per_object),
                "draws": len(opaque) + len(translucent),
                "transparency": image.transparency,
                "peel_layers_drawn": peel_layers_drawn,
                "tessellate_ms": round(timing["tessellate_ms"], 3),
                "upload_ms": round(timing["upload_ms"], 3),
                "prepare_ms": round((submit_start - start) * 1e3, 3),
                "wait_ms": round((submit_end - submit_start) * 1e3, 3),
                "gpu_ms": None if offsets is None else round(offsets[3], 3),
                # Device time by stage (lavapipe: the queue thread's clock between the commands).
                "gpu_stages_ms": None if offsets is None else {
                    "evaluate": round(offsets[1], 3), "passes": round(offsets[2] - offsets[1], 3),
                    "readback": round(offsets[3] - offsets[2], 3)},
                "readback_ms": round((end - read_start) * 1e3, 3),
                "total_ms": round((end - start) * 1e3, 3),
                "texture_uploads": self.texture_uploads,
                "objects": per_object,
            })
        return result

    def _prepare_all(self, scene: Scene, timing: dict) -> tuple[list[_Prepared], list[dict], np.ndarray]:
        """Every visible object's mesh, texture, constants and ObjectData block.

        The grids are all chosen (and checked against the memory budget) before
        anything is allocated; the matrices and ObjectData blocks are computed for
        all objects at once. What is left per object is choosing its mesh and
        pipeline constants."""
        image = scene.image
        objects = scene.objects
        camera = self.camera_matrices.get((scene.camera, image.width, image.height, image.depth_mode),
                                          lambda: _camera_matrices(scene))
        transform_key = (tuple((o.scale, o.rotate, o.translate) for o in objects), image.normal_transform)
        batch = self.object_matrices.get(transform_key, lambda: _object_batch(objects, image.normal_transform))
        shapes = [self._surface(obj) for obj in objects]
        grids = self._choose_grids(scene, camera, shapes, batch)
        self.mesh_cache.begin_frame()
        frame_constants = self.folding.frame_constants(scene, camera.window_to_world)
        directional = sum(1 << i for i, light in enumerate(scene.lights) if light.position is None)
        base_constants = (len(scene.lights), directional)
        specializations: dict = {}
        textures: dict = {}
        per_object: list[dict] = []
        prepared: list[_Prepared] = []
        rows: list[int] = []
        for row, (obj, surface, (m, n, reason, error_px)) in enumerate(zip(objects, shapes, grids)):
            visible = reason != "outside frustum"
            stats = {"index": obj.index, "surface": obj.surface, "m": m, "n": n,
                     "triangles": 2 * m * n if visible else 0, "reason": reason,
                     # (None where the rule gives no finite bound: JSON has no infinity.)
                     "estimated_error_px": (round(float(error_px), 4) if error_px is not None
                                            and math.isfinite(error_px) else None)}
            per_object.append(stats)
            if not visible:
                continue
            mesh = self.mesh_cache.mesh(obj, surface, m, n, timing)
            stats["evaluated_on"] = ("vertex" if mesh.vertex_source else
                                     "compute" if mesh.evaluation is not None else "host")
            material = obj.material
            texture_mode = TEXTURE_MODES.get(material.texture, 2)
            if texture_mode == 2:
                texture_set = textures.get(material.texture)
                if texture_set is None:
                    texture_set = textures[material.texture] = self._image_texture(scene, obj).descriptor_set
            else:
                texture_set = self.white_texture.descriptor_set
            draw_commands = None
            if mesh.clusters is not None:
                draw_commands = self._kept_clusters(scene, camera, batch, row, mesh, obj)
                if draw_commands is not None:
                    stats["triangles_drawn"] = int(draw_commands[:, 0].sum()) // 3
            key = (texture_mode, material.interpolation == "affine", self.folding.material_constants(obj),
                   mesh.vertex_source)
            specialization = specializations.get(key)
            if specialization is None:
                specialization = specializations[key] = folding.specialization(
                    (base_constants[0], texture_mode, int(key[1]), base_constants[1]),
                    PASS_COLOUR, frame_constants, key[2]) + (mesh.vertex_source,)
            rows.append(row)
            prepared.append(_Prepared(obj=obj, mesh=mesh, object_data=None, texture_set=texture_set,
                                      view_depth=0.0, mirrored=bool(batch.mirrored[row]),
                                      specialization=specialization, draw_commands=draw_commands))
        self.mesh_cache.end_frame()
        self._object_blocks(prepared, rows, shapes, grids, batch, camera, image.transparency)
        return prepared, per_object, camera.window_to_world

    def _surface(self, obj) -> surfaces.Surface:
        key = (obj.surface, tuple(sorted(obj.params.items())))
        surface = self._surfaces.get(key)
        if surface is None:
            surface = self._surfaces[key] = surfaces.make_surface(obj.surface, obj.params)
            if len(self._surfaces) > SURFACE_CACHE_SIZE:
                self._surfaces.pop(next(iter(self._surfaces)))
        return surface

    def _object_blocks(self, prepared: list[_Prepared], rows: list[int], shapes, grids, batch: _ObjectBatch,
                       camera: _CameraMatrices, transparency: str) -> None:
        """The ObjectData blocks (one (72,) float32 row each) of the visible objects,
        computed as one stack, and their view depths where they are sorted."""
        count = len(prepared)
        if count == 0:
            return
        index = np.asarray(rows, np.intp)
        materials: dict[int, int] = {}
        templates: list[np.ndarray] = []
        which = []
        for item in prepared:
            material = item.obj.material
            slot = materials.get(id(material))
            if slot is None:
                slot = materials[id(material)] = len(templates)
                block = np.zeros(OBJECT_UBO_BYTES // 4, np.float32)
                block[48:51], block[52:55], block[56:59] = material.kd, material.ks, material.ka
                block[60], block[61] = material.shininess, material.opacity
                block[65:67] = material.checker
                templates.append(block)
            which.append(slot)
        data = (np.repeat(templates[0][None], count, axis=0) if len(templates) == 1
                else np.stack(templates)[np.asarray(which, np.intp)])
        data[:, 0:48] = batch.blocks(camera)[index]
        for slot, (item, row) in enumerate(zip(prepared, rows)):
            item.object_data = data[slot]
            if item.mesh.vertex_source:
                m, n = grids[row][:2]
                block = evaluation.parameters(shapes[row], m, n)
                data[slot, 62], data[slot, 68:72] = block[4], block[0:4]     # params.z = phase, surface_shape
        if transparency != "sorted" or all(item.obj.material.opacity >= 1.0 for item in prepared):
            return
        # Only the centre is needed (sorting translucent objects): the world
        # radius would cost an SVD per frame for an animated surface.
        model = batch.model[index]
        centres = np.array([shapes[row].bounding_sphere()[0] for row in rows], np.float64).reshape(count, 3)
        world = (model[:, :3, 0] * centres[:, 0:1] + model[:, :3, 1] * centres[:, 1:2]
                 + model[:, :3, 2] * centres[:, 2:3] + model[:, :3, 3])
        view = camera.view
        depths = -(view[2, 0] * world[:, 0] + view[2, 1] * world[:, 1] + view[2, 2] * world[:, 2] + view[2, 3])
        for item, depth in zip(prepared, depths.tolist()):
            item.view_depth = depth

    def _kept_clusters(self, scene: Scene, camera: _CameraMatrices, batch: _ObjectBatch, row: int,
                       mesh: MeshBuffers, obj) -> np.ndarray | None:
        """Cluster culling's indirect draws for one object (None: every cluster is kept)."""
        linear_inverse = batch.linear_inverse[row]
        eye_object = linear_inverse @ (np.asarray(scene.camera.eye, np.float64) - batch.model[row, :3, 3])
        singular = np.linalg.svd(batch.model[row, :3, :3], compute_uv=False)
        dropped = clusters.facing_away(mesh.clusters, eye_object, obj.cull, pixels_per_unit=camera.pixels_per_unit,
                                       scale_range=(float(singular.min()), float(singular.max())))
        return clusters.draw_commands(mesh.clusters, dropped) if dropped.any() else None

    def _choose_grids(self, scene: Scene, camera: _CameraMatrices, shapes, batch: _ObjectBatch
                      ) -> list[tuple[int, int, str, float | None]]:
        """(m, n, reason, estimated error) per object, within the scene's memory budget.

        Fixed grids count once per distinct mesh; if they alone exceed the budget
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
            raise SceneError(message, file=scene.source, key_path=f"object[{index}].tessellation",
                             hint='use fewer segments, tessellation = "auto", or a larger memory_budget')
        grids: list = [None] * len(shapes)
        autos: list[int] = []
        for row, obj in enumerate(scene.objects):
            if obj.tessellation == "auto":
                autos.append(row)
            else:
                grids[row] = (*obj.tessellation, "fixed", None)
        if not autos:
            return grids
        left = budget - fixed_bytes
        pixel_cap = AUTO_VERTICES_PER_PIXEL * image.width * image.height
        cap = min(MAX_VERTEX_BYTES // VERTEX_BYTES, pixel_cap, left // GRID_BYTES_PER_VERTEX)
        demands: dict[int, int] = {}
        self._auto_grids(scene, camera, shapes, batch, autos, cap, grids)
        for row in autos:
            m, n, reason, _ = grids[row]
            if reason != "outside frustum":
                demands[row] = mesh_bytes(m, n)
        if sum(demands.values()) <= left:
            return grids
        minimum = sum(mesh_bytes(*shapes[row].min_segments) for row in demands)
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
            self._auto_grids(scene, camera, shapes, batch, order[position:],
                             min(cap, share // GRID_BYTES_PER_VERTEX), grids)
            break
        return grids

    @staticmethod
    def _auto_grids(scene: Scene, camera: _CameraMatrices, shapes, batch: _ObjectBatch, rows: list[int],
                    max_vertices: int, grids: list) -> None:
        """grids[row] = (m, n, reason, estimated error) for these auto objects, each
        surface's objects chosen in one call (the same choices as one by one)."""
        by_surface: dict[int, list[int]] = {}
        for row in rows:
            by_surface.setdefault(id(shapes[row]), []).append(row)
        for same in by_surface.values():
            surface = shapes[same[0]]
            mmin, nmin = surface.min_segments
            choices = tessellation.choose_tessellations(
                surface, batch.model[same], camera.view, scene.camera.fov, scene.image.height, scene.camera.near,
                camera.far, scene.image.tolerance, max_vertices=max(max_vertices, (mmin + 1) * (nmin + 1)),
                aspect=scene.image.width / scene.image.height)
            # The renderer's vertex caps are all the memory budget (its share, the pixel cap).
            reasons = ["budget" if reason == "clamped" else reason for reason in choices.reason]
            for row, m, n, reason, error in zip(same, choices.m.tolist(), choices.n.tolist(), reasons,
                                                choices.estimated_error_px.tolist()):
                grids[row] = (m, n, reason, error)

    def _draw_lists(self, prepared: list[_Prepared], base: PipelineState,
                    transparency: str) -> tuple[list[_Draw], list[_Draw]]:
        """(opaque draws in file order, translucent draws in the order of the mode).

        - ``sorted``: back to front by bounding-sphere depth, blended without
          writing depth; one with culling off is drawn twice, back faces
          first, so a closed translucent surface composites its far side under
          its near side (as three.js does).
        - ``unsorted``: the same blending in file order, one draw per object
          (the failure the sorting exists to avoid).
        - ``oit``: file order (the result does not depend on it), one draw per
          object into the accumulation and revealage targets.
        - ``peel``: file order, one draw per object per layer, writing depth
          into the layer's depth image: the nearest fragment behind the
          previous layer wins. (A depth-only draw followed by shading only the
          winner, depth EQUAL, measured 1.5x slower on lavapipe: fragments,
          not shading, dominate its cost.)
        """
        opaque = [(slot, p) for slot, p in enumerate(prepared) if p.obj.material.opacity >= 1.0]
        translucent = [(slot, p) for slot, p in enumerate(prepared) if p.obj.material.opacity < 1.0]
        if transparency == "sorted":
            translucent.sort(key=lambda item: -item[1].view_depth)   # stable: ties keep file order

        # Objects that share their constants share their states (the constants are
        # one tuple object per distinct value in a frame, see _prepare_all).
        states: dict = {}

        def state_pairs(item: _Prepared, translucent_pass: bool) -> list[tuple[str, PipelineState]]:
            programs = TEXTURED_PROGRAMS if item.specialization[1] else SHADING_PROGRAMS
            vertex, fragment = programs[item.obj.material.shading]
            state = dataclasses.replace(base, vertex_shader=vertex, fragment_shader=fragment,
                                        # A mirroring model matrix reverses the winding on screen.
                                        front_face_ccw=not item.mirrored,
                                        specialization=item.specialization)
            culls = [item.obj.cull]
            if translucent_pass:
                state = Renderer._translucent_state(state, transparency)
                if transparency == "sorted" and item.obj.cull == "none":
                    culls = ["front", "back"]
            return [(cull, dataclasses.replace(state, cull=cull)) for cull in culls]

        def draws(items, translucent_pass: bool) -> list[_Draw]:
            out = []
            for slot, item in items:
                obj = item.obj
                key = (id(item.specialization), obj.material.shading, item.mirrored, obj.cull, translucent_pass)
                pairs = states.get(key)
                if pairs is None:
                    pairs = states[key] = state_pairs(item, translucent_pass)
                for cull, state in pairs:
                    # The kept clusters are those facing the object's own culled side away.
                    commands = item.draw_commands if cull == obj.cull else None
                    out.append(_Draw(mesh=item.mesh, state=state, object_data=item.object_data,
                                     texture_set=item.texture_set, slot=slot, draw_commands=commands))
            return out

        return draws(opaque, False), draws(translucent, True)

    @staticmethod
    def _translucent_state(state: PipelineState, transparency: str) -> PipelineState:
        if transparency in ("sorted", "unsorted"):
            return dataclasses.replace(state, blend="alpha", depth_write=False)
        if transparency == "oit":
            # Depth-tested against the opaque depth, never written: every translucent
            # fragment in front of the opaque surface counts.
            return dataclasses.replace(
                state, color_format=ACCUMULATION_FORMAT, blend="add", depth_write=False,
                extra_attachments=((REVEALAGE_FORMAT, "revealage"),),
                specialization=_with_pass(state.specialization, PASS_OIT))
        # peel: no blending; the depth test keeps the nearest fragment behind the previous layer.
        return dataclasses.replace(state, color_format=ACCUMULATION_FORMAT,
                                   specialization=_with_pass(state.specialization, PASS_PEEL))

    # -- textures -------------------------------------------------------------
    def _image_texture(self, scene: Scene, obj) -> _TextureEntry:
        """The uploaded texture for an image file, cached by path, size and mtime."""
        from .imageio import ImageFileError, read_image

        path = obj.material.texture
        where = f"{_material_path(obj)}.texture"
        try:
            info = os.stat(path)
        except OSError as error:
            raise SceneError(f"cannot be read: {path} ({error.strerror})", file=scene.source,
                             key_path=where) from None
        key = (path, info.st_size, info.st_mtime_ns)
        entry = self.textures.get(key)
        if entry is not None:
            self.textures.move_to_end(key)
            return entry
        # The device's limit is checked from the file's header, before decoding:
        # an image the device cannot hold is bad input (exit 2), not a driver failure.
        try:
            pixels = read_image(path, max_dimension=int(self.device.limits.maxImageDimension2D))
        except ImageFileError as error:
            raise SceneError(f"cannot be read as an image: {path}", file=scene.source, key_path=where,
                             hint=error.reason) from None
        if pixels.shape[2] == 3:
            pixels = np.concatenate([pixels, np.full(pixels.shape[:2] + (1,), 255, np.uint8)], axis=2)
        entry = self.textures[key] = self._texture_entry(pixels)
        self.texture_uploads += 1
        while len(self.textures) > TEXTURE_CACHE_SIZE:
            self._close_texture_entry(self.textures.popitem(last=False)[1])
        return entry

    def _texture_entry(self, pixels: np.ndarray) -> _TextureEntry:
        texture = Texture(self.device, pixels)
        try:
            descriptor_set = self.layout.texture_set(texture.image.view, texture.sampler)
        except BaseException:
            # Not yet in the cache, so nothing else would ever close it.
            texture.close()
            raise
        return _TextureEntry(texture, descriptor_set)

    def _close_texture_entry(self, entry: _TextureEntry) -> None:
        self._wait_idle()
        self.layout.free_texture_set(entry.descriptor_set)
        entry.texture.close()

    # -- per-frame data -------------------------------------------------------
    def _write_frame_data(self, scene: Scene, depth: int, reversed_z: bool, window_to_world: np.ndarray) -> None:
        data = np.zeros(FRAME_UBO_BYTES // 4, np.float32)
        data[0:3] = scene.camera.eye
        data[4:8].view(np.int32)[0] = len(scene.lights)
        lights = data[8:8 + 12 * MAX_LIGHTS].reshape(MAX_LIGHTS, 12)
        # depth_peel (shaders_glsl/output.glsl): the peel's tolerance and depth direction.
        data[-20:-18] = DEPTH_STEP.get(depth, 0.0), -1.0 if reversed_z else 1.0
        data[-16:] = window_to_world.T.reshape(-1)      # column-major for GLSL
        for i, light in enumerate(scene.lights):
            lights[i, 0:4] = (*folding.light_vector(light), 1.0 if light.position is not None else 0.0)
            lights[i, 4:7] = light.Le
            lights[i, 8:11] = light.La
        self.frame_buffer.write(data)

    def _write_draw_commands(self, draws: list[_Draw]) -> None:
        """Give each cluster-culled draw its slots and write its commands and count.

        Each draw owns ``max_runs`` command slots, so the slots (and the recorded
        commands) depend only on the frame's structure, not on what is kept."""
        culled = [d for d in draws if d.draw_commands is not None]
        if not culled:
            return
        capacity = sum(d.mesh.clusters.max_runs for d in culled)
        if self.indirect_buffer is None or self.indirect_buffer.size < capacity * COMMAND_BYTES:
            self._grow_indirect(capacity, len(culled))
        elif self.count_buffer.size < 4 * len(culled):
            self._grow_indirect(capacity, len(culled))
        commands = self.indirect_buffer.array(np.uint32)
        counts = self.count_buffer.array(np.uint32)
        base = 0
        for index, draw in enumerate(culled):
            draw.indirect_slot, draw.count_slot = base, index
            rows = draw.draw_commands
            words = clusters.DRAW_COMMAND_WORDS
            commands[base * words:(base + len(rows)) * words] = rows.reshape(-1)
            counts[index] = len(rows)
            base += draw.mesh.clusters.max_runs

    def _grow_indirect(self, commands: int, counts: int) -> None:
        # The new buffers first: if one cannot be made, the old ones stay in place.
        with contextlib.ExitStack() as stack:
            indirect = stack.enter_context(
                Buffer(self.device, 2 * commands * COMMAND_BYTES, vk.VK_BUFFER_USAGE_INDIRECT_BUFFER_BIT))
            count = stack.enter_context(Buffer(self.device, 8 * counts, vk.VK_BUFFER_USAGE_INDIRECT_BUFFER_BIT))
            stack.pop_all()
        self._recorded = None     # the recorded commands name the old buffers
        for buffer in (self.indirect_buffer, self.count_buffer):
            if buffer is not None:
                buffer.close()
        self.indirect_buffer, self.count_buffer = indirect, count

    def _write_object_data(self, prepared: list[_Prepared]) -> None:
        """Every visible object's ObjectData block into its slot (one strided copy)."""
        self._ensure_object_capacity(len(prepared))
        if not prepared:
            return
        words = self.object_stride // 4
        slots = self.object_buffer.array(np.float32, self.object_capacity * words).reshape(-1, words)
        slots[:len(prepared), :OBJECT_UBO_BYTES // 4] = np.stack([item.object_data for item in prepared])

    def _ensure_object_capacity(self, count: int) -> None:
        if count <= self.object_capacity:
            return
        capacity = max(16, 1 << (count - 1).bit_length())
        # The new buffer first: if it cannot be made, the old one stays bound and valid.
        buffer = Buffer(self.device, capacity * self.object_stride, vk.VK_BUFFER_USAGE_UNIFORM_BUFFER_BIT)
        self._recorded = None    # updating a bound descriptor set invalidates recorded commands
        self.layout.bind_buffers(self.frame_buffer.handle, FRAME_UBO_BYTES, buffer.handle, OBJECT_UBO_BYTES)
        if self.object_buffer is not None:
            self.object_buffer.close()
        self.object_buffer, self.object_capacity = buffer, capacity

    def _pipeline(self, state: PipelineState) -> GraphicsPipeline:
        pipeline = self.pipelines.get(state)
        if pipeline is None:
            pipeline = GraphicsPipeline(self.device, state, self.layout, self._shader(state.vertex_shader),
                                        self._shader(state.fragment_shader), self.pipeline_cache.handle)
            self.pipelines[state] = pipeline
        return pipeline

    def _target(self, width: int, height: int, color_format: int, depth: int, samples: int) -> OffscreenTarget:
        key = (width, height, color_format, depth, samples)
        target = self.targets.get(key)
        if target is None:
            # Keep one target: a renderer that changes size releases the old images.
            for old in self.targets.values():
                old.close()
            self.targets.clear()
            target = self.targets[key] = OffscreenTarget(self.device, width, height, color_format, depth,
                                                         samples, direct=self.direct_readback)
        return target

    def _record(self, frame: _Frame) -> None:
        """Record the frame's commands, unless the command buffer already holds them.

        A frame that draws the same meshes with the same pipelines into the same
        target as the last one (a steady-state render; an animation that rewrites
        its meshes in place) is resubmitted as recorded: its per-object data live
        in the object buffer, rewritten every frame. Re-recording costs more Python
        time than lavapipe needs for a small frame."""
        key = self._recording_key(frame)
        if key is not None and key == self._recorded:
            return
        # Only a finished recording is one to resubmit (an exception may stop this one half-way).
        self._recorded = None
        self.recordings += 1
        cmd, target = self.command_buffer, frame.target
        vk.vkResetCommandBuffer(cmd, 0)
        vk.vkBeginCommandBuffer(cmd, vk.VkCommandBufferBeginInfo(
            sType=vk.VK_STRUCTURE_TYPE_COMMAND_BUFFER_BEGIN_INFO))
        self.timestamps.reset(cmd)
        self.timestamps.write(cmd, 0, vk.VK_PIPELINE_STAGE_TOP_OF_PIPE_BIT)
        for item in frame.evaluations:
            item.kernel.dispatch(cmd, item.descriptor_set, item.vertex_count)
        if frame.evaluations:
            ComputeKernel.barrier_before_vertex_input(cmd)
        # Bottom of pipe: written once the kernels before it have finished (on a GPU too).
        self.timestamps.write(cmd, 1, vk.VK_PIPELINE_STAGE_BOTTOM_OF_PIPE_BIT)
        if frame.transparency in ("sorted", "unsorted") or not frame.translucent:
            # One pass: opaque draws, then the blended translucent ones.
            target.begin(cmd, frame.clear_color, frame.clear_depth)
            self._draw(cmd, frame.opaque + frame.translucent)
            target.end_rendering(cmd)
        else:
            passes = self._pass_targets(target, frame.transparency)
            forget_uses(*passes.images)
            self._opaque_pass(cmd, frame)
            if frame.transparency == "oit":
                self._oit_accumulation_pass(cmd, frame, passes)
                self._oit_resolve_pass(cmd, frame, passes)
            else:
                self._peel_start(cmd, frame, passes)
                for layer in range(frame.peel_layers):
                    self._peel_layer(cmd, frame, passes, layer)
                self._peel_over_pass(cmd, frame, passes)
        self.timestamps.write(cmd, 2, vk.VK_PIPELINE_STAGE_BOTTOM_OF_PIPE_BIT)
        target.copy_to_readback(cmd)
        self.timestamps.write(cmd, 3, vk.VK_PIPELINE_STAGE_BOTTOM_OF_PIPE_BIT)
        vk.vkEndCommandBuffer(cmd)
        self._recorded = key

    @staticmethod
    def _recording_key(frame: _Frame):
        """Everything the recorded commands depend on (None: always re-record)."""
        if frame.transparency in ("oit", "peel") and frame.translucent:
            return None          # multi-pass frames: pass targets come and go
        draws = tuple((d.mesh.vertices, d.mesh.indices, d.mesh.index_count, d.state, d.texture_set, d.slot,
                       d.draw_commands is None, d.indirect_slot, d.count_slot)
                      for d in frame.opaque + frame.translucent)
        return (frame.target, frame.clear_color, frame.clear_depth, tuple(frame.evaluations), draws)

    def _draw(self, cmd, draws: list[_Draw], pass_set=None) -> None:
        """Bind and draw each mesh; ``pass_set`` is set 2, the pass's input (a dummy if none).

        The per-draw commands call the driver's entry points directly (vk.lib):
        the bindings' Python wrappers convert every argument on each call, which
        made recording 10,000 draws take ~1 s. A mesh drawn again right after
        itself is not bound again."""
        lib, ffi = vk.lib, vk.ffi
        graphics = vk.VK_PIPELINE_BIND_POINT_GRAPHICS
        layout, stride = self.layout.pipeline_layout, self.object_stride
        sets = ffi.new("VkDescriptorSet[3]", [self.layout.set, ffi.NULL,
                                              pass_set or self.white_texture.descriptor_set])
        offset = ffi.new("uint32_t[1]")
        vertex_buffer, vertex_offset = ffi.new("VkBuffer[1]"), ffi.new("VkDeviceSize[1]")
        bound = bound_mesh = None
        for draw in draws:
            pipeline = self._pipeline(draw.state)
            if pipeline is not bound:
                lib.vkCmdBindPipeline(cmd, graphics, pipeline.handle)
                bound = pipeline
            sets[1] = draw.texture_set
            offset[0] = draw.slot * stride
            lib.vkCmdBindDescriptorSets(cmd, graphics, layout, 0, 3, sets, 1, offset)
            mesh = draw.mesh
            if mesh is not bound_mesh:
                vertex_buffer[0] = mesh.vertices.handle
                lib.vkCmdBindVertexBuffers(cmd, 0, 1, vertex_buffer, vertex_offset)
                lib.vkCmdBindIndexBuffer(cmd, mesh.indices.handle, 0, vk.VK_INDEX_TYPE_UINT32)
                bound_mesh = mesh
            if draw.draw_commands is None:
                lib.vkCmdDrawIndexed(cmd, mesh.index_count, 1, 0, 0, 0)
            else:
                # The count is read from the buffer: the recording stays valid as the runs change.
                vk.vkCmdDrawIndexedIndirectCount(
                    cmd, self.indirect_buffer.handle, draw.indirect_slot * COMMAND_BYTES,
                    self.count_buffer.handle, draw.count_slot * 4, mesh.clusters.max_runs, COMMAND_BYTES)

    def _shader(self, name: str) -> ShaderModule:
        module = self.shaders.get(name)
        if module is None:
            if name not in SHADERS:
                raise ValueError(f"unknown shader {name!r}")
            module = self.shaders[name] = ShaderModule(self.device, self._read_spirv(name))
        return module

    def _close_shaders(self) -> None:
        for module in reversed(list(self.shaders.values())):
            module.close()
        self.shaders.clear()

    def _wait_idle(self) -> None:
        """Wait for the device before destroying what it may use; a lost device
        (marked by the failure) is torn down all the same."""
        with contextlib.suppress(vk.VkError):
            self.device.wait_idle()

    def _close_cached(self) -> None:
        self._wait_idle()
        self.mesh_cache.close()
        for entry in self.textures.values():
            self._close_texture_entry(entry)
        self.textures.clear()
        self._close_pass_targets()
        for target in self.targets.values():
            target.close()
        self.targets.clear()
        for pipeline in self.pipelines.values():
            pipeline.close()
        self.pipelines.clear()
        if self.object_buffer is not None:
            self.object_buffer.close()
            self.object_buffer = None
        for buffer in (self.indirect_buffer, self.count_buffer):
            if buffer is not None:
                buffer.close()
        self.indirect_buffer = self.count_buffer = None
