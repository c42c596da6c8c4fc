"""Shading, texturing and compositing against the exact ray-cast reference.

Tolerances: mean absolute error over covered pixels ≤ 1/255 outside a ±1 px
band around the silhouette and, for the two-tone npr shader, around its tone
boundaries (where a sub-pixel shift of a threshold flips whole pixels).
"""
from __future__ import annotations

import numpy as np
import pytest

import raycast
from vkpipe.scene import scene_from_dict

SIZE = 192
CAMERA = {"eye": [0.0, 1.2, 4.0], "lookat": [0.0, 0.0, 0.0], "vup": [0.0, 1.0, 0.0], "fov": 40.0,
          "near": 1.0, "far": 20.0}
LIGHT = [3.0, 4.0, 5.0]
MATERIAL = {"kd": [0.8, 0.3, 0.2], "ks": [0.5, 0.5, 0.5], "ka": [0.2, 0.2, 0.2], "shininess": 50.0}

SURFACES = {
    # surface, params, transform, tessellation
    "sphere": ({}, {}, [128, 64]),
    "torus": ({"R": 1.0, "r": 0.35}, {"rotate": {"axis": [1.0, 0.0, 0.0], "angle": 50.0}}, [192, 96]),
    "cylinder": ({"radius": 0.8, "height": 1.6}, {"rotate": {"axis": [1.0, 0.0, 0.0], "angle": 70.0}},
                 [192, 8]),
}


def render_and_reference(renderer, surface, shading, **material):
    params, transform, tessellation = SURFACES[surface]
    mat = dict(MATERIAL, shading=shading, **material)
    obj = {"surface": surface, "tessellation": tessellation, "material": mat, **params, **transform}
    scene = scene_from_dict({"image": {"width": SIZE, "height": SIZE}, "camera": CAMERA,
                             "light": [{"position": LIGHT}], "object": [obj]})
    image = renderer.render(scene)
    rotate = transform.get("rotate")
    ray_obj = raycast.RayObject(surface, params, material=raycast.RayMaterial(**MATERIAL), shading=shading,
                                rotate=((tuple(rotate["axis"]), rotate["angle"]) if rotate else ((0, 1, 0), 0.0)))
    ref, mask = raycast.raycast_scene(raycast.RayCamera(width=SIZE, height=SIZE, **CAMERA),
                                      [raycast.RayLight(position=tuple(LIGHT))], [ray_obj])
    return image, ref, mask


def discontinuity_band(ref: np.ndarray, jump: float = 0.05) -> np.ndarray:
    """Pixels within 1 px of a jump in the reference image (tone or silhouette edges)."""
    padded = np.pad(ref, ((1, 1), (1, 1), (0, 0)), mode="edge")
    h, w = ref.shape[:2]
    band = np.zeros((h, w), bool)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            band |= np.abs(padded[1 + dy:1 + dy + h, 1 + dx:1 + dx + w] - ref).max(axis=2) > jump
    return band


@pytest.mark.parametrize("surface", sorted(SURFACES))
def test_phong_matches_reference(renderer, surface):
    image, ref, mask = render_and_reference(renderer, surface, "phong")
    result = raycast.compare(image, ref, mask, background=(0, 0, 0))
    assert result["n_compared"] > 3000
    assert result["mean_abs_error"] <= 1 / 255, result
    assert result["iou"] >= 0.99, result


@pytest.mark.parametrize("surface", sorted(SURFACES))
def test_npr_matches_reference(renderer, surface):
    image, ref, mask = render_and_reference(renderer, surface, "npr")
    # Black silhouettes make coverage by colour meaningless: compare inside the
    # reference's mask, away from tone boundaries.
    keep = mask & ~discontinuity_band(ref)
    error = np.abs(image.astype(float) / 255 - ref)[keep]
    assert keep.sum() > 3000
    assert error.mean() <= 1 / 255, error.mean()
    # The three tones are all there (lit, dark, silhouette).
    tones = {tuple(np.round(c, 2)) for c in ref[mask]}
    assert len(tones) >= 3


def checker_scene(interpolation: str, tessellation):
    camera = {"eye": [0.0, 0.35, 3.0], "lookat": [0.0, 0.0, -1.0], "fov": 40.0, "near": 0.5, "far": 30.0}
    material = {"texture": "checker", "checker": [8, 16], "kd": [1.0, 1.0, 1.0], "ka": [0.0, 0.0, 0.0],
                "ks": [0.0, 0.0, 0.0], "interpolation": interpolation}
    obj = {"surface": "plane", "width": 4.0, "height": 12.0, "tessellation": tessellation, "material": material}
    data = {"image": {"width": SIZE, "height": SIZE}, "camera": camera,
            "light": [{"direction": [0.0, 1.0, 0.0], "La": [0.0, 0.0, 0.0]}], "object": [obj]}
    ray_camera = raycast.RayCamera(width=SIZE, height=SIZE, **camera)
    return scene_from_dict(data), ray_camera


def test_checker_at_grazing_angle_matches_analytic(renderer):
    scene, cam = checker_scene("perspective", [2, 2])
    image = renderer.render(scene).astype(float) / 255
    ray_obj = raycast.RayObject("plane", {"width": 4.0, "height": 12.0}, texture=("checker", 8, 16),
                                material=raycast.RayMaterial(kd=(1, 1, 1), ka=(0, 0, 0), ks=(0, 0, 0)))
    ref, mask, uv = raycast.raycast_scene(cam, [raycast.RayLight(direction=(0, 1, 0), La=(0, 0, 0))],
                                          [ray_obj], return_uv=True)
    interior = raycast.checker_interior(raycast.checker_index(uv, 8, 16)) & mask
    assert interior.sum() > 5000
    wrong = (np.abs(image - ref).max(axis=2) > 2 / 255)[interior]
    assert wrong.mean() <= 0.005, wrong.mean()
    # The seed's failure, measured: affine interpolation on a coarse mesh warps the squares.
    affine_scene, _ = checker_scene("affine", [2, 2])
    affine = renderer.render(affine_scene).astype(float) / 255
    affine_wrong = (np.abs(affine - ref).max(axis=2) > 2 / 255)[interior].mean()
    assert affine_wrong > 0.05, affine_wrong


def composite_scene(order, cull_front="back"):
    opaque = {"surface": "sphere", "radius": 0.9, "translate": [0.4, 0.0, -1.5], "tessellation": [128, 64],
              "material": {"kd": [0.2, 0.7, 0.3]}}
    glass = {"surface": "sphere", "radius": 0.8, "translate": [-0.3, 0.0, 0.6], "tessellation": [128, 64],
             "cull": cull_front, "material": {"kd": [0.2, 0.3, 0.9], "opacity": 0.5}}
    objects = [opaque, glass] if order == "opaque first" else [glass, opaque]
    return scene_from_dict({"image": {"width": SIZE, "height": SIZE},
                            "camera": {"eye": [0.0, 0.0, 4.0], "near": 1.0, "far": 20.0},
                            "light": [{"position": LIGHT}], "object": objects})


def composite_reference(cull):
    objects = [raycast.RayObject("sphere", {"radius": 0.9}, translate=(0.4, 0.0, -1.5),
                                 material=raycast.RayMaterial(kd=(0.2, 0.7, 0.3))),
               raycast.RayObject("sphere", {"radius": 0.8}, translate=(-0.3, 0.0, 0.6), opacity=0.5, cull=cull,
                                 material=raycast.RayMaterial(kd=(0.2, 0.3, 0.9)))]
    return raycast.raycast_scene(raycast.RayCamera(eye=(0, 0, 4), width=SIZE, height=SIZE),
                                 [raycast.RayLight(position=tuple(LIGHT))], objects)


@pytest.mark.parametrize("cull", ["back", "none"])
def test_translucent_sphere_over_opaque_matches_composite(renderer, cull):
    ref, mask = composite_reference(cull)
    first = renderer.render(composite_scene("opaque first", cull))
    second = renderer.render(composite_scene("glass first", cull))
    assert np.array_equal(first, second)         # sorting, not file order, decides
    result = raycast.compare(first, ref, mask, background=(0, 0, 0))
    assert result["mean_abs_error"] <= 1 / 255, result
    assert result["iou"] >= 0.99, result


def test_translucent_torus_composites_its_back_and_front(renderer):
    material = dict(MATERIAL, opacity=0.5)
    obj = {"surface": "torus", "R": 1.0, "r": 0.35, "cull": "none", "tessellation": [192, 96],
           "rotate": {"axis": [1.0, 0.0, 0.0], "angle": 20.0}, "material": material}
    camera = {"eye": [0.0, 0.0, 4.0], "near": 1.0, "far": 20.0}
    scene = scene_from_dict({"image": {"width": SIZE, "height": SIZE, "background": [0.1, 0.1, 0.1]},
                             "camera": camera, "light": [{"position": LIGHT}], "object": [obj]})
    image = renderer.render(scene)
    ray_obj = raycast.RayObject("torus", {"R": 1.0, "r": 0.35}, cull="none", opacity=0.5,
                                rotate=((1, 0, 0), 20.0), material=raycast.RayMaterial(**MATERIAL))
    ref, mask = raycast.raycast_scene(raycast.RayCamera(eye=(0, 0, 4), width=SIZE, height=SIZE),
                                      [raycast.RayLight(position=tuple(LIGHT))], [ray_obj],
                                      background=(0.1, 0.1, 0.1))
    result = raycast.compare(image, ref, mask, background=(0.1, 0.1, 0.1))
    # Seen nearly along its axis, every ray crosses one front and one back
    # layer, so back-faces-first is exact here.
    assert result["mean_abs_error"] <= 1 / 255, result
    # Sensitivity: front faces only (culling back) is measurably different.
    front_only = renderer.render(scene_from_dict({"image": {"width": SIZE, "height": SIZE,
                                                            "background": [0.1, 0.1, 0.1]},
                                                  "camera": camera, "light": [{"position": LIGHT}],
                                                  "object": [dict(obj, cull="back")]}))
    assert raycast.compare(front_only, ref, mask, background=(0.1, 0.1, 0.1))["mean_abs_error"] > 4 / 255
