"""The deferred path (``[image] path``): the eligible opaque objects are shaded once a
pixel, from their exact surfaces, before the forward draws.

Three passes, recorded in front of the frame's own pass (``around(inner)``):

1. visibility: the deferred objects (``frame.gbuffer``: their meshes with
   ``textured/surface.vert`` and ``gbuffer.frag``, their culling, clusters and vertex
   constants) into the frame's depth and the G-buffer (vkpipe/vk/gbuffer.py: u, v, the
   signed object tag, the window depth);
2. shading: into the frame's colour, cleared, per deferred object two triangles over
   its screen rectangle (``frame.shading``; deferred.vert reads the rectangle from the
   object data, rewritten each frame, so a moving object or camera needs no new
   recording; its shading model's
   ``deferred_fragment`` with its own folded constants and SURFACE_KIND). It keeps
   the pixels whose tag is the object's, follows the pixel's ray from the eye through
   the rasterized point to the exact surface (surfaces.glsl's ``surface_on_ray``,
   started at the G-buffer's (u, v)) and shades there with the forward models' code
   (shade.glsl), the texture's mip level from the neighbouring pixels' (u, v);
3. the frame's own pass (forward, oit, peel), loading that colour and depth instead
   of clearing them: the objects drawn forward and every translucent one on top.

With MSAA (``samples = 4``) the G-buffer and the frame's depth are multisampled, the
visibility pass writes each covered sample, and the shading pass shades every sample on
its own ray (instance s of the rectangle writes sample s: gl_SampleMask, no device
feature needed), then the frame's pass resolves the samples as forward's do: the
silhouettes are antialiased as forward's, the shading is supersampled. ("auto" keeps
MSAA frames forward: vkpipe/path_choice.py.) The G-buffer is kept for the last size and
samples (4 bytes a sample) until the next size or close.
"""
from __future__ import annotations

import dataclasses
from typing import Hashable

import vulkan as vk

from .passes import Pass
from .recording import Frame, RecordContext
from .vk.gbuffer import GBUFFER_CLEAR, GBuffer
from .vk.pipeline import PipelineState
from .vk.target import COLOR_TARGET, DEPTH_TARGET, SHADER_INPUT, attachment, begin_rendering, forget_uses, use


class DeferredPass(Pass):
    """Records the visibility and shading passes, then ``inner`` (the frame's own pass)
    over them. One per renderer; its G-buffer is kept for the last size."""

    def __init__(self) -> None:
        self.inner: Pass | None = None
        self.gbuffer: GBuffer | None = None

    def around(self, inner: Pass) -> "DeferredPass":
        """This pass, recording ``inner`` after the deferred objects."""
        self.inner = inner
        return self

    def translucent_state(self, state: PipelineState) -> PipelineState:
        return self.inner.translucent_state(state)

    def _gbuffer(self, context: RecordContext, frame: Frame) -> GBuffer:
        target = frame.target
        if self.gbuffer is None or self.gbuffer.key != (target.width, target.height, target.samples):
            context.wait_idle()
            self.close()
            self.gbuffer = GBuffer(context.device, context.layout, context.pass_sampler, target.width,
                                   target.height, target.samples)
        return self.gbuffer

    def record(self, context: RecordContext, cmd, frame: Frame) -> None:
        gbuffer = self._gbuffer(context, frame)
        target = frame.target
        forget_uses(*(image for image in (gbuffer.image, target.color, target.depth, target.resolve) if image))
        use(cmd, gbuffer.image, COLOR_TARGET)
        use(cmd, target.depth, DEPTH_TARGET)
        begin_rendering(cmd, target.width, target.height, [attachment(gbuffer.image, GBUFFER_CLEAR)],
                        attachment(target.depth, frame.clear_depth))
        context.draw(cmd, frame.gbuffer)
        vk.vkCmdEndRendering(cmd)
        use(cmd, gbuffer.image, SHADER_INPUT)
        use(cmd, target.color, COLOR_TARGET)
        begin_rendering(cmd, target.width, target.height, [attachment(target.color, frame.clear_color)])
        context.shade(cmd, frame.shading, gbuffer.sampling_set)
        vk.vkCmdEndRendering(cmd)
        # (With MSAA the frame's own pass resolves the samples, so it always runs.)
        if frame.opaque or frame.translucent or target.resolve is not None:
            self.inner.record(context, cmd, dataclasses.replace(frame, clear_color=None, clear_depth=None))

    def recording_key(self, frame: Frame) -> Hashable | None:
        # The G-buffer changes only with the size, and so does frame.target, in the key.
        inner_key = self.inner.recording_key(frame)
        return None if inner_key is None else (self.inner, inner_key)

    def layers_drawn(self, context: RecordContext, frame: Frame) -> int | None:
        return self.inner.layers_drawn(context, frame)

    def close(self) -> None:
        if self.gbuffer is not None:
            self.gbuffer.close()
            self.gbuffer = None
