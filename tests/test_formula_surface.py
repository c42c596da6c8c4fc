"""Formula surfaces (surface = "formula"): the shape against the closed forms of the
built-ins written as formulas, its limit normals, orientation, bounds and checks, the
loader and its errors, animation, the auto rule and the rendered images."""
from __future__ import annotations

import math
import re
import subprocess
import sys

import numpy as np
import pytest

from vkpipe.errors import SceneError
from vkpipe.scene import parse_scene, scene_at
from vkpipe.shapes.formula import FormulaSurface
from vkpipe.surfaces import make_surface, tessellate
from vkpipe.tessellation import choose_tessellation
from vkpipe.transforms import look_at

from formula_forms import SPHERE, equivalent

TAU, PI = 2 * math.pi, math.pi
# The built-ins and their formula forms (tests/formula_forms.py): built-in params, r,
# constants, closed.
EQUIVALENT = {name: equivalent(name, params) for name, params in {
    "sphere": {"radius": 1.3}, "torus": {"R": 1.0, "r": 0.35},
    "flag": {"W": 2.0, "H": 1.2, "D": 0.15, "K": 14.0, "phase": 0.4},
    "plane": {"width": 3.0, "height": 2.0}, "cylinder": {"radius": 0.8, "height": 2.5}}.items()}
GRID = tuple(g.ravel() for g in np.meshgrid(np.linspace(0, 1, 33), np.linspace(0, 1, 17)))
HEAD = '[camera]\neye = [0, 0, 5]\nlookat = [0, 0, 0]\n[[object]]\nsurface = "formula"\n'


def pair(name: str):
    params, r, constants, closed = EQUIVALENT[name]
    return make_surface(name, params), FormulaSurface(r, constants, closed)


def error_of(body: str) -> SceneError:
    with pytest.raises(SceneError) as info:
        parse_scene(HEAD + body + "\n")
    return info.value


# -- the shape --------------------------------------------------------------------------------

@pytest.mark.parametrize("name", EQUIVALENT)
def test_a_formula_has_the_built_ins_position_derivatives_and_normals(name):
    # The built-ins' derivatives are written out by hand; the formula's come from the AD.
    built_in, formula = pair(name)
    u, v = GRID
    scale = built_in.bounding_sphere()[1]
    np.testing.assert_allclose(formula.position(u, v), built_in.position(u, v), atol=1e-14 * scale)
    for mine, theirs in zip(formula.derivatives(u, v), built_in.derivatives(u, v)):
        np.testing.assert_allclose(mine, theirs, atol=1e-12 * scale)
    for mine, theirs in zip(formula.second_derivatives(u, v), built_in.second_derivatives(u, v)):
        np.testing.assert_allclose(mine, theirs, atol=1e-11 * scale)
    assert formula.orientation == built_in.orientation and formula.min_grid == built_in.min_grid
    np.testing.assert_allclose(formula.normal(u, v), built_in.normal(u, v), atol=1e-12)


def test_the_sphere_poles_get_the_outward_normal_in_either_order_of_u_and_v():
    u = np.linspace(0, 1, 9)
    for r, pole_of in ((SPHERE, lambda w: (u, np.full(9, w))),
                       ([re.sub(r"\b[uv]\b", lambda m: "v" if m.group() == "u" else "u", e) for e in SPHERE],
                        lambda w: (np.full(9, w), u))):
        s = FormulaSurface(r, {"R": 2.0}, closed=True)
        for w, z in ((0.0, 1.0), (1.0, -1.0)):      # v = 0 is the north pole, z = +R
            n = s.normal(*pole_of(w))
            np.testing.assert_allclose(n, np.tile([0, 0, z], (9, 1)), atol=1e-12)
        # Outward everywhere: the analytic normal is r / R.
        uu, vv = GRID
        points = s.position(uu, vv)
        np.testing.assert_allclose(s.normal(uu, vv), points / 2.0, atol=1e-12)
    assert FormulaSurface(SPHERE, {"R": 1.0}, closed=True).orientation == -1
    assert FormulaSurface(r, {"R": 1.0}, closed=True).orientation == 1


def test_the_cone_apex_normal_is_the_limit_along_each_generator():
    cone = FormulaSurface(["R * (1 - v) * cos(tau * u)", "R * (1 - v) * sin(tau * u)", "(v - 0.5) * h"],
                          {"R": 1.0, "h": 2.0})
    u = np.linspace(0, 1, 13)
    expected = np.stack([2 * np.cos(TAU * u), 2 * np.sin(TAU * u), np.ones(13)], axis=-1) / math.sqrt(5)
    np.testing.assert_allclose(cone.normal(u, np.ones(13)), expected, atol=1e-12)


def test_a_pinch_gets_the_limit_normal():
    # The horn torus (tube radius = ring radius): at v = ½ the tube touches the axis, r_u
    # and r_uv vanish (a second-order pinch); the outward tube normal there is −(cos, sin, 0).
    horn = FormulaSurface(["(1 + cos(tau * v)) * cos(tau * u)", "(1 + cos(tau * v)) * sin(tau * u)",
                           "sin(tau * v)"], closed=True)
    u = np.linspace(0, 1, 13)
    expected = -np.stack([np.cos(TAU * u), np.sin(TAU * u), np.zeros(13)], axis=-1)
    np.testing.assert_allclose(horn.normal(u, np.full(13, 0.5)), expected, atol=1e-6)
    # A double cone pinched at an interior row: the limit from v < ½ (toward the middle).
    double = FormulaSurface(["(v - 0.5) * cos(tau * u)", "(v - 0.5) * sin(tau * u)", "v"])
    n = double.normal(u, np.full(13, 0.5))
    # r_u × r_v = τ (v − ½) [cos τu, sin τu, −1]: for v < ½ along [−cos τu, −sin τu, 1].
    expected = np.stack([-np.cos(TAU * u), -np.sin(TAU * u), np.ones(13)], axis=-1) / math.sqrt(2)
    np.testing.assert_allclose(n, expected, atol=1e-6)


def test_an_infinite_derivative_at_the_rim_still_gives_a_unit_normal():
    # A half cylinder z = sqrt(1 − x²): r_u is infinite at u = 0 and 1, where the normal is ∓x.
    s = FormulaSurface(["2 * u - 1", "v", "sqrt(max(0, 1 - (2 * u - 1) ** 2))"])
    n = s.normal(np.array([0.0, 1.0]), np.array([0.5, 0.5]))
    assert np.all(np.isfinite(n))
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(n, [[-1, 0, 0], [1, 0, 0]], atol=1e-2)


def test_normals_are_never_nan_or_zero_on_a_tessellation():
    for r in (SPHERE, ["(v - 0.5) * cos(tau * u)", "(v - 0.5) * sin(tau * u)", "v"],
              ["u * v * cos(tau * u)", "u * v * sin(tau * u)", "u"]):
        mesh = tessellate(FormulaSurface(r, {"R": 1.0}), 24, 12)
        assert np.all(np.isfinite(mesh.normals))
        np.testing.assert_allclose(np.linalg.norm(mesh.normals, axis=1), 1.0, atol=1e-6)


def test_the_bounding_sphere_holds_the_whole_surface():
    for r in (SPHERE, ["u", "v", "0.3 * sin(40 * u) * cos(23 * v)"], ["exp(3 * u)", "v", "u * v"]):
        s = FormulaSurface(r, {"R": 1.0})
        centre, radius = s.bounding_sphere()
        dense = np.meshgrid(np.linspace(0, 1, 1001), np.linspace(0, 1, 501))
        distance = np.linalg.norm(s.position(*dense) - centre, axis=-1)
        assert distance.max() <= radius and radius < 1.3 * distance.max()


def test_equal_by_expressions_constants_closed_and_time_where_used():
    a = FormulaSurface(SPHERE, {"R": 1.0}, closed=True)
    assert a == FormulaSurface(list(SPHERE), {"R": 1.0}, closed=True) and hash(a) == hash(
        FormulaSurface(SPHERE, {"R": 1.0}, closed=True))
    assert a != FormulaSurface(SPHERE, {"R": 2.0}, closed=True) != FormulaSurface(SPHERE, {"R": 2.0})
    assert FormulaSurface(["u", "v", "t"], t=1.0) != FormulaSurface(["u", "v", "t"], t=2.0)
    assert FormulaSurface(["u", "v", "0"], t=1.0) == FormulaSurface(["u", "v", "0"], t=2.0)
    with pytest.raises(ValueError, match="'Q' is not a constant"):
        a.with_params({"Q": 1.0})
    assert a.with_params({"R": 3.0}).position(0.0, 0.5)[0] == pytest.approx(3.0)


# -- errors -----------------------------------------------------------------------------------

DEEP = "-" * 150 + "u"
BAD = [
    ('r = ["u", "v", "u +* 2"]', "object[0].r[2]", "is not an arithmetic expression"),
    ('r = ["u", "v", "sin(phi)"]', "object[0].r[2]", "unknown name 'phi' (did you mean 'pi'?"),
    ('r = ["u", "v", "atan2(u)"]', "object[0].r[2]", "atan2() takes 2 arguments, got 1"),
    ('r = ["u", "' + "+".join(["v"] * 300) + '", "0"]', "object[0].r[1]", "longer than 500 characters"),
    (f'r = ["{DEEP}", "v", "0"]', "object[0].r[0]", "nested more than 100 levels"),
    ('r = ["u", "v", "sqrt(u - 0.5)"]', "object[0].r[2]", "is NaN: sqrt outside its domain at u = 0, v = 0"),
    ('r = ["u", "v", "1 / (v - 0.25)"]', "object[0].r[2]", "division by zero at u = 0, v = 0.25"),
    ('r = ["log(u)", "v", "0"]', "object[0].r[0]", "log of zero at u = 0, v = 0"),
    ('r = ["exp(1000 * u)", "v", "0"]', "object[0].r[0]", "exp overflows at u = 0.7"),
    ('r = ["u", "v", "(u - 0.5) ** 0.5"]', "object[0].r[2]", "is NaN: a negative number to a fractional power"),
    ('r = ["u", "asin(2 * v)", "0"]', "object[0].r[1]", "is NaN: asin outside its domain at u = 0, v = 0.507812"),
    # The underflow of exp(−1000 u) is a fine 0, not the reason.
    ('r = ["u", "v", "exp(-1000 * u) + 1 / (v - 0.5)"]', "object[0].r[2]", "is infinite: a division by zero at "
     "u = 0, v = 0.5"),
    ('r = ["u", "2 * u", "3 * u"]', "object[0].r", "is degenerate everywhere"),
    ('constants = { A = 1 }', "object[0].r", "is required"),
    ('r = ["u", "v"]', "object[0].r", "must be a list of three expressions"),
    ('r = ["u", "v", 3]', "object[0].r[2]", "must be an expression (a string)"),
    ('r = ["u", "v", "sin"]\nconstants = { sin = 1 }', "object[0].constants.sin", "is a function"),
    ('r = ["u", "v", "u"]\nconstants = { u = 1 }', "object[0].constants.u", "is a variable"),
    ('r = ["u", "v", "pi"]\nconstants = { pi = 3 }', "object[0].constants.pi", "is a built-in constant"),
    ('r = ["u", "v", "A"]\nconstants = { A = "x" }', "object[0].constants.A", "unknown name 'x'"),
    ('r = ["u", "v", "A"]\nconstants = { A = nan }', "object[0].constants.A", "must be a finite number"),
    ('r = ["u", "v", "A"]\nconstants = { A = true }', "object[0].constants.A", "must be a number"),
    ('r = ["u", "v", "A"]\nconstants = 3', "object[0].constants", "must be a table"),
    ('r = ["u", "v", "0"]\nclosed = "yes"', "object[0].closed", "must be true or false"),
    ('r = ["u", "v", "0"]\nclosed = true', "object[0].closed", "has a boundary: its edges u = 0 and u = 1"),
    # A sphere flattened to a disc covered twice: no boundary, but no volume either.
    ('r = ["cos(tau * u) * sin(pi * v)", "sin(tau * u) * sin(pi * v)", "0"]\nclosed = true', "object[0].closed",
     "encloses no volume"),
    ('r = ["cos(tau * u) * sin(pi * v / 2)", "sin(tau * u) * sin(pi * v / 2)", "cos(pi * v / 2)"]\nclosed = true',
     "object[0].closed", "its edges v = 0 and v = 1"),        # a hemisphere: its rim is a boundary
    # 3·(1/3) is 1 exactly at the grid's u = 1/3, which the 129-point check grid misses.
    ('r = ["u", "v", "1 / (3 * u - 1)"]\ntessellation = [3, 1]', "object[0].r[2]", "on the 3 x 1 grid"),
    ('r = ["u", "v", "0"]\nconstant = { A = 1 }', "object[0].constant", "did you mean 'constants'?"),
]


@pytest.mark.parametrize("body,path,fragment", BAD, ids=[f"bad{i}" for i in range(len(BAD))])
def test_bad_formulas_are_one_line_errors_with_the_key_path(body, path, fragment):
    error = error_of(body)
    assert error.key_path == path and fragment in str(error) and "\n" not in str(error)
    assert error.line is not None


def test_a_bad_formula_is_exit_2_from_the_cli(tmp_path):
    scene = tmp_path / "bad.toml"
    scene.write_text(HEAD + 'r = ["u", "v", "sin(phi)"]\n')
    done = subprocess.run([sys.executable, "-m", "vkpipe", "render", str(scene), "-o", str(tmp_path / "x.png")],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "object[0].r[2] unknown name 'phi'" in lines[0] and "did you mean 'pi'" in lines[0]


def test_a_value_not_finite_on_the_tessellated_grid_is_refused():
    s = FormulaSurface(["u", "v", "1 / (3 * u - 1)"])      # finite on the check grid
    with pytest.raises(SceneError, match=r"r\[2\] is infinite: a division by zero at u = 0.333333, v = 0 "
                                         r"\(on the 3 x 2 grid\)"):
        tessellate(s, 3, 2)


def test_python_construction_is_validated_like_file_input():
    with pytest.raises(SceneError) as info:
        FormulaSurface(["u", "v", "w"])
    assert info.value.key_path == "r[2]" and "unknown name 'w'" in str(info.value)
    with pytest.raises(SceneError) as info:
        FormulaSurface(["u", "v", "A"], {"A": float("inf")})
    assert info.value.key_path == "constants.A"


# -- the loader and animation ---------------------------------------------------------------------

def test_the_cull_default_follows_closed():
    scene = parse_scene(HEAD + f'r = {SPHERE!r}\nconstants = {{ R = 1 }}\nclosed = true\n'.replace("'", '"')
                        + '[[object]]\nsurface = "formula"\nr = ["u", "v", "0"]\n')
    assert [o.cull for o in scene.objects] == ["back", "none"]
    assert scene.objects[0].params == {"R": 1.0} and scene.objects[0].shape.closed


def test_animated_constants_and_frame_or_t_in_r_change_the_shape_per_frame():
    scene = parse_scene('[animation]\nframes = [0, 10]\nfps = 10\n'
                        '[[object]]\nsurface = "formula"\nr = ["W * u", "v", "sin(K * u + phase)"]\n'
                        'constants = { W = 2.0, K = 3.0, phase = "2 * t" }\n'
                        '[[object]]\nsurface = "formula"\nr = ["u", "v", "0.1 * sin(10 * u + frame) + t"]\n'
                        '[[object]]\nsurface = "formula"\nr = ["u", "v", "A * u"]\n'
                        'constants = { A = "log(5 - frame)" }\n')
    at3 = scene_at(scene, 3)
    flag, wave = at3.objects[0].shape, at3.objects[1].shape
    assert flag.constants == {"W": 2.0, "K": 3.0, "phase": pytest.approx(0.6)}
    assert flag.position(0.5, 0.0)[2] == pytest.approx(math.sin(1.5 + 0.6))
    assert wave.position(0.5, 0.5)[2] == pytest.approx(0.1 * math.sin(5 + 3) + 0.3)
    assert scene.objects[1].shape.position(0.5, 0.5)[2] == pytest.approx(0.1 * math.sin(5))
    with pytest.raises(SceneError) as info:
        scene_at(scene, 5)
    assert info.value.key_path == "object[2].constants.A"


def test_objects_with_the_same_formula_share_one_shape():
    body = 'r = ["u", "v", "A * u * v"]\nconstants = { A = 2 }\n'
    scene = parse_scene(HEAD + body + '[[object]]\nsurface = "formula"\n' + body)
    assert scene.objects[0].shape is scene.objects[1].shape


# -- tessellation -------------------------------------------------------------------------------

@pytest.mark.parametrize("name", EQUIVALENT)
def test_auto_gives_the_built_ins_triangle_counts_within_a_quarter(name):
    built_in, formula = pair(name)
    view = look_at(np.array([0.5, -3.0, 2.0]), np.zeros(3), np.array([0.0, 0.0, 1.0]))
    for height in (96, 600, 2000):
        args = (np.eye(4), view, 45.0, height, 0.1, 100.0, 0.5)
        mine = choose_tessellation(formula, *args, max_vertices=10 ** 8, aspect=4 / 3)
        theirs = choose_tessellation(built_in, *args, max_vertices=10 ** 8, aspect=4 / 3)
        assert theirs.m * theirs.n / 1.25 <= mine.m * mine.n <= 1.25 * theirs.m * theirs.n


def test_auto_samples_a_fast_wave_at_least_32_times_per_period():
    for k in (30.0, 120.0):
        s = FormulaSurface(["u", "v", "0.01 * sin(K * u)"], {"K": k})
        assert s.sample_counts(129, 65)[0] >= 32 * k / TAU and s.sample_counts(129, 65)[1] == 65


def test_the_grid_is_the_shapes_positions_and_normals():
    built_in, formula = pair("torus")
    mine, theirs = tessellate(formula, 20, 9), tessellate(built_in, 20, 9)
    np.testing.assert_allclose(mine.positions, theirs.positions, atol=1e-6)
    np.testing.assert_allclose(mine.normals, theirs.normals, atol=1e-6)
    np.testing.assert_array_equal(mine.indices, theirs.indices)


# -- images -------------------------------------------------------------------------------------

def scene_text(surface_lines: str, tessellation: str) -> str:
    return ('[image]\nwidth = 128\nheight = 96\n[camera]\neye = [0.6, -3.2, 2.2]\nlookat = [0.3, 0.2, 0]\n'
            'vup = [0, 0, 1]\nfov = 50\n[material.m]\nkd = [0.8, 0.5, 0.3]\nks = [0.4, 0.4, 0.4]\n'
            'shininess = 30\nchecker = [8, 4]\n'
            f'[[object]]\n{surface_lines}material = "m"\ntessellation = {tessellation}\n')


@pytest.mark.parametrize("name", EQUIVALENT)
def test_a_formula_renders_the_built_ins_image_within_one_level(renderer, name):
    params, r, constants, closed = EQUIVALENT[name]
    built_in = f'surface = "{name}"\n' + "".join(f"{k} = {v}\n" for k, v in params.items())
    formula = ('surface = "formula"\nr = [' + ", ".join(f'"{e}"' for e in r) + "]\n"
               + "constants = { " + ", ".join(f"{k} = {v}" for k, v in constants.items()) + " }\n"
               + f"closed = {'true' if closed else 'false'}\n")
    for tessellation in ("[24, 12]", '"auto"'):
        theirs = renderer.render(parse_scene(scene_text(built_in, tessellation)))
        mine = renderer.render(parse_scene(scene_text(formula, tessellation)))
        assert theirs.std() > 1     # something is drawn
        # Tolerance: one 8-bit level, the contract's.
        assert np.abs(mine.astype(int) - theirs.astype(int)).max() <= 1, tessellation


def test_keys_of_other_surfaces_are_pointed_out():
    error = error_of('r = ["u", "v", "0"]\nradius = 2')
    assert error.key_path == "object[0].radius" and "formula takes r, constants, closed" in str(error)
    with pytest.raises(SceneError, match="'constants' is a key of surface = \"formula\""):
        parse_scene('[[object]]\nsurface = "sphere"\nconstants = { R = 1 }\n')


def test_a_formula_pickles_and_copies_as_its_text():
    import copy
    import pickle

    s = FormulaSurface(["u", "v", "A * sin(t + u)"], {"A": 0.5}, t=2.0)
    for again in (pickle.loads(pickle.dumps(s)), copy.deepcopy(s)):
        assert again == s and again.position(0.5, 0.5)[2] == pytest.approx(0.5 * math.sin(2.5))


def test_a_formula_that_breaks_at_a_later_frame_names_its_expression():
    scene = parse_scene('[animation]\nframes = [0, 10]\n[[object]]\nsurface = "formula"\n'
                        'r = ["u", "v", "sqrt(u - 0.1 * frame)"]\n')
    assert scene_at(scene, 0).objects[0].shape.position(0.25, 0)[2] == pytest.approx(0.5)
    with pytest.raises(SceneError) as info:
        scene_at(scene, 3)
    assert info.value.key_path == "object[0].r[2]" and "is NaN: sqrt outside its domain at u = 0" in str(info.value)
    with pytest.raises(ValueError, match="'Q' is not a constant"):
        scene.objects[0].shape.with_params({"Q": 1.0})
