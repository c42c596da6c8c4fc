"""The Markdown of benchmarks/batch_scaling.py: tables, the limits on this machine, and the
expected scaling on a cluster of N machines from the measured per-task overhead."""
from __future__ import annotations

import math

MACHINES = (1, 2, 4, 8, 16, 32, 64, 128)
CHUNK_CANDIDATES = (1, 2, 4, 8, 16, 30, 60, 120, 240)   # frames per task the model may choose
LINK_BYTES_S = 125e6        # the client's network link in the model: 1 Gbit/s


def _serial(rows: list[dict], workload: str) -> dict:
    return next(r for r in rows if r["workload"] == workload and r["cluster"] == "serial")


def _main_rows(rows: list[dict]) -> list[dict]:
    """Serial and every cluster at its default chunk size and lavapipe threads."""
    from vkpipe.batch import CHUNK_FRAMES

    order = {"serial": 0, "LocalCluster": 1, "localhost": 2}
    chosen = [r for r in rows if r["lp_num_threads"] == "default"
              and (r["cluster"] == "serial" or r["workload"] == "sweep" or r["chunk"] == CHUNK_FRAMES)]
    return sorted(chosen, key=lambda r: (r["workload"] != "animation", order[r["cluster"]], r["workers"]))


def _speed(row: dict, serial: dict) -> tuple[float, float]:
    speedup = serial["median_s"] / row["median_s"]
    return speedup, speedup / row["workers"]


def model(frames: int, frame_s: float, chunk: int, task_s: float, client_frame_s: float,
          scheduler_task_s: float, frame_bytes: float, machines: int) -> float:
    """Batch seconds on ``machines`` machines, one worker each as fast as this one serially:
    the workers' makespan (tasks dealt out evenly, each chunk × frame time + the per-task
    overhead), or the client's share (receiving and writing every file, and the files
    through its link), or the scheduler's (one task after another), whichever is longest."""
    tasks = math.ceil(frames / chunk)
    workers = math.ceil(tasks / machines) * (chunk * frame_s + task_s)
    client = frames * max(client_frame_s, frame_bytes / LINK_BYTES_S)
    return max(workers, client, tasks * scheduler_task_s)


def report(measured: dict, env: dict) -> str:
    rows, overhead, counts = measured["rows"], measured["overhead"], measured["counts"]
    from vkpipe.batch import CHUNK_FRAMES

    lines = ["# Batches on Dask: scaling on this machine, and what a cluster would give", "",
             f"`benchmarks/batch_scaling.py` run of {env['date']} (revision {env['revision']}"
             f"{', with uncommitted changes' if env['uncommitted_changes'] else ''}){' --quick' if env['quick'] else ''}, "
             f"{env['cpus']} CPUs, Python {env['python']}, distributed {env['distributed']}; load average "
             f"{' '.join(map(str, env['load_before']))} → {' '.join(map(str, env['load_after']))}; "
             f"the whole benchmark took {env['bench_s']:.0f} s. The machine is shared: compare within one run.", "",
             f"Workloads: **animation** = W3's animated flag, frames 0 … {counts['animation'] - 1}, 640 × 480, "
             f"`-o w3_####.png`, chunks of consecutive frames (default {CHUNK_FRAMES} per task); "
             f"**sweep** = W1's sphere at 1024 × 1024, `--sweep camera.fov=20:60:{counts['sweep']}` "
             "(one task per scene). Every run writes its PNG files as `vkpipe render` does; each "
             "run's files were compared with the serial run's (SHA-256): ✓ = byte-identical. Time = "
             "the batch, warm (workers started and their Renderers made first: *start s*); median of "
             "the repeats. Speedup = serial ÷ this; efficiency = speedup ÷ workers.", "",
             "| workload | cluster | workers | chunk | median s | frames/s | speedup | efficiency | start s | runs (s) | files |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for row in _main_rows(rows):
        serial = _serial(rows, row["workload"])
        speedup, efficiency = _speed(row, serial)
        lines.append(f"| {row['workload']} | {row['cluster']} | {row['workers']} | {row['chunk'] or '-'} | "
                     f"{row['median_s']:.2f} | {row['fps']:.1f} | {speedup:.2f} | {efficiency:.2f} | "
                     f"{row['start_s'] if row['start_s'] is not None else '-'} | "
                     f"{', '.join(f'{w:.2f}' for w in row['walls_s'])} | {'✓' if row['identical'] else '✗'} |")

    chunked = sorted((r for r in rows if r["workload"] == "animation" and r["cluster"] == "LocalCluster"
                      and r["workers"] == 2 and r["lp_num_threads"] == "default"), key=lambda r: r["chunk"])
    best = min(chunked, key=lambda r: r["median_s"])
    lines += ["", f"## Chunk size (animation, LocalCluster, 2 workers)", "",
              "| frames per task | tasks | median s | frames/s | runs (s) |", "|---|---|---|---|---|"]
    for row in chunked:
        mark = " **best**" if row is best else ""
        lines.append(f"| {row['chunk']}{mark} | {math.ceil(row['frames'] / row['chunk'])} | {row['median_s']:.2f} | "
                     f"{row['fps']:.1f} | {', '.join(f'{w:.2f}' for w in row['walls_s'])} |")

    # The overhead of a task, between the smallest chunk and the default one on 1 worker (the
    # largest chunks also lose the overlap of the client's writing with the worker's rendering).
    by_tasks = {tasks: seconds for tasks, seconds in overhead["fit_points"]}
    few = math.ceil(counts["animation"] / CHUNK_FRAMES)
    many = max(by_tasks)
    task_ms = (by_tasks[many] - by_tasks[few]) / (many - few) * 1e3 if few in by_tasks and many != few else None
    serial_sweep = _serial(rows, "sweep")
    one_sweep = next(r for r in rows if r["workload"] == "sweep" and r["cluster"] == "LocalCluster"
                     and r["workers"] == 1 and r["lp_num_threads"] == "default")
    sweep_task_ms = (one_sweep["median_s"] - serial_sweep["median_s"]) / counts["sweep"] * 1e3
    lines += ["", "## Per-task overhead", "",
              f"- Animation on 1 worker (LocalCluster), {', '.join(str(math.ceil(counts['animation'] / t)) for t, _ in overhead['fit_points'])} "
              f"frames per task = {', '.join(str(t) for t, _ in overhead['fit_points'])} tasks: "
              f"{', '.join(f'{s:.2f} s' for _, s in overhead['fit_points'])}. "
              + (f"From {many} tasks to {few} ({CHUNK_FRAMES} frames each): **{task_ms:.1f} ms per task**. "
                 if task_ms is not None else "")
              + f"A straight line through all three (time = render + tasks × overhead) gives "
              f"{overhead['per_task_ms']:.1f} ms per task: the largest chunks are slower than the line says, "
              "since the client then receives and writes a long chunk's files after the worker has rendered "
              "them instead of while it renders the next.",
              f"- Sweep on 1 worker against serial, one task per scene: "
              f"({one_sweep['median_s']:.2f} − {serial_sweep['median_s']:.2f}) s ÷ {counts['sweep']} = "
              f"**{sweep_task_ms:.1f} ms per task** (its task carries a 1024 × 1024 PNG back)"
              + (": below the noise of the run (a worker also overlaps its rendering with the client's "
                 "writing, which serial cannot)." if sweep_task_ms <= 0 else "."),
              f"- An empty task (Dask alone: submit, schedule, run, result) on 1 worker: "
              f"**{overhead['empty_task_ms']:.2f} ms**."]

    busy = measured["serial_cores_busy"]
    lp_rows = [r for r in rows if r["lp_num_threads"] == "1"]
    lines += ["", "## What limits it on this machine", "",
              f"This machine has {env['cpus']} cores. A serial render is already parallel: lavapipe "
              "rasterizes on its own threads (`LP_NUM_THREADS`, by default one per core), so the "
              f"serial process keeps **{busy['animation']:.2f} cores** busy on the animation and "
              f"**{busy['sweep']:.2f}** on the sweep (CPU time of the process ÷ wall time). "
              f"Workers add no cores: {env['cpus']} cores are the ceiling, whatever the worker count, "
              "and more workers than cores only share them (each worker's lavapipe starts as many "
              "threads as there are cores). What workers can still win here is the part of a frame "
              "that is not lavapipe's threads — Python, scene evaluation, PNG encoding — overlapped with "
              "another worker's rasterizing; what they cost is the per-task overhead and the "
              "processes' start.", "",
              "With `LP_NUM_THREADS=1` on the workers (one rasterizer thread each: the cores go to the "
              "workers instead of to lavapipe):", "",
              "| workload | workers | LP_NUM_THREADS | median s | frames/s | speedup vs serial |", "|---|---|---|---|---|---|"]
    for row in sorted(lp_rows + [r for r in _main_rows(rows) if r["cluster"] == "LocalCluster" and r["workers"] <= 2],
                      key=lambda r: (r["workload"], r["workers"], r["lp_num_threads"])):
        speedup, _ = _speed(row, _serial(rows, row["workload"]))
        lines.append(f"| {row['workload']} | {row['workers']} | {row['lp_num_threads']} | {row['median_s']:.2f} | "
                     f"{row['fps']:.1f} | {speedup:.2f} |")

    def speedup_of(workload: str, workers: int, lp: str) -> float | None:
        found = [r for r in rows if r["workload"] == workload and r["cluster"] == "LocalCluster"
                 and r["workers"] == workers and r["lp_num_threads"] == lp
                 and (workload == "sweep" or r["chunk"] == CHUNK_FRAMES)]
        return _speed(found[0], _serial(rows, workload))[0] if found else None

    one_thread, default = speedup_of("animation", 2, "1"), speedup_of("animation", 2, "default")
    if one_thread is not None and default is not None:
        lines += ["", f"Here 2 workers with one lavapipe thread each reach {one_thread:.2f}× serial on the "
                  f"animation against {default:.2f}× with lavapipe's default: with k workers on an M-core "
                  "machine, `LP_NUM_THREADS` = M / k keeps k × M rasterizer threads from fighting over M "
                  "cores (set it in the workers' environment)."]
    localhost_one = {r["workload"]: r for r in rows if r["cluster"] == "localhost" and r["workers"] == 1}
    lines += ["", "## Expected scaling on a cluster of N machines", "",
              "A model from the figures above, for N machines each running one worker "
              "(`dask worker --nthreads 1`, lavapipe on all of its cores) as fast as this machine "
              "serially, and one client writing the files: batch time = the longest of "
              "(a) the workers: ⌈tasks ÷ N⌉ × (frames per task × serial frame time + per-task overhead), "
              "(b) the client: every frame's receive-and-write time (the client's CPU per frame on the "
              "1-worker localhost cluster) or its bytes through a 1 Gbit/s link, whichever is longer, "
              "(c) the scheduler: tasks × the empty-task time. Speedup against one machine serially.", ""]
    scheduler_task_s = overhead["empty_task_ms"] / 1e3
    for workload in ("animation", "sweep"):
        serial = _serial(rows, workload)
        frames = counts[workload]
        frame_s = serial["median_s"] / frames
        if workload == "animation":
            measured_ms = task_ms if task_ms is not None else overhead["per_task_ms"]
            candidates = sorted({c for c in CHUNK_CANDIDATES if c <= frames})
        else:
            # One frame per task; below the noise, the animation's figure stands in.
            measured_ms = sweep_task_ms if sweep_task_ms > 0 else (task_ms or overhead["per_task_ms"])
            candidates = [1]
        task_s = max(measured_ms, 0.0) / 1e3
        client_frame_s = localhost_one[workload]["client_cpu_s"] / frames
        frame_bytes = serial["bytes"] / frames
        one = frames * frame_s
        chosen = []
        for machines in MACHINES:
            time_s, chunk = min((model(frames, frame_s, c, task_s, client_frame_s, scheduler_task_s, frame_bytes,
                                       machines), c) for c in candidates)
            chosen.append((machines, chunk, time_s))
        lines += [f"**{workload}** ({frames} frames, {frame_s * 1e3:.1f} ms per frame serially, "
                  f"{task_s * 1e3:.1f} ms per task{'' if measured_ms == sweep_task_ms or workload == 'animation' else ' (the animation’s: the sweep’s own was below the noise)'}, "
                  f"scheduler {scheduler_task_s * 1e3:.1f} ms per task, client {client_frame_s * 1e3:.2f} ms and "
                  f"{frame_bytes / 1e3:.0f} kB per frame)"
                  + (", each N with the chunk size the model finds best:" if len(candidates) > 1 else ":"), "",
                  "| machines | " + " | ".join(str(n) for n in MACHINES) + " |",
                  "|---|" + "---|" * len(MACHINES)]
        if len(candidates) > 1:
            lines.append("| frames per task | " + " | ".join(str(c) for _, c, _ in chosen) + " |")
        lines.append("| speedup | " + " | ".join(f"{one / t:.1f}" for _, _, t in chosen) + " |")
        lines.append("| efficiency | " + " | ".join(f"{one / t / n:.2f}" for n, _, t in chosen) + " |")
        limit = 1 / max(client_frame_s, frame_bytes / LINK_BYTES_S)
        lines += ["", f"The client alone caps it at about {limit:.0f} frames/s ({limit * frame_s:.0f} machines' worth); "
                  f"the scheduler at {1 / scheduler_task_s:.0f} tasks/s (the empty task's time, measured on 1 "
                  "worker here: an upper bound of the scheduler's own cost); and a batch of "
                  f"{frames} frames has at most {frames} tasks to spread.", ""]
    lines += ["The per-task overhead and the scheduler's figure were measured on 2 shared cores, where "
              "the client, the scheduler and the workers take CPU from one another: on a cluster, where "
              "they have machines of their own, both should be smaller, and the model's efficiency is a "
              "floor. A longer batch (thousands of frames) keeps the workers' term in front for many more "
              "machines: the speedup grows with the frames per machine, as long as each machine gets "
              "several chunks.", ""]
    return "\n".join(lines) + "\n"
