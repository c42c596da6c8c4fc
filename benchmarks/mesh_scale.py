"""A 1,000,000-triangle mesh file: its first frame, and its steady frame beside
the built-in surface with the same triangle count.

    .venv/bin/python benchmarks/mesh_scale.py [--m 1000 --n 500] [--frames 15] [--cold 3]

The mesh is a torus (R = 1, r = 0.4) on an m × n grid with the seams shared
(m·n vertices, 2·m·n triangles, watertight, so culled "back" by default),
written by numpy as a binary PLY with vertex normals, in a temporary folder.

(a) First frame: a fresh process loads the PLY (trimesh) and renders its
    first frame to a PNG, wall time from spawn to exit: the CLI
    (`vkpipe render scene.toml -o out.png`) and the API (`Renderer().render(path)`
    in `python -c`), alternated, `--cold` times each. The API run also reports
    its phases (imports, load, first render and the render's own stats).
(b) Steady frame: the mesh scene and the built-in torus [m, n] (2·m·n
    triangles, same camera, light and material), each in its own Renderer,
    frames interleaved (mesh, surface, surface, mesh, ...) after warm-up frames
    (the second frame builds the cluster bounds); medians of --frames frames.

Writes benchmarks/results/mesh.{md,json}.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results"
R, r = 1.0, 0.4
SCENE = """\
[image]
width = {width}
height = {height}

[camera]
eye = [0.0, 2.2, 3.0]
lookat = [0.0, 0.0, 0.0]
vup = [0.0, 1.0, 0.0]
fov = 40.0

[[light]]
position = [3.0, 4.0, 5.0]

[material.w]
kd = [0.8, 0.3, 0.2]
ks = [0.5, 0.5, 0.5]
ka = [0.2, 0.2, 0.2]
shininess = 50.0

[[object]]
{shape}
material = "w"
rotate = {{ axis = [1.0, 0.0, 0.0], angle = -60.0 }}
"""
MESH = 'surface = "mesh"\nfile = "torus.ply"\nnormals = "file"'
SURFACE = 'surface = "torus"\nR = {R}\nr = {r}\ntessellation = [{m}, {n}]'

API_CODE = """\
import json, sys, time
t0 = time.perf_counter()
import vkpipe
from vkpipe.imageio import write_png
from vkpipe.renderer import Renderer
from vkpipe.scene import load_scene
t1 = time.perf_counter()
scene = load_scene(sys.argv[1])
t2 = time.perf_counter()
with Renderer() as renderer:
    t3 = time.perf_counter()
    stats = {}
    image = renderer.render(scene, stats=stats)
    t4 = time.perf_counter()
    write_png(sys.argv[2], image)
    t5 = time.perf_counter()
print(json.dumps({"import_s": t1 - t0, "load_s": t2 - t1, "renderer_s": t3 - t2, "render_s": t4 - t3,
                  "png_s": t5 - t4, "stats": {k: v for k, v in stats.items() if k != "objects"},
                  "object": stats["objects"][0]}))
"""


def write_torus_ply(path: Path, m: int, n: int) -> tuple[int, int]:
    """A torus on an m × n grid, seams shared, as a binary little-endian PLY with
    normals; returns (vertices, triangles). Winding: (r_u × r_v) outward."""
    u = np.arange(m) / m
    v = np.arange(n) / n
    a, b = np.meshgrid(2 * np.pi * u, 2 * np.pi * v)          # (n, m): vertex j·m + i
    a, b = a.ravel(), b.ravel()
    rho = R + r * np.cos(b)
    vertices = np.empty(m * n, [("p", "<f4", 3), ("n", "<f4", 3)])
    vertices["p"] = np.stack([rho * np.cos(a), rho * np.sin(a), r * np.sin(b)], axis=1)
    vertices["n"] = np.stack([np.cos(b) * np.cos(a), np.cos(b) * np.sin(a), np.sin(b)], axis=1)
    i, j = np.meshgrid(np.arange(m), np.arange(n))
    i, j = i.ravel(), j.ravel()
    k00, k10 = j * m + i, j * m + (i + 1) % m
    k01, k11 = ((j + 1) % n) * m + i, ((j + 1) % n) * m + (i + 1) % m
    faces = np.empty(2 * m * n, [("count", "u1"), ("index", "<i4", 3)])
    faces["count"] = 3
    faces["index"][0::2] = np.stack([k00, k10, k11], axis=1)
    faces["index"][1::2] = np.stack([k00, k11, k01], axis=1)
    header = (f"ply\nformat binary_little_endian 1.0\nelement vertex {m * n}\n"
              + "".join(f"property float {c}\n" for c in ("x", "y", "z", "nx", "ny", "nz"))
              + f"element face {2 * m * n}\nproperty list uchar int vertex_indices\nend_header\n")
    with open(path, "wb") as out:
        out.write(header.encode("ascii"))
        out.write(vertices.tobytes())
        out.write(faces.tobytes())
    return m * n, 2 * m * n


def fresh_process(command: list[str]) -> tuple[float, str]:
    env = dict(os.environ)
    env.pop("VKPIPE_VALIDATION", None)
    start = time.perf_counter()
    done = subprocess.run(command, capture_output=True, text=True, env=env, cwd=ROOT)
    wall = time.perf_counter() - start
    if done.returncode != 0:
        raise SystemExit(f"{command[:3]} failed ({done.returncode}):\n{done.stderr}")
    return wall, done.stdout


def first_frames(folder: Path, repeats: int) -> dict:
    scene = folder / "mesh.toml"
    cli = [sys.executable, "-m", "vkpipe", "render", str(scene), "-o", str(folder / "cli.png")]
    api = [sys.executable, "-c", API_CODE, str(scene), str(folder / "api.png")]
    walls: dict[str, list[float]] = {"cli": [], "api": []}
    phases = []
    for k in range(repeats):
        for name, command in ((("cli", cli), ("api", api)) if k % 2 == 0 else (("api", api), ("cli", cli))):
            wall, out = fresh_process(command)
            walls[name].append(round(wall, 3))
            if name == "api":
                phases.append(json.loads(out))
    return {"wall_s": walls, "median_s": {name: round(statistics.median(w), 3) for name, w in walls.items()},
            "api_phases": phases}


def steady(folder: Path, frames: int, warmup: int) -> dict:
    from vkpipe.renderer import Renderer
    from vkpipe.scene import load_scene

    scenes = {"mesh": load_scene(folder / "mesh.toml"), "surface": load_scene(folder / "surface.toml")}
    renderers = {name: Renderer() for name in scenes}
    try:
        times: dict[str, list[float]] = {name: [] for name in scenes}
        cpu_times: dict[str, list[float]] = {name: [] for name in scenes}
        stats: dict[str, dict] = {}
        images = {}
        for name in scenes:
            for _ in range(warmup):
                renderers[name].render(scenes[name])
        for k in range(frames):
            order = list(scenes) if k % 2 == 0 else list(scenes)[::-1]
            for name in order:
                frame_stats: dict = {}
                start, cpu = time.perf_counter(), time.process_time()
                images[name] = renderers[name].render(scenes[name], stats=frame_stats)
                times[name].append((time.perf_counter() - start) * 1e3)
                # The process's CPU time, lavapipe's threads included (the other renderer is idle).
                cpu_times[name].append((time.process_time() - cpu) * 1e3)
                stats[name] = frame_stats
    finally:
        for renderer in renderers.values():
            renderer.close()
    medians = {name: round(statistics.median(t), 2) for name, t in times.items()}
    cpu = {name: round(statistics.median(t), 2) for name, t in cpu_times.items()}
    diff = np.abs(images["mesh"].astype(np.int16) - images["surface"].astype(np.int16))
    return {"frames": frames, "warmup": warmup, "frame_ms": {n: [round(t, 2) for t in ts] for n, ts in times.items()},
            "median_ms": medians, "ratio_mesh_over_surface": round(medians["mesh"] / medians["surface"], 3),
            "cpu_ms": {n: [round(t, 2) for t in ts] for n, ts in cpu_times.items()}, "median_cpu_ms": cpu,
            "cpu_ratio_mesh_over_surface": round(cpu["mesh"] / cpu["surface"], 3),
            "objects": {name: s["objects"][0] for name, s in stats.items()},
            "gpu_ms": {name: s["gpu_ms"] for name, s in stats.items()},
            "image_max_diff": int(diff.max()), "image_pixels_differing": int((diff > 0).any(axis=-1).sum())}


def report(result: dict) -> str:
    a, b = result["first_frame"], result["steady"]
    phases = a["api_phases"]
    med = lambda key: round(statistics.median(p[key] for p in phases), 3)
    stat = lambda key: round(statistics.median(p["stats"][key] for p in phases), 1)
    lines = [
        "# A 1,000,000-triangle mesh file: first frame and steady frame",
        "",
        f"`.venv/bin/python benchmarks/mesh_scale.py` (benchmarks/mesh_scale.py). {result['machine']}",
        "",
        f"Mesh: a torus R = {R}, r = {r} on a {result['m']} × {result['n']} grid, seams shared: "
        f"{result['vertices']:,} vertices, {result['triangles']:,} triangles, binary PLY with normals "
        f"({result['ply_bytes'] / 2 ** 20:.1f} MiB). Image {result['width']} × {result['height']}, "
        "Blinn-Phong, cull back (the mesh is closed).",
        "",
        "## (a) First frame, fresh process (target ≤ 3 s)",
        "",
        "| entry | runs (s) | median (s) |",
        "|---|---|---|",
        f"| CLI `vkpipe render mesh.toml -o out.png` | {', '.join(map(str, a['wall_s']['cli']))} | "
        f"**{a['median_s']['cli']}** |",
        f"| API `Renderer().render(load_scene(path))` + PNG | {', '.join(map(str, a['wall_s']['api']))} | "
        f"**{a['median_s']['api']}** |",
        "",
        f"API phases (medians, s): imports {med('import_s')}, load_scene (trimesh reads the PLY, the mesh is "
        f"checked) {med('load_s')}, Renderer() {med('renderer_s')}, first render {med('render_s')}, "
        f"PNG {med('png_s')}. Inside the render (ms): spatial cluster order {stat('tessellate_ms')}, "
        f"buffer writes {stat('upload_ms')}, prepare {stat('prepare_ms')}, wait (device) {stat('wait_ms')}.",
        "",
        f"## (b) Steady frame: mesh vs the built-in torus [{result['m']}, {result['n']}] (target ≤ 1.2×)",
        "",
        f"Each scene in its own Renderer, frames interleaved, {b['warmup']} warm-up frames each, "
        f"median of {b['frames']}.",
        "",
        "| scene | median frame (ms) | median CPU per frame (ms, all threads) | device (ms, last frame) "
        "| triangles | drawn after cluster culling |",
        "|---|---|---|---|---|---|",
    ]
    for name, label in (("mesh", "mesh (PLY)"), ("surface", "built-in torus")):
        obj = b["objects"][name]
        lines.append(f"| {label} | {b['median_ms'][name]} | {b['median_cpu_ms'][name]} | {b['gpu_ms'][name]} | "
                     f"{obj['triangles']:,} | {obj.get('triangles_drawn', obj['triangles']):,} |")
    lines += ["", f"Ratio mesh ÷ built-in: **{b['ratio_mesh_over_surface']}** (frame time), "
              f"{b['cpu_ratio_mesh_over_surface']} (CPU time). Images: max difference "
              f"{b['image_max_diff']} levels, {b['image_pixels_differing']} pixels differ (the same triangles; only "
              "the seams are stored differently: the built-in grid has (m+1)(n+1) vertices, the mesh m·n).", ""]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--m", type=int, default=1000)
    parser.add_argument("--n", type=int, default=500)
    parser.add_argument("--width", type=int, default=1024)
    parser.add_argument("--height", type=int, default=768)
    parser.add_argument("--frames", type=int, default=15)
    parser.add_argument("--warmup", type=int, default=3)
    parser.add_argument("--cold", type=int, default=3, help="fresh processes per entry for the first frame")
    parser.add_argument("--no-write", action="store_true", help="print, do not write benchmarks/results")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="vkpipe-mesh-") as name:
        folder = Path(name)
        vertices, triangles = write_torus_ply(folder / "torus.ply", args.m, args.n)
        size = {"width": args.width, "height": args.height}
        (folder / "mesh.toml").write_text(SCENE.format(shape=MESH, **size))
        (folder / "surface.toml").write_text(SCENE.format(shape=SURFACE.format(R=R, r=r, m=args.m, n=args.n), **size))
        print(f"{triangles:,} triangles written; first frames ...", file=sys.stderr)
        first = first_frames(folder, args.cold)
        print(json.dumps(first["median_s"]), "; steady frames ...", file=sys.stderr)
        result = {"m": args.m, "n": args.n, "vertices": vertices, "triangles": triangles,
                  "ply_bytes": (folder / "torus.ply").stat().st_size, **size,
                  "machine": (f"{platform.machine()}, {os.cpu_count()} cores, lavapipe; measured while other "
                              "work ran on the machine (load average "
                              f"{', '.join(f'{x:.1f}' for x in os.getloadavg())} at the start)"),
                  "first_frame": first, "steady": steady(folder, args.frames, args.warmup)}
    text = report(result)
    print(text)
    if not args.no_write:
        RESULTS.mkdir(exist_ok=True)
        (RESULTS / "mesh.json").write_text(json.dumps(result, indent=1) + "\n")
        (RESULTS / "mesh.md").write_text(text)


if __name__ == "__main__":
    main()
