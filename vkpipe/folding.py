"""Which shading values a pipeline compiles in as constants ("folding").

On lavapipe a fragment shader that reads the material, the lights and the eye
from uniform buffers is markedly slower per pixel than the same shader with
those values as literals: the compiler can then fold whole products (ka·La,
kd·Le, ks·Le) and every uniform load disappears (docs/performance.md has the
figures). So the renderer passes them as specialization constants
(shaders_glsl/common.glsl; their names and ids: vkpipe/gpu_layout.py) — but
every distinct value is a pipeline compiled with LLVM, so a value that keeps
changing between renders (an animated camera, light or material) must stay
in the uniform buffers.

The rule: a group (the camera: eye and window-to-world matrix; the lights; one
object's material) is folded until it has taken more than ``FOLD_LIMIT``
distinct values in this renderer, and read from the uniform buffers from
then on. A static scene, or an animation that moves only geometry (the W3
flag), stays folded; an animated camera costs at most ``FOLD_LIMIT`` extra
compiles before its eye goes back to the uniforms. A material is folded at
once only where that compiles nothing extra: when it is the only material
among the frame's objects that would share a pipeline (W1, W2's 64 spheres).
Several materials sharing one are folded from the next frame that shows them
again, so a single render of a many-material scene compiles no more pipelines
than without folding (folding them all at once made the `surfaces` example's
first render slower: docs/performance.md). One frame folds at most
``MAX_FOLDED_MATERIALS`` distinct materials; the other objects read theirs.

The uniform buffers are always written, and the shaders are written so that
folding changes no bit of the image (``precise`` arithmetic, no normalize of a
constant; tests/test_folding.py renders every test scene both ways): whether
a value was folded depends on what the renderer drew before.
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Iterable, Mapping, NamedTuple

import numpy as np

from .gpu_layout import (EYE, FOLD_EYE, FOLD_LIGHTS, FOLD_MATERIAL, LIGHTS, MATERIAL, MAX_FOLDED_LIGHTS,
                         SURFACE_CONSTANTS, WINDOW_TO_WORLD, SpecializationValue, specialization as _words)

if TYPE_CHECKING:
    from .scene import Scene, SceneObject

FOLD_LIMIT = 3
MAX_FOLDED_MATERIALS = 8
# The camera and light constants a frame folds, in the order of ``frame_constants``' words.
_EYE_NAMES = (*EYE, *(name for column in WINDOW_TO_WORLD for name in column))   # eye, then window_to_world
_LIGHT_NAMES = tuple(name for light in LIGHTS for name in light)
FRAME_NAMES = tuple(sorted((*_EYE_NAMES, *_LIGHT_NAMES), key=SURFACE_CONSTANTS.ids.__getitem__))
MATERIAL_CONSTANTS = len(MATERIAL)
_FOLDED_NAMES = FRAME_NAMES + MATERIAL


class Folded(NamedTuple):
    """A folded group's FOLDED bits and its values as float32 words, in the
    order of its names (FRAME_NAMES, or gpu_layout.MATERIAL); zeros where a
    value is read from the uniform blocks. Hashable: equal constants, one pipeline."""
    flags: int
    words: tuple[int, ...]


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


def pipeline_constants(constants: Mapping[str, SpecializationValue], frame: Folded,
                       material: Folded) -> tuple[int, ...]:
    """A surface pipeline's specialization words: ``constants`` by name (LIGHT_COUNT,
    TEXTURE_MODE, AFFINE_TEXTURE, DIRECTIONAL_LIGHTS, PASS, VERTEX_SOURCE), FOLDED
    from both groups' bits and the folded values (gpu_layout.specialization)."""
    values = dict(constants)
    values["FOLDED"] = frame.flags | material.flags
    return _words(values, float_bits=dict(zip(_FOLDED_NAMES, frame.words + material.words)))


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

    def frame_constants(self, scene: "Scene", window_to_world: np.ndarray) -> Folded:
        """The FOLDED bits for the camera and lights and their words (FRAME_NAMES' order).

        The camera group is the eye and ``window_to_world`` (transforms.window_to_world).
        Called once per frame, before ``material_constants`` for its objects."""
        # Column-major, as GLSL reads a mat4 (WINDOW_TO_WORLD names column by column).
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
        words = dict.fromkeys(FRAME_NAMES, 0)
        flags = 0
        if self._fold("eye", eye):
            flags |= FOLD_EYE
            words.update(zip(_EYE_NAMES, eye))
        if len(scene.lights) <= MAX_FOLDED_LIGHTS and self._fold("lights", lights):
            flags |= FOLD_LIGHTS
            words.update(zip(_LIGHT_NAMES, lights))      # the lights there are; the rest stay 0
        return Folded(flags, tuple(words.values()))

    def material_constants(self, obj: "SceneObject") -> Folded:
        """FOLD_MATERIAL and the material's words (gpu_layout.MATERIAL's order), or 0 and zeros."""
        values = self._words(obj.material)
        group = ("material", obj.index)
        if (self.enabled and _family(obj) not in self._lonely_families
                and values not in self._seen.get(group, ())):
            # Shares its pipeline with other materials this frame: remembered now, folded
            # when it is drawn again, so one render compiles nothing for it.
            self._fold(group, values)
            return _UNFOLDED_MATERIAL
        within_budget = (values in self._frame_materials
                         or len(self._frame_materials) < MAX_FOLDED_MATERIALS)
        if within_budget and self._fold(group, values):
            self._frame_materials.add(values)
            return Folded(FOLD_MATERIAL, values)
        return _UNFOLDED_MATERIAL

    def _words(self, material) -> tuple[int, ...]:
        entry = self._frame_words.get(id(material))
        if entry is None or entry[0] is not material:
            entry = self._frame_words[id(material)] = (material, material_words(material))
        return entry[1]


_UNFOLDED_MATERIAL = Folded(0, (0,) * MATERIAL_CONSTANTS)


def material_words(material) -> tuple[int, ...]:
    """A material's folded values as int32 words, in gpu_layout.MATERIAL's order."""
    return float_bits(_material_values(material))


def _material_values(material) -> list[float]:
    # gpu_layout.MATERIAL: KD_R, KD_G, KD_B, KS_R … KA_B, SHININESS, OPACITY.
    return [*material.kd, *material.ks, *material.ka, material.shininess, material.opacity]


def _family(obj) -> tuple:
    """What decides an object's pipeline apart from its folded values (an
    approximation: the winding of a mirrored model is left out)."""
    material = obj.material
    return (material.shading, material.texture, material.interpolation, obj.cull, material.opacity < 1.0)
