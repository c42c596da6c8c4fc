"""The command line: exit codes, one-line errors, atomic output, stats, info."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
GOOD_OBJECT = '[[object]]\nsurface = "sphere"\ntessellation = [16, 8]\n'


def run_cli(*args: str, env: dict | None = None, cwd: Path | None = None) -> subprocess.CompletedProcess:
    full_env = dict(os.environ, VKPIPE_VALIDATION="1", **(env or {}))
    full_env.pop("VKPIPE_DEBUG", None)
    return subprocess.run([sys.executable, "-m", "vkpipe", *args], capture_output=True, text=True,
                          env=full_env, cwd=cwd or ROOT, timeout=120)


def assert_one_line_error(result: subprocess.CompletedProcess, code: int, *needles: str) -> None:
    assert result.returncode == code, (result.returncode, result.stderr)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert "Traceback" not in result.stderr
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])


BAD_SCENES = {
    "malformed toml": ("[image\nwidth = 3\n", ["scene.toml:1"]),
    "unknown key": ("[camera]\nfvo = 30.0\n" + GOOD_OBJECT, ["camera.fvo", "fov"]),
    "wrong type": ('[image]\nwidth = "wide"\n' + GOOD_OBJECT, ["image.width"]),
    "nan": ("[camera]\nfov = nan\n" + GOOD_OBJECT, ["camera.fov"]),
    "inf": ("[camera]\neye = [0.0, inf, 5.0]\n" + GOOD_OBJECT, ["camera.eye"]),
    "non-positive size": ('[[object]]\nsurface = "sphere"\nradius = -1.0\n', ["object[0].radius", "-1"]),
    "near >= far": ("[camera]\nnear = 20.0\nfar = 10.0\n" + GOOD_OBJECT, ["camera.near"]),
    "near <= 0": ("[camera]\nnear = 0.0\n" + GOOD_OBJECT, ["camera.near"]),
    "fov >= 180": ("[camera]\nfov = 180.0\n" + GOOD_OBJECT, ["camera.fov"]),
    "fov <= 0": ("[camera]\nfov = 0.0\n" + GOOD_OBJECT, ["camera.fov"]),
    "zero vup": ("[camera]\nvup = [0.0, 0.0, 0.0]\n" + GOOD_OBJECT, ["camera.vup"]),
    "vup parallel": ("[camera]\neye = [0.0, 5.0, 0.0]\nvup = [0.0, 1.0, 0.0]\n" + GOOD_OBJECT, ["camera.vup"]),
    "unknown surface": ('[[object]]\nsurface = "sphear"\n', ["object[0].surface", "sphere"]),
    "unknown shading": ('[material.m]\nshading = "phongg"\n[[object]]\nsurface = "sphere"\nmaterial = "m"\n',
                        ["material.m.shading", "phong"]),
    "missing texture": ('[material.m]\ntexture = "nope.png"\n[[object]]\nsurface = "sphere"\nmaterial = "m"\n',
                        ["material.m.texture", "nope.png"]),
    "opacity above 1": ('[material.m]\nopacity = 1.5\n[[object]]\nsurface = "sphere"\nmaterial = "m"\n',
                        ["material.m.opacity", "1.5"]),
    "opacity below 0": ('[[object]]\nsurface = "sphere"\nmaterial = { opacity = -0.1 }\n',
                        ["object[0].material.opacity"]),
    "checker zero": ('[material.m]\ntexture = "checker"\nchecker = [0, 4]\n[[object]]\nsurface = "plane"\n'
                     'material = "m"\n', ["material.m.checker"]),
    "unknown interpolation": ('[material.m]\ninterpolation = "afine"\n[[object]]\nsurface = "plane"\n'
                              'material = "m"\n', ["material.m.interpolation", "affine"]),
    "width too large": ("[image]\nwidth = 16385\n" + GOOD_OBJECT, ["image.width"]),
    "height zero": ("[image]\nheight = 0\n" + GOOD_OBJECT, ["image.height"]),
    "tessellation over cap": ('[[object]]\nsurface = "sphere"\ntessellation = [100000, 100000]\n',
                              ["object[0].tessellation", "cap"]),
}


@pytest.mark.parametrize("case", sorted(BAD_SCENES))
def test_bad_scene_is_exit_2_one_line_no_output(tmp_path, case):
    text, needles = BAD_SCENES[case]
    scene = tmp_path / "scene.toml"
    scene.write_text(text)
    out = tmp_path / "out.png"
    result = run_cli("render", str(scene), "-o", str(out))
    assert_one_line_error(result, 2, *needles)
    assert "scene.toml" in result.stderr
    assert not out.exists()
    assert list(tmp_path.iterdir()) == [scene]  # no temporary file left either


def test_unreadable_texture_is_exit_2(tmp_path):
    (tmp_path / "tex.png").mkdir()  # tests run as root, so a chmod 0 file would still be readable
    scene = tmp_path / "scene.toml"
    scene.write_text('[material.m]\ntexture = "tex.png"\n[[object]]\nsurface = "sphere"\nmaterial = "m"\n')
    result = run_cli("render", str(scene), "-o", str(tmp_path / "o.png"))
    assert result.returncode == 2 and len(result.stderr.strip().splitlines()) == 1, result.stderr
    assert "tex.png" in result.stderr


@pytest.mark.parametrize("args, needle", [
    (["--width", "0"], "width"), (["--height", "20000"], "height"), (["--samples", "3"], "samples"),
    (["--width", "abc"], "width"),
])
def test_bad_options_are_exit_2(tmp_path, args, needle):
    out = tmp_path / "o.png"
    result = run_cli("render", "examples/sphere.toml", "-o", str(out), *args)
    assert_one_line_error(result, 2, needle)
    assert not out.exists()


def test_missing_scene_file_and_bad_output(tmp_path):
    assert_one_line_error(run_cli("render", str(tmp_path / "none.toml"), "-o", str(tmp_path / "o.png")),
                          2, "none.toml")
    assert_one_line_error(run_cli("render", "examples/sphere.toml", "-o", str(tmp_path / "no" / "o.png")),
                          2, "does not exist")
    assert_one_line_error(run_cli("render", "examples/sphere.toml", "-o", str(tmp_path / "o.jpg")), 2, ".png")


def test_texture_that_is_not_an_image_is_exit_2(tmp_path):
    (tmp_path / "tex.png").write_bytes(b"this is not a PNG")
    scene = tmp_path / "scene.toml"
    scene.write_text('[material.m]\ntexture = "tex.png"\n[[object]]\nsurface = "plane"\nmaterial = "m"\n')
    result = run_cli("render", str(scene), "-o", str(tmp_path / "o.png"))
    assert_one_line_error(result, 2, "material.m.texture", "tex.png")
    assert not (tmp_path / "o.png").exists()


def test_render_writes_png_and_stats(tmp_path):
    from PIL import Image

    out = tmp_path / "sphere.png"
    result = run_cli("render", "examples/sphere.toml", "-o", str(out), "--stats", "--width", "96",
                     "--height", "64")
    assert result.returncode == 0, result.stderr
    assert result.stderr == ""
    stats = json.loads(result.stdout)
    for key in ("triangles", "tessellate_ms", "upload_ms", "gpu_ms", "readback_ms", "total_ms"):
        assert isinstance(stats[key], (int, float)), key
    assert stats["gpu_ms"] > 0
    obj = stats["objects"][0]
    assert stats["triangles"] == 2 * obj["m"] * obj["n"] > 0
    with Image.open(out) as image:
        assert image.size == (96, 64) and image.mode == "RGB"
        pixels = np.asarray(image)
    assert pixels[32, 48].max() > 50            # the sphere is in the middle
    assert [p.name for p in tmp_path.iterdir()] == ["sphere.png"]


def test_info_names_lavapipe():
    result = run_cli("info")
    assert result.returncode == 0, result.stderr
    assert "llvmpipe" in result.stdout


def test_unknown_device_is_exit_3():
    assert_one_line_error(run_cli("info", "--device", "no-such-gpu"), 3, "no-such-gpu")


def test_no_vulkan_device_is_exit_3_with_hint(tmp_path):
    # An ICD list naming no real driver: the loader finds no device at all.
    env = {"VK_ICD_FILENAMES": str(tmp_path / "none.json"), "VK_DRIVER_FILES": str(tmp_path / "none.json")}
    result = run_cli("render", "examples/sphere.toml", "-o", str(tmp_path / "o.png"), env=env)
    assert_one_line_error(result, 3, "hint")
    assert not (tmp_path / "o.png").exists()


def test_diff_command(tmp_path):
    from vkpipe.imageio import write_png

    a = np.zeros((8, 8, 3), np.uint8)
    b = a.copy()
    b[2, 3] = 200
    write_png(tmp_path / "a.png", a)
    write_png(tmp_path / "b.png", b)
    write_png(tmp_path / "c.png", np.zeros((4, 8, 3), np.uint8))
    assert run_cli("diff", str(tmp_path / "a.png"), str(tmp_path / "a.png")).returncode == 0
    differs = run_cli("diff", str(tmp_path / "a.png"), str(tmp_path / "b.png"))
    assert differs.returncode == 1 and "200" in differs.stdout
    assert_one_line_error(run_cli("diff", str(tmp_path / "a.png"), str(tmp_path / "c.png")), 2, "8x8", "8x4")


ANIMATED_SCENE = """
[image]
width = 48
height = 32
[animation]
frames = [0, 3]
[[object]]
surface = "flag"
tessellation = [20, 4]
phase = "0.5 * frame"
"""


def test_render_frames_to_a_pattern_and_a_gif(tmp_path):
    from PIL import Image

    scene = tmp_path / "anim.toml"
    scene.write_text(ANIMATED_SCENE)
    result = run_cli("render", str(scene), "--frames", "1:3", "-o", str(tmp_path / "f_##.png"))
    assert result.returncode == 0, result.stderr
    assert sorted(p.name for p in tmp_path.glob("f_*.png")) == ["f_01.png", "f_02.png"]
    result = run_cli("render", str(scene), "-o", str(tmp_path / "a.gif"))   # the [animation] range
    assert result.returncode == 0, result.stderr
    with Image.open(tmp_path / "a.gif") as gif:
        assert gif.n_frames == 3


class _FakeFfmpeg:
    """imageio_ffmpeg's write_frames, writing the raw frames to the path it is given
    (the MP4 path is what is tested, not the codec); ``fail_after`` frames it raises."""

    def __init__(self, fail_after: int | None = None) -> None:
        self.fail_after, self.paths = fail_after, []

    def write_frames(self, path, size, **options):
        self.paths.append(path)
        with open(path, "wb") as handle:
            count = 0
            while True:                         # started by send(None), then one frame per send
                frame = yield
                if self.fail_after is not None and count >= self.fail_after:
                    raise OSError(32, "Broken pipe")
                handle.write(np.asarray(frame).tobytes())
                count += 1


@pytest.mark.parametrize("fail_after", [None, 1])
def test_mp4_output_is_written_atomically(tmp_path, monkeypatch, capsys, fail_after):
    from vkpipe import cli

    ffmpeg = _FakeFfmpeg(fail_after)
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", ffmpeg)
    scene = tmp_path / "anim.toml"
    scene.write_text(ANIMATED_SCENE)
    out = tmp_path / "clip.mp4"
    code = cli.main(["render", str(scene), "--width", "32", "--height", "24", "-o", str(out)])
    (temporary,) = ffmpeg.paths
    assert temporary.endswith(".mp4") and os.path.dirname(temporary) == str(tmp_path) and temporary != str(out)
    if fail_after is None:
        assert code == 0, capsys.readouterr().err
        assert out.stat().st_size == 3 * 32 * 24 * 3                  # three RGB frames
    else:
        assert code == 2 and "cannot write" in capsys.readouterr().err
        assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["anim.toml"] + (["clip.mp4"] if fail_after is None else [])


@pytest.mark.parametrize("args, needle", [
    (["--frames", "4:2", "-o", "x_#.png"], "--frames"),
    (["--frames", "a:b", "-o", "x_#.png"], "--frames"),
    (["--frames", "0:3", "-o", "one.png"], "####"),
])
def test_bad_frame_requests_are_exit_2(tmp_path, args, needle):
    scene = tmp_path / "anim.toml"
    scene.write_text(ANIMATED_SCENE)
    args = [a if not a.endswith(".png") else str(tmp_path / a) for a in args]
    assert_one_line_error(run_cli("render", str(scene), *args), 2, needle)
    assert [p.name for p in tmp_path.iterdir()] == ["anim.toml"]


def test_unknown_study_is_exit_2_with_a_hint():
    assert_one_line_error(run_cli("study", "zfigth"), 2, "did you mean 'zfight'")


def test_study_scene_refused_or_unreadable_is_exit_2_before_any_work(tmp_path):
    scene = tmp_path / "scene.toml"
    scene.write_text(GOOD_OBJECT)
    assert_one_line_error(run_cli("study", "zfight", "--scene", str(scene), cwd=tmp_path), 2,
                          "study 'zfight' builds its own scenes", "--scene works with translucency")
    assert_one_line_error(run_cli("study", "translucency", "--scene", str(tmp_path / "none.toml"), cwd=tmp_path),
                          2, "not found")
    assert_one_line_error(run_cli("study", "culling", "--quick", "-o", str(scene), cwd=tmp_path), 2,
                          "is not a folder")
    assert [p.name for p in tmp_path.iterdir()] == ["scene.toml"]    # nothing written, here or elsewhere


def test_a_corrupt_pipeline_cache_leaves_stderr_empty(tmp_path):
    scene = tmp_path / "scene.toml"
    scene.write_text("[image]\nwidth = 16\nheight = 12\n" + GOOD_OBJECT)
    env = {"VKPIPE_CACHE_DIR": str(tmp_path / "cache")}
    assert run_cli("render", str(scene), "-o", str(tmp_path / "out.png"), env=env).returncode == 0
    (cache,) = (tmp_path / "cache").glob("pipelines-*.bin")
    cache.write_bytes(b"bad")
    quiet = run_cli("render", str(scene), "-o", str(tmp_path / "out.png"), env=env)
    assert quiet.returncode == 0 and quiet.stderr == "", quiet.stderr
    cache.write_bytes(b"bad")
    # run_cli drops VKPIPE_DEBUG: set it here to see the warning that an ordinary run keeps quiet.
    told = subprocess.run([sys.executable, "-m", "vkpipe", "render", str(scene), "-o", str(tmp_path / "out.png")],
                          capture_output=True, text=True, timeout=120, cwd=ROOT,
                          env=dict(os.environ, VKPIPE_VALIDATION="1", VKPIPE_DEBUG="1", **env))
    assert told.returncode == 0
    assert told.stderr.splitlines() == [f"vkpipe: warning: ignoring pipeline cache {cache}: too short (3 bytes)"]


def test_write_png_where_no_file_can_be_made_is_bad_input():
    from vkpipe.errors import SceneError
    from vkpipe.imageio import write_png

    with pytest.raises(SceneError, match="cannot write"):
        write_png("/proc/vkpipe-cannot-write-here.png", np.zeros((2, 2, 3), np.uint8))
