"""The CPU side of the shaders' interface, declared once.

- numpy structured dtypes for the vertex buffer and the uniform blocks, with
  the std140 offsets spelled out and the field names of the GLSL members
  (shaders_glsl/common.glsl's FrameData and ObjectData, flag.comp's Flag, the
  generated formula kernels' Formula), so
  the renderer writes ``data["kd"]`` instead of a word index;
- the specialization constants by name (common.glsl, output.glsl,
  composite.frag) and one function that turns named values into the int32
  words a pipeline is specialized with.

tests/test_gpu_layout.py derives every offset, vertex input and constant_id
from the GLSL sources and holds this module to them: moving a member or a
constant in a shader without changing it here fails that test.

Pure numpy: the plan, the renderer, the evaluation and the tests read it
without a device, and it imports nothing of vkpipe.
"""
from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Union

import numpy as np

# The shaders' #define values that the CPU side writes or compares with.
MAX_LIGHTS = 16              # common.glsl: the length of FrameData.lights, the scene's light limit
MAX_FOLDED_LIGHTS = 4        # common.glsl: lights with specialization constants of their own
FOLD_MATERIAL, FOLD_LIGHTS, FOLD_EYE = 1, 2, 4                   # common.glsl: FOLDED's bits
TEXTURE_NONE, TEXTURE_CHECKER, TEXTURE_IMAGE = 0, 1, 2           # common.glsl: TEXTURE_MODE
VERTEX_FROM_BUFFER, VERTEX_FROM_FLAG = 0, 1                      # common.glsl: VERTEX_SOURCE
PASS_COLOUR, PASS_OIT, PASS_PEEL = 0, 1, 2                       # output.glsl: PASS
COMPOSITE_COPY, COMPOSITE_OIT = 0, 1                             # composite.frag: COMPOSITE
# The same by their GLSL names (tests/test_gpu_layout.py compares every #define).
DEFINES = {name: globals()[name] for name in (
    "MAX_LIGHTS", "MAX_FOLDED_LIGHTS", "FOLD_MATERIAL", "FOLD_LIGHTS", "FOLD_EYE",
    "TEXTURE_NONE", "TEXTURE_CHECKER", "TEXTURE_IMAGE", "VERTEX_FROM_BUFFER", "VERTEX_FROM_FLAG",
    "PASS_COLOUR", "PASS_OIT", "PASS_PEEL", "COMPOSITE_COPY", "COMPOSITE_OIT")}

INDEX_BYTES = 4              # uint32 triangle indices

_F4, _I4, _U4 = np.dtype("<f4"), np.dtype("<i4"), np.dtype("<u4")


def _struct(fields: Sequence[tuple[str, object, int]], itemsize: int) -> np.dtype:
    """A dtype from (name, format, byte offset) triples and its padded size."""
    return np.dtype({"names": [name for name, _, _ in fields],
                     "formats": [fmt for _, fmt, _ in fields],
                     "offsets": [offset for _, _, offset in fields],
                     "itemsize": itemsize})


def _vec4_of(*components: tuple[str, object, int]) -> np.dtype:
    """A vec4 whose components have names (e.g. ObjectData.params: x shininess,
    y opacity, z phase), the named ones at their byte offsets. An unused
    component keeps its GLSL name (x, y, z or w): a dtype with holes would not
    carry them through numpy's copies (np.repeat, indexing), which leave the
    holes' bytes undefined, and the uploaded blocks must be the same bytes
    every frame."""
    scalar = np.dtype(components[0][1]).base
    taken = {offset // 4 + k for _, fmt, offset in components for k in range(np.dtype(fmt).itemsize // 4)}
    unused = [(letter, scalar, 4 * k) for k, letter in enumerate("xyzw") if k not in taken]
    return _struct(sorted([*components, *unused], key=lambda field: field[2]), 16)


# The vertex buffer (vertex.glsl's inputs, location 0, 1, 2; vk/pipeline.py's VERTEX_ATTRIBUTES).
VERTEX = _struct([("position", (_F4, 3), 0), ("normal", (_F4, 3), 12), ("uv", (_F4, 2), 24)], 32)
VERTEX_BYTES = VERTEX.itemsize

# A mat4 field holds the GLSL matrix column by column: assign a numpy matrix's transpose.
_MAT4 = (_F4, (4, 4))
_VEC4 = (_F4, 4)

LIGHT = _struct([
    ("position", _VEC4, 0),    # xyz; w = 1 for a point light, 0 for a direction toward the light
    ("Le", _VEC4, 16),
    ("La", _VEC4, 32),
], 48)

FRAME_DATA = _struct([
    ("eye", _VEC4, 0),
    ("counts", _vec4_of(("light_count", _I4, 0)), 16),
    ("lights", (LIGHT, MAX_LIGHTS), 32),
    ("depth_peel", _vec4_of(("step", _F4, 0), ("direction", _F4, 4)), 32 + 48 * MAX_LIGHTS),
    ("window_to_world", _MAT4, 48 + 48 * MAX_LIGHTS),
], 112 + 48 * MAX_LIGHTS)

OBJECT_DATA = _struct([
    ("mvp", _MAT4, 0),
    ("model", _MAT4, 64),
    ("normal_matrix", _MAT4, 128),    # inverse transpose of the model's 3x3
    ("kd", _VEC4, 192),
    ("ks", _VEC4, 208),
    ("ka", _VEC4, 224),
    ("params", _vec4_of(("shininess", _F4, 0), ("opacity", _F4, 4), ("phase", _F4, 8)), 240),
    # x: the object's index in scene.objects (the id AOV, shaders_glsl/aov.frag); y, z: checker squares along u, v
    ("texture_params", _vec4_of(("object_index", _F4, 0), ("checker", (_F4, 2), 4)), 256),
    ("surface_shape", _VEC4, 272),    # the device-evaluated surface's shape (flag: W, H, D, K)
], 288)

# flag.comp's parameter block (every device-evaluated surface's kernel): a
# shape's device_values() go to shape and motion as they are.
FLAG_PARAMETERS = _struct([
    ("shape", _VEC4, 0),                                  # flag: W, H, D, K
    ("motion", _VEC4, 16),                                # flag: x = phase
    ("grid", _vec4_of(("m", _U4, 0), ("n", _U4, 4), ("vertex_count", _U4, 8)), 32),
], 48)

# A generated formula kernel's parameter block (vkpipe/formula_glsl.py's Formula):
# the grid, then the formula's values (constants, frame, t) four to a vec4.
FORMULA_GRID = _vec4_of(("m", _U4, 0), ("n", _U4, 4), ("vertex_count", _U4, 8), ("flipped", _U4, 12))


def formula_parameter_dtype(vectors: int) -> np.dtype:
    """The Formula block with ``vectors`` vec4 of values (formula_glsl.value_vectors)."""
    return _struct([("grid", FORMULA_GRID, 0), ("values", (_F4, 4 * vectors), 16)], 16 + 16 * vectors)


# The GLSL blocks and structs these declare, by their GLSL names.
UNIFORM_BLOCKS = {"FrameData": FRAME_DATA, "ObjectData": OBJECT_DATA, "Flag": FLAG_PARAMETERS}
STRUCTS = {"Light": LIGHT}

FRAME_DATA_BYTES = FRAME_DATA.itemsize
OBJECT_DATA_BYTES = OBJECT_DATA.itemsize
FLAG_PARAMETER_BYTES = FLAG_PARAMETERS.itemsize


def frame_data() -> np.ndarray:
    """One zeroed FrameData block (a 0-d structured array)."""
    return np.zeros((), FRAME_DATA)


def object_data(count: int) -> np.ndarray:
    """``count`` zeroed ObjectData blocks."""
    return np.zeros(count, OBJECT_DATA)


def flag_parameters() -> np.ndarray:
    """One zeroed flag parameter block."""
    return np.zeros((), FLAG_PARAMETERS)


def formula_parameters(vectors: int) -> np.ndarray:
    """One zeroed Formula block with ``vectors`` vec4 of values."""
    return np.zeros((), formula_parameter_dtype(vectors))


def words(blocks: np.ndarray, first: str | None = None, last: str | None = None) -> np.ndarray:
    """The blocks as float32 words, one row per block: a view for the upload, or
    for writing several consecutive members at once (``first`` through ``last``,
    inclusive: e.g. the three matrices of ObjectData from one (N, 48) array).
    Read integer members through their fields, not through this view."""
    dtype = blocks.dtype
    rows = blocks.reshape(-1).view(np.float32).reshape(-1, dtype.itemsize // 4)
    if first is None and last is None:
        return rows if blocks.ndim else rows[0]
    start = dtype.fields[first or dtype.names[0]][1] // 4
    end_field = dtype.fields[last or dtype.names[-1]]
    end = (end_field[1] + end_field[0].itemsize) // 4
    view = rows[:, start:end]
    return view if blocks.ndim else view[0]


# -- specialization constants --------------------------------------------------

SpecializationValue = Union[int, float, bool]
_GLSL_TYPES = ("int", "uint", "float", "bool")


class SpecializationConstants:
    """The specialization constants of one family of shaders, by name.

    Declared in constant_id order (the id is the position: the int32 words a
    pipeline gets are one per id, 0, 1, …, as vk/pipeline.py maps them); each
    with its GLSL type and its default in the shader source."""

    def __init__(self, declarations: Iterable[tuple[str, str, SpecializationValue]]) -> None:
        self.declarations = tuple(declarations)
        self.ids: dict[str, int] = {}
        self.types: dict[str, str] = {}
        self.defaults: dict[str, SpecializationValue] = {}
        for constant_id, (name, glsl_type, default) in enumerate(self.declarations):
            if glsl_type not in _GLSL_TYPES or name in self.ids:
                raise ValueError(f"bad specialization constant {name!r}: {glsl_type}")
            self.ids[name], self.types[name], self.defaults[name] = constant_id, glsl_type, default
        self.names = tuple(self.ids)
        self._floats = frozenset(name for name, kind in self.types.items() if kind == "float")

    def __len__(self) -> int:
        return len(self.names)

    def words(self, values: Mapping[str, SpecializationValue],
              float_bits: Mapping[str, int] | None = None) -> tuple[int, ...]:
        """Named values as the int32 words of constant_id 0, 1, …, len - 1.

        A constant not named is 0 (the pipelines reading the uniform blocks
        instead of a folded value get zeros there, so equal states stay one
        cache key). Floats are rounded to float32 and given as their bits;
        ``float_bits`` gives float constants as those bits already (values
        kept as words, where 0.0 and -0.0 must stay apart)."""
        out = [0] * len(self.names)
        float_at: list[int] = []
        float_values: list[float] = []
        ids, floats = self.ids, self._floats
        for name, value in values.items():
            at = ids.get(name)
            if at is None:
                raise KeyError(f"no specialization constant {name!r}")
            if name in floats:
                float_at.append(at)
                float_values.append(value)
            else:
                out[at] = self._integer_word(name, value)
        if float_at:
            for at, word in zip(float_at, np.asarray(float_values, np.float32).view(np.int32).tolist()):
                out[at] = word
        if float_bits:
            for name, word in float_bits.items():
                if name not in floats:
                    raise KeyError(f"no float specialization constant {name!r}")
                out[ids[name]] = word
        return tuple(out)

    def replace(self, constants: tuple[int, ...], **values: SpecializationValue) -> tuple[int, ...]:
        """The same words with the named constants set to new values."""
        out = list(constants)
        changed = self.words(values)
        for name in values:
            at = self.ids[name]
            out[at] = changed[at]
        return tuple(out)

    def value(self, constants: tuple[int, ...], name: str) -> SpecializationValue:
        """One constant read back from the words."""
        word = constants[self.ids[name]]
        kind = self.types[name]
        if kind == "float":
            return float(np.array(word, np.int32).view(np.float32))
        if kind == "bool":
            return bool(word)
        return int(np.array(word, np.int32).view(np.uint32)) if kind == "uint" else word

    def _integer_word(self, name: str, value: SpecializationValue) -> int:
        kind = self.types[name]
        if kind == "bool":
            return 1 if value else 0
        word = int(value)
        if kind == "uint":
            if not 0 <= word < 1 << 32:
                raise ValueError(f"specialization constant {name} = {value} is not a uint")
            return word - (1 << 32) if word >= 1 << 31 else word
        if not -(1 << 31) <= word < 1 << 31:
            raise ValueError(f"specialization constant {name} = {value} is not an int")
        return word


def _components(prefix: str, letters: str) -> tuple[str, ...]:
    return tuple(f"{prefix}_{letter}" for letter in letters)


# The folded groups (common.glsl): the names of the values each compiles in.
EYE = _components("EYE", "XYZ")
MATERIAL = (*_components("KD", "RGB"), *_components("KS", "RGB"), *_components("KA", "RGB"),
            "SHININESS", "OPACITY")
# Light i: its position or direction, Le, La.
LIGHTS = tuple((*_components(f"LIGHT{i}", "XYZ"), *_components(f"LIGHT{i}_LE", "RGB"),
                *_components(f"LIGHT{i}_LA", "RGB")) for i in range(MAX_FOLDED_LIGHTS))
# FrameData.window_to_world, column by column (folded with the eye).
WINDOW_TO_WORLD = tuple(_components(f"WINDOW_TO_WORLD{c}", "XYZW") for c in range(4))


def _floats(names: Iterable[str], **defaults: float) -> list[tuple[str, str, float]]:
    """Float constants, 0.0 in the shader source unless ``defaults`` says otherwise."""
    return [(name, "float", defaults.get(name, 0.0)) for name in names]


# Every surface shader's constants (common.glsl; PASS from output.glsl), in constant_id order.
SURFACE_CONSTANTS = SpecializationConstants([
    ("LIGHT_COUNT", "int", 1),
    ("TEXTURE_MODE", "int", TEXTURE_NONE),
    ("AFFINE_TEXTURE", "bool", False),
    ("DIRECTIONAL_LIGHTS", "int", 0),     # bit i set: light i is directional
    ("PASS", "int", PASS_COLOUR),
    ("FOLDED", "int", 0),                 # FOLD_* bits: which groups below are compiled in
    *_floats(EYE),
    *_floats(MATERIAL, OPACITY=1.0),
    *_floats(name for light in LIGHTS for name in light),
    *_floats(name for column in WINDOW_TO_WORLD for name in column),
    ("VERTEX_SOURCE", "int", VERTEX_FROM_BUFFER),
    ("SURFACE_KIND", "int", 0),           # surfaces.glsl: the exact surface a deferred shading pass evaluates
])

# composite.frag's constants.
COMPOSITE_CONSTANTS = SpecializationConstants([("COMPOSITE", "int", COMPOSITE_COPY)])


def specialization(values: Mapping[str, SpecializationValue],
                   constants: SpecializationConstants = SURFACE_CONSTANTS,
                   float_bits: Mapping[str, int] | None = None) -> tuple[int, ...]:
    """The int32 words a PipelineState's ``specialization`` holds, from named
    values (the surface shaders' constants unless ``constants`` says otherwise;
    ``float_bits``: float constants given as their float32 bits)."""
    return constants.words(values, float_bits)
