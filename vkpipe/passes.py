"""The pass objects' interface: how a transparency mode records a frame.

A pass is given (context, frame): a RecordContext (vkpipe/recording.py: the
device, pipelines, draw and composite commands) and the Frame, which holds
the FramePlan (``frame.plan``, vkpipe/plan.py) and its device draws. The plan
decided the order of the translucent draws and their PASS constant (the
mode's Translucency, vkpipe/transparency.py); the pass decides their
pipeline state (blending, targets) and records its render passes and
barriers. A renderer makes one object of each pass class it needs, found by
mode name (``transparency.pass_type``): ForwardPass (vkpipe/forward.py:
``sorted``, ``unsorted``, and every frame without translucent objects),
OitPass (vkpipe/oit.py) and PeelPass (vkpipe/peel.py).

A mode defined outside the package is a Pass subclass and its policy,
registered together::

    class AdditivePass(Pass):
        def translucent_state(self, state):
            return dataclasses.replace(state, blend="add", depth_write=False)

        def record(self, context, cmd, frame):
            ...

    transparency.register(Translucency("additive", AdditivePass))
"""
from __future__ import annotations

from typing import Hashable

from .recording import Frame, RecordContext
from .vk.pipeline import PipelineState


class Pass:
    """Records a frame of the transparency modes whose Translucency names it
    (``pass_type``); one object per renderer, kept across frames."""

    def translucent_state(self, state: PipelineState) -> PipelineState:
        """The pipeline state of a translucent draw, from its opaque one."""
        raise NotImplementedError

    def record(self, context: RecordContext, cmd, frame: Frame) -> None:
        """Record the frame's draws (the opaque ones first) into ``cmd``."""
        raise NotImplementedError

    def recording_key(self, frame: Frame) -> Hashable | None:
        """Everything the recorded commands depend on beyond the frame's draws
        (None: always re-record, e.g. pass targets that come and go)."""
        return None

    def layers_drawn(self, context: RecordContext, frame: Frame) -> int | None:
        """stats["peel_layers_drawn"] after the frame ran (None: not a peeling pass)."""
        return None

    def close(self) -> None:
        """Destroy what the pass keeps across frames (the device idle)."""


def record_opaque(context: RecordContext, cmd, frame: Frame) -> None:
    """Opaque objects into the target, keeping the depth for the passes after."""
    frame.target.begin(cmd, frame.clear_color, frame.clear_depth, keep_depth=True)
    context.draw(cmd, frame.opaque)
    frame.target.end_rendering(cmd)
