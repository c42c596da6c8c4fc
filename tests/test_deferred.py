"""The deferred path (vkpipe/deferred.py, ``[image] path = "deferred"``): each eligible
shape against the exact reference, beside forward phong at the same tessellation; the
two paths against each other away from silhouettes over every test scene (depth
formats and modes, culling, textures, lights, sRGB, alpha, transparency); frames that
mix deferred, forward and translucent objects in every transparency mode;
render_layers; MSAA (shaded per sample); resubmission. The validation layer checks every render (conftest)."""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from vkpipe.compare import image_errors
from vkpipe.plan import Planner
from vkpipe.reference import trace_scene
from vkpipe.scene import load_scene, scene_from_dict
from vkpipe.shapes import SHAPES

SIZE = 96
SCENES = Path(__file__).parent / "scenes"
DEFERRED_SHAPES = sorted(name for name, shape in SHAPES.items() if shape.shading_kind)
# Away from silhouettes (two pixels from any change of object) the paths differ by the
# shading error forward's interpolated normals have and deferred's exact ones do not:
# at the test scenes' tessellations at most this many 8-bit levels, in all but
# INTERIOR_OUTLIERS of the pixels (checker square edges and image texels that the
# exact (u, v) puts on the other side of a boundary; the npr silhouette band's edge).
INTERIOR_LEVELS = 7
# Where both paths are exact (a plane) single pixels may round to the other 8-bit level.
ROUNDING = 0.01 / 255
INTERIOR_OUTLIERS = 0.03


def shape_scene(name: str, path: str, grid=(16, 8), shading: str = "phong", **image) -> object:
    """One object of shape ``name`` (its default parameters), turned, seen from above and
    in front at three radii of its bounding sphere."""
    centre, radius = SHAPES[name]().bounding_sphere()
    centre = np.asarray(centre, float)
    eye = centre + np.array([0.4, 0.9, 3.2]) * radius
    return scene_from_dict({
        "image": {"width": SIZE, "height": SIZE, "path": path, "alpha": True, **image},
        "camera": {"eye": eye.tolist(), "lookat": centre.tolist(), "near": 0.1, "far": 100.0},
        "light": [{"position": [3.0, 4.0, 5.0]}],
        "object": [{"surface": name, "tessellation": list(grid), "material": {"shading": shading},
                    "rotate": {"axis": [1.0, 0.3, 0.0], "angle": 25.0}}]})


def render(renderer, scene) -> tuple[np.ndarray, dict]:
    stats: dict = {}
    return renderer.render(scene, stats=stats), stats


def paths(stats: dict) -> list[str]:
    return [o.get("path", "forward") for o in stats["objects"] if o["reason"] != "outside frustum"]


def interior(ids: np.ndarray, margin: int = 2) -> np.ndarray:
    """The pixels whose (2·margin + 1)² neighbourhood shows one object (or none) only."""
    keep = np.ones(ids.shape, bool)
    padded = np.pad(ids, margin, mode="edge")
    height, width = ids.shape
    for dy in range(2 * margin + 1):
        for dx in range(2 * margin + 1):
            keep &= padded[dy:dy + height, dx:dx + width] == ids
    return keep


@pytest.mark.parametrize("shading", ["phong", "npr"])
@pytest.mark.parametrize("name", DEFERRED_SHAPES)
def test_deferred_is_at_least_as_close_to_the_exact_reference_as_forward(renderer, name, shading):
    for grid in ((8, 4), (16, 8)):
        ref = trace_scene(shape_scene(name, "forward", grid, shading), 1)
        found = {}
        for path in ("forward", "deferred"):
            image, stats = render(renderer, shape_scene(name, path, grid, shading))
            assert paths(stats) == [path]
            found[path] = image
        forward, deferred = (image_errors(found[p][..., :3], ref.image[..., :3], found[p][..., 3] >= 128,
                                          ref.coverage > 0, flip=False)["mean_abs"] for p in ("forward", "deferred"))
        # The same triangles cover the same pixels: only the shading differs.
        assert np.array_equal(found["forward"][..., 3], found["deferred"][..., 3])
        assert deferred <= forward + ROUNDING, (grid, forward * 255, deferred * 255)
        if shading == "phong" and name in ("sphere", "torus"):
            # Curved all over, where the normals' interpolation is most of the error: the
            # exact normals remove much of it (the silhouettes' error remains).
            assert deferred < 0.75 * forward, (grid, forward * 255, deferred * 255)


def scene_files() -> list[str]:
    return sorted(p.name for p in SCENES.glob("*.toml"))


# normals-model.toml is the known failure of normals transformed by the model matrix: both
# paths draw it (from the same normal matrix), deferred no closer.
@pytest.mark.parametrize("name", [name for name in scene_files() if name != "normals-model.toml"])
def test_every_test_scene_is_at_least_as_close_to_the_reference_deferred(renderer, name):
    path = SCENES / name
    # With MSAA, against the pixel's average (4 × 4 rays) and by coverage fractions.
    msaa = load_scene(path).image.samples > 1
    ref = trace_scene(load_scene(path, ["image.alpha=true"]), 4 if msaa else 1)
    errors, images = [], []
    for mode in ("forward", "deferred"):
        image = renderer.render(load_scene(path, [f"image.path={mode}", "image.alpha=true"]))
        coverage = (image[..., 3] / 255.0, ref.coverage) if msaa else (image[..., 3] >= 128, ref.coverage > 0)
        errors.append(image_errors(image[..., :3], ref.image[..., :3], *coverage, flip=False)["mean_abs"])
        images.append(image)
    assert errors[1] <= errors[0] + ROUNDING, [e * 255 for e in errors]
    if not load_scene(path).objects[0].material.opacity < 1.0:
        assert np.array_equal(images[0][..., 3], images[1][..., 3])     # the same coverage, MSAA's too


@pytest.mark.parametrize("name", scene_files())
def test_deferred_and_forward_agree_away_from_silhouettes(renderer, name):
    path = SCENES / name
    forward, forward_stats = render(renderer, load_scene(path, ["image.path=forward"]))
    deferred, stats = render(renderer, load_scene(path, ["image.path=deferred"]))
    assert set(paths(forward_stats)) == {"forward"}
    ids = renderer.render_layers(load_scene(path, ["image.path=forward"]), ["id"], exact=False)["id"]
    diff = np.abs(forward.astype(np.int16) - deferred.astype(np.int16)).max(axis=-1)
    inner = interior(ids, margin=3 if load_scene(path).image.samples > 1 else 2)
    assert inner.mean() > 0.5
    assert np.mean(diff[inner] > INTERIOR_LEVELS) <= INTERIOR_OUTLIERS, np.percentile(diff[inner], [50, 99, 100])
    drawn = [o for o in stats["objects"] if o["reason"] != "outside frustum"]
    if "deferred" not in paths(stats):
        assert np.array_equal(forward, deferred)       # nothing eligible: the forward frame as it was
    assert stats["triangles"] == forward_stats["triangles"] and len(drawn) == len(paths(forward_stats))


def _mixed(path: str, transparency: str) -> object:
    """A deferred sphere and torus, a formula surface and a gouraud sphere (forward), and two
    translucent spheres over all of them."""
    return scene_from_dict({
        "image": {"width": 128, "height": 96, "path": path, "transparency": transparency,
                  "background": [0.05, 0.05, 0.08]},
        "camera": {"eye": [0.0, 0.5, 5.0]},
        "light": [{"position": [4.0, 4.0, 5.0]}, {"direction": [-1.0, 0.5, 0.2], "Le": [0.3, 0.3, 0.3]}],
        "object": [
            {"surface": "sphere", "radius": 0.7, "tessellation": [24, 12], "translate": [-1.2, 0.3, -1.0]},
            {"surface": "torus", "tessellation": [32, 12], "translate": [1.0, 0.2, -1.5],
             "material": {"shading": "npr", "kd": [0.2, 0.8, 0.3]}},
            {"surface": "formula", "r": ["3 * u - 1.5", "-1.2", "-2 * v"], "tessellation": [4, 4],
             "material": {"kd": [0.6, 0.6, 0.6]}},
            {"surface": "sphere", "radius": 0.4, "tessellation": [16, 8], "translate": [0.0, -0.5, -0.5],
             "material": {"shading": "gouraud"}},
            {"surface": "sphere", "radius": 0.6, "tessellation": [24, 12], "translate": [-0.6, 0.0, 0.5],
             "material": {"kd": [0.2, 0.4, 0.9], "opacity": 0.5}},
            {"surface": "sphere", "radius": 0.5, "tessellation": [24, 12], "translate": [0.6, -0.1, 1.0],
             "material": {"kd": [0.9, 0.2, 0.2], "opacity": 0.35}, "cull": "none"}]})


@pytest.mark.parametrize("transparency", ["sorted", "unsorted", "oit", "peel"])
def test_mixed_frames_draw_the_forward_and_translucent_objects_over_the_deferred_ones(renderer, transparency):
    forward, _ = render(renderer, _mixed("forward", transparency))
    deferred, stats = render(renderer, _mixed("deferred", transparency))
    assert paths(stats) == ["deferred", "deferred", "forward", "forward", "forward", "forward"]
    ids = renderer.render_layers(_mixed("forward", transparency), ["id"], exact=False)["id"]
    diff = np.abs(forward.astype(np.int16) - deferred.astype(np.int16)).max(axis=-1)
    inner = interior(ids)
    assert np.mean(diff[inner] > INTERIOR_LEVELS) <= INTERIOR_OUTLIERS
    # The forward objects alone (no deferred one behind or in front): the same pixels.
    for index in (2, 3):
        alone = inner & (ids == index)
        assert alone.sum() > 20 and np.abs(forward - deferred.astype(np.int16))[alone].max() <= 1
    # Translucent over deferred: the blend shows the deferred sphere through the blue one.
    over = inner & (ids == 4)
    assert over.sum() > 100 and np.mean(diff[over] > INTERIOR_LEVELS) <= INTERIOR_OUTLIERS


def test_render_layers_draws_the_deferred_objects(renderer):
    names = ["depth", "normal", "id", "uv"]
    forward = renderer.render_layers(_mixed("forward", "sorted"), names, exact=False)
    deferred = renderer.render_layers(_mixed("deferred", "sorted"), names, exact=False)
    for name in names:            # the same geometry, drawn by the AOV pass alike
        assert np.array_equal(forward[name], deferred[name]), name
    assert set(np.unique(deferred["id"]).tolist()) >= {0, 1, 2, 3, 4, 5}
    diff = np.abs(forward["color"] - deferred["color"]).max(axis=-1)
    inner = interior(deferred["id"])
    assert np.mean(diff[inner] > INTERIOR_LEVELS / 255) <= INTERIOR_OUTLIERS
    assert deferred["color"].dtype == np.float32 and np.isfinite(deferred["color"]).all()


def test_each_object_lies_inside_its_screen_rectangle(renderer):
    scene = _mixed("deferred", "sorted")
    plan = Planner().plan(scene)
    assert [item.obj.index for item in plan.deferred] == [0, 1]
    assert not {item.slot for item in plan.deferred} & {item.slot for item in plan.opaque + plan.translucent}
    assert plan.draw_count == 7           # the two-sided translucent sphere is drawn twice
    ids = renderer.render_layers(scene, ["id"], exact=False)["id"]
    for item in plan.deferred:
        rows, cols = np.nonzero(ids == item.obj.index)
        x0, y0, x1, y1 = item.screen_rect
        assert rows.size and x0 <= cols.min() and cols.max() < x1 and y0 <= rows.min() and rows.max() < y1
        assert (x1 - x0) * (y1 - y0) < 0.6 * 128 * 96        # a rectangle, not the screen


def test_only_eligible_objects_go_deferred():
    base = {"surface": "sphere", "tessellation": [8, 4]}
    objects = [base, {**base, "material": {"opacity": 0.5}}, {**base, "material": {"shading": "gouraud"}},
               {**base, "material": {"shading": "flat"}},
               {**base, "material": {"texture": "checker", "interpolation": "affine"}},
               {"surface": "formula", "r": ["u", "v", "0"], "tessellation": [2, 2]},
               {**base, "material": {"shading": "npr", "texture": "checker"}}]
    for path, expected in (("deferred", [0, 6]), ("forward", []), ("auto", None)):
        plan = Planner().plan(scene_from_dict({"image": {"path": path}, "object": objects}))
        deferred = [item.obj.index for item in plan.deferred]
        if expected is not None:
            assert deferred == expected, path
        assert set(deferred) <= {0, 6}
        for item in plan.items:
            kind = item.specialization[-1]       # SURFACE_KIND, the last constant
            assert (kind != 0) == (item.deferred_program is not None)


@pytest.mark.parametrize("transparency", ["sorted", "unsorted"])
def test_msaa_shades_each_sample_and_auto_stays_forward(renderer, transparency):
    """Per-sample shading: the same coverage as forward's MSAA, closer to the pixel's average
    of the exact surface; the MSAA frame's forward and translucent draws go on top."""
    for name in ("sphere", "torus"):
        scene = shape_scene(name, "deferred", (16, 8), samples=4)
        ref = trace_scene(scene, 4)
        deferred, stats = render(renderer, scene)
        assert paths(stats) == ["deferred"]
        forward, _ = render(renderer, shape_scene(name, "forward", (16, 8), samples=4))
        assert np.array_equal(forward[..., 3], deferred[..., 3])
        found = [image_errors(image[..., :3], ref.image[..., :3], image[..., 3] / 255.0, ref.coverage,
                              flip=False)["mean_abs"] for image in (forward, deferred)]
        assert found[1] < found[0], [e * 255 for e in found]
    _, stats = render(renderer, shape_scene("sphere", "auto", samples=4))
    assert paths(stats) == ["forward"]
    mixed = [with_samples(_mixed(path, transparency)) for path in ("forward", "deferred")]
    forward, deferred = (renderer.render(scene) for scene in mixed)
    ids = renderer.render_layers(mixed[0], ["id"], exact=False)["id"]
    diff = np.abs(forward.astype(np.int16) - deferred.astype(np.int16)).max(axis=-1)
    inner = interior(ids, margin=3)
    assert np.mean(diff[inner] > INTERIOR_LEVELS) <= INTERIOR_OUTLIERS
    assert np.abs(forward - deferred.astype(np.int16))[inner & (ids == 2)].max() <= 1


def with_samples(scene, samples: int = 4):
    return dataclasses.replace(scene, image=dataclasses.replace(scene.image, samples=samples))


def test_a_steady_deferred_frame_is_resubmitted(renderer):
    scene = _mixed("deferred", "sorted")       # (oit and peel re-record every frame, forward or not)
    images = [renderer.render(scene) for _ in range(3)]       # cluster bounds are made on the second
    count = renderer.recordings
    again = renderer.render(scene)
    assert renderer.recordings == count and np.array_equal(again, images[-1])
    layers = renderer.render_layers(scene, ["id"], exact=False)
    count = renderer.recordings
    assert np.array_equal(renderer.render_layers(scene, ["id"], exact=False)["id"], layers["id"])
    assert renderer.recordings == count
    # A forward frame of the same objects is another recording, and right.
    forward = renderer.render(_mixed("forward", "sorted"))
    assert renderer.recordings > count and not np.array_equal(forward, again)


def test_the_device_evaluated_flag_and_a_new_size(renderer):
    """VERTEX_FROM_FLAG: the G-buffer pass evaluates the flag in the vertex shader, the shading
    pass at the pixel; a second size makes a second G-buffer."""
    for size in (SIZE, 64):
        scene = shape_scene("flag", "deferred", (32, 16), width=size, height=size)
        image, stats = render(renderer, scene)
        assert stats["objects"][0]["evaluated_on"] == "vertex" and paths(stats) == ["deferred"]
        forward, _ = render(renderer, shape_scene("flag", "forward", (32, 16), width=size, height=size))
        assert np.array_equal(image[..., 3], forward[..., 3])
        assert np.abs(image.astype(np.int16) - forward).max() <= INTERIOR_LEVELS


def test_an_orbiting_camera_keeps_the_deferred_recording():
    """The rectangles move with the camera; they are object data (deferred.vert), so once
    constant folding has stopped compiling the moving eye into new pipelines the commands
    are recorded no more, and each frame is drawn where it should be (same coverage as
    forward)."""
    from vkpipe.folding import FOLD_LIMIT
    from vkpipe.renderer import Renderer

    def scene(angle: float, path: str):
        eye = [6.0 * np.sin(angle), 1.5, 6.0 * np.cos(angle)]
        return scene_from_dict({
            "image": {"width": 96, "height": 72, "path": path, "alpha": True},
            "camera": {"eye": eye, "lookat": [0.0, 0.0, 0.0]},
            "light": [{"position": [3.0, 4.0, 5.0]}],
            "object": [{"surface": "torus", "tessellation": [48, 24]},
                       {"surface": "sphere", "radius": 0.8, "tessellation": [32, 16], "translate": [2.0, 0.0, 0.0]}]})

    recordings = []
    with Renderer(validation=True) as fresh, Renderer(validation=True) as forward:
        for k in range(FOLD_LIMIT + 6):
            image = fresh.render(scene(0.4 * k, "deferred"))
            recordings.append(fresh.recordings)
            assert np.array_equal(image[..., 3], forward.render(scene(0.4 * k, "forward"))[..., 3]), k
        assert not fresh.validation_messages
    assert len(set(recordings[FOLD_LIMIT + 2:])) == 1, recordings


def test_past_the_stencil_references_objects_are_drawn_forward(renderer):
    """The stencil tells MAX_DEFERRED objects apart: MAX_DEFERRED + 3 eligible spheres, the
    first MAX_DEFERRED deferred, each shaded as its own (forward's image away from the
    silhouettes)."""
    from vkpipe.path_choice import MAX_DEFERRED
    count = MAX_DEFERRED + 3

    def scene(path: str):
        spheres = [{"surface": "sphere", "radius": 0.085, "tessellation": [24, 12],
                    "translate": [-2.3 + 0.2 * (k % 23), -1.3 + 0.2 * (k // 23), 0.0],
                    # neighbours far apart in colour: a wrong reference shows
                    "material": {"kd": [0.9 if k % 2 else 0.1, 0.9 if (k // 23) % 2 else 0.1, 0.5]}}
                   for k in range(count)]
        return scene_from_dict({"image": {"width": 320, "height": 240, "path": path},
                                "camera": {"eye": [0.0, 0.0, 6.0]}, "light": [{"position": [3.0, 4.0, 5.0]}],
                                "object": spheres})

    deferred, stats = render(renderer, scene("deferred"))
    assert paths(stats) == ["deferred"] * MAX_DEFERRED + ["forward"] * (count - MAX_DEFERRED)
    forward, _ = render(renderer, scene("forward"))
    ids = renderer.render_layers(scene("forward"), ["id"], exact=False)["id"]
    inner = interior(ids, margin=1) & (ids >= 0)
    diff = np.abs(forward.astype(np.int16) - deferred.astype(np.int16)).max(axis=-1)
    assert inner.sum() > 300 and np.mean(diff[inner] > INTERIOR_LEVELS) <= INTERIOR_OUTLIERS


def test_forward_and_deferred_frames_alternate_on_one_renderer(renderer):
    """The deferred frame's depth has a stencil, the forward one's not: alternating them
    keeps both targets, and the depth's sampling set follows the image it was made for."""
    scenes = [_mixed(path, "sorted") for path in ("forward", "deferred")]
    first = [renderer.render(scene) for scene in scenes]
    for _ in range(3):
        for scene, image in zip(scenes, first):
            assert np.array_equal(renderer.render(scene), image)
