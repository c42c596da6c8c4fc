"""The AOV pass: what the nearest surface is at each pixel centre (view
distance, world normal, object index, texture (u, v)), for
``Renderer.render_layers``.

It is recorded after the frame's own pass (whatever the transparency mode)
in the same command buffer, so the meshes the colour passes drew (vertex
buffers a kernel wrote, surfaces evaluated in the vertex shader, clusters
kept) are the ones it draws: each colour draw again, with
``textured/surface.vert`` (its uv output) and ``aov.frag``, the object's own
culling and vertex constants, depth-tested and written, one sample per pixel
whatever ``[image] samples``, into two RGBA32F attachments
(vkpipe/vk/aov_targets.py). Translucent objects count as any other: the
nearest surface, any opacity.

The AOVs take the geometry from ``surface.vert`` whatever the shading model's
own vertex stage: the built-in ones (surface.vert, gouraud.vert) place vertices
alike, from the buffer or the device-evaluated surface (VERTEX_SOURCE). A model
whose vertex stage moved vertices otherwise (a displacement) would need an AOV
vertex stage of its own, or its AOVs would be those of the undisplaced surface.

The AOV images are kept for the last size until the next size or the renderer's
close (68 bytes a pixel, vkpipe/vk/aov_targets.py), beside the float target.
"""
from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Hashable

import numpy as np
import vulkan as vk

from .aovs import AOV_NAMES, AOVS, EXACT_AOVS, check_aovs  # noqa: F401 (check_aovs re-exported)
from .gpu_layout import SURFACE_CONSTANTS
from .passes import Pass
from .pipelines import AOV_PROGRAM
from .recording import Draw, Frame, RecordContext
from .vk.aov_targets import AOV_DEPTH_FORMAT, AOV_FORMAT, AovTargets
from .vk.pipeline import PipelineState
from .vk.target import COLOR_TARGET, DEPTH_TARGET, attachment, begin_rendering, forget_uses, use

if TYPE_CHECKING:
    from .scene_types import Scene

AOV_CONSTANTS = ("VERTEX_SOURCE",)
"""The specialization constants AOV_PROGRAM reads (textured/surface.vert's vertex source;
aov.frag reads none): the rest of a colour state's are left at 0."""
# The attachments' clear values are the empty pixel's AOVs (vkpipe/aovs.py): attachment 0
# holds (depth, id, u, v), attachment 1 (normal, coverage 0).
CLEAR_VALUES = ((float(AOVS["depth"].empty), float(AOVS["id"].empty), float(AOVS["uv"].empty),
                 float(AOVS["uv"].empty)), (float(AOVS["normal"].empty),) * 3 + (0.0,))


def layer_arrays(color: np.ndarray, raw: np.ndarray | None, aovs: tuple[str, ...]) -> dict[str, np.ndarray]:
    """The layers dict from the float colour and the AOV attachments (``AovTargets.read()``,
    a view of the readback buffer: each layer is copied out of it)."""
    layers = {"color": color}
    if not aovs:
        return layers
    first, second = raw[0], raw[1]
    if "depth" in aovs:
        layers["depth"] = first[..., 0].copy()
    if "normal" in aovs:
        layers["normal"] = second[..., :3].copy()
    if "id" in aovs:
        layers["id"] = first[..., 1].astype(AOVS["id"].dtype)     # small integers, exact in float32
    if "uv" in aovs:
        layers["uv"] = first[..., 2:4].copy()
    return layers


def raster_aovs(aovs: tuple[str, ...], exact: bool) -> tuple[str, ...]:
    """The AOVs the raster makes for ``aovs``: all of them when the exact refinement
    runs (it selects each pixel's object by the id and seeds its root by the depth)."""
    return AOV_NAMES if exact and EXACT_AOVS.intersection(aovs) else aovs


def refined(scene: Scene, layers: dict[str, np.ndarray], aovs: tuple[str, ...],
            exact: bool) -> dict[str, np.ndarray]:
    """``layers`` (the raster's ``raster_aovs``) with depth, normal and uv refined in place to
    the continuous surfaces by vkpipe/aov_exact.py's ``refine_layers`` (the raster's where that
    module is absent), cut down to the colour and ``aovs``."""
    if exact and EXACT_AOVS.intersection(aovs):
        try:
            from .aov_exact import refine_layers
        except ModuleNotFoundError as missing:
            if missing.name != f"{__package__}.aov_exact":
                raise
        else:
            refine_layers(scene, layers)
    return {name: layers[name] for name in ("color", *aovs)}


class AovPass(Pass):
    """Records the frame's own pass (``around(inner)``), then the AOV pass. One
    per renderer; its images are kept for the last size."""

    def __init__(self) -> None:
        self.inner: Pass | None = None
        self.targets: AovTargets | None = None
        self._states: dict[PipelineState, PipelineState] = {}

    def around(self, inner: Pass) -> "AovPass":
        """This pass, recording ``inner`` (the frame's transparency pass) first."""
        self.inner = inner
        return self

    def translucent_state(self, state: PipelineState) -> PipelineState:
        return self.inner.translucent_state(state)

    def _state(self, state: PipelineState) -> PipelineState:
        """The AOV state of a colour draw's ``state``: its culling, winding and depth test, and
        of its constants only those the AOV program reads (``AOV_CONSTANTS``), so every
        colour pipeline of one geometry (materials, lights, passes) shares one AOV pipeline."""
        aov = self._states.get(state)
        if aov is None:
            constants = state.specialization and SURFACE_CONSTANTS.words(
                {name: SURFACE_CONSTANTS.value(state.specialization, name) for name in AOV_CONSTANTS})
            aov = self._states[state] = dataclasses.replace(
                state, vertex_shader=AOV_PROGRAM[0], fragment_shader=AOV_PROGRAM[1], color_format=AOV_FORMAT,
                depth_format=AOV_DEPTH_FORMAT, depth_test=True, depth_write=True, blend="none", samples=1,
                stencil="", specialization=constants, extra_attachments=((AOV_FORMAT, "none"),))
        return aov

    def draws(self, frame: Frame) -> list[Draw]:
        """Every colour draw of the frame (both halves of a two-sided one) and every deferred
        object's visibility draw (vkpipe/deferred.py), in the AOV state."""
        return [Draw(d.mesh, self._state(d.state), d.texture_set, d.slot, d.draw_commands, d.indirect_slot,
                     d.count_slot) for d in frame.gbuffer + frame.opaque + frame.translucent]

    def _targets(self, context: RecordContext, frame: Frame) -> AovTargets:
        target = frame.target
        if self.targets is None or self.targets.key != (target.width, target.height):
            context.wait_idle()
            self.close()
            self.targets = AovTargets(context.device, target.width, target.height)
        return self.targets

    def record(self, context: RecordContext, cmd, frame: Frame) -> None:
        self.inner.record(context, cmd, frame)
        aov = self._targets(context, frame)
        forget_uses(*aov.all_images)
        for image in aov.images:
            use(cmd, image, COLOR_TARGET)
        use(cmd, aov.depth, DEPTH_TARGET)
        begin_rendering(cmd, frame.target.width, frame.target.height,
                        [attachment(image, clear) for image, clear in zip(aov.images, CLEAR_VALUES)],
                        attachment(aov.depth, frame.clear_depth, store=False))
        context.draw(cmd, self.draws(frame))
        vk.vkCmdEndRendering(cmd)
        aov.copy_to_readback(cmd)

    def recording_key(self, frame: Frame) -> Hashable | None:
        # The AOV images change only with the size, and so does frame.target, in the key
        # already (the key is taken before record() makes the images of a new size).
        inner_key = self.inner.recording_key(frame)
        return None if inner_key is None else (self.inner, inner_key)

    def layers_drawn(self, context: RecordContext, frame: Frame) -> int | None:
        return self.inner.layers_drawn(context, frame)

    def read(self) -> np.ndarray:
        """Both attachments of the frame that ran (``AovTargets.read``)."""
        return self.targets.read()

    def close(self) -> None:
        if self.targets is not None:
            self.targets.close()
            self.targets = None
