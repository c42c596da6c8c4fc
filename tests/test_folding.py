"""Constant folding (vkpipe/folding.py): which values a pipeline compiles in,
and that compiling them in changes no bit of any image."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from vkpipe.folding import (FOLD_EYE, FOLD_LIGHTS, FOLD_LIMIT, FOLD_MATERIAL, FRAME_NAMES, MAX_FOLDED_MATERIALS,
                            ConstantFolding, Folded, float_bits, pipeline_constants)
from vkpipe.gpu_layout import MATERIAL, SURFACE_CONSTANTS
from vkpipe.scene import load_scene, scene_from_dict

FOLDED = SURFACE_CONSTANTS.ids["FOLDED"]      # where a state's specialization holds the FOLDED bits

ROOT = Path(__file__).resolve().parent.parent
WINDOW_TO_WORLD = np.arange(16.0).reshape(4, 4)     # any matrix: only its words matter here
ALL_SCENES = sorted((ROOT / "tests" / "scenes").glob("*.toml")) + sorted((ROOT / "examples").glob("*.toml"))


def _surface_states(renderer):
    """The renderer's pipeline states of surface programs (not the composite pass's)."""
    return [state for state in renderer.pipelines if len(state.specialization) == len(SURFACE_CONSTANTS)]


def _scene(eye=(0.0, 0.0, 4.0), materials=((0.8, 0.3, 0.2),), lights=None):
    return scene_from_dict({
        "image": {"width": 48, "height": 32},
        "camera": {"eye": list(eye), "lookat": [0.0, 0.0, 0.0], "vup": [0.0, 1.0, 0.0]},
        "light": lights or [{"position": [5.0, 5.0, 5.0]}],
        "object": [{"surface": "sphere", "radius": 0.3, "translate": [0.7 * i - 1.0, 0.0, 0.0],
                    "tessellation": [12, 6], "material": {"kd": list(kd)}}
                   for i, kd in enumerate(materials)],
    })


def test_float_bits_are_float32_words():
    assert float_bits([1.0, -2.0, 0.5]) == (0x3F800000, -0x40000000, 0x3F000000)


def test_a_static_scene_folds_everything():
    folding = ConstantFolding()
    scene = _scene()
    for _ in range(10):
        flags, words = folding.frame_constants(scene, WINDOW_TO_WORLD)
        assert flags == FOLD_EYE | FOLD_LIGHTS
        named = dict(zip(FRAME_NAMES, words))
        assert tuple(named[f"EYE_{c}"] for c in "XYZ") == float_bits(scene.camera.eye)
        assert tuple(named[f"LIGHT0_{c}"] for c in "XYZ") == float_bits(scene.lights[0].position)
        assert all(named[f"LIGHT1_{c}"] == 0 for c in "XYZ")
        assert tuple(named[f"WINDOW_TO_WORLD{column}_{c}"] for column in range(4)
                     for c in "XYZW") == float_bits(WINDOW_TO_WORLD.T)      # column-major
        assert folding.material_constants(scene.objects[0])[0] == FOLD_MATERIAL


def test_material_words_are_named():
    scene = _scene(materials=((0.8, 0.3, 0.2),))
    folding = ConstantFolding()
    folding.frame_constants(scene, WINDOW_TO_WORLD)
    material = scene.objects[0].material
    flags, words = folding.material_constants(scene.objects[0])
    named = dict(zip(MATERIAL, words))
    assert flags == FOLD_MATERIAL
    assert tuple(named[f"KD_{c}"] for c in "RGB") == float_bits(material.kd)
    assert tuple(named[f"KS_{c}"] for c in "RGB") == float_bits(material.ks)
    assert tuple(named[f"KA_{c}"] for c in "RGB") == float_bits(material.ka)
    assert (named["SHININESS"], named["OPACITY"]) == float_bits([material.shininess, material.opacity])


def test_a_changing_eye_goes_back_to_the_uniforms_but_the_rest_stays_folded():
    folding = ConstantFolding()
    flags = []
    for k in range(FOLD_LIMIT + 3):
        scene = _scene(eye=(0.1 * k, 0.0, 4.0))
        flags.append(folding.frame_constants(scene, WINDOW_TO_WORLD)[0])
        assert folding.material_constants(scene.objects[0])[0] == FOLD_MATERIAL
    assert flags[:FOLD_LIMIT] == [FOLD_EYE | FOLD_LIGHTS] * FOLD_LIMIT
    assert flags[FOLD_LIMIT:] == [FOLD_LIGHTS] * 3
    # Once a group has changed too often it stays unfolded, even for a value seen before.
    assert folding.frame_constants(_scene(eye=(0.0, 0.0, 4.0)), WINDOW_TO_WORLD)[0] == FOLD_LIGHTS


def test_materials_sharing_a_pipeline_fold_from_their_second_frame_and_at_most_a_few():
    """Several materials on objects that would share a pipeline: folding them in
    their first frame would compile one pipeline each for a single render."""
    count = MAX_FOLDED_MATERIALS + 3
    scene = _scene(materials=[(0.05 * i, 0.3, 0.2) for i in range(count)])
    folding = ConstantFolding()
    folding.frame_constants(scene, WINDOW_TO_WORLD)
    assert [folding.material_constants(obj)[0] for obj in scene.objects] == [0] * count
    folding.frame_constants(scene, WINDOW_TO_WORLD)
    folded = [folding.material_constants(obj)[0] for obj in scene.objects]
    assert folded == [FOLD_MATERIAL] * MAX_FOLDED_MATERIALS + [0] * 3


def test_a_single_render_compiles_no_more_pipelines_for_folding():
    from vkpipe.renderer import Renderer

    scene = load_scene(ROOT / "examples" / "surfaces.toml")
    with Renderer(validation=True) as folded, Renderer(validation=True, fold_constants=False) as uniform:
        folded.render(scene)
        uniform.render(scene)
        assert len(folded.pipelines) == len(uniform.pipelines)
        again = folded.render(load_scene(ROOT / "examples" / "surfaces.toml"))    # its second frame
        assert any(state.specialization[FOLDED] & FOLD_MATERIAL for state in folded.pipelines)
        assert np.array_equal(again, uniform.render(scene))


def test_more_lights_than_the_shader_declares_are_not_folded():
    lights = [{"position": [float(i), 5.0, 5.0]} for i in range(5)]
    assert ConstantFolding().frame_constants(_scene(lights=lights), WINDOW_TO_WORLD)[0] == FOLD_EYE


def test_disabled_folding_folds_nothing():
    folding = ConstantFolding(enabled=False)
    scene = _scene()
    assert folding.material_constants(scene.objects[0]) == Folded(0, (0,) * len(MATERIAL))
    assert folding.frame_constants(scene, WINDOW_TO_WORLD) == Folded(0, (0,) * len(FRAME_NAMES))


def _spec_ids(spirv_path: Path) -> dict[str, int]:
    """Name -> SpecId of every specialization constant in a SPIR-V module."""
    words = np.frombuffer(spirv_path.read_bytes(), dtype="<u4")
    names, spec_ids, at = {}, {}, 5
    while at < len(words):
        count, opcode = int(words[at]) >> 16, int(words[at]) & 0xFFFF
        operands = words[at + 1:at + count]
        if opcode == 5:                                   # OpName
            names[int(operands[0])] = operands[1:].tobytes().split(b"\0", 1)[0].decode()
        elif opcode == 71 and int(operands[1]) == 1:     # OpDecorate ... SpecId
            spec_ids[int(operands[0])] = int(operands[2])
        at += count
    return {names[target]: spec_id for target, spec_id in spec_ids.items() if target in names}


def test_the_constant_table_matches_the_compiled_shaders():
    """gpu_layout's name -> constant_id table against the SpecIds glslang wrote
    into the committed SPIR-V of both stages (tests/test_gpu_layout.py reads the GLSL)."""
    fragment = _spec_ids(ROOT / "spirv" / "phong.frag.spv")
    vertex = _spec_ids(ROOT / "spirv" / "surface.vert.spv")
    assert {**vertex, **fragment} == SURFACE_CONSTANTS.ids
    assert all(vertex[name] == fragment[name] for name in set(vertex) & set(fragment))


def test_pipeline_constants_by_name():
    frame = Folded(FOLD_EYE, tuple(range(100, 100 + len(FRAME_NAMES))))
    material = Folded(FOLD_MATERIAL, tuple(range(200, 200 + len(MATERIAL))))
    constants = pipeline_constants({"LIGHT_COUNT": 1, "TEXTURE_MODE": 0, "AFFINE_TEXTURE": False,
                                    "DIRECTIONAL_LIGHTS": 0, "PASS": 2, "VERTEX_SOURCE": 1}, frame, material)
    ids = SURFACE_CONSTANTS.ids
    assert len(constants) == len(SURFACE_CONSTANTS)
    assert [constants[ids[name]] for name in ("LIGHT_COUNT", "PASS", "FOLDED", "VERTEX_SOURCE")] == [
        1, 2, FOLD_EYE | FOLD_MATERIAL, 1]
    assert [constants[ids[name]] for name in FRAME_NAMES] == list(frame.words)
    assert [constants[ids[name]] for name in MATERIAL] == list(material.words)


def test_folded_and_uniform_pipelines_draw_bit_identical_images():
    """Every test scene and example, each drawn by pipelines with its material,
    lights and eye compiled in and by pipelines reading them from uniform
    buffers. Folding depends on what a renderer drew before, so this identity
    is what keeps renders independent of their history."""
    from vkpipe.renderer import Renderer

    with Renderer(validation=True) as folded, Renderer(validation=True, fold_constants=False) as uniform:
        folded.folding.limit = 10 ** 6            # never stop folding: every scene folded
        differing = []
        for path in ALL_SCENES:
            scene = load_scene(path)
            folded.render(scene)            # several materials per pipeline fold from the second frame
            a, b = folded.render(load_scene(path)), uniform.render(scene)
            if not np.array_equal(a, b):
                delta = np.abs(a.astype(int) - b.astype(int)).max(axis=-1)
                differing.append(f"{path.name}: {int((delta > 0).sum())} px up to {int(delta.max())}")
        assert {state.specialization[FOLDED] for state in _surface_states(folded)} >= {
            FOLD_EYE | FOLD_LIGHTS | FOLD_MATERIAL}
        assert all(state.specialization[FOLDED] == 0 for state in _surface_states(uniform))
    assert folded.validation_messages == [] and uniform.validation_messages == []
    assert not differing, differing
    assert len(ALL_SCENES) >= 40


# Shininess 1, 2 and 4: a compiler may turn pow(x, constant) into multiplies.
@pytest.mark.parametrize("shading, shininess", [("phong", 30.0), ("phong", 1.0), ("phong", 2.0), ("phong", 4.0),
                                                ("gouraud", 30.0), ("gouraud", 2.0), ("gouraud", 4.0),
                                                ("flat", 30.0), ("npr", 30.0)])
def test_folding_is_invisible_for_every_shading(shading, shininess):
    from vkpipe.renderer import Renderer

    scene = scene_from_dict({
        "image": {"width": 96, "height": 64, "background": [0.1, 0.1, 0.1]},
        "camera": {"eye": [0.3, 1.1, 3.0], "lookat": [0.0, 0.0, 0.0], "vup": [0.0, 1.0, 0.0]},
        "light": [{"position": [4.0, 2.0, 3.0], "Le": [1.0, 0.9, 0.8], "La": [0.2, 0.1, 0.1]},
                  {"direction": [-1.0, 0.5, 0.25], "Le": [0.3, 0.4, 0.6]}],
        "object": [{"surface": "torus", "R": 1.0, "r": 0.4, "tessellation": [40, 20], "cull": "none",
                    "material": {"shading": shading, "shininess": shininess, "opacity": 0.7,
                                 "texture": "checker"}}],
    })
    with Renderer(validation=True) as folded, Renderer(validation=True, fold_constants=False) as uniform:
        a, b = folded.render(scene), uniform.render(scene)
        assert any(state.specialization[FOLDED] for state in _surface_states(folded))
    assert a.std() > 5.0
    assert np.array_equal(a, b)
