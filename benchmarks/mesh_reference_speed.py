"""How fast the exact reference ray-casts a triangle mesh: a 100,000-triangle torus
mesh (a 250 × 200 grid, written to a PLY file and loaded as ``surface = "mesh"``)
filling most of a 320 × 240 image, one ray per pixel.

    .venv/bin/python benchmarks/mesh_reference_speed.py [--repeats 3]

Reports the hierarchy's build (cold: the cache emptied first), the whole
reference image with a cold cache (build included) and with a warm one
(medians of the repeats), and the rays per second of the warm trace. Writes
benchmarks/results/mesh_reference.{md,json}.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results"
WIDTH, HEIGHT = 320, 240
GRID = (250, 200)              # 2 · 250 · 200 = 100,000 triangles

SCENE = f"""
[image]
width = {WIDTH}
height = {HEIGHT}
[camera]
eye = [0.0, -2.2, 2.2]
[[light]]
position = [3.0, -4.0, 5.0]
[[object]]
surface = "mesh"
file = "torus.ply"
normals = "smooth"
material = {{ kd = [0.8, 0.3, 0.2] }}
"""


def torus(m: int, n: int, R: float = 1.0, r: float = 0.45) -> tuple[np.ndarray, np.ndarray]:
    u, v = np.meshgrid(np.arange(m) / m, np.arange(n) / n, indexing="ij")
    a, b = 2 * np.pi * u, 2 * np.pi * v
    points = np.stack([(R + r * np.cos(b)) * np.cos(a), (R + r * np.cos(b)) * np.sin(a), r * np.sin(b)], -1)
    k = np.arange(m * n).reshape(m, n)
    k10, k01 = np.roll(k, -1, axis=0), np.roll(k, -1, axis=1)
    k11 = np.roll(k10, -1, axis=1)
    faces = np.concatenate([np.stack([k, k10, k11], -1).reshape(-1, 3), np.stack([k, k11, k01], -1).reshape(-1, 3)])
    return points.reshape(-1, 3), faces


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()

    import trimesh

    from vkpipe.reference import trace_scene
    from vkpipe.scene import parse_scene
    from vkpipe.shapes import mesh_reference

    folder = Path(tempfile.mkdtemp(prefix="mesh-reference-"))
    points, faces = torus(*GRID)
    trimesh.Trimesh(points, faces, process=False).export(folder / "torus.ply")
    scene = parse_scene(SCENE, base_dir=folder)
    shape = scene.objects[0].shape
    build, cold, warm = [], [], []
    coverage = 0.0
    for _ in range(args.repeats):
        mesh_reference._cache.clear()
        start = time.perf_counter()
        mesh_reference.build_bvh(shape.positions, shape.indices)
        build.append(time.perf_counter() - start)
        mesh_reference._cache.clear()
        cold.append(trace_scene(scene).seconds)
        result = trace_scene(scene)
        warm.append(result.seconds)
        coverage = float(result.coverage.mean())
    figures = {
        "triangles": shape.triangle_count, "image": [WIDTH, HEIGHT], "covered_fraction": round(coverage, 3),
        "repeats": args.repeats, "build_s": round(statistics.median(build), 3),
        "image_cold_s": round(statistics.median(cold), 3), "image_warm_s": round(statistics.median(warm), 3),
        "rays_per_s_warm": round(WIDTH * HEIGHT / statistics.median(warm)),
        "leaf_size": mesh_reference.LEAF_SIZE, "ray_chunk": mesh_reference.RAY_CHUNK,
        "cpus": os.cpu_count(), "load_average_1min_after": round(os.getloadavg()[0], 2),
    }
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "mesh_reference.json").write_text(json.dumps(figures, indent=2) + "\n")
    table = "\n".join([
        "# The exact reference on a triangle mesh",
        "",
        f"`benchmarks/mesh_reference_speed.py`: a {shape.triangle_count:,}-triangle torus mesh, "
        f"{WIDTH} × {HEIGHT}, one ray per pixel, {coverage:.0%} of the pixels covered; "
        f"medians of {args.repeats} runs.",
        "",
        "| what | seconds |",
        "|---|---|",
        f"| build the hierarchy | {figures['build_s']} |",
        f"| reference image, cold (build included) | {figures['image_cold_s']} |",
        f"| reference image, warm (hierarchy cached) | {figures['image_warm_s']} |",
        "",
        f"{figures['rays_per_s_warm']:,} rays per second warm, on {figures['cpus']} CPUs "
        f"(1-minute load average {figures['load_average_1min_after']} at the end: other work shared them).",
        "",
    ])
    (RESULTS / "mesh_reference.md").write_text(table)
    print(table)


if __name__ == "__main__":
    main()
