"""The accuracy sweep's measurements: every point of a SweepConfig rendered and
compared with the exact reference (docs/accuracy.md; the whole method is in
``vkpipe.tools.accuracy``'s doc).
"""
from __future__ import annotations

import dataclasses
import math
import numbers
import statistics
import sys
from dataclasses import dataclass

import numpy as np

from ..compare import compare_images, image_errors, to_uint8
from ..reference import trace_scene
from ..reference.render import scene_to_rays
from ..scene import SINGLE_SAMPLE_TRANSPARENCY, Scene, with_overrides
from ..shading import MODELS
from .silhouette import silhouette_deviation

# The reference's shading the swept models approximate: each model whose truth it is.
REFERENCE_SHADING = "phong"


def swept_shadings() -> tuple[str, ...]:
    """The shading models the sweep compares (vkpipe.shading.MODELS): every model
    whose exact truth is REFERENCE_SHADING, the approximations first in listing
    order (gouraud, flat), the reference's own model (phong) last."""
    models = [m for m in MODELS.values() if m.reference == REFERENCE_SHADING]
    return tuple(m.name for m in sorted(models, key=lambda m: m.name == m.reference))


TOLERANCES = (4.0, 2.0, 1.0, 0.5, 0.25)
SHADINGS = swept_shadings()
SAMPLES = (1, 4)
FIXED_M = (4, 6, 8, 12, 16, 24, 32, 48, 64, 96, 128, 192, 256)
GRID_N = (1, 2, 3, 4, 6, 8, 12, 16, 24, 32, 48, 64, 96, 128)
QUICK_M = (4, 16, 64)
QUICK_TOLERANCES = (2.0, 0.5)
FRONT_FACTOR = 1.25          # auto may use this many times the cheapest fixed grid's triangles
SILHOUETTE_SLACK_PX = 0.002  # the silhouette measurement's own resolution

# The shading paths ([image] path) a swept model is rendered by: every model by the forward
# pipeline; a model with a deferred fragment (phong, npr) by the deferred one as well,
# at 1 sample (the deferred path shades once per pixel; MSAA goes forward under "auto").
PATHS = ("forward", "deferred")
FORWARD = "forward"

FIELDS = ("scene", "kind", "shading", "path", "samples", "m", "n", "tolerance", "triangles", "gpu_ms",
          "frame_ms", "frames", "mean_abs", "mean_abs_covered", "max_abs", "p99_abs", "iou",
          "flip_mean", "silhouette_px", "mismatched_px", "estimated_error_px", "deferred_objects")


def has_deferred(shading: str) -> bool:
    """Whether the shading model has a deferred shading pass (vkpipe.shading)."""
    model = MODELS.get(shading)
    return getattr(model, "deferred_fragment", None) is not None




@dataclass(frozen=True)
class SweepConfig:
    """What one sweep measures (see the module doc)."""

    fixed: tuple[tuple[int, int], ...]
    tolerances: tuple[float, ...] = TOLERANCES
    shadings: tuple[str, ...] = SHADINGS
    samples: tuple[int, ...] = SAMPLES
    grid: tuple[tuple[int, int], ...] = ()
    paths: tuple[str, ...] = (FORWARD,)
    frames: int = 10
    supersample: int = 5           # reference rays per pixel: k × k, k odd
    flip: bool = True

    @classmethod
    def full(cls, frames: int = 10) -> "SweepConfig":
        fixed = tuple((m, max(1, m // 2)) for m in FIXED_M)
        grid = tuple((m, n) for m in FIXED_M for n in GRID_N if n <= m and (m, n) not in fixed)
        return cls(fixed=fixed, grid=grid, paths=PATHS, frames=frames)

    @classmethod
    def quick(cls, frames: int = 10) -> "SweepConfig":
        return cls(fixed=tuple((m, max(1, m // 2)) for m in QUICK_M), tolerances=QUICK_TOLERANCES,
                   paths=PATHS, frames=frames, supersample=3)

    def points(self) -> list[tuple[str, str, str, int, tuple[int, int] | None, float | None]]:
        """(kind, shading, path, samples, [M, N] or None, tolerance or None) in sweep order:
        every shading by the forward path; then, for the models with a deferred pass, the
        same points at 1 sample by the deferred path."""
        out = []
        for shading in self.shadings:
            paths = [p for p in self.paths if p == FORWARD or has_deferred(shading)]
            for path in paths:
                for samples in self.samples if path == FORWARD else [s for s in self.samples if s == 1]:
                    out += [("fixed", shading, path, samples, mn, None) for mn in self.fixed]
                    out += [("auto", shading, path, samples, None, tol) for tol in self.tolerances]
                    if samples == 1:
                        out += [("grid", shading, path, 1, mn, None) for mn in self.grid]
        return out



def variant(scene: Scene, *, shading: str | None = None, samples: int | None = None,
            tessellation: tuple[int, int] | str | list | None = None, tolerance: float | None = None,
            alpha: bool | None = None, path: str | None = None) -> Scene:
    """The scene with every object's shading and tessellation replaced (a fixed [M, N]
    is raised to each surface's minimum; a list gives one per object) and the
    image's samples, tolerance, alpha and path (``[image] path``).

    Every value goes through ``vkpipe.scene.with_overrides``, which validates it as
    the scene key it replaces: a bad one (a grid over the memory budget, a shading
    model that is not registered, MSAA with a single-sample transparency mode) is
    the loader's SceneError."""
    # (A mesh brings its own triangles: None leaves it as it is.)
    if isinstance(tessellation, list):
        if len(tessellation) == len(scene.objects):     # else with_overrides refuses the count
            tessellation = [_raised(grid, obj.shape.min_grid) if obj.shape.gridded else None
                            for grid, obj in zip(tessellation, scene.objects)]
    elif tessellation is not None and not isinstance(tessellation, str):
        tessellation = [_raised(tessellation, obj.shape.min_grid) if obj.shape.gridded else None
                        for obj in scene.objects]
    out = with_overrides(scene, shading=shading, samples=samples, tessellation=tessellation,
                         tolerance=tolerance, alpha=alpha)
    if path is not None:
        out = with_path(out, path)
    return out


def with_path(scene: Scene, path: str) -> Scene:
    """The scene with ``[image] path`` set (one of IMAGE_PATHS; SceneError at image.path
    otherwise, or where this vkpipe has no such key)."""
    from ..errors import SceneError
    from ..scene_types import IMAGE_PATHS

    if path not in IMAGE_PATHS or not hasattr(scene.image, "path"):
        raise SceneError(f"image.path: must be one of {', '.join(IMAGE_PATHS)}, got {path!r}")
    if scene.image.path == path:
        return scene
    return dataclasses.replace(scene, image=dataclasses.replace(scene.image, path=path))


def _raised(grid, minimum: tuple[int, int]):
    """A fixed grid [M, N] raised to ``minimum`` (the sweep's coarsest grids are below
    some surfaces'); "auto", None or anything else as given, for with_overrides to judge."""
    if (isinstance(grid, (list, tuple, np.ndarray)) and len(grid) == 2
            and all(isinstance(n, numbers.Integral) and not isinstance(n, bool) for n in grid)):
        return (max(minimum[0], int(grid[0])), max(minimum[1], int(grid[1])))
    return grid


def _grid_text(objects: list[dict], key: str) -> str:
    # (A mesh, reason "mesh", has no grid.)
    values = sorted({o[key] for o in objects if o["reason"] not in ("outside frustum", "mesh")})
    if not values:
        return ""
    return str(values[0]) if len(values) == 1 else f"{values[0]}..{values[-1]}"


def measure(renderer, scene: Scene, *, frames: int) -> tuple[np.ndarray, dict]:
    """Render once with an alpha channel (for coverage), then ``frames`` timed
    renders of the scene as given; returns (RGBA uint8, stats incl. medians)."""
    stats: dict = {}
    rgba = renderer.render(variant(scene, alpha=True), stats=stats)
    totals, gpus = [], []
    for _ in range(frames):
        s: dict = {}
        renderer.render(scene, stats=s)
        totals.append(s["total_ms"])
        if s.get("gpu_ms") is not None:
            gpus.append(s["gpu_ms"])
    stats["frame_ms"] = statistics.median(totals) if totals else None
    stats["gpu_ms_median"] = statistics.median(gpus) if gpus else None
    return rgba, stats


def sweep(scene: Scene, renderer, config: SweepConfig, *, name: str = "scene",
          progress: bool = True) -> list[dict]:
    """Measure every point of ``config`` on ``scene``; one dict per point (FIELDS)."""
    from tqdm import tqdm

    base = variant(scene, alpha=False)
    if scene.image.transparency in SINGLE_SAMPLE_TRANSPARENCY:   # they refuse MSAA
        config = dataclasses.replace(config, samples=tuple(s for s in config.samples if s == 1))
    points = config.points()
    bar = tqdm(total=len(points) + 1, desc=name, file=sys.stderr, disable=not progress,
               unit="pt", dynamic_ncols=True)
    bar.set_postfix_str("reference")
    ref_scene = variant(base, shading=REFERENCE_SHADING, samples=1)
    traced = trace_scene(ref_scene, config.supersample)
    cam, _, ray_objects, _ = scene_to_rays(ref_scene)
    centre_mask = traced.centre_mask
    references = {1: (traced.centre, centre_mask), 4: (traced.image, traced.coverage)}
    bar.update(1)
    silhouettes: dict = {}
    rows = []
    for kind, shading, path, samples, mn, tol in points:
        bar.set_postfix_str(f"{shading} {path} x{samples} {kind} {mn or tol}")
        sc = variant(base, shading=shading, samples=samples,
                     tessellation="auto" if kind == "auto" else mn, tolerance=tol, path=path)
        rgba, stats = measure(renderer, sc, frames=0 if kind == "grid" else config.frames)
        ref_rgb, ref_cov = references[samples]
        coverage = rgba[..., 3] / 255.0 if samples > 1 else rgba[..., 3] >= 128
        err = image_errors(rgba[..., :3], ref_rgb, coverage, ref_cov,
                           flip=config.flip and kind != "grid")
        objs = stats["objects"]
        row = {"scene": name, "kind": kind, "shading": shading, "path": path, "samples": samples,
               "m": _grid_text(objs, "m"), "n": _grid_text(objs, "n"), "tolerance": tol,
               "triangles": stats["triangles"], "gpu_ms": stats["gpu_ms_median"],
               "frame_ms": stats["frame_ms"], "frames": 0 if kind == "grid" else config.frames,
               **err, "silhouette_px": None, "mismatched_px": None, "estimated_error_px": None,
               "deferred_objects": sum(1 for o in objs if o.get("path") == "deferred")}
        if kind == "auto":
            est = [o["estimated_error_px"] for o in objs if o["estimated_error_px"] is not None]
            row["estimated_error_px"] = max(est) if est else None
            if samples == 1:
                # The mesh, hence the coverage, is the same for every shading of a path (auto
                # may give a deferred object fewer triangles: its shading needs none).
                key = (tol, stats["triangles"])
                if key not in silhouettes:
                    step = 0.25 if tol <= 1.0 else 0.5
                    silhouettes[key] = silhouette_deviation(
                        cam, ray_objects, centre_mask, coverage, max_px=max(4.0, 2.5 * tol + 2.0),
                        step=step, refine=int(math.ceil(math.log2(step / SILHOUETTE_SLACK_PX))))
                row["silhouette_px"], row["mismatched_px"] = silhouettes[key]
        rows.append(row)
        bar.update(1)
    bar.close()
    return rows


def versus(renderer, scene: Scene, fixed: tuple[int, int], *, tolerance: float, frames: int) -> dict:
    """auto at ``tolerance`` against every object at ``fixed``, frames interleaved
    (phong as in the scene file, samples = 1): triangles, medians, error."""
    a = variant(scene, tessellation="auto", tolerance=tolerance, samples=1, alpha=False)
    f = variant(scene, tessellation=fixed, samples=1, alpha=False)
    ref = trace_scene(variant(a, shading=REFERENCE_SHADING), 1)
    out: dict = {}
    for key, sc in (("auto", a), ("fixed", f)):
        s: dict = {}
        img = renderer.render(sc, stats=s)
        out[key] = {"triangles": s["triangles"], "total_ms": [], "gpu_ms": [],
                    "mean_abs": compare_images(to_uint8(ref.image), img, flip=False).mean_abs_diff / 255.0}
    for _ in range(frames):
        for key, sc in (("auto", a), ("fixed", f)):
            s = {}
            renderer.render(sc, stats=s)
            out[key]["total_ms"].append(s["total_ms"])
            out[key]["gpu_ms"].append(s["gpu_ms"])
    for key in ("auto", "fixed"):
        out[key]["total_ms"] = statistics.median(out[key]["total_ms"])
        out[key]["gpu_ms"] = statistics.median(g for g in out[key]["gpu_ms"] if g is not None)
    out["speedup"] = out["fixed"]["total_ms"] / out["auto"]["total_ms"]
    out["tolerance"], out["fixed_grid"] = tolerance, f"{fixed[0]}x{fixed[1]}"
    return out

