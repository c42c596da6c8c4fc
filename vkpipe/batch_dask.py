"""Batches on Dask distributed: the client, the worker plugin, the tasks and the faults.

``open_client(jobs=N)`` starts a LocalCluster of N worker processes (one thread each);
``open_client(scheduler=ADDRESS)`` connects to a running scheduler. ``iter_chunks`` submits
one task per chunk (batch_tasks.render_chunk) and hands each result back as it completes.

Faults: a worker that dies mid-batch loses its tasks to the scheduler, which runs them
again on another worker (up to distributed's ``allowed-failures``; a task that keeps
killing workers is a ClusterError). No worker for ``grace`` seconds, or a scheduler that
cannot be reached or goes away, is a ClusterError (exit 3) naming the address. A task's
own error (a SceneError of a frame, a validation message) stops the batch with that error.
Dask and distributed are imported only inside these functions.
"""
from __future__ import annotations

import contextlib
import logging
import os
import signal
import threading
import time
import uuid
from typing import Any, Iterator, Sequence

from .errors import ClusterError, SceneError, VkpipeError

CONNECT_TIMEOUT_S = 10.0        # to reach a scheduler (VKPIPE_SCHEDULER_TIMEOUT overrides)
WORKER_GRACE_S = 30.0           # with no worker this long, the batch fails (VKPIPE_WORKER_GRACE)
_POLL_S = 0.05
_CHECK_S = 1.0
_QUIET_LOGGERS = ("distributed", "tornado", "asyncio", "bokeh")


def _seconds(variable: str, default: float) -> float:
    text = os.environ.get(variable)
    try:
        return float(text) if text else default
    except ValueError:
        return default


def connect_timeout() -> float:
    return _seconds("VKPIPE_SCHEDULER_TIMEOUT", CONNECT_TIMEOUT_S)


def worker_grace() -> float:
    return _seconds("VKPIPE_WORKER_GRACE", WORKER_GRACE_S)


@contextlib.contextmanager
def quiet_logs() -> Iterator[None]:
    """distributed logs a killed worker, a restart, a closing cluster on stderr: a batch
    reports on its own terms (one line, exit code), so those are kept below CRITICAL
    (VKPIPE_DEBUG=1 leaves them)."""
    if os.environ.get("VKPIPE_DEBUG"):
        yield
        return
    import distributed  # noqa: F401  (it sets its loggers' levels when first imported)

    # A child logger with a level of its own (distributed.client) logs past its parent's
    # level into the parent's handlers: every one of them, and their handlers, is quieted.
    names = [name for name in logging.root.manager.loggerDict
             if name.split(".")[0] in _QUIET_LOGGERS] + list(_QUIET_LOGGERS)
    loggers = [logging.getLogger(name) for name in dict.fromkeys(names)]
    handlers = [handler for logger in loggers for handler in logger.handlers]
    saved = [(thing, thing.level) for thing in (*loggers, *handlers)]
    for thing, _ in saved:
        thing.setLevel(logging.CRITICAL + 1)
    try:
        yield
    finally:
        if not _silenced:
            for thing, level in saved:
                thing.setLevel(level)


_silenced: list = []


def silence_logs() -> None:
    """Keep distributed's logs off stderr for the rest of this process (the command line:
    a client that lost its scheduler still logs from its own thread as the process ends)."""
    if not os.environ.get("VKPIPE_DEBUG"):
        _silenced.append(True)


@contextlib.contextmanager
def open_client(jobs: int | None = None, scheduler: str | None = None, *,
                timeout: float | None = None) -> Iterator[Any]:
    """A distributed.Client: on a LocalCluster of ``jobs`` worker processes (one thread
    each), or on the scheduler at ``scheduler`` (``tcp://HOST:8786``); None for neither
    (a serial batch). ClusterError naming the address when it cannot be reached."""
    if jobs is not None and scheduler is not None:
        raise VkpipeError("give jobs or scheduler, not both")
    if jobs is None and scheduler is None:
        yield None
        return
    with quiet_logs(), contextlib.ExitStack() as stack:
        from distributed import Client

        if scheduler is not None:
            check_address(scheduler)
            limit = connect_timeout() if timeout is None else timeout
            try:
                client = Client(scheduler, timeout=limit, set_as_default=False)
            except (OSError, TimeoutError, ValueError) as error:    # ValueError: an address it cannot parse
                raise ClusterError(f"cannot reach the Dask scheduler at {scheduler}: {error}") from None
            stack.callback(_close_quietly, client)
        else:
            if jobs < 1:
                raise VkpipeError(f"jobs must be >= 1, got {jobs}")
            try:
                cluster = _local_cluster(jobs)
            except Exception as error:      # distributed's own: RuntimeError, TimeoutError, OSError ...
                raise ClusterError(f"cannot start {jobs} local Dask worker{'s' if jobs > 1 else ''}: "
                                   f"{type(error).__name__}: {error}") from None
            stack.callback(_close_quietly, cluster)
            client = Client(cluster, set_as_default=False)
            stack.callback(_close_quietly, client)
        yield client


def _local_cluster(workers: int):
    from distributed import LocalCluster

    # lavapipe starts one rasterizer thread per core in every process: k workers would run
    # k x cores threads on the cores. Each gets its share instead, unless the user chose
    # (2 workers on 2 cores: 1.63x serial against 1.33x, docs/batch.md; the bytes are the same).
    env = {} if "LP_NUM_THREADS" in os.environ else {"LP_NUM_THREADS": str(max(1, (os.cpu_count() or 1) // workers))}
    return LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, env=env,
                        dashboard_address=None, worker_dashboard_address=None,
                        # no dashboard; its HTTP server (health, metrics) on a free
                        # port rather than a warning when 8787 is taken
                        scheduler_kwargs={"dashboard_address": ":0"},
                        preload=["vkpipe.batch_tasks"],      # its dask_setup: no SIGINT
                        silence_logs=logging.CRITICAL + 1 if not os.environ.get("VKPIPE_DEBUG")
                        else logging.WARNING)


def check_address(address: str) -> None:
    """A SceneError (bad input, exit 2) for an address distributed cannot parse."""
    from distributed.comm.addressing import parse_address, parse_host_port

    try:
        scheme, location = parse_address(address)
        if scheme in ("tcp", "tls", "ws", "wss"):
            parse_host_port(location)
    except (ValueError, TypeError) as error:
        raise SceneError(f"--scheduler {address!r} is not a scheduler address: {error}",
                         hint="e.g. tcp://HOST:8786") from None


def _close_quietly(thing) -> None:
    with contextlib.suppress(Exception):
        thing.close()


def address_of(client) -> str:
    try:
        return client.scheduler.address
    except AttributeError:
        return str(getattr(client, "scheduler", "the scheduler"))


def register_renderer(client, device: str | None = None) -> None:
    """Give each worker (also those that join later) one Renderer for its life."""
    from . import batch_tasks

    # The client's VKPIPE_VALIDATION=1 turns the layer on in every worker (a worker's own
    # environment decides otherwise).
    validation = True if os.environ.get("VKPIPE_VALIDATION", "") not in ("", "0") else None
    plugin = batch_tasks.RendererPlugin(device=device, validation=validation)
    try:
        client.register_plugin(plugin, name=batch_tasks.PLUGIN_NAME)   # idempotent: the class says so
    except (OSError, TimeoutError) as error:
        raise ClusterError(f"lost the Dask scheduler at {address_of(client)}: {error}") from None


def worker_count(client) -> int:
    """The workers the scheduler knows now (ClusterError when it cannot be asked)."""
    try:
        return len(client.nthreads())
    except (OSError, TimeoutError) as error:
        raise ClusterError(f"lost the Dask scheduler at {address_of(client)}: {error}") from None


def iter_chunks(client, work: Sequence[tuple[Any, Sequence[int | None]]], task_options: dict, *,
                device: str | None = None, grace: float | None = None,
                task: Any = None) -> Iterator[tuple[int, list]]:
    """Submit one task per (job, frames) of ``work`` (``task``, batch_tasks.render_chunk by
    default); yield (position in work, results) as each completes (any order). Raises the
    first task's error, or ClusterError; the tasks left are cancelled when the caller stops
    early."""
    from distributed import as_completed

    from .batch_tasks import render_chunk

    task = render_chunk if task is None else task
    grace = worker_grace() if grace is None else grace
    address = address_of(client)
    with quiet_logs():
        register_renderer(client, device)
        batch = uuid.uuid4().hex[:12]
        futures = {}
        for index, (job, frames) in enumerate(work):
            first = frames[0] if frames[0] is not None else 0
            key = f"vkpipe-{job.name}-{job.sweep if job.sweep is not None else ''}-{first}-{batch}-{index}"
            future = client.submit(task, job, list(frames), **task_options, key=key, pure=False)
            futures[future] = index
        # The results come on the client's own loop, with no time limit (a large one takes
        # as long as its transfer takes; one lost with its worker is computed again and
        # fetched then), while this thread polls and runs the health checks.
        pending = as_completed(list(futures), loop=client.loop, with_results=True, raise_errors=False)
        health = ClusterHealth(client, address, grace)
        next_check = time.monotonic() + _CHECK_S
        interrupted = _InterruptFlag()
        try:
            while not pending.is_empty():
                interrupted.check()
                done = pending.next_batch(block=False)
                for future, result in done:
                    results = _outcome(future, result, address)
                    index = futures.pop(future)
                    future.release()
                    yield index, results
                now = time.monotonic()
                if now >= next_check:
                    next_check = now + _CHECK_S
                    health.check()
                if not done:
                    time.sleep(_POLL_S)
        finally:
            interrupted.restore()
            if futures:
                with contextlib.suppress(Exception):
                    client.cancel(list(futures), force=True)


class _InterruptFlag:
    """Ctrl-C during a batch, remembered: the KeyboardInterrupt Python raises can land in
    code that swallows it (a finalizer, a library's broad except) and the batch would then
    run to its end; the wait for results raises it again at its next poll. Only in the main
    thread (where Python delivers signals); elsewhere it does nothing."""

    def __init__(self) -> None:
        self.raised = False
        self.installed = threading.current_thread() is threading.main_thread()
        # (None: a handler not set from Python, put back as the default.)
        self.previous = signal.signal(signal.SIGINT, self._handle) if self.installed else None

    def _handle(self, signum, frame) -> None:
        self.raised = True
        raise KeyboardInterrupt

    def check(self) -> None:
        if self.raised:
            raise KeyboardInterrupt

    def restore(self) -> None:
        if self.installed:
            signal.signal(signal.SIGINT, signal.SIG_DFL if self.previous is None else self.previous)
            self.installed = False


class ClusterHealth:
    """The checks a wait for results runs now and then: a ClusterError when the client has
    lost the scheduler, or when no worker has been connected for ``grace`` seconds (a
    cluster whose workers all died would otherwise keep the tasks waiting for ever)."""

    def __init__(self, client, address: str, grace: float) -> None:
        self.client, self.address, self.grace = client, address, grace
        self.no_workers_since: float | None = None

    def check(self) -> None:
        if self.client.status not in ("running", "connecting", "newly-created"):
            raise ClusterError(f"lost the Dask scheduler at {self.address}")
        now = time.monotonic()
        if worker_count(self.client):
            self.no_workers_since = None
        elif self.no_workers_since is None:
            self.no_workers_since = now
        elif now - self.no_workers_since > self.grace:
            raise ClusterError(f"no Dask worker at {self.address} for {self.grace:g} s")


def _outcome(future, result: Any, address: str) -> list:
    """The results of a finished task (``result``, fetched by as_completed). Raises the
    task's own error, or ClusterError for what the cluster did to it."""
    from distributed.scheduler import KilledWorker

    if future.status == "error":
        error = future.exception()
        if isinstance(error, KilledWorker):
            raise ClusterError(f"a task of the batch was on {_allowed_failures()} workers that died, at "
                               f"{address} ({error})") from None
        if isinstance(error, ImportError) and (error.name or "").startswith("vkpipe"):
            raise ClusterError(f"a Dask worker at {address} cannot import {error.name}: install vkpipe on "
                               "every worker (pip install 'vkpipe[batch]'), the version of this client") from None
        raise error
    if future.cancelled() or isinstance(result, BaseException):
        # Cancelled by someone else than this batch: the scheduler restarted or forgot it.
        raise ClusterError(f"lost the Dask scheduler at {address}: the batch's tasks were cancelled") from None
    return result


def _allowed_failures() -> int:
    import dask

    return int(dask.config.get("distributed.scheduler.allowed-failures", 3)) + 1
