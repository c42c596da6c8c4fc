"""W3 with the flag written as a formula, by each evaluation path, against the built-in flag.

    .venv/bin/python benchmarks/formula_animation.py [--frames 120] [--rounds 3]

W3 (benchmarks/scenes/w3_flag.toml: the 200 × 100 flag, 640 × 480, phase = 0.1 · frame)
as it is, and with its object written as the seed's flag formula

    surface = "formula"
    r = ["W * u", "H * v", "D * sin(K * u + phase)"]
    constants = { W = 2.0, H = 1.2, D = 0.1, K = 10.0, phase = "0.1 * frame" }

Entries, each its own Renderer in this one process, frame-interleaved (every frame
renders on every entry, in an order that rotates frame by frame, so the machine's load
drifts equally over all):

- built-in flag, vertex shader (the renderer's default; the reference of the ratios);
- built-in flag, compute kernel (shaders_glsl/flag.comp);
- formula, generated compute kernel (vkpipe/formula_glsl.py, vkpipe/runtime_shaders.py;
  what the default renderer does with an animated formula when glslangValidator or a
  cached module is there);
- formula, numpy (``surface_evaluation="host"``; also what the default renderer does
  without a compiler);
- the same two for a diagonal wave, z = D sin(K (u + v/2) + phase): z depends on u and v
  together, so numpy cannot evaluate it on one row of the grid (a general formula).

A frame is what W3's frame is (benchmarks/README.md): ``scene_at(scene, frame)`` (the
frame's scene: expressions evaluated, shapes made) and ``Renderer.render``. Warm-up frames
1000 and on first (pipelines compiled, the kernel compiled or read from its cache, no free
mesh cache hits on the timed frames), then frames 0 … N − 1 timed. Reported per entry:
median wall ms per frame, median CPU ms per frame (user + system of the whole process,
the driver's threads included, over the frame call: far less disturbed by other load than
wall time), the scene_at share, and each ratio to the built-in flag's; whether the entry
really ran on its path (a formula's mesh written by a kernel or not); the largest
difference of its last image from the built-in flag's (levels of 255). Rounds: the
timed frames again, R times (the ratio per round shows the noise). Writes
benchmarks/results/formula.{md,json}.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
SCENE = ROOT / "benchmarks" / "scenes" / "w3_flag.toml"
RESULTS = ROOT / "benchmarks" / "results"
TARGET = 1.2              # the formula's frame time within 1.2 × the built-in flag's

FLAG_OBJECT = """surface = "flag"
W = 2.0
H = 1.2
D = 0.1
K = 10.0
phase = "0.1 * frame"
"""
FORMULA_OBJECT = """surface = "formula"
r = ["W * u", "H * v", "D * sin(K * u + phase)"]
constants = { W = 2.0, H = 1.2, D = 0.1, K = 10.0, phase = "0.1 * frame" }
"""
# The same flag with a diagonal wave: z depends on u and v together, so numpy evaluates
# it on the whole grid instead of on one row (what a general formula costs the host).
DIAGONAL_OBJECT = FORMULA_OBJECT.replace("D * sin(K * u + phase)", "D * sin(K * (u + 0.5 * v) + phase)")

# (label, which scene, Renderer options, the path it should run on)
ENTRIES = [
    ("built-in flag, vertex shader", "flag", {}, "vertex"),
    ("built-in flag, compute kernel", "flag", {"surface_evaluation": "compute"}, "compute"),
    ("formula, generated compute kernel", "formula", {}, "compute"),
    ("formula, numpy", "formula", {"surface_evaluation": "host"}, "host"),
    ("diagonal-wave formula, generated compute kernel", "diagonal", {}, "compute"),
    ("diagonal-wave formula, numpy", "diagonal", {"surface_evaluation": "host"}, "host"),
]


def scenes() -> dict:
    from vkpipe.scene import parse_scene

    text = SCENE.read_text()
    if FLAG_OBJECT not in text:
        raise SystemExit(f"{SCENE} no longer holds the flag this benchmark rewrites")
    return {"flag": parse_scene(text, base_dir=SCENE.parent),
            "formula": parse_scene(text.replace(FLAG_OBJECT, FORMULA_OBJECT), base_dir=SCENE.parent),
            "diagonal": parse_scene(text.replace(FLAG_OBJECT, DIAGONAL_OBJECT), base_dir=SCENE.parent)}


def path_taken(renderer) -> str:
    """The evaluation the entry's object really got on its last frame."""
    cache = renderer.mesh_cache
    mesh = cache.meshes[cache.object_meshes[0]]
    if mesh.evaluation is not None:
        return "compute"
    return "vertex" if mesh.vertex_source else "host"


def measure(frames: int, warmup: int, rounds: int) -> list[dict]:
    from vkpipe.renderer import Renderer
    from vkpipe.scene import scene_at

    sources = scenes()
    renderers = [Renderer(**options) for _, _, options, _ in ENTRIES]
    try:
        wall = [[] for _ in ENTRIES]
        cpu = [[] for _ in ENTRIES]
        build = [[] for _ in ENTRIES]
        last = [None] * len(ENTRIES)
        first_frame_ms = []
        for i, ((_, which, _, _), renderer) in enumerate(zip(ENTRIES, renderers)):
            start = time.perf_counter()
            renderer.render(scene_at(sources[which], 1000))
            first_frame_ms.append((time.perf_counter() - start) * 1e3)
        for k in range(1001, 1000 + warmup):
            for (_, which, _, _), renderer in zip(ENTRIES, renderers):
                renderer.render(scene_at(sources[which], k))
        for _ in range(rounds):
            for frame in range(frames):
                shift = frame % len(ENTRIES)
                for i in list(range(len(ENTRIES)))[shift:] + list(range(len(ENTRIES)))[:shift]:
                    which = ENTRIES[i][1]
                    c0, t0 = time.process_time(), time.perf_counter()
                    scene = scene_at(sources[which], frame)
                    t1 = time.perf_counter()
                    last[i] = renderers[i].render(scene)
                    t2, c1 = time.perf_counter(), time.process_time()
                    wall[i].append((t2 - t0) * 1e3)
                    build[i].append((t1 - t0) * 1e3)
                    cpu[i].append((c1 - c0) * 1e3)
        rows = []
        for i, (label, which, options, expected) in enumerate(ENTRIES):
            taken = path_taken(renderers[i])
            per_round = [statistics.median(wall[i][r * frames:(r + 1) * frames]) for r in range(rounds)]
            base_round = [statistics.median(wall[0][r * frames:(r + 1) * frames]) for r in range(rounds)]
            rows.append({"entry": label, "surface": which, "options": options, "expected_path": expected,
                         "path": taken, "frames": frames, "rounds": rounds,
                         "round_ratios": [round(a / b, 3) for a, b in zip(per_round, base_round)], "first_frame_ms": round(first_frame_ms[i], 2),
                         "frame_ms": round(statistics.median(wall[i]), 3),
                         "cpu_ms": round(statistics.median(cpu[i]), 3),
                         "scene_at_ms": round(statistics.median(build[i]), 3),
                         "min_ms": round(min(wall[i]), 3), "max_ms": round(max(wall[i]), 3),
                         "max_difference_from_builtin": int(np.abs(last[i].astype(int)
                                                                   - last[0].astype(int)).max()),
                         "frame_times_ms": [round(x, 3) for x in wall[i]]})
        return rows
    finally:
        for renderer in renderers:
            renderer.close()


def compile_times(source_scene) -> dict:
    """ms to compile the flag formula's kernel with an empty disk cache, and to read it back."""
    import tempfile

    from vkpipe import evaluation, runtime_shaders
    from vkpipe.scene import scene_at

    source = evaluation.formula_kernel_source(scene_at(source_scene, 0).objects[0].shape)
    saved = os.environ.get("VKPIPE_CACHE_DIR")
    with tempfile.TemporaryDirectory() as folder:
        os.environ["VKPIPE_CACHE_DIR"] = folder
        try:
            t0 = time.perf_counter()
            compiled = runtime_shaders.compile_glsl(source, "comp")
            t1 = time.perf_counter()
            cached = runtime_shaders.compile_glsl(source, "comp")
            t2 = time.perf_counter()
        finally:
            if saved is None:
                del os.environ["VKPIPE_CACHE_DIR"]
            else:
                os.environ["VKPIPE_CACHE_DIR"] = saved
    if compiled is None or cached != compiled:
        return {"compile_ms": None, "cached_ms": None}
    return {"compile_ms": round((t1 - t0) * 1e3, 1), "cached_ms": round((t2 - t1) * 1e3, 2)}


def environment() -> dict:
    try:
        revision = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                                  text=True, timeout=10).stdout.strip()
        dirty = bool(subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=ROOT,
                                    capture_output=True, text=True, timeout=10).stdout.strip())
    except (OSError, subprocess.SubprocessError):
        revision, dirty = "", False
    import shutil

    from vkpipe import runtime_shaders

    return {"date": datetime.now(timezone.utc).isoformat(timespec="seconds"), "revision": revision,
            "uncommitted_changes": dirty, "cpus": os.cpu_count(), "python": platform.python_version(),
            "machine": platform.machine(), "compiler": shutil.which(runtime_shaders.COMPILER)}


def report(rows: list[dict], env: dict, load: tuple) -> str:
    base = rows[0]
    lines = ["# W3 with the flag as a formula, by evaluation path", "",
             f"`benchmarks/formula_animation.py` run of {env['date']} (revision {env['revision']}"
             f"{', with uncommitted changes' if env['uncommitted_changes'] else ''}), "
             f"{env['cpus']} CPUs, Python {env['python']}; load average {load[0]} → {load[1]} "
             "(the machine is shared: compare the ratios of one run, not times across runs).", "",
             f"{base['rounds']} rounds of {base['frames']} timed frames (0 … {base['frames'] - 1}, after warm-up) "
             "per entry, all entries in one process, frame-interleaved in rotating order. Frame = scene_at + render, as W3's. "
             "Ratio = entry ÷ built-in flag (vertex shader), of the medians; the target for the formula is "
             f"≤ {TARGET}. CPU = user + system time of the process (all threads) over the frame. "
             "max level difference: the last frame's image against the built-in flag's (the diagonal wave "
             "is another surface).", "",
             "| entry | path run | frame ms (median) | ratio | per round | CPU ms / frame | CPU ratio | "
             "scene_at ms | first frame ms | max level difference |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for row in rows:
        ratio = row["frame_ms"] / base["frame_ms"]
        cpu_ratio = row["cpu_ms"] / base["cpu_ms"]
        mark = ""
        if row["surface"] != "flag":
            mark = " ✓" if ratio <= TARGET else " ✗"
        path = row["path"] if row["path"] == row["expected_path"] else f"{row['path']} (not {row['expected_path']})"
        lines.append(f"| {row['entry']} | {path} | {row['frame_ms']:.2f} ({row['min_ms']:.2f}–{row['max_ms']:.2f}) | "
                     f"{ratio:.2f}{mark} | {', '.join(f'{x:.2f}' for x in row['round_ratios'])} | {row['cpu_ms']:.2f} | {cpu_ratio:.2f} | {row['scene_at_ms']:.2f} | "
                     f"{row['first_frame_ms']:.0f} | {row['max_difference_from_builtin']} |")
    if env.get("compile_ms") is not None:
        lines += ["", f"The flag formula's kernel: compiled by glslangValidator in {env['compile_ms']} ms "
                  f"(once per machine: then read from the disk cache in {env['cached_ms']} ms)."]
    else:
        lines += ["", "No glslangValidator here: the formula's kernel could not be compiled."]
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=120, help="timed frames per entry (default 120)")
    parser.add_argument("--warmup", type=int, default=10, help="warm-up frames per entry (default 10)")
    parser.add_argument("--rounds", type=int, default=3, help="times the frames are timed (default 3)")
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args()
    before = tuple(round(x, 2) for x in os.getloadavg())
    rows = measure(args.frames, args.warmup, args.rounds)
    after = tuple(round(x, 2) for x in os.getloadavg())
    env = {**environment(), **compile_times(scenes()["formula"])}
    text = report(rows, env, (" ".join(map(str, before)), " ".join(map(str, after))))
    print(text)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "formula.json").write_text(json.dumps({"environment": env, "load_before": before,
                                                       "load_after": after, "entries": rows}, indent=1) + "\n")
    (args.out / "formula.md").write_text(text)
    print(f"wrote {args.out / 'formula.md'}")


if __name__ == "__main__":
    main()
