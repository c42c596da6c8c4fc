"""The exact reference traced in tiles: the same image at every tile size, and
an 8-bit PNG streamed row band by row band in memory bounded by the band.

The untiled render (one tile larger than the image) is what the reference did
before tiles existed; a forced small tile (7 px, 13 px: tiles that do not
divide the image, so the last row and column of tiles are partial) must give
the very same floats, not merely the same 8-bit levels.
"""
from __future__ import annotations

import tracemalloc
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from vkpipe.errors import SceneError
from vkpipe.reference import raycast, render
from vkpipe.reference import reference_bands, to_uint8, trace_scene, write_reference_png
from vkpipe.scene import load_scene, scene_from_dict, with_overrides

ROOT = Path(__file__).resolve().parent.parent
UNTILED = 1 << 20


def _sized(path: Path, width: int = 45, height: int = 31):
    return with_overrides(load_scene(path), width=width, height=height)


# Every kind of root finding (closed form, quartic, flag, cubic), translucent
# layers composited per ray, an image texture, RGBA output and sRGB encoding.
SCENES = ["examples/surfaces.toml", "examples/flag.toml", "tests/scenes/transparency.toml",
          "tests/scenes/texture-image.toml", "tests/scenes/alpha.toml", "tests/scenes/srgb.toml",
          "tests/scenes/mobius.toml"]


@pytest.mark.parametrize("name", SCENES)
def test_tiles_trace_the_same_floats_as_one_tile(name):
    scene = _sized(ROOT / name)
    whole = trace_scene(scene, 1, tile=UNTILED)
    assert whole.coverage.any(), "the scene must show something for the comparison to mean anything"
    for tile in (7, 13):
        tiled = trace_scene(scene, 1, tile=tile)
        assert np.array_equal(tiled.image, whole.image), (name, tile)
        assert np.array_equal(tiled.coverage, whole.coverage), (name, tile)
        assert np.array_equal(tiled.centre, whole.centre) and np.array_equal(tiled.centre_mask, whole.centre_mask)


@pytest.mark.parametrize("k", [2, 3])
def test_supersampled_tiles_match_one_tile_with_every_sample_mask(k):
    scene = _sized(ROOT / "tests/scenes/transparency.toml", 29, 23)
    whole = trace_scene(scene, k, keep_samples=True, tile=UNTILED)
    tiled = trace_scene(scene, k, keep_samples=True, tile=6)
    assert 0.0 < whole.coverage.mean() < 1.0
    assert np.array_equal(tiled.image, whole.image)
    assert np.array_equal(tiled.coverage, whole.coverage)
    assert np.array_equal(tiled.sample_masks, whole.sample_masks)
    if k % 2:
        assert np.array_equal(tiled.centre, whole.centre)
    else:
        assert tiled.centre is None and whole.centre is None


def test_window_rays_are_the_whole_image_rays_of_that_tile():
    cam = raycast.RayCamera(width=37, height=21, eye=(0.3, 0.2, 4.0), fov=50.0)
    _, whole = raycast.camera_rays(cam, (0.25, -0.25))
    _, tile = raycast.camera_rays(cam, (0.25, -0.25), window=(5, 12, 30, 37))
    assert tile.shape == (7, 7, 3)
    assert np.array_equal(tile, whole[5:12, 30:37])


def test_window_rows_clip_a_rectangle_to_the_tile():
    # rect (i0, i1, j0, j1) inclusive; window (row0, row1, col0, col1) half-open, 4 columns wide
    rows = raycast.window_rows((2, 9, 0, 5), (4, 8, 6, 10))
    # rows 4, 5 of the rect (its last), columns 6..9 -> local (0..1) * 4 + (0..3)
    assert rows.tolist() == list(range(8))
    assert raycast.window_rows((0, 3, 0, 3), (4, 8, 6, 10)).size == 0
    assert raycast.window_rows(None, (0, 2, 0, 2)).size == 0


def test_bands_are_the_8_bit_image():
    scene = _sized(ROOT / "tests/scenes/transparency.toml", 40, 27)
    expected = to_uint8(trace_scene(scene, 1, tile=UNTILED).image)
    bands = list(reference_bands(scene, 1, tile=8))
    assert [r0 for r0, _ in bands] == [0, 8, 16, 24]
    assert [band.shape[0] for _, band in bands] == [8, 8, 8, 3]
    assert np.array_equal(np.concatenate([band for _, band in bands]), expected)


@pytest.mark.parametrize("name", ["tests/scenes/transparency.toml", "tests/scenes/alpha.toml"])
def test_streamed_png_holds_the_reference_pixels(tmp_path, monkeypatch, name):
    monkeypatch.setattr(render, "_IDAT_BYTES", 64)    # many IDAT chunks, as a large image has
    scene = _sized(ROOT / name, 256, 192)
    expected = to_uint8(trace_scene(scene, 1, tile=UNTILED).image)
    out = write_reference_png(scene, tmp_path / "ref.png", tile=9)
    with Image.open(out) as png:
        assert png.mode == ("RGBA" if expected.shape[2] == 4 else "RGB")
        pixels = np.asarray(png)
    assert np.array_equal(pixels, expected)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ref.png"]
    assert out.read_bytes().count(b"IDAT") >= 2


def test_streamed_png_left_half_written_never(tmp_path, monkeypatch):
    scene = _sized(ROOT / "tests/scenes/sphere.toml", 24, 24)
    calls = {"n": 0}
    real = render._Tracer.tile

    def failing(self, window, keep_samples=False):
        calls["n"] += 1
        if calls["n"] == 3:
            raise RuntimeError("out of memory in the middle of the image")
        return real(self, window, keep_samples)

    monkeypatch.setattr(render._Tracer, "tile", failing)
    with pytest.raises(RuntimeError):
        write_reference_png(scene, tmp_path / "ref.png", tile=8)
    assert list(tmp_path.iterdir()) == []


def test_streamed_png_rejects_a_bad_path_before_tracing(tmp_path):
    scene = _sized(ROOT / "tests/scenes/sphere.toml")
    with pytest.raises(SceneError, match="does not exist"):
        write_reference_png(scene, tmp_path / "missing" / "ref.png")
    with pytest.raises(SceneError, match="must end in"):
        write_reference_png(scene, tmp_path / "ref.jpg")
    for bad in ({"supersample": 0}, {"tile": 0}):
        with pytest.raises(ValueError):
            write_reference_png(scene, tmp_path / "ref.png", **bad)
    assert list(tmp_path.iterdir()) == []


def _peak_bytes(scene, path: Path) -> int:
    tracemalloc.start()
    try:
        write_reference_png(scene, path, tile=64)
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_streamed_png_memory_does_not_grow_with_the_height(tmp_path, monkeypatch):
    # 64 x 4096 px hold 768 KiB of 8-bit pixels (6 MiB as the float image trace_scene
    # returns); streamed, the peak is one band's work, as at 64 x 256.
    monkeypatch.setattr(render, "_IDAT_BYTES", 4096)    # compressed bytes held back: a few KiB

    def scene(height: int):
        return scene_from_dict({"image": {"width": 64, "height": height},
                                "camera": {"eye": [0.0, 0.0, 4.0], "fov": 90.0},
                                "object": [{"surface": "sphere", "scale": [5.0, 3.0, 0.3]}]})

    _peak_bytes(scene(64), tmp_path / "warm.png")        # imports and caches out of the way
    short = _peak_bytes(scene(256), tmp_path / "short.png")
    tall = _peak_bytes(scene(4096), tmp_path / "tall.png")
    assert tall < short + 64 * 4096 * 3 // 4, (short, tall)
    with Image.open(tmp_path / "tall.png") as png:
        assert png.size == (64, 4096) and np.asarray(png).any()
