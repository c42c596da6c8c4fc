"""The one-pass frame: opaque draws, then the blended translucent ones
(``sorted``: back to front, as the plan ordered them; ``unsorted``: in file
order, the failure sorting exists to avoid). Every frame without translucent
objects is recorded by it, whatever its mode."""
from __future__ import annotations

import dataclasses
from typing import Hashable

from .passes import Pass
from .recording import Frame, RecordContext
from .vk.pipeline import PipelineState


class ForwardPass(Pass):
    def translucent_state(self, state: PipelineState) -> PipelineState:
        return dataclasses.replace(state, blend="alpha", depth_write=False)

    def record(self, context: RecordContext, cmd, frame: Frame) -> None:
        frame.target.begin(cmd, frame.clear_color, frame.clear_depth)
        context.draw(cmd, frame.opaque + frame.translucent)
        frame.target.end_rendering(cmd)

    def recording_key(self, frame: Frame) -> Hashable | None:
        return ()        # nothing beyond the draws: a steady-state frame is resubmitted as recorded
