"""Where a frame's time goes: host phases and device stages of W1–W3, and the
phases of a cold start (a fresh process rendering W1 to a PNG).

    .venv/bin/python benchmarks/breakdown.py      (or: make bench-profile)

Steady frames: one warm Renderer per workload, medians over the frames of
vkpipe's own ``stats`` (host: prepare = scene to draw list and uniforms,
wait = submission until the fence, readback = packing the image; device
stages from Vulkan timestamps: evaluate = compute kernels, passes = the
render passes, readback = making the image readable). W3 builds every frame
with scene_at, as `vkpipe render --frames` does; that is "scene". Cold: the
median of 7 fresh processes, each timing its own phases. Writes
benchmarks/results/breakdown.{md,json}.
"""
from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
SCENES = ROOT / "benchmarks" / "scenes"
RESULTS = ROOT / "benchmarks" / "results"
WORKLOADS = [("W1", "w1_sphere.toml", 60), ("W2", "w2_heavy.toml", 10), ("W3", "w3_flag.toml", 120)]
COLD_RUNS = 7

COLD = r"""
import json, os, sys, time
t0 = time.perf_counter()
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")     # as the CLI does
marks = {}
def mark(name, since=[t0]):
    now = time.perf_counter(); marks[name] = (now - since[0]) * 1e3; since[0] = now
import numpy; mark("import numpy")
import vulkan; mark("import vulkan")
from vkpipe.renderer import Renderer; from vkpipe.scene import load_scene; from vkpipe.imageio import write_png
mark("import vkpipe")
scene = load_scene(sys.argv[1]); mark("read scene")
renderer = Renderer(); mark("instance + device")
pixels = renderer.render(scene); mark("first render (pipeline compile, draw, read)")
write_png(sys.argv[2], pixels); mark("write PNG")
renderer.close(); mark("close")
print(json.dumps(marks))
"""


def steady(scene_file: str, frames: int) -> dict:
    import vkpipe
    from vkpipe.scene import scene_at

    scene = vkpipe.load_scene(SCENES / scene_file)
    build = (lambda k: scene_at(scene, k)) if scene.animation is not None else (lambda k: scene)
    samples: dict[str, list[float]] = {}
    with vkpipe.Renderer() as renderer:
        for k in range(5):
            renderer.render(build(k))
        for k in range(frames):
            start = time.perf_counter()
            frame_scene = build(k)
            built = time.perf_counter()
            stats: dict = {}
            renderer.render(frame_scene, stats=stats)
            end = time.perf_counter()
            row = {"frame": (end - start) * 1e3, "scene": (built - start) * 1e3,
                   **{key: stats[key] for key in ("prepare_ms", "wait_ms", "readback_ms")},
                   **{f"device {key}": value for key, value in (stats["gpu_stages_ms"] or {}).items()}}
            for key, value in row.items():
                samples.setdefault(key, []).append(value)
    return {key: round(statistics.median(values), 3) for key, values in samples.items()}


def cold(out_png: Path) -> dict:
    interpreter = []
    phases: dict[str, list[float]] = {}
    env = dict(os.environ)
    env.pop("VKPIPE_VALIDATION", None)
    for _ in range(COLD_RUNS):
        start = time.perf_counter()
        subprocess.run([sys.executable, "-c", "pass"], check=True, env=env)
        interpreter.append((time.perf_counter() - start) * 1e3)
        result = subprocess.run([sys.executable, "-c", COLD, str(SCENES / "w1_sphere.toml"), str(out_png)],
                                check=True, capture_output=True, text=True, env=env)
        for key, value in json.loads(result.stdout).items():
            phases.setdefault(key, []).append(value)
    out = {"interpreter start": round(statistics.median(interpreter), 1)}
    out.update({key: round(statistics.median(values), 1) for key, values in phases.items()})
    out["sum"] = round(sum(out.values()), 1)
    return out


def main() -> None:
    RESULTS.mkdir(parents=True, exist_ok=True)
    report = {"steady": {}, "cold": cold(RESULTS / "breakdown_cold.png")}
    (RESULTS / "breakdown_cold.png").unlink(missing_ok=True)
    for name, scene_file, frames in WORKLOADS:
        report["steady"][name] = steady(scene_file, frames)
        print(name, report["steady"][name], flush=True)
    print("cold", report["cold"])
    (RESULTS / "breakdown.json").write_text(json.dumps(report, indent=1) + "\n")
    keys = list(next(iter(report["steady"].values())))
    lines = ["# Where the time goes (`make bench-profile`, benchmarks/breakdown.py)", "",
             "Steady frames, median ms (host phases, then device stages from Vulkan timestamps):", "",
             "| | " + " | ".join(keys) + " |", "|---|" + "---|" * len(keys)]
    for name, row in report["steady"].items():
        lines.append(f"| {name} | " + " | ".join(str(row.get(key, "")) for key in keys) + " |")
    lines += ["", f"Cold start (W1 → PNG in a fresh process), median ms of {COLD_RUNS}:", "",
              "| phase | ms |", "|---|---|"]
    lines += [f"| {key} | {value} |" for key, value in report["cold"].items()]
    (RESULTS / "breakdown.md").write_text("\n".join(lines) + "\n")
    print(f"wrote {RESULTS / 'breakdown.md'}")


if __name__ == "__main__":
    main()
