"""Exact AOVs (vkpipe.aov_exact.refine_layers) against analytic spheres computed here.

The analytic truth is written out in this file (the pinhole camera of the
contract and the ray-sphere quadratic), sharing nothing with vkpipe's
reference: the acceptance check is an EXR depth AOV of a sphere equal to the
analytic view-space depth to 1e-4 relative at every interior pixel.
"""
from __future__ import annotations

import io

import numpy as np
import pytest

from vkpipe.aov_exact import refine_layers
from vkpipe.aovs import AOVS
from vkpipe.scene import parse_scene

SPHERE_SCENE = """
[image]
width = {width}
height = {height}
samples = {samples}
[camera]
eye = [0.4, 0.9, 4.5]
lookat = [0.1, 0.0, 0.0]
fov = 35.0
[[object]]
surface = "sphere"
radius = {radius}
tessellation = {tessellation}
translate = [{tx}, {ty}, {tz}]
cull = "{cull}"
"""


def _scene(width=64, height=48, samples=1, radius=1.1, tessellation="[12, 6]", centre=(0.2, -0.1, 0.3),
           cull="back"):
    return parse_scene(SPHERE_SCENE.format(width=width, height=height, samples=samples, radius=radius,
                                           tessellation=tessellation, tx=centre[0], ty=centre[1], tz=centre[2],
                                           cull=cull))


def _rays(scene, dx: float = 0.0, dy: float = 0.0):
    """The eye, -w and the unit ray directions (H, W, 3) through each pixel's centre moved
    by (dx, dy) pixels, for the contract's pinhole camera."""
    cam, image = scene.camera, scene.image
    eye, lookat, vup = (np.array(x, float) for x in (cam.eye, cam.lookat, cam.vup))
    w = (eye - lookat) / np.linalg.norm(eye - lookat)
    u = np.cross(vup, w)
    u /= np.linalg.norm(u)
    v = np.cross(w, u)
    half = np.tan(np.radians(cam.fov) / 2)
    W, H = image.width, image.height
    x = (2 * (np.arange(W) + 0.5 + dx) / W - 1) * half * W / H
    y = (1 - 2 * (np.arange(H) + 0.5 + dy) / H) * half
    d = -w + x[None, :, None] * u + y[:, None, None] * v
    return eye, -w, d / np.linalg.norm(d, axis=2, keepdims=True)


def _sphere_discriminant(scene, d):
    """b and the discriminant of the ray-sphere quadratic t^2 + 2bt + c for unit rays d."""
    obj = scene.objects[0]
    eye = np.array(scene.camera.eye, float)
    centre, radius = np.array(obj.translate, float), float(obj.params["radius"])
    oc = eye - centre
    b = d @ oc
    return b, b * b - (oc @ oc - radius * radius)


def _inside_by(scene, margin: float) -> np.ndarray:
    """Pixels at least ``margin`` pixels inside the sphere's silhouette: the rays through
    the centre and through 32 points on a circle of that radius around it all hit."""
    inside = _sphere_discriminant(scene, _rays(scene)[2])[1] > 0
    for angle in np.linspace(0, 2 * np.pi, 32, endpoint=False):
        d = _rays(scene, margin * np.cos(angle), margin * np.sin(angle))[2]
        inside &= _sphere_discriminant(scene, d)[1] > 0
    return inside


def _analytic(scene, far_side: bool = False):
    """Per pixel: view depth of the sphere hit (NaN on a miss), the unit normal facing the
    camera, (u, v), and the mask of interior pixels (the pixel and its 8 neighbours hit)."""
    obj = scene.objects[0]
    eye, forward, d = _rays(scene)
    H, W = d.shape[:2]
    centre, radius = np.array(obj.translate, float), float(obj.params["radius"])
    b, disc = _sphere_discriminant(scene, d)
    with np.errstate(invalid="ignore"):
        t = -b + np.sqrt(disc) if far_side else -b - np.sqrt(disc)
    hit = disc > 0
    t = np.where(hit, t, np.nan)
    depth = t * (d @ forward)
    point = eye + t[..., None] * d
    outward = (point - centre) / radius
    normal = -outward if far_side else outward
    local = outward                      # model space: no rotation or scale here
    uu = np.mod(np.arctan2(local[..., 1], local[..., 0]) / (2 * np.pi), 1.0)
    vv = np.arccos(np.clip(local[..., 2], -1, 1)) / np.pi
    padded = np.pad(hit, 1)
    interior = np.ones_like(hit)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            interior &= padded[1 + dy:1 + dy + H, 1 + dx:1 + dx + W]
    return depth, normal, np.stack([uu, vv], axis=2), interior, hit


def _raster_like(scene, rng, far_side=False):
    """Layers as a rasterizer gives them: the analytic hit mask as id, depth and normal
    off by a few per cent, uv off too; and one pixel beyond the silhouette marked covered."""
    depth, normal, uv, interior, hit = _analytic(scene, far_side)
    H, W = hit.shape
    noisy_depth = np.where(hit, depth * (1 + rng.uniform(-0.01, 0.01, hit.shape)), np.inf)
    noisy_normal = np.where(hit[..., None], normal + rng.normal(0, 0.02, normal.shape), 0)
    noisy_uv = np.where(hit[..., None], uv + rng.normal(0, 0.01, uv.shape), 0)
    ids = np.where(hit, 0, -1)
    outside = np.argwhere(~hit)[0]
    ids[tuple(outside)] = 0
    noisy_depth[tuple(outside)] = 4.0
    return {"color": np.zeros((H, W, 3), np.float32), "depth": noisy_depth.astype(np.float32),
            "normal": noisy_normal.astype(np.float32), "id": ids.astype(np.int32),
            "uv": noisy_uv.astype(np.float32)}, outside


@pytest.mark.parametrize("cull, far_side", [("back", False), ("front", True)])
def test_refine_replaces_raster_values_by_the_exact_surface(cull, far_side):
    scene = _scene(cull=cull)
    depth, normal, uv, interior, hit = _analytic(scene, far_side)
    layers, outside = _raster_like(scene, np.random.default_rng(5), far_side)
    before = {name: layers[name].copy() for name in layers}
    refine_layers(scene, layers)
    assert np.abs(layers["depth"][hit] / depth[hit] - 1).max() < 1e-6
    assert np.abs(layers["normal"][hit] - normal[hit]).max() < 1e-5
    seam = np.abs(uv[..., 0] - 0.5) > 0.49               # u wraps at the seam: compare away from it
    assert np.abs(layers["uv"][hit & ~seam] - uv[hit & ~seam]).max() < 1e-5
    # No exact root beside a raster pixel the sphere does not cover: the raster's values stay.
    for name in ("depth", "normal", "uv"):
        assert np.array_equal(layers[name][tuple(outside)], before[name][tuple(outside)])
    assert np.array_equal(layers["id"], before["id"]) and np.array_equal(layers["color"], before["color"])
    assert np.isinf(layers["depth"][~hit & (layers["id"] < 0)]).all()


def test_refine_without_an_id_layer_matches_by_depth():
    scene = _scene()
    depth, normal, _, _, hit = _analytic(scene)
    layers, _ = _raster_like(scene, np.random.default_rng(6))
    del layers["id"], layers["uv"]
    refine_layers(scene, layers)
    assert np.abs(layers["depth"][hit] / depth[hit] - 1).max() < 1e-6
    assert np.abs(layers["normal"][hit] - normal[hit]).max() < 1e-5


def test_refine_on_a_rotated_and_stretched_sphere():
    """An ellipsoid (scale [1.4, 0.6, 0.9], rotated): its analytic depth by the quadric
    in model space, written out here."""
    text = SPHERE_SCENE.format(width=48, height=40, samples=1, radius=1.0, tessellation="[16, 8]",
                               tx=0.1, ty=0.2, tz=-0.3, cull="back")
    scene = parse_scene(text + "scale = [1.4, 0.6, 0.9]\nrotate = { axis = [1.0, 2.0, 0.5], angle = 35.0 }\n")
    cam = scene.camera
    eye, lookat, vup = (np.array(x, float) for x in (cam.eye, cam.lookat, cam.vup))
    w = (eye - lookat) / np.linalg.norm(eye - lookat)
    u = np.cross(vup, w) / np.linalg.norm(np.cross(vup, w))
    v = np.cross(w, u)
    half, W, H = np.tan(np.radians(cam.fov) / 2), 48, 40
    x = (2 * (np.arange(W) + 0.5) / W - 1) * half * W / H
    y = (1 - 2 * (np.arange(H) + 0.5) / H) * half
    d = -w + x[None, :, None] * u + y[:, None, None] * v
    d /= np.linalg.norm(d, axis=2, keepdims=True)
    k = np.array([1.0, 2.0, 0.5]) / np.linalg.norm([1.0, 2.0, 0.5])
    a = np.radians(35.0)
    cross = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    rotation = np.eye(3) + np.sin(a) * cross + (1 - np.cos(a)) * cross @ cross
    inverse = np.diag(1 / np.array([1.4, 0.6, 0.9])) @ rotation.T
    o_model = inverse @ (eye - np.array([0.1, 0.2, -0.3]))
    d_model = d @ inverse.T
    qa, qb, qc = (d_model * d_model).sum(2), 2 * (d_model @ o_model), o_model @ o_model - 1.0
    disc = qb * qb - 4 * qa * qc
    hit = disc > 0
    with np.errstate(invalid="ignore"):
        depth = (-qb - np.sqrt(disc)) / (2 * qa) * (d @ -w)
    rng = np.random.default_rng(11)
    layers = {"depth": np.where(hit, depth * (1 + rng.uniform(-0.02, 0.02, hit.shape)), np.inf).astype(np.float32),
              "id": np.where(hit, 0, -1).astype(np.int32)}
    refine_layers(scene, layers)
    assert hit.sum() > 200
    assert np.abs(layers["depth"][hit] / depth[hit] - 1).max() < 1e-6


def test_a_root_far_beyond_the_raster_depth_is_not_taken():
    """A raster depth far in front of every root (the exact surface is not where the raster
    drew this object): kept."""
    scene = _scene()
    layers, _ = _raster_like(scene, np.random.default_rng(7))
    hit = layers["id"] >= 0
    layers["depth"][hit] = 1.5
    refine_layers(scene, layers)
    assert (layers["depth"][hit] == 1.5).all()


def test_the_visible_root_is_taken_when_the_raster_depth_is_nearer_a_hidden_one():
    """cull = "none": both sides of the sphere are drawn and the near one is visible. A
    raster depth between the two roots, nearer the far one (as a chord-cut sheet gives
    near a silhouette), is refined to the near root, not to the hidden far one."""
    scene = _scene(cull="none")
    near, normal, _, _, hit = _analytic(scene)
    far, *_ = _analytic(scene, far_side=True)
    both = hit & (far - near < 0.5)                 # both roots within the window
    assert both.sum() > 20
    layers = {"depth": np.where(hit, near + 0.6 * (far - near), np.inf).astype(np.float32),
              "normal": np.zeros(hit.shape + (3,), np.float32), "id": np.where(hit, 0, -1).astype(np.int32)}
    refine_layers(scene, layers)
    # Where both roots are in the window the nearest root to the raster depth is the far one:
    # these pixels fail a nearest-root rule; the others need the window to reach the near root.
    assert np.abs(layers["depth"][both] / near[both] - 1).max() < 1e-6
    assert np.abs(layers["depth"][hit] / near[hit] - 1).max() < 1e-6
    assert np.abs(layers["normal"][hit] - normal[hit]).max() < 1e-5


FLAT_TORUS = """
[image]
width = 160
height = 120
[camera]
eye = [0.0, 1.0, 5.0]
[[object]]
surface = "torus"
tessellation = [20, 10]
scale = [1.5, 0.3, 1.0]
rotate = { axis = [1.0, 0.3, 0.0], angle = 70.0 }
"""


def test_a_flattened_torus_takes_the_visible_sheet(renderer):
    """A flattened, tilted torus on a coarse grid: near its inner silhouette the raster
    depth lies nearer the hidden far sheet. Where raster and reference see the torus, the
    refined depth is the reference's first root (the same intersector: this checks which
    root is taken), also on the pixels whose raster depth is nearer another root."""
    from vkpipe.reference.layers import reference_aovs, scene_geometry, surface_hits

    scene = parse_scene(FLAT_TORUS)
    raster = renderer.render_layers(scene, ("depth", "normal", "id", "uv"), exact=False)
    truth = reference_aovs(scene, ("depth", "id"))
    same = (raster["id"] == 0) & (truth["id"] == 0)
    rows, columns = np.nonzero(same)
    cam, objects = scene_geometry(scene)
    roots = surface_hits(cam, objects[0], columns, rows).depth
    nearest = roots[np.arange(rows.size), np.nanargmin(np.abs(roots - raster["depth"][same][:, None]), axis=1)]
    misled = np.abs(nearest / truth["depth"][same] - 1) > 1e-6
    assert misled.sum() >= 5                        # the case is there
    layers = {name: layer.copy() for name, layer in raster.items()}
    refine_layers(scene, layers)
    assert np.abs(layers["depth"][same] / truth["depth"][same] - 1).max() < 1e-6


def test_empty_pixels_inside_the_surface_are_filled_ring_by_ring():
    """A raster whose coverage stops 3 px inside the sphere's outline (as a coarse grid's
    polygon does): those pixels get the exact depth, normal, uv and the object's id; the
    pixels the sphere does not cover stay empty."""
    scene = _scene(width=96, height=72)
    depth, normal, uv, _, hit = _analytic(scene)
    drawn = _inside_by(scene, 3.0)
    layers = {"depth": np.where(drawn, depth, np.inf).astype(np.float32),
              "normal": np.where(drawn[..., None], normal, 0).astype(np.float32),
              "uv": np.where(drawn[..., None], uv, 0).astype(np.float32),
              "id": np.where(drawn, 0, -1).astype(np.int32)}
    gap = hit & ~drawn
    assert gap.sum() > 100
    refine_layers(scene, layers)
    assert (layers["id"][hit] == 0).all() and (layers["id"][~hit] == -1).all()
    assert np.abs(layers["depth"][hit] / depth[hit] - 1).max() < 1e-6
    assert np.isinf(layers["depth"][~hit]).all()
    assert np.abs(layers["normal"][gap] - normal[gap]).max() < 1e-5
    seam = np.abs(uv[..., 0] - 0.5) > 0.49
    assert np.abs(layers["uv"][gap & ~seam] - uv[gap & ~seam]).max() < 1e-5
    none = {name: layer.copy() for name, layer in layers.items()}
    for name, layer in none.items():
        layer[gap] = AOVS[name].empty
    refine_layers(scene, none, rings=1)             # one ring: only the pixels beside the drawn ones
    assert 0 < (none["id"][gap] == 0).sum() < gap.sum()


def test_only_the_layers_present_are_touched():
    scene = _scene()
    layers, _ = _raster_like(scene, np.random.default_rng(8))
    colour_and_id = {"color": layers["color"], "id": layers["id"].copy()}
    refine_layers(scene, colour_and_id)
    assert sorted(colour_and_id) == ["color", "id"]


def _exr_depth(renderer, scene, tmp_path, exact=True):
    import OpenEXR

    from vkpipe.outputs import render_outputs

    if exact:
        files = render_outputs(renderer, scene, tmp_path / "d.exr", ("depth", "normal", "uv"))
        data = files[tmp_path / "d.exr"]
    else:
        from vkpipe.exr import encode_exr

        data = encode_exr(renderer.render_layers(scene, ("depth", "normal", "uv"), exact=False),
                          ("depth", "normal", "uv"))
    channels = OpenEXR.File(io.BytesIO(data), separate_channels=True).channels()
    return {name: channel.pixels for name, channel in channels.items()}


@pytest.mark.parametrize("options", [
    {}, {"samples": 4}, {"tessellation": '"auto"'}, {"radius": 0.6, "centre": (-0.5, 0.3, 1.0)},
    {"width": 320, "height": 240},
])
def test_an_exr_depth_aov_of_a_sphere_is_its_analytic_depth(renderer, tmp_path, options):
    """The acceptance check: 1e-4 relative at every interior pixel (its ray hits the sphere
    at least 1.5 px inside the silhouette), through the EXR file. At 320 x 240 the coarse
    [12, 6] grid's outline lies up to 4 px inside the sphere's: the pixels between are
    filled from the exact surface too."""
    if not hasattr(renderer, "render_layers"):
        pytest.fail("Renderer.render_layers is not there yet")
    scene = _scene(**options)
    depth, normal, uv, _, hit = _analytic(scene)
    interior = _inside_by(scene, 1.5)
    assert interior.sum() > 300
    pixels = _exr_depth(renderer, scene, tmp_path)
    relative = np.abs(pixels["Z"][interior] / depth[interior] - 1)
    assert relative.max() <= 1e-4, relative.max()
    assert np.isinf(pixels["Z"][~hit]).all() or (~hit & np.isfinite(pixels["Z"])).sum() <= hit.sum() * 0.02
    n = np.stack([pixels[f"N.{axis}"] for axis in "XYZ"], axis=2)
    assert np.abs(n[interior] - normal[interior]).max() < 1e-4


def test_the_raster_depth_alone_is_not_that_exact(renderer, tmp_path):
    """The check above can fail: a coarse sphere's raster depth is off by more than 1e-4."""
    if not hasattr(renderer, "render_layers"):
        pytest.fail("Renderer.render_layers is not there yet")
    scene = _scene()
    depth, _, _, interior, _ = _analytic(scene)
    pixels = _exr_depth(renderer, scene, tmp_path, exact=False)
    assert np.abs(pixels["Z"][interior] / depth[interior] - 1).max() > 1e-3


def test_refine_at_a_larger_size():
    """320 x 240 (more rays than one chunk of the reference's): every covered pixel exact."""
    scene = _scene(width=320, height=240)
    depth, _, _, _, hit = _analytic(scene)
    layers, _ = _raster_like(scene, np.random.default_rng(9))
    refine_layers(scene, layers)
    assert np.abs(layers["depth"][hit] / depth[hit] - 1).max() < 1e-6


SURFACES = """
[image]
width = 72
height = 48
[camera]
eye = [0.5, 2.0, 7.0]
fov = 45.0
[[object]]
surface = "torus"
tessellation = [24, 12]
translate = [-1.6, 0.6, 0.0]
rotate = { axis = [1.0, 0.0, 0.0], angle = 60.0 }
[[object]]
surface = "cylinder"
radius = 0.6
tessellation = [16, 4]
translate = [1.6, 0.6, 0.0]
rotate = { axis = [1.0, 0.0, 0.0], angle = 80.0 }
[[object]]
surface = "mobius"
tessellation = [32, 4]
translate = [-1.4, -1.4, 0.0]
[[object]]
surface = "flag"
tessellation = [40, 8]
translate = [0.6, -2.0, 0.0]
scale = [1.0, 1.0, 2.0]
"""


def test_refined_aovs_of_several_surfaces_are_the_references(renderer):
    """Torus, open cylinder, Möbius band, flag (coarse grids, non-square image): where the
    raster and the reference see the same object away from edges, the refined depth and
    normal are the reference's (its own intersector, so this checks which root and which
    pixel ray the refinement takes), while the raster's are visibly off."""
    from vkpipe.reference.layers import reference_aovs

    scene = parse_scene(SURFACES)
    raster = renderer.render_layers(scene, ("depth", "normal", "id"), exact=False)
    refined = renderer.render_layers(scene, ("depth", "normal", "id"))
    truth = reference_aovs(scene, ("depth", "normal", "id"))
    same = (raster["id"] == truth["id"]) & (truth["id"] >= 0)
    padded = np.pad(truth["id"], 1, mode="edge")
    depth = np.where(np.isfinite(truth["depth"]), truth["depth"], 0.0)
    padded_depth = np.pad(depth, 1, mode="edge")
    interior = same.copy()
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            interior &= padded[1 + dy:1 + dy + 48, 1 + dx:1 + dx + 72] == truth["id"]
            interior &= np.abs(padded_depth[1 + dy:1 + dy + 48, 1 + dx:1 + dx + 72] - depth) < 0.02 * depth
    assert set(np.unique(truth["id"][interior])) == {0, 1, 2, 3}
    error = np.abs(refined["depth"][interior] / truth["depth"][interior] - 1)
    assert error.max() < 1e-6, error.max()
    assert np.abs(refined["normal"][interior] - truth["normal"][interior]).max() < 1e-5
    assert np.abs(raster["depth"][interior] / truth["depth"][interior] - 1).max() > 1e-4


TORUS = """
[image]
width = 160
height = 120
[camera]
eye = [0.5, 2.5, 3.5]
fov = 40.0
[[object]]
surface = "torus"
tessellation = [32, 16]
rotate = { axis = [1.0, 0.2, 0.0], angle = 50.0 }
"""


def test_raster_uv_and_refined_uv_are_the_same_parameters(renderer):
    """The uv the vertices carry (the raster's) and the exact surface's (u, v) mean the
    same thing: on a torus they differ by the interpolation between vertices only (u wraps:
    compared modulo 1), not by a swap, scale or offset of the parameters."""
    scene = parse_scene(TORUS)
    raster = renderer.render_layers(scene, ("uv", "id"), exact=False)
    refined = renderer.render_layers(scene, ("uv", "id"))
    both = (raster["id"] == 0) & (refined["id"] == 0)
    assert both.sum() > 2000
    difference = np.abs(raster["uv"][both].astype(np.float64) - refined["uv"][both])
    difference = np.minimum(difference, 1 - difference)         # the seams: u and v are periodic
    assert (np.median(difference, axis=0) < 3e-3).all(), np.median(difference, axis=0)
    assert (np.percentile(difference, 99, axis=0) < 0.02).all()
    spread = refined["uv"][both]
    assert (spread.min(axis=0) < 0.1).all() and (spread.max(axis=0) > 0.9).all()   # the whole square seen
