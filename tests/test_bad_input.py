"""Bad input of every class is exit 2 with one line naming the file, line and key path;
extreme but valid input renders with nothing on stderr. (The fuzz test,
tests/test_fuzz.py, checks the same rule on generated cases.)"""
from __future__ import annotations

import json
import os
import subprocess
import warnings
import sys
from pathlib import Path

import pytest

from vkpipe.errors import SceneError, one_line
from vkpipe.expressions import ExpressionError, evaluate
from vkpipe.scene import (
    DEFAULT_MEMORY_BUDGET, MAX_LIGHTS, MAX_OBJECTS, load_scene, mesh_bytes, parse_memory_budget, parse_scene,
    scene_from_dict,
)

ROOT = Path(__file__).resolve().parent.parent
SPHERE = '[[object]]\nsurface = "sphere"\n'
SIZE = ["--width", "16", "--height", "12"]


def error_of(text: str, **kwargs) -> SceneError:
    with pytest.raises(SceneError) as info:
        parse_scene(text, source="scene.toml", **kwargs)
    return info.value


def assert_one_line(text: str) -> None:
    # str.splitlines() breaks at \n, \r, \v, \f, \x1c-\x1e, \x85, U+2028 and U+2029.
    assert len(text.splitlines()) == 1 and "\t" not in text, repr(text)


def cli(argv: list[str], capfd) -> tuple[int, str, str]:
    """vkpipe.cli.main in this process; stdout and stderr as the file descriptors saw them."""
    from vkpipe.cli import main

    capfd.readouterr()
    with warnings.catch_warnings():
        warnings.simplefilter("always")     # as a fresh process would show each warning once
        try:
            code = main(argv)
        except SystemExit as stop:
            code = stop.code
    out, err = capfd.readouterr()
    return code, out, err


# --------------------------------------------------------------------------
# One line, whatever the key, value or path holds

@pytest.mark.parametrize("key", ["a\nb", "a\rb", "a\u2028b", "a\u2029b", "a\x85b", "a\x1bb", "a\x0bb", "a\x1cb"])
def test_a_key_with_a_line_break_still_gives_one_line(key):
    e = error_of(SPHERE + f"{json.dumps(key)} = 1\n")      # a JSON string is a TOML basic string here
    assert e.key_path == f"object[0].{key}"          # the attribute keeps the key as it is
    assert_one_line(str(e))
    assert e.line == 3


def test_escapes_are_readable():
    assert one_line("a\nb\u2028c\x1b[0m\td") == "a\\nb\\u2028c\\x1b[0m\\td"
    assert one_line("x" * 5000).endswith("...") and len(one_line("x" * 5000)) == 2000


def test_a_scene_file_name_with_a_newline(tmp_path, capfd):
    scene = tmp_path / "a\nb.toml"
    scene.write_text("[camera]\nfov = 0\n")
    code, _, err = cli(["render", str(scene), "-o", str(tmp_path / "out.png"), *SIZE], capfd)
    assert code == 2
    assert_one_line(err)
    assert "a\\nb.toml:2: camera.fov" in err


def test_a_string_holding_a_line_separator_does_not_move_the_line_numbers():
    # TOML ends lines at \n only: U+2028 inside a string is not a line break.
    e = error_of('[image]\nbackground = [0, 0, 0] # \u2028\u2028\n[camera]\nfvo = 1\n')
    assert e.key_path == "camera.fvo" and e.line == 4


def test_an_argument_with_a_newline(tmp_path, capfd):
    code, _, err = cli(["render", "x.toml", "-o", "out.png", "a\nb\u2028c"], capfd)   # argparse echoes it
    assert code == 2
    assert_one_line(err)


# --------------------------------------------------------------------------
# Files that are not scene files: refused before they are read

def test_a_fifo_is_refused_without_blocking(tmp_path):
    fifo = tmp_path / "scene.toml"
    os.mkfifo(fifo)
    # In a subprocess: if open() blocked, the timeout would say so instead of hanging the tests.
    result = subprocess.run([sys.executable, "-m", "vkpipe", "render", str(fifo), "-o", str(tmp_path / "o.png")],
                            capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert result.returncode == 2
    assert_one_line(result.stderr)
    assert "is not a regular file (a FIFO)" in result.stderr


@pytest.mark.parametrize("device, kind", [("/dev/zero", "character device"), ("/dev/null", "character device")])
def test_a_device_is_refused(device, kind):
    with pytest.raises(SceneError) as info:
        load_scene(device)
    assert f"is not a regular file (a {kind})" in str(info.value)


def test_a_file_over_16_mib_is_refused_before_reading(tmp_path):
    big = tmp_path / "big.toml"
    with open(big, "wb") as f:
        f.truncate((16 << 20) + 1)         # sparse: no 16 MiB written
    with pytest.raises(SceneError) as info:
        load_scene(big)
    assert "too large for a scene file" in str(info.value) and "at most 16 MiB" in str(info.value)


def test_a_file_of_exactly_16_mib_is_read(tmp_path):
    scene = tmp_path / "comments.toml"
    line = "#" * 1023 + "\n"
    scene.write_text(SPHERE + line * ((16 << 20) // 1024 - 1) + "#" * (1024 - len(SPHERE)))
    assert scene.stat().st_size == 16 << 20
    assert len(load_scene(scene).objects) == 1


def test_a_path_with_a_nul_character():
    with pytest.raises(SceneError):
        load_scene("a\x00b.toml")


@pytest.mark.parametrize("texture", ["fifo", "/dev/zero"])
def test_a_texture_that_is_not_a_regular_file(tmp_path, texture):
    if texture == "fifo":
        os.mkfifo(tmp_path / "fifo")
    e = error_of(f'[material.m]\ntexture = "{texture}"\n', base_dir=str(tmp_path))
    assert e.key_path == "material.m.texture" and e.line == 2
    assert "is not a regular file" in e.message


# --------------------------------------------------------------------------
# The reported internal errors, now bad input with a key path and a line

@pytest.mark.parametrize("text, key_path, line, needle", [
    ("[camera]\nnear = 1e-300\n", "camera.near", 2, "at least 1e-06"),
    (SPHERE + 'radius = "sin"\n', "object[0].radius", 3, "'sin' is a function"),
    ("[camera]\neye = [0, 1, 1e308]\n", "camera.eye", 2, "at most 1e+09 in magnitude"),
    ('[[object]]\nsurface = "torus"\nr = 1e-308\n', "object[0].r", 3, "[1e-06, 1e+06]"),
    (SPHERE + 'radius = "((9**999)**999)**999"\n', "object[0].radius", 3, "overflows"),
    (SPHERE + 'radius = "min(1e308 * 10, 1)"\n', "object[0].radius", 3, "not finite"),
    (SPHERE + 'radius = "(-8) ** 0.5"\n', "object[0].radius", 3, "math domain error"),
    (SPHERE + 'radius = "99999999999999999999"\n', "object[0].radius", 3, "integer literal too large"),
    (SPHERE + 'radius = "2e6"\n', "object[0].radius", 3, 'got "2e6" = 2e+06'),
    ("[camera]\nfov = 1e-31\n", "camera.fov", 2, "at least 1e-30 degrees"),
    ("[camera]\nfar = 1e10\n", "camera.far", 2, "at most 1e+09"),
    ("[image]\ntolerance = 0\n", "image.tolerance", 2, "must be > 0"),
    (SPHERE + "scale = 1e-7\n", "object[0].scale", 3, "[1e-06, 1e+06]"),
    (SPHERE + "scale = [1, 1, 1e7]\n", "object[0].scale", 3, "[1e-06, 1e+06]"),
    (SPHERE + "translate = [1e10, 0, 0]\n", "object[0].translate", 3, "at most 1e+09"),
    ('[[object]]\nsurface = "flag"\nK = 1e4\n', "object[0].K", 3, "at most 1000"),
    ('[[object]]\nsurface = "flag"\nD = 2e6\n', "object[0].D", 3, "at most 1e+06"),
    ('[material.m]\nchecker = [65537, 1]\n', "material.m.checker", 2, "at most 65536"),
    ('[material.m]\nshininess = 1e10\n', "material.m.shininess", 2, "at most 1e+09"),
    ("[animation]\nframes = [0, 1000001]\n", "animation.frames", 2, "stop <= 1000000"),
    ("[animation]\nfps = 0.001\n", "animation.fps", 2, "[0.01, 1000]"),
    ("[image]\nwidth = 99999999999999999999999\n", "image.width", 2, "got 99999999999999999999999"),
])
def test_extreme_values_are_bad_input_with_key_and_line(text, key_path, line, needle):
    e = error_of(text)
    assert (e.key_path, e.line) == (key_path, line), str(e)
    assert needle in str(e), str(e)
    assert_one_line(str(e))


@pytest.mark.parametrize("opener, closer", [("[", "]"), ("{ a = ", " }")])
def test_deep_nesting_is_bad_input_with_its_line(opener, closer):
    e = error_of("[camera]\n\neye = " + opener * 3000 + "1" + closer * 3000 + "\n")
    assert e.line == 3 and "nested too deeply" in e.message, str(e)


def test_deeply_nested_values_that_parse_are_shown_shortly():
    e = error_of("[camera]\neye = " + "[" * 300 + "1" + "]" * 300 + "\n")
    assert e.key_path == "camera.eye" and len(str(e)) < 300


def test_a_key_of_a_million_dotted_parts_is_refused_before_parsing():
    # tomllib's time and memory grow with the square of the parts: this would exhaust the machine.
    e = error_of("\n" + "a." * 1_000_000 + "b = 1\n")
    assert e.line == 2 and "more than 100 parts" in e.message


def test_a_key_of_100_parts_is_read_and_one_of_101_is_not():
    assert error_of("a." * 99 + "b = 1\n").key_path == "a"           # an unknown key, but parsed
    e = error_of('[image]\n"x" . ' + "a." * 99 + "b = 1\n")       # a quoted part counts too
    assert e.line == 2 and "more than 100 parts" in e.message


def test_an_integer_of_5000_digits_is_bad_input_with_its_line():
    e = error_of("[image]\n\nwidth = " + "9" * 5000 + "\n")
    assert e.line == 3 and "more than" in e.message and "digits" in e.message


@pytest.mark.parametrize("text", [
    "sin", "9 ** 999 ** 999", "((9**999)**999)**999", "(-8) ** 0.5", "1e308 * 10", "min(1e308 * 10, 1)",
    "99999999999999999999", "-" * 150 + "1", "(" * 240 + "1" + ")" * 240, "1" + " + 1" * 120, "0 ** -1",
    "1e999", "frame.real", "floor(1e308) * 10", "\x00", "2 ** 1001",
])
def test_the_evaluator_refuses_unbounded_work_and_overflow(text):
    with pytest.raises(ExpressionError):
        evaluate(text, {"frame": 0.0, "t": 0.0})


def test_the_evaluator_computes_in_floats():
    assert evaluate("7 // 2 + 2 ** 10", {"frame": 0.0, "t": 0.0}) == 1027.0
    assert evaluate("1" + " + 1" * 60, {"frame": 0.0, "t": 0.0}) == 61.0


def test_frame_ranges_are_bounded(tmp_path, capfd):
    scene = tmp_path / "s.toml"
    scene.write_text(SPHERE)
    for frames in ("0:99999999999999999999999", "0:1000001"):
        code, _, err = cli(["render", str(scene), "--frames", frames, "-o", str(tmp_path / "o_####.png"),
                            *SIZE], capfd)
        assert code == 2, err
        assert_one_line(err)
        assert "--frames must have STOP <= 1000000" in err


# --------------------------------------------------------------------------
# Counts

def test_sixteen_lights_load_and_the_seventeenth_is_named_with_its_line():
    light = "[[light]]\nposition = [1.0, 2.0, 3.0]\n"
    assert MAX_LIGHTS == 16
    assert len(parse_scene(light * 16).lights) == 16
    e = error_of(light * 17)
    assert e.key_path == "light[16]" and e.line == 33
    assert "at most 16" in e.message and "has 17" in e.message


def test_the_object_cap():
    assert MAX_OBJECTS == 100_000
    objects = [{"surface": "plane", "tessellation": [1, 1]}] * 100_000
    assert len(scene_from_dict({"object": objects}).objects) == 100_000
    with pytest.raises(SceneError) as info:
        scene_from_dict({"object": objects + [{"surface": "plane"}]})
    assert info.value.key_path == "object[100000]" and "at most 100000" in info.value.message


def test_the_object_cap_has_a_line(tmp_path):
    scene = tmp_path / "many.toml"
    scene.write_text("[[object]]\n" * 100_001)
    with pytest.raises(SceneError) as info:
        load_scene(scene)
    assert info.value.key_path == "object[100000]" and info.value.line == 100_001


# --------------------------------------------------------------------------
# The memory budget

def test_mesh_bytes():
    # (M+1)(N+1) vertices of 32 bytes and 2MN triangles of three 4-byte indices.
    assert mesh_bytes(1, 1) == 4 * 32 + 2 * 3 * 4
    assert mesh_bytes(8191, 4095) == 8192 * 4096 * 32 + 2 * 8191 * 4095 * 12


@pytest.mark.parametrize("value, expected", [
    (1024, 1024), ("512MiB", 512 << 20), ("2GiB", 2 << 30), ("2 gib", 2 << 30), ("1.5 GB", 1_500_000_000),
    ("100kB", 100_000), ("1TiB", 1 << 40), ("152", 152), (" 7 B ", 7),
])
def test_memory_budget_values(value, expected):
    assert parse_memory_budget(value) == expected


@pytest.mark.parametrize("value", [0, -1, "0", "abc", "5 parsecs", "1e9", True, 1.5, "", "2GiB2", 1 << 60])
def test_bad_memory_budgets(value):
    with pytest.raises(ValueError):
        parse_memory_budget(value)
    text = f"[image]\nmemory_budget = {value!r}\n".replace("'", '"').replace("True", "true")
    e = error_of(text)
    assert e.key_path == "image.memory_budget" and e.line == 2


def test_the_default_budget_and_the_environment(monkeypatch):
    monkeypatch.delenv("VKPIPE_MEMORY_BUDGET", raising=False)
    assert parse_scene(SPHERE).image.memory_budget == DEFAULT_MEMORY_BUDGET == 1 << 30
    monkeypatch.setenv("VKPIPE_MEMORY_BUDGET", "2GiB")
    assert parse_scene(SPHERE).image.memory_budget == 2 << 30
    assert parse_scene("[image]\nmemory_budget = 1000\n").image.memory_budget == 1000   # the file wins
    monkeypatch.setenv("VKPIPE_MEMORY_BUDGET", "lots")
    with pytest.raises(SceneError) as info:
        parse_scene(SPHERE)
    assert "VKPIPE_MEMORY_BUDGET" in str(info.value)


def test_the_budget_counts_every_fixed_tessellation_once_per_mesh():
    big = '[[object]]\nsurface = "sphere"\nradius = {r}\ntessellation = [8191, 4095]\n'
    budget = "[image]\nmemory_budget = \"2GiB\"\n"
    # One such object is 1.75 GiB; two identical ones share one mesh.
    assert len(parse_scene(budget + big.format(r=1) * 2).objects) == 2
    e = error_of(budget + big.format(r=1) + big.format(r=2))
    assert e.key_path == "object[0].tessellation" and e.line == 6
    assert "need 3.5 GiB of vertex and index memory, over the 2 GiB memory cap" in e.message
    assert "largest: object[0] [8191, 4095] 1.75 GiB, object[1] [8191, 4095] 1.75 GiB" in e.message
    assert len(parse_scene(budget.replace("2GiB", "4GiB") + big.format(r=1) + big.format(r=2)).objects) == 2


def test_auto_objects_are_left_to_the_renderer():
    assert parse_scene("[image]\nmemory_budget = 100\n" + SPHERE).objects[0].tessellation == "auto"


# --------------------------------------------------------------------------
# Exit 0 means an empty stderr: extreme values that are valid render quietly

QUIET_SCENES = {
    "tiny sphere": SPHERE + "radius = 1e-6\n[camera]\neye = [0, 0, 1e-5]\nnear = 1e-6\n",
    "huge sphere far away": SPHERE + "radius = 1e6\nscale = 1e2\n[camera]\neye = [0, 0, 1e9]\nfar = 1e9\n"
                                     "near = 1e3\n",
    "narrow fov": SPHERE + "[camera]\nfov = 0.001\n",
    "wide fov": SPHERE + "[camera]\nfov = 179.999\n",
    "denormal up": SPHERE + "[camera]\nvup = [0, 5e-324, 0]\n",
    "tiny axis": SPHERE + "rotate = { axis = [1e-300, 0, 0], angle = 1e9 }\n",
    "bright light": SPHERE + "material = { kd = [1e9, 0, 0], shininess = 1e9 }\n[[light]]\n"
                             "position = [1e9, 1e9, 1e9]\nLe = [1e9, 1e9, 1e9]\n",
    "wavy flag": '[[object]]\nsurface = "flag"\nK = 1000\nD = 1e6\nphase = 1e9\n',
    "thin torus": '[[object]]\nsurface = "torus"\nR = 1e6\nr = 1e-6\n[camera]\neye = [0, 0, 3e6]\nfar = 1e7\n',
    "small tolerance": "[image]\ntolerance = 0.001\n" + SPHERE,
    # The auto rule stops at the memory budget (tests/test_budget.py checks the grid and memory).
    "tiny tolerance": "[image]\ntolerance = 1e-300\n" + SPHERE,
    "tiny fov": SPHERE + "[camera]\nfov = 1e-7\n",
    "tiniest fov": SPHERE + "[camera]\nfov = 1e-30\n",
    "dense checker": SPHERE + 'material = { texture = "checker", checker = [65536, 65536] }\n',
}


@pytest.mark.parametrize("name", sorted(QUIET_SCENES))
def test_extreme_but_valid_scenes_render_with_an_empty_stderr(tmp_path, capfd, name):
    scene = tmp_path / "scene.toml"
    scene.write_text(QUIET_SCENES[name])
    out = tmp_path / "out.png"
    code, _, err = cli(["render", str(scene), "-o", str(out), *SIZE], capfd)
    assert (code, err) == (0, "")
    assert out.read_bytes().startswith(b"\x89PNG")


# --------------------------------------------------------------------------
# A reader that goes away

def test_info_into_a_closed_pipe_is_quiet(tmp_path):
    err = tmp_path / "err"
    # `true` exits without reading: the pipe is closed before vkpipe writes (buffered) its lines.
    result = subprocess.run(f'"{sys.executable}" -m vkpipe info 2>"{err}" | true; '
                            'echo "${PIPESTATUS[0]}"', shell=True, executable="/bin/bash",
                            capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert err.read_text() == ""
    assert result.stdout.strip() == "0"


def test_render_stats_into_a_closed_pipe_is_quiet(tmp_path):
    scene = tmp_path / "s.toml"
    scene.write_text(SPHERE)
    err = tmp_path / "err"
    command = (f'"{sys.executable}" -m vkpipe render "{scene}" -o "{tmp_path / "o.png"}" --width 16 --height 12 '
               f'--stats 2>"{err}" | true; echo "${{PIPESTATUS[0]}}"')
    result = subprocess.run(command, shell=True, executable="/bin/bash", capture_output=True, text=True,
                            timeout=120, cwd=ROOT)
    assert err.read_text() == ""
    assert result.stdout.strip() == "0"
    assert (tmp_path / "o.png").exists()


# --------------------------------------------------------------------------
# The auto rule on shapes beyond the limits (a Surface built in code)

@pytest.mark.parametrize("surface", ["torus r=1e-308", "sphere radius=1e300", "sphere radius=1e-300"])
@pytest.mark.parametrize("tolerance", [0.5, 1e-300])
def test_the_auto_rule_never_overflows(surface, tolerance):
    import numpy as np

    from vkpipe import surfaces, transforms
    from vkpipe.tessellation import choose_tessellation

    name, parameter = surface.split()
    key, value = parameter.split("=")
    shape = surfaces.make_surface(name, {key: float(value)})
    view = transforms.look_at([0.0, 0.0, 5.0], [0.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    max_vertices = (1 << 30) // 32
    with warnings.catch_warnings():
        warnings.simplefilter("error")      # no numpy warning either
        choice = choose_tessellation(shape, np.eye(4), view, 40.0, 480, 1.0, 20.0, tolerance,
                                     max_vertices=max_vertices, aspect=4 / 3)
    minimum = surfaces.SURFACES[name].min_grid
    assert choice.m >= minimum[0] and choice.n >= minimum[1]
    assert (choice.m + 1) * (choice.n + 1) <= max_vertices


@pytest.mark.parametrize("output", ["/proc/out.png", "/proc/out_####.png"])
def test_an_output_that_cannot_be_created_is_bad_input(tmp_path, capfd, output):
    scene = tmp_path / "s.toml"
    scene.write_text(SPHERE + "tessellation = [8, 4]\n")
    frames = ["--frames", "0:2"] if "#" in output else []
    code, _, err = cli(["render", str(scene), "-o", output, *frames, *SIZE], capfd)
    assert code == 2, err
    assert_one_line(err)
    # The message names the file that could not be made (the first frame's, for a pattern).
    assert f"cannot write '{output.replace('####', '0000')}'" in err or f"cannot write output '{output}'" in err
