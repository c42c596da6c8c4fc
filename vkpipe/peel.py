"""Depth peeling (``peel``): layer k is the nearest translucent fragment behind
layer k − 1, drawn into a layer image and added under the layers before;
the premultiplied sum goes over the opaque image. One draw per object per
layer, writing depth into the layer's depth image. (A depth-only draw
followed by shading only the winner, depth EQUAL, measured slower on
lavapipe: fragments, not shading, dominate its cost.)"""
from __future__ import annotations

import dataclasses

import vulkan as vk

from .gpu_layout import COMPOSITE_COPY
from .passes import Pass, record_opaque
from .recording import Frame, RecordContext, SizedSets
from .shaders import COMPOSITE_PROGRAM
from .scene import MAX_PEEL_LAYERS
from .vk.pipeline import PipelineState
from .vk.target import (COLOR_TARGET, COPY_DEST, COPY_SOURCE, DEPTH_TARGET, SHADER_INPUT, attachment,
                        begin_rendering, forget_uses, use)
from .vk.transparency import PeelTargets, accumulation_formats


def _depth_layers():
    return vk.VkImageSubresourceLayers(aspectMask=vk.VK_IMAGE_ASPECT_DEPTH_BIT, mipLevel=0, baseArrayLayer=0,
                                       layerCount=1)


class PeelPass(Pass):
    def __init__(self) -> None:
        self.targets = SizedSets()     # a PeelTargets per colour format, for the last size and depth format

    def translucent_state(self, state: PipelineState) -> PipelineState:
        # No blending; the depth test keeps the nearest fragment behind the previous layer.
        return dataclasses.replace(state, color_format=accumulation_formats(state.color_format)[0])

    def _targets(self, context: RecordContext, frame: Frame) -> PeelTargets:
        target = frame.target
        return self.targets.get((target.width, target.height, target.depth_format), target.color_format,
                                lambda: PeelTargets(context.device, context.layout, context.pass_sampler,
                                                    target.width, target.height, target.depth_format,
                                                    target.depth.aspect, MAX_PEEL_LAYERS, target.color_format),
                                context.wait_idle)

    def record(self, context: RecordContext, cmd, frame: Frame) -> None:
        peel = self._targets(context, frame)
        forget_uses(*peel.images)
        record_opaque(context, cmd, frame)
        self._start(cmd, frame, peel)
        for layer in range(frame.peel_layers):
            self._layer(context, cmd, frame, peel, layer)
        # The premultiplied sum of the layers over the opaque image.
        target = frame.target
        use(cmd, peel.sum, SHADER_INPUT)
        use(cmd, target.color, COLOR_TARGET)
        begin_rendering(cmd, target.width, target.height, [attachment(target.color)])
        context.composite(cmd, COMPOSITE_PROGRAM, target.color_format, "premultiplied", COMPOSITE_COPY,
                          peel.sum_set)
        vk.vkCmdEndRendering(cmd)

    def layers_drawn(self, context: RecordContext, frame: Frame) -> int | None:
        return self.targets.sets[frame.target.color_format].layers_drawn(frame.peel_layers)

    @staticmethod
    def _start(cmd, frame: Frame, peel: PeelTargets) -> None:
        """Make the opaque depth copyable, and give layer 0 a "previous layer" at
        the near plane (so it peels nothing away)."""
        use(cmd, frame.target.depth, COPY_SOURCE)
        previous = peel.depths[1]
        use(cmd, previous, COPY_DEST)
        vk.vkCmdClearDepthStencilImage(cmd, previous.handle, COPY_DEST.layout,
                                       vk.VkClearDepthStencilValue(depth=frame.near_depth, stencil=0), 1,
                                       [previous.subresource_range()])
        vk.vkCmdResetQueryPool(cmd, peel.occlusion, 0, frame.peel_layers)

    def _layer(self, context: RecordContext, cmd, frame: Frame, peel: PeelTargets, layer: int) -> None:
        """Peel layer k and add it under the layers before. Once a layer draws
        nothing, no later one can (each starts behind the last), so with
        conditional rendering layer k's draws run only if layer k − 1 drew a
        fragment (its occlusion count): `peel_layers` costs what the scene's
        depth complexity needs, not the maximum."""
        device = context.device
        conditional = device.conditional_rendering if layer > 0 else None
        if conditional:
            conditional[0](cmd, vk.VkConditionalRenderingBeginInfoEXT(
                sType=vk.VK_STRUCTURE_TYPE_CONDITIONAL_RENDERING_BEGIN_INFO_EXT,
                buffer=peel.predicates.handle, offset=4 * (layer - 1)))
        self._layer_pass(context, cmd, frame, peel, layer)
        self._under_pass(context, cmd, frame, peel, layer)
        if conditional:
            conditional[1](cmd)
        if device.conditional_rendering and layer + 1 < frame.peel_layers:
            vk.vkCmdCopyQueryPoolResults(cmd, peel.occlusion, layer, 1, peel.predicates.handle, 4 * layer, 4,
                                         vk.VK_QUERY_RESULT_WAIT_BIT)
            vk.vkCmdPipelineBarrier(
                cmd, vk.VK_PIPELINE_STAGE_TRANSFER_BIT, vk.VK_PIPELINE_STAGE_CONDITIONAL_RENDERING_BIT_EXT, 0,
                0, None, 1, [vk.VkBufferMemoryBarrier(
                    sType=vk.VK_STRUCTURE_TYPE_BUFFER_MEMORY_BARRIER, srcAccessMask=vk.VK_ACCESS_TRANSFER_WRITE_BIT,
                    dstAccessMask=vk.VK_ACCESS_CONDITIONAL_RENDERING_READ_BIT_EXT,
                    srcQueueFamilyIndex=vk.VK_QUEUE_FAMILY_IGNORED, dstQueueFamilyIndex=vk.VK_QUEUE_FAMILY_IGNORED,
                    buffer=peel.predicates.handle, offset=4 * layer, size=4)], 0, None)

    @staticmethod
    def _layer_pass(context: RecordContext, cmd, frame: Frame, peel: PeelTargets, layer: int) -> None:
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
        context.draw(cmd, frame.translucent, pass_set=peel.depth_sets[(layer + 1) % 2])
        vk.vkCmdEndQuery(cmd, peel.occlusion, layer)
        vk.vkCmdEndRendering(cmd)

    @staticmethod
    def _under_pass(context: RecordContext, cmd, frame: Frame, peel: PeelTargets, layer: int) -> None:
        """sum += (1 − sum.α)·layer: the "under" operator, front to back."""
        use(cmd, peel.layer, SHADER_INPUT)
        use(cmd, peel.sum, COLOR_TARGET)
        begin_rendering(cmd, frame.target.width, frame.target.height,
                        [attachment(peel.sum, (0.0, 0.0, 0.0, 0.0) if layer == 0 else None)])
        context.composite(cmd, COMPOSITE_PROGRAM, peel.accumulation_format, "under", COMPOSITE_COPY,
                          peel.layer_set)
        vk.vkCmdEndRendering(cmd)

    def close(self) -> None:
        self.targets.close()
