"""Scene -> frame plan -> Vulkan frame -> numpy image.

The renderer owns one Vulkan device for its whole life. Each frame it plans
the scene (vkpipe/plan.py: no Vulkan), gives the plan's draw items their
device resources (meshes: vkpipe/meshes.py; textures: vkpipe/textures.py;
pipelines: vkpipe/pipelines.py), writes the uniform and indirect buffers
(vkpipe/recording.py) and has the transparency mode's pass object
(vkpipe/passes.py) record the frame. Everything made on the device is kept
and reused across renders; the same scene rendered again is resubmitted as
recorded.
"""
from __future__ import annotations

import contextlib
import dataclasses
import threading
import time
from dataclasses import dataclass

import numpy as np
import vulkan as vk

from . import evaluation
from .errors import DeviceError
from .forward import ForwardPass
from .frame_stats import FrameStats
from .meshes import DeviceEvaluation, MeshCache
from .oit import OitPass
from .passes import Pass
from .peel import PeelPass
from .pipelines import Pipelines, create_temporary, pipeline_cache_path, spirv_dir  # noqa: F401 (re-exported)
from .gpu_layout import TEXTURE_IMAGE
from .plan import TEXTURE_MODES, DrawItem, FramePlan, Planner, check_limits, cull_clusters
from .recording import Draw, Frame, FrameBuffers, RecordContext
from .scene import Scene
from .textures import TextureCache
from .vk import Device, Instance
from .vk.compute import ComputeKernel
from .vk.device import keep_freed_memory_for_cpu_driver, release_freed_memory
from .vk.pipeline import DescriptorLayout, PipelineCache, PipelineState
from .vk.target import OffscreenTarget, Timestamps, depth_format
from .vk.texture import Sampler


@dataclass(eq=False)
class LastFrame:
    """What the previous render drew, kept to resubmit when the same scene comes again."""
    scene: Scene
    reusable: bool                 # no image texture to re-check, no cluster bounds due
    plan: FramePlan
    opaque: list[Draw]
    translucent: list[Draw]
    evaluations: list[DeviceEvaluation]


class Renderer:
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

    Memory: on a CPU device (lavapipe) the renderer asks glibc to keep freed
    memory in the process (vk.device.keep_freed_memory_for_cpu_driver, a
    process-wide setting: docs/performance.md); ``VKPIPE_MALLOC_TRIM=0``
    leaves malloc alone.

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
        self.surface_evaluation = surface_evaluation
        self.cluster_culling = cluster_culling
        self.direct_readback = direct_readback
        try:
            self._open(device, validation, fold_constants)
        except vk.VkError as error:
            self._stack.close()
            raise DeviceError(f"Vulkan driver failure: {type(error).__name__}") from None
        except BaseException:
            self._stack.close()
            raise

    def _open(self, device_name: str | None, validation: bool | None, fold_constants: bool) -> None:
        stack = self._stack
        self.instance = stack.enter_context(Instance(validation=validation, lavapipe_only=device_name is None))
        physical = self.instance.choose_device(device_name)
        if physical.device_type == "CPU":
            keep_freed_memory_for_cpu_driver()
        self.device = stack.enter_context(Device(self.instance, physical))
        self.layout = stack.enter_context(DescriptorLayout(self.device))
        self.pipeline_cache = stack.enter_context(PipelineCache(self.device, pipeline_cache_path(self.device),
                                                                create_temporary=create_temporary))
        # A lambda: the SPIR-V reader is looked up on each load (tests replace it).
        self.library = Pipelines(self.device, self.layout, self.pipeline_cache.handle,
                                 lambda name: self._read_spirv(name))
        stack.callback(self.library.close_shaders)
        # Reads the transparency passes' inputs (closed after the sets that use it).
        self.pass_sampler = stack.enter_context(Sampler(self.device))
        self.buffers = FrameBuffers(self.device, self.layout)
        stack.callback(self.buffers.close)
        # Frame start, passes start (after device evaluation), passes end, frame end.
        self.timestamps = Timestamps(self.device, 4)
        stack.callback(self.timestamps.close)
        self.command_buffer = self.device.allocate_command_buffer()
        stack.callback(self.device.free_command_buffer, self.command_buffer)
        self.targets: dict[tuple, OffscreenTarget] = {}
        self.cluster_culling = self.cluster_culling and self.device.indirect_count
        self.planner = Planner(fold_constants=fold_constants, surface_evaluation=self.surface_evaluation,
                               cluster_culling=self.cluster_culling)
        self.mesh_cache = MeshCache(self.device, self.library.shader, self.pipeline_cache.handle)
        self.forward = ForwardPass()
        self.passes: dict[str, Pass] = {mode: p for p in (self.forward, OitPass(), PeelPass()) for mode in p.modes}
        self._recorded = None                        # what the command buffer holds (see _record)
        self._last_frame: LastFrame | None = None
        self.recordings = 0                          # command buffers recorded so far
        self.textures = TextureCache(self.device, self.layout, self._wait_idle)
        # Closed before the pipelines' device goes away: the ExitStack unwinds in reverse.
        stack.callback(self._close_cached)
        stack.callback(self.textures.close)
        self.context = RecordContext(self.device, self.layout, self.library.pipeline, self.buffers,
                                     self.textures.white.descriptor_set, self.pass_sampler, self._wait_idle)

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

    @property
    def folding(self):
        """The constant-folding decisions (vkpipe/folding.py), made by the planner."""
        return self.planner.folding

    @property
    def pipelines(self) -> dict:
        return self.library.pipelines

    @property
    def texture_uploads(self) -> int:
        return self.textures.uploads

    def render(self, scene: Scene, *, stats: dict | None = None) -> np.ndarray:
        """Render ``scene``; returns uint8 (H, W, 3), or (H, W, 4) with ``[image] alpha``.

        If ``stats`` is a dict it is filled with the timings and the
        tessellation chosen per object (the CLI's ``--stats``; the fields of
        vkpipe.frame_stats.FrameStats). Renders from several threads take
        turns. After an exception the next render is right again, or, when
        the device can no longer be trusted, every later call raises DeviceError."""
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
        self.planner.forget()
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
        check_limits(scene)
        image = scene.image
        color_format = vk.VK_FORMAT_R8G8B8A8_SRGB if image.srgb else vk.VK_FORMAT_R8G8B8A8_UNORM
        depth = depth_format(self.device, image.depth)
        timing = {"tessellate_ms": 0.0, "upload_ms": 0.0}
        last = self._last_frame
        if last is None or last.scene is not scene or not last.reusable:
            # (The same immutable scene as the previous render reuses its draws,
            # uniform data and meshes, all still in place. Not with image textures,
            # re-checked every render: the file may have changed; nor while a
            # mesh's cluster bounds are due: made on its second frame.)
            self._last_frame = None
            plan = self.planner.plan(scene)
            last = self._device_draws(plan, color_format, depth, timing)
            self.buffers.write(plan, last.opaque + last.translucent)
            self._last_frame = last
        plan, opaque, translucent = last.plan, last.opaque, last.translucent
        target = self._target(image.width, image.height, color_format, depth, image.samples)
        frame = Frame(target=target, opaque=opaque, translucent=translucent, evaluations=last.evaluations,
                      clear_color=(*image.background, 0.0 if image.alpha else 1.0),
                      clear_depth=0.0 if plan.reversed_z else 1.0, near_depth=1.0 if plan.reversed_z else 0.0,
                      peel_layers=image.peel_layers)
        # Frames without translucent draws are one pass in every mode.
        frame_pass = self.passes[image.transparency] if translucent else self.forward
        self._record(frame, frame_pass)
        submit_start = time.perf_counter()
        self.device.submit_and_wait(self.command_buffer)
        submit_end = time.perf_counter()
        offsets = self.timestamps.offsets_ms() if stats is not None else None
        peel_layers_drawn = frame_pass.layers_drawn(self.context, frame) if stats is not None else None
        read_start = time.perf_counter()
        result = target.read(4 if image.alpha else 3)
        end = time.perf_counter()
        if stats is not None:
            stats.update(FrameStats(
                device=self.device_name, width=image.width, height=image.height, samples=image.samples,
                triangles=sum(o["triangles"] for o in plan.objects), draws=len(opaque) + len(translucent),
                transparency=image.transparency, peel_layers_drawn=peel_layers_drawn,
                tessellate_ms=round(timing["tessellate_ms"], 3), upload_ms=round(timing["upload_ms"], 3),
                prepare_ms=round((submit_start - start) * 1e3, 3), wait_ms=round((submit_end - submit_start) * 1e3, 3),
                gpu_ms=None if offsets is None else round(offsets[3], 3),
                # Device time by stage (lavapipe: the queue thread's clock between the commands).
                gpu_stages_ms=None if offsets is None else {
                    "evaluate": round(offsets[1], 3), "passes": round(offsets[2] - offsets[1], 3),
                    "readback": round(offsets[3] - offsets[2], 3)},
                readback_ms=round((end - read_start) * 1e3, 3), total_ms=round((end - start) * 1e3, 3),
                texture_uploads=self.textures.uploads, objects=plan.objects).as_dict())
        return result

    def _device_draws(self, plan: FramePlan, color_format: int, depth: int, timing: dict) -> LastFrame:
        """The plan's items with their meshes, textures and pipeline states, as draw calls."""
        scene = plan.scene
        self.mesh_cache.begin_frame()
        white = self.textures.white.descriptor_set
        meshes, texture_sets, files = [], [], {}
        for item in plan.items:
            meshes.append(self.mesh_cache.mesh(item.obj, item.mesh, timing))
            texture_set = white
            if item.texture_mode == TEXTURE_IMAGE:
                path = item.obj.material.texture
                texture_set = files.get(path)
                if texture_set is None:
                    texture_set = files[path] = self.textures.image_texture(scene, item.obj).descriptor_set
            texture_sets.append(texture_set)
        self.mesh_cache.end_frame()
        cull_clusters(plan, [mesh.clusters for mesh in meshes])
        base = PipelineState(vertex_shader="", fragment_shader="", color_format=color_format, depth_format=depth,
                             depth_compare="greater" if plan.reversed_z else "less", samples=scene.image.samples)
        translucent_pass = self.passes[scene.image.transparency]
        # Items that share their constants share their states (the constants are
        # one tuple object per distinct value in a plan).
        states: dict = {}

        def draws(items: list[DrawItem], translucent: bool) -> list[Draw]:
            out = []
            for item in items:
                key = (id(item.specialization), item.program, item.front_face_ccw, item.obj.cull, translucent)
                pairs = states.get(key)
                if pairs is None:
                    state = dataclasses.replace(base, vertex_shader=item.program[0], fragment_shader=item.program[1],
                                                front_face_ccw=item.front_face_ccw,
                                                specialization=item.specialization)
                    if translucent:
                        state = translucent_pass.translucent_state(state)
                    pairs = states[key] = [(cull, dataclasses.replace(state, cull=cull)) for cull in item.culls]
                mesh, texture_set, own_cull = meshes[item.slot], texture_sets[item.slot], item.obj.cull
                for cull, state in pairs:
                    # The kept clusters are those facing the object's own culled side away.
                    out.append(Draw(mesh, state, texture_set, item.slot,
                                    item.clusters if cull == own_cull else None))
            return out

        reusable = (all(TEXTURE_MODES.get(m) is not None for m in {o.material.texture for o in scene.objects})
                    and not any(mesh.cluster_triangles is not None for mesh in meshes))
        return LastFrame(scene, reusable, plan, draws(plan.opaque, False), draws(plan.translucent, True),
                         self.mesh_cache.frame_evaluations)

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

    def _record(self, frame: Frame, frame_pass: Pass) -> None:
        """Record the frame's commands, unless the command buffer already holds them.

        A frame that draws the same meshes with the same pipelines into the same
        target as the last one (a steady-state render; an animation that rewrites
        its meshes in place) is resubmitted as recorded: its per-object data live
        in the object buffer, rewritten every frame. Re-recording costs more Python
        time than lavapipe needs for a small frame."""
        key = self._recording_key(frame, frame_pass)
        if key is not None and key == self._recorded:
            return
        # Only a finished recording is one to resubmit (an exception may stop this one half-way).
        self._recorded = None
        self.recordings += 1
        cmd = self.command_buffer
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
        frame_pass.record(self.context, cmd, frame)
        self.timestamps.write(cmd, 2, vk.VK_PIPELINE_STAGE_BOTTOM_OF_PIPE_BIT)
        frame.target.copy_to_readback(cmd)
        self.timestamps.write(cmd, 3, vk.VK_PIPELINE_STAGE_BOTTOM_OF_PIPE_BIT)
        vk.vkEndCommandBuffer(cmd)
        self._recorded = key

    def _recording_key(self, frame: Frame, frame_pass: Pass):
        """Everything the recorded commands depend on (None: always re-record)."""
        pass_key = frame_pass.recording_key(frame)
        if pass_key is None:
            return None
        draws = tuple((d.mesh.vertices, d.mesh.indices, d.mesh.index_count, d.state, d.texture_set, d.slot,
                       d.draw_commands is None, d.indirect_slot, d.count_slot)
                      for d in frame.opaque + frame.translucent)
        return (frame_pass, pass_key, self.buffers.version, frame.target, frame.clear_color, frame.clear_depth,
                tuple(frame.evaluations), draws)

    def _wait_idle(self) -> None:
        """Wait for the device before destroying what it may use; a lost device
        (marked by the failure) is torn down all the same."""
        with contextlib.suppress(vk.VkError):
            self.device.wait_idle()

    def _close_cached(self) -> None:
        self._wait_idle()
        self.mesh_cache.close()
        self.textures.close_files()
        for frame_pass in set(self.passes.values()):
            frame_pass.close()
        for target in self.targets.values():
            target.close()
        self.targets.clear()
        self.library.close_pipelines()
        self.buffers.close_grown()
