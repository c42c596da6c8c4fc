"""The AOV pass (vkpipe/aov_pass.py): the raster's depth, normal, id and uv
against values computed here from the camera and the surfaces' definitions.

The rays are the pinhole camera's, derived in this file from [camera] (lookAt,
vertical field of view, pixel centres, row 0 at the top), not from the
renderer's matrices. All values are the raster's (exact=False): a tessellated
sphere is held to its chord error, a plane (planar triangles) to float32.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from vkpipe.scene import parse_scene, scene_at

AOVS = ("depth", "normal", "id", "uv")


def pixel_rays(scene):
    """(eye, directions (H, W, 3)): each pixel centre's ray, scaled so its component
    along the viewing axis is 1, so a hit at eye + t·d is at view distance t."""
    camera, image = scene.camera, scene.image
    eye = np.asarray(camera.eye, np.float64)
    forward = np.asarray(camera.lookat, np.float64) - eye
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, np.asarray(camera.vup, np.float64))
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    half = math.tan(math.radians(camera.fov) / 2)
    aspect = image.width / image.height
    x = (2 * (np.arange(image.width) + 0.5) / image.width - 1) * half * aspect
    y = (1 - 2 * (np.arange(image.height) + 0.5) / image.height) * half
    directions = forward + x[None, :, None] * right + y[:, None, None] * up
    return eye, directions


def sphere_hits(eye, directions, centre, radius):
    """The nearest root t of |eye + t d - c| = R (nan: a miss), and the ray's closest
    distance to the centre."""
    oc = eye - np.asarray(centre, np.float64)
    a = np.sum(directions * directions, axis=-1)
    b = np.sum(directions * oc, axis=-1)
    c = float(oc @ oc) - radius ** 2
    disc = b * b - a * c
    t = np.where(disc >= 0, (-b - np.sqrt(np.maximum(disc, 0))) / a, np.nan)
    closest = np.sqrt(np.maximum(c + radius ** 2 - b * b / a, 0.0))
    return t, closest


def grid_sphere_gap(radius: float, m: int, n: int) -> tuple[float, float]:
    """A tessellated sphere's triangles lie inside it, each in a plane at least R·cos ρ from
    the centre, ρ the angular circumradius of a triangle: at most half a cell's diagonal
    (2π/m by π/n). Returns (the largest radial gap R(1 − cos ρ), the inner radius R·cos ρ)."""
    rho = 0.5 * math.hypot(2 * math.pi / m, math.pi / n)
    return radius * (1 - math.cos(rho)), radius * math.cos(rho)


SPHERE = """
[image]
width = 80
height = 60
[camera]
eye = [0.6, 0.8, 3.5]
lookat = [0.1, 0.0, 0.0]
[[light]]
position = [5.0, 5.0, 5.0]
[[object]]
surface = "sphere"
radius = 0.9
translate = [0.2, -0.1, 0.0]
tessellation = [48, 24]
"""


def test_sphere_depth_is_the_analytic_depth_within_the_chord_error(renderer):
    scene = parse_scene(SPHERE)
    layers = renderer.render_layers(scene, ["depth"], exact=False)
    depth = layers["depth"].astype(np.float64)
    eye, d = pixel_rays(scene)
    t, closest = sphere_hits(eye, d, (0.2, -0.1, 0.0), 0.9)
    gap, inner = grid_sphere_gap(0.9, 48, 24)
    # A ray that misses the sphere misses the triangles inside it; one that passes
    # within the inner radius hits them.
    assert np.all(np.isposinf(depth[np.isnan(t)])) and np.isnan(t).sum() > 1000
    assert np.all(np.isfinite(depth[closest < inner - 1e-3]))
    # Where the ray meets the sphere at incidence cos θ ≥ 0.5, the triangles are behind the
    # sphere along the ray by at most gap / cos θ (in view distance: the ray is at least as
    # long as its view-axis part).
    hit = eye + t[..., None] * d
    normal = (hit - np.array([0.2, -0.1, 0.0])) / 0.9
    cos_incidence = -np.sum(normal * d, axis=-1) / np.linalg.norm(d, axis=-1)
    interior = np.isfinite(t) & (cos_incidence >= 0.5)
    assert interior.sum() > 500
    error = depth[interior] - t[interior]
    assert error.min() >= -1e-5 * t[interior].max()
    assert error.max() <= gap / 0.5 + 1e-5 * t[interior].max()
    # and the bound is not loose by orders of magnitude: the facets are there to see
    assert error.max() > gap / 10


def test_sphere_normal_is_the_outward_normal_facing_the_camera(renderer):
    scene = parse_scene(SPHERE)
    layers = renderer.render_layers(scene, ["normal", "depth"], exact=False)
    normal = layers["normal"].astype(np.float64)
    eye, d = pixel_rays(scene)
    t, closest = sphere_hits(eye, d, (0.2, -0.1, 0.0), 0.9)
    covered = np.isfinite(layers["depth"])
    assert np.all(normal[~covered] == 0.0)
    assert np.allclose(np.linalg.norm(normal[covered], axis=-1), 1.0, atol=1e-5)
    _, inner = grid_sphere_gap(0.9, 48, 24)
    inside = closest < inner - 1e-3
    # Toward the eye (at the silhouette an interpolated normal may lean a facet's angle away).
    assert np.all(np.sum(normal[inside] * d[inside], axis=-1) < 0)
    toward = np.sum(normal[covered] * d[covered], axis=-1) / np.linalg.norm(d[covered], axis=-1)
    assert toward.max() < math.sin(2 * math.pi / 48)
    analytic = (eye + t[..., None] * d - np.array([0.2, -0.1, 0.0])) / 0.9
    # Interpolated vertex normals: within about a cell (2π/48) of the true normal.
    cos_error = np.sum(normal[inside] * analytic[inside], axis=-1)
    assert cos_error.min() >= math.cos(2 * math.pi / 48)
    assert np.median(cos_error) > math.cos(0.02)


def test_sphere_uv_is_the_parameters_within_a_cell(renderer):
    """The sphere's (u, v) = (azimuth / 2π, polar angle / π), interpolated across each
    cell: within a cell (1/48, 1/24) of the hit point's, away from the seam and the pole."""
    scene = parse_scene(SPHERE)
    layers = renderer.render_layers(scene, ["uv"], exact=False)
    eye, d = pixel_rays(scene)
    t, closest = sphere_hits(eye, d, (0.2, -0.1, 0.0), 0.9)
    q = (eye + t[..., None] * d - np.array([0.2, -0.1, 0.0])) / 0.9
    u = np.mod(np.arctan2(q[..., 1], q[..., 0]) / (2 * math.pi), 1.0)
    v = np.arccos(np.clip(q[..., 2], -1.0, 1.0)) / math.pi
    _, inner = grid_sphere_gap(0.9, 48, 24)
    away = (closest < inner - 1e-3) & (u > 0.03) & (u < 0.97) & (v > 0.15)
    assert away.sum() > 500
    uv = layers["uv"]
    assert np.abs(uv[..., 0][away] - u[away]).max() < 1 / 48
    assert np.abs(uv[..., 1][away] - v[away]).max() < 1 / 24
    assert np.median(np.abs(uv[..., 0][away] - u[away])) < 0.1 / 48


PLANE = """
[image]
width = 64
height = 48
[camera]
eye = [0.3, {y}, 1.2]
lookat = [0.0, 0.0, 0.0]
vup = [0.0, 0.0, -1.0]
[[light]]
position = [0.0, 5.0, 0.0]
[[object]]
surface = "plane"
width = 2.0
height = 1.6
tessellation = [4, 3]
"""


@pytest.mark.parametrize("side", [1.0, -1.0], ids=["above", "below"])
def test_plane_uv_depth_and_normal_are_exact(renderer, side):
    scene = parse_scene(PLANE.format(y=2.5 * side))
    layers = renderer.render_layers(scene, AOVS, exact=False)
    eye, d = pixel_rays(scene)
    t = -eye[1] / d[..., 1]
    hit = eye + t[..., None] * d
    # The plane: [(u − ½) width, 0, (½ − v) height].
    u, v = hit[..., 0] / 2.0 + 0.5, 0.5 - hit[..., 2] / 1.6
    inside = (u > 0.01) & (u < 0.99) & (v > 0.01) & (v < 0.99)
    outside = (u < -0.01) | (u > 1.01) | (v < -0.01) | (v > 1.01)
    assert inside.sum() > 500 and outside.sum() > 200
    assert np.allclose(layers["uv"][..., 0][inside], u[inside], atol=2e-5)
    assert np.allclose(layers["uv"][..., 1][inside], v[inside], atol=2e-5)
    assert np.allclose(layers["depth"][inside], t[inside], rtol=2e-6)
    assert np.all(layers["normal"][inside] == np.float32([0.0, side, 0.0]))
    assert np.all(layers["id"][inside] == 0)
    assert np.all(layers["id"][outside] == -1) and np.all(np.isposinf(layers["depth"][outside]))
    assert np.all(layers["uv"][outside] == 0.0) and np.all(layers["normal"][outside] == 0.0)


IDS = """
[image]
width = 72
height = 40
[camera]
eye = [0.0, 0.0, 5.0]
[[light]]
position = [5.0, 5.0, 5.0]
[[object]]
surface = "sphere"
radius = 0.8
translate = [-1.1, 0.0, 0.0]
tessellation = [32, 16]
[[object]]
surface = "sphere"
translate = [0.0, 0.0, 40.0]
[[object]]
surface = "torus"
R = 0.7
r = 0.3
translate = [1.1, 0.0, 0.0]
tessellation = [32, 16]
material = { opacity = 0.5 }
"""


def test_id_is_the_index_in_the_scene_and_minus_one_elsewhere(renderer):
    """Object 1 is behind the camera (culled from the plan): the ids are scene indices,
    not draw slots; the translucent torus has its id like any other."""
    scene = parse_scene(IDS)
    ids = renderer.render_layers(scene, ["id"], exact=False)["id"]
    eye, d = pixel_rays(scene)
    t, closest = sphere_hits(eye, d, (-1.1, 0.0, 0.0), 0.8)
    _, inner = grid_sphere_gap(0.8, 32, 16)
    assert np.all(ids[closest < inner - 1e-3] == 0) and (closest < inner - 1e-3).sum() > 200
    assert np.all(ids[np.isfinite(t)] != 2)
    # The torus about the z axis at (1.1, 0, 0), seen along −z: a ring of radii 0.4 to 1.0.
    x = eye[0] + 5.0 * d[..., 0] - 1.1
    y = eye[1] + 5.0 * d[..., 1]
    ring = np.hypot(x, y)
    assert np.all(ids[(ring > 0.45) & (ring < 0.95)] == 2)
    assert np.all(ids[np.isnan(t) & ((ring < 0.35) | (ring > 1.05))] == -1)
    assert set(np.unique(ids)) == {-1, 0, 2}


LAYERED = """
[image]
width = 48
height = 48
transparency = "{mode}"
[camera]
eye = [0.0, 0.0, 5.0]
[[light]]
position = [5.0, 5.0, 5.0]
[[object]]
surface = "sphere"
tessellation = [32, 16]
[[object]]
surface = "plane"
width = 1.0
height = 1.0
rotate = {{ axis = [1.0, 0.0, 0.0], angle = 90.0 }}
translate = [0.0, 0.0, 1.5]
material = {{ opacity = 0.3 }}
"""


@pytest.mark.parametrize("mode", ["sorted", "unsorted", "oit", "peel"])
def test_the_nearest_surface_whatever_its_opacity_in_every_mode(renderer, mode):
    scene = parse_scene(LAYERED.format(mode=mode))
    layers = renderer.render_layers(scene, AOVS, exact=False)
    eye, d = pixel_rays(scene)
    t = (1.5 - eye[2]) / d[..., 2]                     # the plane z = 1.5, facing +z
    hit = eye + t[..., None] * d
    on_plane = (np.abs(hit[..., 0]) < 0.48) & (np.abs(hit[..., 1]) < 0.48)
    assert on_plane.sum() > 100
    assert np.all(layers["id"][on_plane] == 1)
    assert np.allclose(layers["depth"][on_plane], 3.5, rtol=2e-6)
    assert np.allclose(layers["normal"][on_plane], [0.0, 0.0, 1.0], atol=1e-6)
    ts, closest = sphere_hits(eye, d, (0.0, 0.0, 0.0), 1.0)
    behind = (closest < 0.95) & ~((np.abs(hit[..., 0]) < 0.52) & (np.abs(hit[..., 1]) < 0.52))
    assert behind.sum() > 100 and np.all(layers["id"][behind] == 0)
    # the same layers whatever the mode, and the same as an opaque plane's
    opaque = parse_scene(LAYERED.format(mode=mode).replace("opacity = 0.3", "opacity = 1.0"))
    reference = renderer.render_layers(opaque, AOVS, exact=False)
    for name in AOVS:
        assert np.array_equal(layers[name], reference[name]), name


TWO_TRANSLUCENT = """
[image]
width = 48
height = 48
transparency = "{mode}"
[camera]
eye = [0.0, 0.0, 5.0]
[[light]]
position = [5.0, 5.0, 5.0]
[[object]]
surface = "plane"
width = 1.0
height = 1.0
rotate = {{ axis = [1.0, 0.0, 0.0], angle = 90.0 }}
translate = [-0.25, 0.0, 1.5]
material = {{ opacity = 0.4 }}
[[object]]
surface = "plane"
width = 1.0
height = 1.0
rotate = {{ axis = [1.0, 0.0, 0.0], angle = 90.0 }}
translate = [0.25, 0.0, 0.5]
material = {{ opacity = 0.4 }}
"""


@pytest.mark.parametrize("mode", ["sorted", "unsorted", "oit", "peel"])
def test_the_nearer_of_two_translucent_surfaces_drawn_first(renderer, mode):
    """Object 0, the nearer plane (z = 1.5), comes first in the file, so the modes that draw
    in file order without writing depth (unsorted, oit) draw the farther one (z = 0.5) after
    it: the AOVs are still the nearer one's where they overlap."""
    scene = parse_scene(TWO_TRANSLUCENT.format(mode=mode))
    layers = renderer.render_layers(scene, AOVS, exact=False)
    eye, d = pixel_rays(scene)

    def inside(z: float, x0: float, half: float) -> np.ndarray:
        hit = eye + ((z - eye[2]) / d[..., 2])[..., None] * d
        return (np.abs(hit[..., 0] - x0) < half) & (np.abs(hit[..., 1]) < half)

    near, far = inside(1.5, -0.25, 0.48), inside(0.5, 0.25, 0.48)
    overlap, far_only = near & far, far & ~inside(1.5, -0.25, 0.52)
    assert overlap.sum() > 50 and far_only.sum() > 50
    assert np.all(layers["id"][near] == 0) and np.all(layers["id"][far_only] == 1)
    assert np.allclose(layers["depth"][near], 3.5, rtol=2e-6)
    assert np.allclose(layers["depth"][far_only], 4.5, rtol=2e-6)


MATERIALS = """
[image]
width = 32
height = 24
[camera]
eye = [0.0, 0.0, {eye_z}]
[[light]]
position = [3.0, 2.0, 5.0]
[[object]]
surface = "sphere"
tessellation = [24, 12]
material = {{ kd = [{red}, 0.3, 0.2], opacity = {opacity} }}
"""


def test_one_aov_pipeline_for_every_colour_pipeline_of_a_geometry():
    """Materials and lights folded into the colour pipelines, and the translucent pass's
    variant, are nothing the AOV program reads: one AOV pipeline draws them all."""
    from vkpipe.renderer import Renderer

    with Renderer(validation=True) as fresh:
        for index in range(6):
            scene = parse_scene(MATERIALS.format(eye_z=4.0 + 0.1 * index, red=0.1 + 0.1 * index,
                                                 opacity=0.5 if index % 2 else 1.0))
            for _ in range(3):           # values that stay put are folded into the pipelines
                layers = fresh.render_layers(scene, ["id"], exact=False)
                assert (layers["id"] == 0).sum() > 50
        aov = [state for state in fresh.pipelines if state.fragment_shader == "aov.frag"]
        colour = [state for state in fresh.pipelines
                  if state.fragment_shader != "aov.frag" and state.vertex_input]
        assert not fresh.validation_messages
    assert len(colour) >= 4 and len(aov) == 1, (len(colour), len(aov))


def test_msaa_does_not_change_the_aovs(renderer):
    """One sample per pixel centre whatever [image] samples."""
    scene = parse_scene(SPHERE)
    single = renderer.render_layers(scene, AOVS, exact=False)
    msaa = renderer.render_layers(dataclasses.replace(scene, image=dataclasses.replace(scene.image, samples=4)),
                                  AOVS, exact=False)
    for name in AOVS:
        assert np.array_equal(single[name], msaa[name]), name


@pytest.mark.parametrize("depth, mode", [("d16", "standard"), ("d24", "reversed"), ("d32f", "reversed_infinite")])
def test_the_aovs_do_not_depend_on_the_depth_buffer(renderer, depth, mode):
    scene = parse_scene(SPHERE)
    reference = renderer.render_layers(scene, AOVS, exact=False)
    changed = dataclasses.replace(scene, image=dataclasses.replace(scene.image, depth=depth, depth_mode=mode))
    layers = renderer.render_layers(changed, AOVS, exact=False)
    assert np.array_equal(layers["id"], reference["id"])
    covered = reference["id"] >= 0
    assert np.allclose(layers["depth"][covered], reference["depth"][covered], rtol=1e-6)
    assert np.allclose(layers["normal"], reference["normal"], atol=1e-6)
    assert np.allclose(layers["uv"], reference["uv"], atol=1e-6)


QUAD_OBJ = """\
v -1 0 1
v 1 0 1
v 1 0 -1
v -1 0 -1
vt 0 0
vt 1 0
vt 1 1
vt 0 1
f 1/1 2/2 3/3
f 1/1 3/3 4/4
"""


def test_a_mesh_file_gives_its_uv_and_normal(renderer, tmp_path):
    (tmp_path / "quad.obj").write_text(QUAD_OBJ)
    text = PLANE.format(y=2.5).split("[[object]]")[0] + '[[object]]\nsurface = "mesh"\nfile = "quad.obj"\n'
    scene = parse_scene(text, base_dir=str(tmp_path))
    layers = renderer.render_layers(scene, AOVS, exact=False)
    eye, d = pixel_rays(scene)
    t = -eye[1] / d[..., 1]
    hit = eye + t[..., None] * d
    inside = (np.abs(hit[..., 0]) < 0.98) & (np.abs(hit[..., 2]) < 0.98)
    assert inside.sum() > 500
    # The file's (s, t) is (x + 1) / 2, (1 − z) / 2; vkpipe's v is 1 − t (images' rows run down).
    assert np.allclose(layers["uv"][..., 0][inside], (hit[..., 0][inside] + 1) / 2, atol=2e-5)
    assert np.allclose(layers["uv"][..., 1][inside], (1 + hit[..., 2][inside]) / 2, atol=2e-5)
    assert np.allclose(layers["normal"][inside], [0.0, 1.0, 0.0], atol=1e-6)
    assert np.allclose(layers["depth"][inside], t[inside], rtol=2e-6)


ANIMATED = """
[animation]
frames = [0, 4]
[image]
width = 64
height = 48
[camera]
eye = [1.0, 0.6, 3.0]
lookat = [1.0, 0.6, 0.0]
[[light]]
position = [5.0, 5.0, 5.0]
[[object]]
{surface}
tessellation = [40, 20]
cull = "none"
"""
FLAG = 'surface = "flag"\nphase = "0.37 * frame"'
FORMULA = ('surface = "formula"\nr = ["W * u", "H * v", "D * sin(K * u + phase)"]\n'
           'constants = { W = 2.0, H = 1.2, D = 0.1, K = 10.0, phase = "0.37 * frame" }')


@pytest.mark.parametrize("surface, evaluated_on", [(FLAG, "vertex"), (FORMULA, "compute")], ids=["flag", "formula"])
def test_device_evaluated_surfaces_carry_their_uv(renderer, surface, evaluated_on):
    """The flag evaluated in the vertex shader and the animated formula by its generated
    kernel: on each (planar) triangle x = W·u and y = H·v hold exactly, so the point at
    the raster depth along the pixel's ray has the raster (u, v)."""
    from vkpipe.renderer import Renderer

    animation = parse_scene(ANIMATED.format(surface=surface))
    with Renderer(validation=True, surface_evaluation="host") as host:
        for frame in (1, 3):
            scene = scene_at(animation, frame)
            stats: dict = {}
            layers = renderer.render_layers(scene, AOVS, exact=False, stats=stats)
            assert stats["objects"][0]["evaluated_on"] == evaluated_on
            eye, d = pixel_rays(scene)
            covered = layers["id"] == 0
            assert covered.mean() > 0.25 and np.all(layers["id"][~covered] == -1)
            point = eye + layers["depth"][..., None].astype(np.float64) * d
            uv = layers["uv"].astype(np.float64)
            assert np.allclose(point[..., 0][covered], 2.0 * uv[..., 0][covered], atol=2e-4)
            assert np.allclose(point[..., 1][covered], 1.2 * uv[..., 1][covered], atol=2e-4)
            on_host = host.render_layers(scene, AOVS, exact=False)
            same = covered & (on_host["id"] == 0)
            assert (covered != (on_host["id"] == 0)).sum() <= 0.01 * covered.sum()
            assert np.allclose(on_host["depth"][same], layers["depth"][same], rtol=1e-5)
            assert np.allclose(on_host["uv"][same], layers["uv"][same], atol=1e-5)
            assert np.allclose(on_host["normal"][same], layers["normal"][same], atol=1e-4)
        assert not host.validation_messages


GALLERY = """
[image]
width = 48
height = 36
[camera]
eye = [2.4, 1.9, 3.1]
lookat = [0.0, 0.0, 0.0]
fov = 45.0
[[light]]
position = [5.0, 5.0, 5.0]
[[object]]
surface = "{name}"
tessellation = [96, 48]
cull = "none"
"""


@pytest.mark.parametrize("name", ["sphere", "torus", "flag", "plane", "cylinder", "mobius", "cone"])
def test_every_surface_against_its_exact_intersection(renderer, name):
    """Each built-in surface's raster AOVs against the nearest hit of its own exact
    intersector (Surface.reference_hits: roots, normal and (u, v) from the definition,
    not the tessellation): all but the silhouette and seam pixels agree."""
    scene = parse_scene(GALLERY.format(name=name))
    layers = renderer.render_layers(scene, AOVS, exact=False)
    eye, d = pixel_rays(scene)
    length = np.linalg.norm(d, axis=-1)
    rays = (d / length[..., None]).reshape(-1, 3)
    count = len(rays)
    s, normals, uvs = scene.objects[0].shape.reference_hits(
        np.repeat(eye[None], count, axis=0), rays, np.full(count, 1e-6), np.full(count, 100.0))
    first = np.isfinite(s).argmax(axis=1)
    pick = np.arange(count)
    s_near = s[pick, first].reshape(d.shape[:2])
    uv_near = uvs[pick, first].reshape(*d.shape[:2], 2)
    n_near = normals[pick, first].reshape(d.shape)
    n_near = n_near / np.linalg.norm(n_near, axis=-1, keepdims=True)
    n_near *= -np.sign(np.sum(n_near * d, axis=-1, keepdims=True))        # the side the eye sees
    exact_depth = s_near / length                                         # distance along the view axis
    covered = layers["id"] == 0
    both = covered & np.isfinite(exact_depth)
    assert covered.sum() > 100 and both.sum() >= 0.97 * covered.sum()
    assert np.all(np.isposinf(layers["depth"][~covered]))
    depth_ok = np.abs(layers["depth"] - exact_depth) <= 2e-3 * exact_depth
    uv_ok = np.all(np.abs(layers["uv"] - uv_near) < 0.02, axis=-1)
    normal_ok = np.sum(layers["normal"] * n_near, axis=-1) > math.cos(0.1)
    for what, ok in (("depth", depth_ok), ("uv", uv_ok), ("normal", normal_ok)):
        assert ok[both].mean() >= 0.95, f"{name}: {what} agrees at {ok[both].mean():.1%} of the pixels"
