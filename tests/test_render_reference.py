"""Renders against the exact analytic reference (tests/raycast.py).

Tolerances (the first-light issue): mean absolute error over covered pixels,
outside a ±1 px silhouette band, ≤ 1/255; coverage IoU ≥ 0.995; at the
stated tessellation [128, 64].
"""
from __future__ import annotations

import numpy as np
import pytest

import raycast
from vkpipe.scene import scene_from_dict

SIZE = 256
MATERIAL = {"kd": [0.8, 0.3, 0.2], "ks": [0.5, 0.5, 0.5], "ka": [0.2, 0.2, 0.2], "shininess": 50.0}


def _scene(camera: dict, objects: list[dict], lights: list[dict] | None = None, **image):
    data = {"image": {"width": SIZE, "height": SIZE, **image}, "camera": camera, "object": objects}
    if lights is not None:
        data["light"] = lights
    return scene_from_dict(data)


def _ray_camera(camera: dict) -> raycast.RayCamera:
    return raycast.RayCamera(width=SIZE, height=SIZE, **camera)


SPHERE_CAMERA = {"eye": [0.0, 0.0, 4.0], "lookat": [0.0, 0.0, 0.0], "vup": [0.0, 1.0, 0.0],
                 "fov": 40.0, "near": 1.0, "far": 20.0}


def test_phong_sphere_matches_ray_cast(renderer):
    lights = [{"position": [5.0, 5.0, 5.0]}]
    scene = _scene(SPHERE_CAMERA, [{"surface": "sphere", "tessellation": [128, 64], "material": MATERIAL}],
                   lights)
    image = renderer.render(scene)
    ref, mask = raycast.raycast_sphere(_ray_camera(SPHERE_CAMERA), [raycast.RayLight(position=(5, 5, 5))],
                                       raycast.RayMaterial(**MATERIAL))
    result = raycast.compare(image, ref, mask, background=(0, 0, 0))
    assert result["n_compared"] > 10_000
    assert result["mean_abs_error"] <= 1 / 255, result
    assert result["iou"] >= 0.995, result
    # The same check must fail on a visibly faceted sphere, or it proves nothing.
    coarse = renderer.render(_scene(SPHERE_CAMERA, [{"surface": "sphere", "tessellation": [16, 8],
                                                     "material": MATERIAL}], lights))
    assert raycast.compare(coarse, ref, mask, background=(0, 0, 0))["iou"] < 0.995


def test_two_lights_and_directional_light_match_ray_cast(renderer):
    lights = [{"position": [-4.0, 2.0, 3.0], "Le": [0.6, 0.6, 0.9], "La": [0.05, 0.05, 0.05]},
              {"direction": [1.0, 1.0, 0.5], "Le": [0.7, 0.5, 0.3]}]
    scene = _scene(SPHERE_CAMERA, [{"surface": "sphere", "tessellation": [128, 64], "material": MATERIAL}],
                   lights)
    image = renderer.render(scene)
    ray_lights = [raycast.RayLight(position=(-4, 2, 3), Le=(0.6, 0.6, 0.9), La=(0.05, 0.05, 0.05)),
                  raycast.RayLight(direction=(1, 1, 0.5), Le=(0.7, 0.5, 0.3))]
    ref, mask = raycast.raycast_sphere(_ray_camera(SPHERE_CAMERA), ray_lights, raycast.RayMaterial(**MATERIAL))
    result = raycast.compare(image, ref, mask, background=(0, 0, 0))
    assert result["mean_abs_error"] <= 1 / 255, result
    assert result["iou"] >= 0.995, result


FLAG_BEHIND = {"eye": [1.0, 0.6, -3.0], "lookat": [1.0, 0.6, 0.0], "vup": [0.0, 1.0, 0.0],
               "fov": 40.0, "near": 1.0, "far": 20.0}


def test_flag_seen_from_behind_matches_ray_cast(renderer):
    flag = {"surface": "flag", "tessellation": [128, 64], "material": MATERIAL, "cull": "none", "phase": 0.3}
    scene = _scene(FLAG_BEHIND, [flag], [{"position": [2.0, 3.0, -5.0]}])
    image = renderer.render(scene)
    ref, mask = raycast.raycast_flag(_ray_camera(FLAG_BEHIND), [raycast.RayLight(position=(2, 3, -5))],
                                     raycast.RayMaterial(**MATERIAL), phase=0.3)
    result = raycast.compare(image, ref, mask, background=(0, 0, 0))
    assert result["n_compared"] > 5_000
    assert result["mean_abs_error"] <= 1 / 255, result
    assert result["iou"] >= 0.995, result


def test_camera_inside_near_plane_cut_matches_ray_cast(renderer):
    """The near plane cuts the sphere: Vulkan's homogeneous clipper must show the
    interior back side (lit two-sided), never triangles from behind the eye."""
    camera = dict(SPHERE_CAMERA, eye=[0.0, 0.0, 1.6], near=1.2, far=10.0)
    scene = _scene(camera, [{"surface": "sphere", "tessellation": [128, 64], "material": MATERIAL,
                             "cull": "none"}], [{"position": [0.0, 0.0, 1.6]}])
    image = renderer.render(scene)
    ref, mask = raycast.raycast_sphere(_ray_camera(camera), [raycast.RayLight(position=(0, 0, 1.6))],
                                       raycast.RayMaterial(**MATERIAL))
    result = raycast.compare(image, ref, mask, background=(0, 0, 0))
    assert result["mean_abs_error"] <= 2 / 255, result
    assert result["iou"] >= 0.99, result


def test_back_face_culling_removes_exactly_the_back_faces(renderer):
    """On a closed convex surface culling back faces changes nothing visible, and
    culling front faces shows the inside: so the winding is consistent and right."""
    base = {"surface": "sphere", "tessellation": [48, 24], "material": MATERIAL}
    lights = [{"position": [5.0, 5.0, 5.0]}]
    back = renderer.render(_scene(SPHERE_CAMERA, [dict(base, cull="back")], lights))
    none = renderer.render(_scene(SPHERE_CAMERA, [dict(base, cull="none")], lights))
    front = renderer.render(_scene(SPHERE_CAMERA, [dict(base, cull="front")], lights))
    assert np.array_equal(back, none)
    covered = back.max(axis=2) > 0
    assert np.abs(front.astype(int) - back.astype(int))[covered].mean() > 10


@pytest.mark.parametrize("translate, expect", [([1.0, 0.0, 0.0], "right"), ([0.0, 1.0, 0.0], "up")])
def test_image_orientation(renderer, translate, expect):
    obj = {"surface": "sphere", "radius": 0.3, "translate": translate, "tessellation": [32, 16],
           "material": MATERIAL}
    image = renderer.render(_scene(SPHERE_CAMERA, [obj]))
    rows, cols = np.nonzero(image.max(axis=2) > 0)
    if expect == "right":
        assert cols.mean() > SIZE * 0.6 and abs(rows.mean() - SIZE / 2) < 2
    else:  # row 0 is the top of the image
        assert rows.mean() < SIZE * 0.4 and abs(cols.mean() - SIZE / 2) < 2


def test_background_colour_and_alpha(renderer):
    scene = _scene(SPHERE_CAMERA, [{"surface": "sphere", "radius": 0.2, "tessellation": [16, 8]}],
                   background=[0.2, 0.4, 0.6])
    image = renderer.render(scene)
    assert image.shape == (SIZE, SIZE, 3)
    assert tuple(image[0, 0]) == (51, 102, 153)
    rgba = renderer.render(_scene(SPHERE_CAMERA, [{"surface": "sphere", "radius": 0.2,
                                                   "tessellation": [16, 8]}],
                                  background=[0.2, 0.4, 0.6], alpha=True))
    assert rgba.shape == (SIZE, SIZE, 4)
    assert rgba[0, 0, 3] == 0 and rgba[SIZE // 2, SIZE // 2, 3] == 255


def test_renderer_reuses_pipelines_and_meshes(renderer):
    scene = _scene(SPHERE_CAMERA, [{"surface": "sphere", "tessellation": [20, 10]}])
    first = renderer.render(scene)
    pipelines, meshes = len(renderer.pipelines), len(renderer.mesh_cache.meshes)
    second = renderer.render(scene)
    assert np.array_equal(first, second)
    assert (len(renderer.pipelines), len(renderer.mesh_cache.meshes)) == (pipelines, meshes)


def test_mirroring_scale_keeps_culling_right(renderer):
    """A negative determinant flips the winding on screen; the renderer swaps the front face."""
    lights = [{"position": [5.0, 5.0, 5.0]}]
    base = {"surface": "sphere", "tessellation": [64, 32], "material": MATERIAL}
    plain = renderer.render(_scene(SPHERE_CAMERA, [base], lights))
    mirrored = renderer.render(_scene(SPHERE_CAMERA, [dict(base, scale=[-1.0, 1.0, 1.0])], lights))
    covered = plain.max(axis=2) > 0
    assert np.abs(plain.astype(int) - mirrored.astype(int))[covered].mean() < 1.0


@pytest.mark.parametrize("depth, depth_mode", [("d16", "standard"), ("d24", "standard"),
                                               ("d32f", "reversed")])
def test_depth_formats_and_reversed_z_resolve_a_simple_scene_alike(renderer, depth, depth_mode):
    objects = [{"surface": "sphere", "tessellation": [64, 32], "material": MATERIAL},
               {"surface": "sphere", "radius": 0.5, "translate": [0.6, 0.3, 0.9], "tessellation": [32, 16]}]
    reference = renderer.render(_scene(SPHERE_CAMERA, objects))
    image = renderer.render(_scene(SPHERE_CAMERA, objects, depth=depth, depth_mode=depth_mode))
    assert np.abs(reference.astype(int) - image.astype(int)).max() <= 1
    # The small sphere in front must win the depth test (so depth ran at all).
    centre = (SIZE // 2 + int(-0.3 / 3.1 / 0.364 * SIZE / 2), SIZE // 2 + int(0.6 / 3.1 / 0.364 * SIZE / 2))
    assert image[centre][1] > 50   # the second sphere's default material is lit; the first is red


def test_srgb_target_encodes_the_output(renderer):
    objects = [{"surface": "plane", "tessellation": [1, 1],
                "material": {"kd": [0.4, 0.4, 0.4], "ka": [0.0, 0.0, 0.0], "ks": [0.0, 0.0, 0.0]}}]
    camera = {"eye": [0.0, 3.0, 0.0], "vup": [0.0, 0.0, -1.0]}
    lights = [{"direction": [0.0, 1.0, 0.0]}]
    linear = renderer.render(_scene(camera, objects, lights))
    encoded = renderer.render(_scene(camera, objects, lights, srgb=True))
    assert tuple(linear[SIZE // 2, SIZE // 2]) == (102, 102, 102)
    # sRGB encoding of 0.4: 1.055 · 0.4^(1/2.4) − 0.055 = 0.6652 → 169.6 (Vulkan allows ±1 here)
    assert np.abs(encoded[SIZE // 2, SIZE // 2].astype(int) - 170).max() <= 1
