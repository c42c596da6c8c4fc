"""Batches on Dask distributed: byte-identical to serial, faults, the Python API.

One LocalCluster of two worker processes is shared by this module (starting one costs
seconds); the CLI tests with --jobs start their own, as a user's command does.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from batch_scenes import decoded, files_of, run_cli, write_scenes

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def client():
    from vkpipe.batch import open_client

    with open_client(jobs=2) as shared:
        yield shared


@pytest.fixture(scope="module")
def scenes(tmp_path_factory):
    return write_scenes(tmp_path_factory.mktemp("scenes"))


def test_jobs_2_frames_scenes_and_a_sweep_are_byte_identical_to_serial(tmp_path, scenes):
    args = [str(scenes["flag"]), str(scenes["sphere"]), "--frames", "0:4", "--sweep", "camera.fov=30:50:3"]
    serial, parallel = tmp_path / "serial", tmp_path / "jobs2"
    for folder, extra in ((serial, []), (parallel, ["--jobs", "2"])):
        folder.mkdir()
        result = run_cli("render", *args, "-o", str(folder / "{name}_{sweep}_####.png"), *extra)
        assert result.returncode == 0, result.stderr
    expected = {f"{name}_{sweep}_{frame:04d}.png" for name in ("flag", "sphere") for sweep in range(3)
                for frame in range(4)}
    assert set(files_of(serial)) == expected
    assert files_of(parallel) == files_of(serial)
    # AOV files beside PNGs, and EXRs (float colour and the depth layer), byte-identical too.
    for folder, extra in ((serial, []), (parallel, ["--jobs", "2"])):
        for kind, output in (("aov", "f_##.png"), ("exr", "f_##.exr")):
            (folder / kind).mkdir()
            result = run_cli("render", str(scenes["flag"]), "--frames", "0:3", "--aov", "depth",
                             "-o", str(folder / kind / output), *extra)
            assert result.returncode == 0, result.stderr
    assert set(files_of(serial / "aov")) == {f"f_{f:02d}{end}" for f in range(3) for end in (".png", ".depth.exr")}
    assert set(files_of(serial / "exr")) == {f"f_{f:02d}.exr" for f in range(3)}
    for kind in ("aov", "exr"):
        assert files_of(parallel / kind) == files_of(serial / kind), kind
    # The frames differ from one another (the animation moves), and a sweep value is its -D.
    flag = [decoded(serial / f"flag_1_{frame:04d}.png") for frame in range(4)]
    assert all(np.any(a != b) for a, b in zip(flag, flag[1:]))
    assert not np.array_equal(decoded(serial / "sphere_0_0000.png"), decoded(serial / "sphere_2_0000.png"))
    by_define = tmp_path / "fov40.png"
    result = run_cli("render", str(scenes["sphere"]), "-D", "camera.fov=40", "-o", str(by_define))
    assert result.returncode == 0, result.stderr
    assert by_define.read_bytes() == (serial / "sphere_1_0000.png").read_bytes()


def test_render_many_on_a_client_yields_the_renders_in_key_order(client, scenes, renderer):
    from vkpipe.batch import render_many
    from vkpipe.scene import load_scene, scene_at

    got = list(render_many({"a": scenes["flag"], "b": scenes["sphere"]}, frames=(2, 7), client=client,
                           chunk_frames=2))
    assert [key for key, _ in got] == [(name, frame) for name in "ab" for frame in range(2, 7)]
    flag, sphere = load_scene(scenes["flag"]), load_scene(scenes["sphere"])
    for (name, frame), image in got:
        expected = renderer.render(scene_at(flag if name == "a" else sphere, frame))
        assert image.dtype == np.uint8 and np.array_equal(image, expected), (name, frame)


def test_render_many_writes_the_serial_files(client, scenes, tmp_path):
    from vkpipe.batch import render_many

    (tmp_path / "s").mkdir()
    (tmp_path / "d").mkdir()
    serial = render_many([scenes["flag"]], frames="0:6", output=str(tmp_path / "s" / "{name}_##.png"))
    on_cluster = render_many([scenes["flag"]], frames=range(0, 6), output=str(tmp_path / "d" / "{name}_##.png"),
                             client=client)
    assert [p.name for p in serial] == [p.name for p in on_cluster] == [f"flag_{f:02d}.png" for f in range(6)]
    assert files_of(tmp_path / "s") == files_of(tmp_path / "d")


def test_a_result_that_takes_seconds_to_arrive_is_received(client):
    """A chunk's result (large EXR files) can take longer to transfer than the batch's
    health-check interval; it still arrives. The slow transfer is a result that takes 3 s
    to unpickle on the client, so the test needs no large memory."""
    from types import SimpleNamespace

    from vkpipe.batch_dask import iter_chunks

    def slow_to_load(seconds: float):
        time.sleep(seconds)
        return "arrived"

    class SlowToLoad:           # defined here: cloudpickle sends the class itself
        def __reduce__(self):
            return slow_to_load, (3.0,)

    def task(job, frames):
        return [SlowToLoad()] if job.name == "slow" else ["quick"]

    jobs = [(SimpleNamespace(name="slow", sweep=None), [0]), (SimpleNamespace(name="quick", sweep=None), [0])]
    got: list = []
    consumer = threading.Thread(target=lambda: got.extend(iter_chunks(client, jobs, {}, task=task, grace=60)),
                                daemon=True)
    consumer.start()
    consumer.join(timeout=120)
    assert not consumer.is_alive(), f"the slow result never arrived (got {got})"
    assert sorted(got) == [(0, ["arrived"]), (1, ["quick"])]


def test_a_worker_killed_mid_batch_is_replaced_and_every_file_is_identical(client, scenes, tmp_path):
    from vkpipe.batch import render_many

    frames = range(0, 12)
    (tmp_path / "serial").mkdir()
    (tmp_path / "killed").mkdir()
    render_many([scenes["flag"]], frames=frames, output=str(tmp_path / "serial" / "f_####.png"))
    out, go = tmp_path / "killed", tmp_path / "go"
    killed: dict = {}

    def kill_a_busy_worker() -> None:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not killed:
            busy = [worker for worker, keys in client.processing().items()
                    if any(str(key).startswith("vkpipe-") for key in keys)]
            if busy and any(out.glob("*.png")):
                pid = client.run(os.getpid, workers=[busy[0]])[busy[0]]
                killed.update(worker=busy[0], pid=pid, files_before=len(list(out.glob("*.png"))))
                os.kill(pid, signal.SIGKILL)
            time.sleep(0.005)
        go.touch()

    def hold_renders(go_file: str | None) -> None:
        # Each worker renders its first frame, then waits for the go file, which the test
        # makes after the kill: the batch is mid-run when the worker dies, however slow
        # the machine. The worker started in its place renders at once.
        from vkpipe.renderer import Renderer

        if go_file is None:
            Renderer.render = getattr(Renderer.render, "__wrapped__", Renderer.render)
            return
        original, calls = Renderer.render, []

        def render(self, scene, **options):
            calls.append(1)
            deadline = time.monotonic() + 120
            while len(calls) > 1 and not os.path.exists(go_file) and time.monotonic() < deadline:
                time.sleep(0.01)
            return original(self, scene, **options)

        render.__wrapped__ = original
        Renderer.render = render

    client.run(hold_renders, str(go))
    thread = threading.Thread(target=kill_a_busy_worker)
    thread.start()
    try:
        paths = render_many([scenes["flag"]], frames=frames, output=str(out / "f_####.png"), client=client,
                            chunk_frames=1)
    finally:
        killed.setdefault("done", True)
        thread.join()
        client.run(hold_renders, None)
        client.wait_for_workers(2, timeout=120)       # the replacement, for the tests after this one
    assert "pid" in killed, "no worker was killed while the batch ran"
    assert killed["files_before"] < len(frames)
    assert killed["pid"] not in client.run(os.getpid).values()      # that process is gone
    assert len(paths) == len(frames)
    assert files_of(out) == files_of(tmp_path / "serial")


def test_no_worker_for_the_grace_period_is_a_cluster_error_naming_the_address(scenes, monkeypatch):
    from distributed import Client, LocalCluster

    from vkpipe.batch import render_many
    from vkpipe.errors import ClusterError

    monkeypatch.setenv("VKPIPE_WORKER_GRACE", "1")
    with LocalCluster(n_workers=0, processes=False, dashboard_address=None,
                      scheduler_kwargs={"dashboard_address": ":0"}) as cluster, \
            Client(cluster, set_as_default=False) as empty:
        started = time.monotonic()
        with pytest.raises(ClusterError) as error:
            list(render_many(scenes["sphere"], client=empty))
        assert time.monotonic() - started < 30
        assert cluster.scheduler_address in str(error.value) and "no Dask worker" in str(error.value)
        assert error.value.exit_code == 3


def test_a_validation_message_in_a_worker_fails_the_batch(client, scenes):
    from vkpipe.batch import ValidationFailure, render_many

    def validated() -> bool:
        from vkpipe.batch import worker_renderer

        return worker_renderer().instance.validation

    assert all(client.run(validated).values())      # the workers' renderers run the layer too

    def patch(on: bool) -> None:
        from batch_scenes import message_on_every_render
        from vkpipe.batch import worker_renderer

        message_on_every_render(on, "a message from the batch test")
        if on:
            worker_renderer()

    client.run(patch, True)
    try:
        with pytest.raises(ValidationFailure) as failure:
            list(render_many(scenes["sphere"], client=client))
    finally:
        client.run(patch, False)
    assert "a message from the batch test" in failure.value.messages
    assert "on worker tcp://" in str(failure.value)
    list(render_many(scenes["sphere"], client=client))     # the workers go on, unpatched


def test_unreachable_scheduler_is_exit_3_one_line_with_the_address(scenes, tmp_path):
    address = "tcp://127.0.0.1:9"            # the discard port: nothing listens there
    result = run_cli("render", str(scenes["sphere"]), "-o", str(tmp_path / "x.png"), "--scheduler", address,
                     env={"VKPIPE_SCHEDULER_TIMEOUT": "1"})
    assert result.returncode == 3, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and address in lines[0] and "Traceback" not in result.stderr, result.stderr
    assert list(tmp_path.iterdir()) == []


def test_a_bad_frame_is_exit_2_naming_scene_and_frame_before_any_cluster(scenes, tmp_path):
    bad = tmp_path / "shrinking.toml"
    bad.write_text(scenes["flag"].read_text().replace("radius = 0.25", 'radius = "0.25 - 0.05 * frame"'))
    started = time.monotonic()
    result = run_cli("render", str(bad), "--frames", "0:8", "-o", str(tmp_path / "f_####.png"), "--jobs", "2")
    assert result.returncode == 2, result.stderr
    (line,) = result.stderr.strip().splitlines()
    assert str(bad) in line and "object[1].radius" in line and "at frame 5" in line, line
    assert [p.name for p in tmp_path.iterdir()] == ["shrinking.toml"]
    assert time.monotonic() - started < 60


def test_ctrl_c_cancels_the_batch_closes_the_cluster_and_exits_130(scenes, tmp_path):
    """SIGINT to the whole process group, as a terminal sends it: the workers leave the
    stopping to the client, which cancels, closes the cluster and exits 130."""
    import psutil          # comes with distributed
    env = dict(os.environ, VKPIPE_VALIDATION="1")
    env.pop("VKPIPE_DEBUG", None)
    batch = subprocess.Popen([sys.executable, "-m", "vkpipe", "render", str(scenes["flag"]), "--frames", "0:5000",
                              "-o", str(tmp_path / "f_####.png"), "--jobs", "2", "-q"], cwd=ROOT, env=env,
                             stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while not any(tmp_path.glob("*.png")) and time.monotonic() < deadline and batch.poll() is None:
            time.sleep(0.01)
        children = [str(child.pid) for child in psutil.Process(batch.pid).children()]
        os.killpg(batch.pid, signal.SIGINT)
        _, stderr = batch.communicate(timeout=120)
    finally:
        if batch.poll() is None:
            os.killpg(batch.pid, signal.SIGKILL)
            batch.wait()
    assert batch.returncode == 130, stderr
    assert stderr.strip().splitlines() == ["vkpipe: interrupted"], stderr
    deadline = time.monotonic() + 20         # (orphans are reaped by init a moment later)
    while any(_running(pid) for pid in children) and time.monotonic() < deadline:
        time.sleep(0.1)
    alive = {pid: _command(pid) for pid in children if _running(pid)}
    assert children and not alive, (alive, stderr)
    written = sorted(p.name for p in tmp_path.iterdir())
    assert 0 < len(written) < 5000, len(written)
    assert all(name.endswith(".png") and not name.startswith(".") for name in written), written


def _running(pid: str) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def test_bench_and_study_run_on_the_client_of_scheduler(client, scenes, tmp_path, monkeypatch):
    from distributed import Client

    from vkpipe import cli
    from vkpipe.tools import accuracy, studies

    seen = {}

    def recorder(tool):
        def run(*args, client=None, **options):
            seen[tool] = (client, len(client.nthreads()), client.scheduler.address)
            return {}
        return run

    monkeypatch.setattr(accuracy, "run", recorder("bench"))
    monkeypatch.setattr(studies, "run", recorder("study"))
    address = client.scheduler.address
    assert cli.main(["bench", str(scenes["sphere"]), "-o", str(tmp_path / "b"), "--scheduler", address]) == 0
    assert cli.main(["study", "zfight", "-o", str(tmp_path), "--scheduler", address]) == 0
    for tool in ("bench", "study"):
        given, workers, at = seen[tool]
        assert isinstance(given, Client) and given is not client and workers == 2 and at == address
    assert cli.main(["study", "zfight", "-o", str(tmp_path), "--jobs", "0"]) == 2


def _command(pid: str) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return "?"


def test_local_workers_that_cannot_start_are_exit_3_in_one_line(scenes, tmp_path):
    # A start method multiprocessing does not know: every worker process fails to start.
    result = run_cli("render", str(scenes["sphere"]), "--frames", "0:2", "-o", str(tmp_path / "s_#.png"),
                     "--jobs", "2", env={"DASK_DISTRIBUTED__WORKER__MULTIPROCESSING_METHOD": "no-such-method"})
    assert result.returncode == 3, result.stderr
    (line,) = result.stderr.strip().splitlines()
    assert "cannot start 2 local Dask workers" in line and "Traceback" not in line, line
    assert list(tmp_path.iterdir()) == []


def test_local_workers_share_the_cores_among_their_lavapipe_threads(client):
    """--jobs N gives each worker's lavapipe cores // N rasterizer threads (at least 1),
    unless LP_NUM_THREADS was set by the user, whose value they keep."""
    expected = os.environ.get("LP_NUM_THREADS") or str(max(1, (os.cpu_count() or 1) // 2))
    values = client.run(lambda: os.environ.get("LP_NUM_THREADS"))
    assert values and set(values.values()) == {expected}, values
