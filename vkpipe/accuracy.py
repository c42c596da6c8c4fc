"""Speed against accuracy: the sweep behind ``vkpipe bench SCENE``.

For one scene, every combination of

- tessellation: fixed [M, N] on a geometric series (N = M/2, each clamped to
  the surface's minimum) and ``auto`` at tolerances 4, 2, 1, 0.5, 0.25 px;
- shading: gouraud, flat, phong (every object of the scene gets it);
- samples: 1 and 4 (MSAA);

is rendered on one warm Renderer and measured: triangles, ``gpu_ms`` and the
total frame time (medians of ``frames`` renders), and the error against the
exact reference (vkpipe.reference, traced once per scene with k × k rays per
pixel, k odd): samples = 1 is compared with the rays through the pixel
centres, samples = 4 with the k × k box filter (the area average MSAA
approximates). Errors (colour in [0, 1]; docs/accuracy.md):

- ``mean_abs``: mean |render − reference| over every channel of every pixel
  (both in 8-bit levels, the reference rounded as a UNORM target stores it);
  ``mean_abs_covered`` the same over the pixels either image covers;
- ``max_abs``, ``p99_abs``: the largest and the 99th percentile of the
  per-pixel largest channel difference;
- ``iou``: coverage intersection over union (render coverage from its alpha
  channel; with MSAA both are fractions, Σmin / Σmax);
- ``flip_mean``: the LDR-FLIP mean (vkpipe.compare.flip_mean), computed on the
  bounding box of both coverages plus a 32 px margin and scaled to the whole
  image (FLIP is 0 where the images agree beyond its filter radius);
- ``silhouette_px`` (auto, samples = 1): the largest distance from the centre
  of a pixel whose coverage differs from the reference to the true silhouette,
  found by ray casting the reference along 16 directions from that centre and
  bisecting the first change of coverage to 0.002 px.

For the Pareto proof the ``grid`` points add fixed [M, N] over a 2-D
geometric grid (N ≤ M; samples = 1, each shading; one render, no timing, no
FLIP): auto at each tolerance must use at most 1.25 × the triangles of the
cheapest fixed or grid point whose mean error is at most auto's, and its
silhouette deviation must stay within the tolerance (plus the 0.002 px of the
measurement).
"""
from __future__ import annotations

import csv
import dataclasses
import math
import statistics
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable, Sequence

import numpy as np

from .compare import compare_images, flip_mean
from .reference import to_uint8, trace_scene
from .reference.raycast import covered_at
from .reference.render import scene_to_rays
from .scene import MIN_TESSELLATION, Scene

# Transparency modes that composite in single-sample passes refuse MSAA (vkpipe.scene).
SINGLE_SAMPLE_TRANSPARENCY = ("oit", "peel")

TOLERANCES = (4.0, 2.0, 1.0, 0.5, 0.25)
SHADINGS = ("gouraud", "flat", "phong")
SAMPLES = (1, 4)
FIXED_M = (4, 6, 8, 12, 16, 24, 32, 48, 64, 96, 128, 192, 256)
GRID_N = (1, 2, 3, 4, 6, 8, 12, 16, 24, 32, 48, 64, 96, 128)
QUICK_M = (4, 16, 64)
QUICK_TOLERANCES = (2.0, 0.5)
FRONT_FACTOR = 1.25          # auto may use this many times the cheapest fixed grid's triangles
SILHOUETTE_SLACK_PX = 0.002  # the silhouette measurement's own resolution
FLIP_MARGIN_PX = 32

FIELDS = ("scene", "kind", "shading", "samples", "m", "n", "tolerance", "triangles", "gpu_ms",
          "frame_ms", "frames", "mean_abs", "mean_abs_covered", "max_abs", "p99_abs", "iou",
          "flip_mean", "silhouette_px", "mismatched_px", "estimated_error_px")


@dataclass(frozen=True)
class SweepConfig:
    """What one sweep measures (see the module doc)."""

    fixed: tuple[tuple[int, int], ...]
    tolerances: tuple[float, ...] = TOLERANCES
    shadings: tuple[str, ...] = SHADINGS
    samples: tuple[int, ...] = SAMPLES
    grid: tuple[tuple[int, int], ...] = ()
    frames: int = 10
    supersample: int = 5           # reference rays per pixel: k × k, k odd
    flip: bool = True

    @classmethod
    def full(cls, frames: int = 10) -> "SweepConfig":
        fixed = tuple((m, max(1, m // 2)) for m in FIXED_M)
        grid = tuple((m, n) for m in FIXED_M for n in GRID_N if n <= m and (m, n) not in fixed)
        return cls(fixed=fixed, grid=grid, frames=frames)

    @classmethod
    def quick(cls, frames: int = 10) -> "SweepConfig":
        return cls(fixed=tuple((m, max(1, m // 2)) for m in QUICK_M), tolerances=QUICK_TOLERANCES,
                   frames=frames, supersample=3)

    def points(self) -> list[tuple[str, str, int, tuple[int, int] | None, float | None]]:
        """(kind, shading, samples, [M, N] or None, tolerance or None) in sweep order."""
        out = []
        for shading in self.shadings:
            for samples in self.samples:
                out += [("fixed", shading, samples, mn, None) for mn in self.fixed]
                out += [("auto", shading, samples, None, tol) for tol in self.tolerances]
                if samples == 1:
                    out += [("grid", shading, 1, mn, None) for mn in self.grid]
        return out


def variant(scene: Scene, *, shading: str | None = None, samples: int | None = None,
            tessellation: tuple[int, int] | str | list | None = None, tolerance: float | None = None,
            alpha: bool | None = None) -> Scene:
    """The scene with every object's shading and tessellation replaced (a fixed [M, N]
    is raised to each surface's minimum; a list gives one per object) and the
    image's samples, tolerance, alpha."""
    objects = []
    for i, obj in enumerate(scene.objects):
        changes: dict = {}
        if shading is not None:
            changes["material"] = dataclasses.replace(obj.material, shading=shading)
        tess = tessellation[i] if isinstance(tessellation, list) else tessellation
        if tess == "auto":
            changes["tessellation"] = "auto"
        elif tess is not None:
            mmin, nmin = MIN_TESSELLATION[obj.surface]
            changes["tessellation"] = (max(mmin, int(tess[0])), max(nmin, int(tess[1])))
        objects.append(dataclasses.replace(obj, **changes))
    image_changes = {k: v for k, v in (("samples", samples), ("tolerance", tolerance), ("alpha", alpha))
                     if v is not None}
    return dataclasses.replace(scene, objects=tuple(objects),
                               image=dataclasses.replace(scene.image, **image_changes))


# ---------------------------------------------------------------------------
# Errors

def _bbox(mask: np.ndarray, margin: int) -> tuple[slice, slice] | None:
    rows, cols = np.nonzero(mask)
    if not rows.size:
        return None
    h, w = mask.shape
    return (slice(max(0, rows.min() - margin), min(h, rows.max() + margin + 1)),
            slice(max(0, cols.min() - margin), min(w, cols.max() + margin + 1)))


def image_errors(render_rgb: np.ndarray, reference_rgb: np.ndarray, render_coverage: np.ndarray,
                 reference_coverage: np.ndarray, *, flip: bool = True) -> dict:
    """Error of a uint8 render against a float reference (see the module doc).

    Coverages are (H, W) fractions in [0, 1] (booleans for one sample)."""
    ref8 = to_uint8(reference_rgb[..., :3])
    img8 = np.ascontiguousarray(render_rgb[..., :3])
    cmp = compare_images(ref8, img8, flip=False)
    rc, fc = np.asarray(reference_coverage, float), np.asarray(render_coverage, float)
    union = (rc > 0) | (fc > 0)
    delta = np.abs(ref8.astype(np.int16) - img8.astype(np.int16))
    inter, uni = float(np.minimum(rc, fc).sum()), float(np.maximum(rc, fc).sum())
    out = {
        "mean_abs": cmp.mean_abs_diff / 255.0,
        "mean_abs_covered": float(delta[union].mean()) / 255.0 if union.any() else 0.0,
        "max_abs": cmp.max_diff / 255.0,
        "p99_abs": float(np.percentile(cmp.diff, 99)) / 255.0,
        "iou": inter / uni if uni else 1.0,
        "flip_mean": None,
    }
    if flip:
        box = _bbox(union | (cmp.diff > 0), FLIP_MARGIN_PX)
        if box is None:
            out["flip_mean"] = 0.0
        else:
            value = flip_mean(ref8[box], img8[box])
            if value is not None:
                area = (box[0].stop - box[0].start) * (box[1].stop - box[1].start)
                out["flip_mean"] = value * area / cmp.pixels
    return out


def _distance_to_change(cam, objects, px, py, state, *, max_px, directions, step, refine):
    """Per point, the distance (px) to the nearest point where the exact coverage by
    ``objects`` differs from ``state`` (smallest over ``directions`` rays in the
    image plane, marched in ``step`` and bisected ``refine`` times); inf beyond max_px."""
    angle = 2.0 * np.pi * np.arange(directions) / directions
    dirs = np.stack([np.cos(angle), np.sin(angle)], axis=1)
    steps = step * np.arange(1, int(math.ceil(max_px / step)) + 1)
    P = px.size
    qx = px[:, None, None] + steps[None, None, :] * dirs[None, :, 0, None]
    qy = py[:, None, None] + steps[None, None, :] * dirs[None, :, 1, None]
    changed = covered_at(cam, objects, qx, qy).reshape(P, directions, steps.size) != state[:, None, None]
    found = changed.any(axis=2)
    hi = steps[np.argmax(changed, axis=2)]
    pp, kk = np.nonzero(found)
    hi = hi[pp, kk]
    lo = hi - step
    for _ in range(refine):
        mid = 0.5 * (lo + hi)
        c = covered_at(cam, objects, px[pp] + mid * dirs[kk, 0], py[pp] + mid * dirs[kk, 1]) != state[pp]
        hi, lo = np.where(c, mid, hi), np.where(c, lo, mid)
    dist = np.full((P, directions), np.inf)
    dist[pp, kk] = hi
    return dist.min(axis=1)


def silhouette_deviation(cam, objects, reference_mask: np.ndarray, render_mask: np.ndarray, *,
                         max_px: float = 10.0, directions: int = 16, step: float = 0.25,
                         refine: int = 7, chunk: int = 4096) -> tuple[float, int]:
    """(a lower bound of the largest silhouette displacement in px, the number of
    coverage-mismatched pixels), from the exact coverage of each object.

    A pixel the render misses lies inside every object that covers its centre
    in the reference, so each of those objects' meshes is displaced inward by at
    least the distance from the pixel centre to that object's own true
    silhouette: the pixel counts the largest of those. A pixel the render covers
    but the reference does not lies outside every object, so some mesh sticks
    out by at least the distance to the nearest object: the pixel counts the
    smallest of those. Each distance is the smallest over ``directions`` rays of
    the first point where that object's exact coverage changes, marched in
    ``step`` px and bisected ``refine`` times (0.25 / 2^7 = 0.002 px); for a
    straight silhouette the ray set overestimates by at most 1/cos(π/16) − 1 =
    2 %. ``inf`` where a change lies beyond ``max_px``."""
    ref = np.asarray(reference_mask, bool)
    j, i = np.nonzero(ref != np.asarray(render_mask, bool))
    if not j.size:
        return 0.0, 0
    kw = dict(max_px=max_px, directions=directions, step=step, refine=refine)
    worst = 0.0
    for s in range(0, j.size, chunk):
        px, py = i[s:s + chunk] + 0.5, j[s:s + chunk] + 0.5
        missed = ref[j[s:s + chunk], i[s:s + chunk]]
        inside = np.zeros(px.size)            # missed pixels: max over covering objects
        outside = np.full(px.size, np.inf)    # extra pixels: min over all objects
        for ob in objects:
            covers = covered_at(cam, [ob], px, py)
            sel = np.nonzero(missed & covers)[0]
            if sel.size:
                d = _distance_to_change(cam, [ob], px[sel], py[sel], np.ones(sel.size, bool), **kw)
                inside[sel] = np.maximum(inside[sel], d)
            sel = np.nonzero(~missed)[0]
            if sel.size:
                d = _distance_to_change(cam, [ob], px[sel], py[sel], np.zeros(sel.size, bool), **kw)
                outside[sel] = np.minimum(outside[sel], d)
        worst = max(worst, float(np.max(np.where(missed, inside, outside))))
    return worst, int(j.size)


# ---------------------------------------------------------------------------
# The sweep

def _grid_text(objects: list[dict], key: str) -> str:
    values = sorted({o[key] for o in objects if o["reason"] != "outside frustum"})
    if not values:
        return ""
    return str(values[0]) if len(values) == 1 else f"{values[0]}..{values[-1]}"


def measure(renderer, scene: Scene, *, frames: int) -> tuple[np.ndarray, dict]:
    """Render once with an alpha channel (for coverage), then ``frames`` timed
    renders of the scene as given; returns (RGBA uint8, stats incl. medians)."""
    stats: dict = {}
    rgba = renderer.render(dataclasses.replace(scene, image=dataclasses.replace(scene.image, alpha=True)),
                           stats=stats)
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

    base = dataclasses.replace(scene, image=dataclasses.replace(scene.image, alpha=False))
    if getattr(scene.image, "transparency", "sorted") in SINGLE_SAMPLE_TRANSPARENCY:
        config = dataclasses.replace(config, samples=tuple(s for s in config.samples if s == 1))
    points = config.points()
    bar = tqdm(total=len(points) + 1, desc=name, file=sys.stderr, disable=not progress,
               unit="pt", dynamic_ncols=True)
    bar.set_postfix_str("reference")
    ref_scene = variant(base, shading="phong", samples=1)
    traced = trace_scene(ref_scene, config.supersample)
    cam, _, ray_objects, _ = scene_to_rays(ref_scene)
    centre_mask = traced.centre_mask
    references = {1: (traced.centre, centre_mask), 4: (traced.image, traced.coverage)}
    bar.update(1)
    silhouettes: dict = {}
    rows = []
    for kind, shading, samples, mn, tol in points:
        bar.set_postfix_str(f"{shading} x{samples} {kind} {mn or tol}")
        sc = variant(base, shading=shading, samples=samples,
                     tessellation="auto" if kind == "auto" else mn, tolerance=tol)
        rgba, stats = measure(renderer, sc, frames=0 if kind == "grid" else config.frames)
        ref_rgb, ref_cov = references[samples]
        coverage = rgba[..., 3] / 255.0 if samples > 1 else rgba[..., 3] >= 128
        err = image_errors(rgba[..., :3], ref_rgb, coverage, ref_cov,
                           flip=config.flip and kind != "grid")
        objs = stats["objects"]
        row = {"scene": name, "kind": kind, "shading": shading, "samples": samples,
               "m": _grid_text(objs, "m"), "n": _grid_text(objs, "n"), "tolerance": tol,
               "triangles": stats["triangles"], "gpu_ms": stats["gpu_ms_median"],
               "frame_ms": stats["frame_ms"], "frames": 0 if kind == "grid" else config.frames,
               **err, "silhouette_px": None, "mismatched_px": None, "estimated_error_px": None}
        if kind == "auto":
            est = [o["estimated_error_px"] for o in objs if o["estimated_error_px"] is not None]
            row["estimated_error_px"] = max(est) if est else None
            if samples == 1:
                if tol not in silhouettes:   # the mesh, hence the coverage, is the same for every shading
                    step = 0.25 if tol <= 1.0 else 0.5
                    silhouettes[tol] = silhouette_deviation(
                        cam, ray_objects, centre_mask, coverage, max_px=max(4.0, 2.5 * tol + 2.0),
                        step=step, refine=int(math.ceil(math.log2(step / SILHOUETTE_SLACK_PX))))
                row["silhouette_px"], row["mismatched_px"] = silhouettes[tol]
        rows.append(row)
        bar.update(1)
    bar.close()
    return rows


# ---------------------------------------------------------------------------
# Pareto front and proof

def pareto_front(xs: Sequence[float], ys: Sequence[float]) -> list[int]:
    """Indices of the points no other point beats in both x and y (smaller is better),
    sorted by x."""
    order = sorted(range(len(xs)), key=lambda k: (xs[k], ys[k]))
    front, best = [], math.inf
    for k in order:
        if ys[k] < best:
            front.append(k)
            best = ys[k]
    return front


def proof(rows: Sequence[dict], *, metric: str = "mean_abs") -> list[dict]:
    """Per scene, shading and tolerance (samples = 1): auto against the cheapest fixed
    or grid point reaching auto's error or lower, and the silhouette bound."""
    out = []
    autos = ("auto",)
    keys = sorted({(r["scene"], r["shading"], r["kind"]) for r in rows if r["kind"] in autos and r["samples"] == 1},
                  key=lambda k: (k[0], SHADINGS.index(k[1]) if k[1] in SHADINGS else 9, autos.index(k[2])))
    for scene, shading, kind in keys:
        same = [r for r in rows if r["scene"] == scene and r["shading"] == shading and r["samples"] == 1]
        fixed = [r for r in same if r["kind"] in ("fixed", "grid")]
        silhouettes = {r["tolerance"]: r["silhouette_px"] for r in rows
                       if r["scene"] == scene and r["kind"] == kind and r["samples"] == 1
                       and r["silhouette_px"] is not None}
        for auto in sorted((r for r in same if r["kind"] == kind), key=lambda r: -r["tolerance"]):
            reach = [r for r in fixed if r[metric] <= auto[metric]]
            best = min(reach, key=lambda r: r["triangles"]) if reach else None
            ratio = auto["triangles"] / best["triangles"] if best and best["triangles"] else None
            sil = silhouettes.get(auto["tolerance"])
            tol = auto["tolerance"]
            out.append({
                "scene": scene, "shading": shading, "kind": kind, "tolerance": tol,
                "auto_triangles": auto["triangles"], "auto_error": auto[metric],
                "fixed_triangles": best["triangles"] if best else None,
                "fixed_grid": f"{best['m']}x{best['n']}" if best else None,
                "fixed_error": best[metric] if best else None,
                "ratio": ratio, "front_ok": ratio is None or ratio <= FRONT_FACTOR,
                "silhouette_px": sil,
                "bound_ok": None if sil is None else sil <= tol + SILHOUETTE_SLACK_PX,
                "estimated_error_px": auto["estimated_error_px"],
            })
    return out


# ---------------------------------------------------------------------------
# Output

def write_csv(rows: Iterable[dict], path: Path) -> Path:
    with open(path, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=FIELDS, extrasaction="ignore")
        writer.writeheader()
        for row in rows:
            writer.writerow({k: _fmt(row.get(k)) for k in FIELDS})
    return path


def _fmt(value) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def read_csv(path: Path) -> list[dict]:
    """Rows written by write_csv, numbers parsed back."""
    ints = {"samples", "triangles", "frames", "mismatched_px"}
    out = []
    with open(path, newline="") as handle:
        for raw in csv.DictReader(handle):
            row: dict = {}
            for k, v in raw.items():
                if v == "":
                    row[k] = None
                elif k in ints:
                    row[k] = int(v)
                elif k in ("scene", "kind", "shading", "m", "n"):
                    row[k] = v
                else:
                    row[k] = float(v)
            out.append(row)
    return out


_COLOURS = {"gouraud": "#d95f02", "flat": "#1b9e77", "phong": "#3b5bdb", "npr": "#7570b3"}
_FLOOR = 1e-3   # levels: where a zero error is drawn on the log axis


def write_chart(rows: Sequence[dict], path: Path, *, title: str = "") -> Path:
    """Two panels: mean error against frame time and against triangles, log axes;
    one colour per shading, circles 1 sample, squares 4 (MSAA), filled 1 sample,
    hollow 4; stars auto (labelled with the tolerance); the Pareto front over
    all timed points."""
    from .extras import pyplot

    plt = pyplot(purpose="vkpipe bench (charts)")
    from matplotlib.ticker import NullFormatter

    timed = [r for r in rows if r["kind"] in ("fixed", "auto") and r["frame_ms"] is not None]
    fig, axes = plt.subplots(1, 2, figsize=(11.5, 4.6), dpi=80)
    for ax, xkey, xlabel in ((axes[0], "frame_ms", "frame time (ms, median)"),
                             (axes[1], "triangles", "triangles")):
        pts = [r for r in timed if r[xkey]]
        ys = [max(r["mean_abs"] * 255.0, _FLOOR) for r in pts]
        xs = [float(r[xkey]) for r in pts]
        for shading in [s for s in SHADINGS if any(r["shading"] == s for r in pts)]:
            colour = _COLOURS.get(shading, "grey")
            for samples, marker in ((1, "o"), (4, "s")):
                for kind in ("fixed", "auto"):
                    sel = [k for k, r in enumerate(pts) if r["shading"] == shading and r["samples"] == samples
                           and r["kind"] == kind]
                    if not sel:
                        continue
                    order = sorted(sel, key=lambda k: (pts[k]["triangles"], xs[k]))
                    if kind == "fixed":
                        ax.plot([xs[k] for k in order], [ys[k] for k in order], marker=marker, ms=4,
                                lw=0.8, color=colour, alpha=0.75, mfc=colour if samples == 1 else "white",
                                label=f"{shading} x{samples} fixed")
                    else:
                        ax.plot([xs[k] for k in order], [ys[k] for k in order], marker="*", ms=11, lw=0,
                                color=colour, mec="black", mew=0.6,
                                mfc=colour if samples == 1 else "white", label=f"{shading} x{samples} {kind}")
                        for k in order:
                            ax.annotate(f"{pts[k]['tolerance']:g}", (xs[k], ys[k]), textcoords="offset points",
                                        xytext=(4, 3), fontsize=6.5, color=colour)
        front = pareto_front(xs, ys)
        if front:
            fx = [xs[k] for k in front]
            fy = [ys[k] for k in front]
            ax.step(fx, fy, where="post", color="black", lw=1.1, ls="--", label="Pareto front", zorder=0)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.yaxis.set_minor_formatter(NullFormatter())
        ax.set_xlabel(xlabel)
        ax.set_ylabel("mean abs error vs exact reference (8-bit levels)")
        ax.grid(True, which="both", lw=0.3, alpha=0.5)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="center right", fontsize=7, frameon=False)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout(rect=(0, 0, 0.84, 1))
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp, dpi=80)
    plt.close(fig)
    tmp.replace(path)
    return path


def proof_markdown(table: Sequence[dict]) -> str:
    lines = ["| scene | shading | tol px | auto triangles | auto mean err (levels) | cheapest fixed ≤ err "
             "| its triangles | auto / fixed | ≤ 1.25 | silhouette px | ≤ tol |",
             "|---|---|---:|---:|---:|---|---:|---:|:-:|---:|:-:|"]
    for r in table:
        lines.append("| {scene} | {shading} | {tol:g} | {at:,} | {ae:.3f} | {fg} | {ft} | {ratio} | {fo} | {sil} | {bo} |".format(
            scene=r["scene"], shading=r["shading"], tol=r["tolerance"], at=r["auto_triangles"],
            ae=r["auto_error"] * 255.0, fg=r["fixed_grid"] or "none reaches it",
            ft=f"{r['fixed_triangles']:,}" if r["fixed_triangles"] else "—",
            ratio=f"{r['ratio']:.2f}" if r["ratio"] is not None else "—",
            fo="✓" if r["front_ok"] else "✗",
            sil="—" if r["silhouette_px"] is None else f"{r['silhouette_px']:.3f}",
            bo="—" if r["bound_ok"] is None else ("✓" if r["bound_ok"] else "✗")))
    return "\n".join(lines) + "\n"


def versus(renderer, scene: Scene, fixed: tuple[int, int], *, tolerance: float, frames: int) -> dict:
    """auto at ``tolerance`` against every object at ``fixed``, frames interleaved
    (phong as in the scene file, samples = 1): triangles, medians, error."""
    a = variant(scene, tessellation="auto", tolerance=tolerance, samples=1, alpha=False)
    f = variant(scene, tessellation=fixed, samples=1, alpha=False)
    ref = trace_scene(variant(a, shading="phong"), 1)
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


def run(scene_paths: Sequence[str], out_dir: str, *, quick: bool = False, frames: int = 10,
        width: int | None = None, height: int | None = None, device: str | None = None,
        versus_grid: tuple[int, int] | None = None, echo: Callable[[str], None] = print) -> dict:
    """``vkpipe bench``: sweep each scene, write <name>.csv and <name>.png per scene and
    summary.md (the Pareto proof) in ``out_dir``; returns {"rows", "proof", "versus"}."""
    from .extras import check
    from .renderer import Renderer
    from .scene import load_scene, with_overrides

    # Before the sweep, which takes minutes: it ends in charts and reports FLIP.
    check("matplotlib", "flip_evaluator", purpose="vkpipe bench")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    config = SweepConfig.quick(frames) if quick else SweepConfig.full(frames)
    scenes = [(Path(p).stem, with_overrides(load_scene(p), width=width, height=height)) for p in scene_paths]
    all_rows: list[dict] = []
    head_to_head = {}
    with Renderer(device) as renderer:
        for name, scene in scenes:
            rows = sweep(scene, renderer, config, name=name)
            all_rows += rows
            write_csv(rows, out / f"{name}.csv")
            image = scene.image
            write_chart(rows, out / f"{name}.png",
                        title=f"{name}: {image.width}x{image.height}, {len(scene.objects)} object(s), "
                              f"{renderer.device_name}")
            echo(f"wrote {out / (name + '.csv')} and {out / (name + '.png')}")
            if versus_grid is not None:
                head_to_head[name] = versus(renderer, scene, versus_grid, tolerance=0.5,
                                            frames=max(frames, 1))
        messages = renderer.validation_messages
        device_name = renderer.device_name
    table = proof(all_rows)
    text = [f"# Accuracy sweep: {', '.join(n for n, _ in scenes)}\n\n",
            f"Device: {device_name}. Points per scene: {len(config.points())}; frames per "
            f"timed point: {frames}; reference: {config.supersample}x{config.supersample} rays per pixel.\n\n",
            "Auto against the cheapest fixed [M, N] (diagonal series and 2-D grid) whose mean error is at "
            "most auto's, samples = 1; silhouette: the largest distance of a wrongly covered pixel from "
            "the true silhouette (docs/accuracy.md).\n\n", proof_markdown(table)]
    for name, v in head_to_head.items():
        text.append(f"\n## {name}: auto at {v['tolerance']:g} px against fixed {v['fixed_grid']} per object "
                    f"(phong, 1 sample, {frames} interleaved frames)\n\n"
                    "| | triangles | frame ms | gpu ms | mean abs error (levels) |\n|---|---:|---:|---:|---:|\n"
                    f"| auto | {v['auto']['triangles']:,} | {v['auto']['total_ms']:.1f} | {v['auto']['gpu_ms']:.1f} "
                    f"| {v['auto']['mean_abs'] * 255:.3f} |\n"
                    f"| fixed | {v['fixed']['triangles']:,} | {v['fixed']['total_ms']:.1f} | "
                    f"{v['fixed']['gpu_ms']:.1f} | {v['fixed']['mean_abs'] * 255:.3f} |\n\n"
                    f"Frame time ratio: {v['speedup']:.1f}x.\n")
    (out / "summary.md").write_text("".join(text))
    echo(f"wrote {out / 'summary.md'}")
    if messages:
        from .errors import VkpipeError
        raise VkpipeError(f"{len(messages)} Vulkan validation message(s)")
    return {"rows": all_rows, "proof": table, "versus": head_to_head}
