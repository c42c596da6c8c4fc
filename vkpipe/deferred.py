"""The deferred path (``[image] path``): the eligible opaque objects are shaded once a
pixel, from their exact surfaces, before the forward draws.

Three passes, recorded in front of the frame's own pass (``around(inner)``):

1. visibility: the deferred objects (``frame.gbuffer``: their meshes with
   ``textured/surface.vert`` and no fragment stage, their culling, clusters and vertex
   constants) into the frame's depth/stencil image (vk/target.py makes it with a stencil
   aspect for such a frame), writing each object's stencil reference (its place among
   the deferred objects + 1, at most path_choice.MAX_DEFERRED) where it is nearest; no
   colour;
2. shading: into the frame's colour, cleared, per deferred object two triangles over
   its screen rectangle (``frame.shading``; deferred.vert reads the rectangle from the
   object data, rewritten each frame, so a moving object or camera needs no new
   recording; its shading model's ``deferred_fragment`` with its own folded constants
   and SURFACE_KIND), the stencil test keeping the pixels that hold its reference, the
   depth image both the read-only depth/stencil attachment and sampled (vk/gbuffer.py).
   Each pixel follows its ray from the eye through the rasterized point to the exact
   surface (surfaces.glsl's ``surface_hit``) and is shaded there with the forward
   models' code (shade.glsl), the texture's footprint by ray differentials;
3. the frame's own pass (forward, oit, peel), loading that colour and depth instead
   of clearing them: the objects drawn forward and every translucent one on top.

Why depth and stencil only (measured on lavapipe against colour G-buffers of (u, v,
tag, depth)): lavapipe's cheapest pass has no colour attachment and no fragment stage,
and llvmpipe runs a fragment shader in full for a pixel it then discards, while the
early stencil test rejects the other objects' pixels of a rectangle before the shader.

With MSAA (``samples = 4``) the depth/stencil image is multisampled, the visibility
pass writes each covered sample, and the shading pass shades every sample on its own
ray (instance s of the rectangle reads sample s's depth and writes sample s:
gl_SampleMask, no device feature needed; the stencil test is per sample), then the
frame's pass resolves the samples as forward's do: the silhouettes are antialiased as
forward's, the shading is supersampled. ("auto" keeps MSAA frames forward:
vkpipe/path_choice.py.) Nothing is allocated beyond the frame's own target.
"""
from __future__ import annotations

import dataclasses
from typing import Hashable

import vulkan as vk

from .passes import Pass
from .recording import Frame, RecordContext
from .vk.gbuffer import DEPTH_READ, GBuffer
from .vk.pipeline import PipelineState
from .vk.target import COLOR_TARGET, DEPTH_TARGET, attachment, begin_rendering, forget_uses, use


class DeferredPass(Pass):
    """Records the visibility and shading passes, then ``inner`` (the frame's own pass)
    over them. One per renderer; the depth's sampling set is kept for the last target."""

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
        if self.gbuffer is None or self.gbuffer.depth is not target.depth:
            context.wait_idle()
            self.close()
            self.gbuffer = GBuffer(context.layout, context.pass_sampler, target)
        return self.gbuffer

    def record(self, context: RecordContext, cmd, frame: Frame) -> None:
        gbuffer = self._gbuffer(context, frame)
        target = frame.target
        forget_uses(*(image for image in (target.color, target.depth, target.resolve) if image))
        # Visibility: depth and each object's stencil reference, no colour.
        use(cmd, target.depth, DEPTH_TARGET)
        begin_rendering(cmd, target.width, target.height, [], attachment(target.depth, frame.clear_depth),
                        stencil=True)
        context.draw(cmd, frame.gbuffer)
        vk.vkCmdEndRendering(cmd)
        # Shading: each object where the stencil holds its reference, the depth sampled.
        use(cmd, target.depth, DEPTH_READ)
        use(cmd, target.color, COLOR_TARGET)
        read_only = attachment(target.depth)
        read_only.storeOp = vk.VK_ATTACHMENT_STORE_OP_NONE      # unchanged: the frame's pass loads it
        begin_rendering(cmd, target.width, target.height, [attachment(target.color, frame.clear_color)],
                        read_only, stencil=True)
        context.shade(cmd, frame.shading, gbuffer.sampling_set)
        vk.vkCmdEndRendering(cmd)
        # (With MSAA the frame's own pass resolves the samples, so it always runs.)
        if frame.opaque or frame.translucent or target.resolve is not None:
            self.inner.record(context, cmd, dataclasses.replace(frame, clear_color=None, clear_depth=None))

    def recording_key(self, frame: Frame) -> Hashable | None:
        # The depth's sampling set changes only with the target, frame.target, in the key.
        inner_key = self.inner.recording_key(frame)
        return None if inner_key is None else (self.inner, inner_key)

    def layers_drawn(self, context: RecordContext, frame: Frame) -> int | None:
        return self.inner.layers_drawn(context, frame)

    def close(self) -> None:
        if self.gbuffer is not None:
            self.gbuffer.close()
            self.gbuffer = None
