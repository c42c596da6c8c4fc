"""The reference's layers (vkpipe.reference.layers) and reference_outputs."""
from __future__ import annotations

import dataclasses
import io

import numpy as np
import OpenEXR
import pytest
from PIL import Image

from test_aov_exact import _analytic, _scene
from vkpipe.outputs import reference_outputs
from vkpipe.reference.layers import reference_aovs, reference_colour, reference_layers
from vkpipe.reference.render import render_reference, write_reference_png
from vkpipe.scene import parse_scene

TWO = """
[image]
width = 40
height = 30
[camera]
eye = [0.0, 0.0, 6.0]
fov = 30.0
[[object]]
surface = "sphere"
radius = 1.0
[[object]]
surface = "plane"
width = 6.0
height = 6.0
rotate = {{ axis = [1.0, 0.0, 0.0], angle = 90.0 }}
translate = [0.0, 0.0, {plane_z}]
material = {{ opacity = {opacity} }}
"""


def test_the_aovs_of_a_sphere_are_analytic():
    scene = _scene()
    depth, normal, uv, interior, hit = _analytic(scene)
    aovs = reference_aovs(scene)
    assert aovs["depth"].dtype == np.float32 and aovs["id"].dtype == np.int32
    assert np.array_equal(aovs["id"] >= 0, hit)
    assert np.abs(aovs["depth"][hit] / depth[hit] - 1).max() < 1e-6
    assert np.isinf(aovs["depth"][~hit]).all()
    assert np.abs(aovs["normal"][hit] - normal[hit]).max() < 1e-6
    assert (aovs["normal"][~hit] == 0).all() and (aovs["uv"][~hit] == 0).all()
    seam = np.abs(uv[..., 0] - 0.5) > 0.49
    assert np.abs(aovs["uv"][hit & ~seam] - uv[hit & ~seam]).max() < 1e-6


def test_the_inside_of_a_sphere_seen_through_front_culling_faces_the_camera():
    scene = _scene(cull="front")
    depth, normal, _, _, hit = _analytic(scene, far_side=True)
    aovs = reference_aovs(scene, ("depth", "normal"))
    assert np.abs(aovs["depth"][hit] / depth[hit] - 1).max() < 1e-6
    assert np.abs(aovs["normal"][hit] - normal[hit]).max() < 1e-6


@pytest.mark.parametrize("opacity", [1.0, 0.3])
def test_the_nearest_surface_whatever_its_opacity(opacity):
    """A plane in front of the sphere (z = 2): its id and depth 6 - 2 = 4 everywhere it
    covers, translucent or not; behind the sphere (z = -2) only around it."""
    front = reference_aovs(parse_scene(TWO.format(plane_z=2.0, opacity=opacity)))
    assert (front["id"] == 1).all()
    assert np.allclose(front["depth"], 4.0, rtol=1e-12)
    assert np.allclose(front["normal"], [0.0, 0.0, 1.0], atol=1e-12)     # +y turned to face +z
    behind = reference_aovs(parse_scene(TWO.format(plane_z=-2.0, opacity=opacity)))
    sphere = behind["id"] == 0
    assert sphere.sum() > 50 and (behind["id"][~sphere] == 1).all()
    assert np.allclose(behind["depth"][~sphere], 8.0, rtol=1e-12)
    assert (behind["depth"][sphere] < 6.0).all()


def test_tiles_do_not_change_the_aovs():
    scene = _scene(width=50, height=30)
    whole, tiled = reference_aovs(scene), reference_aovs(scene, tile=16)
    for name in whole:
        assert np.array_equal(whole[name], tiled[name]), name


def test_the_colour_is_the_reference_before_srgb():
    scene = parse_scene(TWO.format(plane_z=-2.0, opacity=1.0))
    assert np.allclose(reference_colour(scene), render_reference(scene), atol=1e-6)
    srgb = parse_scene(TWO.format(plane_z=-2.0, opacity=1.0).replace("[image]", "[image]\nsrgb = true"))
    linear = reference_colour(srgb)
    assert np.allclose(linear, reference_colour(scene))
    assert not np.allclose(render_reference(srgb), linear, atol=1e-3)
    assert sorted(reference_layers(scene, ("id",))) == ["color", "id"]


def test_reference_outputs_png_is_write_reference_pngs_image(tmp_path):
    scene = _scene(width=40, height=30)
    files = reference_outputs(scene, tmp_path / "r.png", ("depth",))
    assert list(files) == [tmp_path / "r.png", tmp_path / "r.depth.exr"]
    write_reference_png(scene, tmp_path / "streamed.png")
    with Image.open(io.BytesIO(files[tmp_path / "r.png"])) as ours, Image.open(tmp_path / "streamed.png") as theirs:
        assert np.array_equal(np.asarray(ours), np.asarray(theirs))
    channels = OpenEXR.File(io.BytesIO(files[tmp_path / "r.depth.exr"]), separate_channels=True).channels()
    depth, *_ , hit = _analytic(scene)
    assert np.abs(channels["Z"].pixels[hit] / depth[hit] - 1).max() < 1e-6
    assert not (tmp_path / "r.depth.exr").exists()


def test_reference_outputs_exr_holds_every_layer(tmp_path):
    scene = _scene(width=24, height=18)
    files = reference_outputs(scene, tmp_path / "r.exr", ("depth", "normal", "id", "uv"), supersample=2)
    channels = OpenEXR.File(io.BytesIO(files[tmp_path / "r.exr"]), separate_channels=True).channels()
    assert sorted(channels) == ["B", "G", "N.X", "N.Y", "N.Z", "R", "Z", "id", "uv.U", "uv.V"]
    colour = np.stack([channels[c].pixels for c in "RGB"], axis=2)
    assert np.allclose(colour, render_reference(scene, 2), atol=1e-6)


def test_reference_outputs_16_bit_png(tmp_path):
    import png

    scene = _scene(width=24, height=18)
    scene = dataclasses.replace(scene, image=dataclasses.replace(scene.image, bits=16, srgb=True))
    files = reference_outputs(scene, tmp_path / "r.png")
    width, height, rows, info = png.Reader(bytes=files[tmp_path / "r.png"]).read()
    decoded = np.vstack([np.asarray(row, np.uint32) for row in rows]).reshape(height, width, 3)
    assert info["bitdepth"] == 16
    # render_reference is sRGB-encoded in float64 already: the same levels, to rounding.
    expected = np.rint(np.clip(render_reference(scene), 0, 1) * 65535)
    assert np.abs(decoded - expected).max() <= 1
