"""``vkpipe bench`` and ``vkpipe study`` on a Dask client: their independent pieces of work
(a scene's sweep, a study) as tasks on the workers, the results gathered in order.

A task runs on the worker's own Renderer (``vkpipe.batch.worker_renderer()``: the one a
worker keeps for its life) and returns data, never writes: the client writes every file,
so workers need no shared output folder. Dask and distributed are imported by the client
the caller made; this module imports neither.
"""
from __future__ import annotations

import contextlib
import threading
import uuid
from typing import Any, Callable, Iterator, Sequence

from ..errors import ClusterError

_CHECK_S = 1.0        # how often the scheduler and its workers are looked at while waiting


_lock = threading.Lock()
_checked: dict[int, int] = {}     # id(renderer) -> its validation messages a task has looked at


def worker_renderer():
    """The Renderer this worker keeps for its life (vkpipe.batch.worker_renderer)."""
    from ..batch import worker_renderer as kept

    return kept()


def unchecked_from(renderer) -> int:
    """The index of the renderer's first validation message no task has looked at yet: 0 on
    its first task, so the messages of its creation count too."""
    with _lock:
        return _checked.get(id(renderer), 0)


def checked(renderer) -> None:
    """Every validation message of the renderer so far has been looked at (by this task)."""
    with _lock:
        _checked[id(renderer)] = len(renderer.validation_messages)


def run_in_order(client, function: Callable, argument_lists: Sequence[tuple], *, label: str,
                 device: str | None = None, grace: float | None = None) -> Iterator[Any]:
    """Submit ``function(*arguments)`` for each of ``argument_lists`` to ``client`` at once,
    then yield the results in the order given (each as soon as it and those before it
    are done). The workers get vkpipe's renderer plugin first (one Renderer each for
    life, on ``device``; vkpipe.batch_dask.register_renderer). A task that raises
    re-raises here; a task lost with the workers that ran it, no worker for ``grace``
    seconds (vkpipe.batch_dask.worker_grace), or a lost scheduler is a ClusterError
    naming the scheduler's address. Tasks not yet done are cancelled when the caller
    stops early."""
    from ..batch_dask import address_of, quiet_logs, register_renderer, worker_grace

    grace = worker_grace() if grace is None else grace
    address = address_of(client)
    with quiet_logs():
        register_renderer(client, device)
        run = uuid.uuid4().hex[:8]
        # pure=False: the same arguments twice (one scene given twice) are two tasks.
        futures = [client.submit(function, *arguments, key=f"vkpipe-{label}-{index}-{run}", pure=False)
                   for index, arguments in enumerate(argument_lists)]
        try:
            for future in futures:
                yield _wait(future, client, address, grace)
        finally:
            left = [f for f in futures if not f.done()]
            if left:
                with contextlib.suppress(Exception):
                    client.cancel(left, force=True)


def _wait(future, client, address: str, grace: float) -> Any:
    """The future's result, checking the scheduler and its workers every _CHECK_S while
    waiting. A done future can still wait: when the worker holding its result dies before
    the result is fetched, the task runs again (distributed logs "Couldn't gather"), and
    with no worker left it would wait for ever."""
    from distributed.client import FutureCancelledError
    from distributed.scheduler import KilledWorker

    from ..batch_dask import ClusterHealth

    health = ClusterHealth(client, address, grace)
    while True:
        try:
            return future.result(timeout=_CHECK_S)
        except TimeoutError:
            pass
        except KilledWorker as error:
            raise ClusterError(f"a task was lost with every worker that ran it, at {address} ({error})") from None
        except FutureCancelledError:
            raise ClusterError(f"lost the Dask scheduler at {address}: the tasks were cancelled") from None
        except OSError as error:
            raise ClusterError(f"lost the Dask scheduler at {address}: {error}") from None
        health.check()
