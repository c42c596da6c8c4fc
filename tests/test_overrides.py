"""``-D key.path=value``: a scene key set from outside the file is the same as editing the
file (byte-identical renders), validated as the file's keys are, and its errors name it;
and several scenes in one command, each written to its name as when rendered alone."""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from vkpipe.errors import SceneError
from vkpipe.overrides import parse_override
from vkpipe.scene import load_scene, parse_scene

SCENE = """\
[image]
width = 64
height = 48

[camera]
eye = [0.0, -3.0, 2.0]
vup = [0.0, 0.0, 1.0]
fov = 45.0

[[light]]
position = [2.0, -3.0, 4.0]

[material.gold]
kd = [0.8, 0.6, 0.2]

[[object]]
surface = "sphere"
material = "gold"
translate = [-0.8, 0.0, 0.0]

[[object]]
surface = "torus"
r = 0.25
material = { kd = [0.2, 0.4, 0.8] }
translate = [0.8, 0.0, 0.0]
"""

# (the -D texts, the same change made by editing the file's text)
EDITS = [
    (["camera.fov=30"], ("fov = 45.0", "fov = 30")),
    (["object[1].material.kd=[1,0,0]"], ("kd = [0.2, 0.4, 0.8]", "kd = [1, 0, 0]")),
    (["light[0].position=[0,5,5]"], ("position = [2.0, -3.0, 4.0]", "position = [0, 5, 5]")),
    (["material.gold.shininess=80", "object[0].surface=torus"],
     ('[material.gold]\nkd = [0.8, 0.6, 0.2]', '[material.gold]\nkd = [0.8, 0.6, 0.2]\nshininess = 80')),
    (["image.background=[0.2, 0.2, 0.3]"], ("[image]\n", "[image]\nbackground = [0.2, 0.2, 0.3]\n")),
]


@pytest.mark.parametrize("defines, edit", EDITS, ids=[d[0] for d, _ in EDITS])
def test_an_override_renders_as_editing_the_file(renderer, tmp_path, defines, edit):
    (tmp_path / "scene.toml").write_text(SCENE)
    edited = SCENE.replace(*edit)
    if "object[0].surface=torus" in defines:
        edited = edited.replace('surface = "sphere"', 'surface = "torus"')
    assert edited != SCENE
    (tmp_path / "edited.toml").write_text(edited)
    overridden = load_scene(tmp_path / "scene.toml", overrides=defines)
    by_hand = load_scene(tmp_path / "edited.toml")
    assert overridden.objects == by_hand.objects and overridden.camera == by_hand.camera
    assert np.array_equal(renderer.render(overridden), renderer.render(by_hand))
    assert not np.array_equal(renderer.render(load_scene(tmp_path / "scene.toml")), renderer.render(by_hand))


@pytest.mark.parametrize("define, words", [
    ("camera.fov", "must be KEY.PATH=VALUE"),
    ("=3", "must be KEY.PATH=VALUE"),
    ("camera..fov=3", "is not a key path"),
    ("camera.fov=[1,", "is not a TOML value"),
    ("object[5].material.kd=[1,0,0]", "object[5] does not exist: the scene has 2 [[object]] entries"),
    ("object.material.kd=[1,0,0]", "object is an array of tables: give the entry's index"),
    ("camera.fov.x=1", "camera.fov is not a table"),
])
def test_an_override_that_cannot_be_set_says_why(define, words):
    with pytest.raises(SceneError) as caught:
        parse_scene(SCENE, overrides=[define])
    text = str(caught.value)
    assert text.startswith(f"-D {define}") and words in text and "\n" not in text, text


@pytest.mark.parametrize("define, key, words", [
    ("camera.fov=500", "camera.fov", "must be"),
    ("camera.fovv=30", "camera.fovv", "did you mean 'fov'"),
    ("object[1].material.kd=[1,0]", "object[1].material.kd", "3-vector"),
    ("object[0].surface=spher", "object[0].surface", "sphere"),
])
def test_an_override_is_validated_as_the_file_and_its_error_names_it(define, key, words):
    with pytest.raises(SceneError) as caught:
        parse_scene(SCENE, source="scene.toml", overrides=[define])
    error = caught.value
    assert error.key_path == key and words in str(error) and f"(set by -D {define})" in str(error), str(error)
    assert error.line is None          # the value is not on any line of the file


def test_values_are_toml_and_a_bare_word_is_its_string():
    assert parse_override("camera.fov=30").value == 30
    assert parse_override('object[0].material.texture="checker"').value == "checker"
    assert parse_override("object[0].material.texture=checker").value == "checker"
    assert parse_override("object[0].rotate={ axis = [0, 0, 1], angle = 45 }").value == {
        "axis": [0, 0, 1], "angle": 45}
    assert parse_override("light[0].position = [0, 5, 5]").parts == (("light", 0), ("position", None))


def test_the_cli_takes_repeated_defines_and_exits_2_naming_a_bad_one(tmp_path):
    (tmp_path / "scene.toml").write_text(SCENE)
    (tmp_path / "edited.toml").write_text(SCENE.replace("fov = 45.0", "fov = 30").replace("r = 0.25", "r = 0.4"))
    run = [sys.executable, "-m", "vkpipe", "render"]
    subprocess.run(run + [tmp_path / "scene.toml", "-D", "camera.fov=30", "-D", "object[1].r=0.4", "-o",
                          tmp_path / "a.png"], check=True, capture_output=True)
    subprocess.run(run + [tmp_path / "edited.toml", "-o", tmp_path / "b.png"], check=True, capture_output=True)
    assert (tmp_path / "a.png").read_bytes() == (tmp_path / "b.png").read_bytes()
    bad = subprocess.run(run + [tmp_path / "scene.toml", "-D", "camera.fov=500", "-o", tmp_path / "c.png"],
                         capture_output=True, text=True)
    assert bad.returncode == 2 and "(set by -D camera.fov=500)" in bad.stderr
    assert len(bad.stderr.strip().splitlines()) == 1 and not (tmp_path / "c.png").exists()


def test_several_scenes_render_to_their_names_as_each_alone(tmp_path):
    """vkpipe render A.toml B.toml -o out/{name}.png: each scene's file is what rendering it
    alone writes; every scene is read before any is rendered, and -o must hold {name}."""
    (tmp_path / "a.toml").write_text(SCENE)
    (tmp_path / "b.toml").write_text(SCENE.replace("fov = 45.0", "fov = 30"))
    run = [sys.executable, "-m", "vkpipe", "render"]
    (tmp_path / "out").mkdir()
    subprocess.run(run + [tmp_path / "a.toml", tmp_path / "b.toml", "-D", "object[1].r=0.4", "-o",
                          tmp_path / "out" / "{name}.png"], check=True, capture_output=True)
    for name in "ab":
        subprocess.run(run + [tmp_path / f"{name}.toml", "-D", "object[1].r=0.4", "-o", tmp_path / f"{name}.png"],
                       check=True, capture_output=True)
        assert (tmp_path / "out" / f"{name}.png").read_bytes() == (tmp_path / f"{name}.png").read_bytes()
    (tmp_path / "bad.toml").write_text(SCENE.replace("fov = 45.0", "fov = 500"))
    for scenes, output, words in (
            (["a.toml", "bad.toml"], "more_{name}.png", "bad.toml"),
            (["a.toml", "b.toml"], "one.png", "must hold {name}")):
        bad = subprocess.run(run + [tmp_path / s for s in scenes] + ["-o", tmp_path / output],
                             capture_output=True, text=True)
        assert bad.returncode == 2 and words in bad.stderr and len(bad.stderr.strip().splitlines()) == 1
    assert not list(tmp_path.glob("more_*")) and not (tmp_path / "one.png").exists()
