#!/usr/bin/env python3
"""Forward against deferred phong on the speed-against-accuracy chart.

    python benchmarks/path_accuracy.py [--quick] [--frames N] [SCENE.toml ...]

The accuracy sweep of ``vkpipe bench`` (vkpipe.tools.accuracy) restricted to
what separates the two shading paths: phong, 1 sample, every fixed [M, N] of
the diagonal series and of the 2-D grid and ``auto`` at every tolerance, each
rendered with ``[image] path = "forward"`` and with ``"deferred"`` on one warm
renderer and compared with the exact reference (5 × 5 rays per pixel; the
1-sample points are compared with the centre rays). Default scenes: the
sphere, torus and flag examples.

Writes benchmarks/results/path_accuracy/{NAME.csv, summary.md} and the charts
docs/images/accuracy/paths_NAME.png. The summary holds, per scene, the fewest
triangles that reach 0.5/255 mean error by each path (the Pareto front's
crossing of that level; target: ≥ 2× fewer with deferred), both paths' errors
at the same [M, N], and the proof table of auto for both.
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
DEFAULT_SCENES = ("sphere", "torus", "flag")
OUT = HERE / "results" / "path_accuracy"
IMAGES = ROOT / "docs" / "images" / "accuracy"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("scenes", nargs="*", help="scene files (default: examples/{sphere,torus,flag}.toml)")
    parser.add_argument("--quick", action="store_true", help="the sweep's quick points (a smoke run)")
    parser.add_argument("--frames", type=int, default=5, help="timed frames per fixed/auto point (default 5)")
    parser.add_argument("--out", type=Path, default=OUT)
    parser.add_argument("--images", type=Path, default=IMAGES, help="folder of the charts")
    args = parser.parse_args()

    from vkpipe.renderer import Renderer
    from vkpipe.scene import load_scene
    from vkpipe.tools.accuracy import (PATHS, SweepConfig, proof, proof_markdown, reach_markdown,
                                       same_tessellation, same_tessellation_markdown, sweep,
                                       triangles_to_reach, write_chart, write_csv)

    paths = [Path(p) for p in args.scenes] or [ROOT / "examples" / f"{n}.toml" for n in DEFAULT_SCENES]
    config = SweepConfig.quick(args.frames) if args.quick else SweepConfig.full(args.frames)
    config = dataclasses.replace(config, shadings=("phong",), samples=(1,), paths=PATHS, flip=False)
    args.out.mkdir(parents=True, exist_ok=True)
    args.images.mkdir(parents=True, exist_ok=True)
    rows: list[dict] = []
    started = time.perf_counter()
    with Renderer() as renderer:
        device = renderer.device_name
        for path in paths:
            name = path.stem
            scene = load_scene(path)
            t0 = time.perf_counter()
            scene_rows = sweep(scene, renderer, config, name=name)
            print(f"{name}: {len(scene_rows)} points in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
            write_csv(scene_rows, args.out / f"{name}.csv")
            image = scene.image
            write_chart(scene_rows, args.images / f"paths_{name}.png",
                        title=f"{name}: phong by the forward and the deferred path, {image.width}x{image.height}, "
                              f"{device}")
            rows += scene_rows
        messages = list(renderer.validation_messages)
    reach, same = triangles_to_reach(rows), same_tessellation(rows)
    text = [f"# Forward against deferred phong: {', '.join(p.stem for p in paths)}\n\n",
            f"Device: {device}. {'Quick' if args.quick else 'Full'} sweep points, phong, 1 sample, each by "
            f"both paths; {args.frames} timed frames per fixed or auto point; reference "
            f"{config.supersample}x{config.supersample} rays per pixel (1-sample points against the centre "
            f"rays). Whole run {time.perf_counter() - started:.0f} s.\n\n",
            "## Triangles to reach 0.5/255 mean error\n\n"
            "The fewest triangles of any fixed [M, N] (diagonal series and 2-D grid) whose mean error "
            "against the exact reference is at most 0.5 levels, by each path (target: forward ÷ deferred "
            "≥ 2).\n\n", reach_markdown(reach),
            "\n## The same tessellation by both paths\n\n", same_tessellation_markdown(same),
            "\n## Auto against the cheapest fixed grid, by path\n\n", proof_markdown(proof(rows))]
    (args.out / "summary.md").write_text("".join(text))
    print("".join(text))
    print(f"wrote {args.out}/*.csv, {args.out / 'summary.md'}, {args.images}/paths_*.png", file=sys.stderr)
    if messages:
        print(f"{len(messages)} Vulkan validation message(s)", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
