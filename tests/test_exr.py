"""EXR outputs: vkpipe.exr's channels, read back with OpenEXR itself."""
from __future__ import annotations

import dataclasses
import io
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import OpenEXR
import pytest

from vkpipe.errors import SceneError
from vkpipe.exr import CHANNELS, encode_exr, read_layers
from vkpipe.outputs import check_output, encode_layers, render_outputs, write_outputs
from vkpipe.scene import load_scene, parse_scene

ROOT = Path(__file__).resolve().parent.parent


def _layers(height: int = 5, width: int = 7, channels: int = 3) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(height * width + channels)
    empty = rng.random((height, width)) < 0.3
    depth = rng.uniform(1.0, 20.0, (height, width)).astype(np.float32)
    depth[empty] = np.inf
    normal = rng.normal(size=(height, width, 3))
    normal = (normal / np.linalg.norm(normal, axis=2, keepdims=True)).astype(np.float32)
    normal[empty] = 0.0
    ids = rng.integers(0, 100_000, (height, width)).astype(np.int32)
    ids[empty] = -1
    uv = rng.random((height, width, 2)).astype(np.float32)
    uv[empty] = 0.0
    colour = rng.uniform(-0.5, 3.0, (height, width, channels)).astype(np.float32)   # floats: no clamp
    return {"color": colour, "depth": depth, "normal": normal, "id": ids, "uv": uv}


def _read(data: bytes) -> tuple[dict[str, np.ndarray], dict]:
    """OpenEXR's own reading of the bytes: {channel: pixels}, and the header."""
    exr = OpenEXR.File(io.BytesIO(data), separate_channels=True)
    return {name: channel.pixels for name, channel in exr.channels().items()}, exr.header()


@pytest.mark.parametrize("channels", [3, 4])
def test_colour_and_every_aov_round_trip_exactly(channels):
    layers = _layers(channels=channels)
    data = encode_exr(layers, ("depth", "normal", "id", "uv"))
    pixels, header = _read(data)
    expected = ["R", "G", "B", "A"][:channels] + ["Z", "N.X", "N.Y", "N.Z", "id", "uv.U", "uv.V"]
    assert sorted(pixels) == sorted(expected)
    assert all(array.dtype == np.float32 for array in pixels.values())
    assert header["compression"] == OpenEXR.ZIP_COMPRESSION
    for index, name in enumerate("RGBA"[:channels]):
        assert np.array_equal(pixels[name], layers["color"][:, :, index])
    assert np.array_equal(pixels["Z"], layers["depth"])                      # +inf kept
    assert np.isinf(pixels["Z"]).sum() == np.isinf(layers["depth"]).sum() > 0
    for index, axis in enumerate("XYZ"):
        assert np.array_equal(pixels[f"N.{axis}"], layers["normal"][:, :, index])
    assert np.array_equal(pixels["id"], layers["id"].astype(np.float32))    # integers, exact in float32
    assert (pixels["id"] == -1).any()
    assert np.array_equal(pixels["uv.U"], layers["uv"][:, :, 0])
    assert np.array_equal(pixels["uv.V"], layers["uv"][:, :, 1])


def test_read_layers_gives_render_layers_back():
    layers = _layers()
    back = read_layers(encode_exr(layers, ("id", "depth")))
    assert sorted(back) == ["color", "depth", "id"]
    assert back["id"].dtype == np.int32 and np.array_equal(back["id"], layers["id"])
    assert np.array_equal(back["depth"], layers["depth"])


def test_only_the_asked_aovs_are_written():
    pixels, _ = _read(encode_exr(_layers(), ("uv",)))
    assert sorted(pixels) == ["B", "G", "R", "uv.U", "uv.V"]
    pixels, _ = _read(encode_exr(_layers(), ("depth",), colour=False))
    assert sorted(pixels) == ["Z"]


def test_the_same_layers_give_the_same_bytes():
    layers = _layers(40, 30)
    assert encode_exr(layers, ("depth", "normal")) == encode_exr(layers, ("depth", "normal"))


def test_bad_layers_are_value_errors():
    layers = _layers()
    with pytest.raises(ValueError, match="no 'uv'"):
        encode_exr({"color": layers["color"]}, ("uv",))
    with pytest.raises(ValueError, match="differ in size"):
        encode_exr({**layers, "depth": layers["depth"][:2]}, ("depth",))
    with pytest.raises(ValueError, match="unknown AOV"):
        encode_exr(layers, ("alpha",))
    assert set(CHANNELS) == {"depth", "normal", "id", "uv"}


def test_an_exr_output_has_one_file_with_layers(tmp_path):
    scene = parse_scene("[image]\nwidth = 7\nheight = 5\nbits = 16\n")   # bits is for PNGs only
    layers = _layers()
    files = encode_layers(scene, tmp_path / "f.exr", layers, ("depth", "normal"))
    assert list(files) == [tmp_path / "f.exr"]
    pixels, _ = _read(files[tmp_path / "f.exr"])
    assert sorted(pixels) == ["B", "G", "N.X", "N.Y", "N.Z", "R", "Z"]
    assert np.array_equal(pixels["R"], layers["color"][:, :, 0])           # linear, unclamped


def test_a_png_output_puts_each_aov_in_an_exr_beside_it(tmp_path):
    scene = parse_scene("[image]\nwidth = 7\nheight = 5\n")
    layers = _layers()
    files = encode_layers(scene, tmp_path / "f.png", layers, ("depth", "id", "uv"))
    assert list(files) == [tmp_path / name for name in ("f.png", "f.depth.exr", "f.id.exr", "f.uv.exr")]
    write_outputs(files)
    depth = OpenEXR.File(str(tmp_path / "f.depth.exr"), separate_channels=True).channels()
    assert list(depth) == ["Z"] and np.array_equal(depth["Z"].pixels, layers["depth"])
    ids = OpenEXR.File(str(tmp_path / "f.id.exr"), separate_channels=True).channels()
    assert list(ids) == ["id"] and np.array_equal(ids["id"].pixels, layers["id"].astype(np.float32))
    uv = OpenEXR.File(str(tmp_path / "f.uv.exr"), separate_channels=True).channels()
    assert sorted(uv) == ["uv.U", "uv.V"]


def test_without_openexr_an_exr_output_is_one_line_before_rendering(tmp_path):
    """OpenEXR made unimportable: check_output refuses .exr and a PNG's AOV files with
    the install command; a plain PNG is still fine."""
    code = f"""
import sys
sys.modules["OpenEXR"] = None           # import OpenEXR now raises ImportError
from vkpipe.errors import SceneError
from vkpipe.outputs import check_output
check_output({str(tmp_path / 'plain.png')!r})
for path, aovs in (({str(tmp_path / 'x.exr')!r}, ()), ({str(tmp_path / 'x.png')!r}, ("depth",))):
    try:
        check_output(path, aovs)
    except SceneError as error:
        print(error)
    else:
        print("no error")
"""
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert len(lines) == 2, lines
    for line in lines:
        assert "needs OpenEXR" in line and "pip install 'vkpipe[exr]'" in line
    assert "x.exr" in lines[0]
    assert "x.depth.exr" in lines[1] and "x.png" not in lines[1]    # the file that needs it
    assert not list(tmp_path.iterdir())


def test_check_output_accepts_exr(tmp_path):
    check_output(tmp_path / "x.exr", ("depth",))
    check_output(tmp_path / "X.EXR")
    with pytest.raises(SceneError, match="must end in .png or .exr"):
        check_output(tmp_path / "x.tiff")


def test_an_exr_render_end_to_end(renderer, tmp_path):
    """render_outputs to .exr: the colour is render_layers' float colour (within an 8-bit
    level of render()), every AOV present; nothing written until write_outputs."""
    if not hasattr(renderer, "render_layers"):
        pytest.fail("Renderer.render_layers is not there yet")
    scene = load_scene(ROOT / "tests" / "scenes" / "sphere.toml")
    scene = dataclasses.replace(scene, image=dataclasses.replace(scene.image, width=40, height=30))
    files = render_outputs(renderer, scene, tmp_path / "r.exr", ("depth", "normal", "id", "uv"))
    assert not list(tmp_path.iterdir())
    pixels, _ = _read(files[tmp_path / "r.exr"])
    colour = np.stack([pixels[c] for c in "RGB"], axis=2)
    assert np.abs(np.clip(colour, 0, 1) * 255 - renderer.render(scene)).max() <= 1.0
    hit = pixels["id"] >= 0
    assert hit.any() and (~hit).any()
    assert np.isinf(pixels["Z"][~hit]).all() and np.isfinite(pixels["Z"][hit]).all()
    lengths = np.sqrt(pixels["N.X"] ** 2 + pixels["N.Y"] ** 2 + pixels["N.Z"] ** 2)
    assert np.allclose(lengths[hit], 1.0, atol=1e-5)
