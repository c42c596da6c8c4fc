"""Weighted blended order-independent transparency (``oit``): one pass draws
every translucent fragment in front of the opaque depth into an accumulation
and a revealage target, a full-screen pass resolves them over the opaque image."""
from __future__ import annotations

import dataclasses

import vulkan as vk

from .gpu_layout import COMPOSITE_OIT
from .passes import Pass, record_opaque
from .recording import Frame, RecordContext, SizedSets
from .shaders import COMPOSITE_PROGRAM
from .vk.pipeline import PipelineState
from .vk.target import COLOR_TARGET, DEPTH_TARGET, SHADER_INPUT, attachment, begin_rendering, forget_uses, use
from .vk.transparency import OitTargets, accumulation_formats


class OitPass(Pass):
    def __init__(self) -> None:
        self.targets = SizedSets()     # an OitTargets per colour format, for the last size

    def translucent_state(self, state: PipelineState) -> PipelineState:
        # Depth-tested against the opaque depth, never written: every translucent
        # fragment in front of the opaque surface counts.
        accumulation, revealage = accumulation_formats(state.color_format)
        return dataclasses.replace(state, color_format=accumulation, blend="add", depth_write=False,
                                   extra_attachments=((revealage, "revealage"),))

    def _targets(self, context: RecordContext, frame: Frame) -> OitTargets:
        target = frame.target
        return self.targets.get((target.width, target.height), target.color_format,
                                lambda: OitTargets(context.device, context.layout, context.pass_sampler,
                                                   target.width, target.height, target.color_format),
                                context.wait_idle)

    def record(self, context: RecordContext, cmd, frame: Frame) -> None:
        oit = self._targets(context, frame)
        forget_uses(*oit.images)
        record_opaque(context, cmd, frame)
        target = frame.target
        # Accumulation: each fragment adds w·α·(C, 1) and multiplies the revealage by 1 − α.
        use(cmd, oit.accumulation, COLOR_TARGET)
        use(cmd, oit.revealage, COLOR_TARGET)
        use(cmd, target.depth, DEPTH_TARGET)
        begin_rendering(cmd, target.width, target.height,
                        [attachment(oit.accumulation, (0.0, 0.0, 0.0, 0.0)),
                         attachment(oit.revealage, (1.0, 1.0, 1.0, 1.0))],
                        attachment(target.depth, store=False))
        context.draw(cmd, frame.translucent)
        vk.vkCmdEndRendering(cmd)
        # Resolve: the weighted average colour, with coverage 1 − revealage, over the opaque image.
        use(cmd, oit.accumulation, SHADER_INPUT)
        use(cmd, oit.revealage, SHADER_INPUT)
        use(cmd, target.color, COLOR_TARGET)
        begin_rendering(cmd, target.width, target.height, [attachment(target.color)])
        context.composite(cmd, COMPOSITE_PROGRAM, target.color_format, "alpha", COMPOSITE_OIT,
                          oit.accumulation_set, oit.revealage_set)
        vk.vkCmdEndRendering(cmd)

    def close(self) -> None:
        self.targets.close()
