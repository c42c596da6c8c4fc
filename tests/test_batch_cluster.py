"""`vkpipe render --scheduler` on a real localhost Dask cluster: a `dask scheduler` and
`dask worker` processes on 127.0.0.1 (free ports), started by each test and killed in
its teardown whatever happens.

- the frames of a cluster render are byte-identical to a serial render's;
- a worker killed mid-run: its tasks run again on the other, exit 0, every file identical;
- every worker killed mid-run: exit 3, one line naming the scheduler's address, and every
  file that was written is whole (identical to the serial one);
- the scheduler killed mid-run: exit 3, one line naming it, the files written whole;
- an address nobody listens on: exit 3, one line naming it, nothing written.

The workers run without a nanny, so a killed worker stays dead (a nanny would start a
new one). Small images, few frames: the whole file takes well under a minute.
"""
from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

import distributed  # noqa: F401  (in the test extra: a missing one fails here, never skips)

BIN = Path(sys.executable).parent
FRAMES = "0:240"
FRAME_COUNT = 240
START_TIMEOUT_S = 60
RUN_TIMEOUT_S = 120
GIVE_UP_S = 45            # a batch that lost every worker, or its scheduler, exits well within this

FLAG = """
[animation]
frames = [0, 240]

[image]
width = 160
height = 120

[camera]
eye = [1.0, 0.6, 3.0]
lookat = [1.0, 0.6, 0.0]
fov = 40.0

[[light]]
position = [5.0, 5.0, 5.0]

[[object]]
surface = "flag"
phase = "0.1 * frame"
tessellation = [100, 50]
cull = "none"
"""


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def dask() -> str:
    return str(BIN / "dask")


def vkpipe() -> str:
    return str(BIN / "vkpipe")


class LocalhostCluster:
    """A scheduler and ``workers`` worker processes on 127.0.0.1, each in its own process
    group (so a kill reaches its children too)."""

    def __init__(self, logs: Path, workers: int) -> None:
        self.logs = logs
        self.scheduler: subprocess.Popen | None = None
        self.workers: list[subprocess.Popen] = []
        # The scheduler picks its own free port (no race with another process for one
        # chosen here) and writes its address to the scheduler file.
        scheduler_file = logs / "scheduler.json"
        self.scheduler = self._start("scheduler", [dask(), "scheduler", "--host", "127.0.0.1", "--port", "0",
                                                   "--scheduler-file", str(scheduler_file), "--no-dashboard",
                                                   "--idle-timeout", "300"])
        self.address = self._read_address(scheduler_file)
        for index in range(workers):
            self.workers.append(self._start(f"worker-{index}", [
                dask(), "worker", "--scheduler-file", str(scheduler_file), "--nthreads", "1", "--no-nanny",
                "--no-dashboard", "--host", "127.0.0.1", "--name", f"worker-{index}", "--death-timeout", "30"]))
        self._wait_for_workers(workers)

    def _read_address(self, scheduler_file: Path) -> str:
        deadline = time.monotonic() + START_TIMEOUT_S
        while time.monotonic() < deadline:
            with contextlib.suppress(OSError, ValueError, KeyError):
                return json.loads(scheduler_file.read_text())["address"]
            if self.scheduler.poll() is not None:
                raise RuntimeError(f"the scheduler exited ({self.scheduler.returncode}): "
                                   f"{(self.logs / 'scheduler.log').read_text()[-2000:]}")
            time.sleep(0.1)
        raise RuntimeError(f"the scheduler wrote no {scheduler_file.name} in {START_TIMEOUT_S} s")

    def _start(self, name: str, args: list[str]) -> subprocess.Popen:
        with open(self.logs / f"{name}.log", "wb") as out:
            return subprocess.Popen(args, stdout=out, stderr=subprocess.STDOUT, start_new_session=True,
                                    env=dict(os.environ, VKPIPE_VALIDATION="1"))

    def _wait_for_workers(self, count: int) -> None:
        from distributed import Client

        with Client(self.address, timeout=START_TIMEOUT_S, set_as_default=False) as client:
            client.wait_for_workers(count, timeout=START_TIMEOUT_S)

    def kill(self, process: subprocess.Popen) -> None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(process.pid, signal.SIGKILL)
        process.wait(timeout=30)

    def close(self) -> None:
        for process in [*self.workers, self.scheduler]:
            if process is not None and process.poll() is None:
                self.kill(process)

    def log_text(self) -> str:
        return "\n".join(f"--- {path.name}\n{path.read_text(errors='replace')[-2000:]}"
                         for path in sorted(self.logs.iterdir()))


@pytest.fixture
def start_cluster(tmp_path):
    made: list[LocalhostCluster] = []

    def start(workers: int = 2) -> LocalhostCluster:
        logs = tmp_path / f"cluster-{len(made)}"
        logs.mkdir()
        cluster = LocalhostCluster.__new__(LocalhostCluster)
        made.append(cluster)            # teardown reaches even a cluster that failed to start
        cluster.__init__(logs, workers)
        return cluster

    yield start
    for cluster in made:
        cluster.close()


@pytest.fixture
def scene(tmp_path) -> Path:
    path = tmp_path / "flag.toml"
    path.write_text(FLAG)
    return path


def render(scene: Path, out: Path, *extra: str, env: dict | None = None) -> subprocess.CompletedProcess:
    out.mkdir(exist_ok=True)
    return subprocess.run([vkpipe(), "render", str(scene), "-o", str(out / "f_####.png"), "--frames", FRAMES,
                           "--quiet", *extra], capture_output=True, text=True, timeout=RUN_TIMEOUT_S,
                          env=dict(os.environ, **(env or {})))


def start_render(scene: Path, out: Path, *extra: str, env: dict | None = None) -> subprocess.Popen:
    out.mkdir(exist_ok=True)
    return subprocess.Popen([vkpipe(), "render", str(scene), "-o", str(out / "f_####.png"), "--frames", FRAMES,
                             "--quiet", *extra], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=dict(os.environ, **(env or {})))


def files(folder: Path) -> dict[str, bytes]:
    return {path.name: path.read_bytes() for path in sorted(folder.iterdir())}


@pytest.fixture
def serial(scene, tmp_path) -> dict[str, bytes]:
    done = render(scene, tmp_path / "serial")
    assert done.returncode == 0, done.stderr
    written = files(tmp_path / "serial")
    assert len(written) == FRAME_COUNT
    return written


def wait_for_first_file(folder: Path, process: subprocess.Popen) -> None:
    deadline = time.monotonic() + RUN_TIMEOUT_S
    while not any(folder.glob("f_*.png")):
        assert process.poll() is None, process.communicate()
        assert time.monotonic() < deadline, "no frame was written"
        time.sleep(0.005)


def test_a_cluster_render_is_byte_identical_to_serial(start_cluster, scene, serial, tmp_path):
    cluster = start_cluster(2)
    done = render(scene, tmp_path / "cluster", "--scheduler", cluster.address, "--chunk-frames", "4")
    assert done.returncode == 0, done.stderr + cluster.log_text()
    assert done.stderr == ""
    assert files(tmp_path / "cluster") == serial


def test_a_worker_killed_mid_run_its_tasks_run_on_the_other(start_cluster, scene, serial, tmp_path):
    cluster = start_cluster(2)
    out = tmp_path / "cluster"
    running = start_render(scene, out, "--scheduler", cluster.address, "--chunk-frames", "4")
    try:
        wait_for_first_file(out, running)
        cluster.kill(cluster.workers[0])
        # Killed while the batch still had frames to render.
        assert running.poll() is None and len(list(out.glob("f_*.png"))) < FRAME_COUNT
        stdout, stderr = running.communicate(timeout=RUN_TIMEOUT_S)
    finally:
        if running.poll() is None:
            running.kill()
            running.wait()
    assert cluster.workers[0].returncode == -signal.SIGKILL
    assert running.returncode == 0, stderr + cluster.log_text()
    assert stderr == ""
    assert files(out) == serial


def test_every_worker_killed_is_exit_3_naming_the_scheduler(start_cluster, scene, serial, tmp_path):
    cluster = start_cluster(2)
    out = tmp_path / "cluster"
    running = start_render(scene, out, "--scheduler", cluster.address, "--chunk-frames", "4",
                           env={"VKPIPE_WORKER_GRACE": "2"})
    try:
        wait_for_first_file(out, running)
        for worker in cluster.workers:
            cluster.kill(worker)
        assert running.poll() is None
        # VKPIPE_WORKER_GRACE=2: the batch must give up within seconds, not wait for ever.
        stdout, stderr = running.communicate(timeout=GIVE_UP_S)
    finally:
        if running.poll() is None:
            running.kill()
            running.wait()
    assert running.returncode == 3, stderr
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and cluster.address in lines[0], stderr
    assert "Traceback" not in stderr
    # What was written is whole: each file the serial one, and no temporaries are left.
    written = files(out)
    assert 0 < len(written) < FRAME_COUNT
    assert all(written[name] == serial[name] for name in written), sorted(written)


def test_the_scheduler_killed_mid_run_is_exit_3_naming_it(start_cluster, scene, serial, tmp_path):
    cluster = start_cluster(1)
    out = tmp_path / "cluster"
    running = start_render(scene, out, "--scheduler", cluster.address, "--chunk-frames", "4")
    try:
        wait_for_first_file(out, running)
        cluster.kill(cluster.scheduler)
        assert running.poll() is None
        stdout, stderr = running.communicate(timeout=GIVE_UP_S)
    finally:
        if running.poll() is None:
            running.kill()
            running.wait()
    assert running.returncode == 3, stderr
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and cluster.address in lines[0], stderr
    written = files(out)
    assert 0 < len(written) < FRAME_COUNT
    assert all(written[name] == serial[name] for name in written), sorted(written)


def test_an_address_nobody_listens_on_is_exit_3(scene, tmp_path):
    address = f"tcp://127.0.0.1:{free_port()}"
    started = time.monotonic()
    done = render(scene, tmp_path / "out", "--scheduler", address, env={"VKPIPE_SCHEDULER_TIMEOUT": "3"})
    assert done.returncode == 3, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and address in lines[0], done.stderr
    assert "Traceback" not in done.stderr
    assert list((tmp_path / "out").iterdir()) == []
    assert time.monotonic() - started < 60
