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
    m: int                        # the grid (0 for a triangle mesh: it has none)
    n: int
    triangles: int                # 2·m·n or a mesh's own count; 0 outside the frustum
    reason: str                   # why this grid: "fixed", "auto", "budget", "mesh", "outside frustum", ...
    estimated_error_px: Optional[float]   # None where the rule gives no finite bound


class ObjectStats(_ObjectStatsRequired, total=False):
    """One object's entry of ``stats["objects"]`` (a plain dict at run time)."""
    evaluated_on: str             # "vertex", "compute" or "host" (drawn objects only)
    path: str                     # "deferred" where shaded by the deferred pass (vkpipe/deferred.py)
    pixels_per_triangle: float    # a deferred object's estimate by the path rule (vkpipe/path_choice.py)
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


def measured(*, device: str, image, plan, draws: int, peel_layers_drawn: Optional[int], timing: dict,
             clock: dict, offsets: Optional[list], texture_uploads: int) -> FrameStats:
    """A render's FrameStats: ``timing`` the mesh cache's (tessellate_ms,
    upload_ms), ``clock`` the host's perf_counter seconds at "start", "submit",
    "submitted", "read" and "end", ``offsets`` the device's timestamps (ms after
    the frame's first: passes start, passes end, frame end at 1, 2, 3)."""
    def ms(first: str, last: str) -> float:
        return round((clock[last] - clock[first]) * 1e3, 3)

    return FrameStats(
        device=device, width=image.width, height=image.height, samples=image.samples,
        triangles=sum(o["triangles"] for o in plan.objects), draws=draws, transparency=image.transparency,
        peel_layers_drawn=peel_layers_drawn, tessellate_ms=round(timing["tessellate_ms"], 3),
        upload_ms=round(timing["upload_ms"], 3), prepare_ms=ms("start", "submit"),
        wait_ms=ms("submit", "submitted"), gpu_ms=None if offsets is None else round(offsets[3], 3),
        # Device time by stage (lavapipe: the queue thread's clock between the commands).
        gpu_stages_ms=None if offsets is None else {
            "evaluate": round(offsets[1], 3), "passes": round(offsets[2] - offsets[1], 3),
            "readback": round(offsets[3] - offsets[2], 3)},
        readback_ms=ms("read", "end"), total_ms=ms("start", "end"), texture_uploads=texture_uploads,
        objects=plan.objects)
