"""The passes of the order-independent transparency modes (``oit``, ``peel``).

A mix-in of ``Renderer``: each method records one pass of a frame into the
command buffer (the opaque pass, OIT accumulation and resolve, the depth-peel
layers and their composites). The draw list, pipelines and targets come from
the renderer; this module only orders the passes and their barriers.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import vulkan as vk

from .scene import MAX_PEEL_LAYERS
from .vk.pipeline import PipelineState
from .vk.target import (
    COLOR_TARGET, COPY_DEST, COPY_SOURCE, DEPTH_TARGET, SHADER_INPUT, OffscreenTarget, attachment,
    begin_rendering, use,
)
from .vk.transparency import ACCUMULATION_FORMAT, OitTargets, PeelTargets

if TYPE_CHECKING:
    from .renderer import _Frame

COMPOSITE_PROGRAM = ("fullscreen.vert", "composite.frag")
# shaders_glsl/output.glsl's PASS (constant_id 4) and composite.frag's COMPOSITE (constant_id 0).
PASS_COLOUR, PASS_OIT, PASS_PEEL = 0, 1, 2
COMPOSITE_COPY, COMPOSITE_OIT = 0, 1


def _depth_layers():
    return vk.VkImageSubresourceLayers(aspectMask=vk.VK_IMAGE_ASPECT_DEPTH_BIT, mipLevel=0, baseArrayLayer=0,
                                       layerCount=1)


class TransparencyPasses:
    """Pass recording for ``Renderer`` (uses its device, layout, pipelines and draws)."""

    def _pass_targets(self, target: OffscreenTarget, transparency: str):
        """The OIT or peel images for this target's size (and depth format), kept
        across frames (one of each, so a study alternating modes allocates nothing)."""
        if transparency == "oit":
            if self.oit_targets is None or self.oit_targets.key != (target.width, target.height):
                self._close_pass_targets("oit_targets")
                self.oit_targets = OitTargets(self.device, self.layout, self.pass_sampler, target.width,
                                              target.height)
            return self.oit_targets
        key = (target.width, target.height, target.depth_format)
        if self.peel_targets is None or self.peel_targets.key != key:
            self._close_pass_targets("peel_targets")
            self.peel_targets = PeelTargets(self.device, self.layout, self.pass_sampler, target.width,
                                            target.height, target.depth_format, target.depth.aspect,
                                            MAX_PEEL_LAYERS)
        return self.peel_targets

    def _close_pass_targets(self, *names: str) -> None:
        self._wait_idle()
        for name in names or ("oit_targets", "peel_targets"):
            if getattr(self, name) is not None:
                getattr(self, name).close()
                setattr(self, name, None)


    def _composite(self, cmd, color_format: int, blend: str, mode: int, source_set, second_set=None) -> None:
        """One full-screen triangle of composite.frag reading sets 1 and 2, blended with ``blend``."""
        state = PipelineState(vertex_shader=COMPOSITE_PROGRAM[0], fragment_shader=COMPOSITE_PROGRAM[1],
                              color_format=color_format, depth_format=vk.VK_FORMAT_UNDEFINED, cull="none",
                              depth_test=False, depth_write=False, blend=blend, specialization=(mode,),
                              vertex_input=False)
        vk.vkCmdBindPipeline(cmd, vk.VK_PIPELINE_BIND_POINT_GRAPHICS, self._pipeline(state).handle)
        vk.vkCmdBindDescriptorSets(cmd, vk.VK_PIPELINE_BIND_POINT_GRAPHICS, self.layout.pipeline_layout,
                                   1, 2, [source_set, second_set or source_set], 0, None)
        vk.vkCmdDraw(cmd, 3, 1, 0, 0)

    # -- passes of the transparency modes ---------------------------------------
    def _opaque_pass(self, cmd, frame: _Frame) -> None:
        """Opaque objects into the target, keeping the depth for the passes after."""
        frame.target.begin(cmd, frame.clear_color, frame.clear_depth, keep_depth=True)
        self._draw(cmd, frame.opaque)
        frame.target.end_rendering(cmd)

    def _oit_accumulation_pass(self, cmd, frame: _Frame, oit: OitTargets) -> None:
        """Every translucent fragment in front of the opaque depth adds w·α·(C, 1)
        to the accumulation and multiplies the revealage by 1 − α (one pass, two outputs)."""
        target = frame.target
        use(cmd, oit.accumulation, COLOR_TARGET)
        use(cmd, oit.revealage, COLOR_TARGET)
        use(cmd, target.depth, DEPTH_TARGET)
        begin_rendering(cmd, target.width, target.height,
                        [attachment(oit.accumulation, (0.0, 0.0, 0.0, 0.0)),
                         attachment(oit.revealage, (1.0, 1.0, 1.0, 1.0))],
                        attachment(target.depth, store=False))
        self._draw(cmd, frame.translucent)
        vk.vkCmdEndRendering(cmd)

    def _oit_resolve_pass(self, cmd, frame: _Frame, oit: OitTargets) -> None:
        """The weighted average colour, with coverage 1 − revealage, over the opaque image."""
        target = frame.target
        use(cmd, oit.accumulation, SHADER_INPUT)
        use(cmd, oit.revealage, SHADER_INPUT)
        use(cmd, target.color, COLOR_TARGET)
        begin_rendering(cmd, target.width, target.height, [attachment(target.color)])
        self._composite(cmd, target.color_format, "alpha", COMPOSITE_OIT, oit.accumulation_set,
                        oit.revealage_set)
        vk.vkCmdEndRendering(cmd)

    def _peel_start(self, cmd, frame: _Frame, peel: PeelTargets) -> None:
        """Make the opaque depth copyable, and give layer 0 a "previous layer" at
        the near plane (so it peels nothing away)."""
        use(cmd, frame.target.depth, COPY_SOURCE)
        previous = peel.depths[1]
        use(cmd, previous, COPY_DEST)
        vk.vkCmdClearDepthStencilImage(cmd, previous.handle, COPY_DEST.layout,
                                       vk.VkClearDepthStencilValue(depth=frame.near_depth, stencil=0), 1,
                                       [previous.subresource_range()])
        vk.vkCmdResetQueryPool(cmd, peel.occlusion, 0, frame.peel_layers)

    def _peel_layer(self, cmd, frame: _Frame, peel: PeelTargets, layer: int) -> None:
        """Peel layer k and add it under the layers before. Once a layer draws
        nothing, no later one can (each starts behind the last), so with
        conditional rendering layer k's draws run only if layer k − 1 drew a
        fragment (its occlusion count): `peel_layers` costs what the scene's
        depth complexity needs, not the maximum."""
        conditional = self.device.conditional_rendering if layer > 0 else None
        if conditional:
            conditional[0](cmd, vk.VkConditionalRenderingBeginInfoEXT(
                sType=vk.VK_STRUCTURE_TYPE_CONDITIONAL_RENDERING_BEGIN_INFO_EXT,
                buffer=peel.predicates.handle, offset=4 * (layer - 1)))
        self._peel_layer_pass(cmd, frame, peel, layer)
        self._peel_under_pass(cmd, frame, peel, layer)
        if conditional:
            conditional[1](cmd)
        if self.device.conditional_rendering and layer + 1 < frame.peel_layers:
            vk.vkCmdCopyQueryPoolResults(cmd, peel.occlusion, layer, 1, peel.predicates.handle, 4 * layer, 4,
                                         vk.VK_QUERY_RESULT_WAIT_BIT)
            vk.vkCmdPipelineBarrier(
                cmd, vk.VK_PIPELINE_STAGE_TRANSFER_BIT, vk.VK_PIPELINE_STAGE_CONDITIONAL_RENDERING_BIT_EXT, 0,
                0, None, 1, [vk.VkBufferMemoryBarrier(
                    sType=vk.VK_STRUCTURE_TYPE_BUFFER_MEMORY_BARRIER, srcAccessMask=vk.VK_ACCESS_TRANSFER_WRITE_BIT,
                    dstAccessMask=vk.VK_ACCESS_CONDITIONAL_RENDERING_READ_BIT_EXT,
                    srcQueueFamilyIndex=vk.VK_QUEUE_FAMILY_IGNORED, dstQueueFamilyIndex=vk.VK_QUEUE_FAMILY_IGNORED,
                    buffer=peel.predicates.handle, offset=4 * layer, size=4)], 0, None)

    def _peel_layer_pass(self, cmd, frame: _Frame, peel: PeelTargets, layer: int) -> None:
        """Layer k: starting from the opaque depth, the nearest translucent fragment
        behind layer k − 1's depth (sampled) into the layer colour, premultiplied."""
        target = frame.target
        depth, previous = peel.depths[layer % 2], peel.depths[(layer + 1) % 2]
        use(cmd, depth, COPY_DEST)
        vk.vkCmdCopyImage(cmd, target.depth.handle, COPY_SOURCE.layout, depth.handle, COPY_DEST.layout, 1,
                          [vk.VkImageCopy(
                              srcSubresource=_depth_layers(), srcOffset=vk.VkOffset3D(x=0, y=0, z=0),
                              dstSubresource=_depth_layers(), dstOffset=vk.VkOffset3D(x=0, y=0, z=0),
                              extent=vk.VkExtent3D(width=target.width, height=target.height, depth=1))])
        use(cmd, depth, DEPTH_TARGET)
        use(cmd, previous, SHADER_INPUT)
        use(cmd, peel.layer, COLOR_TARGET)
        begin_rendering(cmd, target.width, target.height, [attachment(peel.layer, (0.0, 0.0, 0.0, 0.0))],
                        attachment(depth))
        vk.vkCmdBeginQuery(cmd, peel.occlusion, layer, 0)     # did this layer draw anything?
        self._draw(cmd, frame.translucent, pass_set=peel.depth_sets[(layer + 1) % 2])
        vk.vkCmdEndQuery(cmd, peel.occlusion, layer)
        vk.vkCmdEndRendering(cmd)

    def _peel_under_pass(self, cmd, frame: _Frame, peel: PeelTargets, layer: int) -> None:
        """sum += (1 − sum.α)·layer: the "under" operator, front to back."""
        use(cmd, peel.layer, SHADER_INPUT)
        use(cmd, peel.sum, COLOR_TARGET)
        begin_rendering(cmd, frame.target.width, frame.target.height,
                        [attachment(peel.sum, (0.0, 0.0, 0.0, 0.0) if layer == 0 else None)])
        self._composite(cmd, ACCUMULATION_FORMAT, "under", COMPOSITE_COPY, peel.layer_set)
        vk.vkCmdEndRendering(cmd)

    def _peel_over_pass(self, cmd, frame: _Frame, peel: PeelTargets) -> None:
        """The premultiplied sum of the layers over the opaque image."""
        target = frame.target
        use(cmd, peel.sum, SHADER_INPUT)
        use(cmd, target.color, COLOR_TARGET)
        begin_rendering(cmd, target.width, target.height, [attachment(target.color)])
        self._composite(cmd, target.color_format, "premultiplied", COMPOSITE_COPY, peel.sum_set)
        vk.vkCmdEndRendering(cmd)
