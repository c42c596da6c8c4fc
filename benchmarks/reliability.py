"""Reliability figures: the memory and time of the inputs that used to exhaust the machine.

    .venv/bin/python benchmarks/reliability.py [--quick] [--cases a,b,c,d,e]   (or: make bench-reliability)

Every measurement runs in a fresh Python process (``--worker``) that reads its
own /proc/self/status (VmRSS: resident now; VmHWM: the peak) and prints one
JSON line; each process has a timeout, and a case that fails, is refused or
times out is reported as such with its message. The cases (docs/reliability.md
explains the guarantees behind them):

  a  peak RSS of a 96x72 render of one `auto` sphere at tolerance 1e-9, and at fov 1e-7
  b  RSS of one Renderer: before, after a [4096, 2048] sphere, after later small
     renders, after close()
  c  load time and first-frame time of 1, 100, 10k, 100k small objects (median of
     3 processes, after one untimed process that warms the pipeline cache)
  d  peak RSS of the exact reference at large sizes: streamed to a PNG
     (vkpipe.reference.write_reference_png), and through `vkpipe render --reference`
  e  RSS sampled while a long animation is written: a GIF of 40,000 small frames, and
     at 160x120 a GIF (streamed), numbered PNGs,
     MP4 (when imageio-ffmpeg is installed), and for comparison the same frames
     held in a list and saved by Pillow at the end (how GIFs were written before)

Writes benchmarks/results/reliability.{json,md}.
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

from reliability_report import markdown   # beside this script

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results"


# -- worker side: one measurement per process -----------------------------------------------

def memory() -> dict:
    """VmRSS and VmHWM of this process in MiB."""
    values = {}
    with open("/proc/self/status") as status:
        for line in status:
            key, _, rest = line.partition(":")
            if key in ("VmRSS", "VmHWM"):
                values[key] = round(int(rest.split()[0]) / 1024, 1)
    return {"rss_mib": values["VmRSS"], "peak_mib": values["VmHWM"]}


def _sphere_scene(width: int, height: int, *, tessellation, tolerance: float = 0.5, fov: float = 40.0):
    from vkpipe.scene import scene_from_dict

    return scene_from_dict({"image": {"width": width, "height": height, "tolerance": tolerance},
                            "camera": {"eye": [0.0, 0.0, 4.0], "fov": fov},
                            "object": [{"surface": "sphere", "tessellation": tessellation}]})


def work_auto(tolerance: float, fov: float) -> dict:
    from vkpipe.renderer import Renderer

    start = time.perf_counter()
    scene = _sphere_scene(96, 72, tessellation="auto", tolerance=tolerance, fov=fov)
    loaded = time.perf_counter()
    stats: dict = {}
    with Renderer() as renderer:
        renderer.render(scene, stats=stats)
        rendered = time.perf_counter()
        during = memory()
    objects = stats.get("objects") or [{}]
    return {"load_s": round(loaded - start, 3), "render_s": round(rendered - loaded, 3),
            "triangles": stats.get("triangles"),
            "grid": [objects[0].get("m"), objects[0].get("n")], "reason": objects[0].get("reason"),
            "peak_mib": during["peak_mib"], "rss_after_close_mib": memory()["rss_mib"]}


def work_release() -> dict:
    import gc

    from vkpipe.renderer import Renderer

    small = _sphere_scene(256, 256, tessellation=[32, 16])
    others = [_sphere_scene(256, 256, tessellation=[24 + 2 * k, 12 + k]) for k in range(12)]
    big = _sphere_scene(256, 256, tessellation=[4096, 2048])
    figures = {"baseline_mib": memory()["rss_mib"]}
    renderer = Renderer()
    renderer.render(small)
    figures["before_mib"] = memory()["rss_mib"]
    start = time.perf_counter()
    renderer.render(big)
    figures["big_render_s"] = round(time.perf_counter() - start, 3)
    figures["after_big_mib"] = memory()["rss_mib"]
    figures["peak_mib"] = memory()["peak_mib"]
    for scene in others:
        renderer.render(scene)
    renderer.render(small)
    figures["after_small_renders_mib"] = memory()["rss_mib"]
    renderer.close()
    del renderer
    gc.collect()
    figures["after_close_mib"] = memory()["rss_mib"]
    figures["close_minus_before_mib"] = round(figures["after_close_mib"] - figures["before_mib"], 1)
    figures["small_minus_before_mib"] = round(figures["after_small_renders_mib"] - figures["before_mib"], 1)
    return figures


def many_objects_toml(count: int) -> str:
    """``count`` small spheres ([8, 4]: 64 triangles each) on a square grid filling the view."""
    side = max(1, int(count ** 0.5 + 0.999999))
    spacing = 3.0 / side
    radius = 0.4 * spacing
    lines = ["[image]", "width = 512", "height = 512", "", "[camera]", "eye = [0.0, 0.0, 4.0]", "fov = 50.0",
             "", "[[light]]", "position = [4.0, 4.0, 6.0]", ""]
    for k in range(count):
        x = (k % side + 0.5) * spacing - 1.5
        y = (k // side + 0.5) * spacing - 1.5
        lines += ["[[object]]", 'surface = "sphere"', f"radius = {radius:.6g}", "tessellation = [8, 4]",
                  f"translate = [{x:.6g}, {y:.6g}, 0.0]", ""]
    return "\n".join(lines)


def work_objects(count: int, path: str) -> dict:
    start = time.perf_counter()
    import numpy as np

    import vkpipe
    from vkpipe.renderer import Renderer

    imported = time.perf_counter()
    scene = vkpipe.load_scene(path)
    loaded = time.perf_counter()
    with Renderer() as renderer:
        created = time.perf_counter()
        image = renderer.render(scene)
        rendered = time.perf_counter()
        peak = memory()["peak_mib"]
    return {"objects": len(scene.objects), "import_s": round(imported - start, 3),
            "load_s": round(loaded - imported, 3), "renderer_s": round(created - loaded, 3),
            "first_frame_s": round(rendered - created, 3),
            "load_plus_first_frame_s": round(loaded - imported + rendered - created, 3),
            "covered_fraction": round(float(np.any(image > 0, axis=2).mean()), 3), "peak_mib": peak}


def _reference_scene_text(size: int, radius: float) -> str:
    """The reference cases' scene: one torus of major radius ``radius``."""
    return f"""[image]
width = {size}
height = {size}
[camera]
eye = [0.0, 0.0, 4.0]
[[light]]
position = [4.0, 4.0, 6.0]
[[object]]
surface = "torus"
R = {radius}
r = {0.4 * radius}
rotate = {{ axis = [1.0, 0.0, 0.0], angle = 60.0 }}
"""


def _reference_scene(size: int, radius: float):
    from vkpipe.scene import parse_scene

    return parse_scene(_reference_scene_text(size, radius))


def work_reference(size: int, radius: float, out: str) -> dict:
    from vkpipe.reference import TILE, write_reference_png

    scene = _reference_scene(size, radius)
    start = time.perf_counter()
    write_reference_png(scene, out)
    seconds = time.perf_counter() - start
    figures = {"seconds": round(seconds, 2), "tile": TILE, "png_mib": round(os.path.getsize(out) / 2**20, 2),
               **memory()}
    os.unlink(out)
    return figures


def work_reference_cli(size: int, radius: float, out: str) -> dict:
    """`vkpipe render --reference` in this process, on the same scene as work_reference."""
    from vkpipe.cli import main

    scene = Path(out).with_suffix(".toml")
    scene.write_text(_reference_scene_text(size, radius))
    start = time.perf_counter()
    code = main(["render", str(scene), "--reference", "-o", out])
    seconds = time.perf_counter() - start
    figures = {"exit_code": code, "seconds": round(seconds, 2), **memory()}
    scene.unlink()
    if os.path.exists(out):
        os.unlink(out)
    return figures


ANIMATED = """[image]
width = 160
height = 120
[camera]
eye = [0.0, 0.0, 4.0]
[[light]]
position = [4.0, 4.0, 6.0]
[[object]]
surface = "torus"
tessellation = [48, 16]
rotate = { axis = [1.0, 1.0, 0.0], angle = "3 * frame" }
[[object]]
surface = "flag"
tessellation = [40, 10]
phase = "0.2 * frame"
translate = [-1.0, -1.4, -0.5]
"""


class _Sampling:
    """A Renderer that records this process's RSS at the given frame counts."""

    def __init__(self, renderer, at: set[int]) -> None:
        self.renderer, self.at, self.count, self.samples = renderer, at, 0, []

    def render(self, scene, **options):
        image = self.renderer.render(scene, **options)
        self.count += 1
        if self.count in self.at:
            self.samples.append({"frames": self.count, **memory()})
        return image


def work_animation(kind: str, frames: int, folder: str, width: int = 160, height: int = 120) -> dict:
    import numpy as np

    from vkpipe.animation import render_animation
    from vkpipe.renderer import Renderer
    from vkpipe.scene import parse_scene, scene_at

    scene = parse_scene(ANIMATED.replace("width = 160", f"width = {width}").replace("height = 120", f"height = {height}"))
    at = {1, 10} | {int(frames * f) for f in (0.1, 0.2, 0.4, 0.6, 0.8, 1.0)}
    start = time.perf_counter()
    with Renderer() as real:
        renderer = _Sampling(real, at)
        if kind == "gif-pillow-list":            # the frames in a list, saved at the end
            from PIL import Image

            pictures = [Image.fromarray(np.ascontiguousarray(renderer.render(scene_at(scene, k))[..., :3]))
                        for k in range(frames)]
            pictures[0].save(os.path.join(folder, "a.gif"), save_all=True, append_images=pictures[1:],
                             duration=33, loop=0)
            del pictures
        else:
            output = {"gif": "a.gif", "png": "f_######.png", "mp4": "a.mp4"}[kind]
            render_animation(renderer, scene, os.path.join(folder, output), range(frames), progress=False)
        end = memory()
    seconds = time.perf_counter() - start
    import resource

    children = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024     # ffmpeg, for an MP4
    samples = renderer.samples
    growth = round(samples[-1]["rss_mib"] - samples[1]["rss_mib"], 1) if len(samples) > 1 else None
    at_40 = next((s["rss_mib"] for s in samples if s["frames"] == int(frames * 0.4)), None)
    late_growth = round(samples[-1]["rss_mib"] - at_40, 1) if at_40 is not None else None
    return {"frames": frames, "size": [width, height], "seconds": round(seconds, 2), "ms_per_frame": round(1e3 * seconds / frames, 2),
            "samples": samples, "rss_growth_after_frame_10_mib": growth,
            "rss_growth_last_60_percent_mib": late_growth, "peak_mib": end["peak_mib"],
            "child_peak_mib": round(children, 1) if children else None}


WORKERS = {"auto": work_auto, "release": work_release, "objects": work_objects, "reference": work_reference,
           "reference-cli": work_reference_cli, "animation": work_animation}


# -- driver side ------------------------------------------------------------------------------

def run_worker(name: str, timeout: float, **arguments) -> dict:
    """One measurement in a fresh process; {"status": "ok", ...} or why not."""
    env = dict(os.environ)
    env.setdefault("OPENBLAS_NUM_THREADS", "1")
    env.pop("VKPIPE_VALIDATION", None)          # the validation layer's own memory is not vkpipe's
    command = [sys.executable, str(Path(__file__).resolve()), "--worker", name, json.dumps(arguments)]
    start = time.perf_counter()
    try:
        done = subprocess.run(command, capture_output=True, text=True, timeout=timeout, env=env, cwd=ROOT)
    except subprocess.TimeoutExpired:
        return {"status": "timeout", "timeout_s": timeout}
    wall = round(time.perf_counter() - start, 2)
    for line in done.stdout.splitlines():
        if line.startswith("RESULT "):
            result = json.loads(line[len("RESULT "):])
            if "refused" in result:
                return {"status": "refused", "message": result["refused"], "process_s": wall}
            return {"status": "ok", "process_s": wall, **result}
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    return {"status": "refused" if done.returncode == 2 else "failed", "returncode": done.returncode,
            "message": lines[-1] if lines else "", "process_s": wall}


def _progress(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def case_a(quick: bool) -> list[dict]:
    rows = []
    for label, tolerance, fov in (("tolerance 1e-9", 1e-9, 40.0), ("fov 1e-7", 0.5, 1e-7)):
        result = run_worker("auto", 300, tolerance=tolerance, fov=fov)
        rows.append({"case": label, "tolerance": tolerance, "fov": fov, **result})
        _progress(f"a {label}: {result}")
    return rows


def case_b(quick: bool) -> list[dict]:
    result = run_worker("release", 300)
    _progress(f"b: {result}")
    return [result]


def case_c(quick: bool) -> list[dict]:
    counts = [1, 100, 10_000] if quick else [1, 100, 10_000, 100_000]
    runs = 1 if quick else 3
    rows = []
    with tempfile.TemporaryDirectory(prefix="vkpipe-reliability-") as folder:
        for count in counts:
            path = Path(folder) / f"objects_{count}.toml"
            path.write_text(many_objects_toml(count))
            timeout = 120 if count <= 10_000 else 480
            warm = run_worker("objects", timeout, count=count, path=str(path))      # fills the pipeline cache
            results = [warm] if warm["status"] != "ok" else [run_worker("objects", timeout, count=count, path=str(path))
                                                              for _ in range(runs)]
            ok = [r for r in results if r["status"] == "ok"]
            row = {"objects": count, "runs": len(ok), "scene_bytes": path.stat().st_size}
            if ok:
                for key in ("load_s", "renderer_s", "first_frame_s", "load_plus_first_frame_s", "peak_mib",
                            "process_s"):
                    row[key] = round(statistics.median(r[key] for r in ok), 3)
                row["covered_fraction"] = ok[0]["covered_fraction"]
                row["status"] = "ok"
            else:
                row.update({"status": results[0]["status"], "message": results[0].get("message", "")})
            rows.append(row)
            _progress(f"c {count}: {row}")
    return rows


def case_d(quick: bool) -> list[dict]:
    # (size, torus radius, the API or the CLI, timeout); R = 0.05 keeps 16384² to a minute.
    plan = [(1024, 1.0, "reference", 300), (4096, 1.0, "reference", 600), (4096, 1.0, "reference-cli", 600),
            (16384, 0.05, "reference", 600), (16384, 0.05, "reference-cli", 600), (1024, 1.0, "reference-cli", 300)]
    if quick:
        plan = [(1024, 1.0, "reference", 300), (1024, 1.0, "reference-cli", 300), (4096, 0.05, "reference", 300)]
    rows = []
    with tempfile.TemporaryDirectory(prefix="vkpipe-reliability-") as folder:
        for size, radius, worker, timeout in plan:
            result = run_worker(worker, timeout, size=size, radius=radius, out=str(Path(folder) / f"ref{size}.png"))
            row = {"size": size, "torus_R": radius,
                   "path": "write_reference_png" if worker == "reference" else "vkpipe render --reference",
                   **result}
            rows.append(row)
            _progress(f"d {size} {worker}: {result}")
    return rows


def case_e(quick: bool) -> list[dict]:
    frames = 300 if quick else 3000
    rows = []
    # Many small frames first: the GIF of the brief's question, long enough to pass the
    # renderer's cache of surface parameters (4,096 entries), which the others share.
    plan = [("gif", 2000 if quick else 40_000, 32, 24)]
    try:
        import imageio_ffmpeg  # noqa: F401
        kinds = ["gif", "png", "mp4", "gif-pillow-list"]
    except ImportError:
        kinds = ["gif", "png", "gif-pillow-list"]
        rows.append({"kind": "mp4", "status": "skipped", "message": "imageio-ffmpeg is not installed"})
    plan += [(kind, frames, 160, 120) for kind in kinds]
    for kind, count, width, height in plan:
        with tempfile.TemporaryDirectory(prefix="vkpipe-reliability-") as folder:
            result = run_worker("animation", 600, kind=kind, frames=count, folder=folder, width=width, height=height)
            size = sum(p.stat().st_size for p in Path(folder).iterdir())
        rows.append({"kind": kind, "output_mib": round(size / 2**20, 2), **result})
        _progress(f"e {kind}: {({k: v for k, v in result.items() if k != 'samples'})}")
    return rows


CASES = {"a": case_a, "b": case_b, "c": case_c, "d": case_d, "e": case_e}


def machine() -> dict:
    info = {"cores": os.cpu_count(), "python": platform.python_version(), "platform": platform.platform()}
    try:
        with open("/proc/cpuinfo") as cpu:
            info["cpu"] = next(line.split(":", 1)[1].strip() for line in cpu if line.startswith("model name"))
        with open("/proc/meminfo") as mem:
            info["memory_gib"] = round(int(mem.readline().split()[1]) / 2**20, 1)
    except (OSError, StopIteration):
        pass
    try:
        out = subprocess.run([sys.executable, "-m", "vkpipe", "info"], capture_output=True, text=True, timeout=60,
                             cwd=ROOT, env={k: v for k, v in os.environ.items() if k != "VKPIPE_VALIDATION"}).stdout
        info.update({k.strip(): v.strip() for k, v in (line.split(":", 1) for line in out.splitlines()[:3])})
    except (OSError, subprocess.SubprocessError, ValueError):
        pass
    try:
        info["commit"] = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                                        cwd=ROOT).stdout.strip()
    except OSError:
        pass
    import numpy
    info["numpy"] = numpy.__version__
    try:
        import imageio_ffmpeg
        info["imageio_ffmpeg"] = imageio_ffmpeg.__version__
    except ImportError:
        info["imageio_ffmpeg"] = None
    return info


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="smaller sizes and counts, one run each")
    parser.add_argument("--cases", default="a,b,c,d,e", help="which cases, comma-separated (default all)")
    parser.add_argument("--out", type=Path, default=RESULTS)
    parser.add_argument("--worker", nargs=2, metavar=("NAME", "JSON"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        name, arguments = args.worker
        from vkpipe.errors import VkpipeError

        try:
            result = WORKERS[name](**json.loads(arguments))
        except VkpipeError as error:            # bad input refused, as the CLI's exit 2 (or 3)
            result = {"refused": f"{type(error).__name__}: {error}"}
        print("RESULT " + json.dumps(result), flush=True)
        return
    chosen = [c.strip() for c in args.cases.split(",") if c.strip()]
    unknown = [c for c in chosen if c not in CASES]
    if unknown:
        parser.error(f"unknown case(s) {unknown}; known: {sorted(CASES)}")
    command = ("make bench-reliability" if not args.quick and set(chosen) == set(CASES)
               else "benchmarks/reliability.py " + " ".join(sys.argv[1:]))
    info = machine()
    report = {"machine": info, "cases": {}, "runs": {}}
    previous = args.out / "reliability.json"
    if set(chosen) != set(CASES) and not args.quick and previous.exists():
        # Re-measuring some cases keeps the others' figures, each labelled with its own run.
        old = json.loads(previous.read_text())
        if "runs" in old:
            report["cases"], report["runs"] = old["cases"], old["runs"]
    for case in chosen:
        started = time.strftime("%Y-%m-%dT%H:%M:%S%z")
        report["cases"][case] = CASES[case](args.quick)
        report["runs"][case] = {"command": command, "started": started,
                                "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "commit": info.get("commit")}
    report["cases"] = {c: report["cases"][c] for c in CASES if c in report["cases"]}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "reliability.json").write_text(json.dumps(report, indent=1) + "\n")
    (args.out / "reliability.md").write_text(markdown(report))
    print(markdown(report))


if __name__ == "__main__":
    main()
