"""Animated scenes: safe expressions, per-frame evaluation, frame output, memory."""
from __future__ import annotations

import math
import resource

import numpy as np
import pytest

from vkpipe.animation import frame_path, render_animation
from vkpipe.errors import SceneError
from vkpipe.expressions import ExpressionError, evaluate
from vkpipe.scene import parse_scene, scene_at, scene_from_dict


@pytest.mark.parametrize("text, frame, expected", [
    ("0.1 * frame", 7, 0.7), ("2 ** 3 - 1", 0, 7.0), ("-frame % 5", 3, 2.0), ("7 // 2", 0, 3.0),
    ("4 * sin(t)", 15, 4 * math.sin(0.5)), ("max(1, frame) + pi", 0, 1 + math.pi),
    ("atan2(1, 1) * 4", 0, math.pi), ("sqrt(abs(-16))", 0, 4.0),
])
def test_expressions_evaluate(text, frame, expected):
    assert evaluate(text, {"frame": frame, "t": frame / 30}) == pytest.approx(expected, abs=1e-12)


@pytest.mark.parametrize("text", [
    "__import__('os')", "open('x')", "frame.real", "[1, 2]", "lambda: 1", "x", "'a' * 3", "1 if t else 2",
    "frame < 3", "9 ** 9 ** 9", "sin(t=1)", "", "1 +", "sqrt(-1)", "1 / 0", "exp(1000)", "True",
])
def test_unsafe_or_bad_expressions_are_refused(text):
    with pytest.raises(ExpressionError):
        evaluate(text, {"frame": 1.0, "t": 0.5})


ANIMATED = """
[image]
width = 64
height = 48

[animation]
frames = [0, 12]
fps = 10

[camera]
eye = ["4 * sin(t)", 0.5, "4 * cos(t)"]

[[object]]
surface = "flag"
phase = "0.1 * frame"
tessellation = [40, 10]
rotate = { axis = [0.0, 1.0, 0.0], angle = "3 * frame" }
"""


def test_scene_at_evaluates_every_expression():
    scene = parse_scene(ANIMATED)
    assert scene.animation.frames == range(0, 12)
    frame = scene_at(scene, 5)
    assert frame.objects[0].params["phase"] == pytest.approx(0.5)
    assert frame.objects[0].rotate.angle == pytest.approx(15.0)
    assert frame.camera.eye == pytest.approx((4 * math.sin(0.5), 0.5, 4 * math.cos(0.5)))
    assert scene.objects[0].params["phase"] == 0.0       # the scene itself is frame 0


def test_a_bad_expression_names_its_key_and_line():
    with pytest.raises(SceneError) as info:
        parse_scene(ANIMATED.replace('"0.1 * frame"', '"0.1 * frme"'), source="a.toml")
    assert info.value.key_path == "object[0].phase" and info.value.line == 15
    assert "frme" in str(info.value)


def test_static_scene_is_not_animated():
    scene = scene_from_dict({"object": [{"surface": "sphere"}]})
    assert scene.animation is None and scene_at(scene, 9) is scene


def test_animation_frames_equal_single_renders(renderer, tmp_path):
    scene = parse_scene(ANIMATED)
    written = render_animation(renderer, scene, str(tmp_path / "f_###.png"), range(3, 6), progress=False)
    assert [p.name for p in written] == ["f_003.png", "f_004.png", "f_005.png"]
    from PIL import Image

    for frame, path in zip(range(3, 6), written):
        t = frame / 10
        static = ANIMATED.replace('"0.1 * frame"', repr(0.1 * frame)).replace('"3 * frame"', repr(3.0 * frame))
        static = static.replace('["4 * sin(t)", 0.5, "4 * cos(t)"]', f"[{4 * math.sin(t)!r}, 0.5, {4 * math.cos(t)!r}]")
        single = renderer.render(parse_scene(static))
        assert np.array_equal(np.asarray(Image.open(path)), single), frame
    # Different frames really differ.
    a, b = (np.asarray(Image.open(p)) for p in written[:2])
    assert not np.array_equal(a, b)


def test_gif_output(renderer, tmp_path):
    from PIL import Image

    out = render_animation(renderer, parse_scene(ANIMATED), str(tmp_path / "a.gif"), range(0, 4), progress=False)
    with Image.open(out[0]) as gif:
        assert gif.n_frames == 4 and gif.size == (64, 48)
    assert [p.name for p in tmp_path.iterdir()] == ["a.gif"]


def test_several_frames_need_a_pattern(renderer, tmp_path):
    with pytest.raises(SceneError, match="####"):
        render_animation(renderer, parse_scene(ANIMATED), str(tmp_path / "one.png"), range(0, 3))
    assert frame_path("x_##.png", 7).name == "x_07.png"


def test_rss_stays_flat_over_a_thousand_animated_renders(renderer):
    """Every frame re-tessellates (the phase changes); buffers are recycled."""
    scene = parse_scene(ANIMATED)
    for frame in range(200):                   # warm up: fill the mesh cache and the spare pool
        renderer.render(scene_at(scene, frame))
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    for frame in range(200, 1200):
        renderer.render(scene_at(scene, frame))
    grown_kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before
    # Measured: 0 KiB growth after warm-up on lavapipe; 8 MiB leaves room for allocator noise.
    assert grown_kib < 8 * 1024, grown_kib
    assert len(renderer.mesh_cache.meshes) <= 64


def test_steady_frames_reuse_the_recorded_commands(renderer):
    a = scene_from_dict({"image": {"width": 48, "height": 48}, "object": [{"surface": "sphere", "tessellation": [12, 6]}]})
    b = scene_from_dict({"image": {"width": 48, "height": 48},
                         "object": [{"surface": "torus", "tessellation": [12, 6]}]})
    first = renderer.render(a)
    count = renderer.recordings
    assert np.array_equal(renderer.render(a), first)
    assert renderer.recordings == count                  # resubmitted as recorded
    other = renderer.render(b)
    assert renderer.recordings == count + 1 and not np.array_equal(other, first)
    assert np.array_equal(renderer.render(a), first)     # and back again


def test_animated_meshes_are_rewritten_in_place(renderer):
    """An animated object keeps one mesh, rewritten each frame, and every frame
    equals a render of that frame by a fresh renderer."""
    from vkpipe.renderer import Renderer

    scene = parse_scene(ANIMATED)

    def flag_meshes() -> int:
        return sum(1 for key in renderer.mesh_cache.meshes if key[0] == "flag" and key[2:] == (40, 10))

    renderer.render(scene_at(scene, 100))
    before = flag_meshes()
    warm = [renderer.render(scene_at(scene, frame)) for frame in range(6)]
    assert flag_meshes() == before          # six new surfaces, no new mesh
    with Renderer(validation=True) as fresh:
        for frame in (0, 3, 5):
            assert np.array_equal(fresh.render(scene_at(scene, frame)), warm[frame]), frame
    assert fresh.validation_messages == []


def test_a_failing_frame_write_stops_the_animation_with_its_error(renderer, tmp_path, monkeypatch):
    """PNGs are written on a second thread while the next frame renders; an error
    there still reaches the caller, and no frame after it is written."""
    import threading

    from vkpipe import animation

    real = animation.write_png
    writers = []

    def failing(path, pixels):
        writers.append(threading.current_thread())
        if path.name == "f_002.png":
            raise OSError("disk full")
        return real(path, pixels)

    monkeypatch.setattr(animation, "write_png", failing)
    with pytest.raises(OSError, match="disk full"):
        render_animation(renderer, parse_scene(ANIMATED), str(tmp_path / "f_###.png"), range(0, 6), progress=False)
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names[:2] == ["f_000.png", "f_001.png"] and "f_002.png" not in names
    assert len(names) <= 3          # at most the one frame already in hand when the error surfaced
    assert writers and all(thread is not threading.main_thread() for thread in writers)


# --------------------------------------------------------------------------
# scene_at re-evaluates the scene's bindings only

EVERY_KIND = """
[image]
width = 64
height = 48
background = ["0.5 + 0.5 * sin(t)", 0.2, 0.3]
memory_budget = 1000000

[animation]
frames = [0, 40]
fps = 10

[camera]
eye = ["4 * sin(t)", 0.5, "4 * cos(t)"]
near = "1 + 0.5 * frame"
far = 20

[material.pulse]
kd = ["0.5 + 0.5 * sin(t)", 0.3, 0.2]
shininess = "10 + frame"

[material.still]
kd = [0.1, 0.2, 0.3]

[[object]]
surface = "flag"
phase = "0.1 * frame"
tessellation = [40, 10]
rotate = { axis = [0.0, 1.0, 0.0], angle = "3 * frame" }
material = "pulse"

[[object]]
surface = "sphere"
radius = "2 - 0.1 * frame"
translate = [1, "frame", 0]
scale = ["1 + 0.01 * frame", 1, 1]
material = { kd = [0.2, "0.5 + 0.01 * frame", 0.1], opacity = "0.5" }

[[object]]
surface = "torus"
material = "still"

[[object]]
surface = "cone"
material = "pulse"
"""


def outcome(build):
    try:
        scene = build()
    except SceneError as error:
        return str(error)
    return scene.image, scene.camera, scene.lights, scene.objects, scene.materials


@pytest.mark.parametrize("text, frames", [
    (EVERY_KIND, range(0, 40)),                                        # near >= far from frame 38
    (EVERY_KIND.replace('near = "1 + 0.5 * frame"', "near = 1"), range(15, 25)),   # radius <= 0 at 20
    (EVERY_KIND + '[[light]]\nposition = ["frame", 5, 5]\nLe = [1, "0.5 + 0.01 * frame", 1]\n', range(0, 3)),
    (ANIMATED, range(0, 12)),
])
def test_scene_at_equals_validating_the_file_at_that_frame(text, frames):
    """Every value, and every error (message, key path, line), is what validating the
    whole file at that frame gives."""
    import tomllib

    scene = parse_scene(text, source="a.toml")
    data = tomllib.loads(text)
    for frame in frames:
        expected = outcome(lambda: scene_from_dict(data, source="a.toml", text=text, frame=frame))
        assert outcome(lambda: scene_at(scene, frame)) == expected, frame


def test_a_value_out_of_range_at_a_frame_is_one_line_with_its_key_and_line():
    scene = parse_scene(EVERY_KIND.replace('near = "1 + 0.5 * frame"', "near = 1"), source="a.toml")
    with pytest.raises(SceneError) as info:
        scene_at(scene, 27)
    assert info.value.key_path == "object[1].radius" and info.value.line == 33
    assert str(info.value) == 'a.toml:33: object[1].radius must be > 0, got "2 - 0.1 * frame" = -0.7'


def test_the_camera_checks_run_again_at_every_frame():
    scene = parse_scene(EVERY_KIND, source="a.toml")
    with pytest.raises(SceneError) as info:
        scene_at(scene, 38)
    assert info.value.key_path == "camera.near" and "must be < camera.far" in str(info.value)


def test_objects_without_expressions_stay_the_same_objects():
    scene = parse_scene(EVERY_KIND)
    frame = scene_at(scene, 3)
    assert frame.objects[2] is scene.objects[2]                      # torus: nothing animated
    assert frame.objects[0] is not scene.objects[0]
    assert frame.materials["still"] is scene.materials["still"]
    pulse = frame.materials["pulse"]
    assert pulse.shininess == 13.0 and pulse.kd[0] == pytest.approx(0.5 + 0.5 * math.sin(0.3))
    assert frame.objects[0].material is pulse and frame.objects[3].material is pulse   # the named material
    sphere = frame.objects[1]
    assert sphere.params == {"radius": pytest.approx(1.7)} and sphere.translate == (1.0, 3.0, 0.0)
    assert sphere.material.kd[1] == pytest.approx(0.53) and sphere.material.opacity == 0.5
    assert scene.objects[1].params == {"radius": 2.0}                # the first frame is untouched


def test_the_default_light_follows_an_animated_camera():
    scene = parse_scene(ANIMATED)
    assert scene_at(scene, 5).lights[0].position == scene_at(scene, 5).camera.eye != scene.lights[0].position


def test_scene_at_parses_no_toml_and_validates_no_table(monkeypatch):
    from vkpipe import scene, scene_tables, scene_text

    animated = parse_scene(EVERY_KIND)

    def refuse(*args, **kwargs):
        raise AssertionError("scene_at re-parsed the scene")
    for module, name in ((scene_text.tomllib, "loads"), (scene, "scene_from_dict"), (scene_tables, "_image"),
                         (scene_tables, "_camera"), (scene_tables, "_materials"), (scene_tables, "_light"),
                         (scene_tables, "_object")):
        monkeypatch.setattr(module, name, refuse)
    assert scene_at(animated, 4).objects[0].params["phase"] == pytest.approx(0.4)


def test_overrides_hold_at_every_frame_and_an_animated_background_animates():
    from vkpipe.scene import with_overrides

    scene = with_overrides(parse_scene(EVERY_KIND), width=100, samples=4)
    frame = scene_at(scene, 5)
    assert (frame.image.width, frame.image.height, frame.image.samples) == (100, 48, 4)
    assert frame.image.background[0] == pytest.approx(0.5 + 0.5 * math.sin(0.5))


def test_a_mesh_shared_at_one_frame_and_not_the_next_counts_twice():
    text = """
[image]
memory_budget = 1000000
[animation]
frames = [0, 3]
[[object]]
surface = "sphere"
tessellation = [100, 100]
[[object]]
surface = "sphere"
radius = "1 + 0.1 * frame"
tessellation = [100, 100]
"""
    scene = parse_scene(text, source="b.toml")     # frame 0: one mesh of 553 KiB, shared
    with pytest.raises(SceneError) as info:
        scene_at(scene, 1)
    assert info.value.key_path.endswith(".tessellation") and "over the 977 KiB" in str(info.value)


def test_an_animated_object_gets_the_shape_of_its_parameters_at_each_frame():
    scene = parse_scene(ANIMATED)
    for frame in (0, 4, 9):
        obj = scene_at(scene, frame).objects[0]
        assert obj.shape.params == obj.params and obj.shape.phase == pytest.approx(0.1 * frame)
    assert scene_at(scene, 3).objects[0].shape is not scene.objects[0].shape
