"""Which shading values a pipeline compiles in as constants ("folding").

On lavapipe a fragment shader that reads the material, the lights and the eye
from uniform buffers costs ~35 % more per pixel than the same shader with
those values as literals: the compiler can then fold whole products (ka·La,
kd·Le, ks·Le) and every uniform load disappears (docs/performance.md). So the
renderer passes them as specialization constants (shaders_glsl/common.glsl,
constant_id 5 on) — but every distinct value is a pipeline compiled with LLVM
(~20 ms), so a value that keeps changing between renders (an animated camera,
light or material) must stay in the uniform buffers.

The rule: a group (the camera: eye and window-to-world matrix; the lights; one
object's material) is folded until it has taken more than ``FOLD_LIMIT``
distinct values in this renderer, and read from the uniform buffers from
then on. A static scene, or an animation
that moves only geometry (the W3 flag), stays folded; an animated camera costs
at most ``FOLD_LIMIT`` extra compiles before its eye goes back to the uniforms.
A material is folded at once only where that compiles nothing extra: when it
is the only material among the frame's objects that would share a pipeline
(W1, W2's 64 spheres). Several materials sharing one are folded from the
next frame that shows them again, so a single render of a many-material
scene compiles no more pipelines than without folding (measured: the
`surfaces` example's first render 62–70 ms with 3 pipelines, 75–77 ms with 7
when every material was folded at once). One frame folds at most
``MAX_FOLDED_MATERIALS`` distinct materials; the other objects read theirs.

The uniform buffers are always written, and the shaders are written so that
folding changes no bit of the image (``precise`` arithmetic, no normalize of a
constant; tests/test_folding.py renders every test scene both ways): whether
a value was folded depends on what the renderer drew before.
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Iterable

import numpy as np

if TYPE_CHECKING:
    from .scene import Scene, SceneObject

FOLD_MATERIAL, FOLD_LIGHTS, FOLD_EYE = 1, 2, 4     # the FOLDED bits in common.glsl
MAX_FOLDED_LIGHTS = 4                              # common.glsl declares constants for 4
MATERIAL_CONSTANTS = 11                            # kd, ks, ka, shininess, opacity
LIGHT_CONSTANTS = 9                                # position or direction, Le, La
FOLD_LIMIT = 3
MAX_FOLDED_MATERIALS = 8
# Where each folded group starts (constant_id, common.glsl; tests/test_folding.py
# reads them back from the compiled SPIR-V).
PASS_ID, FOLDED_ID, EYE_ID, MATERIAL_ID, LIGHTS_ID, WINDOW_TO_WORLD_ID = 4, 5, 6, 9, 20, 56
CONSTANT_COUNT = 72                                 # constant_id 0 … 71


def light_vector(light) -> tuple[float, float, float]:
    """A light's position, or its direction toward the light normalized: the
    shaders never normalize a direction (a folded one would be normalized
    exactly by the compiler, a uniform one approximately on the device)."""
    if light.position is not None:
        return tuple(float(x) for x in light.position)
    direction = np.asarray(light.direction, np.float64)
    return tuple(float(x) for x in direction / np.linalg.norm(direction))


def float_bits(values: Iterable[float] | np.ndarray) -> tuple[int, ...]:
    """float32 values as the int32 words a VkSpecializationInfo carries."""
    return tuple(np.asarray(values, np.float32).reshape(-1).view(np.int32).tolist())


class ConstantFolding:
    """Decides, render by render, which groups are compiled in (see the module docstring)."""

    def __init__(self, enabled: bool = True, limit: int = FOLD_LIMIT) -> None:
        self.enabled = enabled
        self.limit = limit
        self._seen: dict[object, set] = {}
        self._changing: set = set()      # groups that took more than `limit` values
        self._frame_materials: set = set()   # material values folded in the frame being built
        self._lonely_families: set = set()   # pipeline families of the frame with a single material
        # id(material) -> (material, its words) for the frame being built, made in one conversion:
        # one per object (twice) dominated preparing a scene of many objects. By identity, not
        # equality: materials with 0.0 and -0.0 are equal but fold different words.
        self._frame_words: dict[int, tuple[object, tuple[int, ...]]] = {}

    def _fold(self, group, values: tuple) -> bool:
        if not self.enabled or group in self._changing:
            return False
        seen = self._seen.setdefault(group, set())
        if values not in seen:
            if len(seen) >= self.limit:
                self._changing.add(group)
                del self._seen[group]
                return False
            seen.add(values)
        return True

    def frame_constants(self, scene: "Scene", window_to_world: np.ndarray) -> tuple[int, tuple[int, ...]]:
        """(FOLDED bits for the camera and lights, constant_id 6–8, 20–55 and 56–71 as int32 words).

        The camera group is the eye and ``window_to_world`` (transforms.window_to_world).
        Called once per frame, before ``material_constants`` for its objects."""
        # Column-major, as GLSL reads a mat4.
        eye = float_bits(scene.camera.eye) + float_bits(np.asarray(window_to_world).T)
        lights = float_bits([v for light in scene.lights for v in (*light_vector(light), *light.Le, *light.La)])
        self._frame_materials = set()
        unique = {id(obj.material): obj.material for obj in scene.objects}
        rows = np.array([_material_values(m) for m in unique.values()], np.float32).reshape(
            len(unique), MATERIAL_CONSTANTS)
        self._frame_words = {key: (material, tuple(words)) for (key, material), words
                             in zip(unique.items(), rows.view(np.int32).tolist())}
        materials_by_family: dict = {}
        # The family depends only on the material and the cull mode: once per distinct pair.
        for obj in {(id(obj.material), obj.cull): obj for obj in scene.objects}.values():
            materials_by_family.setdefault(_family(obj), set()).add(self._words(obj.material))
        self._lonely_families = {family for family, values in materials_by_family.items() if len(values) == 1}
        flags = FOLD_EYE if self._fold("eye", eye) else 0
        if len(scene.lights) <= MAX_FOLDED_LIGHTS and self._fold("lights", lights):
            flags |= FOLD_LIGHTS
        else:
            lights = ()
        if not flags & FOLD_EYE:
            eye = (0,) * 19
        padding = (0,) * (MAX_FOLDED_LIGHTS * LIGHT_CONSTANTS - len(lights))
        return flags, eye[:3] + lights + padding + eye[3:]

    def material_constants(self, obj: "SceneObject") -> tuple[int, tuple[int, ...]]:
        """(FOLD_MATERIAL or 0, constant_id 9–19 as int32 words) for one object."""
        values = self._words(obj.material)
        group = ("material", obj.index)
        if (self.enabled and _family(obj) not in self._lonely_families
                and values not in self._seen.get(group, ())):
            # Shares its pipeline with other materials this frame: remembered now, folded
            # when it is drawn again, so one render compiles nothing for it.
            self._fold(group, values)
            return 0, (0,) * MATERIAL_CONSTANTS
        within_budget = (values in self._frame_materials
                         or len(self._frame_materials) < MAX_FOLDED_MATERIALS)
        if within_budget and self._fold(group, values):
            self._frame_materials.add(values)
            return FOLD_MATERIAL, values
        return 0, (0,) * MATERIAL_CONSTANTS

    def _words(self, material) -> tuple[int, ...]:
        entry = self._frame_words.get(id(material))
        if entry is None or entry[0] is not material:
            entry = self._frame_words[id(material)] = (material, material_words(material))
        return entry[1]


def material_words(material) -> tuple[int, ...]:
    """A material's folded values (constant_id 9–19) as int32 words."""
    return float_bits(_material_values(material))


def _material_values(material) -> list[float]:
    return [*material.kd, *material.ks, *material.ka, material.shininess, material.opacity]


def _family(obj) -> tuple:
    """What decides an object's pipeline apart from its folded values (an
    approximation: the winding of a mirrored model is left out)."""
    material = obj.material
    return (material.shading, material.texture, material.interpolation, obj.cull, material.opacity < 1.0)


def specialization(base: tuple[int, ...], pass_kind: int, frame: tuple[int, tuple[int, ...]],
                   material: tuple[int, tuple[int, ...]]) -> tuple[int, ...]:
    """constant_id 0–3 (``base``), 4 (PASS), 5 (FOLDED) and the folded values (6–71), in id order."""
    frame_flags, frame_words = frame
    material_flag, material_words = material
    constants = (*base, pass_kind, frame_flags | material_flag,
                 *frame_words[:3], *material_words, *frame_words[3:])
    assert len(constants) == CONSTANT_COUNT and constants[MATERIAL_ID:LIGHTS_ID] == material_words
    return constants
