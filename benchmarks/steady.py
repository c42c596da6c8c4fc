"""The steady-state frame path, one optimization at a time, on W1–W3.

    .venv/bin/python benchmarks/steady.py [--frames N]      (or: make bench-steady)

Each row renders the workload with one Renderer option switched off (or
another surface evaluation chosen) beside the default, in the same process,
frame-interleaved (default, variant, default, variant, …) so the machine's
load drifts equally over both; W3 builds each frame with scene_at, as
`vkpipe render --frames` does. Reported: median frame ms of each and their
ratio, and whether the two images are identical. Writes
benchmarks/results/steady.{md,json}.
"""
from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import numpy as np

from vkpipe.compare import compare_images

ROOT = Path(__file__).resolve().parent.parent
SCENES = ROOT / "benchmarks" / "scenes"
RESULTS = ROOT / "benchmarks" / "results"

# (workload, scene file, variant label, Renderer options of the variant)
VARIANTS = [
    ("W1", "w1_sphere.toml", "uniforms instead of folded constants", {"fold_constants": False}),
    ("W1", "w1_sphere.toml", "copy to a readback buffer (no in-place read)", {"direct_readback": False}),
    ("W2", "w2_heavy.toml", "no cluster culling", {"cluster_culling": False}),
    ("W2", "w2_heavy.toml", "uniforms instead of folded constants", {"fold_constants": False}),
    ("W3", "w3_flag.toml", "flag evaluated by a compute kernel", {"surface_evaluation": "compute"}),
    ("W3", "w3_flag.toml", "flag tessellated by numpy", {"surface_evaluation": "host"}),
    ("W3", "w3_flag.toml", "uniforms instead of folded constants", {"fold_constants": False}),
]
FRAMES = {"W1": 120, "W2": 16, "W3": 120}


def measure(scene_file: str, options: dict, frames: int) -> dict:
    import vkpipe
    from vkpipe.scene import scene_at

    scene = vkpipe.load_scene(SCENES / scene_file)
    frame_scene = (lambda k: scene_at(scene, k)) if scene.animation is not None else (lambda k: scene)
    from vkpipe.renderer import Renderer

    pair = {"default": Renderer(), "variant": Renderer(**options)}
    try:
        times = {name: [] for name in pair}
        images = {}
        for name, renderer in pair.items():       # warm-up: pipelines compiled, meshes made
            for k in range(3):
                renderer.render(frame_scene(k))
        for k in range(frames):
            order = list(pair.items()) if k % 2 else list(pair.items())[::-1]
            for name, renderer in order:
                start = time.perf_counter()
                images[name] = renderer.render(frame_scene(k))     # building the frame's scene counts
                times[name].append((time.perf_counter() - start) * 1e3)
        default, variant = (statistics.median(times[n]) for n in ("default", "variant"))
        return {"default_ms": round(default, 3), "variant_ms": round(variant, 3),
                "ratio": round(default / variant, 3),
                "identical": bool(np.array_equal(images["default"], images["variant"])),
                "max_difference": compare_images(images["default"], images["variant"], flip=False).max_diff}
    finally:
        for renderer in pair.values():
            renderer.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, help="frames per workload (default: W1/W3 120, W2 16)")
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args()
    rows = []
    for workload, scene_file, label, options in VARIANTS:
        result = measure(scene_file, options, args.frames or FRAMES[workload])
        rows.append({"workload": workload, "variant": label, "options": options, **result})
        print(f"{workload} {label}: default {result['default_ms']} ms, variant {result['variant_ms']} ms, "
              f"ratio {result['ratio']}, identical {result['identical']}", flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "steady.json").write_text(json.dumps(rows, indent=1) + "\n")
    lines = ["# Steady-state frame: each optimization against the default, same process, interleaved", "",
             "`make bench-steady` (benchmarks/steady.py). Median frame ms; ratio = default ÷ variant "
             "(< 1: the default is faster). Identical: the two images are equal byte for byte.", "",
             "| workload | variant | default ms | variant ms | ratio | images |", "|---|---|---|---|---|---|"]
    for row in rows:
        same = "identical" if row["identical"] else f"differ (max {row['max_difference']})"
        lines.append(f"| {row['workload']} | {row['variant']} | {row['default_ms']} | {row['variant_ms']} | "
                     f"{row['ratio']} | {same} |")
    (args.out / "steady.md").write_text("\n".join(lines) + "\n")
    print(f"wrote {args.out / 'steady.md'}")


if __name__ == "__main__":
    main()
