"""Scene -> frame plan -> Vulkan frame -> numpy image.

The renderer owns one Vulkan device for its whole life. Each frame it plans the scene
(vkpipe/plan.py, no Vulkan), gives the plan's items their meshes (meshes.py), textures
(textures.py) and pipelines (pipelines.py), writes the frame's buffers (recording.py) and
has the mode's pass object (passes.py) record it (commands.py), after the deferred pass
(deferred.py) where objects are drawn deferred; render_layers adds the AOV pass
(aov_pass.py) and reads a float target. What it makes on the device is kept across renders.
"""
from __future__ import annotations

import contextlib
import os
import threading
import time
from typing import Sequence

import numpy as np
import vulkan as vk

from . import evaluation, transparency
from .aov_pass import AovPass, check_aovs, layer_arrays, raster_aovs, refined
from .deferred import DeferredPass
from .errors import DeviceError
from .forward import ForwardPass
from .frame_stats import measured
from .meshes import MeshCache
from .passes import Pass
from .pipelines import Pipelines, pipeline_cache_path, save_pipeline_cache, spirv_dir  # noqa: F401 (re-exported)
from .plan import Planner
from .commands import CommandRecorder, device_draws, draws_for
from .recording import Frame, FrameBuffers, RecordContext, Targets, definitions_revision
from .scene import Scene, as_scene
from .shaders import read_spirv
from .textures import TextureCache
from .vk import Device, Instance
from .vk.device import keep_freed_memory_for_cpu_driver, release_freed_memory
from .vk.pipeline import DescriptorLayout, PipelineCache
from .vk.target import depth_format, float_color_format
from .vk.texture import Sampler


class Renderer:
    """Renders scenes on one Vulkan device: ``with Renderer() as r: image = r.render(scene)``.

    ``device`` is a substring of the Vulkan device name (default: lavapipe,
    else the first device); ``validation`` turns the Khronos validation layer
    on (default: the ``VKPIPE_VALIDATION`` environment variable).
    ``fold_constants`` compiles values that stay put across renders (material,
    lights, eye) into the pipelines (vkpipe/folding.py); False reads them all
    from uniform buffers. ``surface_evaluation`` is where the surfaces that can be evaluated
    on the device get their vertices: "vertex" (in the vertex shader), "compute" (a kernel
    writes the vertex buffer; an animated formula's generated kernel under both) or "host"
    (numpy); see vkpipe/evaluation.py.
    ``cluster_culling`` skips blocks of triangles that all face the culled way (vkpipe/clusters.py);
    False draws every triangle of a culled object. ``direct_readback`` reads the colour image in
    place (True) or copies it to a readback buffer (False); default: in place on a CPU device.

    Memory: on a CPU device the renderer asks glibc to keep freed memory (process-wide,
    docs/performance.md); ``VKPIPE_MALLOC_TRIM=0`` leaves malloc alone. Targets are kept
    for the last size, one per colour and depth format (render()'s 8-bit one; render_layers' float one and
    AOV images, 68 bytes a pixel more; a deferred frame's, its depth with a stencil) until the size changes or ``close()``.

    Threads: one Renderer may be shared; its renders take turns (a lock held
    for the whole render, and by ``close()``, which waits for a render in
    flight), so each returns its own scene's image. Renderers of their own
    render in parallel (each has its device and queue).

    Errors: after an exception from ``render()`` (a shader that cannot be loaded,
    memory that cannot be allocated, ...) the next render is right; if a submission,
    the wait for it or the device itself failed, every later call raises DeviceError.
    The grids of a scene are chosen within ``[image] memory_budget`` before anything is allocated.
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
                                                                save_file=save_pipeline_cache))
        self.library = Pipelines(self.device, self.layout, self.pipeline_cache.handle, lambda n: self._read_spirv(n))
        stack.callback(self.library.close_shaders)
        # Reads the transparency passes' inputs (closed after the sets that use it).
        self.pass_sampler = stack.enter_context(Sampler(self.device))
        self.buffers = FrameBuffers(self.device, self.layout)
        stack.callback(self.buffers.close)
        self.recorder = CommandRecorder(self.device)
        stack.callback(self.recorder.close)
        self.targets = Targets(self.device, self.direct_readback)
        self.cluster_culling = self.cluster_culling and self.device.indirect_count
        self.planner = Planner(fold_constants=fold_constants, surface_evaluation=self.surface_evaluation,
                               cluster_culling=self.cluster_culling)
        self.mesh_cache = MeshCache(self.device, self.library.shader, self.pipeline_cache.handle)
        self.forward = ForwardPass()     # also records every frame without translucent draws
        self.aov_pass = AovPass()        # render_layers' AOVs, after the frame's own pass
        self.deferred = DeferredPass()   # the deferred objects, before the frame's own pass
        self.passes: dict[type, Pass] = {type(p): p for p in (self.forward, self.aov_pass, self.deferred)}
        self._last_frame: LastFrame | None = None
        self.textures = TextureCache(self.device, self.layout, self._wait_idle)
        # Closed before the pipelines' device goes away: the ExitStack unwinds in reverse.
        stack.callback(self._close_cached)
        stack.callback(self.textures.close)
        self.context = RecordContext(self.device, self.layout, self.library.pipeline, self.buffers,
                                     self.textures.white.descriptor_set, self.pass_sampler, self._wait_idle)

    _read_spirv = staticmethod(read_spirv)     # looked up on the instance at each load (tests replace it)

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

    @property
    def recordings(self) -> int:
        """Command buffers recorded so far (a resubmitted frame records none)."""
        return self.recorder.recordings

    def render(self, scene: "Scene | str | os.PathLike[str]", *, stats: dict | None = None) -> np.ndarray:
        """Render ``scene`` (a Scene, or a scene file's path: ``load_scene``); returns uint8
        (H, W, 3), or (H, W, 4) with ``[image] alpha``.

        If ``stats`` is a dict it is filled with the timings and the tessellation chosen per
        object (the CLI's ``--stats``; vkpipe.frame_stats.FrameStats). Renders from several
        threads take turns. After an exception the next render is right again, or, when the
        device can no longer be trusted, every later call raises DeviceError."""
        return self._locked(as_scene(scene), stats, None)

    def render_layers(self, scene: "Scene | str | os.PathLike[str]", aovs: Sequence[str] = (), *,
                      exact: bool = True, stats: dict | None = None) -> dict[str, np.ndarray]:
        """Render ``scene`` as render() does (shading, MSAA, transparency) into a float target:
        ``"color"`` float32 (H, W, 3 or 4), linear, no 8-bit rounding; plus a layer per name of
        ``aovs`` ("depth", "normal", "id", "uv"; ValueError for another), of the nearest surface
        at each pixel centre (vkpipe/aov_pass.py). With ``exact`` the continuous surfaces'
        depth, normal and uv are refined along each pixel's ray (vkpipe/aov_exact.py)."""
        scene, aovs = as_scene(scene), check_aovs(aovs)
        return refined(scene, self._locked(scene, stats, raster_aovs(aovs, exact)), aovs, exact)

    def _locked(self, scene: Scene, stats: dict | None,
                aovs: tuple[str, ...] | None) -> np.ndarray | dict[str, np.ndarray]:
        with self._lock:
            if self._unusable is not None:
                raise DeviceError(self._unusable)
            try:
                return self._render(scene, stats, aovs)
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
        self.recorder.forget()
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
    def _render(self, scene: Scene, stats: dict | None,
                aovs: tuple[str, ...] | None) -> np.ndarray | dict[str, np.ndarray]:
        """The uint8 image (``aovs`` None), or render_layers' layers dict (the raster's)."""
        clock = {"start": time.perf_counter()}
        image = scene.image
        color_format = (float_color_format(self.device) if aovs is not None
                        else vk.VK_FORMAT_R8G8B8A8_SRGB if image.srgb else vk.VK_FORMAT_R8G8B8A8_UNORM)
        timing = {"tessellate_ms": 0.0, "upload_ms": 0.0}
        last = self._last_frame
        if (last is None or last.scene is not scene or not last.reusable
                or last.definitions != definitions_revision()):
            # (The same immutable scene as the previous render reuses its draws,
            # uniform data and meshes, all still in place, whichever target it goes
            # to. Not with image textures, re-checked every render: the file may have
            # changed; nor while a mesh's cluster bounds are due: made on its second frame.)
            self._last_frame = None
            plan = self.planner.plan(scene)
            last = device_draws(plan, self.mesh_cache, self.textures, timing)
            self.buffers.write(plan, [])
            self._last_frame = last
        plan = last.plan
        depth = depth_format(self.device, image.depth, stencil=bool(plan.deferred))   # deferred.py: a stencil
        draws = draws_for(last, color_format, depth, self._pass(image.transparency), self.buffers)
        target = self.targets.target(image.width, image.height, color_format, depth, image.samples)
        frame = Frame.of(last, target, image)
        # Frames without translucent draws are one pass in every mode (after the deferred one's).
        frame_pass = self._pass(image.transparency) if draws.translucent else self.forward
        frame_pass = self.deferred.around(frame_pass) if draws.shading else frame_pass
        frame_pass = self.aov_pass.around(frame_pass) if aovs else frame_pass
        self.recorder.record(self.context, frame, frame_pass)
        clock["submit"] = time.perf_counter()
        self.device.submit_and_wait(self.recorder.command_buffer)
        clock["submitted"] = time.perf_counter()
        offsets = self.recorder.timestamps.offsets_ms() if stats is not None else None
        peel_layers_drawn = frame_pass.layers_drawn(self.context, frame) if stats is not None else None
        clock["read"] = time.perf_counter()
        channels = 4 if image.alpha else 3
        result = (target.read(channels) if aovs is None else
                  layer_arrays(target.read_float(channels), self.aov_pass.read() if aovs else None, aovs))
        clock["end"] = time.perf_counter()
        if stats is not None:
            stats.update(measured(device=self.device_name, image=image, plan=plan, draws=draws.count,
                                  peel_layers_drawn=peel_layers_drawn, timing=timing, clock=clock,
                                  offsets=offsets, texture_uploads=self.textures.uploads).as_dict())
        return result

    def _pass(self, mode: str) -> Pass:
        """The pass object that records transparency ``mode``: one per pass class, made on first use."""
        cls = transparency.pass_type(mode)
        return self.passes[cls] if cls in self.passes else self.passes.setdefault(cls, cls())

    def _wait_idle(self) -> None:
        """Wait for the device before destroying what it may use; a lost device
        (marked by the failure) is torn down all the same."""
        with contextlib.suppress(vk.VkError):
            self.device.wait_idle()

    def _close_cached(self) -> None:
        self._wait_idle()
        self.mesh_cache.close()
        self.textures.close_files()
        for frame_pass in self.passes.values():
            frame_pass.close()
        self.targets.close()
        self.library.close_pipelines()
        self.buffers.close_grown()

