"""The pytest plugin (entry point pytest11): goldens, updating them, failure artefacts.

Each test runs an inner pytest session in a temporary folder with pytester.
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from vkpipe.imageio import read_image, write_png

pytest_plugins = ["pytester"]

SQUARE_TEST = """
import numpy as np

def square(offset=0, level=200):
    image = np.zeros((16, 16, 3), np.uint8)
    image[4 + offset:8 + offset, 4:8] = level
    return image

def test_square(assert_render):
    assert_render(square(), "square")
"""


def expected_square(offset=0, level=200):
    image = np.zeros((16, 16, 3), np.uint8)
    image[4 + offset:8 + offset, 4:8] = level
    return image


@pytest.fixture
def inner(pytester, monkeypatch):
    monkeypatch.delenv("VKPIPE_FAILURE_DIR", raising=False)
    return pytester


def _failure_path(result, label: str) -> Path:
    text = result.stdout.str()
    match = re.search(rf"{label}: (\S+\.png)", text)
    assert match, text
    return Path(match.group(1))


def test_plugin_is_registered_by_the_entry_point(inner):
    result = inner.runpytest("--help")
    result.stdout.fnmatch_lines(["*--vkpipe-update-goldens*", "*--vkpipe-failure-dir*"])


def test_missing_golden_fails_and_update_creates_it(inner):
    inner.makepyfile(test_it=SQUARE_TEST)
    golden = inner.path / "golden" / "square.png"
    first = inner.runpytest()
    first.assert_outcomes(failed=1)
    first.stdout.fnmatch_lines(["*golden golden/square.png does not exist*",
                                "*--vkpipe-update-goldens*"])
    assert not golden.exists()
    assert np.array_equal(read_image(_failure_path(first, "actual image")), expected_square())

    inner.runpytest("--vkpipe-update-goldens").assert_outcomes(passed=1)
    assert np.array_equal(read_image(golden), expected_square())
    inner.runpytest().assert_outcomes(passed=1)


def test_broken_golden_fails_with_the_diff_written_and_update_rewrites_it(inner):
    inner.makepyfile(test_it=SQUARE_TEST)
    golden = inner.path / "golden" / "square.png"
    golden.parent.mkdir()
    write_png(golden, expected_square(offset=3))        # deliberately broken: square moved

    failed = inner.runpytest()
    failed.assert_outcomes(failed=1)
    failed.stdout.fnmatch_lines(["*image 'square' differs from golden golden/square.png*",
                                 "*FAIL: max difference 200 levels*"])
    diff = _failure_path(failed, "diff picture")
    actual = _failure_path(failed, "actual image")
    assert diff.parent == inner.path / "vkpipe-failures" / "golden"     # the default folder
    assert diff.is_file() and read_image(diff).shape[1] > 3 * 16
    assert np.array_equal(read_image(actual), expected_square())
    assert np.array_equal(read_image(actual.parent / "square.golden.png"), expected_square(offset=3))

    updated = inner.runpytest("--vkpipe-update-goldens")
    updated.assert_outcomes(passed=1)
    updated.stdout.fnmatch_lines(["*vkpipe: 1 golden image(s) written*", "*golden/square.png*"])
    assert np.array_equal(read_image(golden), expected_square())
    inner.runpytest().assert_outcomes(passed=1)
    # A passing run clears that image's stale failure files.
    assert not diff.exists() and not actual.exists()


def test_update_leaves_a_passing_golden_byte_for_byte(inner):
    inner.makepyfile(test_it=SQUARE_TEST)
    golden = inner.path / "golden" / "square.png"
    golden.parent.mkdir()
    write_png(golden, expected_square(level=198))         # within the default 3 levels
    before = golden.read_bytes()
    inner.runpytest("--vkpipe-update-goldens").assert_outcomes(passed=1)
    assert golden.read_bytes() == before


def test_tolerance_and_max_fraction_arguments(inner):
    inner.makepyfile(test_it="""
import numpy as np

def image(level):
    return np.full((20, 50, 3), level, np.uint8)   # 1000 pixels

def test_default_tolerance(assert_render):
    assert_render(image(102), "flat")              # golden is 100: 2 levels pass

def test_tight_tolerance(assert_render):
    assert_render(image(102), "flat-tight", tolerance=1)

def test_max_fraction(image_regression):
    picture = image(100)
    picture[0, :5] = 0                              # 0.5 % of the pixels
    image_regression(picture, "flat-fraction", max_fraction=0.005)

def test_max_fraction_exceeded(image_regression):
    picture = image(100)
    picture[0, :6] = 0
    image_regression(picture, "flat-fraction-over", max_fraction=0.005)
""")
    (inner.path / "golden").mkdir()
    for name in ("flat", "flat-tight", "flat-fraction", "flat-fraction-over"):
        write_png(inner.path / "golden" / f"{name}.png", np.full((20, 50, 3), 100, np.uint8))
    result = inner.runpytest("-v")
    result.assert_outcomes(passed=2, failed=2)
    result.stdout.fnmatch_lines(["*test_default_tolerance PASSED*", "*test_tight_tolerance FAILED*",
                                 "*test_max_fraction PASSED*", "*test_max_fraction_exceeded FAILED*"])


def test_size_mismatch_names_both_sizes(inner):
    inner.makepyfile(test_it=SQUARE_TEST)
    (inner.path / "golden").mkdir()
    write_png(inner.path / "golden" / "square.png", np.zeros((8, 16, 3), np.uint8))
    result = inner.runpytest()
    result.assert_outcomes(failed=1)
    result.stdout.fnmatch_lines(["*image 'square' is 16x16 but golden golden/square.png is 16x8*"])


@pytest.mark.parametrize("how", ["option", "environment"])
def test_failure_folder_can_be_chosen(inner, monkeypatch, tmp_path, how):
    inner.makepyfile(test_it=SQUARE_TEST)
    (inner.path / "golden").mkdir()
    write_png(inner.path / "golden" / "square.png", expected_square(offset=2))
    chosen = tmp_path / f"artefacts-{how}"
    if how == "option":
        result = inner.runpytest(f"--vkpipe-failure-dir={chosen}")
    else:
        monkeypatch.setenv("VKPIPE_FAILURE_DIR", str(chosen))
        result = inner.runpytest()
    result.assert_outcomes(failed=1)
    result.stdout.fnmatch_lines([f"*failure images in {chosen / 'golden'}*"])
    assert (chosen / "golden" / "square.diff.png").is_file()
    assert not (inner.path / "vkpipe-failures").exists()


def test_goldens_sit_beside_the_calling_test_file(inner):
    inner.mkpydir("sub")
    (inner.path / "sub" / "test_deep.py").write_text(SQUARE_TEST)
    inner.runpytest("--vkpipe-update-goldens").assert_outcomes(passed=1)
    assert (inner.path / "sub" / "golden" / "square.png").is_file()
    assert not (inner.path / "golden").exists()


def test_a_name_used_twice_is_an_error(inner):
    inner.makepyfile(test_it="""
import numpy as np

def test_one(assert_render):
    assert_render(np.zeros((4, 4, 3), np.uint8), "same")

def test_two(assert_render):
    assert_render(np.zeros((4, 4, 3), np.uint8), "same")

def test_twice_in_one(assert_render):
    assert_render(np.zeros((4, 4, 3), np.uint8), "again")
    assert_render(np.zeros((4, 4, 3), np.uint8), "again")

def test_bad_name(assert_render):
    assert_render(np.zeros((4, 4, 3), np.uint8), "../escape")
""")
    result = inner.runpytest("--vkpipe-update-goldens")
    result.assert_outcomes(passed=1, failed=3)
    result.stdout.fnmatch_lines(["*'same'*already used by test_it.py::test_one*",
                                 "*'again'*already used by this test*",
                                 "*name must be a plain file stem*"])


def test_renders_scenes_with_the_session_renderer(inner):
    inner.makepyfile(test_it="""
import vkpipe

SCENE = '''
[image]
width = 40
height = 30
[[object]]
surface = "sphere"
tessellation = [16, 8]
'''

def test_scene(assert_render, vkpipe_renderer):
    assert_render(vkpipe.parse_scene(SCENE), "sphere")
    assert vkpipe_renderer.instance.validation      # on, as in the whole suite
    assert vkpipe_renderer.validation_messages == []

def test_scene_file(assert_render, tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(SCENE)
    assert_render(str(path), "sphere-file")
""")
    inner.runpytest("--vkpipe-update-goldens").assert_outcomes(passed=2)
    golden = read_image(inner.path / "golden" / "sphere.png")
    assert golden.shape == (30, 40, 3)
    centre, corner = golden[15, 20], golden[0, 0]
    assert centre.max() > 50 and corner.max() == 0      # a lit sphere on black
    assert np.array_equal(read_image(inner.path / "golden" / "sphere-file.png"), golden)
    inner.runpytest().assert_outcomes(passed=2)


def test_a_bad_argument_is_a_clear_error(inner):
    inner.makepyfile(test_it="""
def test_it(assert_render):
    assert_render([1, 2, 3], "list")
""")
    result = inner.runpytest("--vkpipe-update-goldens")
    result.assert_outcomes(failed=1)
    result.stdout.fnmatch_lines(["*assert_render takes a vkpipe Scene, a scene file path, or uint8*"])
