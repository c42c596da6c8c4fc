"""The pass objects' interface: how a transparency mode records a frame.

A pass is given (context, frame): a RecordContext (vkpipe/recording.py: the
device, pipelines, draw and composite commands) and the Frame, which holds
the FramePlan (``frame.plan``, vkpipe/plan.py) and its device draws. The plan
decided the order of the translucent draws and their PASS constant
(plan.TRANSLUCENCY); the pass decides their pipeline state (blending,
targets) and records its render passes and barriers. The passes, one of
each per renderer (renderer.PASS_TYPES): ForwardPass (vkpipe/forward.py:
``sorted``, ``unsorted``, and every frame without translucent objects),
OitPass (vkpipe/oit.py) and PeelPass (vkpipe/peel.py).
"""
from __future__ import annotations

from typing import Hashable

from .recording import Frame, RecordContext
from .vk.pipeline import PipelineState

COMPOSITE_PROGRAM = ("fullscreen.vert", "composite.frag")


class Pass:
    """Records the passes of the transparency modes named in ``modes``."""
    modes: tuple[str, ...] = ()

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
