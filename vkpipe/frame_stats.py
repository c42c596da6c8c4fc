"""What a frame did, typed: the figures ``Renderer.render(stats=...)`` reports.

``FrameStats.as_dict()`` is the ``stats`` dict of the CLI's ``--stats``, the
benchmarks and the studies: its keys and values are part of the interface.
"""
from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Optional, TypedDict


class _ObjectStatsRequired(TypedDict):
    index: int
    surface: str
    m: int
    n: int
    triangles: int                # 2·m·n, 0 outside the frustum
    reason: str                   # why this grid: "fixed", "auto", "budget", "outside frustum", ...
    estimated_error_px: Optional[float]   # None where the rule gives no finite bound


class ObjectStats(_ObjectStatsRequired, total=False):
    """One object's entry of ``stats["objects"]`` (a plain dict at run time)."""
    evaluated_on: str             # "vertex", "compute" or "host" (drawn objects only)
    triangles_drawn: int          # what cluster culling kept (only where it dropped some)


@dataclass(eq=False)
class FrameStats:
    """One render's figures; times in milliseconds, rounded to microseconds."""
    device: str
    width: int
    height: int
    samples: int
    triangles: int
    draws: int
    transparency: str
    peel_layers_drawn: Optional[int]      # the layers depth peeling drew (peel with translucent objects)
    tessellate_ms: float
    upload_ms: float
    prepare_ms: float
    wait_ms: float
    gpu_ms: Optional[float]
    gpu_stages_ms: Optional[dict]          # {"evaluate", "passes", "readback"}: device time by stage
    readback_ms: float
    total_ms: float
    texture_uploads: int                  # image files uploaded by this renderer so far
    objects: list[ObjectStats]

    def as_dict(self) -> dict:
        """The ``stats`` dict, keys in this order (the per-object dicts are shared, not copied)."""
        return {field.name: getattr(self, field.name) for field in fields(self)}
