"""Many small objects: loading a scene and its first and second frames.

    .venv/bin/python benchmarks/many_objects.py [--counts 1,100,10000,100000] [--runs 3]
                                                [--only fixed|auto] [--source DIR]
                                                [--profile COUNT:TESSELLATION]

Each run is a fresh process (nothing cached from the one before): it builds a
scene of COUNT small spheres at random positions in view (seeded; four
materials; 320 x 240) with scene_from_dict, creates a Renderer, then renders
the scene twice. Reported per count and tessellation (`[8, 4]` and `auto`):
the median over the runs of the load (scene_from_dict), the first render and
the second render of the same Scene, in seconds. ``--profile`` runs one such
first render under cProfile instead and prints the top functions. ``--source``
imports vkpipe from another copy of the repository (an older version, to compare).
"""
from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

CHILD = r"""
import json, sys, time
sys.path[:0] = [{source!r}, {root!r}]
from benchmarks.many_objects import scene_data
from vkpipe.renderer import Renderer
from vkpipe.scene import scene_from_dict

data = scene_data({count}, {tessellation!r})
start = time.perf_counter()
scene = scene_from_dict(data)
load = time.perf_counter() - start
with Renderer() as renderer:
    times = []
    for _ in range(2):
        start = time.perf_counter()
        renderer.render(scene)
        times.append(time.perf_counter() - start)
print(json.dumps({{"load": load, "first": times[0], "second": times[1]}}))
"""


def scene_data(count: int, tessellation) -> dict:
    """COUNT spheres of radius 0.03 inside the view of a camera at z = 4 (seeded)."""
    import numpy as np

    rng = np.random.default_rng(12345)
    z = rng.uniform(-2.0, 2.0, count)
    # Within 90 % of the half-height (fov 40°) and half-width at each depth.
    half = np.tan(np.radians(20.0)) * (4.0 - z) * 0.9
    x = rng.uniform(-1.0, 1.0, count) * half * 320 / 240
    y = rng.uniform(-1.0, 1.0, count) * half
    materials = {f"m{k}": {"kd": [0.2 + 0.2 * k, 0.5, 0.8 - 0.2 * k]} for k in range(4)}
    return {"image": {"width": 320, "height": 240}, "camera": {"eye": [0.0, 0.0, 4.0]},
            "material": materials,
            "object": [{"surface": "sphere", "radius": 0.03, "tessellation": tessellation,
                        "material": f"m{i % 4}", "translate": [float(x[i]), float(y[i]), float(z[i])]}
                       for i in range(count)]}


def run_once(count: int, tessellation, source: Path = ROOT) -> dict:
    code = CHILD.format(source=str(source), root=str(ROOT), count=count, tessellation=tessellation)
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True)
    return json.loads(result.stdout.strip().splitlines()[-1])


def profile(count: int, tessellation) -> None:
    import cProfile
    import pstats

    sys.path.insert(0, str(ROOT))
    from vkpipe.renderer import Renderer
    from vkpipe.scene import scene_from_dict

    scene = scene_from_dict(scene_data(count, tessellation))
    with Renderer() as renderer:
        profiler = cProfile.Profile()
        profiler.enable()
        renderer.render(scene)
        profiler.disable()
    pstats.Stats(profiler).sort_stats("cumulative").print_stats(30)
    pstats.Stats(profiler).sort_stats("tottime").print_stats(20)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--counts", default="1,100,10000,100000")
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--source", type=Path, default=ROOT, help="import vkpipe from this copy of the repository")
    parser.add_argument("--only", choices=("fixed", "auto"), help="one of the two tessellations")
    parser.add_argument("--profile", metavar="COUNT:TESSELLATION", help='e.g. 10000:auto or 10000:8x4')
    args = parser.parse_args()
    if args.profile:
        count, tessellation = args.profile.split(":")
        profile(int(count), "auto" if tessellation == "auto" else [int(k) for k in tessellation.split("x")])
        return
    print("| objects | tessellation | load s | first render s | second render s |")
    print("|---|---|---|---|---|")
    for count in (int(c) for c in args.counts.split(",")):
        for tessellation in ([8, 4], "auto"):
            if args.only and args.only != ("auto" if tessellation == "auto" else "fixed"):
                continue
            runs = [run_once(count, tessellation, args.source) for _ in range(args.runs)]
            medians = {key: statistics.median(r[key] for r in runs) for key in ("load", "first", "second")}
            label = "auto" if tessellation == "auto" else f"[{tessellation[0]}, {tessellation[1]}]"
            print(f"| {count:,} | {label} | {medians['load']:.3f} | {medians['first']:.3f} | "
                  f"{medians['second']:.3f} |", flush=True)


if __name__ == "__main__":
    main()
