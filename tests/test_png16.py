"""16-bit PNG: vkpipe's encoder checked with an independent decoder (pypng), and
``[image] bits``."""
from __future__ import annotations

import dataclasses
import zlib
from pathlib import Path

import numpy as np
import png                      # pypng: a decoder that shares nothing with vkpipe.imageio
import pytest

from vkpipe.errors import SceneError
from vkpipe.imageio import encode_png, write_png
from vkpipe.outputs import encode_layers, render_outputs
from vkpipe.scene import load_scene, parse_scene

ROOT = Path(__file__).resolve().parent.parent


def _decode(data: bytes) -> tuple[np.ndarray, dict]:
    width, height, rows, info = png.Reader(bytes=data).read()
    planes = info["planes"]
    pixels = np.vstack([np.asarray(row, np.uint32) for row in rows]).reshape(height, width, planes)
    return pixels, info


@pytest.mark.parametrize("channels", [3, 4])
@pytest.mark.parametrize("size", [(1, 1), (7, 5), (300, 260)])   # the last is deflated in parallel slices
def test_encode_png_16_bit_round_trips_through_pypng(channels, size):
    height, width = size
    pixels = np.random.default_rng(channels + height).integers(0, 65536, (height, width, channels),
                                                               dtype=np.uint16)
    pixels[0, 0] = [65535, 0, 256, 1][:channels]       # the high and the low byte each matter
    decoded, info = _decode(encode_png(pixels))
    assert info["bitdepth"] == 16
    assert info["alpha"] is (channels == 4)
    assert info["greyscale"] is False
    assert decoded.dtype == np.uint32 and np.array_equal(decoded, pixels)


def test_encode_png_16_bit_header_says_16_bits():
    data = encode_png(np.zeros((2, 3, 3), np.uint16))
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    ihdr = data[8 + 8: 8 + 8 + 13]
    assert ihdr == bytes([0, 0, 0, 3, 0, 0, 0, 2, 16, 2, 0, 0, 0])    # width 3, height 2, depth 16, RGB
    assert zlib.crc32(data[12:12 + 4 + 13]) == int.from_bytes(data[12 + 17:12 + 21], "big")


def test_encode_png_8_bit_is_unchanged():
    """The 8-bit path still writes 8-bit samples (pypng reads them back exactly)."""
    pixels = np.random.default_rng(3).integers(0, 256, (9, 11, 4), dtype=np.uint8)
    decoded, info = _decode(encode_png(pixels))
    assert info["bitdepth"] == 8 and np.array_equal(decoded, pixels)


def test_encode_png_refuses_other_dtypes():
    with pytest.raises(ValueError, match="uint8 or uint16"):
        encode_png(np.zeros((2, 2, 3), np.float32))


def test_write_png_writes_16_bit(tmp_path):
    pixels = np.arange(2 * 3 * 3, dtype=np.uint16).reshape(2, 3, 3) * 3000
    write_png(tmp_path / "x.png", pixels)
    decoded, info = _decode((tmp_path / "x.png").read_bytes())
    assert info["bitdepth"] == 16 and np.array_equal(decoded, pixels)


def test_image_bits_is_validated():
    assert parse_scene("").image.bits == 8
    assert parse_scene("[image]\nbits = 16\n").image.bits == 16
    cases = {"bits = 12": "image.bits must be 8 or 16", "bits = 16.0": "image.bits must be an integer",
             "bits = true": "image.bits must be an integer", "bitz = 16": "did you mean 'bits'"}
    for line, words in cases.items():
        with pytest.raises(SceneError) as caught:
            parse_scene(f"[image]\n{line}\n", source="s.toml")
        assert words in str(caught.value), str(caught.value)
        assert str(caught.value).startswith("s.toml:2: ")


def _scene(text: str = ""):
    return parse_scene("[image]\nwidth = 6\nheight = 4\n" + text)


def _srgb(c: np.ndarray) -> np.ndarray:
    """IEC 61966-2-1, written out here (independent of vkpipe.outputs.quantize)."""
    c = np.clip(c.astype(np.float64), 0.0, 1.0)
    out = np.empty_like(c)
    low = c <= 0.0031308
    out[low] = c[low] * 12.92
    out[~low] = 1.055 * c[~low] ** (1 / 2.4) - 0.055
    return out


@pytest.mark.parametrize("srgb", [False, True])
@pytest.mark.parametrize("channels", [3, 4])
def test_a_16_bit_png_from_float_colour(tmp_path, srgb, channels):
    rng = np.random.default_rng(channels)
    colour = rng.uniform(-0.1, 1.1, (4, 6, channels)).astype(np.float32)
    colour[0, 0, :3] = [0.0031308, 0.001, 1.0]
    scene = _scene(f"bits = 16\nsrgb = {str(srgb).lower()}\nalpha = {str(channels == 4).lower()}\n")
    files = encode_layers(scene, tmp_path / "c.png", {"color": colour})
    decoded, info = _decode(files[tmp_path / "c.png"])
    assert info["bitdepth"] == 16
    expected = np.clip(colour.astype(np.float64), 0.0, 1.0)
    if srgb:
        expected[..., :3] = _srgb(colour[..., :3])          # alpha is never encoded
    assert np.array_equal(decoded, np.rint(expected * 65535).astype(np.uint32))


def test_16_bit_render_matches_the_8_bit_render(renderer, tmp_path):
    """End to end: the 16-bit PNG of render_layers' float colour, quantized to 8 bits,
    is within one level of render()'s 8-bit image (the UNORM target's rounding)."""
    if not hasattr(renderer, "render_layers"):
        pytest.fail("Renderer.render_layers is not there yet")
    scene = load_scene(ROOT / "tests" / "scenes" / "sphere.toml")
    for srgb, alpha in ((False, False), (True, False), (False, True), (True, True)):
        image = dataclasses.replace(scene.image, width=40, height=30, bits=16, srgb=srgb, alpha=alpha)
        small = dataclasses.replace(scene, image=image)
        files = render_outputs(renderer, small, tmp_path / "s.png")
        decoded, info = _decode(files[tmp_path / "s.png"])
        assert info["bitdepth"] == 16 and info["alpha"] is alpha
        eight = renderer.render(dataclasses.replace(small, image=dataclasses.replace(image, bits=8)))
        assert decoded.shape == eight.shape
        assert np.abs(decoded / 257.0 - eight).max() <= 1.0 + 1e-9
