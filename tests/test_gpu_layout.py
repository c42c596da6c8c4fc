"""vkpipe/gpu_layout.py against the GLSL it describes.

Every shader in shaders_glsl/ is preprocessed by glslangValidator (includes and
macros expanded, with and without -DTEXTURED); this file then lays out each
uniform block by the std140 rules itself and compares member by member with
the numpy dtypes, the vertex inputs with VERTEX, every specialization constant
with the name table, and the #define values the CPU side uses. Moving, adding
or retyping a member or a constant in a shader fails here until gpu_layout.py
says the same.
"""
from __future__ import annotations

import re
import shutil
import subprocess
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

from vkpipe import gpu_layout
from vkpipe.gpu_layout import (COMPOSITE_CONSTANTS, FLAG_PARAMETERS, FRAME_DATA, LIGHT, OBJECT_DATA,
                               SURFACE_CONSTANTS, VERTEX, SpecializationConstants, specialization)

ROOT = Path(__file__).resolve().parent.parent
GLSL = ROOT / "shaders_glsl"
SHADERS = sorted(p for p in GLSL.iterdir() if p.suffix in (".vert", ".frag", ".comp"))
FAMILIES = (SURFACE_CONSTANTS, COMPOSITE_CONSTANTS)

# GLSL type -> (scalar dtype, component count, columns); std140 sizes follow from these.
_SCALARS = {"float": "<f4", "int": "<i4", "uint": "<u4", "bool": "<u4"}
_VECTOR_PREFIX = {"": "float", "i": "int", "u": "uint", "b": "bool"}


def _glsl_type(name: str) -> tuple[str, int, int] | None:
    if name in _SCALARS:
        return _SCALARS[name], 1, 1
    vector = re.fullmatch(r"([iub]?)vec([234])", name)
    if vector:
        return _SCALARS[_VECTOR_PREFIX[vector.group(1)]], int(vector.group(2)), 1
    matrix = re.fullmatch(r"mat([234])(?:x([234]))?", name)
    if matrix:
        columns = int(matrix.group(1))
        return "<f4", int(matrix.group(2) or columns), columns
    return None


@lru_cache(maxsize=None)
def _preprocessed(shader: Path, textured: bool) -> str:
    compiler = shutil.which("glslangValidator")
    assert compiler, "glslangValidator not found (apt-get install glslang-tools; `make test` does it)"
    command = [compiler, "-E", *(["-DTEXTURED"] if textured else []), str(shader)]
    text = subprocess.run(command, check=True, capture_output=True, text=True).stdout
    return "\n".join(line for line in text.splitlines() if not line.lstrip().startswith("#"))


def _sources() -> list[tuple[str, str]]:
    return [(f"{shader.name}{' -DTEXTURED' if textured else ''}", _preprocessed(shader, textured))
            for shader in SHADERS for textured in (False, True)]


# -- std140 -------------------------------------------------------------------

@dataclass(frozen=True)
class Member:
    name: str
    glsl_type: str
    array: int | None      # element count, None for no array
    offset: int
    size: int              # bytes the member spans (arrays: count × stride)
    stride: int | None     # array stride


def _round(value: int, alignment: int) -> int:
    return -(-value // alignment) * alignment


def _declarations(body: str) -> list[tuple[str, str, int | None]]:
    """(type, name, array length) of each member declared in a block or struct body."""
    out = []
    for statement in body.split(";"):
        words = statement.split()
        if not words:
            continue
        glsl_type, rest = words[0], "".join(words[1:])
        for declarator in rest.split(","):
            match = re.fullmatch(r"(\w+)(?:\[(\d+)\])?", declarator)
            assert match, f"cannot read the member {statement.strip()!r}"
            out.append((glsl_type, match.group(1), int(match.group(2)) if match.group(2) else None))
    return out


def _structs(text: str) -> dict[str, list[tuple[str, str, int | None]]]:
    return {m.group(1): _declarations(m.group(2)) for m in re.finditer(r"\bstruct\s+(\w+)\s*\{([^}]*)\}\s*;", text)}


def _uniform_blocks(text: str) -> dict[str, list[tuple[str, str, int | None]]]:
    pattern = r"layout\s*\(([^)]*)\)\s*uniform\s+(\w+)\s*\{([^}]*)\}"
    blocks = {}
    for match in re.finditer(pattern, text):
        assert "std140" in match.group(1), f"{match.group(2)} is not std140"
        blocks[match.group(2)] = _declarations(match.group(3))
    return blocks


def _alignment_and_size(glsl_type: str, structs: dict) -> tuple[int, int]:
    """std140 base alignment and size of one (non-array) value of a GLSL type."""
    basic = _glsl_type(glsl_type)
    if basic is not None:
        _, components, columns = basic
        if columns > 1:            # a matrix: an array of column vectors, each rounded up to a vec4
            return 16, 16 * columns
        alignment = {1: 4, 2: 8, 3: 16, 4: 16}[components]
        return alignment, 4 * components
    assert glsl_type in structs, f"unknown GLSL type {glsl_type}"
    members = _layout(structs[glsl_type], structs)
    alignment = _round(max(_member_alignment(t, a, structs) for t, _, a in structs[glsl_type]), 16)
    return alignment, _round(members[-1].offset + members[-1].size, alignment)


def _member_alignment(glsl_type: str, array: int | None, structs: dict) -> int:
    alignment, _ = _alignment_and_size(glsl_type, structs)
    return _round(alignment, 16) if array is not None else alignment


def _layout(declarations, structs: dict) -> list[Member]:
    """The std140 offsets of a block's or a struct's members (the GLSL spec, 7.6.2.2)."""
    members, offset = [], 0
    for glsl_type, name, array in declarations:
        alignment, size = _alignment_and_size(glsl_type, structs)
        stride = None
        if array is not None:
            alignment = _round(alignment, 16)
            stride = _round(size, 16)
            size = stride * array
        offset = _round(offset, alignment)
        members.append(Member(name, glsl_type, array, offset, size, stride))
        offset += size
        if _glsl_type(glsl_type) is None or array is not None:
            offset = _round(offset, 16)     # after a struct or an array, the next member starts on a vec4
    return members


def _check_value(where: str, glsl_type: str, field: np.dtype, structs: dict, dtypes: dict) -> None:
    """One value of ``glsl_type`` against the dtype that holds it."""
    basic = _glsl_type(glsl_type)
    if basic is None:
        assert field == dtypes[glsl_type], f"{where}: {field} is not gpu_layout's {glsl_type}"
        _check_struct(glsl_type, structs[glsl_type], field, structs, dtypes)
        return
    scalar, components, columns = basic
    if field.names is not None:
        # A vector whose components gpu_layout names (e.g. params: shininess, opacity, phase).
        assert columns == 1, where
        for name in field.names:
            sub, offset = field.fields[name][:2]
            assert sub.base == np.dtype(scalar), f"{where}.{name}: {sub.base}, the GLSL is {glsl_type}"
            assert offset % 4 == 0 and offset + sub.itemsize <= 4 * components, f"{where}.{name}: outside"
        return
    expected = (components,) if columns == 1 else (columns, components)
    assert field.base == np.dtype(scalar), f"{where}: {field.base}, the GLSL is {glsl_type}"
    assert (field.shape or (1,)) == expected, f"{where}: shape {field.shape}, the GLSL is {glsl_type}"


def _check_struct(name: str, declarations, dtype: np.dtype, structs: dict, dtypes: dict) -> None:
    members = _layout(declarations, structs)
    assert list(dtype.names) == [m.name for m in members], (
        f"{name}: gpu_layout has {list(dtype.names)}, the GLSL {[m.name for m in members]}")
    for member in members:
        field, offset = dtype.fields[member.name][:2]
        where = f"{name}.{member.name}"
        assert offset == member.offset, f"{where}: gpu_layout offset {offset}, std140 {member.offset}"
        assert field.itemsize == member.size, f"{where}: gpu_layout size {field.itemsize}, std140 {member.size}"
        if member.array is not None:
            assert field.shape == (member.array,), f"{where}: shape {field.shape}, the GLSL [{member.array}]"
            assert field.base.itemsize == member.stride, f"{where}: element {field.base.itemsize} bytes"
            _check_value(where, member.glsl_type, field.base, structs, dtypes)
        else:
            _check_value(where, member.glsl_type, field, structs, dtypes)
    size = _round(members[-1].offset + members[-1].size, 16)
    assert dtype.itemsize == size, f"{name}: gpu_layout {dtype.itemsize} bytes, std140 {size}"


def test_every_uniform_block_is_declared_with_its_std140_offsets():
    seen = set()
    for shader, text in _sources():
        structs = _structs(text)
        for name, declarations in _uniform_blocks(text).items():
            assert name in gpu_layout.UNIFORM_BLOCKS, f"{shader}: uniform block {name} is not in gpu_layout"
            _check_struct(name, declarations, gpu_layout.UNIFORM_BLOCKS[name], structs, gpu_layout.STRUCTS)
            seen.add(name)
    assert seen == set(gpu_layout.UNIFORM_BLOCKS)


def test_the_std140_rules_here_are_the_spec_s():
    """This file's layout rules on the cases that differ from C's packing."""
    structs = {"S": [("vec3", "a", None), ("float", "b", None), ("vec2", "c", None)]}
    members = _layout([("float", "x", None), ("vec3", "v", None), ("float", "f", None), ("mat4", "m", None),
                       ("float", "a", 3), ("S", "s", 2), ("float", "after", None)], structs)
    assert [(m.name, m.offset, m.size) for m in members] == [
        ("x", 0, 4), ("v", 16, 12), ("f", 28, 4), ("m", 32, 64), ("a", 96, 48), ("s", 144, 64), ("after", 208, 4)]


def test_the_sizes_the_renderer_binds():
    assert (VERTEX.itemsize, gpu_layout.VERTEX_BYTES, gpu_layout.INDEX_BYTES) == (32, 32, 4)
    assert OBJECT_DATA.itemsize == gpu_layout.OBJECT_DATA_BYTES == 288
    assert FRAME_DATA.itemsize == gpu_layout.FRAME_DATA_BYTES == 112 + 48 * gpu_layout.MAX_LIGHTS
    assert FLAG_PARAMETERS.itemsize == gpu_layout.FLAG_PARAMETER_BYTES == 48
    assert LIGHT.itemsize == 48


def _covered_bytes(dtype: np.dtype) -> set[int]:
    if dtype.subdtype is not None:
        base, shape = dtype.subdtype
        inner = _covered_bytes(base)
        return {k * base.itemsize + b for k in range(int(np.prod(shape))) for b in inner}
    if dtype.names is None:
        return set(range(dtype.itemsize))
    covered = set()
    for name in dtype.names:
        field, offset = dtype.fields[name][:2]
        covered |= {offset + b for b in _covered_bytes(field)}
    return covered


@pytest.mark.parametrize("name", ["VERTEX", "LIGHT", "FRAME_DATA", "OBJECT_DATA", "FLAG_PARAMETERS"])
def test_no_dtype_has_holes(name):
    """numpy's copies of a structured array (np.repeat, fancy indexing) leave the
    bytes between fields undefined; every byte of a block is a field, so an
    uploaded block is the same bytes every frame."""
    dtype = getattr(gpu_layout, name)
    assert _covered_bytes(dtype) == set(range(dtype.itemsize))
    blocks = np.zeros(3, dtype)
    assert not np.repeat(blocks[:1], 5).view(np.uint8).any() and not blocks[[0, 2, 1, 0]].view(np.uint8).any()


def test_a_moved_member_is_caught():
    """The check above fails when the GLSL and the dtype disagree."""
    text = _preprocessed(GLSL / "phong.frag", False)
    declarations = _uniform_blocks(text)["ObjectData"]
    swapped = declarations[:3] + [declarations[4], declarations[3]] + declarations[5:]
    with pytest.raises(AssertionError, match="ObjectData"):
        _check_struct("ObjectData", swapped, OBJECT_DATA, _structs(text), gpu_layout.STRUCTS)


# -- the vertex buffer ----------------------------------------------------------

def test_the_scene_s_limits_are_the_layout_s():
    """The loader's light limit and memory arithmetic use the same sizes."""
    from vkpipe import scene

    assert (scene.MAX_LIGHTS, scene.VERTEX_BYTES, scene.INDEX_BYTES) == (
        gpu_layout.MAX_LIGHTS, gpu_layout.VERTEX_BYTES, gpu_layout.INDEX_BYTES)


def test_the_vertex_inputs_are_the_vertex_dtype():
    pattern = r"layout\s*\(\s*location\s*=\s*(\d+)\s*\)\s*in\s+(\w+)\s+(\w+)\s*;"
    vertex_shaders = [(shader, text) for shader, text in _sources() if shader.split()[0].endswith(".vert")]
    checked = 0
    for shader, text in vertex_shaders:
        inputs = sorted((int(loc), glsl_type, name) for loc, glsl_type, name in re.findall(pattern, text))
        if not inputs:
            continue            # fullscreen.vert: no vertex buffer
        assert [loc for loc, _, _ in inputs] == list(range(len(VERTEX.names))), shader
        for (_, glsl_type, name), field in zip(inputs, VERTEX.names):
            assert name == f"in_{field}", f"{shader}: location of {name} holds VERTEX's {field}"
            scalar, components, _ = _glsl_type(glsl_type)
            dtype = VERTEX.fields[field][0]
            assert (dtype.base, dtype.shape) == (np.dtype(scalar), (components,)), f"{shader}: {name}"
        checked += 1
    assert checked >= 2


def test_the_pipelines_vertex_attributes_are_the_vertex_dtype():
    import vulkan as vk

    from vkpipe.vk import pipeline

    formats = {(np.dtype("<f4"), 2): vk.VK_FORMAT_R32G32_SFLOAT, (np.dtype("<f4"), 3): vk.VK_FORMAT_R32G32B32_SFLOAT}
    expected = tuple((location, formats[VERTEX.fields[name][0].base, VERTEX.fields[name][0].shape[0]],
                      VERTEX.fields[name][1]) for location, name in enumerate(VERTEX.names))
    assert tuple(pipeline.VERTEX_ATTRIBUTES) == expected
    assert pipeline.VERTEX_STRIDE == gpu_layout.VERTEX_BYTES


def test_the_flag_kernel_writes_the_vertex_layout():
    """flag.comp writes two vec4 per vertex: px py pz nx | ny nz u v."""
    text = _preprocessed(GLSL / "flag.comp", False)
    assert re.search(r"buffer\s+Vertices\s*\{\s*vec4\s+vertices\[\]\s*;", text)
    assert "vertices[2u * k]= vec4(position, normal . x)" in text.replace("\n", " ")
    assert VERTEX.itemsize == 2 * 16
    assert [VERTEX.fields[name][1] for name in VERTEX.names] == [0, 12, 24]


@pytest.mark.parametrize("constants", [0, 2, 3, 64])
def test_a_generated_formula_kernel_reads_the_formula_block(constants):
    """vkpipe/formula_glsl.py's kernels: their Formula block is gpu_layout's, for any
    number of values (the constants, frame and t, four to a vec4), and they write the
    vertex layout flag.comp writes."""
    from vkpipe import formula_glsl

    names = [f"c{k}" for k in range(constants)]
    variables = ("u", "v", *names, "frame", "t")
    source = formula_glsl.kernel_source(("u", "v", " + ".join(["u", *names])), variables)
    text = re.sub(r"//[^\n]*", "", source)
    ((name, declarations),) = _uniform_blocks(text).items()
    members = _layout(declarations, {})
    vectors = formula_glsl.value_vectors(len(names) + 2)
    dtype = gpu_layout.formula_parameter_dtype(vectors)
    assert name == "Formula" and [m.name for m in members] == list(dtype.names) == ["grid", "values"]
    grid, values = members
    assert (grid.glsl_type, grid.offset, grid.size) == ("uvec4", dtype.fields["grid"][1], 16)
    assert dtype.fields["grid"][0].names == ("m", "n", "vertex_count", "flipped")
    assert all(dtype.fields["grid"][0].fields[k][0] == np.uint32 for k in dtype.fields["grid"][0].names)
    assert (values.glsl_type, values.array, values.stride) == ("vec4", vectors, 16)
    assert values.offset == dtype.fields["values"][1] and values.size == dtype.fields["values"][0].itemsize
    assert dtype.fields["values"][0].base == np.float32
    assert dtype.itemsize == _round(values.offset + values.size, 16)
    assert re.search(r"buffer\s+Vertices\s*\{\s*vec4\s+vertices\[\]\s*;", text)
    assert "vertices[2u * k] = vec4(position, normal.x);" in text
    assert "vertices[2u * k + 1u] = vec4(normal.yz, uv);" in text


def test_blocks_upload_as_float_words():
    data = gpu_layout.object_data(2)
    data["kd"][1, :3] = 0.25
    data["params"]["opacity"][1] = 0.5
    data["texture_params"]["checker"][1] = 8.0, 4.0
    data["mvp"][1] = np.arange(16.0).reshape(4, 4).T       # column-major: column 0 first
    rows = gpu_layout.words(data)
    assert rows.shape == (2, 72) and np.shares_memory(rows, data)
    assert rows[1, 48:51].tolist() == [0.25] * 3 and rows[1, 61] == 0.5 and rows[1, 65:67].tolist() == [8.0, 4.0]
    assert rows[1, 0:16].tolist() == np.arange(16.0).reshape(4, 4).T.reshape(-1).tolist()
    assert gpu_layout.words(data, "mvp", "normal_matrix").shape == (2, 48)
    assert gpu_layout.words(data, "kd", "ka").shape == (2, 12)
    frame = gpu_layout.frame_data()
    frame["counts"]["light_count"] = 3
    frame["depth_peel"]["direction"] = -1.0
    assert gpu_layout.words(frame).shape == (FRAME_DATA.itemsize // 4,)
    assert gpu_layout.words(frame)[4:8].view(np.int32).tolist() == [3, 0, 0, 0]
    assert gpu_layout.words(frame)[-19] == -1.0


# -- #define values ----------------------------------------------------------------

def test_the_defines_the_cpu_side_uses_are_the_shaders():
    defined: dict[str, set[int]] = {}
    for path in sorted(p for p in GLSL.rglob("*") if p.is_file()):
        for name, value in re.findall(r"^\s*#define\s+(\w+)\s+(\d+)\s*(?://.*)?$", path.read_text(), re.M):
            defined.setdefault(name, set()).add(int(value))
    assert {name: defined.get(name) for name in gpu_layout.DEFINES} == {
        name: {value} for name, value in gpu_layout.DEFINES.items()}


# -- specialization constants --------------------------------------------------------

_CONSTANT = re.compile(r"layout\s*\(\s*constant_id\s*=\s*([\d\s+]+)\)\s*const\s+(\w+)\s+(\w+)\s*=\s*([^;]+);")


def _literal(glsl_type: str, text: str):
    text = text.strip()
    if glsl_type == "bool":
        assert text in ("true", "false"), text
        return text == "true"
    return float(text) if glsl_type == "float" else int(text.rstrip("uU"))


def _declared_constants() -> dict[str, dict[str, tuple[int, str, object]]]:
    """shader -> {name: (constant_id, type, default)} as the preprocessed GLSL declares them."""
    out = {}
    for shader, text in _sources():
        constants = {}
        for id_text, glsl_type, name, default in _CONSTANT.findall(text):
            constant_id = sum(int(term) for term in id_text.split("+"))
            constants[name] = (constant_id, glsl_type, _literal(glsl_type, default))
        out[shader] = constants
    return out


def _family(constants: dict) -> SpecializationConstants | None:
    families = [family for family in FAMILIES if set(constants) & set(family.names)]
    assert len(families) <= 1, f"{sorted(constants)} mixes families"
    return families[0] if families else None


def test_every_specialization_constant_is_in_the_table_with_its_id_type_and_default():
    used: dict[int, set[str]] = {id(family): set() for family in FAMILIES}
    for shader, constants in _declared_constants().items():
        family = _family(constants)
        if family is None:
            assert not constants, f"{shader}: {sorted(constants)} are in no table of gpu_layout"
            continue
        for name, declared in constants.items():
            assert name in family.ids, f"{shader}: constant {name} is not in gpu_layout"
            assert declared == (family.ids[name], family.types[name], family.defaults[name]), (
                f"{shader}: {name} is {declared}, gpu_layout says "
                f"{(family.ids[name], family.types[name], family.defaults[name])}")
        used[id(family)] |= set(constants)
    for family in FAMILIES:
        assert used[id(family)] == set(family.names), f"declared in no shader: {set(family.names) - used[id(family)]}"


def test_the_surface_shaders_see_every_surface_constant():
    """Both stages of a surface program get the same words: each declares the whole table."""
    declared = _declared_constants()
    for shader in ("surface.vert", "gouraud.vert", "phong.frag", "flat.frag", "npr.frag", "gouraud.frag"):
        missing = set(SURFACE_CONSTANTS.names) - set(declared[shader])
        assert not missing or missing == {"PASS"} and shader.endswith(".vert"), (shader, missing)


def test_specialization_words_by_name():
    words = specialization({"LIGHT_COUNT": 2, "AFFINE_TEXTURE": True, "KD_R": 0.5, "OPACITY": -0.0,
                            "VERTEX_SOURCE": gpu_layout.VERTEX_FROM_FLAG})
    ids = SURFACE_CONSTANTS.ids
    assert len(words) == len(SURFACE_CONSTANTS) == max(ids.values()) + 1
    assert words[ids["LIGHT_COUNT"]] == 2 and words[ids["AFFINE_TEXTURE"]] == 1
    assert words[ids["KD_R"]] == 0x3F000000
    assert words[ids["OPACITY"]] == np.array(-0.0, np.float32).view(np.int32)   # the sign of a zero kept
    assert words[ids["VERTEX_SOURCE"]] == 1
    assert sum(1 for word in words if word) == 5       # the rest 0
    assert SURFACE_CONSTANTS.value(words, "KD_R") == 0.5 and SURFACE_CONSTANTS.value(words, "AFFINE_TEXTURE")
    changed = SURFACE_CONSTANTS.replace(words, PASS=gpu_layout.PASS_PEEL)
    assert changed[ids["PASS"]] == 2 and changed[:4] == words[:4] and changed[5:] == words[5:]
    bits = specialization({"PASS": 1}, float_bits={"KD_R": 0x3F000000, "OPACITY": -0x80000000})
    assert (bits[ids["PASS"]], bits[ids["KD_R"]], bits[ids["OPACITY"]]) == (1, 0x3F000000, -0x80000000)
    with pytest.raises(KeyError, match="PASS"):
        specialization({}, float_bits={"PASS": 1})
    assert specialization({"COMPOSITE": 1}, COMPOSITE_CONSTANTS) == (1,)
    with pytest.raises(KeyError, match="NOPE"):
        specialization({"NOPE": 1})
    with pytest.raises(ValueError, match="LIGHT_COUNT"):
        specialization({"LIGHT_COUNT": 1 << 31})


def test_the_folded_groups_are_float_constants_of_the_table():
    """folding.py names each group's values (in any ids: a new one may go at the end)."""
    groups = [gpu_layout.EYE, gpu_layout.MATERIAL, *gpu_layout.LIGHTS, *gpu_layout.WINDOW_TO_WORLD]
    names = [name for group in groups for name in group]
    assert len(set(names)) == len(names)
    assert all(SURFACE_CONSTANTS.types[name] == "float" for name in names)
    assert len(gpu_layout.LIGHTS) == gpu_layout.MAX_FOLDED_LIGHTS


def _spirv_member_offsets(path: Path) -> dict[str, dict[str, int]]:
    """Struct name -> {member name: Offset} as glslang laid the committed SPIR-V out."""
    words = np.frombuffer(path.read_bytes(), dtype="<u4")
    names, member_names, offsets, at = {}, {}, {}, 5
    while at < len(words):
        count, opcode = int(words[at]) >> 16, int(words[at]) & 0xFFFF
        operands = words[at + 1:at + count]
        if opcode == 5:                                    # OpName
            names[int(operands[0])] = operands[1:].tobytes().split(b"\0", 1)[0].decode()
        elif opcode == 6:                                  # OpMemberName
            member_names[int(operands[0]), int(operands[1])] = operands[2:].tobytes().split(b"\0", 1)[0].decode()
        elif opcode == 72 and int(operands[2]) == 35:     # OpMemberDecorate ... Offset
            offsets[int(operands[0]), int(operands[1])] = int(operands[3])
        at += count
    out: dict[str, dict[str, int]] = {}
    for (target, member), offset in offsets.items():
        out.setdefault(names[target], {})[member_names[target, member]] = offset
    return out


@pytest.mark.parametrize("spirv", ["phong.frag.spv", "flag.comp.spv"])
def test_the_compiled_offsets_are_the_dtypes(spirv):
    """The same offsets from glslang's own layout of the committed SPIR-V (a check on
    this file's std140 rules as much as on gpu_layout)."""
    compiled = _spirv_member_offsets(ROOT / "spirv" / spirv)
    dtypes = {**gpu_layout.UNIFORM_BLOCKS, **gpu_layout.STRUCTS}
    checked = 0
    for name, members in compiled.items():
        if name not in dtypes:
            continue            # a storage buffer (flag.comp's Vertices)
        assert members == {field: dtypes[name].fields[field][1] for field in dtypes[name].names}, name
        checked += 1
    assert checked >= (3 if spirv.startswith("phong") else 1)
