#!/usr/bin/env python3
"""Benchmark driver: vkpipe against its peers on the workloads W1–W3, in one run.

    python benchmarks/run.py [--quick] [--check] [--rounds R] [--workloads w1,w2,w3]
                             [--peers vkpipe,moderngl,wgpu] [--cold-runs N]

For each workload the peers run interleaved, each round every peer in its own
fresh subprocess (the order rotates per round), so slow drift of the machine
hits every peer alike. Each subprocess does its warm-up, times its frames and
prints JSON (benchmarks/peers/common.py). Then the cold start (a new process
renders W1 once and writes a PNG) is timed the same interleaved way.

Writes benchmarks/results/latest.json and latest.md; progress goes to stderr.
A peer that cannot run is reported as "unavailable: reason"; the run goes on.
With --check, the first frame of every peer is saved and compared with
vkpipe's (max / mean difference, away from silhouette edges).
"""
from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
RESULTS = HERE / "results"
PEERS_DIR = HERE / "peers"
sys.path.insert(0, str(PEERS_DIR))

from common import WORKLOADS  # noqa: E402
from run_report import (COLD_TARGET_S, TARGET_RATIO, log, markdown,  # noqa: E402
                        update_readme)

# Each entry: its script and the arguments after it. The vkpipe-PATH entries are vkpipe with
# the scene's image.path set (vkpipe_bench.py --path); "vkpipe" is the scene as its file says
# (the default path, "auto").
ENTRIES = {
    "vkpipe": (HERE / "vkpipe_bench.py", ()),
    "vkpipe-forward": (HERE / "vkpipe_bench.py", ("--path", "forward")),
    "vkpipe-deferred": (HERE / "vkpipe_bench.py", ("--path", "deferred")),
    "moderngl": (PEERS_DIR / "moderngl_peer.py", ()),
    "moderngl-const": (PEERS_DIR / "moderngl_const_peer.py", ()),
    "wgpu": (PEERS_DIR / "wgpu_peer.py", ()),
}
VKPIPE_ENTRIES = ("vkpipe", "vkpipe-forward", "vkpipe-deferred")
DEFAULT_PEERS = ",".join(ENTRIES)


def entry_argv(peer: str) -> list[str]:
    script, args = ENTRIES[peer]
    return [sys.executable, str(script), *args]
DEBIAN_PACKAGES = ("mesa-vulkan-drivers", "libgl1-mesa-dri", "libegl-mesa0", "libegl1",
                   "libvulkan1", "libllvm15")
PY_PACKAGES = ("vkpipe", "numpy", "Pillow", "vulkan", "cffi", "moderngl", "glcontext", "wgpu")

FULL = {"rounds": 3, "cold_runs": 5,
        "frames": {"w1": (60, 10), "w2": (20, 2), "w3": (120, 10)}}
QUICK = {"rounds": 1, "cold_runs": 2,
         "frames": {"w1": (20, 5), "w2": (5, 1), "w3": (30, 5)}}


# -- subprocesses ---------------------------------------------------------------

class Outcome:
    def __init__(self, rc, wall_s, rss_mib, stdout, stderr, timed_out):
        self.rc, self.wall_s, self.rss_mib = rc, wall_s, rss_mib
        self.stdout, self.stderr, self.timed_out = stdout, stderr, timed_out

    def reason(self) -> str:
        if self.timed_out:
            return "timed out"
        lines = [line.strip() for line in self.stderr.splitlines() if line.strip()]
        # Prefer the harness's own "unavailable: ..." line, else the last line (a traceback's end).
        for line in reversed(lines):
            if line.startswith("unavailable:"):
                return line[len("unavailable:"):].strip()
        return f"exit {self.rc}: {lines[-1] if lines else 'no output'}"[:300]


def run_process(argv: list[str], timeout: float, env=None, cwd: Path = ROOT) -> Outcome:
    """Run argv; wall time from spawn to exit, and the child's own peak RSS (wait4)."""
    with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
        start = time.perf_counter()
        proc = subprocess.Popen(argv, stdout=out, stderr=err, stdin=subprocess.DEVNULL, env=env,
                                cwd=cwd)
        timed_out = threading.Event()

        def kill():
            timed_out.set()
            proc.kill()
        timer = threading.Timer(timeout, kill)
        timer.start()
        try:
            _, status, usage = os.wait4(proc.pid, 0)
        finally:
            timer.cancel()
        wall = time.perf_counter() - start
        proc.returncode = os.waitstatus_to_exitcode(status)
        out.seek(0)
        err.seek(0)
        return Outcome(proc.returncode, wall, usage.ru_maxrss / 1024.0,
                       out.read().decode(errors="replace"), err.read().decode(errors="replace"),
                       timed_out.is_set())


class Baseline:
    """vkpipe as of another git revision, run as one more peer: a detached worktree
    of this checkout, whose own benchmarks/vkpipe_bench.py imports its own vkpipe
    (PYTHONPATH and the working folder put it first). Its ratio is this tree's
    speed against that revision's, measured interleaved in the same run."""

    def __init__(self, revision: str) -> None:
        commit = subprocess.run(["git", "rev-parse", "--short", f"{revision}^{{commit}}"], cwd=ROOT,
                                capture_output=True, text=True)
        if commit.returncode != 0:
            raise SystemExit(f"run.py: --baseline {revision!r} is not a git revision of {ROOT}")
        self.name = f"vkpipe@{commit.stdout.strip()}"
        self.folder = Path(tempfile.mkdtemp(prefix="vkpipe-baseline-"))
        subprocess.run(["git", "worktree", "add", "--detach", "--quiet", str(self.folder), commit.stdout.strip()],
                       cwd=ROOT, check=True)
        # Compiled as `make bytecode` compiles the checkout (and pip an installed wheel):
        # with PYTHONDONTWRITEBYTECODE set, every cold start would recompile it otherwise.
        subprocess.run([sys.executable, "-m", "compileall", "-q", str(self.folder / "vkpipe")], check=True)
        self.env = {**os.environ, "PYTHONPATH": str(self.folder),
                    # Its own pipeline cache: the two trees must not rewrite each other's.
                    "XDG_CACHE_HOME": str(self.folder / ".cache")}

    def bench_argv(self) -> list[str]:
        return [sys.executable, str(self.folder / "benchmarks" / "vkpipe_bench.py")]

    def cold_argv(self, png: Path) -> list[str]:
        # What the `vkpipe` console script runs, from the worktree's package.
        return [sys.executable, "-c", "import sys; from vkpipe.cli import main; sys.exit(main())", "render",
                str(self.folder / "benchmarks" / "scenes" / WORKLOADS["w1"].scene_file), "-o", str(png)]

    def close(self) -> None:
        subprocess.run(["git", "worktree", "remove", "--force", str(self.folder)], cwd=ROOT, check=False)
        shutil.rmtree(self.folder, ignore_errors=True)


def bench_process(peer: str, workload: str, frames: int, warmup: int, save: Path | None,
                  timeout: float, baseline: Baseline | None = None) -> dict:
    is_baseline = baseline is not None and peer == baseline.name
    argv = (baseline.bench_argv() if is_baseline else entry_argv(peer)) + [
        "--workload", workload, "--frames", str(frames), "--warmup", str(warmup)]
    if save is not None:
        argv += ["--save", str(save)]
    outcome = (run_process(argv, timeout, env=baseline.env, cwd=baseline.folder) if is_baseline
               else run_process(argv, timeout))
    if outcome.rc != 0:
        return {"error": outcome.reason()}
    try:
        result = json.loads(outcome.stdout.strip().splitlines()[-1])
    except (ValueError, IndexError):
        return {"error": f"no JSON on stdout: {outcome.stdout[-200:]!r}"}
    result["process_wall_s"] = round(outcome.wall_s, 3)
    result["rss_mib_wait4"] = round(outcome.rss_mib, 1)
    return result


def cold_command(peer: str, png: Path) -> list[str]:
    if peer == "vkpipe":
        cli = Path(sys.executable).parent / "vkpipe"
        head = [str(cli)] if cli.exists() else [sys.executable, "-m", "vkpipe"]
        return head + ["render", str(HERE / "scenes" / WORKLOADS["w1"].scene_file), "-o", str(png)]
    return entry_argv(peer) + ["--cold", str(png)]


# -- statistics -----------------------------------------------------------------

def summarize(runs: list[dict]) -> dict:
    ok = [r for r in runs if "error" not in r]
    if not ok:
        return {"available": False, "reason": runs[0]["error"] if runs else "not run"}
    medians = [statistics.median(r["frame_ms"]) for r in ok]
    frames = [t for r in ok for t in r["frame_ms"]]
    summary = {
        "available": True,
        "median_ms": round(statistics.median(medians), 3),   # median of the per-process medians
        "min_ms": round(min(frames), 3),
        "max_ms": round(max(frames), 3),
        "best_process_median_ms": round(min(medians), 3),
        "process_medians_ms": [round(m, 3) for m in medians],
        "cpu_ms_per_frame": round(statistics.median(r["cpu_ms_per_frame"] for r in ok), 3),
        "process_cpu_ms_per_frame": [r["cpu_ms_per_frame"] for r in ok],
        "frames_per_process": ok[0]["frames"],
        "warmup_frames": ok[0]["warmup"],
        "processes": len(ok),
        # RSS varies between processes (llvmpipe's bins grow with the load): median and max.
        "peak_rss_mib": round(statistics.median(r["rss_mib_wait4"] for r in ok), 1),
        "peak_rss_mib_max": max(r["rss_mib_wait4"] for r in ok),
        "init_ms": round(statistics.median(r["init_ms"] for r in ok), 1),
        "first_frame_ms": round(statistics.median(r["first_frame_ms"] for r in ok), 1),
        "info": ok[0].get("info", {}),
    }
    if ok[0].get("extra"):
        summary["extra"] = ok[0]["extra"]
    failed = [r["error"] for r in runs if "error" in r]
    if failed:
        summary["failed_processes"] = failed
    return summary


def pixel_diff(a_path: Path, b_path: Path) -> dict:
    import numpy as np
    from PIL import Image

    from vkpipe.compare import compare_images, silhouette_band

    a = np.asarray(Image.open(a_path).convert("RGB"))
    b = np.asarray(Image.open(b_path).convert("RGB"))
    if a.shape != b.shape:
        return {"error": f"shapes differ: {a.shape} vs {b.shape}"}
    diff = compare_images(a, b, flip=False).diff      # per pixel, the largest channel difference
    # Silhouette edges: pixels within 1 px of where either image's coverage changes.
    covered_a, covered_b = a.max(axis=2) > 0, b.max(axis=2) > 0
    edges = silhouette_band(covered_a | covered_b) | (covered_a != covered_b)
    interior = ~edges
    result = {
        "max": int(diff.max()), "mean": round(float(diff.mean()), 4),
        "over_3_fraction": round(float((diff > 3).mean()), 6),
        "interior_max": int(diff[interior].max()) if interior.any() else 0,
        "interior_mean": round(float(diff[interior].mean()), 4) if interior.any() else 0.0,
        "interior_over_3_fraction": round(float((diff[interior] > 3).mean()), 6) if interior.any() else 0.0,
        "coverage_a": int(covered_a.sum()), "coverage_b": int(covered_b.sum()),
    }
    # "Agree within a few levels except at edges": interior within 4 levels, and the
    # silhouettes cover the same pixels to within 0.5 %.
    coverage_gap = abs(result["coverage_a"] - result["coverage_b"]) / max(result["coverage_a"], 1)
    result["ok"] = result["interior_max"] <= 4 and coverage_gap <= 0.005
    return result


def compute_ratios(results: dict, cold: dict, workloads: list[str], peers: list[str]) -> dict:
    """vkpipe ÷ each peer, same run: ``ratios[w][peer]`` for the default entry "vkpipe" (and
    ``cpu``, ``per_round``, ``cold``, ``w2_rss`` as before), and ``entries[E][w][peer]`` =
    {"wall", "cpu", "per_round"} for every vkpipe entry E (the default and each path) against
    every entry that is not one of them (the peers and a --baseline)."""
    ratios: dict = {w: {} for w in workloads}
    ratios["cold"], ratios["w2_rss"], ratios["cpu"], ratios["per_round"] = {}, {}, {}, {}
    ratios["entries"] = {}
    others = [p for p in peers if p not in VKPIPE_ENTRIES]
    for entry in [p for p in peers if p in VKPIPE_ENTRIES]:
        table = ratios["entries"][entry] = {}
        for w in workloads:
            table[w] = {}
            vk = results[w][entry]
            for peer in others:
                other = results[w][peer]
                if not (vk.get("available") and other.get("available")):
                    continue
                table[w][peer] = {
                    "wall": round(vk["median_ms"] / other["median_ms"], 3),
                    "cpu": round(vk["cpu_ms_per_frame"] / other["cpu_ms_per_frame"], 3),
                    # Round r's two processes ran minutes apart at most: a paired view of the noise.
                    "per_round": [round(a / b, 3) for a, b in zip(vk["process_medians_ms"],
                                                                  other["process_medians_ms"])]}
    default = ratios["entries"].get("vkpipe", {})
    for w in workloads:
        ratios["cpu"][w], ratios["per_round"][w] = {}, {}
        for peer, r in default.get(w, {}).items():
            ratios[w][peer], ratios["cpu"][w][peer], ratios["per_round"][w][peer] = (
                r["wall"], r["cpu"], r["per_round"])
        if w == "w2" and results[w].get("vkpipe", {}).get("available"):
            for peer in others:
                if results[w][peer].get("available"):
                    ratios["w2_rss"][peer] = round(results[w]["vkpipe"]["peak_rss_mib"]
                                                   / results[w][peer]["peak_rss_mib"], 3)
    for peer in others:
        if cold.get("vkpipe", {}).get("available") and cold.get(peer, {}).get("available"):
            ratios["cold"][peer] = round(cold["vkpipe"]["median_s"] / cold[peer]["median_s"], 3)
    return ratios


def exact_reference(workload: str):
    """The exact reference (one ray per pixel centre) of the workload's first timed frame,
    as 8-bit levels (H, W, 3), and its coverage."""
    import vkpipe
    from vkpipe.compare import to_uint8
    from vkpipe.reference import trace_scene
    from vkpipe.scene import scene_at

    scene = vkpipe.load_scene(HERE / "scenes" / WORKLOADS[workload].scene_file)
    if WORKLOADS[workload].animated:
        scene = scene_at(scene, 0)
    traced = trace_scene(scene, 1)
    return to_uint8(traced.centre[..., :3]), traced.centre_mask


def reference_error(png: Path, reference) -> dict:
    """Mean |picture − exact reference| in levels over every channel of every pixel, and
    over the pixels away from the reference's silhouette (1 px band)."""
    import numpy as np
    from PIL import Image

    from vkpipe.compare import silhouette_band

    ref, mask = reference
    img = np.asarray(Image.open(png).convert("RGB")).astype(np.int16)
    diff = np.abs(img - ref.astype(np.int16))
    inside = mask & ~silhouette_band(mask)
    return {"mean": round(float(diff.mean()), 4),
            "interior_mean": round(float(diff[inside].mean()), 4) if inside.any() else 0.0,
            "interior_max": int(diff[inside].max()) if inside.any() else 0}


def picture_check(images: Path, workloads: list[str], peers: list[str]) -> dict:
    """Every entry's first frame against vkpipe's forward picture (vkpipe-forward, else
    vkpipe), and each against the exact reference.

    A peer must agree with it: within 4 levels away from silhouette edges, the same
    coverage to 0.5 % (pixel_diff's ok). A vkpipe entry that shades another way (deferred:
    exact normals, not interpolated ones) may differ inside by more: it is ok with the same
    coverage and a mean error against the exact reference at most the forward picture's
    (+ 0.02 levels)."""
    check: dict = {}
    base = "vkpipe-forward" if "vkpipe-forward" in peers else "vkpipe"
    for w in workloads:
        reference = images / f"{w}_{base}.png"
        check[w] = {}
        if not reference.exists():
            continue
        try:
            truth = exact_reference(w)
        except Exception as error:    # the check goes on without it
            log(f"check {w}: no exact reference: {type(error).__name__}: {error}")
            truth = None
        errors = {}
        for peer in peers:
            png = images / f"{w}_{peer}.png"
            if truth is not None and png.exists():
                errors[peer] = reference_error(png, truth)
        for peer in peers:
            if peer == base:
                continue
            other = images / f"{w}_{peer}.png"
            if not other.exists():
                continue
            d = pixel_diff(reference, other)
            if peer in errors:
                d["exact_error"] = errors[peer]
            if peer in VKPIPE_ENTRIES and not d.get("ok") and "error" not in d and base in errors:
                coverage_gap = abs(d["coverage_a"] - d["coverage_b"]) / max(d["coverage_a"], 1)
                d["ok"] = (coverage_gap <= 0.005
                           and errors[peer]["mean"] <= errors[base]["mean"] + 0.02)
                d["rule"] = "closer to the exact reference"
            check[w][peer] = d
            log(f"check {w} {base} vs {peer}: " + (d.get("error") or
                f"max {d['max']}, mean {d['mean']:.3f}, interior max {d['interior_max']}"
                + (f", vs exact {errors[peer]['mean']:.3f} (forward {errors[base]['mean']:.3f})"
                   if peer in errors and base in errors else "")
                + f" -> {'ok' if d['ok'] else 'MISMATCH'}"))
        if base in errors:
            check[w]["_exact"] = {base: errors[base]}
        if {"moderngl", "wgpu"} <= set(peers):
            a, b = images / f"{w}_moderngl.png", images / f"{w}_wgpu.png"
            if a.exists() and b.exists():
                check[w]["moderngl vs wgpu"] = pixel_diff(a, b)
    return check


# -- environment ----------------------------------------------------------------

def environment(device_infos: dict) -> dict:
    from importlib.metadata import PackageNotFoundError, version
    packages = {}
    for name in PY_PACKAGES:
        try:
            packages[name] = version(name)
        except PackageNotFoundError:
            packages[name] = None
    debian = {}
    if shutil.which("dpkg-query"):
        for name in DEBIAN_PACKAGES:
            proc = subprocess.run(["dpkg-query", "-W", "-f=${Version}", name], capture_output=True, text=True)
            debian[name] = proc.stdout.strip() if proc.returncode == 0 else None
    cpu = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
        flags = next((line for line in Path("/proc/cpuinfo").read_text().splitlines()
                      if line.startswith("flags")), "")
        simd = [f for f in ("avx2", "avx512f") if f" {f}" in flags]
    except OSError:
        simd = []
    vulkan_info = {}
    cli = Path(sys.executable).parent / "vkpipe"
    if cli.exists():
        proc = subprocess.run([str(cli), "info"], capture_output=True, text=True, cwd=ROOT)
        for line in proc.stdout.splitlines():
            key, _, value = line.partition(":")
            if value:
                vulkan_info[key.strip()] = value.strip()
    text = " ".join(json.dumps(d) for d in device_infos.values()) + " " + json.dumps(vulkan_info)
    mesa = re.search(r"Mesa (\d+\.\d+\.\d+)", text)
    llvm = re.search(r"LLVM (\d+\.\d+\.\d+)", text)
    return {
        "date": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
        "mesa": mesa.group(1) if mesa else None, "llvm": llvm.group(1) if llvm else None,
        "vkpipe_info": vulkan_info,
        "host": platform.node(), "platform": platform.platform(),
        "cpu": cpu, "cpu_simd": simd, "cores": os.cpu_count(),
        "python": platform.python_version(), "python_packages": packages, "debian_packages": debian,
        "LP_NUM_THREADS": os.environ.get("LP_NUM_THREADS"),
        "devices": device_infos,
    }


# -- main -----------------------------------------------------------------------

def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="a smoke run: 1 round, few frames")
    parser.add_argument("--check", action="store_true", help="save first frames and compare the pictures")
    parser.add_argument("--rounds", type=int, help="processes per peer and workload")
    parser.add_argument("--cold-runs", type=int, help="cold-start processes per peer")
    parser.add_argument("--workloads", default="w1,w2,w3")
    parser.add_argument("--peers", default=DEFAULT_PEERS,
                        help=f"entries to run (default {DEFAULT_PEERS})")
    parser.add_argument("--out", type=Path, default=RESULTS, help="results folder")
    parser.add_argument("--timeout", type=float, default=300.0, help="seconds per subprocess")
    parser.add_argument("--baseline", metavar="REV",
                        help="also run vkpipe as of git revision REV (a worktree), interleaved: "
                             "the ratio to it is this tree's speed against that revision's")
    parser.add_argument("--readme", action="store_true",
                        help="also put the tables into benchmarks/README.md (full runs only)")
    args = parser.parse_args()

    plan = QUICK if args.quick else FULL
    rounds = args.rounds or plan["rounds"]
    cold_runs = plan["cold_runs"] if args.cold_runs is None else args.cold_runs
    workloads = [w.strip() for w in args.workloads.split(",") if w.strip()]
    peers = [p.strip() for p in args.peers.split(",") if p.strip()]
    for name in workloads:
        if name not in WORKLOADS:
            parser.error(f"unknown workload {name!r}")
    for name in peers:
        if name not in ENTRIES:
            parser.error(f"unknown peer {name!r}")
    args.out = args.out.resolve()      # the baseline runs in its own worktree
    baseline = Baseline(args.baseline) if args.baseline else None
    if baseline is not None:
        peers.append(baseline.name)
    try:
        return _run(args, plan, rounds, cold_runs, workloads, peers, baseline)
    finally:
        if baseline is not None:
            baseline.close()


def _run(args, plan, rounds, cold_runs, workloads, peers, baseline) -> int:
    args.out.mkdir(parents=True, exist_ok=True)
    images = args.out / "images"
    if args.check:
        images.mkdir(exist_ok=True)

    started = time.perf_counter()
    load_start = " ".join(f"{x:.2f}" for x in os.getloadavg())
    log(f"{'quick' if args.quick else 'full'} run: workloads {','.join(workloads)}, peers "
        f"{','.join(peers)}, {rounds} round(s), {cold_runs} cold run(s); load average {load_start}")

    results: dict = {}
    for w in workloads:
        frames, warmup = plan["frames"][w]
        runs: dict[str, list] = {p: [] for p in peers}
        for r in range(rounds):
            order = peers[r % len(peers):] + peers[:r % len(peers)]
            for peer in order:
                if runs[peer] and all("error" in x for x in runs[peer]):
                    continue   # unavailable: don't retry every round
                save = images / f"{w}_{peer}.png" if args.check and r == 0 else None
                result = bench_process(peer, w, frames, warmup, save, args.timeout, baseline)
                runs[peer].append(result)
                if "error" in result:
                    log(f"{w} round {r + 1}/{rounds} {peer}: unavailable: {result['error']}")
                else:
                    log(f"{w} round {r + 1}/{rounds} {peer}: median "
                        f"{statistics.median(result['frame_ms']):.2f} ms over {result['frames']} frames, "
                        f"peak RSS {result['rss_mib_wait4']:.0f} MiB, process {result['process_wall_s']:.1f} s")
        results[w] = {p: summarize(runs[p]) for p in peers}
        results[w]["_runs"] = {p: [{k: v for k, v in x.items() if k != "info"} for x in runs[p]]
                               for p in peers}

    cold: dict = {}
    if cold_runs > 0 and "w1" in workloads:
        # A cold start is the default scene's: the vkpipe-PATH entries are not started cold.
        cold_peers = [p for p in peers if p not in VKPIPE_ENTRIES[1:]]
        cold_peers += ["vkpipe-api"] if "vkpipe" in peers else []
        times: dict[str, list] = {p: [] for p in cold_peers}
        errors: dict[str, str] = {}
        rss: dict[str, float] = {}
        with tempfile.TemporaryDirectory() as tmp:
            for i in range(cold_runs):
                for peer in cold_peers:
                    if peer in errors:
                        continue
                    png = Path(tmp) / f"cold_{peer}.png"
                    if baseline is not None and peer == baseline.name:
                        outcome = run_process(baseline.cold_argv(png), args.timeout, env=baseline.env,
                                              cwd=baseline.folder)
                    else:
                        argv = (entry_argv("vkpipe") + ["--cold", str(png)]
                                if peer == "vkpipe-api" else cold_command(peer, png))
                        outcome = run_process(argv, args.timeout)
                    if outcome.rc != 0 or not png.exists():
                        errors[peer] = outcome.reason()
                        log(f"cold {peer}: unavailable: {errors[peer]}")
                        continue
                    png.unlink()
                    times[peer].append(outcome.wall_s)
                    rss[peer] = max(rss.get(peer, 0.0), outcome.rss_mib)
                    log(f"cold {i + 1}/{cold_runs} {peer}: {outcome.wall_s:.3f} s")
        for peer in cold_peers:
            if times[peer]:
                cold[peer] = {"available": True, "median_s": round(statistics.median(times[peer]), 4),
                              "min_s": round(min(times[peer]), 4), "max_s": round(max(times[peer]), 4),
                              "runs_s": [round(t, 4) for t in times[peer]],
                              "peak_rss_mib": round(rss[peer], 1),
                              "command": ("benchmarks/vkpipe_bench.py --cold OUT.png" if peer == "vkpipe-api"
                                          else f"vkpipe render (as of {baseline.name}) W1 -o OUT.png"
                                          if baseline is not None and peer == baseline.name
                                          else " ".join(cold_command(peer, Path("OUT.png"))))}
            else:
                cold[peer] = {"available": False, "reason": errors.get(peer, "not run")}

    ratios = compute_ratios(results, cold, workloads, peers)
    check: dict = {}
    if args.check:
        check = picture_check(images, workloads, peers)

    device_infos = {p: results[w][p].get("info") for w in workloads for p in peers
                    if results[w][p].get("available")}
    report = {
        "mode": "quick" if args.quick else "full", "rounds": rounds, "workloads": workloads, "peers": peers,
        "frames": {w: plan["frames"][w] for w in workloads},
        "load_average_start": load_start,
        "load_average_end": " ".join(f"{x:.2f}" for x in os.getloadavg()),
        "wall_s": round(time.perf_counter() - started, 1),
        "environment": environment(device_infos),
        "results": {w: {p: results[w][p] for p in peers} for w in workloads},
        "runs": {w: results[w]["_runs"] for w in workloads},
        "cold": cold, "ratios": ratios, "check": check,
        "targets": {"frame_ratio": TARGET_RATIO, "cold_s": COLD_TARGET_S, "w2_rss_ratio": 1.0},
    }
    (args.out / "latest.json").write_text(json.dumps(report, indent=2) + "\n")
    text = markdown(report)
    (args.out / "latest.md").write_text(text)
    print(text)
    if args.readme:
        if args.quick:
            log("--readme ignored for a --quick run")
        else:
            update_readme(text)
    log(f"done in {report['wall_s']:.0f} s: {args.out / 'latest.json'}, {args.out / 'latest.md'}")
    if check and not all(d.get("ok", True) for per in check.values() for d in per.values()):
        log("picture check FAILED: a peer renders a different picture")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
