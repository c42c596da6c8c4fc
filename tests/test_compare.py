"""vkpipe.compare and `vkpipe diff`: images with hand-made, known differences."""
from __future__ import annotations

import sys

import numpy as np
import pytest

from vkpipe import cli
from vkpipe.compare import compare_images, diff_picture
from vkpipe.errors import SceneError
from vkpipe.imageio import read_image, write_png


def grey(height=64, width=64, level=100, channels=3):
    return np.full((height, width, channels), level, np.uint8)


def edge(x_edge, height=64, width=64):
    """Black left of column x_edge, white from it on."""
    image = np.zeros((height, width, 3), np.uint8)
    image[:, x_edge:] = 255
    return image


BLOB = [(10, 10), (10, 11), (11, 10), (11, 11), (12, 10), (30, 40), (31, 40), (50, 5), (50, 6), (63, 63)]


def blob_image():
    image = grey()
    for y, x in BLOB:
        image[y, x] += 50
    return image


# -- the metrics --------------------------------------------------------------

def test_identical_images_pass_with_zero_everything():
    a = np.random.default_rng(1).integers(0, 256, (48, 64, 3), dtype=np.uint8)
    result = compare_images(a, a.copy(), tolerance=0, max_fraction=0)
    assert result.passed
    assert (result.max_diff, result.pixels_over, result.pixels_failed) == (0, 0, 0)
    assert result.mean_abs_diff == 0.0
    assert result.flip_mean == 0.0


def test_one_level_everywhere_passes_at_tolerance_3_and_fails_at_0():
    a = grey()
    b = grey(level=101)
    loose = compare_images(a, b, tolerance=3)
    assert loose.passed and loose.max_diff == 1 and loose.pixels_over == 0
    assert loose.mean_abs_diff == pytest.approx(1.0)
    strict = compare_images(a, b, tolerance=0)
    assert not strict.passed and strict.pixels_over == 64 * 64


def test_ten_pixel_blob_of_50_levels_fails_with_the_count():
    result = compare_images(grey(), blob_image())          # 10 / 4096 = 0.24 % > 0.1 %
    assert not result.passed
    assert result.pixels_over == 10 and result.pixels_failed == 10
    assert result.max_diff == 50
    assert result.mean_abs_diff == pytest.approx(10 * 50 * 3 / (64 * 64 * 3))
    assert result.fraction_failed == pytest.approx(10 / 4096)
    assert sorted(zip(*np.nonzero(result.failed_mask))) == sorted(BLOB)
    # The blob exists in one image only: the window rule does not rescue it.
    assert compare_images(grey(), blob_image(), window=1).pixels_failed == 10
    # 0.3 % of 4096 pixels is 12.3: ten are allowed.
    assert compare_images(grey(), blob_image(), max_fraction=0.003).passed


def test_one_pixel_edge_shift_fails_without_window_and_passes_with_it():
    a, b = edge(30), edge(31)                  # column 30 differs by 255 in every row
    plain = compare_images(a, b)
    assert not plain.passed and plain.pixels_over == 64
    windowed = compare_images(a, b, window=1)
    assert windowed.passed and windowed.pixels_over == 64 and windowed.pixels_failed == 0
    assert compare_images(b, a, window=1).passed
    # A shift of two pixels is beyond a ±1 window: no differing column finds both matches.
    two = compare_images(edge(30), edge(32), window=1)
    assert not two.passed and two.pixels_over == 128 and two.pixels_failed == 128


def test_window_needs_a_match_in_both_directions():
    # A single white pixel in B on black: A's black has a match in B's neighbourhood,
    # but B's white has none in A's, so the pixel fails (VK-GL-CTS checks both ways).
    a = np.zeros((16, 16, 3), np.uint8)
    b = a.copy()
    b[8, 8] = 255
    assert compare_images(a, b, window=1, max_fraction=0).pixels_failed == 1
    assert compare_images(b, a, window=1, max_fraction=0).pixels_failed == 1


def test_window_ignores_neighbours_outside_the_image():
    # Column 0 differs; its only matching neighbours would be at x = -1.
    a = np.zeros((8, 8, 3), np.uint8)
    b = a.copy()
    a[:, 0] = 200
    b[:, 0] = 100
    b[:, 1] = 200        # A's 200 at x=0 finds B's 200 at x=1, but B's 100 has no match in A
    assert compare_images(a, b, window=1, max_fraction=0).pixels_failed == 8


def test_tolerance_is_inclusive():
    a = grey()
    b = a.copy()
    b[0, 0, 1] += 3
    b[1, 1, 2] += 4
    result = compare_images(a, b, tolerance=3, max_fraction=0)
    assert result.pixels_over == 1 and list(zip(*np.nonzero(result.failed_mask))) == [(1, 1)]


def test_max_fraction_is_inclusive():
    a = grey(40, 100)                     # 4000 pixels: 0.1 % is 4 of them
    b = a.copy()
    b[0, :4] = 0
    assert compare_images(a, b).passed
    b[0, 4] = 0
    assert not compare_images(a, b).passed


def test_rgb_against_rgba_counts_alpha_as_opaque():
    rgb = grey()
    opaque = grey(channels=4)
    opaque[..., 3] = 255
    assert compare_images(rgb, opaque, tolerance=0, max_fraction=0).passed
    clear = opaque.copy()
    clear[:8, :8, 3] = 0
    result = compare_images(rgb, clear, max_fraction=0)
    assert result.pixels_over == 64 and result.max_diff == 255


def test_different_sizes_is_bad_input_naming_both():
    with pytest.raises(SceneError, match="64x64.*32x48"):
        compare_images(grey(), grey(48, 32))


@pytest.mark.parametrize("kwargs", [{"tolerance": -1}, {"tolerance": float("nan")},
                                    {"max_fraction": 1.5}, {"max_fraction": -0.1}, {"window": -1}])
def test_bad_parameters_are_bad_input(kwargs):
    with pytest.raises(SceneError):
        compare_images(grey(), grey(), **kwargs)


def test_flip_grows_with_the_difference():
    a = grey(level=128)
    small = a.copy()
    small[20:24, 20:24] += 10
    large = a.copy()
    large[20:24, 20:24] = 255
    flip_small = compare_images(a, small).flip_mean
    flip_large = compare_images(a, large).flip_mean
    assert 0.0 < flip_small < flip_large <= 1.0


def test_flip_reported_unavailable_without_the_package(monkeypatch):
    monkeypatch.setitem(sys.modules, "flip_evaluator", None)   # import now raises ImportError
    result = compare_images(grey(), blob_image())
    assert result.flip_mean is None
    assert "FLIP mean unavailable" in result.summary()
    assert result.pixels_over == 10          # everything else still works


def test_flip_can_be_skipped():
    assert compare_images(grey(), blob_image(), flip=False).flip_mean is None


# -- the diff picture -----------------------------------------------------------

def _thirds(picture):
    width = picture.shape[1]
    return picture[:, : width // 3], picture[:, width // 3: 2 * width // 3], picture[:, 2 * width // 3:]


def _has(region, colour):
    return bool((region == np.array(colour, np.uint8)).all(axis=2).any())


def test_diff_picture_shows_a_then_b_then_the_failing_pixels_in_red():
    a = np.zeros((32, 32, 3), np.uint8)
    a[..., 2] = 255                          # blue
    b = a.copy()
    b[10:14, 10:14] = (0, 255, 0)            # a green square in B only
    result = compare_images(a, b)
    picture = diff_picture(a, b, result)
    assert picture.dtype == np.uint8 and picture.shape[2] == 3
    assert picture.shape[0] >= 128 and picture.shape[1] > 3 * 128   # small images are enlarged
    left, middle, right = _thirds(picture)
    assert _has(left, (0, 0, 255)) and not _has(left, (0, 255, 0))
    assert _has(middle, (0, 255, 0))
    red = (right[..., 0] > 200) & (right[..., 1] < 100) & (right[..., 2] < 100)
    assert red.sum() >= 16                   # the 4x4 failing square (enlarged)
    assert not _has(right, (0, 0, 255))      # the map is not a copy of A


def test_diff_picture_shows_alpha_over_a_checkerboard():
    a = np.zeros((16, 16, 4), np.uint8)      # fully transparent
    result = compare_images(a, a)
    left, _, _ = _thirds(diff_picture(a, a, result))
    assert len(np.unique(left[40:, :, 0])) >= 2      # two checker greys below the caption


# -- `vkpipe diff` (in process: cli.main is what the console script runs) --------

def _write(tmp_path, name, pixels):
    return str(write_png(tmp_path / name, pixels))


def test_cli_identical_passes(tmp_path, capsys):
    a = _write(tmp_path, "a.png", grey())
    assert cli.main(["diff", a, a]) == 0
    out = capsys.readouterr().out
    assert out.startswith("PASS") and "max difference 0 levels" in out and "FLIP mean 0.00000" in out


def test_cli_one_level_everywhere_passes_at_tolerance_3(tmp_path, capsys):
    a, b = _write(tmp_path, "a.png", grey()), _write(tmp_path, "b.png", grey(level=101))
    assert cli.main(["diff", a, b, "--tolerance", "3"]) == 0
    assert cli.main(["diff", a, b, "--tolerance", "0"]) == 1


def test_cli_blob_fails_with_the_count(tmp_path, capsys):
    a, b = _write(tmp_path, "a.png", grey()), _write(tmp_path, "b.png", blob_image())
    assert cli.main(["diff", a, b]) == 1
    out = capsys.readouterr().out
    assert out.startswith("FAIL") and "max difference 50 levels" in out
    assert "pixels over tolerance 3: 10 (0.2441%)" in out
    assert cli.main(["diff", a, b, "--max-fraction", "0.003"]) == 0


def test_cli_edge_shift_needs_window_1(tmp_path, capsys):
    a, b = _write(tmp_path, "a.png", edge(30)), _write(tmp_path, "b.png", edge(31))
    assert cli.main(["diff", a, b]) == 1
    assert cli.main(["diff", a, b, "--window", "1"]) == 0
    assert "0 (0.0000%) after the ±1 px window" in capsys.readouterr().out


def test_cli_writes_the_diff_picture(tmp_path, capsys):
    a, b = _write(tmp_path, "a.png", grey()), _write(tmp_path, "b.png", blob_image())
    out = tmp_path / "diff.png"
    assert cli.main(["diff", a, b, "-o", str(out)]) == 1
    picture = read_image(out)
    assert picture.shape[1] > 3 * 64 and picture.shape[0] > 64


@pytest.mark.parametrize("args, needles", [
    (["a.png", "small.png"], ["sizes differ", "64x64", "32x16"]),
    (["a.png", "missing.png"], ["missing.png", "not found"]),
    (["a.png", "a.png", "--tolerance", "-2"], ["tolerance"]),
    (["a.png", "a.png", "--max-fraction", "2"], ["fraction"]),
    (["a.png", "a.png", "--window", "2"], ["window"]),
    (["a.png", "a.png", "-o", "nofolder/d.png"], ["nofolder"]),
])
def test_cli_bad_input_is_exit_2_one_line(tmp_path, capsys, monkeypatch, args, needles):
    monkeypatch.chdir(tmp_path)
    write_png(tmp_path / "a.png", grey())
    write_png(tmp_path / "small.png", grey(16, 32))
    try:
        code = cli.main(["diff", *args])
    except SystemExit as exit_:              # argparse rejects --window 2 itself
        code = exit_.code
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    for needle in needles:
        assert needle in err[0]


# -- against the exact reference ------------------------------------------------------

def test_compare_with_reference_by_hand():
    """A 10 x 10 reference square; the render is that square one level off in one
    channel, plus one stray pixel: the band leaves out the square's edge ring."""
    from vkpipe.compare import compare_with_reference, silhouette_band

    ref = np.zeros((20, 20, 3))
    ref[5:15, 5:15] = 0.5
    mask = ref[..., 0] > 0
    render = np.round(ref * 255).astype(np.uint8)
    render[5:15, 5:15, 1] += 1
    render[0, 0] = 200                               # covered by the render only
    band = silhouette_band(mask)
    assert band.sum() == 12 * 12 - 8 * 8             # the rings just outside and inside the edge
    result = compare_with_reference(render, ref, mask, background=(0.0, 0.0, 0.0))
    assert result["n_compared"] == 8 * 8 and result["n_band"] == int(band.sum())
    assert result["max_abs_error"] == pytest.approx(abs(128 / 255 - 0.5) + 1 / 255, abs=1e-12)
    assert result["iou"] == pytest.approx(100 / 101)
    with pytest.raises(ValueError, match="shape mismatch"):
        compare_with_reference(render[:, :-1], ref, mask)


def test_one_reference_comparison_for_the_reference_tests_and_the_studies():
    """reference.raycast.compare (the reference tests' name) gives what
    compare.compare_with_reference gives (the studies'), on a real traced image."""
    from vkpipe.compare import compare_with_reference
    from vkpipe.reference.raycast import RayCamera, RayObject, compare, raycast_scene

    cam = RayCamera(eye=(0.0, 0.3, 4.0), width=48, height=40)
    image, mask = raycast_scene(cam, None, [RayObject("torus")])
    shifted = np.roll(np.round(image * 255).astype(np.uint8), 2, axis=1)
    for kwargs in ({}, {"background": (0.0, 0.0, 0.0)}, {"render_mask": np.roll(mask, 2, axis=1)}, {"band": 2}):
        assert compare_with_reference(shifted, image, mask, **kwargs) == compare(shifted, image, mask, **kwargs)
