"""Tests for vkpipe.scene: defaults, resolution rules, and every user error."""
from __future__ import annotations

import dataclasses
import os

import pytest

from vkpipe.errors import SceneError
from vkpipe.scene import (
    CLOSED_SURFACES, MAX_VERTEX_BYTES, MIN_TESSELLATION, SURFACE_PARAMETERS, VERTEX_BYTES,
    Camera, ImageSettings, Light, Material, Rotation, Scene, SceneObject, load_scene,
    parse_scene, scene_from_dict, with_overrides,
)
from vkpipe.scene_text import _Locator
from vkpipe.shapes import SHAPES

SPHERE = '[[object]]\nsurface = "sphere"\n'


def parse(text: str, **kwargs) -> Scene:
    return parse_scene(text, source="scene.toml", **kwargs)


def error_of(text: str, **kwargs) -> SceneError:
    with pytest.raises(SceneError) as info:
        parse(text, **kwargs)
    return info.value


# --------------------------------------------------------------------------
# Defaults and resolution

def test_minimal_scene_gets_every_default():
    scene = parse(SPHERE)
    assert scene.image == ImageSettings()
    assert (scene.image.width, scene.image.height, scene.image.samples) == (640, 480, 1)
    assert scene.image.depth == "d32f" and scene.image.depth_mode == "standard"
    assert (scene.image.transparency, scene.image.peel_layers) == ("sorted", 8)
    assert scene.image.normal_transform == "inverse_transpose"
    assert scene.camera == Camera()
    assert scene.camera.eye == (0.0, 0.0, 5.0) and scene.camera.far == 20.0
    assert scene.materials == {}
    assert scene.source == "scene.toml"
    (obj,) = scene.objects
    assert obj.surface == "sphere"
    assert obj.params == {"radius": 1.0}
    assert obj.tessellation == "auto"
    assert obj.material == Material()
    assert obj.material.kd == (0.8, 0.3, 0.2) and obj.material.name == ""
    assert obj.cull == "back"
    assert obj.scale == (1.0, 1.0, 1.0)
    assert obj.rotate == Rotation(axis=(0.0, 1.0, 0.0), angle=0.0)
    assert obj.translate == (0.0, 0.0, 0.0)
    assert obj.index == 0


def test_empty_file_is_a_scene_with_no_objects():
    scene = parse("")
    assert scene.objects == ()
    assert len(scene.lights) == 1


def test_default_light_sits_at_the_camera_eye():
    scene = parse('[camera]\neye = [1, 2, 3]\n' + SPHERE)
    assert scene.lights == (Light(position=(1.0, 2.0, 3.0), direction=None,
                                  Le=(1.0, 1.0, 1.0), La=(0.1, 0.1, 0.1)),)


def test_explicit_lights_replace_the_default_and_directions_are_normalized():
    scene = parse('[[light]]\nposition = [5, 5, 5]\nLe = [2, 2, 2]\n'
                  '[[light]]\ndirection = [0, 3, 4]\nLa = [0, 0, 0]\n')
    point, sun = scene.lights
    assert point.position == (5.0, 5.0, 5.0) and point.direction is None
    assert point.Le == (2.0, 2.0, 2.0)   # radiance may exceed 1
    assert sun.position is None
    assert sun.direction == pytest.approx((0.0, 0.6, 0.8))
    assert sun.La == (0.0, 0.0, 0.0) and sun.Le == (1.0, 1.0, 1.0)


# The surfaces made from parameters alone: an object needs no more than its surface key
# (a formula and a mesh have their own tests: tests/test_formula_surface.py, the mesh tests).
PARAMETRIC = sorted(name for name in SURFACE_PARAMETERS if not SHAPES[name].object_keys)


@pytest.mark.parametrize("surface", PARAMETRIC)
def test_cull_defaults_to_back_only_for_closed_surfaces(surface):
    obj = parse(f'[[object]]\nsurface = "{surface}"\n').objects[0]
    assert obj.cull == ("back" if surface in {"sphere", "torus"} else "none")
    assert obj.params == SURFACE_PARAMETERS[surface]


def test_closed_surfaces_are_sphere_and_torus():
    assert CLOSED_SURFACES == {"sphere", "torus"}


def test_explicit_cull_wins():
    assert parse(SPHERE + 'cull = "none"\n').objects[0].cull == "none"
    assert parse('[[object]]\nsurface = "plane"\ncull = "front"\n').objects[0].cull == "front"


def test_surface_parameters_override_only_what_is_given():
    obj = parse('[[object]]\nsurface = "torus"\nR = 2\n').objects[0]
    assert obj.params == {"R": 2.0, "r": 0.3}
    assert isinstance(obj.params["R"], float)
    flag = parse('[[object]]\nsurface = "flag"\nD = -0.5\nK = 0\nphase = -3.1\n').objects[0]
    assert flag.params == {"W": 2.0, "H": 1.2, "D": -0.5, "K": 0.0, "phase": -3.1}


def test_scale_number_becomes_a_vector_and_vectors_stay():
    assert parse(SPHERE + "scale = 2\n").objects[0].scale == (2.0, 2.0, 2.0)
    assert parse(SPHERE + "scale = [1, -2, 3.5]\n").objects[0].scale == (1.0, -2.0, 3.5)


def test_transform_keys():
    obj = parse(SPHERE + "rotate = { axis = [1, 0, 0], angle = 90 }\n"
                         "translate = [1, 2, 3]\n").objects[0]
    assert obj.rotate == Rotation(axis=(1.0, 0.0, 0.0), angle=90.0)
    assert obj.translate == (1.0, 2.0, 3.0)


def test_rotation_axis_is_not_normalized_here():
    obj = parse(SPHERE + "rotate = { axis = [0, 0, 2] }\n").objects[0]
    assert obj.rotate == Rotation(axis=(0.0, 0.0, 2.0), angle=0.0)


def test_fixed_tessellation_becomes_a_tuple():
    obj = parse(SPHERE + "tessellation = [16, 8]\n").objects[0]
    assert obj.tessellation == (16, 8)
    assert parse('[[object]]\nsurface = "plane"\ntessellation = [1, 1]\n').objects[0] \
        .tessellation == (1, 1)


@pytest.mark.parametrize("surface", PARAMETRIC)
def test_smallest_tessellation_is_accepted(surface):
    m, n = MIN_TESSELLATION[surface]
    obj = parse(f'[[object]]\nsurface = "{surface}"\ntessellation = [{m}, {n}]\n').objects[0]
    assert obj.tessellation == (m, n)


def test_minimum_tessellation_matches_the_surfaces_module():
    import vkpipe.surfaces as surfaces
    assert {name: cls.min_grid for name, cls in surfaces.SURFACES.items()} == MIN_TESSELLATION
    assert {name: dict(p) for name, p in surfaces.SURFACE_PARAMS.items()} == SURFACE_PARAMETERS
    assert {name for name, cls in surfaces.SURFACES.items() if cls.closed} == CLOSED_SURFACES


def test_tessellation_exactly_at_the_memory_budget_is_allowed():
    # A [1, 1] plane: 4 vertices of 32 bytes and 2 triangles of three 4-byte indices, 152 bytes.
    plane = '[[object]]\nsurface = "plane"\ntessellation = [1, 1]\n'
    assert parse("[image]\nmemory_budget = 152\n" + plane).objects[0].tessellation == (1, 1)
    e = error_of("[image]\nmemory_budget = 151\n" + plane)
    assert e.key_path == "object[0].tessellation" and e.line == 5
    assert e.message.startswith("[1, 1] needs 152 bytes of vertex and index memory, over the 151 bytes")


def test_inline_material():
    obj = parse(SPHERE + 'material = { kd = [0, 1, 0], shading = "npr", opacity = 0.5 }\n') \
        .objects[0]
    assert obj.material == Material(kd=(0.0, 1.0, 0.0), shading="npr", opacity=0.5)
    assert obj.material.name == ""


def test_named_material_is_shared_and_carries_its_name():
    scene = parse('[material.red]\nkd = [1, 0, 0]\nshininess = 10\nshading = "gouraud"\n'
                  'checker = [2, 3]\ninterpolation = "affine"\ntexture = "checker"\n'
                  '[[object]]\nsurface = "sphere"\nmaterial = "red"\n'
                  '[[object]]\nsurface = "plane"\nmaterial = "red"\n')
    red = scene.materials["red"]
    assert red == Material(kd=(1.0, 0.0, 0.0), shininess=10.0, shading="gouraud",
                           checker=(2, 3), interpolation="affine", texture="checker",
                           name="red")
    assert scene.objects[0].material is red and scene.objects[1].material is red
    assert [o.index for o in scene.objects] == [0, 1]


def test_all_image_keys():
    image = parse('[image]\nwidth = 16384\nheight = 1\nbackground = [1, 0.5, 0]\nsamples = 4\n'
                  'tolerance = 0.25\ndepth = "d16"\ndepth_mode = "reversed"\nalpha = true\n'
                  'srgb = true\n').image
    assert image == ImageSettings(width=16384, height=1, background=(1.0, 0.5, 0.0), samples=4,
                                  tolerance=0.25, depth="d16", depth_mode="reversed",
                                  alpha=True, srgb=True)
    assert isinstance(image.tolerance, float)


def test_transparency_depth_and_normal_keys():
    image = parse('[image]\ntransparency = "peel"\npeel_layers = 3\ndepth_mode = "reversed_infinite"\n'
                  'normal_transform = "model"\n').image
    assert image == ImageSettings(transparency="peel", peel_layers=3, depth_mode="reversed_infinite",
                                  normal_transform="model")
    for mode in ("sorted", "unsorted", "oit", "peel"):
        assert parse(f'[image]\ntransparency = "{mode}"\n').image.transparency == mode
    # MSAA with the modes that composite in single-sample passes is refused, on the key that asks for them.
    assert parse('[image]\nsamples = 4\ntransparency = "unsorted"\n').image.samples == 4
    for mode in ("oit", "peel"):
        e = error_of(f'[image]\nsamples = 4\ntransparency = "{mode}"\n')
        assert (e.key_path, e.line) == ("image.transparency", 3)
        assert e.message == f'transparency = "{mode}" is not supported with samples = 4'
        assert "samples = 1" in e.hint


def test_all_camera_keys_and_ints_become_floats():
    camera = parse('[camera]\neye = [1, 1, 1]\nlookat = [0, 1, 0]\nvup = [0, 0, 1]\n'
                   'fov = 90\nnear = 0.1\nfar = 100\n').camera
    assert camera == Camera(eye=(1.0, 1.0, 1.0), lookat=(0.0, 1.0, 0.0), vup=(0.0, 0.0, 1.0),
                            fov=90.0, near=0.1, far=100.0)
    assert all(type(c) is float for c in camera.eye)
    assert type(camera.fov) is float


def test_dataclasses_are_frozen():
    scene = parse(SPHERE)
    with pytest.raises(dataclasses.FrozenInstanceError):
        scene.image.width = 10  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        scene.objects[0].surface = "torus"  # type: ignore[misc]


def test_scene_from_dict_accepts_tuples_built_in_code():
    scene = scene_from_dict({"camera": {"eye": (0, 0, 9)},
                             "object": [{"surface": "sphere", "tessellation": (12, 6),
                                         "scale": 0.5}]})
    assert scene.source is None
    assert scene.camera.eye == (0.0, 0.0, 9.0)
    assert scene.objects[0].tessellation == (12, 6)
    assert scene.objects[0].scale == (0.5, 0.5, 0.5)


def test_scene_from_dict_error_has_no_file_or_line():
    with pytest.raises(SceneError) as info:
        scene_from_dict({"object": [{"surface": "sphere", "radius": -1}]})
    assert str(info.value) == "object[0].radius must be > 0, got -1"
    assert info.value.line is None and info.value.file is None


def test_scene_from_dict_rejects_a_non_table():
    with pytest.raises(SceneError, match="must be a table"):
        scene_from_dict([1, 2])  # type: ignore[arg-type]


def test_a_scene_object_built_in_code():
    obj = SceneObject(surface="plane", params={"width": 1.0, "height": 1.0},
                      tessellation="auto", material=Material(), cull="none")
    assert obj.rotate == Rotation() and obj.index == 0


# --------------------------------------------------------------------------
# Error messages: the exact one-line format

def test_error_line_format_with_file_line_path_and_hint():
    e = error_of("[image]\nwidth = 320\n\n[camera]\nfov = 40\nfvo = 40\n")
    assert str(e) == "scene.toml:6: camera.fvo is not a known key (did you mean 'fov'?)"
    assert (e.file, e.line, e.key_path, e.hint) == ("scene.toml", 6, "camera.fvo",
                                                    "did you mean 'fov'?")


def test_near_far_message_quotes_values_as_written():
    e = error_of("[camera]\nnear = 20\nfar = 10\n")
    assert str(e) == "scene.toml:2: camera.near must be < camera.far, got near=20 far=10"


def test_spec_example_message():
    e = error_of(SPHERE * 3 + "radius = -1\n")
    assert str(e) == "scene.toml:7: object[2].radius must be > 0, got -1"


def test_tessellation_cap_message():
    # 100001² vertices of 32 bytes and 2·10¹⁰ triangles of 12 bytes: 5.6·10¹¹ bytes = 522 GiB.
    e = error_of(SPHERE + "tessellation = [100000, 100000]\n")
    assert e.key_path == "object[0].tessellation" and e.line == 3
    assert e.message == ("[100000, 100000] needs 522 GiB of vertex and index memory, over the 1 GiB "
                         "memory cap set by [image] memory_budget or VKPIPE_MEMORY_BUDGET")
    assert str(e).startswith("scene.toml:3: object[0].tessellation [100000, 100000] needs 522 GiB")


def test_the_largest_tessellation_of_one_gib_of_vertices_is_over_the_default_budget():
    # [8191, 4095]: 8192·4096 vertices of 32 bytes (1 GiB) and 768 MiB of indices.
    assert 8192 * 4096 * VERTEX_BYTES == MAX_VERTEX_BYTES
    e = error_of(SPHERE + "tessellation = [8191, 4095]\n")
    assert e.key_path == "object[0].tessellation"
    assert "needs 1.75 GiB of vertex and index memory, over the 1 GiB memory cap" in e.message


# (text, key path, line, substring of the message or hint)
BAD_SCENES = [
    # unknown keys, with hints
    ("[imgae]\nwidth = 3\n", "imgae", 1, "did you mean 'image'?"),
    ("objects = []\n", "objects", 1, "did you mean 'object'?"),
    ("[image]\nwidht = 3\n", "image.widht", 2, "did you mean 'width'?"),
    ("[camera]\nzzzzz = 1\n", "camera.zzzzz", 2, "known keys: eye, lookat, vup, fov, near, far"),
    ("[[light]]\nposition = [1, 1, 1]\nLE = [1, 1, 1]\n", "light[0].LE", 3, "did you mean 'Le'?"),
    ("[material.red]\nkdd = [1, 0, 0]\n", "material.red.kdd", 2, "did you mean 'kd'?"),
    (SPHERE + "radus = 1\n", "object[0].radus", 3, "did you mean 'radius'?"),
    ('[[object]]\nsurface = "torus"\nradius = 1\n', "object[0].radius", 3, "torus takes R, r"),
    ('[[object]]\nsurface = "plane"\nR = 1\n', "object[0].R", 3, "plane takes width, height"),
    (SPHERE + "rotate = { axis = [0, 1, 0], angel = 3 }\n", "object[0].rotate.angel", 3,
     "did you mean 'angle'?"),
    (SPHERE + "material = { kdd = [0, 1, 0] }\n", "object[0].material.kdd", 3,
     "did you mean 'kd'?"),
    # wrong types and NaN / inf
    ("[image]\nwidth = 640.5\n", "image.width", 2, "must be an integer, got 640.5"),
    ("[image]\nwidth = 640.0\n", "image.width", 2, "must be an integer, got 640.0"),
    ("[image]\nwidth = true\n", "image.width", 2, "must be an integer, got true"),
    ('[image]\nwidth = "640"\n', "image.width", 2, 'must be an integer, got "640"'),
    ("[image]\nsamples = 4.0\n", "image.samples", 2, "must be an integer"),
    ("[image]\nalpha = 1\n", "image.alpha", 2, "must be true or false, got 1"),
    ("[image]\ntolerance = nan\n", "image.tolerance", 2, "must be a finite number, got nan"),
    ('[camera]\nfov = "wide"\n', "camera.fov", 2, 'must be a number or an expression of frame and t, got "wide"'),
    ("[camera]\nfov = true\n", "camera.fov", 2, "must be a number, got true"),
    ("[camera]\nfov = inf\n", "camera.fov", 2, "must be a finite number, got inf"),
    ("[camera]\neye = [0, 0]\n", "camera.eye", 2, "must be a 3-vector"),
    ("[camera]\neye = [0, 0, 1, 1]\n", "camera.eye", 2, "got [0, 0, 1, 1]"),
    ('[camera]\neye = [0, "a", 1]\n', "camera.eye", 2, "unknown name 'a'"),
    ("[camera]\neye = [0, 0, nan]\n", "camera.eye", 2, "must be finite"),
    ("[camera]\nlookat = [0, -inf, 0]\n", "camera.lookat", 2, "must be finite"),
    ("[camera]\neye = 5\n", "camera.eye", 2, "got 5"),
    ("image = 5\n", "image", 1, "must be a table, got 5"),
    # image ranges and names
    ("[image]\nwidth = 0\n", "image.width", 2, "must be in [1, 16384], got 0"),
    ("[image]\nheight = 16385\n", "image.height", 2, "must be in [1, 16384], got 16385"),
    ("[image]\nheight = -3\n", "image.height", 2, "got -3"),
    ("[image]\nsamples = 2\n", "image.samples", 2, "must be 1 or 4, got 2"),
    ("[image]\ntolerance = 0\n", "image.tolerance", 2, "must be > 0, got 0"),
    ("[image]\ntolerance = -0.5\n", "image.tolerance", 2, "must be > 0, got -0.5"),
    ("[image]\nbackground = [1.5, 0, 0]\n", "image.background", 2, "must be in [0, 1]"),
    ("[image]\nbackground = [0, -0.1, 0]\n", "image.background", 2, "must be in [0, 1]"),
    ('[image]\ndepth = "d32"\n', "image.depth", 2, "did you mean 'd32f'?"),
    ('[image]\ndepth = "d32"\n', "image.depth", 2, 'must be one of "d16", "d24", "d32f"'),
    ('[image]\ndepth_mode = "reverse"\n', "image.depth_mode", 2, "did you mean 'reversed'?"),
    ('[image]\ndepth_mode = "reversed_infinte"\n', "image.depth_mode", 2,
     "did you mean 'reversed_infinite'?"),
    ('[image]\ndepth_mode = "infinite"\n', "image.depth_mode", 2,
     'must be one of "standard", "reversed", "reversed_infinite"'),
    ('[image]\ntransparency = "oti"\n', "image.transparency", 2, "did you mean 'oit'?"),
    ('[image]\ntransparency = "sort"\n', "image.transparency", 2, "did you mean 'sorted'?"),
    ('[image]\ntransparency = "peeling"\n', "image.transparency", 2, "did you mean 'peel'?"),
    ('[image]\ntransparency = 1\n', "image.transparency", 2,
     'must be one of "sorted", "unsorted", "oit", "peel", got 1'),
    ("[image]\npeel_layers = 0\n", "image.peel_layers", 2, "must be in [1, 64], got 0"),
    ("[image]\npeel_layers = 65\n", "image.peel_layers", 2, "must be in [1, 64], got 65"),
    ("[image]\npeel_layers = 4.0\n", "image.peel_layers", 2, "must be an integer, got 4.0"),
    ('[image]\nnormal_transform = "inverse_transposed"\n', "image.normal_transform", 2,
     "did you mean 'inverse_transpose'?"),
    ('[image]\nnormal_transform = "modle"\n', "image.normal_transform", 2, "did you mean 'model'?"),
    ('[image]\nnormal_transform = "M"\n', "image.normal_transform", 2,
     'must be one of "inverse_transpose", "model", got "M"'),
    ('[image]\nnormals = "model"\n', "image.normals", 2, "did you mean 'normal_transform'?"),
    ('[image]\ntransparancy = "oit"\n', "image.transparancy", 2, "did you mean 'transparency'?"),
    ('[[object]]\nsurface = "cone"\nR = 1\n', "object[0].R", 3, "cone takes radius, height"),
    ('[[object]]\nsurface = "cone"\ntessellation = [2, 1]\n', "object[0].tessellation", 3,
     "must be at least [3, 1] for a cone"),
    ('[[object]]\nsurface = "cone"\nheight = 0\n', "object[0].height", 3, "must be > 0, got 0"),
    ('[[object]]\nsurface = "cones"\n', "object[0].surface", 2, "did you mean 'cone'?"),
    # camera
    ("[camera]\nnear = 0\n", "camera.near", 2, "must be > 0, got 0"),
    ("[camera]\nnear = -1\n", "camera.near", 2, "must be > 0, got -1"),
    ("[camera]\nfar = 0\n", "camera.far", 2, "must be > 0"),
    ("[camera]\nnear = 5\nfar = 5\n", "camera.near", 2, "must be < camera.far, got near=5 far=5"),
    ("[camera]\nnear = 30.5\n", "camera.near", 2, "got near=30.5 far=20.0"),
    ("[camera]\nfov = 0\n", "camera.fov", 2, "must be in (0, 180) degrees, got 0"),
    ("[camera]\nfov = 180\n", "camera.fov", 2, "must be in (0, 180) degrees, got 180"),
    ("[camera]\nfov = -10\n", "camera.fov", 2, "got -10"),
    ("[camera]\nvup = [0, 0, 0]\n", "camera.vup", 2, "must be non-zero"),
    ("[camera]\nvup = [0, 0, 2]\n", "camera.vup", 2, "must not be parallel to the view direction"),
    ("[camera]\nvup = [0, 0, -1]\n", "camera.vup", 2, "parallel"),
    ("[camera]\neye = [0, 5, 0]\n", "camera.vup", 1, "try vup = [0, 0, 1]"),   # default vup
    ("[camera]\nvup = [0, 0, 1]\n", "camera.vup", 2, "try vup = [0, 1, 0]"),
    ("[camera]\neye = [1, 1, 1]\nlookat = [1, 1, 1]\n", "camera.lookat", 3,
     "must differ from camera.eye"),
    # lights
    ("[[light]]\nposition = [1, 1, 1]\ndirection = [0, 1, 0]\n", "light[0]", 1,
     "has both position and direction"),
    ("[[light]]\nposition = [1, 1, 1]\n\n[[light]]\nLe = [1, 1, 1]\n", "light[1]", 4,
     "needs a position"),
    ("[[light]]\ndirection = [0, 0, 0]\n", "light[0].direction", 2, "must be non-zero"),
    ("[[light]]\nposition = [1, 1, 1]\nLe = [-1, 1, 1]\n", "light[0].Le", 3, "must be >= 0"),
    ("[[light]]\nposition = [1, 1, 1]\nLa = [nan, 0, 0]\n", "light[0].La", 3, "finite"),
    ("[light]\nposition = [1, 1, 1]\n", "light", 1, "write [[light]], not [light]"),
    ("light = [5]\n", "light[0]", 1, "must be a table, got 5"),
    # materials
    ("[material.red]\nkd = [-0.1, 0, 0]\n", "material.red.kd", 2, "must be >= 0"),
    ("[material.red]\nks = [1, 1]\n", "material.red.ks", 2, "must be a 3-vector"),
    ("[material.red]\nka = [0, inf, 0]\n", "material.red.ka", 2, "finite"),
    ("[material.red]\nshininess = -1\n", "material.red.shininess", 2, "must be >= 0, got -1"),
    ('[material.red]\nshading = "phogn"\n', "material.red.shading", 2, "did you mean 'phong'?"),
    ('[material.red]\nshading = "toon"\n', "material.red.shading", 2,
     'must be one of "phong", "gouraud", "npr", "flat", got "toon"'),
    ('[material.red]\ninterpolation = "afine"\n', "material.red.interpolation", 2,
     "did you mean 'affine'?"),
    ("[material.red]\nopacity = 1.5\n", "material.red.opacity", 2, "must be in [0, 1], got 1.5"),
    ("[material.red]\nopacity = -0.1\n", "material.red.opacity", 2, "must be in [0, 1]"),
    ("[material.red]\nchecker = [0, 4]\n", "material.red.checker", 2, "must be >= 1"),
    ("[material.red]\nchecker = [8.0, 4]\n", "material.red.checker", 2, "must be an integer"),
    ("[material.red]\nchecker = [8]\n", "material.red.checker", 2, "two integers"),
    ("[material.red]\ntexture = 5\n", "material.red.texture", 2, 'must be "checker" or an image'),
    ('[material.red]\ntexture = ""\n', "material.red.texture", 2, 'must be "checker" or an image'),
    ("[material]\nred = 5\n", "material.red", 2, "define named materials as [material.NAME]"),
    ("material = 5\n", "material", 1, "must be a table"),
    # objects
    (SPHERE + "[[object]]\nradius = 2\n", "object[1].surface", 3, "is required"),
    ('[[object]]\nsurface = "sphre"\n', "object[0].surface", 2, "did you mean 'sphere'?"),
    ('[[object]]\nsurface = "cube"\n', "object[0].surface", 2,
     'must be one of "sphere", "torus", "flag", "plane", "cylinder", "mobius"'),
    ("[[object]]\nsurface = 3\n", "object[0].surface", 2, "got 3"),
    ("[object]\nsurface = 'sphere'\n", "object", 1, "write [[object]], not [object]"),
    (SPHERE + 'cull = "backk"\n', "object[0].cull", 3, "did you mean 'back'?"),
    (SPHERE + 'cull = true\n', "object[0].cull", 3, "got true"),
    ('[material.blue]\n[[object]]\nsurface = "sphere"\nmaterial = "blu"\n', "object[0].material",
     4, "did you mean 'blue'?"),
    ('[material.blue]\n[[object]]\nsurface = "sphere"\nmaterial = "zzz"\n',
     "object[0].material", 4, "defined: blue"),
    (SPHERE + 'material = "red"\n', "object[0].material", 3, "define it with [material.red]"),
    (SPHERE + 'material = "red"\n', "object[0].material", 3, 'unknown material "red"'),
    (SPHERE + "material = 5\n", "object[0].material", 3, "must be a material name or"),
    (SPHERE + "material = { kd = [2, -1, 0] }\n", "object[0].material.kd", 3, "must be >= 0"),
    (SPHERE + "scale = 0\n", "object[0].scale", 3, "must be non-zero, got 0"),
    (SPHERE + "scale = [1, 0, 1]\n", "object[0].scale", 3, "must be non-zero, got [1, 0, 1]"),
    (SPHERE + 'scale = "big"\n', "object[0].scale", 3, "must be a number or a 3-vector"),
    (SPHERE + "scale = true\n", "object[0].scale", 3, "must be a number or a 3-vector"),
    (SPHERE + "scale = nan\n", "object[0].scale", 3, "finite"),
    (SPHERE + "rotate = { axis = [0, 0, 0], angle = 30 }\n", "object[0].rotate.axis", 3,
     "must be non-zero"),
    (SPHERE + "rotate = 30\n", "object[0].rotate", 3, "rotate = { axis = [0, 1, 0], angle = 30 }"),
    (SPHERE + 'rotate = { angle = "x" }\n', "object[0].rotate.angle", 3, "must be a number"),
    (SPHERE + "translate = [0, 0]\n", "object[0].translate", 3, "must be a 3-vector"),
    (SPHERE + 'tessellation = "fine"\n', "object[0].tessellation", 3,
     'must be "auto" or two integers [M, N], got "fine"'),
    (SPHERE + 'tessellation = "Auto"\n', "object[0].tessellation", 3, "did you mean 'auto'?"),
    (SPHERE + "tessellation = [2, 2]\n", "object[0].tessellation", 3,
     "must be at least [3, 2] for a sphere, got [2, 2]"),
    ('[[object]]\nsurface = "torus"\ntessellation = [3, 2]\n', "object[0].tessellation", 3,
     "must be at least [3, 3] for a torus"),
    ('[[object]]\nsurface = "cylinder"\ntessellation = [2, 1]\n', "object[0].tessellation", 3,
     "must be at least [3, 1] for a cylinder"),
    ('[[object]]\nsurface = "mobius"\ntessellation = [2, 5]\n', "object[0].tessellation", 3,
     "must be at least [3, 1] for a mobius"),
    ('[[object]]\nsurface = "flag"\ntessellation = [1, 0]\n', "object[0].tessellation", 3,
     "must be at least [1, 1] for a flag"),
    ('[[object]]\nsurface = "plane"\ntessellation = [0, 1]\n', "object[0].tessellation", 3,
     "must be at least [1, 1] for a plane"),
    (SPHERE + "tessellation = [8.0, 8]\n", "object[0].tessellation", 3, "two integers"),
    (SPHERE + "tessellation = [8]\n", "object[0].tessellation", 3, "two integers"),
    (SPHERE + "tessellation = [true, 8]\n", "object[0].tessellation", 3, "two integers"),
    (SPHERE + "tessellation = 8\n", "object[0].tessellation", 3, "got 8"),
    ('[[object]]\nsurface = "torus"\nr = 0\n', "object[0].r", 3, "must be > 0, got 0"),
    ('[[object]]\nsurface = "torus"\nR = -1.5\n', "object[0].R", 3, "must be > 0, got -1.5"),
    ('[[object]]\nsurface = "flag"\nD = nan\n', "object[0].D", 3, "finite"),
    ('[[object]]\nsurface = "flag"\nK = "x"\n', "object[0].K", 3, "must be a number"),
    ('[[object]]\nsurface = "flag"\nW = 0\n', "object[0].W", 3, "must be > 0"),
    ('[[object]]\nsurface = "cylinder"\nheight = -2\n', "object[0].height", 3, "must be > 0"),
    ('[[object]]\nsurface = "mobius"\nwidth = 0\n', "object[0].width", 3, "must be > 0"),
    (SPHERE + "\n" + SPHERE + 'surface2 = 1\n', "object[1].surface2", 6, "did you mean 'surface'?"),
    # line numbers for unusual layouts
    ("camera.fov = 200\n", "camera.fov", 1, "must be in (0, 180)"),
    (SPHERE + "rotate.axis = [0, 0, 0]\n", "object[0].rotate.axis", 3, "must be non-zero"),
    (SPHERE + "[object.rotate]\nangle = 5\naxis = [0, 0, 0]\n", "object[0].rotate.axis", 5,
     "must be non-zero"),
    ("[camera]\neye = [\n  0,\n  0,\n  5,\n]\n[image]\n[[object]]\nsurface = 'sphere'\n"
     "radius = 0\n", "object[0].radius", 10, "must be > 0"),
    ("# a comment\n\n  [ camera ]  # trailing\n  fov=0\n", "camera.fov", 4, "got 0"),
    ('[material."my red"]\nkd = [2, -1, 0]\n', "material.my red.kd", 2, "must be >= 0"),
    ('[[object]]\nsurface = """sphere"""\nradius = -1\n', "object[0].radius", 3, "> 0"),
]


@pytest.mark.parametrize("text, key_path, line, needle", BAD_SCENES,
                         ids=[f"{i}-{case[1]}" for i, case in enumerate(BAD_SCENES)])
def test_bad_scene_is_a_scene_error(text, key_path, line, needle):
    e = error_of(text)
    assert e.key_path == key_path
    assert e.line == line
    assert needle in str(e)
    assert e.file == "scene.toml"
    assert "\n" not in str(e)   # the CLI prints exactly one line
    assert str(e).startswith(f"scene.toml:{line}: {key_path} ")


def test_unknown_key_on_an_object_uses_that_surfaces_parameters():
    # 'radius' is fine on a sphere ...
    assert parse(SPHERE + "radius = 2\n").objects[0].params == {"radius": 2.0}
    # ... but the same key on a torus is unknown.
    e = error_of('[[object]]\nsurface = "torus"\nradius = 2\n')
    assert e.message == "is not a known key"


def test_errors_follow_file_order_within_a_table():
    e = error_of("[camera]\nfov = -1\nnear = -1\n")
    assert e.key_path == "camera.near"   # near fails its own check before fov's range check
    e = error_of("[image]\nheight = 0\nwidth = 0\n")
    assert e.key_path == "image.height"


# --------------------------------------------------------------------------
# Malformed TOML

@pytest.mark.parametrize("text, line", [
    ("[image]\nwidth = = 3\n", 2),
    ("[image\nwidth = 3\n", 1),
    ("[camera]\nfov = 40\n\nnear = 1 2\n", 4),
    ("[image]\nwidth = 1\nwidth = 2\n", 3),
    ("a = ", 1),
])
def test_malformed_toml_reports_the_line(text, line):
    e = error_of(text)
    assert e.line == line
    assert e.key_path is None
    assert str(e).startswith(f"scene.toml:{line}: invalid TOML: ")
    assert "(at line" not in str(e)   # the position is moved into file:line


def test_bom_is_tolerated():
    assert parse("\ufeff" + SPHERE).objects[0].surface == "sphere"


# --------------------------------------------------------------------------
# Files: the scene file and texture paths

def test_load_scene_reads_a_file_and_records_its_path(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(SPHERE + "radius = 3\n")
    scene = load_scene(path)
    assert scene.source == str(path)
    assert scene.objects[0].params["radius"] == 3.0


def test_load_scene_error_names_the_file(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text("[camera]\nfvo = 1\n")
    with pytest.raises(SceneError) as info:
        load_scene(path)
    assert str(info.value).startswith(f"{path}:2: camera.fvo is not a known key")


def test_load_scene_missing_file(tmp_path):
    with pytest.raises(SceneError) as info:
        load_scene(tmp_path / "nope.toml")
    assert info.value.file == str(tmp_path / "nope.toml")
    assert "not found" in str(info.value)


def test_load_scene_directory_and_binary(tmp_path):
    with pytest.raises(SceneError, match="is a directory"):
        load_scene(tmp_path)
    binary = tmp_path / "b.toml"
    binary.write_bytes(b"\xff\xfe\x00junk")
    with pytest.raises(SceneError, match="not UTF-8"):
        load_scene(binary)


def test_texture_path_is_resolved_relative_to_the_scene_file(tmp_path, monkeypatch):
    scenes = tmp_path / "scenes"
    (scenes / "tex").mkdir(parents=True)
    (scenes / "tex" / "wood.png").write_bytes(b"not really a png")
    path = scenes / "s.toml"
    path.write_text('[material.wood]\ntexture = "tex/wood.png"\n')
    monkeypatch.chdir(tmp_path)   # the cwd must not matter
    texture = load_scene(path).materials["wood"].texture
    assert texture == str(scenes / "tex" / "wood.png")
    assert os.path.isabs(texture)


def test_texture_path_with_base_dir_and_absolute_path(tmp_path):
    (tmp_path / "t.png").write_bytes(b"x")
    scene = parse(SPHERE + 'material = { texture = "t.png" }\n', base_dir=str(tmp_path))
    assert scene.objects[0].material.texture == str(tmp_path / "t.png")
    absolute = str(tmp_path / "t.png")
    scene = parse(f"[material.m]\ntexture = '{absolute}'\n", base_dir="/somewhere/else")
    assert scene.materials["m"].texture == absolute


def test_missing_texture_names_the_resolved_path(tmp_path):
    e = error_of('[material.wood]\nshininess = 1\ntexture = "tex/wood.png"\n',
                 base_dir=str(tmp_path))
    assert e.key_path == "material.wood.texture" and e.line == 3
    assert f"file not found: {tmp_path / 'tex' / 'wood.png'}" in str(e)
    assert "relative to" in str(e) or "resolved from" in str(e)


def test_texture_that_is_a_directory(tmp_path):
    (tmp_path / "dir.png").mkdir()
    e = error_of(SPHERE + 'material = { texture = "dir.png" }\n', base_dir=str(tmp_path))
    assert e.key_path == "object[0].material.texture" and e.line == 3
    assert "is a directory" in str(e)


def test_unreadable_texture_even_as_root(tmp_path, monkeypatch):
    import vkpipe.scene_values as scene_values
    (tmp_path / "locked.png").write_bytes(b"x")

    def deny(path, *args, **kwargs):
        raise PermissionError(13, "Permission denied", path)
    monkeypatch.setattr(scene_values, "open", deny, raising=False)
    e = error_of("[material.m]\ntexture = 'locked.png'\n", base_dir=str(tmp_path))
    assert e.key_path == "material.m.texture" and e.line == 2
    assert f"cannot be read: {tmp_path / 'locked.png'} (Permission denied)" in str(e)


# --------------------------------------------------------------------------
# Command-line overrides

def test_overrides_replace_only_what_is_given():
    scene = parse("[image]\nwidth = 100\nheight = 50\nsamples = 4\n" + SPHERE)
    changed = with_overrides(scene, width=320)
    assert (changed.image.width, changed.image.height, changed.image.samples) == (320, 50, 4)
    assert scene.image.width == 100   # the original is untouched
    assert changed.objects == scene.objects
    both = with_overrides(scene, height=10, samples=1)
    assert (both.image.width, both.image.height, both.image.samples) == (100, 10, 1)
    assert with_overrides(scene) == scene


@pytest.mark.parametrize("kwargs, key_path, needle", [
    ({"width": 0}, "--width", "must be in [1, 16384], got 0"),
    ({"width": 16385}, "--width", "must be in [1, 16384]"),
    ({"height": -1}, "--height", "got -1"),
    ({"height": 2.5}, "--height", "must be an integer"),
    ({"width": True}, "--width", "must be an integer"),
    ({"samples": 2}, "--samples", "must be 1 or 4, got 2"),
    ({"samples": "4"}, "--samples", "must be an integer"),
])
def test_bad_overrides(kwargs, key_path, needle):
    with pytest.raises(SceneError) as info:
        with_overrides(parse(SPHERE), **kwargs)
    assert info.value.key_path == key_path
    assert needle in str(info.value)


@pytest.mark.parametrize("mode", ["oit", "peel"])
def test_msaa_override_is_refused_for_single_sample_transparency(mode):
    scene = parse(f'[image]\ntransparency = "{mode}"\n' + SPHERE)
    with pytest.raises(SceneError) as info:
        with_overrides(scene, samples=4)
    assert info.value.key_path == "--samples"
    assert f'transparency = "{mode}" is not supported with samples = 4' in str(info.value)
    assert with_overrides(scene, samples=1).image.samples == 1
    assert with_overrides(parse(SPHERE), samples=4).image.samples == 4


TWO_OBJECTS = ('[material.shared]\nkd = [0.5, 0.5, 0.5]\n'
               '[[object]]\nsurface = "sphere"\ntessellation = [8, 4]\nmaterial = "shared"\n'
               '[[object]]\nsurface = "torus"\nmaterial = "shared"\n'
               '[[object]]\nsurface = "plane"\nmaterial = { shading = "npr" }\n')


def test_overrides_of_image_shading_and_tessellation_are_applied():
    scene = parse("[image]\nsamples = 4\n" + TWO_OBJECTS)
    changed = with_overrides(scene, samples=1, tolerance=0.5, alpha=True, transparency="oit",
                             shading="flat", tessellation=(16, 8))
    image = changed.image
    assert (image.samples, image.tolerance, image.alpha, image.transparency) == (1, 0.5, True, "oit")
    assert [o.material.shading for o in changed.objects] == ["flat"] * 3
    assert [o.tessellation for o in changed.objects] == [(16, 8)] * 3
    assert changed.objects[0].material is changed.objects[1].material        # still one shared material
    assert changed.materials["shared"] is changed.objects[0].material
    assert changed.objects[0].material.kd == (0.5, 0.5, 0.5)
    assert all(new.shape is old.shape for new, old in zip(changed.objects, scene.objects))
    # The original is untouched.
    assert (scene.image.samples, scene.objects[0].tessellation, scene.objects[2].material.shading) == (4, (8, 4), "npr")
    # One per object: None keeps that object's; an unchanged object is the scene's own.
    mixed = with_overrides(scene, tessellation=[None, [6, 3], "auto"], shading="phong")
    assert [o.tessellation for o in mixed.objects] == [(8, 4), (6, 3), "auto"]
    assert mixed.objects[0] is scene.objects[0] and mixed.objects[2].material.shading == "phong"
    assert with_overrides(scene, tessellation="auto").objects[0].tessellation == "auto"
    assert with_overrides(scene, tolerance=2).image.tolerance == 2.0


def test_shading_and_tessellation_overrides_hold_at_every_frame():
    from vkpipe.scene import scene_at

    scene = parse('[animation]\nframes = [0, 4]\n[material.m]\nkd = ["0.1 * frame", 0.5, 0.5]\n'
                  '[[object]]\nsurface = "sphere"\nmaterial = "m"\n'
                  '[[object]]\nsurface = "torus"\nmaterial = { ks = ["0.1 * frame", 0, 0] }\n')
    later = scene_at(with_overrides(scene, shading="flat", tessellation=(8, 8)), 3)
    assert [o.material.shading for o in later.objects] == ["flat", "flat"]
    assert [o.tessellation for o in later.objects] == [(8, 8), (8, 8)]
    assert later.objects[0].material.kd[0] == pytest.approx(0.3)
    assert later.objects[1].material.ks[0] == pytest.approx(0.3)


def _override_error(scene: Scene, **kwargs) -> SceneError:
    with pytest.raises(SceneError) as info:
        with_overrides(scene, **kwargs)
    return info.value


@pytest.mark.parametrize("kwargs, key_path, needle, loader_text", [
    ({"tolerance": 0}, "image.tolerance", "must be > 0, got 0", "[image]\ntolerance = 0\n"),
    ({"tolerance": True}, "image.tolerance", "must be a number", "[image]\ntolerance = true\n"),
    ({"alpha": 1}, "image.alpha", "must be true or false, got 1", "[image]\nalpha = 1\n"),
    ({"transparency": "sortd"}, "image.transparency", 'must be one of "sorted"',
     '[image]\ntransparency = "sortd"\n'),
    ({"transparency": "oit"}, "image.transparency", 'transparency = "oit" is not supported with samples = 4',
     '[image]\nsamples = 4\ntransparency = "oit"\n'),
    ({"shading": "phongg"}, "object[0].material.shading", 'must be one of "phong"',
     '[[object]]\nsurface = "sphere"\nmaterial = { shading = "phongg" }\n'),
    ({"tessellation": (2, 1)}, "object[0].tessellation", "must be at least [3, 2] for a sphere",
     '[[object]]\nsurface = "sphere"\ntessellation = [2, 1]\n'),
    ({"tessellation": "fine"}, "object[0].tessellation", 'must be "auto" or two integers [M, N]',
     '[[object]]\nsurface = "sphere"\ntessellation = "fine"\n'),
    ({"tessellation": (8, 4.0)}, "object[0].tessellation", 'must be "auto" or two integers [M, N]',
     '[[object]]\nsurface = "sphere"\ntessellation = [8, 4.0]\n'),
    ({"tessellation": (100000, 100000)}, "object[0].tessellation", "of vertex and index memory, over the",
     '[[object]]\nsurface = "sphere"\ntessellation = [100000, 100000]\n'),
])
def test_bad_overrides_are_the_loaders_errors(kwargs, key_path, needle, loader_text):
    scene = parse("[image]\nsamples = 4\n" + TWO_OBJECTS)
    error = _override_error(scene, **kwargs)
    assert error.key_path == key_path and needle in str(error)
    assert (error.file, error.line) == (None, None)                 # no file: one line, no location
    loaded = error_of(loader_text)
    assert (loaded.key_path, loaded.message, loaded.hint) == (error.key_path, error.message, error.hint)


def test_tessellation_overrides_keep_to_the_scene_memory_budget():
    text = '[image]\nmemory_budget = "1MiB"\n[[object]]\nsurface = "sphere"\n[[object]]\nsurface = "torus"\n'
    scene = parse(text)
    assert with_overrides(scene, tessellation=[(100, 100), None]).objects[0].tessellation == (100, 100)
    error = _override_error(scene, tessellation=(100, 100))        # each fits, the two do not
    loaded = error_of(text.replace('"torus"\n', '"torus"\ntessellation = [100, 100]\n')
                      .replace('"sphere"\n', '"sphere"\ntessellation = [100, 100]\n'))
    assert "the fixed tessellations of the scene need" in error.message
    assert (loaded.key_path, loaded.message, loaded.hint) == (error.key_path, error.message, error.hint)
    count = _override_error(scene, tessellation=[(8, 4)])
    assert count.key_path == "tessellation" and "must give one tessellation per object (2), got 1" in str(count)


def test_accuracy_variant_refuses_an_out_of_range_tessellation():
    from vkpipe.tools.accuracy_sweep import variant

    scene = parse(TWO_OBJECTS)
    assert [o.tessellation for o in variant(scene, tessellation=(2, 1)).objects] == [(3, 2), (3, 3), (2, 1)]
    for grid, needle in (((100000, 100000), "of vertex and index memory"),
                         ("fine", 'must be "auto" or two integers'),
                         ([(8, 4)], "one tessellation per object")):
        with pytest.raises(SceneError, match=needle):
            variant(scene, tessellation=grid)
    with pytest.raises(SceneError, match="must be one of"):
        variant(scene, shading="glossy")


# --------------------------------------------------------------------------
# The line locator on its own

def test_locator_skips_multiline_strings_and_arrays():
    text = ('[material.a]\n'
            'texture = """\n'
            '[camera]\n'
            'fov = 1\n'
            '"""\n'
            'kd = [\n'
            '  [1],\n'
            ']\n'
            'ks = [1, 1, 1]\n'
            '[[object]]\n'
            '[[object]]\n'
            'radius = 1\n')
    locator = _Locator(text)
    assert locator.line("camera.fov") is None
    assert locator.line("material.a.kd") == 6
    assert locator.line("material.a.ks") == 9
    assert locator.line("object[1].radius") == 12
    assert locator.line("object[1].scale") == 11   # falls back to the table header
    assert locator.line("object[0].radius") == 10
    assert locator.line("nothing.here") is None


# --------------------------------------------------------------------------
# Objects hold shape instances; the loader reads the shape and shading registries

def test_each_object_holds_an_instance_of_its_shape():
    from vkpipe.shapes import SHAPES

    scene = parse('[[object]]\nsurface = "torus"\nR = 2\n[[object]]\nsurface = "flag"\nphase = 0.5\n')
    torus, flag = scene.objects
    assert type(torus.shape) is SHAPES["torus"] and torus.shape.params == torus.params == {"R": 2.0, "r": 0.3}
    assert type(flag.shape) is SHAPES["flag"] and flag.shape.phase == 0.5
    assert torus.shape is torus.shape                        # made once
    moved = dataclasses.replace(torus, params={"R": 3.0, "r": 0.3})
    assert moved.shape.R == 3.0 and torus.shape.R == 2.0


def test_an_object_built_in_code_gets_its_shape_on_first_use():
    obj = SceneObject(surface="plane", params={"width": 3.0}, tessellation="auto", material=Material(), cull="none")
    assert obj.shape.params == {"width": 3.0, "height": 2.0}
    bad = SceneObject(surface="plane", params={"width": -1.0}, tessellation="auto", material=Material(), cull="none")
    with pytest.raises(SceneError, match="must be > 0"):
        bad.shape


@pytest.fixture
def blob():
    """A throw-away shape, registered for one test: an open sphere with its own schema."""
    from vkpipe import shapes
    from vkpipe.shapes import SHAPES, Parameter

    cls = type("Blob", (SHAPES["sphere"],), {
        "name": "blob", "closed": False, "min_grid": (5, 4),
        "parameters": {"size": Parameter(1.5, positive=True), "wobble": Parameter(0.0, magnitude=5.0)}})
    shapes.register(cls)
    try:
        yield cls
    finally:
        shapes.unregister("blob")


def test_a_registered_shape_loads_with_its_schema(blob):
    obj = parse('[[object]]\nsurface = "blob"\nwobble = -2\n').objects[0]
    assert obj.params == {"size": 1.5, "wobble": -2.0} and type(obj.shape) is blob
    assert obj.cull == "none"                                # not closed
    assert SURFACE_PARAMETERS["blob"] == {"size": 1.5, "wobble": 0.0} and MIN_TESSELLATION["blob"] == (5, 4)
    assert "blob" not in CLOSED_SURFACES
    assert "must be > 0" in str(error_of('[[object]]\nsurface = "blob"\nsize = 0\n'))
    assert "must be at most 5 in magnitude, got 6" in str(error_of('[[object]]\nsurface = "blob"\nwobble = 6\n'))
    e = error_of('[[object]]\nsurface = "blob"\ntessellation = [4, 4]\n')
    assert "must be at least [5, 4] for a blob" in str(e)
    e = error_of('[[object]]\nsurface = "blobb"\n')
    # Listed by order: the built-ins, the formula (80) and mesh (90) shapes, then the new one.
    assert '"mobius", "cone", "formula", ' in str(e) and ', "blob", got "blobb"' in str(e)
    assert e.hint == "did you mean 'blob'?"


def test_an_unregistered_shape_is_unknown_again(blob):
    from vkpipe import shapes

    shapes.unregister("blob")
    assert "must be one of" in str(error_of('[[object]]\nsurface = "blob"\n'))
    assert "blob" not in SURFACE_PARAMETERS


def test_a_registered_shading_model_is_a_valid_shading():
    from vkpipe import shading
    from vkpipe.shading import MODELS

    toon = dataclasses.replace(MODELS["npr"], name="toon")
    shading.register(toon)
    try:
        assert parse(SPHERE + 'material = { shading = "toon" }\n').objects[0].material.shading == "toon"
    finally:
        shading.unregister("toon")
    assert '"flat", got "toon"' in str(error_of(SPHERE + 'material = { shading = "toon" }\n'))
