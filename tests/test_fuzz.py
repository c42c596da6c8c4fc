"""Property-based fuzzing of the command line: generated scene tables, test scenes
and examples mutated as TOML text, odd options and files that are not scene files
(tests/fuzz/scenes.py) through the real `vkpipe render`, validation layer on
(tests/fuzz/harness.py). Every case must end in exit 0 with an empty stderr and
a valid PNG, or exit 2 / 3 with exactly one line on stderr: never exit 1, a
signal or a hang. A seeded few hundred cases here; `make fuzz` runs 10,000."""
from __future__ import annotations

import os

import pytest
from hypothesis import HealthCheck, Phase, given, seed, settings

from fuzz.harness import (
    BAD_INPUT, BAD_PNG, DRIVER, GOOD, HANG, INTERNAL, MULTILINE, NO_DEVICE, NOISY, OK, Case, Runner, classify,
    run_subprocess, valid_png,
)
from fuzz.scenes import cases, toml_text

CASES = int(os.environ.get("VKPIPE_FUZZ_CASES", "250"))
SETTINGS = dict(database=None, deadline=None, phases=[Phase.generate], suppress_health_check=list(HealthCheck))
GOOD_SCENE = b'[[object]]\nsurface = "sphere"\ntessellation = [8, 4]\n'


@pytest.fixture(scope="module")
def runner():
    with Runner(timeout=120) as shared:
        yield shared


def test_generated_command_lines_keep_the_exit_code_rule(runner):
    bugs: list[str] = []

    @seed(20261217)
    @settings(max_examples=CASES, **SETTINGS)
    @given(cases())
    def check(case):
        result = runner.run(case)
        if result.outcome not in GOOD:
            bugs.append(result.describe())

    check()
    assert not bugs, f"{len(bugs)} of {CASES} cases broke the rule:\n\n" + "\n\n".join(bugs[:10])


def test_a_sample_as_separate_processes_keeps_the_rule_too():
    bugs: list[str] = []

    @seed(7)
    @settings(max_examples=8, **SETTINGS)
    @given(cases())
    def check(case):
        result = run_subprocess(case)
        if result.outcome not in GOOD:
            bugs.append(result.describe())

    check()
    assert not bugs, "\n\n".join(bugs)


# --------------------------------------------------------------------------
# The harness itself: what it calls a bug

def test_a_good_render_and_a_bad_scene(runner):
    render = ["render", "scene.toml", "-o", "out.png", "--width", "16", "--height", "12"]
    assert runner.run(Case(render, {"scene.toml": GOOD_SCENE}, expect_png="out.png")).outcome == OK
    bad = runner.run(Case(render, {"scene.toml": b"[camera]\nfov = 0\n"}))
    assert bad.outcome == BAD_INPUT and bad.code == 2 and "scene.toml:2: camera.fov" in bad.stderr


def test_the_runner_sees_a_hang():
    with Runner(timeout=0.001) as hasty:
        case = Case(["render", "scene.toml", "-o", "out.png"], {"scene.toml": GOOD_SCENE})
        assert hasty.run(case).outcome == HANG


@pytest.mark.parametrize("code, stderr, outcome", [
    (0, "", OK), (0, "vkpipe: warning: overflow encountered in cast\n", NOISY), (2, "vkpipe: x\n", BAD_INPUT),
    (2, "vkpipe: a\nb\n", MULTILINE), (2, "vkpipe: a\u2028b\n", MULTILINE), (2, "Traceback\n", MULTILINE),
    (2, "", MULTILINE), (1, "vkpipe: internal error: KeyError: 'sin'\n", INTERNAL), (-1000, "", INTERNAL),
    (120, "", INTERNAL),
])
def test_classify(tmp_path, code, stderr, outcome):
    assert classify(code, "", stderr, tmp_path, Case([])) == outcome


def test_exit_3_is_right_only_for_a_device_the_case_asked_for(tmp_path):
    missing = "vkpipe: --device 'x' matches no Vulkan device (have: 'llvmpipe')\n"
    assert classify(3, "", missing, tmp_path, Case(["info", "--device", "x"])) == NO_DEVICE
    assert classify(3, "", missing, tmp_path, Case(["info", "--device=x"])) == NO_DEVICE
    failure = "vkpipe: Vulkan driver failure while rendering: VkErrorOutOfDeviceMemory\n"
    assert classify(3, "", failure, tmp_path, Case(["render", "s.toml", "-o", "o.png"])) == DRIVER
    assert classify(3, "", failure, tmp_path, Case(["render", "s.toml", "--device", "llvm"])) == DRIVER


def test_a_success_without_its_png_is_a_bug(tmp_path):
    (tmp_path / "out.png").write_bytes(b"\x89PNG\r\n\x1a\n" + b"\x00" * 30)
    assert classify(0, "", "", tmp_path, Case([], expect_png="out.png")) == BAD_PNG
    assert not valid_png(tmp_path / "missing.png")


def test_valid_png_reads_a_png_written_by_pillow(tmp_path):
    from PIL import Image

    Image.new("RGB", (5, 3), (10, 20, 30)).save(tmp_path / "p.png")
    assert valid_png(tmp_path / "p.png")
    data = bytearray((tmp_path / "p.png").read_bytes())
    data[-20] ^= 0xFF                     # a flipped bit inside a chunk: its CRC no longer matches
    (tmp_path / "q.png").write_bytes(bytes(data))
    assert not valid_png(tmp_path / "q.png")


def test_toml_text_round_trips():
    import tomllib

    scene = {"image": {"width": 16, "background": [0.0, 0.5, 1.0]}, "camera": {"eye": [0, 0, 5]},
             "light": [{"position": [1, 2, 3]}, {"direction": [0, 1, 0]}],
             "object": [{"surface": "sphere", "a\nb\u2028\x7f\U0001f600": "x", "rotate": {"angle": 3}}]}
    assert tomllib.loads(toml_text(scene)) == scene
