"""vkpipe.path_choice: which objects go deferred, and the grid a deferred `auto` object gets.

Expected values come from closed forms (surface areas, the projection) and from the
exact reference's coverage (vkpipe.reference), never from the code under test."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from vkpipe import grid_choice, path_choice
from vkpipe.grid_choice import choose_grids
from vkpipe.matrices import camera_matrices, object_batch
from vkpipe.path_choice import CROSSOVER_PIXELS_PER_TRIANGLE, choose_paths, eligible, pixels_per_triangle
from vkpipe.scene import parse_scene
from vkpipe.shading import MODELS


def parse(text: str):
    return parse_scene(text, source="scene.toml")


def plan_paths(scene):
    camera = camera_matrices(scene)
    batch = object_batch(scene.objects, scene.image.normal_transform)
    shapes = [obj.shape for obj in scene.objects]
    grids = choose_grids(scene, camera, shapes, batch)
    return grids, choose_paths(scene, camera, shapes, batch, grids)


def focal(scene) -> float:
    return (scene.image.height / 2.0) / math.tan(math.radians(scene.camera.fov) / 2.0)


OBJECTS = """
[[object]]
surface = "sphere"
tessellation = [256, 128]
[[object]]
surface = "sphere"
tessellation = [256, 128]
material = { shading = "npr" }
[[object]]
surface = "sphere"
tessellation = [256, 128]
material = { shading = "gouraud" }
[[object]]
surface = "sphere"
tessellation = [256, 128]
material = { shading = "flat" }
[[object]]
surface = "sphere"
tessellation = [256, 128]
material = { opacity = 0.5 }
[[object]]
surface = "sphere"
tessellation = [256, 128]
material = { interpolation = "affine", texture = "checker" }
[[object]]
surface = "formula"
r = ["u", "v", "0"]
tessellation = [256, 128]
[[object]]
surface = "torus"
tessellation = [256, 128]
[[object]]
surface = "flag"
tessellation = [256, 128]
"""
ELIGIBLE = [True, True, False, False, False, False, False, True, True]


def test_eligible_objects():
    scene = parse(OBJECTS)
    got = [eligible(obj, obj.shape, MODELS[obj.material.shading]) for obj in scene.objects]
    assert got == ELIGIBLE


def test_a_model_without_a_deferred_fragment_is_not_eligible():
    scene = parse(OBJECTS)
    obj = scene.objects[0]
    model = dataclasses.replace(MODELS["phong"], deferred_fragment=None)
    assert not eligible(obj, obj.shape, model)
    assert not eligible(obj, obj.shape, None)


@pytest.mark.parametrize("path, samples, expected", [
    ("forward", 1, [False] * 9),
    ("deferred", 1, ELIGIBLE),
    ("auto", 4, [False] * 9),
])
def test_paths_by_mode(path, samples, expected):
    scene = parse(f'[image]\npath = "{path}"\nsamples = {samples}\ntransparency = "sorted"\n' + OBJECTS
                  ) if samples == 1 or path != "deferred" else None
    _, choice = plan_paths(scene)
    assert [p == "deferred" for p in choice.paths] == expected


@pytest.mark.parametrize("threshold", [0.5, 4.0])
def test_auto_is_the_default_and_picks_deferred_for_small_triangles_only(monkeypatch, threshold):
    # The rule, whatever threshold was measured (path_choice.CROSSOVER_PIXELS_PER_TRIANGLE).
    monkeypatch.setattr(path_choice, "CROSSOVER_PIXELS_PER_TRIANGLE", threshold)
    monkeypatch.setattr(path_choice, "MIN_DEFERRED_PIXELS", 0)
    # The whole sphere at view depth 5: its area 4π covers about (f/5)²·π pixels
    # (Cauchy: a quarter of the area, projected), over m·n front-facing triangles.
    small_image = "[image]\nwidth = 64\nheight = 48\n"
    scene = parse(small_image + "[[object]]\nsurface = \"sphere\"\ntessellation = [8, 4]\n")
    f = focal(scene)
    pixels = (f / 5.0) ** 2 * math.pi
    # The coarsest grid [2k, k] whose estimate is below a tenth of the threshold, and one 10× above.
    fine = math.ceil(math.sqrt(pixels / (0.1 * threshold) / 2.0))
    coarse = max(2, math.floor(math.sqrt(pixels / (10.0 * threshold) / 2.0)))
    text = small_image + "[[object]]\nsurface = \"sphere\"\ntessellation = [{}, {}]\n"
    _, small = plan_paths(parse(text.format(2 * fine, fine)))
    _, large = plan_paths(parse(text.format(2 * coarse, coarse)))
    assert scene.image.path == "auto"
    assert small.paths == ["deferred"] and large.paths == ["forward"]
    assert small.pixels_per_triangle[0] == pytest.approx(pixels / (2 * fine * fine), rel=2e-3)
    assert large.pixels_per_triangle[0] == pytest.approx(pixels / (2 * coarse * coarse), rel=2e-3)


def test_a_frame_of_few_pixels_stays_forward(monkeypatch):
    """Sub-pixel triangles go deferred only where the frame's deferred objects cover
    MIN_DEFERRED_PIXELS estimated pixels together: (f/5)²·π for a unit sphere at depth 5."""
    monkeypatch.setattr(path_choice, "CROSSOVER_PIXELS_PER_TRIANGLE", 4.0)
    text = "[image]\nwidth = {w}\nheight = {h}\n[[object]]\nsurface = \"sphere\"\ntessellation = [{m}, {n}]\n"
    for (w, h), expected in (((64, 48), "forward"), ((640, 480), "deferred")):
        f = (h / 2.0) / math.tan(math.radians(40.0) / 2.0)
        pixels = (f / 5.0) ** 2 * math.pi
        assert (pixels >= path_choice.MIN_DEFERRED_PIXELS) == (expected == "deferred")
        n = math.ceil(math.sqrt(pixels / 2.0 / 2.0))           # about 2 pixels per triangle
        _, choice = plan_paths(parse(text.format(w=w, h=h, m=2 * n, n=n)))
        assert choice.paths == [expected] and choice.pixels_per_triangle[0] < 4.0
    # Two such spheres cover twice as much: together they can pass where one does not.
    f = 240.0 / math.tan(math.radians(20.0))
    monkeypatch.setattr(path_choice, "MIN_DEFERRED_PIXELS", 1.5 * (f / 5.0) ** 2 * math.pi)
    one = text.format(w=640, h=480, m=600, n=300)
    _, alone = plan_paths(parse(one))
    _, pair = plan_paths(parse(one + "[[object]]\nsurface = \"sphere\"\ntessellation = [600, 300]\n"
                                "translate = [0.0, 0.0, -0.001]\n"))
    assert alone.paths == ["forward"] and pair.paths == ["deferred", "deferred"]


@pytest.mark.parametrize("body, area", [
    ('surface = "sphere"\nradius = 0.7\n', 4.0 * math.pi * 0.49),
    ('surface = "torus"\nR = 1.0\nr = 0.3\n', 4.0 * math.pi ** 2 * 0.3),
    ('surface = "cylinder"\nradius = 0.5\nheight = 2.0\n', 2.0 * math.pi * 0.5 * 2.0),
    ('surface = "plane"\nwidth = 3.0\nheight = 2.0\nscale = [2.0, 1.0, 1.0]\n', 2.0 * 3.0 * 2.0),
])
def test_the_estimate_is_cauchys_on_the_surface_area(body, area):
    scene = parse(f"[[object]]\n{body}tessellation = [40, 20]\n")
    obj = scene.objects[0]
    camera = camera_matrices(scene)
    batch = object_batch(scene.objects, scene.image.normal_transform)
    centre, _ = obj.shape.bounding_sphere()
    depth = 5.0 - float(batch.model[0][2, :3] @ centre + batch.model[0][2, 3])
    expected = (focal(scene) / depth) ** 2 * area / 4.0 / (40 * 20)
    got = pixels_per_triangle(obj.shape, batch.model[0], camera, 40, 20, scene.image.width, scene.image.height)
    assert got == pytest.approx(expected, rel=2e-3)


def test_the_estimate_never_exceeds_the_image():
    scene = parse('[camera]\neye = [0, 0, 1.2]\nnear = 0.1\n[[object]]\nsurface = "sphere"\nradius = 1.1\n'
                  'tessellation = [4, 2]\n')
    camera = camera_matrices(scene)
    batch = object_batch(scene.objects, scene.image.normal_transform)
    got = pixels_per_triangle(scene.objects[0].shape, batch.model[0], camera, 4, 2, 640, 480)
    assert got <= 640 * 480 / 8 + 1e-9


def test_an_object_outside_the_frustum_stays_forward():
    scene = parse('[image]\npath = "deferred"\n[[object]]\nsurface = "sphere"\ntranslate = [0, 0, 50]\n')
    grids, choice = plan_paths(scene)
    assert grids[0][2] == grid_choice.OUTSIDE_FRUSTUM and choice.paths == ["forward"]


def test_past_the_stencil_references_objects_go_forward_with_their_forward_grids():
    objects = "".join(f'[[object]]\nsurface = "sphere"\nradius = 0.04\ntranslate = [{(i % 24) * 0.12 - 1.4:.2f}, '
                      f'{(i // 24) * 0.12 - 0.6:.2f}, 0.0]\n' for i in range(path_choice.MAX_DEFERRED + 3))
    scene = parse('[image]\npath = "deferred"\n' + objects)
    grids, choice = plan_paths(scene)
    assert choice.paths == ["deferred"] * path_choice.MAX_DEFERRED + ["forward"] * 3
    assert choice.grids[-3:] == grids[-3:]


# -- the grid of a deferred `auto` object ---------------------------------------------

CLOSE_UPS = {
    # (object, eye, lookat): outlines in view, where the forward rule is driven by the interior
    "torus": ('surface = "torus"\n', "[0.2, -1.2, 0.6]", "[0.0, 0.0, 0.3]"),
    "cylinder": ('surface = "cylinder"\nheight = 4.0\n', "[0.0, -0.5, 1.6]", "[0.0, 0.0, 0.0]"),
    "sphere": ('surface = "sphere"\n', "[0.0, -1.5, 0.3]", "[0.0, 0.0, 0.0]"),
}
VIEWS = {
    "sphere": ('surface = "sphere"\n', "[0.0, -3.0, 2.5]", "[0.0, 0.0, 0.0]"),
    "torus": ('surface = "torus"\n', "[3.0, -3.0, 0.5]", "[0.0, 0.0, 0.0]"),
    "flag": ('surface = "flag"\nW = 2.0\nH = 1.2\ntranslate = [-1.0, -0.6, 0.0]\n', "[0.5, -4.0, 0.0]",
             "[0.0, 0.0, 0.0]"),
    "mobius": ('surface = "mobius"\n', "[0.0, -3.0, 2.5]", "[0.0, 0.0, 0.0]"),
    "cone": ('surface = "cone"\n', "[0.3, -3.0, 1.0]", "[0.0, 0.0, 0.0]"),
}


def view_scene(body: str, eye: str, lookat: str, path: str, size=(320, 240), tessellation='"auto"',
               tolerance=0.5):
    return parse(f'[image]\nwidth = {size[0]}\nheight = {size[1]}\npath = "{path}"\ntolerance = {tolerance}\n'
                 f"[camera]\neye = {eye}\nlookat = {lookat}\nvup = [0.0, 0.0, 1.0]\nnear = 0.1\n"
                 f"[[object]]\n{body}tessellation = {tessellation}\n")


@pytest.mark.parametrize("name", sorted(VIEWS) + sorted(CLOSE_UPS))
def test_the_deferred_grid_is_never_finer_than_the_forward_one(name):
    body, eye, lookat = VIEWS.get(name) if name in VIEWS else CLOSE_UPS[name]
    forward, _ = plan_paths(view_scene(body, eye, lookat, "forward"))
    _, deferred = plan_paths(view_scene(body, eye, lookat, "deferred"))
    (m, n, _, _), (dm, dn, _, error) = forward[0], deferred.grids[0]
    assert deferred.paths == ["deferred"]
    assert (dm + 1) * (dn + 1) <= (m + 1) * (n + 1)
    assert error <= 0.5 * (1 + 1e-9)


@pytest.mark.parametrize("name", sorted(CLOSE_UPS))
def test_a_close_up_needs_fewer_triangles_deferred(name):
    body, eye, lookat = CLOSE_UPS[name]
    forward, _ = plan_paths(view_scene(body, eye, lookat, "forward"))
    _, deferred = plan_paths(view_scene(body, eye, lookat, "deferred"))
    (m, n, _, _), (dm, dn, _, _) = forward[0], deferred.grids[0]
    assert 2 * dm * dn <= 0.75 * (2 * m * n)


def test_the_measured_threshold_is_never_negative():
    assert CROSSOVER_PIXELS_PER_TRIANGLE >= 0.0


def test_the_path_is_decided_on_the_forward_grid_and_planning_is_stable(monkeypatch):
    monkeypatch.setattr(path_choice, "CROSSOVER_PIXELS_PER_TRIANGLE", 2.0)
    monkeypatch.setattr(path_choice, "MIN_DEFERRED_PIXELS", 0)
    body, eye, lookat = CLOSE_UPS["torus"]
    scene = view_scene(body, eye, lookat, "auto", size=(1920, 1080), tolerance=0.05)
    grids, first = plan_paths(scene)
    _, second = plan_paths(scene)
    assert first == second
    m, n = grids[0][:2]
    camera = camera_matrices(scene)
    batch = object_batch(scene.objects, scene.image.normal_transform)
    estimate = pixels_per_triangle(scene.objects[0].shape, batch.model[0], camera, m, n, 1920, 1080)
    assert first.pixels_per_triangle[0] == estimate
    assert first.paths == ["deferred"] and estimate < 2.0
    # The reduced grid has fewer triangles, hence more pixels each, past the threshold:
    # the path stays the one chosen on the forward grid.
    dm, dn = first.grids[0][:2]
    reduced = pixels_per_triangle(scene.objects[0].shape, batch.model[0], camera, dm, dn, 1920, 1080)
    assert dm * dn < m * n and reduced > 2.0


def test_fixed_grids_are_kept():
    body, eye, lookat = CLOSE_UPS["torus"]
    _, choice = plan_paths(view_scene(body, eye, lookat, "deferred", tessellation="[96, 48]"))
    assert choice.paths == ["deferred"] and choice.grids[0][:3] == (96, 48, "fixed")


@pytest.mark.parametrize("views, name", [(CLOSE_UPS, "torus"), (CLOSE_UPS, "cylinder")]
                         + [(VIEWS, name) for name in sorted(VIEWS)])
def test_the_deferred_grid_keeps_the_outline_within_the_tolerance(renderer, views, name):
    """The coverage of the deferred grid against the exact reference's: every pixel
    covered differently lies within the tolerance of the true silhouette. (In the
    close-ups the grid is fewer triangles than forward's; in the other views the
    outline is what sizes it, and the measured deviation comes near the tolerance.)"""
    from vkpipe.reference import trace_scene
    from vkpipe.reference.render import scene_to_rays
    from vkpipe.tools.silhouette import silhouette_deviation

    body, eye, lookat = views[name]
    tolerance = 1.0 if views is CLOSE_UPS else 2.0
    _, deferred = plan_paths(view_scene(body, eye, lookat, "deferred", tolerance=tolerance))
    forward, _ = plan_paths(view_scene(body, eye, lookat, "forward", tolerance=tolerance))
    m, n = deferred.grids[0][:2]
    fewer = (m + 1) * (n + 1) < (forward[0][0] + 1) * (forward[0][1] + 1)
    assert fewer or views is VIEWS
    scene = view_scene(body, eye, lookat, "forward", tessellation=f"[{m}, {n}]", tolerance=tolerance)
    scene = dataclasses.replace(scene, image=dataclasses.replace(scene.image, alpha=True))
    coverage = renderer.render(scene)[..., 3] >= 128
    reference = trace_scene(dataclasses.replace(scene, image=dataclasses.replace(scene.image, alpha=False)), 1)
    cam, _, objects, _ = scene_to_rays(scene)
    worst, mismatched = silhouette_deviation(cam, objects, reference.centre_mask, coverage, max_px=8.0,
                                             step=0.25, refine=7)
    assert mismatched > 0          # the measurement sees the tessellation at all
    assert worst <= tolerance + 0.01, (worst, mismatched)
    if views is VIEWS:
        assert worst >= 0.25 * tolerance      # the outline sized the grid: no great slack


@pytest.mark.parametrize("name", sorted(CLOSE_UPS))
def test_the_interior_of_a_reduced_grid_is_shaded_exactly(renderer, name):
    """The interior is held to INTERIOR_FACTOR tolerances only: the deferred pass's
    refinement along each pixel's ray still lands on the exact surface from there,
    so away from the outline the render matches the exact reference to a level."""
    from vkpipe.compare import silhouette_band, to_uint8
    from vkpipe.reference import trace_scene

    body, eye, lookat = CLOSE_UPS[name]
    forward, _ = plan_paths(view_scene(body, eye, lookat, "forward"))
    _, deferred = plan_paths(view_scene(body, eye, lookat, "deferred"))
    m, n = deferred.grids[0][:2]
    assert (m + 1) * (n + 1) < (forward[0][0] + 1) * (forward[0][1] + 1)
    scene = view_scene(body, eye, lookat, "deferred", tessellation=f"[{m}, {n}]")
    scene = dataclasses.replace(scene, image=dataclasses.replace(scene.image, alpha=True))
    image = renderer.render(scene)
    reference = trace_scene(view_scene(body, eye, lookat, "forward"), 1)
    covered = image[..., 3] >= 128
    interior = (covered & reference.centre_mask & ~silhouette_band(covered | reference.centre_mask)
                & ~silhouette_band(reference.centre_mask))
    diff = np.abs(image[..., :3].astype(int) - to_uint8(reference.centre).astype(int)).max(axis=2)[interior]
    assert interior.sum() > 20_000
    assert diff.max() <= 1 and diff.mean() <= 0.002, (diff.max(), diff.mean())


def test_the_outline_band_follows_the_seams():
    from vkpipe.screen_error import surface_sides
    from vkpipe.shapes import SHAPES

    sides = {name: surface_sides(SHAPES[name]()) for name in ("sphere", "torus", "cylinder", "mobius",
                                                               "flag", "plane")}
    assert sides["sphere"] == ("wrap", None, (False, False, False, False))
    assert sides["torus"] == ("wrap", "wrap", (False, False, False, False))
    assert sides["cylinder"] == ("wrap", None, (False, False, True, True))
    assert sides["mobius"][0] == "flip" and sides["mobius"][2][2:] == (True, True)
    assert sides["flag"] == (None, None, (True, True, True, True))
    assert sides["plane"] == (None, None, (True, True, True, True))
