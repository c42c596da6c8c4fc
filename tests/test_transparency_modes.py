"""The scene-selectable fixes for where the seed's methods fail,
against the exact ray-cast reference:

- ``[image] transparency``: sorted (the default), unsorted (the failure),
  weighted blended OIT and depth peeling, on two intersecting translucent
  spheres and a translucent torus that overlaps itself;
- ``[image] depth_mode = "reversed_infinite"``: two planes 1 mm apart at 100 m;
- ``[image] normal_transform``: an ellipsoid lit with M⁻ᵀ (correct) and M (wrong).

Errors are mean absolute errors per channel over pixels covered in both
images, outside a ±1 px band around the reference silhouette
(``raycast.compare``), in 1/255 units. The measured values are recorded as
test properties (``pytest --junitxml``) and printed with ``-s``.
"""
from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pytest

import raycast
from vkpipe import transparency
from vkpipe.errors import SceneError
from vkpipe.passes import Pass
from vkpipe.plan import Planner
from vkpipe.renderer import Renderer
from vkpipe.scene import parse_scene, scene_from_dict
from vkpipe.transparency import Translucency

SIZE = 192
LIGHT = (3.0, 4.0, 5.0)
BACKGROUND = (0.1, 0.1, 0.12)
CAMERA = {"eye": [0.0, 0.6, 4.0], "near": 1.0, "far": 20.0}
SPECULAR = {"ks": (0.5, 0.5, 0.5), "ka": (0.2, 0.2, 0.2), "shininess": 50.0}
MODES = ("sorted", "unsorted", "oit", "peel")

# Two spheres that intersect (so no per-object order is right everywhere), both
# faces drawn: up to four translucent layers per pixel. (params, translate, kd, opacity)
SPHERES = [({"radius": 0.8}, (-0.45, 0.0, 0.0), (0.9, 0.25, 0.2), 0.5),
           ({"radius": 0.8}, (0.45, 0.1, 0.3), (0.2, 0.35, 0.9), 0.6)]
# A torus tilted toward the camera: its far half shows through its near half.
TORUS = ({"R": 1.0, "r": 0.35}, ((1.0, 0.0, 0.0), 60.0), (0.8, 0.5, 0.2), 0.5)


def _objects(name: str, reverse: bool = False) -> tuple[list[dict], list]:
    """The scene's objects for vkpipe and for the reference."""
    if name == "spheres":
        objects = [{"surface": "sphere", **params, "translate": list(t), "cull": "none",
                    "tessellation": [128, 64], "material": dict(SPECULAR, kd=list(kd), opacity=a)}
                   for params, t, kd, a in SPHERES]
        rays = [raycast.RayObject("sphere", params, translate=t, cull="none", opacity=a,
                                  material=raycast.RayMaterial(kd=kd, **SPECULAR))
                for params, t, kd, a in SPHERES]
    else:
        params, (axis, angle), kd, a = TORUS
        objects = [{"surface": "torus", **params, "cull": "none", "tessellation": [192, 96],
                    "rotate": {"axis": list(axis), "angle": angle},
                    "material": dict(SPECULAR, kd=list(kd), opacity=a)}]
        rays = [raycast.RayObject("torus", params, cull="none", opacity=a, rotate=(axis, angle),
                                  material=raycast.RayMaterial(kd=kd, **SPECULAR))]
    if reverse:
        objects.reverse()
    return objects, rays


def scene(name: str, transparency: str, *, reverse: bool = False, **image):
    objects, _ = _objects(name, reverse)
    return scene_from_dict({
        "image": {"width": SIZE, "height": SIZE, "background": list(BACKGROUND), "transparency": transparency,
                  **image},
        "camera": CAMERA, "light": [{"position": list(LIGHT)}], "object": objects})


@functools.lru_cache(maxsize=None)
def reference(name: str):
    _, rays = _objects(name)
    camera = raycast.RayCamera(width=SIZE, height=SIZE, eye=tuple(CAMERA["eye"]), near=CAMERA["near"],
                               far=CAMERA["far"])
    return raycast.raycast_scene(camera, [raycast.RayLight(position=LIGHT)], rays, background=BACKGROUND)


def error_of(image: np.ndarray, name: str) -> dict:
    ref, mask = reference(name)
    result = raycast.compare(image, ref, mask, background=BACKGROUND)
    result["mean_255"] = result["mean_abs_error"] * 255
    return result


@functools.lru_cache(maxsize=None)
def _errors(renderer, name: str) -> dict[str, dict]:
    return {mode: error_of(renderer.render(scene(name, mode)), name) for mode in MODES}


def errors(renderer, name: str, record_property) -> dict[str, float]:
    measured = _errors(renderer, name)
    for mode, result in measured.items():
        record_property(f"{name}_{mode}_mean_error_255", round(result["mean_255"], 3))
    print(f"\n{name}: mean error / 255: "
          + ", ".join(f"{mode} {result['mean_255']:.2f}" for mode, result in measured.items()))
    return {mode: result["mean_255"] for mode, result in measured.items()}


# -- transparency ---------------------------------------------------------------
@pytest.mark.parametrize("name", ["spheres", "torus"])
def test_depth_peeling_matches_the_exact_composite(renderer, name):
    result = _errors(renderer, name)["peel"]
    assert result["n_compared"] > 10000
    assert result["mean_abs_error"] <= 1 / 255, result
    assert result["iou"] >= 0.995, result


@pytest.mark.parametrize("name, bound", [("spheres", 8.0), ("torus", 6.0)])
def test_oit_error_is_reported_and_bounded(renderer, name, bound, record_property):
    # Weighted blended OIT approximates the order with a depth weight: measured
    # 5.3 (spheres) and 3.6 (torus) / 255 on lavapipe; the bounds leave margin.
    measured = errors(renderer, name, record_property)
    assert measured["oit"] <= bound, measured
    assert measured["oit"] > measured["peel"], measured      # an approximation, and it shows
    assert _errors(renderer, name)["oit"]["iou"] >= 0.995


def test_intersecting_spheres_defeat_per_object_sorting(renderer, record_property):
    measured = errors(renderer, "spheres", record_property)
    # Sorting by object cannot order the intersection (measured 3.8 / 255, peel 0.4) ...
    assert measured["sorted"] > measured["peel"] + 2.0, measured
    # ... and not sorting at all is far worse (measured 24 / 255): file order draws the
    # near sphere first, and no back-faces-first pass.
    assert measured["unsorted"] > 3 * measured["sorted"], measured


def test_unsorted_torus_is_worse_than_sorted(renderer, record_property):
    measured = errors(renderer, "torus", record_property)
    # Back faces first is nearly right for one tilted torus (measured 0.8 / 255);
    # one unsorted draw of both faces is not (measured 10.5 / 255).
    assert measured["sorted"] <= 1.5, measured
    assert measured["unsorted"] > 5 * measured["sorted"], measured


def test_peel_is_exact_once_there_are_enough_layers(renderer):
    # Two spheres with both faces have at most four layers: 4 peels are all of them,
    # one fewer drops the farthest layer somewhere.
    eight = renderer.render(scene("spheres", "peel"))
    assert np.array_equal(renderer.render(scene("spheres", "peel", peel_layers=4)), eight)
    three = renderer.render(scene("spheres", "peel", peel_layers=3))
    assert np.abs(three.astype(int) - eight).max(axis=2).astype(bool).sum() > 500
    one = error_of(renderer.render(scene("spheres", "peel", peel_layers=1)), "spheres")
    assert one["mean_255"] > 5, one


@pytest.mark.parametrize("mode", ["oit", "peel"])
def test_order_independent_modes_ignore_file_order(renderer, mode):
    forward = renderer.render(scene("spheres", mode)).astype(int)
    backward = renderer.render(scene("spheres", mode, reverse=True)).astype(int)
    # Peeling picks the nearest fragment by depth test: bit for bit the same. OIT sums
    # in float16, where addition order can move the last bit of a sum.
    assert np.abs(forward - backward).max() <= (0 if mode == "peel" else 1)
    unsorted_forward = renderer.render(scene("spheres", "unsorted")).astype(int)
    unsorted_backward = renderer.render(scene("spheres", "unsorted", reverse=True)).astype(int)
    assert np.abs(unsorted_forward - unsorted_backward).max() > 30      # the order-dependent one


@pytest.mark.parametrize("depth, depth_mode", [("d16", "standard"), ("d24", "standard"),
                                               ("d32f", "reversed"), ("d24", "reversed"),
                                               ("d32f", "reversed_infinite")])
def test_peel_with_every_depth_format_and_direction(renderer, depth, depth_mode):
    # UNORM depth is rounded when stored: the peel allows one step of the format,
    # so a layer is never peeled twice nor skipped.
    image = renderer.render(scene("spheres", "peel", depth=depth, depth_mode=depth_mode))
    result = error_of(image, "spheres")
    assert result["mean_abs_error"] <= 1 / 255, result


@pytest.mark.parametrize("mode", ["unsorted", "oit", "peel"])
def test_without_translucent_objects_every_mode_is_the_sorted_image(renderer, mode):
    data = {"image": {"width": 96, "height": 72, "background": [0.2, 0.1, 0.1], "alpha": True},
            "camera": CAMERA, "object": [{"surface": "torus", "tessellation": [48, 24]}]}
    plain = renderer.render(scene_from_dict(data))
    data["image"]["transparency"] = mode
    assert np.array_equal(renderer.render(scene_from_dict(data)), plain)


@pytest.mark.parametrize("mode", ["oit", "peel"])
def test_one_translucent_layer_with_alpha_and_srgb_matches_sorted(renderer, mode):
    # One sphere seen from the front is one layer: every mode is exact, and the
    # output alpha (α + dst_α·(1 − α)) and the sRGB target behave as in sorted mode.
    for extra in ({"alpha": True}, {"srgb": True}):
        data = {"image": {"width": 96, "height": 96, "background": [0.3, 0.3, 0.3], **extra},
                "camera": CAMERA, "light": [{"position": list(LIGHT)}],
                "object": [{"surface": "torus", "R": 0.8, "tessellation": [48, 24], "translate": [0, 0, -1]},
                           {"surface": "sphere", "radius": 0.7, "tessellation": [64, 32],
                            "material": {"kd": [0.2, 0.4, 0.9], "opacity": 0.4}}]}
        sorted_image = renderer.render(scene_from_dict(data)).astype(int)
        data["image"]["transparency"] = mode
        image = renderer.render(scene_from_dict(data)).astype(int)
        assert image.shape == sorted_image.shape
        assert np.abs(image - sorted_image).max() <= 1, (extra, np.abs(image - sorted_image).max())


@pytest.mark.parametrize("shading", ["phong", "flat", "gouraud", "npr"])
def test_every_shading_program_and_texture_in_the_extra_passes(renderer, shading):
    # One layer again (a front-facing sphere and a plane beside it), textured:
    # each fragment shader's OIT and peel outputs agree with its sorted blend.
    material = {"kd": [0.9, 0.6, 0.3], "opacity": 0.5, "shading": shading, "texture": "checker"}
    data = {"image": {"width": 96, "height": 96, "background": [0.3, 0.3, 0.3]},
            "camera": CAMERA, "light": [{"position": list(LIGHT)}],
            "object": [{"surface": "sphere", "radius": 0.6, "tessellation": [48, 24], "translate": [-0.5, 0, 0],
                        "material": material},
                       {"surface": "plane", "width": 0.8, "height": 0.8, "tessellation": [1, 1],
                        "translate": [0.6, 0, 0], "rotate": {"axis": [1, 0, 0], "angle": 70},
                        "material": material}]}
    sorted_image = renderer.render(scene_from_dict(data)).astype(int)
    for mode in ("oit", "peel"):
        data["image"]["transparency"] = mode
        image = renderer.render(scene_from_dict(data)).astype(int)
        assert np.abs(image - sorted_image).max() <= 1, (mode, np.abs(image - sorted_image).max())


def test_msaa_is_refused_for_single_sample_modes_even_when_built_in_code(renderer):
    base = scene("spheres", "sorted")
    for mode in ("oit", "peel"):
        changed = dataclasses.replace(base, image=dataclasses.replace(base.image, transparency=mode, samples=4))
        with pytest.raises(SceneError, match=f'transparency = "{mode}" is not supported with samples = 4'):
            renderer.render(changed)


# -- reversed-Z with an infinite far plane -----------------------------------------
def two_planes(depth: str, depth_mode: str, gap: float = 0.001, distance: float = 100.0):
    """A red plane at `distance` drawn first, a green one `gap` nearer drawn second:
    every pixel must be green; red shows wherever the depth buffer cannot tell them apart."""
    def plane(z, kd):
        return {"surface": "plane", "width": 4 * distance, "height": 4 * distance, "tessellation": [1, 1],
                "rotate": {"axis": [1.0, 0.0, 0.0], "angle": 90.0}, "translate": [0.0, 0.0, z],
                "material": {"kd": kd, "ks": [0.0, 0.0, 0.0], "ka": [0.0, 0.0, 0.0]}}
    return scene_from_dict({
        "image": {"width": 64, "height": 64, "depth": depth, "depth_mode": depth_mode},
        "camera": {"eye": [0.0, 0.0, 0.0], "lookat": [0.0, 0.0, -1.0], "near": 0.1, "far": 1000.0},
        "light": [{"direction": [0.0, 0.0, 1.0], "La": [0.0, 0.0, 0.0]}],
        "object": [plane(-distance, [1.0, 0.0, 0.0]), plane(-(distance - gap), [0.0, 1.0, 0.0])]})


def wrong_fraction(image: np.ndarray) -> float:
    green = (image[..., 1] > 200) & (image[..., 0] < 10)
    return float(1.0 - green.mean())     # a Python float: pytest-xdist serializes recorded properties


def test_reversed_infinite_resolves_planes_1mm_apart_at_100m(renderer, record_property):
    good = wrong_fraction(renderer.render(two_planes("d32f", "reversed_infinite")))
    bad = wrong_fraction(renderer.render(two_planes("d24", "standard")))
    record_property("reversed_infinite_d32f_wrong", good)
    record_property("standard_d24_wrong", bad)
    assert good == 0.0
    # The same scene with standard d24 (Δz ≈ z²/(near·2²⁴) ≈ 6 mm here) fails: the test is sensitive.
    assert bad > 0.3, bad
    # And the infinite far plane draws what lies beyond `far` (nothing is clipped there).
    beyond = two_planes("d32f", "reversed_infinite", gap=0.05, distance=1500.0)
    assert wrong_fraction(renderer.render(beyond)) == 0.0


# -- normals under non-uniform scaling ----------------------------------------------
def ellipsoid(normal_transform: str):
    scale, rotate = (1.6, 0.7, 1.0), ((0.0, 0.0, 1.0), 30.0)
    data = {"image": {"width": SIZE, "height": SIZE, "normal_transform": normal_transform},
            "camera": {"eye": [0.0, 0.0, 4.5]}, "light": [{"position": list(LIGHT)}],
            "object": [{"surface": "sphere", "tessellation": [128, 64], "scale": list(scale),
                        "rotate": {"axis": list(rotate[0]), "angle": rotate[1]}, "material": SPECULAR}]}
    ray = raycast.RayObject("sphere", {}, scale=scale, rotate=rotate, material=raycast.RayMaterial(**SPECULAR))
    ref, mask = raycast.raycast_scene(raycast.RayCamera(width=SIZE, height=SIZE, eye=(0.0, 0.0, 4.5)),
                                      [raycast.RayLight(position=LIGHT)], [ray])
    return scene_from_dict(data), ref, mask


def test_ellipsoid_normals_need_the_inverse_transpose(renderer, record_property):
    right_scene, ref, mask = ellipsoid("inverse_transpose")
    right = raycast.compare(renderer.render(right_scene), ref, mask, background=(0, 0, 0))
    wrong_scene, _, _ = ellipsoid("model")
    wrong = raycast.compare(renderer.render(wrong_scene), ref, mask, background=(0, 0, 0))
    record_property("ellipsoid_inverse_transpose_mean_error_255", round(right["mean_abs_error"] * 255, 3))
    record_property("ellipsoid_model_mean_error_255", round(wrong["mean_abs_error"] * 255, 3))
    assert right["mean_abs_error"] <= 1 / 255, right
    assert right["iou"] >= 0.99 and wrong["iou"] >= 0.99       # same silhouette: only shading differs
    assert wrong["mean_abs_error"] >= 5 / 255, wrong


class AdditivePass(Pass):
    """A mode defined outside the package: translucent objects add their light,
    which can only brighten what the opaque objects show."""

    def translucent_state(self, state):
        return dataclasses.replace(state, blend="add", depth_write=False)

    def record(self, context, cmd, frame):
        frame.target.begin(cmd, frame.clear_color, frame.clear_depth)
        context.draw(cmd, frame.opaque + frame.translucent)
        frame.target.end_rendering(cmd)

    def recording_key(self, frame):
        return ()        # one pass, nothing beyond the draws: resubmitted as recorded


ADDITIVE = Translucency("additive", AdditivePass)


def parse_scene_error(text: str) -> SceneError:
    with pytest.raises(SceneError) as info:
        parse_scene(text, source="scene.toml")
    return info.value


@pytest.fixture
def additive_mode():
    transparency.register(ADDITIVE)
    yield ADDITIVE
    transparency.unregister(ADDITIVE.name)      # (nothing if the test took it away already)


def test_a_pass_defined_outside_the_package_draws_its_mode(additive_mode):
    """Adding a mode is a Pass subclass and its Translucency, registered
    (docs/architecture.md): the scene file accepts it, the renderer draws it."""
    objects, _ = _objects("spheres")
    backdrop = {"surface": "plane", "width": 8.0, "height": 8.0, "tessellation": [1, 1],
                "rotate": {"axis": [1.0, 0.0, 0.0], "angle": 90.0}, "translate": [0.0, 0.0, -2.0]}
    data = {"image": {"width": 96, "height": 96, "background": list(BACKGROUND)}, "camera": CAMERA,
            "light": [{"position": list(LIGHT)}]}
    opaque_only = scene_from_dict({**data, "object": [backdrop]})
    additive = scene_from_dict({**data, "image": {**data["image"], "transparency": "additive"},
                                "object": [backdrop] + objects})
    assert additive.image.transparency == "additive"
    assert parse_scene('[image]\ntransparency = "additive"\n').image.transparency == "additive"
    listed = parse_scene_error('[image]\ntransparency = "blended"\n').message   # after the built-ins
    assert listed == 'must be one of "sorted", "unsorted", "oit", "peel", "additive", got "blended"'
    with Renderer(validation=True) as renderer:
        base = renderer.render(opaque_only).astype(int)
        image = renderer.render(additive).astype(int)
        recordings = renderer.recordings
        assert np.array_equal(renderer.render(additive), image) and renderer.recordings == recordings
        assert renderer.validation_messages == []
    assert (image >= base).all() and (image > base).any(axis=2).mean() > 0.1


def test_an_unregistered_mode_is_refused_again(additive_mode):
    text = '[image]\ntransparency = "additive"\n'
    loaded = parse_scene(text)
    assert loaded.image.transparency == "additive"
    transparency.unregister("additive")
    with pytest.raises(SceneError) as info:
        parse_scene(text, source="scene.toml")
    unknown = parse_scene_error('[image]\ntransparency = "blended"\n')
    assert str(info.value) == str(unknown).replace("blended", "additive")
    assert info.value.message == 'must be one of "sorted", "unsorted", "oit", "peel", got "additive"'
    assert (info.value.key_path, info.value.line) == ("image.transparency", 2)
    with pytest.raises(SceneError, match='must be one of .*, got "additive"'):
        Planner().plan(loaded)          # a scene loaded before: refused when drawn, not a KeyError
