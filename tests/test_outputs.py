"""vkpipe.outputs: which files a render writes, their bytes, and atomic writing."""
from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from vkpipe.errors import SceneError
from vkpipe.outputs import (
    AOV_NAMES, aov_path, check_output, encode_layers, output_files, parse_aovs, quantize, render_outputs,
    write_outputs,
)
from vkpipe.scene import load_scene

ROOT = Path(__file__).resolve().parent.parent
SPHERE = ROOT / "tests" / "scenes" / "sphere.toml"


def _small(path: Path = SPHERE, **image):
    scene = load_scene(path)
    return dataclasses.replace(scene, image=dataclasses.replace(scene.image, width=48, height=36, **image))


def test_parse_aovs_keeps_the_order_given():
    assert parse_aovs("depth,normal") == ("depth", "normal")
    assert parse_aovs(" uv , id ") == ("uv", "id")
    assert parse_aovs(None) == ()
    assert parse_aovs(["id"]) == ("id",)
    assert set(AOV_NAMES) == {"depth", "normal", "id", "uv"}


@pytest.mark.parametrize("text, words", [
    ("detph", "did you mean 'depth'"), ("normals", "did you mean 'normal'"), ("depth,", "unknown AOV ''"),
    ("depth,depth", "named twice"), ("", "needs one or more"), ("alpha", "the AOVs are depth, normal, id, uv"),
])
def test_parse_aovs_refuses_bad_names(text, words):
    with pytest.raises(SceneError) as caught:
        parse_aovs(text)
    assert words in str(caught.value)
    assert "\n" not in str(caught.value)


def test_output_files_name_the_aov_files_beside_a_png(tmp_path):
    png = tmp_path / "out_0003.png"
    assert output_files(png) == [png]
    assert output_files(png, ("depth", "uv")) == [png, tmp_path / "out_0003.depth.exr",
                                                   tmp_path / "out_0003.uv.exr"]
    assert aov_path(png, "normal") == tmp_path / "out_0003.normal.exr"
    assert output_files(tmp_path / "out.exr", ("depth", "id")) == [tmp_path / "out.exr"]


@pytest.mark.parametrize("name, words", [
    ("out.jpg", "must end in .png or .exr"), ("missing/out.png", "does not exist"),
])
def test_check_output_refuses(tmp_path, name, words):
    with pytest.raises(SceneError) as caught:
        check_output(tmp_path / name)
    assert words in str(caught.value)


def test_check_output_refuses_a_folder_in_an_aov_files_place(tmp_path):
    (tmp_path / "out.depth.exr").mkdir()
    check_output(tmp_path / "out.png")
    with pytest.raises(SceneError, match="depth AOV.*is a folder|is a folder"):
        check_output(tmp_path / "out.png", ("depth",))


def test_a_plain_png_is_the_bytes_of_vkpipe_render(renderer, tmp_path):
    """The plain path: renderer.render encoded as the CLI has always written it (the CLI's
    own file, read back, is the independent reference)."""
    scene_file = tmp_path / "small.toml"
    scene_file.write_text(SPHERE.read_text().replace("width = 128", "width = 40")
                          .replace("height = 96", "height = 30"))
    out = tmp_path / "cli.png"
    done = subprocess.run([sys.executable, "-m", "vkpipe", "render", str(scene_file), "-o", str(out)],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    files = render_outputs(renderer, load_scene(scene_file), tmp_path / "api.png")
    assert list(files) == [tmp_path / "api.png"]
    assert files[tmp_path / "api.png"] == out.read_bytes()
    assert not (tmp_path / "api.png").exists()          # encoded, not written


def test_write_outputs_writes_each_file_whole(tmp_path):
    files = {tmp_path / "a.png": b"first", tmp_path / "b.depth.exr": b"second"}
    assert write_outputs(files) == list(files)
    assert (tmp_path / "a.png").read_bytes() == b"first"
    assert (tmp_path / "b.depth.exr").read_bytes() == b"second"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.png", "b.depth.exr"]


def test_write_outputs_leaves_no_temporary_on_failure(tmp_path):
    (tmp_path / "taken").mkdir()
    (tmp_path / "taken" / "x").write_text("keep")       # a non-empty folder cannot be replaced
    with pytest.raises(SceneError, match="cannot write"):
        write_outputs({tmp_path / "taken": b"data"})
    assert sorted(p.name for p in tmp_path.iterdir()) == ["taken"]


def test_quantize_rounds_as_a_unorm_target():
    levels = np.array([[[0.0, 0.5 / 255, 0.49 / 255, 1.0, 2.0, -1.0]]])
    assert quantize(levels, 8, False).tolist() == [[[0, 1, 0, 255, 255, 0]]]
    assert quantize(np.array([[[0.5, 1 / 65535, 1.0]]]), 16, False).tolist() == [[[32768, 1, 65535]]]


def test_quantize_srgb_encodes_colour_not_alpha():
    rgba = np.array([[[0.002, 0.5, 0.2, 0.5]]])
    expected = [12.92 * 0.002, 1.055 * 0.5 ** (1 / 2.4) - 0.055, 1.055 * 0.2 ** (1 / 2.4) - 0.055, 0.5]
    assert quantize(rgba, 16, True).tolist() == [[[round(x * 65535) for x in expected]]]


def test_encode_layers_png8_from_float_colour(tmp_path):
    from PIL import Image

    colour = np.random.default_rng(1).random((5, 7, 3)).astype(np.float32)
    scene = _small()
    files = encode_layers(scene, tmp_path / "f.png", {"color": colour})
    (tmp_path / "f.png").write_bytes(files[tmp_path / "f.png"])
    with Image.open(tmp_path / "f.png") as image:
        decoded = np.asarray(image)
    assert np.array_equal(decoded, np.floor(colour.astype(np.float64) * 255 + 0.5).astype(np.uint8))


def test_a_plain_render_imports_no_openexr(tmp_path):
    code = ("import sys, vkpipe, vkpipe.outputs; from vkpipe.outputs import check_output; "
            f"check_output({str(tmp_path / 'x.png')!r}); "
            "assert 'OpenEXR' not in sys.modules, 'OpenEXR imported'")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert done.returncode == 0, done.stderr


ANIMATED = """
[animation]
frames = [0, 10]
[image]
background = ["0.1 * t", 0, 0]
depth_mode = "reversed"
[camera]
eye = ["4 * sin(t)", 1, "4 * cos(t)"]
near = "0.5 + 0.01 * frame"
fov = "30 + frame"
[[light]]
position = ["frame", 2, 3]
[material.m]
kd = ["0.5 + 0.01 * frame", 0.2, 0.2]
[[object]]
surface = "formula"
r = ["u * W", "v", "D * sin(K * u + frame)"]
constants = { W = "2 + 0.1 * frame", D = 0.1, K = 10 }
material = "m"
rotate = { axis = [0, 1, 0], angle = "3 * frame" }
[[object]]
surface = "flag"
K = "10 + frame"
phase = "0.1 * frame"
material = { opacity = "0.5 + 0.01 * frame", shading = "gouraud" }
"""


def test_an_animated_scene_pickles_for_a_worker():
    """A scene goes to a Dask worker pickled: its expressions, parsers and formulas too,
    and the copy gives the same scene at every frame."""
    import pickle

    from vkpipe.scene import parse_scene, scene_at

    scene = parse_scene(ANIMATED)
    copy = pickle.loads(pickle.dumps(scene))
    assert copy == scene
    for frame in (0, 3, 9):
        assert scene_at(copy, frame) == scene_at(scene, frame)
        assert scene_at(copy, frame).objects[0].shape == scene_at(scene, frame).objects[0].shape


PREMULTIPLIED = """
[image]
width = 64
height = 48
alpha = true
samples = {samples}
transparency = "{transparency}"
background = {background}
[camera]
eye = [0.0, 0.5, 4.0]
[[object]]
surface = "sphere"
radius = 0.8
translate = [-0.4, 0.0, 0.0]
[[object]]
surface = "sphere"
radius = 0.7
translate = [0.5, 0.1, 0.6]
cull = "none"
material = {{ opacity = 0.4, kd = [0.2, 0.9, 0.3] }}
"""


@pytest.mark.parametrize("transparency, samples", [("sorted", 4), ("sorted", 1), ("unsorted", 1), ("oit", 1), ("peel", 1)])
def test_an_exr_with_alpha_holds_premultiplied_colour(renderer, tmp_path, transparency, samples):
    """EXR colour is premultiplied by its alpha: over a coloured background the file holds
    what the same scene renders over a black one (whose RGB is premultiplied already),
    through every transparency mode and the MSAA resolve; the PNG keeps straight RGBA."""
    from vkpipe.exr import read_layers
    from vkpipe.scene import parse_scene

    def scene(background):
        return parse_scene(PREMULTIPLIED.format(samples=samples, transparency=transparency,
                                                background=background))

    coloured = scene("[0.3, 0.5, 0.7]")
    files = render_outputs(renderer, coloured, tmp_path / "a.exr")
    written = read_layers(files[tmp_path / "a.exr"])["color"]
    black = renderer.render_layers(scene("[0.0, 0.0, 0.0]"))["color"]
    straight = renderer.render_layers(coloured)["color"]
    partial = (black[..., 3] > 0.05) & (black[..., 3] < 0.95)
    assert partial.sum() > 50                                     # translucent and edge pixels
    assert np.abs(written - black).max() < 1e-5
    assert np.abs(straight[..., :3] - black[..., :3])[partial].max() > 0.05     # the test can fail
