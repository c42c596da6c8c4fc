"""The shape definitions (vkpipe/shapes/): the registry, each shape's schema and
definition, its exact reference intersector against its own r(u, v), and a shape
defined in a file of its own, registered and taken away again.

The tessellation of every built-in against independent closed forms, and its
derivatives against finite differences, are in tests/test_surfaces.py."""
from __future__ import annotations

import dataclasses
import importlib.util
import math
import re
import sys
from pathlib import Path

import numpy as np
import pytest

from vkpipe import evaluation, shapes, tessellation
from vkpipe.errors import SceneError
from vkpipe.limits import MAX_FLAG_K, MAX_SIZE
from vkpipe.reference import geometry
from vkpipe.shapes import SHAPES, Parameter, Surface
from vkpipe.surfaces import make_surface, tessellate
from vkpipe.transforms import look_at, model_matrix

ROOT = Path(__file__).resolve().parent.parent
BUILT_IN = ("sphere", "torus", "flag", "plane", "cylinder", "mobius", "cone")
# Every shape the package lists, in order: the parametric built-ins above, then the shapes
# defined by more than parameters (formula, and mesh once its module is there).
LISTED = BUILT_IN + ("formula",) + (("mesh",) if importlib.util.find_spec("vkpipe.shapes.mesh") else ())

# name: (parameter: (default, positive, magnitude)), closed, min_grid, device kernel, vertex source
DEFINITIONS = {
    "sphere": ({"radius": (1.0, True, None)}, True, (3, 2), None, 0),
    "torus": ({"R": (1.0, True, None), "r": (0.3, True, None)}, True, (3, 3), None, 0),
    "flag": ({"W": (2.0, True, None), "H": (1.2, True, None), "D": (0.1, False, MAX_SIZE),
              "K": (10.0, False, MAX_FLAG_K), "phase": (0.0, False, None)}, False, (1, 1), "flag.comp", 1),
    "plane": ({"width": (2.0, True, None), "height": (2.0, True, None)}, False, (1, 1), None, 0),
    "cylinder": ({"radius": (1.0, True, None), "height": (2.0, True, None)}, False, (3, 1), None, 0),
    "mobius": ({"radius": (1.0, True, None), "width": (0.4, True, None)}, False, (3, 1), None, 0),
    "cone": ({"radius": (1.0, True, None), "height": (2.0, True, None)}, False, (3, 1), None, 0),
}

# Shapes with parameters away from the defaults (a flat cone too).
SAMPLES = [("sphere", {"radius": 1.3}), ("torus", {"R": 1.0, "r": 0.35}),
           ("flag", {"W": 2.0, "H": 1.2, "D": 0.3, "K": 9.0, "phase": 0.7}), ("plane", {"width": 3.0, "height": 2.0}),
           ("cylinder", {"radius": 0.8, "height": 2.5}), ("mobius", {"radius": 1.0, "width": 0.6}),
           ("cone", {"radius": 0.9, "height": 1.7}), ("cone", {"radius": 2.0, "height": 0.5})]
SAMPLE_IDS = [name for name, _ in SAMPLES[:-1]] + ["cone-flat"]


def test_every_built_in_shape_is_found_in_listing_order():
    assert tuple(SHAPES) == LISTED
    assert shapes.names() == LISTED
    for name, cls in SHAPES.items():
        assert issubclass(cls, Surface) and cls.name == name
        assert cls.__module__ == f"vkpipe.shapes.{name}"      # one file per shape


def test_the_registry_is_read_only_from_outside():
    with pytest.raises(TypeError):
        SHAPES["ellipsoid"] = SHAPES["sphere"]      # type: ignore[index]


@pytest.mark.parametrize("name", BUILT_IN)
def test_each_shape_declares_its_definition(name):
    cls = SHAPES[name]
    schema, closed, min_grid, kernel, vertex_source = DEFINITIONS[name]
    assert {key: (p.default, p.positive, p.magnitude) for key, p in cls.parameters.items()} == schema
    assert list(cls.parameters) == list(schema)             # the scene format's order
    assert all(isinstance(p, Parameter) for p in cls.parameters.values())
    assert (cls.closed, cls.min_grid) == (closed, min_grid)
    assert (cls.device_kernel, cls.vertex_source) == (kernel, vertex_source)
    assert cls.orientation in (1, -1)


@pytest.mark.parametrize("name", BUILT_IN)
def test_the_sign_rule_comes_from_the_schema(name):
    for key, spec in SHAPES[name].parameters.items():
        if spec.positive:
            with pytest.raises(SceneError, match="must be > 0"):
                make_surface(name, {key: 0.0})
        else:
            assert make_surface(name, {key: -0.25}).params[key] == -0.25


@pytest.mark.parametrize("name", BUILT_IN)
def test_instances_are_immutable_values(name):
    cls = SHAPES[name]
    default = cls()
    assert default.params == {key: p.default for key, p in cls.parameters.items()}
    assert cls.from_params({}) == default and hash(cls.from_params({})) == hash(default)
    key = next(iter(cls.parameters))
    other = cls.from_params({key: 0.5})
    assert other != default and other.params[key] == 0.5
    assert {default: 1, cls(): 2} == {default: 2}
    with pytest.raises(dataclasses.FrozenInstanceError):
        setattr(default, key, 3.0)


def test_equal_parameters_of_different_shapes_are_different_instances():
    assert SHAPES["cylinder"](radius=1.0, height=2.0) != SHAPES["cone"](radius=1.0, height=2.0)


def test_the_flag_is_evaluated_on_the_device_as_the_glsl_says():
    flag = make_surface("flag", {"W": 3.0, "phase": 0.5})
    assert evaluation.device_evaluable(flag) and not evaluation.device_evaluable(make_surface("sphere", {}))
    assert {name: (shape.device_kernel, shape.vertex_source) for name, shape in SHAPES.items()
            if shape.device_kernel is not None} == {"flag": ("flag.comp", 1)}
    assert (ROOT / "shaders_glsl" / flag.device_kernel).is_file()
    common = (ROOT / "shaders_glsl" / "common.glsl").read_text()
    assert int(re.search(r"#define VERTEX_FROM_FLAG (\d+)", common).group(1)) == flag.vertex_source
    block = evaluation.parameters(flag, 4, 2)
    np.testing.assert_array_equal(block[:8], np.float32([3.0, 1.2, 0.1, 10.0, 0.5, 0, 0, 0]))
    assert list(block[8:11].view(np.uint32)) == [4, 2, 15]
    with pytest.raises(ValueError, match="no device evaluation"):
        evaluation.parameters(make_surface("torus", {}), 4, 2)


def _points_and_rays(shape: Surface, count: int, seed: int = 0):
    """Points r(u, v) inside the square (off seams and poles) and unit rays that pass
    through them at s = 3, within 60 degrees of the normal (not grazing)."""
    rng = np.random.default_rng(seed)
    u, v = rng.uniform(0.05, 0.95, (2, count))
    p = shape.position(u, v)
    n = shape.normal(u, v)
    d = -n + 0.5 * rng.normal(size=(count, 3)) / math.sqrt(3.0)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    steep = np.abs(np.sum(d * n, axis=1)) > 0.5
    u, v, p, n, d = u[steep], v[steep], p[steep], n[steep], d[steep]
    return u, v, p, n, p - 3.0 * d, d


@pytest.mark.parametrize("name,params", SAMPLES, ids=SAMPLE_IDS)
def test_the_reference_intersector_finds_the_shapes_own_points(name, params):
    shape = make_surface(name, params)
    u, v, p, n, o, d = _points_and_rays(shape, 400)
    assert len(u) > 200
    roots = shape.reference_roots(o, d, np.zeros(len(o)), np.full(len(o), 10.0))
    size = shape.bounding_sphere()[1]
    assert np.all(np.nanmin(np.abs(roots - 3.0), axis=1) <= 1e-9 * (1.0 + size))
    # Every root the intersector reports is on the surface (within the window).
    finite = np.isfinite(roots)
    assert np.all((roots[finite] >= 0.0) & (roots[finite] <= 10.0))
    normal, uv = shape.reference_geometry(p)
    np.testing.assert_allclose(uv, np.stack([u, v], axis=1), atol=1e-9)
    unit = normal / np.linalg.norm(normal, axis=1, keepdims=True)
    np.testing.assert_allclose(unit, n, atol=1e-9)


@pytest.mark.parametrize("name,params", SAMPLES, ids=SAMPLE_IDS)
def test_intersect_surface_goes_through_the_shape(name, params):
    shape = make_surface(name, params)
    _, _, p, n, o, d = _points_and_rays(shape, 200, seed=1)
    hits = geometry.intersect_surface(name, params, o, d, np.zeros(len(o)), np.full(len(o), 10.0))
    nearest = np.nanargmin(np.abs(hits.t - 3.0), axis=1)
    rows = np.arange(len(o))
    np.testing.assert_allclose(hits.p[rows, nearest], p, atol=1e-9)
    np.testing.assert_allclose(hits.n[rows, nearest], n, atol=1e-9)
    centre, radius = geometry.bounding_sphere(name, params)
    assert np.max(np.linalg.norm(p - centre, axis=1)) <= radius * (1.0 + 1e-12)
    assert (name in geometry.CLOSED) == shape.closed


# A shape of its own, in one file: the ellipsoid x²/a² + y²/b² + z²/c² = 1.
ELLIPSOID = '''
import numpy as np

from vkpipe.shapes import Parameter, Surface, register
from vkpipe.shapes.roots import azimuth, quadratic_pair, within


@register
class Ellipsoid(Surface):
    """[a cos 2πu sin πv, b sin 2πu sin πv, c cos πv]: the sphere scaled, so r_u × r_v points inward."""

    name = "ellipsoid"
    parameters = {"a": Parameter(1.0, positive=True), "b": Parameter(0.7, positive=True),
                  "c": Parameter(0.4, positive=True)}
    closed = True
    orientation = -1
    min_grid = (3, 2)

    def _axes(self):
        return np.array([self.a, self.b, self.c])

    def _position(self, u, v):
        a, b = 2 * np.pi * u, np.pi * v
        return np.stack([np.cos(a) * np.sin(b), np.sin(a) * np.sin(b), np.cos(b)], axis=-1) * self._axes()

    def _derivatives(self, u, v):
        a, b = 2 * np.pi * u, np.pi * v
        ru = 2 * np.pi * np.stack([-np.sin(a) * np.sin(b), np.cos(a) * np.sin(b), 0 * u], axis=-1)
        rv = np.pi * np.stack([np.cos(a) * np.cos(b), np.sin(a) * np.cos(b), -np.sin(b)], axis=-1)
        return ru * self._axes(), rv * self._axes()

    def _second_derivatives(self, u, v):
        a, b = 2 * np.pi * u, np.pi * v
        k = self._axes()
        ruu = -4 * np.pi ** 2 * np.stack([np.cos(a) * np.sin(b), np.sin(a) * np.sin(b), 0 * u], axis=-1)
        ruv = 2 * np.pi ** 2 * np.stack([-np.sin(a) * np.cos(b), np.cos(a) * np.cos(b), 0 * u], axis=-1)
        rvv = -np.pi ** 2 * np.stack([np.cos(a) * np.sin(b), np.sin(a) * np.sin(b), np.cos(b)], axis=-1)
        return ruu * k, ruv * k, rvv * k

    def bounding_sphere(self):
        return np.zeros(3), float(max(self.a, self.b, self.c))

    def reference_roots(self, o, d, smin, smax):
        k = self._axes()
        o, d = o / k, d / k                   # the unit sphere
        s = quadratic_pair(np.sum(d * d, axis=1), np.sum(o * d, axis=1), np.sum(o * o, axis=1) - 1.0)
        return np.where(within(s, smin, smax), s, np.nan)

    def reference_geometry(self, q):
        k = self._axes()
        unit = q / k
        v = np.arccos(np.clip(unit[:, 2], -1.0, 1.0)) / np.pi
        return q / (k * k), np.stack([azimuth(unit), v], axis=1)
'''


@pytest.fixture
def ellipsoid(tmp_path):
    path = tmp_path / "ellipsoid_shape.py"
    path.write_text(ELLIPSOID)
    spec = importlib.util.spec_from_file_location("ellipsoid_shape", path)
    module = importlib.util.module_from_spec(spec)
    before = shapes.revision()
    try:
        sys.modules["ellipsoid_shape"] = module         # as an import does
        spec.loader.exec_module(module)
        assert shapes.revision() != before
        yield module.Ellipsoid
    finally:
        shapes.unregister("ellipsoid")
        sys.modules.pop("ellipsoid_shape", None)


def test_a_shape_in_a_file_of_its_own_works_everywhere(ellipsoid):
    assert tuple(SHAPES) == LISTED + ("ellipsoid",)
    shape = make_surface("ellipsoid", {"a": 1.5, "c": 0.5})
    assert isinstance(shape, ellipsoid) and shape.params == {"a": 1.5, "b": 0.7, "c": 0.5}
    with pytest.raises(SceneError, match="must be > 0"):
        make_surface("ellipsoid", {"b": -1.0})
    with pytest.raises(SceneError, match="expected one of a, b, c"):
        make_surface("ellipsoid", {"radius": 1.0})

    # Tessellation: on the surface, normals outward (the generic limit at the poles).
    mesh = tessellate(shape, 24, 12)
    p = mesh.positions.astype(np.float64)
    np.testing.assert_allclose(np.sum((p / [1.5, 0.7, 0.5]) ** 2, axis=1), 1.0, atol=1e-6)
    assert np.all(np.isfinite(mesh.normals)) and np.all(np.sum(mesh.normals * p, axis=1) > 0)
    # The derivatives it declares are those of its r(u, v).
    u, v = np.meshgrid(np.linspace(0.1, 0.9, 5), np.linspace(0.1, 0.9, 5))
    h = 1e-6
    ru, rv = shape.derivatives(u, v)
    np.testing.assert_allclose(ru, (shape.position(u + h, v) - shape.position(u - h, v)) / (2 * h), atol=1e-6)
    np.testing.assert_allclose(rv, (shape.position(u, v + h) - shape.position(u, v - h)) / (2 * h), atol=1e-6)

    # The auto rule: a grid at least the minimum, finer for a closer view.
    view = look_at((0.0, 0.0, 6.0), (0.0, 0.0, 0.0), (0.0, 1.0, 0.0))
    model = model_matrix((1.0, 1.0, 1.0), (0.0, 1.0, 0.0), 0.0, (0.0, 0.0, 0.0))
    choice = tessellation.choose_tessellation(shape, model, view, 40.0, 480, 1.0, 20.0, 0.5, max_vertices=1 << 20)
    assert choice.reason == "auto" and choice.m >= 3 and choice.n >= 2 and choice.estimated_error_px <= 0.5
    near = tessellation.choose_tessellation(shape, model, look_at((0.0, 0.0, 3.0), (0.0, 0.0, 0.0), (0.0, 1.0, 0.0)),
                                            40.0, 480, 1.0, 20.0, 0.5, max_vertices=1 << 20)
    assert (near.m + 1) * (near.n + 1) > (choice.m + 1) * (choice.n + 1)

    # The exact reference: rays through its own points hit them, cull default "back".
    params = {"a": 1.5, "c": 0.5}
    _, _, points, normals, o, d = _points_and_rays(shape, 200)
    hits = geometry.intersect_surface("ellipsoid", params, o, d, np.zeros(len(o)), np.full(len(o), 10.0))
    nearest = np.nanargmin(np.abs(hits.t - 3.0), axis=1)
    rows = np.arange(len(o))
    np.testing.assert_allclose(hits.p[rows, nearest], points, atol=1e-9)
    np.testing.assert_allclose(hits.n[rows, nearest], normals, atol=1e-9)
    assert geometry.bounding_sphere("ellipsoid", params)[1] == 1.5
    assert "ellipsoid" in geometry.CLOSED and not evaluation.device_evaluable(shape)


def test_a_registered_shape_goes_away_cleanly(ellipsoid):
    before = shapes.revision()
    shapes.unregister("ellipsoid")
    assert tuple(SHAPES) == LISTED and shapes.revision() != before
    with pytest.raises(SceneError, match="unknown surface 'ellipsoid'"):
        make_surface("ellipsoid", {})
    with pytest.raises(ValueError, match="unknown surface"):
        geometry.intersect_surface("ellipsoid", {}, np.zeros((1, 3)), np.ones((1, 3)), np.zeros(1), np.ones(1))
    assert "ellipsoid" not in geometry.CLOSED
    shapes.unregister("ellipsoid")          # twice: nothing


def test_register_refuses_what_is_not_a_shape(ellipsoid):
    with pytest.raises(ValueError, match="already defined"):
        shapes.register(type("Sphere2", (SHAPES["sphere"],), {"name": "torus"}))
    with pytest.raises(TypeError, match="Surface subclass"):
        shapes.register(object)               # type: ignore[arg-type]

    class Incomplete(Surface):
        name = "incomplete"
        parameters = {"size": Parameter(1.0, positive=True)}
        closed, orientation, min_grid = False, 1, (1, 1)

    with pytest.raises(TypeError, match="not a complete shape"):
        shapes.register(Incomplete)
    with pytest.raises(ValueError, match="built in"):
        shapes.unregister("sphere")
    assert "incomplete" not in SHAPES and tuple(SHAPES) == LISTED + ("ellipsoid",)
