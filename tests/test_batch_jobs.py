"""Batches without a cluster: sweeps, jobs and chunks, scenes that pickle, the serial
code path, progress, and the command line's refusals (each exit 2 before anything renders)."""
from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np
import pytest

from batch_scenes import decoded, files_of, run_cli, write_scenes
from vkpipe.errors import SceneError

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def scenes(tmp_path_factory):
    return write_scenes(tmp_path_factory.mktemp("scenes"))


@pytest.mark.parametrize("text, values", [
    ("camera.fov=20:60:5", (20, 30, 40, 50, 60)),
    ("image.width=32:64:3", (32, 48, 64)),
    ("camera.fov=30:40:1", (30,)),
    ("light[0].position=0:1:3", None),
    ("camera.fov=20:30:3", (20.0, 25.0, 30.0)),
    ("object[1].radius=0.1:0.3:3", (0.1, 0.2, 0.3)),
])
def test_sweep_values_are_linspace_with_stop_and_ints_stay_ints(text, values):
    from vkpipe.batch import parse_sweep

    sweep = parse_sweep(text)
    start, stop, count = (float(x) for x in text.split("=")[1].split(":"))
    expected = np.linspace(start, stop, int(count))
    assert np.allclose(sweep.values, expected, rtol=0, atol=1e-12)
    if values is not None:
        assert sweep.values == pytest.approx(values)
        integer = all(float(v).is_integer() for v in values) and text.count(".") <= 1
        assert all(isinstance(v, int) for v in sweep.values) == integer
    assert [f"{sweep.key}={t}" for t in sweep.texts] == [f"{text.split('=')[0]}={t}" for t in sweep.texts]


def test_sweep_index_width_is_the_digits_of_count_minus_one():
    from vkpipe.batch import parse_sweep

    assert parse_sweep("camera.fov=1:10:10").digits == 1
    assert parse_sweep("camera.fov=1:11:11").digits == 2
    assert parse_sweep("camera.fov=1:2:1").digits == 1


@pytest.mark.parametrize("text, needle", [
    ("camera.fov", "KEY.PATH=START:STOP:COUNT"),
    ("camera.fov=1:2", "KEY.PATH=START:STOP:COUNT"),
    ("camera.fov=a:2:3", "START must be a number"),
    ("camera.fov=1:inf:3", "STOP must be finite"),
    ("camera.fov=1:2:0", "COUNT must be in"),
    ("camera.fov=1:2:x", "COUNT must be an integer"),
    ("camera..fov=1:2:3", "not a key path"),
])
def test_bad_sweeps_are_scene_errors_naming_the_sweep(text, needle):
    from vkpipe.batch import parse_sweep

    with pytest.raises(SceneError) as error:
        parse_sweep(text)
    assert needle in str(error.value) and "--sweep" in str(error.value)


def test_every_scene_file_pickles_and_renders_the_same_after(renderer):
    """A job carries its scene pickled: every scene of the examples, tests and benchmarks
    (animated, formula, mesh and textured ones) comes back whole."""
    from vkpipe.scene import load_scene, scene_at, with_overrides

    paths = sorted([*ROOT.glob("examples/*.toml"), *ROOT.glob("tests/scenes/*.toml"),
                    *ROOT.glob("benchmarks/scenes/*.toml")])
    assert len(paths) > 30
    for path in paths:
        scene = with_overrides(load_scene(path), width=32, height=24)
        again = pickle.loads(pickle.dumps(scene))
        frame = scene.animation.start + 3 if scene.animation is not None else None
        if frame is not None:
            scene, again = scene_at(scene, frame), scene_at(again, frame)
        assert np.array_equal(renderer.render(again), renderer.render(scene)), path.name


def test_a_job_sends_its_payload_not_its_scene(scenes):
    from vkpipe.batch_jobs import make_job
    from vkpipe.scene import load_scene

    job = make_job("flag", load_scene(scenes["flag"]), frames=range(0, 3), output="f_#.png")
    sent = pickle.loads(pickle.dumps(job))
    assert job.scene is not None and sent.scene is None
    assert sent.payload == job.payload and sent.token == job.token
    assert [sent.output_path(f) for f in sent.frame_list()] == ["f_0.png", "f_1.png", "f_2.png"]


def test_chunks_are_consecutive_frames_of_one_job(scenes):
    from vkpipe.batch_jobs import chunks, make_job
    from vkpipe.scene import load_scene

    a = make_job("a", load_scene(scenes["flag"]), frames=range(2, 9))
    b = make_job("b", load_scene(scenes["sphere"]))
    assert chunks([a, b], 3) == [(0, [2, 3, 4]), (0, [5, 6, 7]), (0, [8]), (1, [None])]


def test_render_many_serial_yields_the_renders_in_key_order(scenes, renderer):
    from vkpipe.batch import render_many
    from vkpipe.scene import load_scene, scene_at

    flag = load_scene(scenes["flag"])
    got = list(render_many([flag, scenes["sphere"]], frames=range(3, 6)))
    assert [key for key, _ in got] == [("flag", 3), ("flag", 4), ("flag", 5),
                                       ("sphere", 3), ("sphere", 4), ("sphere", 5)]
    for (name, frame), image in got[:3]:
        assert np.array_equal(image, renderer.render(scene_at(flag, frame)))
    (key, image), = render_many({"still": scenes["sphere"]})
    assert key == ("still", None) and np.array_equal(image, renderer.render(load_scene(scenes["sphere"])))


def test_render_many_returns_float_layers_on_request(scenes, renderer):
    from vkpipe.batch import render_many
    from vkpipe.scene import load_scene

    ((key, layers),) = render_many(scenes["sphere"], aovs="depth,id")
    assert key == ("sphere", None) and set(layers) == {"color", "depth", "id"}
    expected = renderer.render_layers(load_scene(scenes["sphere"]), ("depth", "id"))
    assert layers["color"].dtype == np.float32 and np.array_equal(layers["color"], expected["color"])
    assert np.array_equal(layers["depth"], expected["depth"]) and np.array_equal(layers["id"], expected["id"])


def test_aov_files_of_a_batch_are_the_outputs_modules(scenes, tmp_path, renderer):
    from vkpipe.outputs import render_outputs
    from vkpipe.scene import load_scene, scene_at

    result = run_cli("render", str(scenes["flag"]), "--frames", "0:2", "--aov", "depth,normal",
                     "-o", str(tmp_path / "f_#.png"))
    assert result.returncode == 0, result.stderr
    assert sorted(files_of(tmp_path)) == ["f_0.depth.exr", "f_0.normal.exr", "f_0.png",
                                          "f_1.depth.exr", "f_1.normal.exr", "f_1.png"]
    flag = load_scene(scenes["flag"])
    expected = render_outputs(renderer, scene_at(flag, 1), tmp_path / "f_1.png", ("depth", "normal"))
    assert {p.name: data for p, data in expected.items()} == {
        name: data for name, data in files_of(tmp_path).items() if name.startswith("f_1")}


def test_sweep_renders_each_value_as_its_override(scenes, tmp_path):
    result = run_cli("render", str(scenes["sphere"]), "--sweep", "image.width=32:64:3",
                     "-o", str(tmp_path / "{name}_{sweep}.png"), "--quiet")
    assert result.returncode == 0 and result.stderr == "", result.stderr
    assert [decoded(tmp_path / f"sphere_{i}.png").shape[1] for i in range(3)] == [32, 48, 64]


def test_progress_is_a_line_log_off_a_terminal_and_quiet_silences_it(scenes, tmp_path):
    args = ["render", str(scenes["flag"]), "--frames", "0:6", "--chunk-frames", "2"]
    logged = run_cli(*args, "-o", str(tmp_path / "a_#.png"))
    assert logged.returncode == 0, logged.stderr
    lines = logged.stderr.strip().splitlines()
    assert lines and lines[-1].startswith("vkpipe: 6/6 frames in ") and "frames/s" in lines[-1]
    quiet = run_cli(*args, "-o", str(tmp_path / "b_#.png"), "--quiet")
    assert quiet.returncode == 0 and quiet.stderr == ""
    single = run_cli("render", str(scenes["flag"]), "-o", str(tmp_path / "c.png"))
    assert single.returncode == 0 and single.stderr == ""
    one_task = run_cli(*args[:4], "-o", str(tmp_path / "d_#.png"))         # 6 frames, one chunk
    assert one_task.returncode == 0 and one_task.stderr == ""


@pytest.mark.parametrize("extra, needle", [
    (["--sweep", "camera.fov=20:40:3", "-o", "{name}.png"], "{sweep}"),
    (["--sweep", "camera.fvo=20:40:3", "-o", "{sweep}.png"], "camera.fvo"),
    (["--sweep", "camera.fov=20:400:3", "-o", "{sweep}.png"], "--sweep camera.fov=20:400:3"),
    (["--jobs", "0", "-o", "x.png"], "--jobs"),
    (["--jobs", "2", "--scheduler", "tcp://127.0.0.1:8786", "-o", "x.png"], "not allowed with"),
    (["--jobs", "2", "-o", "x.gif"], "--jobs"),
    (["--aov", "dpth", "-o", "x.png"], "depth"),
    (["--chunk-frames", "0", "-o", "x.png"], "--chunk-frames"),
    (["--scheduler", "127.0.0.1", "-o", "x.png"], "127.0.0.1"),
    (["--frames", "0:3", "-o", "x.png"], "####"),
])
def test_bad_batch_requests_are_exit_2_one_line_nothing_written(scenes, tmp_path, extra, needle):
    extra = [str(tmp_path / a) if a.endswith((".png", ".gif")) else a for a in extra]
    result = run_cli("render", str(scenes["sphere"]), *extra)
    assert result.returncode == 2, result.stderr
    (line,) = result.stderr.strip().splitlines()
    assert needle in line and "Traceback" not in line, line
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("extra", [[], ["--reference"]])
def test_two_scenes_of_the_same_name_are_refused(scenes, tmp_path, extra):
    other = tmp_path / "elsewhere"
    other.mkdir()
    (other / "sphere.toml").write_text(scenes["sphere"].read_text())
    result = run_cli("render", str(scenes["sphere"]), str(other / "sphere.toml"), "-o", str(tmp_path / "{name}.png"),
                     *extra)
    assert result.returncode == 2 and "same name" in result.stderr, result.stderr
    assert str(other / "sphere.toml") in result.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["elsewhere"]


def test_a_bad_variant_of_a_sweep_names_it_and_nothing_renders(scenes, tmp_path):
    result = run_cli("render", str(scenes["sphere"]), "--sweep", "camera.fov=60:240:3",
                     "-o", str(tmp_path / "{sweep}.png"))
    assert result.returncode == 2
    (line,) = result.stderr.strip().splitlines()
    assert "camera.fov" in line and "--sweep camera.fov=60:240:3" in line and "240" in line, line
    assert list(tmp_path.iterdir()) == []


def test_batch_stats_list_the_frames_and_files(scenes, tmp_path):
    import json

    result = run_cli("render", str(scenes["flag"]), "--frames", "0:3", "-o", str(tmp_path / "f_#.png"), "--stats",
                     "-q")
    assert result.returncode == 0, result.stderr
    stats = json.loads(result.stdout)
    assert stats["frames"] == 3 and sorted(Path(p).name for p in stats["files"]) == ["f_0.png", "f_1.png", "f_2.png"]


def test_reference_with_aovs_writes_the_outputs_modules_files(scenes, tmp_path):
    from vkpipe.outputs import reference_outputs
    from vkpipe.scene import load_scene

    result = run_cli("render", str(scenes["sphere"]), "--reference", "--aov", "depth", "-o", str(tmp_path / "r.png"))
    assert result.returncode == 0, result.stderr
    expected = reference_outputs(load_scene(scenes["sphere"]), tmp_path / "r.png", ("depth",))
    assert files_of(tmp_path) == {p.name: data for p, data in expected.items()}
    assert sorted(files_of(tmp_path)) == ["r.depth.exr", "r.png"]


def test_reference_with_16_bits_writes_a_16_bit_png(scenes, tmp_path):
    import png

    deep = tmp_path / "deep.toml"
    deep.write_text(scenes["sphere"].read_text().replace("[image]\n", "[image]\nbits = 16\n", 1))
    for scene, out in ((deep, "r16.png"), (scenes["sphere"], "r8.png")):
        result = run_cli("render", str(scene), "--reference", "-o", str(tmp_path / out))
        assert result.returncode == 0, result.stderr
    width, height, rows, info = png.Reader(filename=str(tmp_path / "r16.png")).asRGB()
    assert info["bitdepth"] == 16 and (width, height) == (48, 40)
    sixteen = np.array([list(row) for row in rows], np.float64).reshape(height, width, 3)
    eight = decoded(tmp_path / "r8.png").astype(np.float64)
    assert np.abs(sixteen / 257.0 - eight).max() <= 1.0
    assert np.any(sixteen % 257 != 0)          # more than 8 bits of it are used


def test_a_validation_message_fails_a_serial_batch_and_writes_nothing(scenes, tmp_path, monkeypatch, capsys):
    from batch_scenes import submit_validation_message
    from vkpipe import cli
    from vkpipe.renderer import Renderer

    original = Renderer.render

    def render(self, scene, **options):
        pixels = original(self, scene, **options)
        submit_validation_message(self, "a message from the batch test")
        return pixels

    monkeypatch.setattr(Renderer, "render", render)
    assert cli.main(["render", str(scenes["flag"]), "--frames", "0:2", "-o", str(tmp_path / "f_#.png")]) == 1
    lines = capsys.readouterr().err.strip().splitlines()
    assert lines[:2] == ["vkpipe: validation: a message from the batch test"] * 2
    assert lines[2:] == ["vkpipe: 2 Vulkan validation message(s)"]
    assert list(tmp_path.iterdir()) == []


def test_render_many_to_a_pattern_renders_the_animation_range(scenes, tmp_path):
    from vkpipe.batch import render_many

    paths = render_many({"a": scenes["flag"], "b": scenes["sphere"]}, output=str(tmp_path / "{name}_##.png"))
    assert [p.name for p in paths] == [f"a_{f:02d}.png" for f in range(12)] + ["b_00.png"]
    assert sorted(files_of(tmp_path)) == sorted(p.name for p in paths)
    with pytest.raises(SceneError, match="pattern"):
        render_many(scenes["flag"], frames=(0, 2), output=str(tmp_path / "one.png"))
    with pytest.raises(SceneError, match="{name}"):
        render_many([scenes["flag"], scenes["sphere"]], output=str(tmp_path / "x_#.png"))


def test_two_scenes_whose_frames_share_a_file_name_are_refused_naming_both(scenes, tmp_path):
    from vkpipe.batch import render_many
    from vkpipe.batch_jobs import file_jobs

    # f's frame 10 and f1's frame 0 are both out/f10.png.
    for stem in ("f", "f1"):
        (tmp_path / f"{stem}.toml").write_text(scenes["flag"].read_text())
    out = tmp_path / "out"
    out.mkdir()
    paths = [str(tmp_path / "f.toml"), str(tmp_path / "f1.toml")]
    with pytest.raises(SceneError) as raised:
        file_jobs(paths, str(out / "{name}#.png"), frames="0:11")
    message = raised.value.message
    assert "f.toml frame 10" in message and "f1.toml frame 0" in message and "f10.png" in message
    with pytest.raises(SceneError, match="frame 10 .*frame 0 .*f10.png"):
        render_many({"f": paths[0], "f1": paths[1]}, frames="0:11", output=str(out / "{name}#.png"))
    result = run_cli("render", paths[0], paths[1], "--frames", "0:11", "-o", str(out / "{name}#.png"))
    assert result.returncode == 2 and len(result.stderr.strip().splitlines()) == 1, result.stderr
    assert "f10.png" in result.stderr
    assert not list(out.iterdir())
    # Apart, they pass.
    assert len(file_jobs(paths, str(out / "{name}_##.png"), frames="0:11")) == 2


def test_a_batch_that_fails_prints_its_error_and_no_progress_line(scenes, tmp_path, monkeypatch, capsys):
    from batch_scenes import submit_validation_message
    from vkpipe import cli
    from vkpipe.renderer import Renderer

    original, calls = Renderer.render, []

    def render(self, scene, **options):        # the third frame (third task) fails
        pixels = original(self, scene, **options)
        calls.append(1)
        if len(calls) == 3:
            submit_validation_message(self, "a message from the batch test")
        return pixels

    monkeypatch.setattr(Renderer, "render", render)
    # Not --quiet, stderr not a terminal: a progress log, whose last line is for success only.
    assert cli.main(["render", str(scenes["flag"]), "--frames", "0:3", "--chunk-frames", "1",
                     "-o", str(tmp_path / "f_#.png")]) == 1
    lines = capsys.readouterr().err.strip().splitlines()
    assert lines == ["vkpipe: validation: a message from the batch test", "vkpipe: 1 Vulkan validation message(s)"]
