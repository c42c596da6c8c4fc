"""Shading models, textures and MSAA, each against an independent computation; the models' definitions.

- gouraud: per-vertex colours computed here in numpy from the analytic sphere,
  interpolated with the perspective-correct barycentrics of a ray–triangle
  cast (tests/meshcast.py): mean abs error ≤ 1/255.
- flat: one colour per triangle (directional light, no specular), neighbours differ.
- MSAA: edge pixels take intermediate values, interior pixels match 1x within 1/255.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

import meshcast
import raycast
from vkpipe.errors import SceneError
from vkpipe.reference.shade import SHADERS, shader_for
from vkpipe.scene import Material, scene_from_dict
from vkpipe.shaders import spirv_names
from vkpipe.shading import MODELS, ShadingModel, register, unregister

ROOT = Path(__file__).resolve().parent.parent

SIZE = 160
CAMERA = {"eye": [0.0, 0.0, 4.0], "lookat": [0.0, 0.0, 0.0], "vup": [0.0, 1.0, 0.0], "fov": 40.0,
          "near": 1.0, "far": 20.0}
KD, KS, KA, SHININESS = np.array([0.8, 0.3, 0.2]), np.array([0.5, 0.5, 0.5]), np.array([0.2, 0.2, 0.2]), 50.0
LIGHT, LE, LA = np.array([5.0, 5.0, 5.0]), np.ones(3), np.full(3, 0.1)


def scene(objects, lights=None, size=SIZE, **image):
    return scene_from_dict({"image": {"width": size, "height": size, **image}, "camera": CAMERA,
                            "light": lights or [{"position": LIGHT.tolist()}], "object": objects})


def sphere(shading: str, m: int, n: int, **extra) -> dict:
    material = {"shading": shading, "kd": KD.tolist(), "ks": KS.tolist(), "ka": KA.tolist(),
                "shininess": SHININESS, **extra.pop("material", {})}
    return {"surface": "sphere", "tessellation": [m, n], "material": material, **extra}


def vertex_colours(points: np.ndarray, normals: np.ndarray, eye: np.ndarray) -> np.ndarray:
    """The contract's formula at each vertex (written out again, on purpose)."""
    to_light = LIGHT - points
    to_light /= np.linalg.norm(to_light, axis=1, keepdims=True)
    to_eye = eye - points
    to_eye /= np.linalg.norm(to_eye, axis=1, keepdims=True)
    half = to_light + to_eye
    half /= np.linalg.norm(half, axis=1, keepdims=True)
    diffuse = np.maximum((normals * to_light).sum(1), 0.0)[:, None]
    specular = np.maximum((normals * half).sum(1), 0.0)[:, None] ** SHININESS
    return KA * LA + (KD * diffuse + KS * specular) * LE


def test_gouraud_matches_interpolated_vertex_colours(renderer):
    m, n = 24, 12
    image = renderer.render(scene([sphere("gouraud", m, n)])).astype(np.float64) / 255
    points, faces = meshcast.uv_sphere(1.0, m, n)
    normals = points / np.linalg.norm(points, axis=1, keepdims=True)
    colours = vertex_colours(points, normals, np.array(CAMERA["eye"]))
    cam = raycast.RayCamera(width=SIZE, height=SIZE, **CAMERA)
    tri, bary = meshcast.cast(cam, points[faces])
    covered = tri >= 0
    expected = np.clip(np.einsum("hwk,hwkc->hwc", bary, colours[faces[np.maximum(tri, 0)]]), 0, 1)
    # Pixels whose 3x3 neighbourhood hits one mesh or the background only: no silhouette.
    padded = np.pad(covered, 1, mode="edge")
    interior = np.all([padded[1 + dy:1 + dy + SIZE, 1 + dx:1 + dx + SIZE] for dy in (-1, 0, 1)
                       for dx in (-1, 0, 1)], axis=0)
    error = np.abs(image - expected)[interior]
    assert interior.sum() > 5000
    assert error.mean() <= 1 / 255, error.mean()
    # Sensitivity: Phong on the same mesh is far from the Gouraud expectation.
    phong = renderer.render(scene([sphere("phong", m, n)])).astype(np.float64) / 255
    assert np.abs(phong - expected)[interior].mean() > 2 / 255


def test_gouraud_loses_a_highlight_that_phong_keeps(renderer):
    # Rotated so the highlight falls between vertices of a coarse mesh.
    coarse = dict(rotate={"axis": [1.0, 0.0, 0.0], "angle": 112.5}, material={"shininess": 200.0})
    lights = [{"position": [0.0, 0.0, 4.0]}]
    phong = renderer.render(scene([sphere("phong", 8, 4, **coarse)], lights)).astype(float) / 255
    gouraud = renderer.render(scene([sphere("gouraud", 8, 4, **coarse)], lights)).astype(float) / 255
    green = 1  # red saturates at 1 in both
    assert phong[..., green].max() - gouraud[..., green].max() > 0.2


def test_flat_shading_is_one_colour_per_triangle(renderer):
    m, n = 12, 6
    lights = [{"direction": [0.3, 0.5, 1.0]}]
    image = renderer.render(scene([sphere("flat", m, n, material={"ks": [0.0, 0.0, 0.0]})], lights)).astype(int)
    points, faces = meshcast.uv_sphere(1.0, m, n)
    tri, _ = meshcast.cast(raycast.RayCamera(width=SIZE, height=SIZE, **CAMERA), points[faces])
    padded = np.pad(tri, 1, mode="edge")
    inside = np.all([padded[1 + dy:1 + dy + SIZE, 1 + dx:1 + dx + SIZE] == tri
                     for dy in (-1, 0, 1) for dx in (-1, 0, 1)], axis=0) & (tri >= 0)
    means = {}
    for index in np.unique(tri[inside]):
        pixels = image[inside & (tri == index)]
        assert np.ptp(pixels, axis=0).max() <= 1, (index, np.ptp(pixels, axis=0))
        means[index] = pixels.mean(axis=0)
    assert len(means) > 25
    # The two triangles of a latitude-longitude quad are coplanar (an isosceles
    # trapezoid), so compare triangles of quads that are neighbours along u.
    quads = {}
    for index, colour in means.items():
        quads.setdefault(index % (m * n), colour)
    pairs = [(q, q + n) for q in quads if q + n in quads]   # quad (i, j) -> (i + 1, j)
    differing = [np.abs(quads[a] - quads[b]).max() > 1 for a, b in pairs]
    # (a few pairs are lit alike by symmetry, or both unlit)
    assert len(pairs) > 5 and sum(differing) >= 0.75 * len(pairs), (len(pairs), differing)


def test_msaa_smooths_edges_and_keeps_the_interior(renderer):
    objects = [sphere("phong", 64, 32)]
    single = renderer.render(scene(objects)).astype(int)
    multi = renderer.render(scene(objects, samples=4)).astype(int)
    covered = single.max(axis=2) > 0
    padded = np.pad(covered, 2, mode="edge")
    interior = np.all([padded[2 + dy:2 + dy + SIZE, 2 + dx:2 + dx + SIZE] for dy in range(-2, 3)
                       for dx in range(-2, 3)], axis=0)
    assert np.abs(single - multi)[interior].max() <= 1
    edge = covered & ~interior
    # Partly covered pixels get values between the background and the surface.
    partial = (multi.max(axis=2) > 0) & (multi.max(axis=2) < single.max(axis=2)) & edge
    assert partial.sum() > 50
    levels_1x = np.unique(single[edge].max(axis=1)).size
    assert np.unique(multi[edge].max(axis=1)).size > levels_1x


def test_image_texture_is_uploaded_once_and_sampled(renderer, tmp_path):
    from PIL import Image

    pixels = np.zeros((64, 64, 3), np.uint8)
    pixels[:, :32] = (255, 255, 255)          # left half white (u < 0.5), right half black
    Image.fromarray(pixels).save(tmp_path / "half.png")
    data = {"image": {"width": 96, "height": 96, "background": [0.0, 0.0, 1.0]}, "camera": {"eye": [0.0, 3.0, 0.0], "vup": [0.0, 0.0, -1.0]},
            "light": [{"direction": [0.0, 1.0, 0.0], "La": [0.0, 0.0, 0.0]}],
            "object": [{"surface": "plane", "tessellation": [4, 4],
                        "material": {"texture": "half.png", "kd": [1.0, 1.0, 1.0], "ks": [0.0, 0.0, 0.0]}}]}
    before = renderer.texture_uploads
    first = renderer.render(scene_from_dict(data, base_dir=str(tmp_path)))
    second = renderer.render(scene_from_dict(data, base_dir=str(tmp_path)))
    assert renderer.texture_uploads == before + 1      # the second render hit the cache
    assert np.array_equal(first, second)
    # Seen from +y with up = -z: u grows to the right, so the left of the plane is white.
    row = first[48].astype(int)
    covered = np.nonzero(np.abs(row - (0, 0, 255)).max(axis=1) > 0)[0]
    assert 80 < covered.size < 96
    # Bilinear filtering with repeat blends the border texels, so look inside.
    left, right = row[covered[3]], row[covered[-4]]
    assert left.min() > 240 and right.max() < 15



# -- the shading models' definitions (vkpipe.shading) ----------------------------------------------

def test_the_models_are_listed_in_order_and_the_scene_accepts_each():
    assert list(MODELS) == ["phong", "gouraud", "npr", "flat"]
    for name in MODELS:
        assert scene([sphere(name, 8, 4)]).objects[0].material.shading == name


def test_every_model_has_its_glsl_and_spirv_and_a_textured_variant_iff_textured():
    built = spirv_names()
    textured_stages = set()
    for model in MODELS.values():
        for stage in model.shaders:
            assert (ROOT / "shaders_glsl" / stage).is_file(), (model.name, stage)
        for program in model.programs():
            for name in program:
                assert name in built and (ROOT / "spirv" / f"{name}.spv").is_file(), (model.name, name)
        assert model.program(False) == model.shaders
        if model.textured:
            textured_stages.update(model.shaders)
            assert model.program(True) == tuple(f"textured/{stage}" for stage in model.shaders)
        else:
            with pytest.raises(ValueError, match="no textured variant"):
                model.program(True)
    committed = {p.name[:-len(".spv")] for p in (ROOT / "spirv" / "textured").glob("*.spv")}
    assert committed == textured_stages


def test_every_model_reads_material_fields_that_exist_and_has_a_reference_shading():
    fields = {f.name for f in dataclasses.fields(Material)}
    for model in MODELS.values():
        assert model.material_fields and set(model.material_fields) <= fields, model.name
        assert "shading" not in model.material_fields
        assert model.reference in SHADERS, model.name
        assert shader_for(model.name) is SHADERS[model.reference]
    assert "ks" not in MODELS["npr"].material_fields     # the toon shader has no highlight
    with pytest.raises(ValueError, match="shading must be one of"):
        shader_for("toon")


def test_a_model_registered_from_outside_is_listed_after_the_built_in_ones():
    toon = ShadingModel(name="toon", vertex_shader="surface.vert", fragment_shader="npr.frag",
                        textured=False, material_fields=("kd", "opacity"), reference="npr")
    try:
        assert register(toon) is toon
        assert list(MODELS)[-1] == "toon" and MODELS["toon"].program(False) == ("surface.vert", "npr.frag")
        with pytest.raises(ValueError, match="already defined"):
            register(dataclasses.replace(toon, fragment_shader="phong.frag"))
    finally:
        unregister("toon")
    assert list(MODELS) == ["phong", "gouraud", "npr", "flat"]
    with pytest.raises(ValueError, match="built in"):
        unregister("phong")
    with pytest.raises(TypeError):
        MODELS["toon"] = toon


def test_a_model_added_as_one_definition_is_loaded_rendered_and_referenced(renderer):
    """Adding a shading model is one ShadingModel (here reusing the toon shader's stages):
    the scene accepts its name, the renderer draws its program and the reference shades it
    as its ``reference`` says."""
    from vkpipe.reference import render_reference

    outline = ShadingModel(name="outline", vertex_shader="surface.vert", fragment_shader="npr.frag",
                           textured=True, material_fields=MODELS["npr"].material_fields, reference="npr")
    register(outline)
    try:
        ours, toon = scene([sphere("outline", 32, 16)], size=64), scene([sphere("npr", 32, 16)], size=64)
        assert ours.objects[0].material.shading == "outline"
        image = renderer.render(ours)
        assert image.any() and np.array_equal(image, renderer.render(toon))
        assert np.array_equal(render_reference(ours), render_reference(toon))
    finally:
        unregister("outline")
    with pytest.raises(SceneError, match="outline"):
        scene([sphere("outline", 32, 16)], size=64)


def test_a_model_replaced_or_removed_after_a_render_is_not_drawn_from_the_last_frame(renderer):
    """The renderer resubmits the last frame of the same scene object; a model registered
    again under the same name (or removed) since must be planned anew, not drawn as before."""
    swap = ShadingModel(name="swap", vertex_shader="surface.vert", fragment_shader="npr.frag", textured=True,
                        material_fields=MODELS["npr"].material_fields, reference="npr")
    register(swap)
    try:
        ours = scene([sphere("swap", 32, 16)], size=64)
        npr = renderer.render(scene([sphere("npr", 32, 16)], size=64))
        as_npr = renderer.render(ours)                        # now the renderer's last frame
        assert np.array_equal(as_npr, npr)
        unregister("swap")
        register(dataclasses.replace(swap, fragment_shader="phong.frag", reference="phong"))
        as_phong = renderer.render(ours)                      # the same Scene object
        assert np.array_equal(as_phong, renderer.render(scene([sphere("phong", 32, 16)], size=64)))
        assert not np.array_equal(as_npr, as_phong)
        unregister("swap")
        with pytest.raises(SceneError, match=r"object\[0\]\.material\.shading must be one of"):
            renderer.render(ours)
    finally:
        unregister("swap")
