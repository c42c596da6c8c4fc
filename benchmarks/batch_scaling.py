"""Batches on Dask: frames/s, efficiency, per-task overhead and the best chunk size.

    .venv/bin/python benchmarks/batch_scaling.py [--repeats 3] [--quick]

Two workloads, each rendered to PNG files exactly as ``vkpipe render`` writes them
(vkpipe.batch.run_jobs, the CLI's own path: every file encoded where it is rendered,
written atomically by the client):

- **animation**: W3 (benchmarks/scenes/w3_flag.toml, the animated flag, phase = 0.1 · frame,
  640 × 480) for frames 0 … 239, ``-o w3_####.png``: one job, cut into chunks of
  consecutive frames (one task each);
- **sweep**: W1 (benchmarks/scenes/w1_sphere.toml, 1024 × 1024) with
  ``--sweep camera.fov=20:60:64``: 64 scenes of one frame, one task each.

Each serially (this process, one Renderer: what ``vkpipe render`` without --jobs does),
then on a LocalCluster (``--jobs N``) and on a localhost cluster of separate processes
(one ``dask scheduler`` and N ``dask worker --nthreads 1``, on 127.0.0.1, free ports,
stopped at the end whatever happens), N = 1, 2, 4. A cluster is timed once warm: started,
every worker's Renderer made by one frame of each workload, then the batch R times
(median reported). Every file of every run is compared with the serial run's (SHA-256):
a difference fails the benchmark.

Also measured: the chunk size (frames per task) of the animation on 2 workers; the
per-task overhead, from the animation on 1 worker with chunk sizes 1, 8, 60 (time =
render + tasks × overhead, fitted) and from 200 empty tasks; lavapipe's threads
(LP_NUM_THREADS=1 on the workers against its default, one per core). Writes
benchmarks/results/batch.{md,csv,json}.
"""
from __future__ import annotations

import argparse
import contextlib
import csv
import hashlib
import json
import os
import platform
import shutil
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from datetime import datetime, timezone
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results"
ANIMATION = ROOT / "benchmarks" / "scenes" / "w3_flag.toml"
SWEEP_SCENE = ROOT / "benchmarks" / "scenes" / "w1_sphere.toml"
SWEEP = "camera.fov=20:60:64"
WORKERS = (1, 2, 4)
CHUNKS = (1, 4, 8, 16, 30, 60)         # frames per task, on 2 workers
FIT_CHUNKS = (1, 8, 60)                # for the per-task overhead, on 1 worker
START_TIMEOUT_S = 90


def log(message: str) -> None:
    print(f"batch_scaling: {message}", file=sys.stderr, flush=True)


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def dask_command() -> str:
    beside = Path(sys.executable).parent / "dask"
    found = str(beside) if beside.exists() else shutil.which("dask")
    if not found:
        raise SystemExit("the dask command is not installed: pip install 'vkpipe[batch]'")
    return found


@contextlib.contextmanager
def localhost_cluster(workers: int, env: dict, logs: Path):
    """A Client on a `dask scheduler` and `workers` separate `dask worker` processes on
    127.0.0.1; every process (and its children) stopped on the way out."""
    from distributed import Client

    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    processes: list[subprocess.Popen] = []

    def start(args: list[str], name: str) -> None:
        out = open(logs / f"{name}.log", "wb")
        try:
            processes.append(subprocess.Popen(args, stdout=out, stderr=subprocess.STDOUT, env=env,
                                              start_new_session=True))
        finally:
            out.close()

    try:
        start([dask_command(), "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard",
               "--idle-timeout", "900"], "scheduler")
        for index in range(workers):
            start([dask_command(), "worker", address, "--nthreads", "1", "--no-dashboard", "--host", "127.0.0.1",
                   "--name", f"worker-{index}", "--death-timeout", "60"], f"worker-{index}")
        client = Client(address, timeout=START_TIMEOUT_S, set_as_default=False)
        try:
            client.wait_for_workers(workers, timeout=START_TIMEOUT_S)
            yield client
        finally:
            client.close()
    finally:
        for process in reversed(processes):
            with contextlib.suppress(ProcessLookupError):
                os.killpg(process.pid, signal.SIGTERM)
        for process in reversed(processes):
            try:
                process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(process.pid, signal.SIGKILL)
                process.wait(timeout=10)


@contextlib.contextmanager
def local_cluster(workers: int, lp_threads: int | None):
    """vkpipe's own LocalCluster (``--jobs N``); LP_NUM_THREADS set for its workers."""
    from vkpipe.batch import open_client

    saved = os.environ.get("LP_NUM_THREADS")
    if lp_threads is not None:
        os.environ["LP_NUM_THREADS"] = str(lp_threads)
    try:
        with open_client(jobs=workers) as client:
            if saved is None:
                os.environ.pop("LP_NUM_THREADS", None)
            else:
                os.environ["LP_NUM_THREADS"] = saved
            yield client
    finally:
        if saved is None:
            os.environ.pop("LP_NUM_THREADS", None)
        else:
            os.environ["LP_NUM_THREADS"] = saved


def warm_up(client, workloads: dict) -> None:
    """Every worker's Renderer made and its pipelines compiled: one untimed frame of each
    workload on each worker."""
    from vkpipe.batch_dask import register_renderer
    from vkpipe.batch_tasks import render_chunk

    register_renderer(client)
    futures = []
    for address in client.nthreads():
        for jobs in workloads.values():
            futures.append(client.submit(render_chunk, jobs[0], [jobs[0].frame_list()[0]], encode=False,
                                         workers=[address], allow_other_workers=False, pure=False))
    client.gather(futures)


def digest(paths: list) -> str:
    hashes = hashlib.sha256()
    for path in sorted(str(p) for p in paths):
        hashes.update(path.encode())
        hashes.update(hashlib.sha256(Path(path).read_bytes()).digest())
    return hashes.hexdigest()


def one_run(jobs, client, chunk: int | None) -> dict:
    """One batch: wall and client CPU seconds, the client's write seconds, the files' bytes
    and their digest."""
    from vkpipe.batch import run_jobs

    written: list = []
    c0, t0 = time.process_time(), time.perf_counter()
    stats = run_jobs(jobs, client=client, chunk_frames=chunk, stats=True, written=written)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return {"wall": wall, "cpu": cpu, "write": sum(s.get("write_ms", 0.0) for _, s in stats) / 1e3,
            "bytes": sum(Path(p).stat().st_size for p in written), "digest": digest(written)}


def summary(runs: list[dict]) -> dict:
    return {"walls_s": [round(r["wall"], 3) for r in runs], "median_s": statistics.median(r["wall"] for r in runs),
            "client_cpu_s": statistics.median(r["cpu"] for r in runs),
            "client_write_s": statistics.median(r["write"] for r in runs), "bytes": runs[0]["bytes"],
            "digests": sorted({r["digest"] for r in runs})}


def interleaved(configurations: list[tuple], repeats: int) -> list[dict]:
    """Each (jobs, client, chunk) run ``repeats`` times, round after round (A B C, A B C, …),
    so that the machine's drift hits them all alike; their summaries, in order."""
    runs: list[list[dict]] = [[] for _ in configurations]
    for _ in range(repeats):
        for index, (jobs, client, chunk) in enumerate(configurations):
            runs[index].append(one_run(jobs, client, chunk))
    return [summary(r) for r in runs]


def measure(args) -> dict:
    from vkpipe.batch import CHUNK_FRAMES, file_jobs, run_jobs

    work = Path(tempfile.mkdtemp(prefix="vkpipe-batch-bench-"))
    logs = work / "logs"
    logs.mkdir()
    frames = "0:24" if args.quick else "0:240"
    sweep = "camera.fov=20:60:8" if args.quick else SWEEP
    for name in ("anim", "sweep"):
        (work / name).mkdir()
    workloads = {"animation": file_jobs([str(ANIMATION)], str(work / "anim" / "w3_####.png"), frames=frames),
                 "sweep": file_jobs([str(SWEEP_SCENE)], str(work / "sweep" / "w1_{sweep}.png"), sweep=sweep)}
    counts = {name: sum(len(job.frame_list()) for job in jobs) for name, jobs in workloads.items()}
    default_chunk = {"animation": CHUNK_FRAMES, "sweep": None}
    rows: list[dict] = []
    reference: dict[str, str] = {}
    serial_runs: dict[str, list[dict]] = {name: [] for name in workloads}
    worker_env = {k: v for k, v in os.environ.items() if k not in ("VKPIPE_VALIDATION", "LP_NUM_THREADS")}

    def record(workload: str, cluster: str, workers: int, chunk, lp: str, start_s, result: dict) -> None:
        row = {"workload": workload, "cluster": cluster, "workers": workers, "chunk": chunk or "",
               "lp_num_threads": lp, "frames": counts[workload], "repeats": len(result["walls_s"]),
               "median_s": round(result["median_s"], 3), "fps": round(counts[workload] / result["median_s"], 2),
               "walls_s": result["walls_s"], "start_s": start_s, "client_cpu_s": round(result["client_cpu_s"], 3),
               "client_write_s": round(result["client_write_s"], 3), "bytes": result["bytes"],
               "identical": result["digests"] == [reference[workload]]}
        rows.append(row)
        log(f"{workload:9s} {cluster:12s} {workers} worker(s) chunk {chunk or '-':>3} LP {lp:>7s}: "
            f"{row['median_s']:.2f} s, {row['fps']:.1f} frames/s{'' if row['identical'] else '  FILES DIFFER'}")

    def serial_sample() -> None:
        # One serial batch of each workload between the clusters: the serial figure is the
        # median of every such sample of the run, so drift over the run hits it as well.
        for name, jobs in workloads.items():
            serial_runs[name].append(one_run(jobs, None, None))

    # Serial, this process: the reference of speed and of every file's bytes.
    for name, jobs in workloads.items():
        run_jobs(jobs[:1], chunk_frames=1)            # the Renderer made, pipelines compiled
        first = one_run(jobs, None, None)
        reference[name] = first["digest"]
        serial_runs[name].append(first)
    for _ in range(args.repeats - 1):
        serial_sample()

    overhead = {}
    for kind in ("LocalCluster", "localhost"):
        for workers in WORKERS:
            t0 = time.perf_counter()
            opened = (local_cluster(workers, None) if kind == "LocalCluster"
                      else localhost_cluster(workers, worker_env, logs))
            with opened as client:
                warm_up(client, workloads)
                start_s = round(time.perf_counter() - t0, 2)
                results = interleaved([(jobs, client, default_chunk[name]) for name, jobs in workloads.items()],
                                      args.repeats)
                for name, result in zip(workloads, results):
                    record(name, kind, workers, default_chunk[name] or 1, "default", start_s, result)
                if kind == "LocalCluster" and workers == 1:
                    overhead = per_task_overhead(client, workloads["animation"], args, record, start_s)
                if kind == "LocalCluster" and workers == 2:
                    chunks = [c for c in CHUNKS if c != CHUNK_FRAMES]
                    results = interleaved([(workloads["animation"], client, c) for c in chunks],
                                          max(2, args.repeats - 1))
                    for chunk, result in zip(chunks, results):
                        record("animation", kind, workers, chunk, "default", start_s, result)
            serial_sample()
    # lavapipe's threads: one per worker instead of one per core.
    for workers in (1, 2):
        t0 = time.perf_counter()
        with local_cluster(workers, 1) as client:
            warm_up(client, workloads)
            start_s = round(time.perf_counter() - t0, 2)
            results = interleaved([(jobs, client, default_chunk[name]) for name, jobs in workloads.items()],
                                  max(2, args.repeats - 1))
            for name, result in zip(workloads, results):
                record(name, "LocalCluster", workers, default_chunk[name] or 1, "1", start_s, result)
    for name in workloads:
        record(name, "serial", 1, None, "default", None, summary(serial_runs[name]))
    serial_cpu = {name: round(statistics.median(r["cpu"] / r["wall"] for r in runs), 2)
                  for name, runs in serial_runs.items()}      # cores busy: lavapipe's threads included
    shutil.rmtree(work, ignore_errors=True)
    return {"rows": rows, "overhead": overhead, "serial_cores_busy": serial_cpu, "counts": counts}


def per_task_overhead(client, jobs, args, record, start_s) -> dict:
    """time(chunk) = render + tasks × overhead on 1 worker, least squares over FIT_CHUNKS
    (interleaved); and the round trip of empty tasks (Dask alone)."""
    import operator

    from vkpipe.batch import CHUNK_FRAMES

    frames = sum(len(job.frame_list()) for job in jobs)
    results = interleaved([(jobs, client, chunk) for chunk in FIT_CHUNKS], max(2, args.repeats - 1))
    points = []
    for chunk, result in zip(FIT_CHUNKS, results):
        if chunk != CHUNK_FRAMES:
            record("animation", "LocalCluster", 1, chunk, "default", start_s, result)
        points.append((-(-frames // chunk), result["median_s"]))
    mean_x = statistics.fmean(x for x, _ in points)
    mean_y = statistics.fmean(y for _, y in points)
    slope = (sum((x - mean_x) * (y - mean_y) for x, y in points)
             / sum((x - mean_x) ** 2 for x, _ in points))
    empty = 200
    t0 = time.perf_counter()
    client.gather([client.submit(operator.add, i, 1, pure=False) for i in range(empty)])
    empty_ms = (time.perf_counter() - t0) / empty * 1e3
    return {"fit_points": points, "per_task_ms": round(slope * 1e3, 2),
            "render_s": round(mean_y - slope * mean_x, 3), "empty_task_ms": round(empty_ms, 2)}


def environment() -> dict:
    def git(*args: str) -> str:
        try:
            return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True, timeout=10).stdout.strip()
        except (OSError, subprocess.SubprocessError):
            return ""

    import distributed

    from vkpipe.batch import CHUNK_FRAMES

    return {"date": datetime.now(timezone.utc).isoformat(timespec="seconds"), "revision": git("rev-parse", "--short", "HEAD"),
            "uncommitted_changes": bool(git("status", "--porcelain", "--untracked-files=no")),
            "cpus": os.cpu_count(), "python": platform.python_version(), "distributed": distributed.__version__,
            "chunk_frames_default": CHUNK_FRAMES, "lp_num_threads": os.environ.get("LP_NUM_THREADS", "")}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3, help="timed batches per configuration (median; default 3)")
    parser.add_argument("--quick", action="store_true", help="24 frames and an 8-scene sweep, a smoke run")
    parser.add_argument("--out", type=Path, default=RESULTS)
    parser.add_argument("--report-only", type=Path, metavar="JSON",
                        help="write the Markdown again from a run's batch.json, measuring nothing")
    args = parser.parse_args()
    from batch_scaling_report import report

    suffix = "-quick" if args.quick else ""
    args.out.mkdir(parents=True, exist_ok=True)
    if args.report_only:
        saved = json.loads(args.report_only.read_text())
        env = saved.pop("environment")
        (args.out / f"batch{suffix}.md").write_text(report(saved, env))
        log(f"wrote {args.out / f'batch{suffix}.md'} from {args.report_only}")
        return
    before = tuple(round(x, 2) for x in os.getloadavg())
    started = time.perf_counter()
    measured = measure(args)
    after = tuple(round(x, 2) for x in os.getloadavg())
    env = {**environment(), "load_before": before, "load_after": after,
           "bench_s": round(time.perf_counter() - started, 1), "quick": args.quick}
    # The measurements first: a report that fails can be made again from them (--report-only).
    (args.out / f"batch{suffix}.json").write_text(json.dumps({"environment": env, **measured}, indent=1) + "\n")
    fields = [k for k in measured["rows"][0] if k != "walls_s"]
    with open(args.out / f"batch{suffix}.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=fields, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(measured["rows"])
    text = report(measured, env)
    print(text)
    (args.out / f"batch{suffix}.md").write_text(text)
    log(f"wrote {args.out / f'batch{suffix}.md'} in {env['bench_s']} s")
    if not all(row["identical"] for row in measured["rows"]):
        raise SystemExit("batch_scaling: some batch wrote files that differ from the serial render's")


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    main()
