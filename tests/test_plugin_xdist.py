"""The pytest plugin under pytest-xdist: ``pytest -n 2`` with assert_render.

Each test runs a real ``pytest -n 2`` in a subprocess on a small generated test
folder (tiny images), with only xdist and the vkpipe plugin loaded.
"""
from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import xdist  # noqa: F401  (in the test extra: a missing xdist fails here, never skips)

from vkpipe.imageio import read_image, write_png

# Every test of the generated files draws a distinct 8 x 8 flat image.
FLAT_TESTS = """
import json, os
import numpy as np

def flat(level):
    return np.full((8, 8, 3), level, np.uint8)

def note(name):
    # Which worker (and process) ran which test, for the checks outside.
    with open(os.environ["WHO_RAN"], "a") as log:
        log.write(json.dumps([name, os.environ.get("PYTEST_XDIST_WORKER"), os.getpid()]) + "\\n")
"""
FLAT_CASES = "".join(f"""
def test_flat_{level}(assert_render):
    note("flat_{level}")
    assert_render(flat({level}), "flat-{level}")
""" for level in range(10, 90, 10))

SCENE_CASES = """
import vkpipe

SCENE = '''
[image]
width = 24
height = 16
[[object]]
surface = "sphere"
tessellation = [12, 6]
'''

def test_scene_a(assert_render, vkpipe_renderer):
    with open(os.environ["WHO_RAN"], "a") as log:
        log.write(json.dumps(["scene_a", os.environ.get("PYTEST_XDIST_WORKER"), os.getpid(),
                              id(vkpipe_renderer)]) + "\\n")
    assert_render(vkpipe.parse_scene(SCENE), "scene-a")

def test_scene_b(assert_render, vkpipe_renderer):
    with open(os.environ["WHO_RAN"], "a") as log:
        log.write(json.dumps(["scene_b", os.environ.get("PYTEST_XDIST_WORKER"), os.getpid(),
                              id(vkpipe_renderer)]) + "\\n")
    assert_render(vkpipe.parse_scene(SCENE.replace("[12, 6]", "[13, 6]")), "scene-b")
"""

# Two files, one per worker (--dist loadfile), using one golden name. Each test waits for
# the other to have started, so they really run at the same time on two workers.
BARRIER = """
import json, os, time
import numpy as np

def wait_for_both(me):
    folder = os.environ["BARRIER"]
    open(os.path.join(folder, me), "w").close()
    with open(os.environ["WHO_RAN"], "a") as log:
        log.write(json.dumps([me, os.environ.get("PYTEST_XDIST_WORKER"), os.getpid()]) + "\\n")
    deadline = time.monotonic() + 20
    while len(os.listdir(folder)) < 2:
        assert time.monotonic() < deadline, "the other file's test never started"
        time.sleep(0.01)
"""
SHARED_FIRST = BARRIER + """
def test_first(assert_render):
    wait_for_both("first")
    assert_render(np.full((4, 4, 3), 20, np.uint8), "shared")

def test_unique(assert_render):
    assert_render(np.full((4, 4, 3), 10, np.uint8), "unique")
"""
SHARED_SECOND = BARRIER + """
def test_second(assert_render):
    wait_for_both("second")
    assert_render(np.full((4, 4, 3), 30, np.uint8), "shared")
"""


def run_xdist(folder: Path, *args: str, timeout: float = 180) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTEST_DISABLE_PLUGIN_AUTOLOAD="1", TMPDIR=str(folder.parent / "tmp"),
               WHO_RAN=str(folder.parent / "who-ran.jsonl"), BARRIER=str(folder.parent / "barrier"))
    env.pop("VKPIPE_FAILURE_DIR", None)
    for made in ("tmp", "barrier"):
        (folder.parent / made).mkdir(exist_ok=True)
    return subprocess.run([sys.executable, "-m", "pytest", "-n", "2", "-p", "xdist.plugin",
                           "-p", "vkpipe.pytest_plugin", "-p", "no:cacheprovider", "-rA", *args],
                          cwd=folder, env=env, capture_output=True, text=True, timeout=timeout)


def who_ran(folder: Path) -> list[list]:
    log = folder.parent / "who-ran.jsonl"
    lines = log.read_text().splitlines()
    log.unlink()
    return [json.loads(line) for line in lines]


def outcome(result: subprocess.CompletedProcess) -> dict[str, int]:
    last = result.stdout.strip().splitlines()[-1]
    return {kind: int(count) for count, kind in re.findall(r"(\d+) (passed|failed|error)", last)}


@pytest.fixture
def project(tmp_path: Path) -> Path:
    folder = tmp_path / "project"
    folder.mkdir()
    (folder / "test_flat.py").write_text(FLAT_TESTS + FLAT_CASES)
    return folder


def test_update_writes_every_golden_once_then_the_goldens_pass(project):
    (project / "test_scenes.py").write_text(FLAT_TESTS + SCENE_CASES)
    written = run_xdist(project, "--vkpipe-update-goldens")
    assert written.returncode == 0, written.stdout + written.stderr
    assert outcome(written) == {"passed": 10}
    ran = who_ran(project)
    assert {worker for _, worker, *_ in ran} == {"gw0", "gw1"}        # both workers had tests
    # Each worker process rendered its scenes on its own one Renderer, and one process per worker.
    renderers: dict[int, set] = {}
    for name, worker, pid, *renderer in ran:
        if name.startswith("scene"):
            renderers.setdefault(pid, set()).add(renderer[0])
    assert renderers and all(len(ids) == 1 for ids in renderers.values())
    assert len({pid for _, _, pid, *_ in ran}) == 2

    # The controller's summary lists each golden once, and every file holds its image.
    listed = re.findall(r"^  (golden/\S+\.png)$", written.stdout, re.MULTILINE)
    expected = [f"golden/flat-{level}.png" for level in range(10, 90, 10)] + ["golden/scene-a.png",
                                                                               "golden/scene-b.png"]
    assert sorted(listed) == sorted(expected)
    assert "vkpipe: 10 golden image(s) written" in written.stdout
    assert sorted(p.name for p in (project / "golden").iterdir()) == sorted(Path(p).name for p in expected)
    for level in range(10, 90, 10):
        assert np.array_equal(read_image(project / "golden" / f"flat-{level}.png"),
                              np.full((8, 8, 3), level, np.uint8))
    sphere = read_image(project / "golden" / "scene-a.png")
    assert sphere.shape == (16, 24, 3) and sphere[8, 12].max() > 50 and sphere[0, 0].max() == 0
    # The claim folder the controller made is gone.
    assert list((project.parent / "tmp").glob("vkpipe-golden-names-*")) == []

    before = {p.name: p.read_bytes() for p in (project / "golden").iterdir()}
    again = run_xdist(project)
    assert again.returncode == 0, again.stdout + again.stderr
    assert outcome(again) == {"passed": 10}
    assert {p.name: p.read_bytes() for p in (project / "golden").iterdir()} == before
    who_ran(project)


def test_a_name_shared_by_tests_on_two_workers_fails_and_nothing_is_written(tmp_path):
    project = tmp_path / "project"
    project.mkdir()
    (project / "test_one.py").write_text(SHARED_FIRST)
    (project / "test_two.py").write_text(SHARED_SECOND)
    result = run_xdist(project, "--dist", "loadfile", "--vkpipe-update-goldens")
    text = result.stdout + result.stderr
    assert result.returncode == 1, text
    assert sorted(worker for _, worker, _ in who_ran(project)) == ["gw0", "gw1"]
    # Whichever claimed the name first passes; the other fails as in one process.
    assert outcome(result) == {"passed": 2, "failed": 1}, text
    assert re.search(r"'shared' \(golden/shared.png\) is already used by "
                     r"test_(one|two).py::test_(first|second)", text), text
    assert "vkpipe: no golden image written (2 to write): a golden name is used more than once" in text
    assert "golden image(s) written" not in text
    assert not (project / "golden").exists()


def test_a_reuse_only_the_controller_sees_fails_the_run(tmp_path):
    """Workers that cannot reach the claim folder (as on another machine: here each is
    pointed at a folder that does not exist) still have their names compared by the
    controller at the end."""
    project = tmp_path / "project"
    project.mkdir()
    (project / "test_one.py").write_text(SHARED_FIRST)
    (project / "test_two.py").write_text(SHARED_SECOND)
    (project / "conftest.py").write_text(
        "import pytest\n\n@pytest.hookimpl(trylast=True)\ndef pytest_configure(config):\n"
        "    from pathlib import Path\n"
        "    config._vkpipe_registry = Path(str(config.rootpath)) / 'no-such-folder'\n")
    result = run_xdist(project, "--dist", "loadfile", "--vkpipe-update-goldens")
    text = result.stdout + result.stderr
    assert result.returncode == 1, text
    assert sorted(worker for _, worker, _ in who_ran(project)) == ["gw0", "gw1"]
    assert outcome(result) == {"passed": 3}, text
    assert re.search(r"golden/shared.png is used by test_(one|two).py::test_(first|second) and by "
                     r"test_(one|two).py::test_(first|second) \(on two workers\)", text), text
    assert not (project / "golden").exists() and not (project / "no-such-folder").exists()


def test_failures_on_both_workers_write_their_own_files(project):
    golden = project / "golden"
    golden.mkdir()
    for level in range(10, 90, 10):                      # every golden off by 40 levels
        write_png(golden / f"flat-{level}.png", np.full((8, 8, 3), level + 40, np.uint8))
    failures = project.parent / "failures"
    result = run_xdist(project, f"--vkpipe-failure-dir={failures}")
    assert result.returncode == 1, result.stdout + result.stderr
    assert outcome(result) == {"failed": 8}
    assert {worker for _, worker, _ in who_ran(project)} == {"gw0", "gw1"}
    folder = failures / "golden"
    names = sorted(p.name for p in folder.iterdir())
    assert names == sorted(f"flat-{level}{suffix}" for level in range(10, 90, 10)
                           for suffix in (".actual.png", ".golden.png", ".diff.png"))   # no temporaries
    for level in range(10, 90, 10):
        assert np.array_equal(read_image(folder / f"flat-{level}.actual.png"),
                              np.full((8, 8, 3), level, np.uint8))
        assert np.array_equal(read_image(folder / f"flat-{level}.golden.png"),
                              np.full((8, 8, 3), level + 40, np.uint8))
    # The goldens are untouched by a run without --vkpipe-update-goldens.
    assert all(np.array_equal(read_image(golden / f"flat-{level}.png"), np.full((8, 8, 3), level + 40, np.uint8))
               for level in range(10, 90, 10))
