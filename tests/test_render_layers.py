"""Renderer.render_layers: the float colour layer against render(), and the API
(which layers come back, bad names, the exact refinement's hook, errors).

The float colour is the same frame as render()'s drawn into a float target, so
quantised as the 8-bit target would (sRGB-encoded with [image] srgb) it must be
within one level of render()'s bytes, in every transparency mode, with MSAA and
with alpha. The AOVs' geometry is tests/test_aov_pass.py's.
"""
from __future__ import annotations

import dataclasses
import sys
import types
from pathlib import Path

import numpy as np
import pytest

from vkpipe.scene import load_scene

SCENES = Path(__file__).resolve().parent / "scenes"
AOVS = ("depth", "normal", "id", "uv")


def small(name: str, width: int = 64, height: int = 48, **image):
    """A test scene at a small size, with other [image] values replaced."""
    scene = load_scene(SCENES / name)
    return dataclasses.replace(scene, image=dataclasses.replace(scene.image, width=width, height=height, **image))


def srgb_encode(linear: np.ndarray) -> np.ndarray:
    """IEC 61966-2-1, written out here (not the renderer's): linear [0, 1] -> encoded."""
    c = np.clip(linear.astype(np.float64), 0.0, 1.0)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * c ** (1 / 2.4) - 0.055)


def quantised(color: np.ndarray, srgb: bool) -> np.ndarray:
    """What an 8-bit target stores for these linear values (alpha is never encoded)."""
    out = np.clip(color.astype(np.float64), 0.0, 1.0)
    if srgb:
        out[..., :3] = srgb_encode(out[..., :3])
    return np.rint(out * 255.0).astype(np.int64)


CASES = {
    "opaque": ("sphere.toml", {}),
    "sorted": ("transparency.toml", {}),
    "unsorted": ("transparency-unsorted.toml", {}),
    "oit": ("transparency-oit.toml", {}),
    "peel": ("transparency-peel.toml", {}),
    "msaa": ("msaa.toml", {}),
    "msaa-sorted": ("transparency.toml", {"samples": 4}),
    "alpha": ("alpha.toml", {}),
    "alpha-sorted": ("transparency.toml", {"alpha": True}),
    "srgb": ("srgb.toml", {}),
    "srgb-msaa-sorted": ("transparency.toml", {"srgb": True, "samples": 4}),
    "srgb-peel": ("transparency-peel.toml", {"srgb": True}),
    "checker": ("texture-checker.toml", {}),
    "image-texture": ("texture-image.toml", {}),
    "gouraud": ("shading-gouraud.toml", {}),
    "flat": ("shading-flat.toml", {}),
    "npr": ("shading-npr.toml", {}),
    "flag": ("flag.toml", {}),
}


@pytest.mark.parametrize("case", list(CASES))
def test_float_colour_is_render_within_one_level(renderer, case):
    name, image = CASES[case]
    scene = small(name, **image)
    expected = renderer.render(scene).astype(np.int64)
    layers = renderer.render_layers(scene)
    color = layers["color"]
    channels = 4 if scene.image.alpha else 3
    assert set(layers) == {"color"}
    assert color.dtype == np.float32 and color.shape == (48, 64, channels)
    assert np.isfinite(color).all()
    delta = np.abs(quantised(color, scene.image.srgb) - expected)
    # render()'s 8-bit target also rounds what each blend and the MSAA resolve wrote, half a
    # level each, before the next reads it: a pixel under two translucent layers with MSAA
    # may come out two levels off. One level is the rule; two is allowed in 1 value in 1000.
    assert delta.max() <= 2, f"{case}: off by {int(delta.max())} levels"
    assert (delta > 1).mean() <= 1e-3, f"{case}: {int((delta > 1).sum())} values off by 2 levels"
    # Not rounded to 8 bits on the way: many values lie between the levels.
    between = np.abs(color * 255.0 - np.rint(color * 255.0)) > 1e-3
    assert between.mean() > 0.1


ONE_TRANSLUCENT_LAYER = """
[image]
width = 64
height = 48
background = [0.3, 0.4, 0.5]
transparency = "{mode}"
[camera]
eye = [0.0, 0.0, 4.0]
[[light]]
position = [3.0, 2.0, 5.0]
[[object]]
surface = "sphere"
tessellation = [48, 24]
material = {{ kd = [0.7, 0.5, 0.3], opacity = 0.5 }}
"""


@pytest.mark.parametrize("mode", ["peel", "oit"])
def test_one_translucent_layer_is_the_sorted_blend_in_float(renderer, mode):
    """Over one translucent layer (a culled sphere) every mode is the same "over" blend:
    peeling and OIT accumulate at the float target's precision, not in half floats
    (whose 11-bit mantissa is 2.4e-4 off at these values)."""
    from vkpipe.scene import parse_scene

    sorted_color = renderer.render_layers(parse_scene(ONE_TRANSLUCENT_LAYER.format(mode="sorted")))["color"]
    color = renderer.render_layers(parse_scene(ONE_TRANSLUCENT_LAYER.format(mode=mode)))["color"]
    background = np.all(np.abs(sorted_color - np.float32([0.3, 0.4, 0.5])) < 1e-6, axis=-1)
    assert (~background).sum() > 500
    assert np.abs(color.astype(np.float64) - sorted_color).max() <= 2e-6


@pytest.mark.parametrize("direct_readback", [None, False])
def test_a_device_without_blended_rgba32f_renders_in_rgba16f(renderer, monkeypatch, direct_readback):
    """Where RGBA32F cannot be a blended target the float colour comes from RGBA16F (read
    as half floats, in place or copied): the same frame within half-float rounding."""
    import vulkan as vk

    from vkpipe.renderer import Renderer

    with Renderer(validation=True, direct_readback=direct_readback) as fallback:
        real = fallback.device.format_features

        def no_rgba32f_blending(vk_format, tiling_optimal=True):
            features = real(vk_format, tiling_optimal)
            if vk_format == vk.VK_FORMAT_R32G32B32A32_SFLOAT:
                features &= ~vk.VK_FORMAT_FEATURE_COLOR_ATTACHMENT_BLEND_BIT
            return features

        monkeypatch.setattr(fallback.device, "format_features", no_rgba32f_blending)
        for name, image in (("transparency-peel.toml", {}), ("transparency-oit.toml", {"alpha": True}),
                            ("transparency.toml", {"samples": 4})):
            scene = small(name, **image)
            color = fallback.render_layers(scene, ["id"], exact=False)["color"]
            assert fallback.targets.current.color_format == vk.VK_FORMAT_R16G16B16A16_SFLOAT
            assert color.dtype == np.float32
            assert np.array_equal(color.astype(np.float16).astype(np.float32), color), name
            full = renderer.render_layers(scene, ["id"], exact=False)["color"]
            assert np.abs(color - full).max() <= 2e-3, name
            assert np.array_equal(fallback.render(scene), renderer.render(scene)), name
        assert not fallback.validation_messages


def test_alpha_layer_is_coverage(renderer):
    scene = small("alpha.toml")
    color = renderer.render_layers(scene, ["id"], exact=False)
    covered = color["id"] >= 0
    # The torus is opaque: alpha 1 where it is, 0 on the background (away from its edge).
    assert np.all(color["color"][..., 3][covered] > 0.0)
    assert np.all(color["color"][..., 3][~covered] < 1.0)
    assert np.allclose(color["color"][..., 3][_interior(covered)], 1.0)
    assert np.allclose(color["color"][..., 3][_interior(~covered)], 0.0)


def _interior(mask: np.ndarray) -> np.ndarray:
    """Pixels of ``mask`` whose 4-neighbours are all in it."""
    inner = mask.copy()
    inner[1:] &= mask[:-1]
    inner[:-1] &= mask[1:]
    inner[:, 1:] &= mask[:, :-1]
    inner[:, :-1] &= mask[:, 1:]
    return inner


def test_only_the_asked_layers_come_back(renderer):
    scene = small("sphere.toml")
    everything = renderer.render_layers(scene, AOVS, exact=False)
    assert set(everything) == {"color", *AOVS}
    shapes = {"color": (48, 64, 3), "depth": (48, 64), "normal": (48, 64, 3), "id": (48, 64), "uv": (48, 64, 2)}
    dtypes = {"color": np.float32, "depth": np.float32, "normal": np.float32, "id": np.int32, "uv": np.float32}
    for name, array in everything.items():
        assert array.shape == shapes[name] and array.dtype == dtypes[name], name
    for subset in (("id",), ("uv", "depth"), ("normal",)):
        layers = renderer.render_layers(scene, subset, exact=False)
        assert set(layers) == {"color", *subset}
        for name in subset:
            assert np.array_equal(layers[name], everything[name]), name
        assert np.array_equal(layers["color"], everything["color"])
    assert renderer.render_layers(scene, "depth", exact=False).keys() == {"color", "depth"}


def test_an_unknown_aov_is_a_value_error_naming_the_valid_ones(renderer):
    scene = small("sphere.toml")
    before = renderer.render(scene)
    with pytest.raises(ValueError) as error:
        renderer.render_layers(scene, ["depth", "albedo"])
    assert "'albedo'" in str(error.value)
    assert all(name in str(error.value) for name in AOVS)
    assert "\n" not in str(error.value)
    assert np.array_equal(renderer.render(scene), before)


def test_render_is_unchanged_around_render_layers(renderer):
    """The same scene object through render(), render_layers() and render() again:
    the reused frame must not keep the float target's pipelines."""
    for name in ("transparency.toml", "transparency-peel.toml", "msaa.toml"):
        scene = small(name)
        first = renderer.render(scene)
        renderer.render_layers(scene, AOVS, exact=False)
        renderer.render_layers(scene)
        again = renderer.render(scene)
        assert again.dtype == np.uint8 and np.array_equal(first, again), name
        colour = renderer.render_layers(scene)["color"]
        assert np.array_equal(colour, renderer.render_layers(scene, ["id"])["color"]), name


@pytest.mark.parametrize("name", ["transparency.toml", "msaa.toml", "texture-checker.toml"])
def test_alternating_render_and_render_layers_resubmits_both(renderer, name):
    """The same scene through render() and render_layers() in turn: each keeps its own
    target and recording, so once both have run nothing is recorded again, and every
    image is the one each gave first."""
    scene = small(name, width=40, height=30)
    image = renderer.render(scene)
    layers = renderer.render_layers(scene, ["depth", "id"], exact=False)
    renderer.render(scene)
    renderer.render_layers(scene, ["depth", "id"], exact=False)
    before = renderer.recordings
    for _ in range(3):
        assert np.array_equal(renderer.render(scene), image)
        again = renderer.render_layers(scene, ["depth", "id"], exact=False)
        for layer in ("color", "depth", "id"):
            assert np.array_equal(again[layer], layers[layer]), layer
    assert renderer.recordings == before


def test_render_layers_records_once_per_size(renderer):
    """A new size records the frame once (the AOV images made while recording), then the
    frame is resubmitted as recorded, as render()'s is."""
    base = small("sphere.toml")
    for _ in range(2):      # the sphere's mesh warm (its cluster bounds come on its second frame)
        renderer.render(base)
    counts = []
    for width, height in ((37, 23), (37, 23), (37, 23), (29, 19), (29, 19), (29, 19)):
        scene = dataclasses.replace(base, image=dataclasses.replace(base.image, width=width, height=height))
        before = renderer.recordings
        layers = renderer.render_layers(scene, ["depth"], exact=False)
        counts.append(renderer.recordings - before)
        assert layers["depth"].shape == (height, width) and np.isfinite(layers["depth"]).any()
    assert counts == [1, 0, 0, 1, 0, 0]


def test_stats_are_filled(renderer):
    stats: dict = {}
    renderer.render_layers(small("transparency-peel.toml"), ["depth"], exact=False, stats=stats)
    assert stats["draws"] >= 1 and stats["peel_layers_drawn"] >= 1 and stats["objects"]


@pytest.fixture
def fake_exact(monkeypatch):
    """A stand-in vkpipe.aov_exact that records its calls and marks what it touched."""
    calls = []

    def refine_layers(scene, layers):
        calls.append((scene, sorted(layers)))
        if "depth" in layers:
            layers["depth"][...] = 7.0

    module = types.ModuleType("vkpipe.aov_exact")
    module.refine_layers = refine_layers
    monkeypatch.setitem(sys.modules, "vkpipe.aov_exact", module)
    return calls


def test_exact_refines_depth_normal_and_uv_through_aov_exact(renderer, fake_exact):
    """refine_layers is given every AOV (it picks each pixel's object by id and seeds by
    depth); the caller gets what it asked for."""
    scene = small("sphere.toml")
    everything = ["color", *sorted(AOVS)]
    layers = renderer.render_layers(scene, ["depth", "id"])
    assert fake_exact == [(scene, everything)] and set(layers) == {"color", "depth", "id"}
    assert np.all(layers["depth"] == 7.0)
    renderer.render_layers(scene, ["id"])                     # nothing it refines
    renderer.render_layers(scene, ["depth"], exact=False)
    renderer.render_layers(scene)
    assert len(fake_exact) == 1
    assert set(renderer.render_layers(scene, ["uv"])) == {"color", "uv"}
    assert fake_exact[-1] == (scene, everything)


def test_exact_depth_of_a_sphere_alone_is_refined(renderer):
    """Asking for the depth alone still refines it (vkpipe/aov_exact.py): the analytic
    view distance to 1e-4 relative wherever the raster and the sphere agree on a hit."""
    scene = small("sphere.toml", width=48, height=36)
    image, camera = scene.image, scene.camera
    layers = renderer.render_layers(scene, ["depth"])
    assert set(layers) == {"color", "depth"}
    # The camera looks down −z from (0, 0, 4) at the unit sphere; rays with view-axis part 1.
    half = np.tan(np.radians(camera.fov) / 2)
    x = (2 * (np.arange(image.width) + 0.5) / image.width - 1) * half * image.width / image.height
    y = (1 - 2 * (np.arange(image.height) + 0.5) / image.height) * half
    a = 1 + x[None, :] ** 2 + y[:, None] ** 2
    disc = 16 - a * 15                                   # |(0,0,4) + t d|² = 1, d = (x, y, −1)
    analytic = np.where(disc > 0, (4 - np.sqrt(np.maximum(disc, 0))) / a, np.inf)
    interior = disc > 0.05 * 16
    assert interior.sum() > 100
    assert np.allclose(layers["depth"][interior], analytic[interior], rtol=1e-4, atol=0)


def test_without_aov_exact_the_raster_values_stay(renderer, monkeypatch):
    monkeypatch.setitem(sys.modules, "vkpipe.aov_exact", None)      # import fails: ModuleNotFoundError
    scene = small("sphere.toml")
    exact = renderer.render_layers(scene, AOVS)
    raster = renderer.render_layers(scene, AOVS, exact=False)
    for name in AOVS:
        assert np.array_equal(exact[name], raster[name]), name


def test_a_failed_render_layers_leaves_the_renderer_usable(renderer, monkeypatch):
    from vkpipe.vk import aov_targets

    scene = small("transparency.toml", width=40, height=30)      # a new size: new AOV images
    fresh_image = renderer.render(scene)
    real = aov_targets.AovTargets.__init__

    def fail(self, *args, **kwargs):
        raise MemoryError("no memory for the AOV images")

    monkeypatch.setattr(aov_targets.AovTargets, "__init__", fail)
    with pytest.raises(MemoryError):
        renderer.render_layers(scene, ["depth"])
    monkeypatch.setattr(aov_targets.AovTargets, "__init__", real)
    layers = renderer.render_layers(scene, AOVS, exact=False)
    assert np.isfinite(layers["depth"]).any() and (layers["id"] >= 0).any()
    assert np.array_equal(renderer.render(scene), fresh_image)
    second = renderer.render_layers(scene, AOVS, exact=False)
    for name in ("color", *AOVS):
        assert np.array_equal(second[name], layers[name]), name


def test_an_empty_frame_is_background_and_empty_aovs(renderer):
    """Nothing in view: the background colour, and every AOV its empty value."""
    scene = small("sphere.toml")
    away = dataclasses.replace(scene.objects[0], translate=(0.0, 0.0, 40.0))      # behind the camera
    layers = renderer.render_layers(dataclasses.replace(scene, objects=(away,)), AOVS, exact=False)
    assert np.allclose(layers["color"], np.float32(scene.image.background))
    assert np.all(np.isposinf(layers["depth"])) and np.all(layers["id"] == -1)
    assert np.all(layers["normal"] == 0.0) and np.all(layers["uv"] == 0.0)


def test_the_readback_buffer_path_reads_the_same_floats(renderer):
    """A GPU copies the float target to a host buffer (16 bytes a pixel) instead of
    reading it in place as lavapipe does: both give the same values."""
    from vkpipe.renderer import Renderer

    scene = small("transparency-oit.toml")
    in_place = renderer.render_layers(scene, AOVS, exact=False)
    with Renderer(validation=True, direct_readback=False) as copying:
        copied = copying.render_layers(scene, AOVS, exact=False)
        assert not copying.targets.current.direct
        assert copying.render(scene).tobytes() == renderer.render(scene).tobytes()
        assert not copying.validation_messages
    for name in ("color", *AOVS):
        assert np.array_equal(copied[name], in_place[name]), name
