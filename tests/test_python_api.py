"""The Python surface of the package: a renderer takes a scene file's path as well as a Scene,
and scenes made in code (dicts with the file's keys, shapes made from numpy arrays or formulas)
are validated as files are."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import vkpipe
from vkpipe.scene import load_scene, with_overrides

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def test_render_takes_a_path_as_well_as_a_scene(renderer, tmp_path):
    small = tmp_path / "small.toml"
    small.write_text((EXAMPLES / "torus.toml").read_text().replace("width = 640", "width = 64")
                     .replace("height = 480", "height = 48"))
    from_path = renderer.render(small)
    from_str = renderer.render(str(small))
    from_scene = renderer.render(load_scene(small))
    assert from_path.shape == (48, 64, 3)
    assert np.array_equal(from_path, from_scene) and np.array_equal(from_str, from_scene)


def test_render_of_a_missing_path_is_a_scene_error(renderer, tmp_path):
    with pytest.raises(vkpipe.SceneError, match="missing.toml"):
        renderer.render(tmp_path / "missing.toml")
    # and the renderer is still right afterwards
    scene = with_overrides(load_scene(EXAMPLES / "sphere.toml"), width=32, height=24)
    assert renderer.render(scene).shape == (24, 32, 3)


def _small(objects, **camera):
    return {"image": {"width": 96, "height": 72}, "camera": {"eye": [0.0, -3.0, 2.0], "vup": [0, 0, 1], **camera},
            "light": [{"position": [2.0, -3.0, 4.0]}], "object": objects}


def test_a_mesh_made_from_arrays_renders_as_the_surface_it_was_tessellated_from(renderer):
    """numpy in: the built-in torus's own 32 x 16 tessellation, given as arrays, draws the
    built-in torus's image at that grid (the same triangles, normals and uvs)."""
    from vkpipe.shapes import SHAPES
    from vkpipe.surfaces import tessellate

    grid = tessellate(SHAPES["torus"](R=1.0, r=0.35), 32, 16)
    mesh = vkpipe.Mesh(grid.positions, grid.indices.reshape(-1, 3), normals=grid.normals, uvs=grid.uvs)
    material = {"texture": "checker", "checker": [8, 4]}
    from_arrays = renderer.render(vkpipe.scene_from_dict(_small([{"surface": mesh, "material": material}])))
    built_in = renderer.render(vkpipe.scene_from_dict(_small(
        [{"surface": "torus", "r": 0.35, "tessellation": [32, 16], "material": material}])))
    assert from_arrays.shape == (72, 96, 3)
    assert np.abs(from_arrays.astype(int) - built_in).max() <= 1
    assert (np.abs(built_in.astype(int) - built_in[0, 0]).max(axis=2) > 10).mean() > 0.1   # something drawn


def test_a_formula_made_in_code_renders_as_the_same_formula_from_a_file(renderer):
    wave = vkpipe.Formula(["2 * u - 1", "2 * v - 1", "A * sin(6 * u)"], {"A": 0.2})
    in_code = renderer.render(vkpipe.scene_from_dict(_small([{"surface": wave, "tessellation": [40, 8]}])))
    in_file = renderer.render(vkpipe.parse_scene(
        '[image]\nwidth = 96\nheight = 72\n[camera]\neye = [0.0, -3.0, 2.0]\nvup = [0, 0, 1]\n'
        '[[light]]\nposition = [2.0, -3.0, 4.0]\n[[object]]\nsurface = "formula"\n'
        'r = ["2 * u - 1", "2 * v - 1", "A * sin(6 * u)"]\nconstants = { A = 0.2 }\ntessellation = [40, 8]\n'))
    assert np.array_equal(in_code, in_file)


def test_a_built_in_shape_instance_is_a_surface_too():
    from vkpipe.shapes import SHAPES

    scene = vkpipe.scene_from_dict(_small([{"surface": SHAPES["torus"](R=0.5, r=0.2)}]))
    (obj,) = scene.objects
    assert (obj.surface, obj.params, obj.cull) == ("torus", {"R": 0.5, "r": 0.2}, "back")


@pytest.mark.parametrize("make, key, words", [
    (lambda: vkpipe.Mesh([[0, 0, 0], [1, 0, 0], [0, float("nan"), 0]], [[0, 1, 2]]), "positions", "NaN"),
    (lambda: vkpipe.Mesh([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 3]]), "indices", "range"),
    (lambda: vkpipe.Formula(["u", "v", "phi * u"]), "r[2]", "unknown name 'phi'"),
    (lambda: vkpipe.Formula(["u", "v"]), "r", "three"),
])
def test_shapes_made_in_code_are_validated_like_file_input(make, key, words):
    with pytest.raises(vkpipe.SceneError) as caught:
        make()
    assert caught.value.key_path == key and words in str(caught.value), str(caught.value)
    assert "\n" not in str(caught.value)


@pytest.mark.parametrize("table, key", [
    ({"r": ["u", "v", "u"]}, "object[0].r"),
    ({"tessellation": [4, 4], "file": "x.ply"}, "object[0].file"),
])
def test_a_shape_made_in_code_keeps_its_own_keys(table, key):
    surface = vkpipe.Formula(["u", "v", "0"]) if "r" in table else vkpipe.Mesh(
        [[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]])
    with pytest.raises(vkpipe.SceneError) as caught:
        vkpipe.scene_from_dict({"object": [{"surface": surface, **table}]})
    assert caught.value.key_path == key, str(caught.value)


def test_a_tessellation_override_skips_meshes_and_checks_formulas():
    from vkpipe.scene import with_overrides

    mesh = vkpipe.Mesh([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]])
    # Infinite at u = 1/3: a vertex of a grid of 3 · k segments only.
    pole = vkpipe.Formula(["u", "v", "0.01 / (u - 1 / 3)"])
    scene = vkpipe.scene_from_dict(_small([{"surface": mesh}, {"surface": "sphere"},
                                           {"surface": pole, "tessellation": [4, 4]}]))
    changed = with_overrides(scene, tessellation=[None, [8, 4], None])
    assert [o.tessellation for o in changed.objects] == ["auto", (8, 4), (4, 4)]
    everywhere = with_overrides(scene, tessellation=[5, 5])     # scene-wide: the mesh keeps none
    assert [o.tessellation for o in everywhere.objects] == ["auto", (5, 5), (5, 5)]
    with pytest.raises(vkpipe.SceneError) as caught:
        with_overrides(scene, tessellation=[[4, 4], None, None])
    assert caught.value.key_path == "object[0].tessellation"
    with pytest.raises(vkpipe.SceneError) as caught:
        with_overrides(scene, tessellation=[None, None, [3, 3]])
    assert caught.value.key_path.startswith("object[2].r"), str(caught.value)


def test_the_readme_example_of_a_scene_made_in_code_runs(monkeypatch):
    """The README's worked example, as written there, renders something on both objects."""
    readme = (Path(__file__).resolve().parent.parent / "README.md").read_text()
    (code,) = [block for block in readme.split("```python\n")[1:] if "vkpipe.Mesh(" in block]
    namespace: dict = {}
    exec(compile(code.split("```", 1)[0], "README.md", "exec"), namespace)
    image = namespace["image"]
    assert image.shape == (240, 320, 3)
    drawn = image.max(axis=2) > 30
    assert drawn[:, :150].mean() > 0.05 and drawn[:, 170:].mean() > 0.05


@pytest.mark.parametrize("value", [42, b"scene.toml", None])
def test_render_of_something_else_is_a_type_error_naming_what_it_takes(renderer, value):
    with pytest.raises(TypeError, match="Scene or a scene file's path"):
        renderer.render(value)


def test_a_formula_of_t_made_in_code_animates_as_the_same_formula_from_a_file(renderer):
    from vkpipe.scene import scene_at

    r = ["2 * u - 1", "2 * v - 1", "0.3 * sin(6 * u + t)"]
    head = {"animation": {"frames": [2, 6], "fps": 2.0}}
    in_code = vkpipe.scene_from_dict({**head, **_small([{"surface": vkpipe.Formula(r), "tessellation": [30, 4]}])})
    in_file = vkpipe.scene_from_dict({**head, **_small([{"surface": "formula", "r": r, "tessellation": [30, 4]}])})
    for frame in (2, 5):            # (the scene as loaded is its first frame, 2: t = 1)
        a = in_code if frame == 2 else scene_at(in_code, frame)
        b = in_file if frame == 2 else scene_at(in_file, frame)
        assert a.objects[0].shape == b.objects[0].shape
        assert np.array_equal(renderer.render(a), renderer.render(b))
    assert scene_at(in_code, 2).objects[0].shape != scene_at(in_code, 5).objects[0].shape


@pytest.mark.parametrize("animated", [False, True])
def test_a_formula_not_finite_on_the_grid_drawn_is_an_error_at_its_object(renderer, animated):
    """1 / (5u - 1) is infinite (or past 1e9) only where u = 1/5 is a vertex. A grid the
    loader did not check (set in code) fails at render time with the object's key path, on
    numpy's path and on the generated kernel's (an animated formula), and the next render
    is right."""
    import dataclasses

    from vkpipe.scene import scene_at

    z = "0.01 / (5 * u - 1)" + (" + 0.001 * t" if animated else "")
    head = {"animation": {"frames": [0, 4]}} if animated else {}
    scene = vkpipe.scene_from_dict({**head, **_small([{"surface": vkpipe.Formula(["u", "v", z]),
                                                       "tessellation": [4, 2]}])})
    obj = object.__new__(type(scene.objects[0]))
    obj.__dict__.update(scene.objects[0].__dict__, tessellation=(10, 2))
    bad = dataclasses.replace(scene, objects=(obj,))
    if animated:
        bad = scene_at(bad, 1)
    with pytest.raises(vkpipe.SceneError) as caught:
        renderer.render(bad)
    assert caught.value.key_path == "object[0].r[2]" and "u = 0.2" in str(caught.value), str(caught.value)
    good = renderer.render(scene if not animated else scene_at(scene, 1))
    assert good.shape == (72, 96, 3)
