"""Forward against deferred shading on lavapipe: where does the deferred path win?

    .venv/bin/python benchmarks/path_crossover.py [--frames 9] [--sizes 64,128,256,512,1024]
                                                  [--grids 8,16,32,64,128,256,512]
                                                  [--shapes sphere,torus,flag] [--repeats 3] [--quick]

For each shape (a sphere, a torus, a flag, each about 60 % of the image high),
image size (square, 64² to 1024²) and fixed grid [M, M/2], in each of R sweeps over all the points
(3; the point's figure is the median over the sweeps), one Renderer renders the scene with
``path = "forward"`` and ``path = "deferred"`` alternately, frame by frame (warm-up
frames first: the mesh upload and the pipelines are not timed), and records each
frame's wall time (``stats["total_ms"]``: plan, record, submit, wait, read back) and
device time (``gpu_ms``). Reported per point: the medians, deferred ÷ forward, and
the estimated pixels per triangle that the ``auto`` rule computes
(vkpipe.path_choice.pixels_per_triangle on the forward grid).

The crossover is the threshold T of the rule "deferred below T pixels per
triangle" that loses the least frame time over all the points (each point's loss:
its slower path's median minus its faster one's where T picks the slower), and the
range of T that loses at most 2 % more. It is written to
benchmarks/results/path_crossover.json (everything, every frame time) and
path_crossover.md (the tables). vkpipe.path_choice.CROSSOVER_PIXELS_PER_TRIANGLE
holds the figure measured here. The workloads W1–W3 (benchmarks/scenes/) are
measured the same way and reported beside the fit (not in it).
"""
from __future__ import annotations

import argparse
import datetime
import json
import math
import os
import platform
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
RESULTS = ROOT / "benchmarks" / "results"

from vkpipe import path_choice  # noqa: E402
from vkpipe.matrices import camera_matrices, object_batch  # noqa: E402
from vkpipe.renderer import Renderer  # noqa: E402
from vkpipe.scene import load_scene, parse_scene, scene_at  # noqa: E402

WORKLOADS = ("w1_sphere", "w2_heavy", "w3_flag")     # benchmarks/scenes/, as the scene files say

# Each shape about 60 % of the image high at fov 40°, lit by one point light.
SHAPES = {
    "sphere": ('surface = "sphere"\n', "[0.0, 0.0, 4.6]", "[0.0, 0.0, 0.0]"),
    "torus": ('surface = "torus"\nR = 1.0\nr = 0.35\nrotate = { axis = [1.0, 0.0, 0.0], angle = 60.0 }\n',
              "[0.0, 0.0, 6.2]", "[0.0, 0.0, 0.0]"),
    "flag": ('surface = "flag"\nW = 2.0\nH = 1.2\nphase = 0.4\n', "[1.0, 0.6, 2.6]", "[1.0, 0.6, 0.0]"),
}


def scene_text(shape: str, size: int, m: int, path: str) -> str:
    body, eye, lookat = SHAPES[shape]
    return (f"[image]\nwidth = {size}\nheight = {size}\npath = \"{path}\"\n"
            f"[camera]\neye = {eye}\nlookat = {lookat}\nfov = 40.0\nnear = 0.5\nfar = 20.0\n"
            "[[light]]\nposition = [3.0, 4.0, 6.0]\n"
            f"[[object]]\n{body}tessellation = [{m}, {max(1, m // 2)}]\n")


def estimate(scene) -> float:
    camera = camera_matrices(scene)
    batch = object_batch(scene.objects, scene.image.normal_transform)
    obj = scene.objects[0]
    m, n = obj.tessellation
    return path_choice.pixels_per_triangle(obj.shape, batch.model[0], camera, m, n, scene.image.width,
                                           scene.image.height)


def measure(renderer: Renderer, shape: str, size: int, m: int, frames: int, warmup: int) -> dict:
    scenes = {path: parse_scene(scene_text(shape, size, m, path)) for path in ("forward", "deferred")}
    times: dict = {path: {"total_ms": [], "gpu_ms": []} for path in scenes}
    taken = {}
    for i in range(warmup + frames):
        # Alternate which path goes first, so neither always follows the other.
        order = ("forward", "deferred") if i % 2 == 0 else ("deferred", "forward")
        for path in order:
            stats: dict = {}
            renderer.render(scenes[path], stats=stats)
            taken[path] = stats["objects"][0].get("path", "forward")
            if i >= warmup:
                times[path]["total_ms"].append(stats["total_ms"])
                if stats.get("gpu_ms") is not None:
                    times[path]["gpu_ms"].append(stats["gpu_ms"])
    row = {"shape": shape, "size": size, "m": m, "n": max(1, m // 2), "triangles": 2 * m * max(1, m // 2),
           "pixels_per_triangle": round(estimate(scenes["forward"]), 4), "paths_taken": taken}
    for path in scenes:
        row[f"{path}_ms"] = round(statistics.median(times[path]["total_ms"]), 3)
        row[f"{path}_gpu_ms"] = (round(statistics.median(times[path]["gpu_ms"]), 3)
                                 if times[path]["gpu_ms"] else None)
        row[f"{path}_frames_ms"] = times[path]["total_ms"]
    row["ratio"] = round(row["deferred_ms"] / row["forward_ms"], 4)
    return row


def measure_workload(renderer: Renderer, name: str, frames: int, warmup: int) -> dict:
    """A workload of benchmarks/scenes/ (W3 animated: frame i of the animation at step i)."""
    path_file = ROOT / "benchmarks" / "scenes" / f"{name}.toml"
    scenes = {path: load_scene(path_file, overrides=[f"image.path={path}"]) for path in ("forward", "deferred")}
    times: dict = {path: {"total_ms": [], "gpu_ms": []} for path in scenes}
    for i in range(warmup + frames):
        order = ("forward", "deferred") if i % 2 == 0 else ("deferred", "forward")
        for path in order:
            scene = scenes[path] if scenes[path].animation is None else scene_at(scenes[path], i)
            stats: dict = {}
            renderer.render(scene, stats=stats)
            if i >= warmup:
                times[path]["total_ms"].append(stats["total_ms"])
                if stats.get("gpu_ms") is not None:
                    times[path]["gpu_ms"].append(stats["gpu_ms"])
    scene = scenes["forward"]
    camera = camera_matrices(scene)
    batch = object_batch(scene.objects, scene.image.normal_transform)
    estimates = [path_choice.pixels_per_triangle(o.shape, batch.model[i], camera, *o.tessellation,
                                                 scene.image.width, scene.image.height)
                 for i, o in enumerate(scene.objects) if o.tessellation != "auto"]
    row = {"workload": name, "size": f"{scene.image.width}×{scene.image.height}",
           "objects": len(scene.objects),
           "pixels_per_triangle": round(statistics.median(estimates), 4) if estimates else None}
    for path in scenes:
        row[f"{path}_ms"] = round(statistics.median(times[path]["total_ms"]), 3)
        row[f"{path}_gpu_ms"] = (round(statistics.median(times[path]["gpu_ms"]), 3)
                                 if times[path]["gpu_ms"] else None)
        row[f"{path}_frames_ms"] = times[path]["total_ms"]
    row["ratio"] = round(row["deferred_ms"] / row["forward_ms"], 4)
    return row


def combine(sweeps: list[list[dict]]) -> list[dict]:
    """Each point's figures as the median over the sweeps (its frame times all kept)."""
    out = []
    for same in zip(*sweeps):
        row = dict(same[0])
        for key in ("forward_ms", "deferred_ms", "forward_gpu_ms", "deferred_gpu_ms"):
            values = [r[key] for r in same if r[key] is not None]
            row[key] = round(statistics.median(values), 3) if values else None
            row[f"{key}_per_sweep"] = [r[key] for r in same]
        for key in ("forward_frames_ms", "deferred_frames_ms"):
            row[key] = [r[key] for r in same]
        row["ratio"] = round(row["deferred_ms"] / row["forward_ms"], 4)
        out.append(row)
    return out


def loss(rows: list[dict], threshold: float, min_pixels: float = 0.0) -> float:
    """Frame time lost over all points by the rule "deferred below threshold" (and, with
    ``min_pixels``, only where the object covers that many estimated pixels)."""
    total = 0.0
    for r in rows:
        deferred = (r["pixels_per_triangle"] < threshold
                    and r["pixels_per_triangle"] * r["m"] * r["n"] >= min_pixels)
        chosen = r["deferred_ms"] if deferred else r["forward_ms"]
        total += chosen - min(r["deferred_ms"], r["forward_ms"])
    return total


def crossover(rows: list[dict]) -> dict:
    values = sorted({r["pixels_per_triangle"] for r in rows if math.isfinite(r["pixels_per_triangle"])})
    # Candidates: 0 (never deferred), the geometric midpoints between measured values, and above all.
    candidates = [0.0] + [math.sqrt(a * b) for a, b in zip(values, values[1:])] + [values[-1] * 2.0]
    losses = [(loss(rows, t), t) for t in candidates]
    best_loss, best = min(losses, key=lambda x: (round(x[0], 6), x[1]))
    total = sum(min(r["deferred_ms"], r["forward_ms"]) for r in rows)
    near = [t for value, t in losses if value <= best_loss + 0.02 * total]
    return {"threshold": round(best, 4), "loss_ms": round(best_loss, 3), "best_total_ms": round(total, 3),
            "within_2_percent": [round(min(near), 4), round(max(near), 4)],
            "loss_never_deferred_ms": round(loss(rows, 0.0), 3),
            "loss_always_deferred_ms": round(loss(rows, math.inf), 3),
            "rule": {"threshold": path_choice.CROSSOVER_PIXELS_PER_TRIANGLE,
                     "min_pixels": path_choice.MIN_DEFERRED_PIXELS,
                     "loss_ms": round(loss(rows, path_choice.CROSSOVER_PIXELS_PER_TRIANGLE,
                                           path_choice.MIN_DEFERRED_PIXELS), 3)}}


def report(result: dict) -> str:
    c = result["crossover"]
    lines = [
        "# Forward against deferred on lavapipe: the crossover",
        "",
        f"`benchmarks/path_crossover.py` ({result['environment']['date']}, {result['environment']['cpu']}, "
        f"{result['environment']['cores']} cores): each point renders forward and deferred alternately, "
        f"{result['frames']} frames each after {result['warmup']} warm-up frames, in each of "
        f"{result.get('repeats', 1)} sweeps over all points; the median over the sweeps of each sweep's "
        "median of the whole frame (`total_ms`: plan, record, submit, wait, read back) and of the device "
        "time (`gpu_ms`).",
        "",
        f"**Crossover: deferred below {c['threshold']:g} estimated pixels per triangle** "
        f"(the rule's loss over all points {c['loss_ms']:.1f} ms of {c['best_total_ms']:.1f} ms at best; "
        f"within 2 % of that for thresholds {c['within_2_percent'][0]:g} … {c['within_2_percent'][1]:g}). "
        f"Never deferred would lose {c['loss_never_deferred_ms']:.1f} ms, always deferred "
        f"{c['loss_always_deferred_ms']:.1f} ms. The rule as vkpipe.path_choice holds it (deferred below "
        f"{c['rule']['threshold']:g} pixels per triangle where the objects cover at least "
        f"{c['rule']['min_pixels']:,} estimated pixels) loses {c['rule']['loss_ms']:.1f} ms here.",
        "",
        "| shape | size | grid | triangles | est. px / triangle | forward ms | deferred ms | deferred ÷ forward "
        "| forward gpu ms | deferred gpu ms |",
        "|---|---:|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in sorted(result["rows"], key=lambda r: r["pixels_per_triangle"]):
        lines.append(f"| {r['shape']} | {r['size']} | {r['m']}×{r['n']} | {r['triangles']:,} | "
                     f"{r['pixels_per_triangle']:.3g} | {r['forward_ms']:.2f} | {r['deferred_ms']:.2f} | "
                     f"{r['ratio']:.2f} | {r['forward_gpu_ms'] or float('nan'):.2f} | "
                     f"{r['deferred_gpu_ms'] or float('nan'):.2f} |")
    lines += ["", "Rows sorted by the estimate; deferred ÷ forward < 1: deferred is faster.", ""]
    if result.get("workloads"):
        lines += ["The workloads of `benchmarks/scenes/` (not in the fit), the same way:", "",
                  "| workload | size | objects | est. px / triangle (median) | forward ms | deferred ms "
                  "| deferred ÷ forward | forward gpu ms | deferred gpu ms |",
                  "|---|---|---:|---:|---:|---:|---:|---:|---:|"]
        for r in result["workloads"]:
            lines.append(f"| {r['workload']} | {r['size']} | {r['objects']} | {r['pixels_per_triangle']:.3g} | "
                         f"{r['forward_ms']:.2f} | {r['deferred_ms']:.2f} | {r['ratio']:.2f} | "
                         f"{r['forward_gpu_ms'] or float('nan'):.2f} | {r['deferred_gpu_ms'] or float('nan'):.2f} |")
        lines.append("")
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--frames", type=int, default=9)
    parser.add_argument("--warmup", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=3,
                        help="sweeps over all points; each point's figure is the median over the sweeps")
    parser.add_argument("--sizes", default="64,128,256,512,1024")
    parser.add_argument("--grids", default="8,16,32,64,128,256,512")
    parser.add_argument("--shapes", default="sphere,torus,flag")
    parser.add_argument("--workloads", default=",".join(WORKLOADS), help="benchmarks/scenes/ names ('' for none)")
    parser.add_argument("--quick", action="store_true", help="a smoke run: 3 frames, two sizes, four grids")
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args()
    if args.quick:
        args.frames, args.sizes, args.grids, args.workloads, args.repeats = 3, "256,512", "8,32,128,512", \
            "w1_sphere", 1
    sizes = [int(s) for s in args.sizes.split(",")]
    grids = [int(g) for g in args.grids.split(",")]
    shapes = [s.strip() for s in args.shapes.split(",")]
    started = time.perf_counter()
    sweeps: list[list[dict]] = []
    workload_sweeps: list[list[dict]] = []
    with Renderer() as renderer:
        for repeat in range(args.repeats):
            rows, workloads = [], []
            for shape in shapes:
                for size in sizes:
                    for m in grids:
                        row = measure(renderer, shape, size, m, args.frames, args.warmup)
                        rows.append(row)
                        print(f"[{repeat + 1}/{args.repeats}] {shape} {size}² {row['m']}×{row['n']}: "
                              f"{row['pixels_per_triangle']:.3g} px/tri, forward {row['forward_ms']:.2f} ms, "
                              f"deferred {row['deferred_ms']:.2f} ms ({row['ratio']:.2f})", file=sys.stderr)
            for name in [w for w in args.workloads.split(",") if w.strip()]:
                row = measure_workload(renderer, name.strip(), args.frames, args.warmup)
                workloads.append(row)
                print(f"[{repeat + 1}/{args.repeats}] {name}: forward {row['forward_ms']:.2f} ms, deferred "
                      f"{row['deferred_ms']:.2f} ms ({row['ratio']:.2f})", file=sys.stderr)
            sweeps.append(rows)
            workload_sweeps.append(workloads)
    rows = combine(sweeps)
    workloads = combine(workload_sweeps)
    cpu = next((line.split(":", 1)[1].strip() for line in Path("/proc/cpuinfo").read_text().splitlines()
                if line.startswith("model name")), "unknown") if Path("/proc/cpuinfo").exists() else "unknown"
    result = {"frames": args.frames, "warmup": args.warmup, "repeats": args.repeats, "rows": rows, "crossover": crossover(rows),
              "workloads": workloads,
              "rule_threshold": path_choice.CROSSOVER_PIXELS_PER_TRIANGLE,
              "environment": {"date": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
                              "cpu": cpu, "cores": os.cpu_count(), "platform": platform.platform(),
                              "LP_NUM_THREADS": os.environ.get("LP_NUM_THREADS"),
                              "seconds": round(time.perf_counter() - started, 1)}}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "path_crossover.json").write_text(json.dumps(result, indent=1) + "\n")
    (args.out / "path_crossover.md").write_text(report(result))
    print(report(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
