"""[image] path: "auto" | "forward" | "deferred", its default, its error and its override."""
from __future__ import annotations

import subprocess
import sys

import pytest

from vkpipe.errors import SceneError
from vkpipe.scene import ImageSettings, parse_scene

SPHERE = '[[object]]\nsurface = "sphere"\n'


def parse(text: str, **kwargs):
    return parse_scene(text, source="scene.toml", **kwargs)


def error_of(text: str, **kwargs) -> SceneError:
    with pytest.raises(SceneError) as info:
        parse(text, **kwargs)
    return info.value


def test_the_default_is_auto():
    assert parse(SPHERE).image.path == "auto"
    assert ImageSettings().path == "auto"


@pytest.mark.parametrize("path", ["auto", "forward", "deferred"])
def test_each_path_is_read(path):
    assert parse(f'[image]\npath = "{path}"\n' + SPHERE).image.path == path


@pytest.mark.parametrize("value, shown", [('"Deferred"', '"Deferred"'), ('"gbuffer"', '"gbuffer"'),
                                          ("1", "1"), ("true", "true"), ('""', '""')])
def test_a_bad_path_is_one_line_at_image_path_naming_the_three(value, shown):
    error = error_of(f"[image]\npath = {value}\n" + SPHERE)
    assert error.key_path == "image.path"
    text = str(error)
    assert "\n" not in text.strip()
    for name in ('"auto"', '"forward"', '"deferred"'):
        assert name in error.message
    assert f"got {shown}" in error.message
    assert "line 2" in text or ":2" in text


def test_a_near_miss_gets_a_did_you_mean():
    error = error_of('[image]\npath = "deffered"\n' + SPHERE)
    assert error.key_path == "image.path"
    assert "deferred" in (error.hint or "")


@pytest.mark.parametrize("define, expected", [("image.path=deferred", "deferred"),
                                              ('image.path="forward"', "forward"),
                                              ("image.path=auto", "auto")])
def test_the_override_sets_it(define, expected):
    assert parse('[image]\npath = "forward"\n' + SPHERE, overrides=[define]).image.path == expected
    assert parse(SPHERE, overrides=[define]).image.path == expected


def test_a_bad_override_names_the_override():
    error = error_of(SPHERE, overrides=["image.path=defered"])
    assert error.key_path == "image.path"
    assert "-D image.path=defered" in error.message
    assert '"deferred"' in error.message


def test_the_cli_refuses_a_bad_path_with_exit_2_and_one_line(tmp_path):
    scene = tmp_path / "scene.toml"
    scene.write_text(SPHERE)
    done = subprocess.run([sys.executable, "-m", "vkpipe", "render", str(scene), "-o", str(tmp_path / "out.png"),
                           "-D", "image.path=sideways"], capture_output=True, text=True, timeout=120)
    assert done.returncode == 2
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, done.stderr
    assert "image.path" in lines[0] and '"deferred"' in lines[0]
    assert not (tmp_path / "out.png").exists()
