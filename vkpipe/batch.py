"""Many frames and scenes in one batch, serially or on Dask distributed.

    from vkpipe.batch import render_many, open_client
    for (name, frame), image in render_many("flag.toml", frames=range(0, 24)):
        ...                                               # in key order, serially here
    with open_client(jobs=2) as client:                   # a LocalCluster of 2 worker processes
        paths = render_many({"a": "a.toml", "b": "b.toml"}, frames=(0, 48),
                            output="out/{name}_####.png", client=client)

A batch is jobs (a scene, or a sweep variant of one, and its frames) cut into chunks of
consecutive frames (``CHUNK_FRAMES``); each chunk is one task, ``batch_tasks.render_chunk``,
run in this process for a serial batch and on a worker otherwise: the same code path, so
every file is byte-identical to a serial render. A worker keeps one Renderer for its life
(``worker_renderer()``) and the scenes it has seen, so a chunk's animation state stays
warm. A task returns the encoded files (vkpipe.outputs.render_outputs); this process
writes each atomically, so the workers need no shared output folder (but do need the
files a scene reads, textures and meshes, at the same paths). Every scene and every frame
is checked here before anything renders (vkpipe.batch_jobs).

Dask and distributed are imported only when a client is used (``pip install 'vkpipe[batch]'``).
"""
from __future__ import annotations

import contextlib
import math
import sys
import time
from collections.abc import Iterator, Sequence
from typing import Any

from .batch_dask import open_client, worker_count
from .batch_jobs import SceneJob, api_jobs, chunks, file_jobs, parse_sweep
from .batch_tasks import ValidationFailure, close_process_renderer, render_chunk, use_process_device, worker_renderer

__all__ = ["CHUNK_FRAMES", "render_many", "open_client", "worker_renderer", "run_jobs", "file_jobs",
           "parse_sweep", "ValidationFailure", "close_process_renderer"]

# Frames per task. Longer chunks keep a worker's animation state warm and amortise the
# per-task overhead; shorter ones balance the load at the end of a batch
# (benchmarks/results/batch.md measures it).
CHUNK_FRAMES = 8
LOG_INTERVAL_S = 2.0


def render_many(scenes: Any, *, frames: Any = None, output: str | None = None, aovs: Sequence[str] = (),
                layers: bool = False, client: Any = None, jobs: int | None = None, scheduler: str | None = None,
                chunk_frames: int | None = None, progress: bool = False):
    """Render many scenes and frames as one batch.

    - ``scenes``: a Scene or a scene file's path, a sequence of them, or a mapping
      name -> Scene or path. A name is the file's stem (``{name}`` of ``output``).
    - ``frames``: None (each scene as given, one image: key frame None), a range,
      (start, stop), ``"START:STOP"`` or a frame number.
    - ``output``: a path as the CLI's ``-o`` (``{name}``, ``####`` for the frame; .png or
      .exr): the files are written (atomically) and their paths returned, in key order.
      Without it, an iterator of ((name, frame), image) in key order: the uint8 image of
      Renderer.render(), or render_layers' dict of float arrays with ``layers`` or ``aovs``.
    - ``aovs``: AOV names (vkpipe.outputs.AOV_NAMES) or "depth,normal".
    - ``client``: a distributed.Client to run on; else ``jobs`` (a LocalCluster of that
      many worker processes, for this call) or ``scheduler`` (an address); else serial,
      on ``worker_renderer()`` of this process.
    - ``chunk_frames``: frames per task (default CHUNK_FRAMES, fewer for a short batch on
      several workers); ``progress``: a bar (or a line log) on stderr.

    Bad input is a SceneError before anything renders; a cluster that cannot be reached or
    loses every worker a ClusterError."""
    from .outputs import parse_aovs

    aovs = parse_aovs(aovs) if aovs else ()
    batch = api_jobs(scenes, frames=frames, output=output, aovs=aovs)
    mode = _progress_mode(progress)
    if output is not None:
        from .outputs import output_files

        run_jobs(batch, aovs=aovs, client=client, workers=jobs, scheduler=scheduler, chunk_frames=chunk_frames,
                 progress=mode)
        return [path for job in batch for frame in job.frame_list()
                for path in output_files(job.output_path(frame), aovs)]
    return _images(batch, aovs, layers, client, jobs, scheduler, chunk_frames, mode)


def _images(batch, aovs, layers, client, workers, scheduler, chunk_frames, mode) -> Iterator:
    results: dict = {}
    order = [(i, frame) for i, job in enumerate(batch) for frame in job.frame_list()]
    position = 0

    def take(index: int, job: SceneJob, chunk: list) -> None:
        for frame, image in chunk:
            results[(index, frame)] = image

    # The chunks come back in any order; they are handed on in key order as soon as the
    # next one is in, each dropped once handed on.
    for _ in run_jobs(batch, aovs=aovs, client=client, workers=workers, scheduler=scheduler,
                      chunk_frames=chunk_frames, progress=mode, encode=False, layers=layers,
                      on_chunk=take, stream=True):
        while position < len(order) and order[position] in results:
            index, frame = order[position]
            yield (batch[index].name, frame), results.pop(order[position])
            position += 1


def run_jobs(batch: Sequence[SceneJob], *, aovs: Sequence[str] = (), client: Any = None, workers: int | None = None,
             scheduler: str | None = None, chunk_frames: int | None = None, progress: str | None = None,
             encode: bool = True, layers: bool = False, stats: bool = False, device: str | None = None,
             written: list | None = None, on_chunk=None, stream: bool = False):
    """Run ``batch``: every chunk rendered (here, or on ``client`` / a LocalCluster of
    ``workers`` / ``scheduler``); with ``encode`` each frame's files written as they come
    (their paths appended to ``written``), else ``on_chunk(job index, job, results)``.
    ``progress``: None, "bar" or "log". Returns [(path, stats)] of every frame when
    ``stats``. With ``stream``, a generator of those lists, one per chunk done."""
    runner = _run(batch, aovs, client, workers, scheduler, chunk_frames, progress, encode, layers, stats, device,
                  written, on_chunk)
    if stream:
        return runner
    return [item for chunk in runner for item in chunk]


def _run(batch, aovs, client, workers, scheduler, chunk_frames, progress, encode, layers, stats, device,
         written, on_chunk) -> Iterator[list]:
    options = {"aovs": tuple(aovs), "encode": encode, "layers": layers, "stats": stats}
    total = sum(len(job.frame_list()) for job in batch)
    with open_client(workers, scheduler) if client is None else contextlib.nullcontext(client) as active:
        running = worker_count(active) if active is not None else 1
        work = chunks(batch, chunk_frames or _chunk_size(batch, running))
        bar = _Progress(total, len(work), progress)
        finished = False
        try:
            if active is None:
                use_process_device(device)
                done = ((position, render_chunk(batch[index], frames, **options))
                        for position, (index, frames) in enumerate(work))
            else:
                from .batch_dask import iter_chunks

                done = iter_chunks(active, [(batch[index], frames) for index, frames in work], options,
                                   device=device)
            # closing: on an error or Ctrl-C, iter_chunks cancels its tasks here, while the
            # client is still open, not when the generator is collected after it closed.
            with contextlib.closing(done):
                yield from _collect(done, batch, work, encode, stats, written, on_chunk, bar)
            finished = True
        finally:
            bar.close(finished)


def _collect(done, batch, work, encode, stats, written, on_chunk, bar) -> Iterator[list]:
    from .outputs import write_outputs

    for position, results in done:
        index = work[position][0]
        job, frame_stats = batch[index], []
        if encode:
            for frame, files in results:
                if stats:
                    files, measured = files
                    frame_stats.append((job.output_path(frame), measured))
                write_start = time.perf_counter()
                paths = write_outputs(files)
                if stats:
                    measured["write_ms"] = round((time.perf_counter() - write_start) * 1e3, 3)
                if written is not None:
                    written.extend(paths)
        elif on_chunk is not None:
            on_chunk(index, job, results)
        bar.update(len(results))
        yield frame_stats


def _chunk_size(batch: Sequence[SceneJob], workers: int) -> int:
    """CHUNK_FRAMES, or fewer when the batch is short: about two chunks per worker at the
    least, so that no worker waits while one renders a long last chunk."""
    if workers <= 1:
        return CHUNK_FRAMES
    longest = max(len(job.frame_list()) for job in batch)
    return max(1, min(CHUNK_FRAMES, math.ceil(longest / (2 * workers)), longest))


def _progress_mode(progress: Any) -> str | None:
    if not progress:
        return None
    if progress in ("bar", "log"):
        return progress
    return "bar" if sys.stderr.isatty() else "log"


class _Progress:
    """One bar for the whole batch on a terminal (tqdm); else, for a batch of more than
    one task, a plain line at most every LOG_INTERVAL_S and a last line."""

    def __init__(self, frames: int, tasks: int, mode: str | None) -> None:
        self.frames, self.done, self.mode = frames, 0, mode
        self.started = self.last = time.monotonic()
        self.bar = None
        if mode == "bar" and frames > 1:
            try:
                from tqdm import tqdm

                self.bar = tqdm(total=frames, unit="frame", desc="vkpipe", file=sys.stderr, leave=False)
            except ImportError:
                self.mode = "log"
        if self.mode == "log" and tasks <= 1:
            self.mode = None

    def update(self, count: int) -> None:
        self.done += count
        if self.bar is not None:
            self.bar.update(count)
        elif self.mode == "log":
            now = time.monotonic()
            if now - self.last >= LOG_INTERVAL_S and self.done < self.frames:
                self.last = now
                self._line(now)

    def _line(self, now: float, last: bool = False) -> None:
        elapsed = max(now - self.started, 1e-9)
        rate = self.done / elapsed
        tail = f" in {elapsed:.1f} s" if last else ""
        print(f"vkpipe: {self.done}/{self.frames} frames{tail}, {rate:.2f} frames/s", file=sys.stderr, flush=True)

    def close(self, finished: bool = True) -> None:
        """The last line is for a batch that finished: a failed one ends with its error alone."""
        if self.bar is not None:
            self.bar.close()
        elif self.mode == "log" and self.done and finished:
            self._line(time.monotonic(), last=self.done == self.frames)
