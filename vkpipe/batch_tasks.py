"""The task of a batch, and the Renderer it runs on.

``render_chunk`` renders a chunk of consecutive frames of one job. It is the one code
path of every batch: called in this process for a serial batch, run by a Dask worker
otherwise. It renders on ``worker_renderer()``: the Renderer a worker keeps for its whole
life (``RendererPlugin``, a distributed.WorkerPlugin), or this process's own outside
Dask. A worker also keeps the scenes it has unpickled (by their digest), so the objects
of a scene are the same Python objects from one chunk to the next and the renderer's
meshes, textures and pipelines stay warm.

Any Vulkan validation message during a chunk fails it (``ValidationFailure``), as a
serial render does. Dask and distributed are imported only inside functions; the plugin
class is made on first use (``RendererPlugin`` below is a module attribute made by
``__getattr__``, so pickle finds it by name on a worker).
"""
from __future__ import annotations

import pickle
import sys
import threading
from collections import OrderedDict
from typing import Any, Sequence

from .errors import SceneError, VkpipeError, one_line

PLUGIN_NAME = "vkpipe-renderer"
SCENE_CACHE_SIZE = 16          # scenes a worker keeps unpickled (a sweep's variants come and go)

_lock = threading.Lock()
_process: dict[str, Any] = {"renderer": None, "device": None}
_scenes: "OrderedDict[str, Any]" = OrderedDict()
_reported: dict[int, int] = {}       # id(renderer) -> its validation messages already reported


class ValidationFailure(VkpipeError):
    """Vulkan validation messages while a chunk rendered: the batch fails (exit 1)."""

    def __init__(self, messages: Sequence[str], where: str = "") -> None:
        self.messages, self.where = list(messages), where
        super().__init__(one_line(f"{len(self.messages)} Vulkan validation message(s){where}: {self.messages[0]}"))

    def __reduce__(self):
        return (ValidationFailure, (self.messages, self.where))


def render_chunk(job, frames: Sequence[int | None], aovs: Sequence[str] = (), *, encode: bool = True,
                 layers: bool = False, stats: bool = False) -> list[tuple[int | None, Any]]:
    """Render ``frames`` of ``job`` (a batch_jobs.SceneJob) on this worker's Renderer.

    Returns (frame, result) per frame: with ``encode``, result is {path: bytes}, every file
    of that frame's output (vkpipe.outputs.render_outputs: nothing written here); else the
    uint8 image of render(), or render_layers' dict when ``layers`` or ``aovs``. With
    ``stats``, each result is (result, the render's stats dict)."""
    from .scene import scene_at

    renderer = worker_renderer()
    scene = job_scene(job)
    results = []
    for frame in frames:
        frame_stats: dict | None = {} if stats else None
        try:
            frame_scene = scene if frame is None else scene_at(scene, frame)
            if encode:
                from .outputs import render_outputs

                result: Any = {str(path): data for path, data in
                               render_outputs(renderer, frame_scene, job.output_path(frame), aovs,
                                              stats=frame_stats).items()}
            elif layers or aovs:
                result = renderer.render_layers(frame_scene, tuple(aovs), stats=frame_stats)
            else:
                result = renderer.render(frame_scene, stats=frame_stats)
        except SceneError as error:
            from .batch_jobs import at_frame

            raise at_frame(error, job.label, frame) from None
        results.append((frame, (result, frame_stats) if stats else result))
    # Every message since the last chunk's check, those of the renderer's creation included.
    with _lock:
        messages = renderer.validation_messages
        before, _reported[id(renderer)] = _reported.get(id(renderer), 0), len(messages)
    if messages[before:]:
        raise ValidationFailure(messages[before:], _where())
    return results


def job_scene(job) -> Any:
    """The job's Scene: the one it was made from in this process, else the one this
    worker unpickled from its payload before (same objects: warm caches), else unpickled."""
    if job.scene is not None:
        return job.scene
    with _lock:
        scene = _scenes.get(job.token)
        if scene is None:
            scene = _scenes[job.token] = pickle.loads(job.payload)
            while len(_scenes) > SCENE_CACHE_SIZE:
                _scenes.popitem(last=False)
        else:
            _scenes.move_to_end(job.token)
        return scene


def worker_renderer():
    """The Renderer this Dask worker keeps for its whole life (made on its first task), or,
    outside a Dask worker, this process's own (made on first use, closed by
    ``close_process_renderer`` or at exit)."""
    worker = current_worker()
    if worker is not None:
        plugin = worker.plugins.get(PLUGIN_NAME)
        if plugin is not None:
            return plugin.renderer()
    with _lock:
        if _process["renderer"] is None:
            from .renderer import Renderer

            _process["renderer"] = Renderer(_process["device"])
            import atexit

            atexit.register(close_process_renderer)
        return _process["renderer"]


def use_process_device(device: str | None) -> None:
    """The device substring the process's own renderer is made with (the CLI's --device);
    a renderer already made on another device is closed."""
    with _lock:
        if device != _process["device"] and _process["renderer"] is not None:
            _reported.pop(id(_process["renderer"]), None)
            _process["renderer"].close()
            _process["renderer"] = None
        _process["device"] = device


def close_process_renderer() -> None:
    with _lock:
        renderer, _process["renderer"] = _process["renderer"], None
        _reported.pop(id(renderer), None)
    if renderer is not None:
        renderer.close()


def current_worker():
    """The distributed.Worker running this code, or None (without importing distributed
    when nothing has)."""
    if "distributed" not in sys.modules:
        return None
    from distributed import get_worker

    try:
        return get_worker()
    except ValueError:
        return None


def _where() -> str:
    worker = current_worker()
    return f" on worker {worker.address}" if worker is not None else ""


def dask_setup(worker) -> None:
    """The preload of a LocalCluster's workers (batch_dask.open_client): the client is in
    charge of them, so a Ctrl-C at the terminal, which reaches the whole process group,
    stops the batch through the client rather than killing each worker with a traceback."""
    import signal

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)


def _make_plugin_class():
    from distributed import WorkerPlugin

    class RendererPlugin(WorkerPlugin):
        """Keeps one vkpipe Renderer for the life of a Dask worker (made on the first task
        that asks, so a worker starts fast; closed when the worker closes)."""

        idempotent = True

        def __init__(self, device: str | None = None, validation: bool | None = None) -> None:
            self.device, self.validation = device, validation
            self._renderer = None
            self._lock = threading.Lock()

        def __getstate__(self) -> dict:
            return {"device": self.device, "validation": self.validation}

        def __setstate__(self, state: dict) -> None:
            self.__init__(**state)

        def setup(self, worker) -> None:
            pass

        def renderer(self):
            with self._lock:
                if self._renderer is None:
                    from .renderer import Renderer

                    self._renderer = Renderer(self.device, validation=self.validation)
                return self._renderer

        def teardown(self, worker) -> None:
            with self._lock:
                renderer, self._renderer = self._renderer, None
            with _lock:
                _reported.pop(id(renderer), None)
            if renderer is not None:
                renderer.close()

    RendererPlugin.__module__ = __name__
    RendererPlugin.__qualname__ = "RendererPlugin"
    return RendererPlugin


def __getattr__(name: str):
    # The plugin class subclasses distributed.WorkerPlugin, so it is made when first
    # asked for (here or by pickle on a worker), never by importing this module.
    if name == "RendererPlugin":
        cls = globals()["RendererPlugin"] = _make_plugin_class()
        return cls
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
