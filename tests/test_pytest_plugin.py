"""The pytest plugin (entry point pytest11): goldens, updating them, failure artefacts.

Each test runs an inner pytest session in a temporary folder with pytester.
"""
from __future__ import annotations

import re
import sys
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


def _without_pytest_regressions(monkeypatch) -> tuple[str, ...]:
    """Make the inner session see no pytest-regressions, installed or not; returns the
    arguments that keep its entry point from loading."""
    monkeypatch.setitem(sys.modules, "pytest_regressions", None)    # find_spec now finds nothing
    return ("-p", "no:regressions")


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


def test_tolerance_and_max_fraction_arguments(inner, monkeypatch):
    no_regressions = _without_pytest_regressions(monkeypatch)     # the alias image_regression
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
    result = inner.runpytest("-v", *no_regressions)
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
    # test_one passed and its golden was missing, yet nothing is written: 'same' is shared.
    assert not (inner.path / "golden").exists()


def test_update_writes_no_golden_when_two_tests_share_a_name(inner):
    inner.makepyfile(test_it="""
import numpy as np

def test_unique(assert_render):
    assert_render(np.full((4, 4, 3), 10, np.uint8), "unique")

def test_first(assert_render):
    assert_render(np.full((4, 4, 3), 20, np.uint8), "shared")

def test_second(assert_render):
    assert_render(np.full((4, 4, 3), 30, np.uint8), "shared")
""")
    golden = inner.path / "golden"
    golden.mkdir()
    write_png(golden / "unique.png", np.full((4, 4, 3), 99, np.uint8))    # fails: would be rewritten
    before = {p.name: p.read_bytes() for p in golden.iterdir()}

    result = inner.runpytest("--vkpipe-update-goldens")
    result.assert_outcomes(passed=2, failed=1)
    result.stdout.fnmatch_lines([
        "*vkpipe: no golden image written (2 to write): a golden name is used more than once*",
        "*'shared' (golden/shared.png) is already used by test_it.py::test_first "
        "(and by test_it.py::test_second)*"])
    assert "golden image(s) written" not in result.stdout.str()
    assert {p.name: p.read_bytes() for p in golden.iterdir()} == before

    # With the names made distinct, the same run writes all three.
    source = inner.path / "test_it.py"
    source.write_text(source.read_text().replace('30, np.uint8), "shared"', '30, np.uint8), "other"'))
    inner.runpytest("--vkpipe-update-goldens").assert_outcomes(passed=3)
    assert sorted(p.name for p in golden.iterdir()) == ["other.png", "shared.png", "unique.png"]
    assert np.array_equal(read_image(golden / "unique.png"), np.full((4, 4, 3), 10, np.uint8))
    assert np.array_equal(read_image(golden / "other.png"), np.full((4, 4, 3), 30, np.uint8))


def test_update_writes_the_pixels_compared_even_if_the_array_changes_later(inner):
    inner.makepyfile(test_it="""
import numpy as np

def test_it(assert_render):
    pixels = np.full((4, 4, 3), 40, np.uint8)
    assert_render(pixels, "reused")
    pixels[:] = 0                     # as a buffer the next render writes into would be
""")
    inner.runpytest("--vkpipe-update-goldens").assert_outcomes(passed=1)
    assert np.array_equal(read_image(inner.path / "golden" / "reused.png"),
                          np.full((4, 4, 3), 40, np.uint8))


# pytest-regressions' fixture, reduced to its call style: check(PNG bytes, ...).
FAKE_REGRESSIONS = """
import pytest

class ImageRegressionFixture:
    def check(self, image_data, diff_threshold=0.1, expect_equal=True, basename=None):
        assert isinstance(image_data, bytes)

@pytest.fixture
def image_regression():
    return ImageRegressionFixture()
"""


def test_image_regression_of_pytest_regressions_is_not_shadowed(inner):
    package = inner.mkpydir("pytest_regressions")
    (package / "plugin.py").write_text(FAKE_REGRESSIONS)
    inner.syspathinsert()
    inner.makepyfile(test_it="""
import numpy as np

def test_theirs(image_regression):
    image_regression.check(b"png bytes", diff_threshold=1.0)

def test_ours_still_there(assert_render):
    assert_render(np.zeros((4, 4, 3), np.uint8), "ours")
""")
    result = inner.runpytest("-p", "pytest_regressions.plugin", "--vkpipe-update-goldens")
    result.assert_outcomes(passed=2)


def test_image_regression_alias_without_pytest_regressions(inner, monkeypatch):
    no_regressions = _without_pytest_regressions(monkeypatch)
    inner.makepyfile(test_it="""
import numpy as np

def test_alias(image_regression, assert_render):
    assert type(image_regression) is type(assert_render)
    image_regression(np.zeros((4, 4, 3), np.uint8), "alias")
""")
    inner.runpytest("--vkpipe-update-goldens", *no_regressions).assert_outcomes(passed=1)
    assert (inner.path / "golden" / "alias.png").is_file()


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
