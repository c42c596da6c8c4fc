"""Triangle meshes: MeshShape from arrays, and mesh files (OBJ, PLY, STL, glTF/GLB) read
with trimesh into it: the arrays kept as the file has them, the normals rules, closed
detection, the content cache, and every bad input as one line with its key path.

Expected values are written out by hand (the files are written here, byte by byte or
with trimesh's exporters), never taken from the code under test."""
from __future__ import annotations

import json
import math
import struct
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from vkpipe.errors import SceneError
from vkpipe.scene import load_scene, parse_scene
from vkpipe.shapes import SHAPES, mesh_files
from vkpipe.shapes.mesh import MeshShape

from mesh_samples import TETRA_F, TETRA_P, fresh_cache  # noqa: F401  (fresh_cache: autouse)

trimesh = pytest.importorskip("trimesh")

ROOT = Path(__file__).resolve().parent.parent
HEADER = '[camera]\neye = [0, 0, 4]\n[[object]]\nsurface = "mesh"\n'


def ascii_ply(positions, faces, normals=None) -> bytes:
    names = ["x", "y", "z"] + (["nx", "ny", "nz"] if normals is not None else [])
    lines = ["ply", "format ascii 1.0", f"element vertex {len(positions)}",
             *(f"property float {n}" for n in names), f"element face {len(faces)}",
             "property list uchar int vertex_indices", "end_header"]
    rows = positions if normals is None else np.concatenate([positions, normals], axis=1)
    lines += [" ".join(f"{x:.9g}" for x in row) for row in rows]
    lines += ["3 " + " ".join(str(int(i)) for i in face) for face in faces]
    return ("\n".join(lines) + "\n").encode()


def load_text(tmp_path: Path, body: str) -> object:
    """The first object of a scene file in tmp_path with the mesh keys ``body``."""
    scene = tmp_path / "scene.toml"
    scene.write_text(HEADER + body)
    return load_scene(scene).objects[0]


def error_of(tmp_path: Path, body: str, **image) -> SceneError:
    extra = "".join(f"[image]\n{k} = {json.dumps(v)}\n" for k, v in image.items())
    scene = tmp_path / "scene.toml"
    scene.write_text(extra + HEADER + body)
    with pytest.raises(SceneError) as raised:
        load_scene(scene)
    error = raised.value
    assert len(str(error).splitlines()) == 1 and "Traceback" not in str(error)
    assert str(error).startswith(f"{scene}:")       # the scene file and line come first
    return error


# -- the shape from arrays --------------------------------------------------------------

def test_mesh_is_a_registered_shape_without_a_grid():
    cls = SHAPES["mesh"]
    assert cls is MeshShape and cls.object_keys == ("file", "normals") and cls.gridded is False
    assert cls.parameters == {} and cls.orientation == 1


def test_arrays_are_kept_read_only_with_their_counts():
    m = MeshShape(TETRA_P, TETRA_F.reshape(-1), uvs=TETRA_P[:, :2])
    assert m.positions.dtype == np.float32 and m.positions.shape == (4, 3)
    assert m.indices.dtype == np.uint32 and m.indices.shape == (12,)
    np.testing.assert_array_equal(m.indices, TETRA_F.reshape(-1))
    np.testing.assert_array_equal(m.uvs, TETRA_P[:, :2])
    assert m.has_uvs and (m.triangle_count, m.vertex_count) == (4, 4)
    assert m.nbytes == 4 * 32 + 12 * 4
    for a in (m.positions, m.normals, m.uvs, m.indices):
        assert not a.flags.writeable
    plain = MeshShape(TETRA_P, TETRA_F)
    assert not plain.has_uvs and not plain.uvs.any() and plain.uvs.shape == (4, 2)


def test_the_arrays_are_copied_and_equality_is_by_content():
    p = TETRA_P.copy()
    m = MeshShape(p, TETRA_F)
    p[0] = 5.0
    assert m.positions[0].tolist() == [0.0, 0.0, 0.0]
    assert m == MeshShape(TETRA_P, TETRA_F) and hash(m) == hash(MeshShape(TETRA_P, TETRA_F))
    assert m != MeshShape(TETRA_P * 2, TETRA_F)


def test_bounding_sphere_contains_every_vertex():
    rng = np.random.default_rng(3)
    p = rng.normal(size=(200, 3)) * [3.0, 1.0, 0.2] + [5.0, -2.0, 1.0]
    m = MeshShape(p, rng.integers(0, 200, size=(50, 3)))
    centre, radius = m.bounding_sphere()
    assert (np.linalg.norm(p - centre, axis=1) <= radius).all()
    assert radius <= np.linalg.norm(p - p.mean(axis=0), axis=1).max() * 2     # not absurdly loose


def test_a_mesh_has_no_r_of_u_v():
    m = MeshShape(TETRA_P, TETRA_F)
    for call in (m.position, m.derivatives, m.second_derivatives, m.normal):
        with pytest.raises(TypeError, match="a mesh has no r"):
            call(0.5, 0.5)
    assert m.with_params({}) is m


@pytest.mark.parametrize("arguments, key, words", [
    ({"positions": [[0, 0, math.nan], [1, 0, 0], [0, 1, 0]], "indices": [0, 1, 2]}, "positions", "vertex 0"),
    ({"positions": [[0, 0, 0], [1, 0, math.inf], [0, 1, 0]], "indices": [0, 1, 2]}, "positions", "vertex 1"),
    ({"positions": [[0, 0, 0], [1, 0, 2e9], [0, 1, 0]], "indices": [0, 1, 2]}, "positions", "magnitude"),
    ({"positions": [[0, 0, 0], [1, 0, 1e39], [0, 1, 0]], "indices": [0, 1, 2]}, "positions", "magnitude: vertex 1 ="),
    ({"positions": np.zeros((4, 2)), "indices": [0, 1, 2]}, "positions", "shape (V, 3)"),
    ({"positions": np.zeros((0, 3)), "indices": [0, 1, 2]}, "positions", "empty"),
    ({"positions": TETRA_P, "indices": [0, 1, 4]}, "indices", "index 2 is 4, with 4 vertices"),
    ({"positions": TETRA_P, "indices": [0, -1, 2]}, "indices", "out of range"),
    ({"positions": TETRA_P, "indices": [0, 1, 2, 3]}, "indices", "not a multiple of 3"),
    ({"positions": TETRA_P, "indices": []}, "indices", "empty"),
    ({"positions": TETRA_P, "indices": [0.0, 1.0, 2.0]}, "indices", "integers"),
    ({"positions": TETRA_P, "indices": [0, 0, 1]}, "indices", "non-zero area"),
    ({"positions": TETRA_P, "indices": TETRA_F, "normals": np.ones((3, 3))}, "normals", "shape (4, 3)"),
    ({"positions": TETRA_P, "indices": TETRA_F, "normals": np.full((4, 3), math.nan)}, "normals", "NaN"),
    ({"positions": TETRA_P, "indices": TETRA_F, "normals": "smoth"}, "normals", "smooth"),
    ({"positions": TETRA_P, "indices": TETRA_F, "uvs": np.ones((4, 3))}, "uvs", "shape (4, 2)"),
    ({"positions": TETRA_P, "indices": TETRA_F, "uvs": np.full((4, 2), math.inf)}, "uvs", "NaN or infinite"),
])
def test_bad_arrays_are_scene_errors_at_their_argument(arguments, key, words):
    with pytest.raises(SceneError) as raised, warnings.catch_warnings():
        warnings.simplefilter("error")          # and no numpy warning on the way
        MeshShape(**arguments)
    assert raised.value.key_path == key and words in str(raised.value)
    assert len(str(raised.value).splitlines()) == 1


# -- normals ------------------------------------------------------------------------

# A folded pair: triangle A (0, 1, 2) in the plane z = 0 (area 1/2, normal +z) and
# triangle B (0, 3, 1) in the plane y = 0 (area 1, normal +y), sharing the edge 0-1.
FOLD_P = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 2]], dtype=np.float64)
FOLD_F = np.array([[0, 1, 2], [0, 3, 1]])
# Area-weighted by hand: 2·area·n summed: (0, 0, 1) + (0, 2, 0) at vertices 0 and 1.
FOLD_SMOOTH = np.array([[0, 2 / math.sqrt(5), 1 / math.sqrt(5)]] * 2 + [[0, 0, 1], [0, 1, 0]])


def test_smooth_normals_are_area_weighted(tmp_path):
    np.testing.assert_allclose(MeshShape(FOLD_P, FOLD_F).normals, FOLD_SMOOTH, atol=1e-7)
    (tmp_path / "fold.ply").write_bytes(ascii_ply(FOLD_P, FOLD_F))
    for rule in ("file", "smooth"):       # the file has no normals: "file" computes them
        m = MeshShape.from_file(tmp_path / "fold.ply", normals=rule)
        np.testing.assert_allclose(m.normals, FOLD_SMOOTH, atol=1e-7)


def test_file_normals_are_kept_normalized_and_smooth_ignores_them(tmp_path):
    odd = np.array([[2, 0, 0], [0, 0, -3], [0, 0.5, 0], [1, 1, 0]], dtype=np.float64)
    (tmp_path / "fold.ply").write_bytes(ascii_ply(FOLD_P, FOLD_F, normals=odd))
    m = MeshShape.from_file(tmp_path / "fold.ply")
    np.testing.assert_allclose(m.normals, [[1, 0, 0], [0, 0, -1], [0, 1, 0], [0.5 ** 0.5, 0.5 ** 0.5, 0]],
                               atol=1e-7)
    np.testing.assert_allclose(MeshShape.from_file(tmp_path / "fold.ply", "smooth").normals, FOLD_SMOOTH,
                               atol=1e-7)


def test_flat_normals_give_each_triangle_its_own_vertices():
    m = MeshShape(FOLD_P, FOLD_F, normals="flat", uvs=FOLD_P[:, 1:])
    assert m.vertex_count == 6 and m.indices.tolist() == list(range(6))
    np.testing.assert_array_equal(m.positions, FOLD_P[[0, 1, 2, 0, 3, 1]])
    np.testing.assert_array_equal(m.uvs, FOLD_P[[0, 1, 2, 0, 3, 1]][:, 1:])
    np.testing.assert_array_equal(m.normals, [[0, 0, 1]] * 3 + [[0, 1, 0]] * 3)


def test_smooth_normals_keep_a_seam_the_file_keeps(tmp_path):
    # The point (1, 0, 0) has texture coordinate 2 in A and 4 in B: two vertices, each
    # with its own triangle's normal; vertex 0 is shared, with one texture coordinate.
    obj = ("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 2\nvt 0 0\nvt 1 0\nvt 0 1\nvt 0.5 0.5\n"
           "f 1/1 2/2 3/3\nf 1/1 4/3 2/4\n")
    (tmp_path / "seam.obj").write_text(obj)
    m = MeshShape.from_file(tmp_path / "seam.obj")
    assert m.vertex_count == 5                    # the file's seam is kept
    at = {tuple(p): [] for p in m.positions.tolist()}
    for k, p in enumerate(m.positions.tolist()):
        at[tuple(p)].append(m.normals[k].tolist())
    np.testing.assert_allclose(at[(0.0, 0.0, 0.0)], [FOLD_SMOOTH[0]], atol=1e-7)
    np.testing.assert_allclose(sorted(at[(1.0, 0.0, 0.0)]), [[0, 0, 1], [0, 1, 0]], atol=1e-7)


def test_a_triangle_soup_is_smoothed_by_position():
    """No two triangles share a vertex (STL's layout): "smooth" sums by position, as
    the folded pair with shared vertices does."""
    soup = MeshShape(FOLD_P[FOLD_F.reshape(-1)], np.arange(6))
    np.testing.assert_allclose(soup.normals, FOLD_SMOOTH[FOLD_F.reshape(-1)], atol=1e-7)


# -- formats ------------------------------------------------------------------------

@pytest.mark.parametrize("encoding", ["binary", "ascii"])
def test_ply_binary_and_ascii(tmp_path, encoding):
    sphere = trimesh.creation.icosphere(subdivisions=2)
    data = trimesh.exchange.ply.export_ply(trimesh.Trimesh(sphere.vertices, sphere.faces, process=False),
                                           encoding=encoding, vertex_normal=False)
    (tmp_path / "ico.ply").write_bytes(data)
    m = MeshShape.from_file(tmp_path / "ico.ply")
    np.testing.assert_allclose(m.positions, sphere.vertices, atol=1e-6)
    np.testing.assert_array_equal(m.indices, sphere.faces.reshape(-1))
    assert m.closed and not m.has_uvs
    # The smooth normals of a fine icosphere point nearly along the vertex (radius 1).
    assert (np.einsum("ij,ij->i", m.normals, sphere.vertices) > 0.99).all()


def test_binary_stl_is_closed_by_position_and_flat_by_its_facets(tmp_path):
    box = trimesh.creation.box(extents=[2.0, 1.0, 0.5])
    (tmp_path / "box.stl").write_bytes(trimesh.exchange.stl.export_stl(box))
    m = MeshShape.from_file(tmp_path / "box.stl")
    assert (m.vertex_count, m.triangle_count) == (36, 12)      # STL repeats every corner
    assert m.closed            # watertight once its corners are matched by position
    # normals = "file": the facets' normals, the box's six axis directions, outward.
    faces = m.positions[m.indices].reshape(-1, 3, 3)
    outward = np.sign(faces.mean(axis=1)) * (np.abs(faces.mean(axis=1)) > [0.99, 0.49, 0.24])
    np.testing.assert_array_equal(m.normals[m.indices].reshape(-1, 3, 3), np.repeat(outward[:, None], 3, axis=1))
    # normals = "smooth": a corner's normal leans toward the corner, the same at each copy.
    smooth = MeshShape.from_file(tmp_path / "box.stl", normals="smooth")
    corner = np.flatnonzero((smooth.positions == [1.0, 0.5, 0.25]).all(axis=1))
    assert len(corner) >= 3 and (smooth.normals[corner] > 0).all()
    assert np.ptp(smooth.normals[corner], axis=0).max() == 0


def test_glb_with_two_meshes_is_one_mesh_with_node_transforms(tmp_path):
    box = trimesh.creation.box(extents=[1.0, 1.0, 1.0])
    tetra = trimesh.Trimesh(TETRA_P, TETRA_F, process=False)
    scene = trimesh.Scene()
    scene.add_geometry(box, node_name="box", transform=trimesh.transformations.translation_matrix([3, 0, 0]))
    mirror = np.diag([-1.0, 1.0, 1.0, 1.0])          # a mirror: its winding must be turned back
    scene.add_geometry(tetra, node_name="tetra", transform=mirror)
    (tmp_path / "two.glb").write_bytes(scene.export(file_type="glb"))
    m = MeshShape.from_file(tmp_path / "two.glb")
    assert (m.vertex_count, m.triangle_count) == (8 + 4, 12 + 4)
    expected = np.concatenate([box.vertices + [3, 0, 0], TETRA_P * [-1, 1, 1]])
    got = m.positions[np.lexsort(m.positions.T)]
    np.testing.assert_allclose(got, expected[np.lexsort(expected.T)], atol=1e-6)
    assert m.closed            # both solids closed and outward, the mirrored one too


def test_gltf_with_an_external_buffer_is_keyed_by_that_buffer_too(tmp_path):
    files = trimesh.Scene([trimesh.Trimesh(TETRA_P, TETRA_F, process=False)]).export(file_type="gltf")
    for name, data in files.items():
        (tmp_path / name).write_bytes(data)
    gltf = tmp_path / next(name for name in files if name.endswith(".gltf"))
    first = MeshShape.from_file(gltf)
    np.testing.assert_allclose(np.sort(first.positions, axis=0), np.sort(TETRA_P, axis=0))
    one = struct.pack("<f", 1.0)
    [buffer] = [tmp_path / name for name, data in files.items() if name.endswith(".bin") and one in data]
    data = bytearray(buffer.read_bytes())
    at = data.find(one)
    data[at:at + 4] = struct.pack("<f", 1.5)          # one coordinate moves; the .gltf is the same
    buffer.write_bytes(bytes(data))
    second = MeshShape.from_file(gltf)
    assert second is not first and second.positions.max() == 1.5


# -- closed and the cull default -------------------------------------------------------

def test_closed_needs_every_edge_twice_consistently_and_outward():
    assert MeshShape(TETRA_P, TETRA_F).closed
    assert not MeshShape(TETRA_P, TETRA_F[:3]).closed                 # a hole
    assert not MeshShape(TETRA_P, TETRA_F[:, ::-1]).closed            # wound inward
    flipped_one = TETRA_F.copy()
    flipped_one[0] = flipped_one[0, ::-1]
    assert not MeshShape(TETRA_P, flipped_one).closed                 # inconsistent winding
    doubled = np.concatenate([TETRA_F, TETRA_F[:1]])
    assert not MeshShape(TETRA_P, doubled).closed                     # an edge of three triangles
    assert MeshShape(TETRA_P, TETRA_F, normals="flat").closed         # unshared vertices, closed by position


def test_cull_default_is_back_for_a_closed_mesh_else_none(tmp_path):
    (tmp_path / "closed.ply").write_bytes(ascii_ply(TETRA_P, TETRA_F))
    (tmp_path / "open.ply").write_bytes(ascii_ply(TETRA_P, TETRA_F[:3]))
    assert load_text(tmp_path, 'file = "closed.ply"\n').cull == "back"
    assert load_text(tmp_path, 'file = "open.ply"\n').cull == "none"
    assert load_text(tmp_path, 'file = "closed.ply"\ncull = "none"\n').cull == "none"


def test_the_example_model_is_what_its_script_writes(tmp_path):
    sys.path.insert(0, str(ROOT / "examples" / "models"))
    try:
        import make_models
    finally:
        sys.path.pop(0)
    make_models.main(tmp_path)
    committed = ROOT / "examples" / "models" / "knot.ply"
    assert (tmp_path / "knot.ply").read_bytes() == committed.read_bytes()
    assert committed.stat().st_size < 300_000
    m = MeshShape.from_file(committed)
    assert m.closed and m.has_uvs and m.triangle_count == 2 * 160 * 16


# -- the cache -------------------------------------------------------------------------

def test_the_cache_is_by_content_not_path(tmp_path):
    data = ascii_ply(TETRA_P, TETRA_F)
    (tmp_path / "a.ply").write_bytes(data)
    (tmp_path / "b").mkdir()
    (tmp_path / "b" / "same.ply").write_bytes(data)
    first = MeshShape.from_file(tmp_path / "a.ply")
    assert MeshShape.from_file(tmp_path / "b" / "same.ply") is first
    assert MeshShape.from_file(tmp_path / "a.ply", normals="flat") is not first       # another rule
    (tmp_path / "a.ply").write_bytes(ascii_ply(TETRA_P * 2, TETRA_F))
    changed = MeshShape.from_file(tmp_path / "a.ply")
    assert changed is not first and changed.positions.max() == 2.0
    # Scene loads share it too.
    assert load_text(tmp_path, 'file = "b/same.ply"\n').shape is first


def test_objects_naming_one_file_read_it_once_per_scene(tmp_path, monkeypatch):
    write(tmp_path, "t.ply", ascii_ply(TETRA_P, TETRA_F))
    reads = []
    real_read = mesh_files._read
    monkeypatch.setattr(mesh_files, "_read", lambda *a: reads.append(a) or real_read(*a))
    objects = "".join(f'[[object]]\nsurface = "mesh"\nfile = "t.ply"\ntranslate = [{k}, 0, 0]\n' for k in range(50))
    scene = parse_scene(objects, base_dir=str(tmp_path))
    assert len(reads) == 1 and len({id(o.shape) for o in scene.objects}) == 1


def test_the_cache_is_bounded(tmp_path):
    for k in range(mesh_files.CACHE_ENTRIES + 3):
        (tmp_path / f"m{k}.ply").write_bytes(ascii_ply(TETRA_P * (k + 1), TETRA_F))
        MeshShape.from_file(tmp_path / f"m{k}.ply")
    assert len(mesh_files._cache) == mesh_files.CACHE_ENTRIES


# -- bad input in a scene file -----------------------------------------------------------

def write(tmp_path: Path, name: str, data: bytes | str) -> None:
    (tmp_path / name).write_bytes(data if isinstance(data, bytes) else data.encode())


BAD_FILES = {
    "missing": ("nope.ply", None, "file not found"),
    "directory": ("sub.ply", "dir", "is a directory"),
    "empty": ("empty.obj", b"", "is empty"),
    "unknown format": ("mesh.xyz", b"v 0 0 0\n", "not a mesh file vkpipe reads"),
    "not ply": ("text.ply", b"hello, this is not a PLY file\n", "cannot be read as PLY"),
    "truncated ply": ("cut.ply", ascii_ply(TETRA_P, TETRA_F)[:-40].replace(b"ascii", b"binary_little_endian"),
                      "cannot be read as PLY"),
    "garbage glb": ("noise.glb", bytes(range(256)) * 3, "cannot be read as GLB"),
    "garbage stl": ("noise.stl", bytes(range(7, 256)) * 3, "truncated binary STL"),
    "no triangles": ("points.ply", ascii_ply(TETRA_P, np.zeros((0, 3), int)), "no triangles"),
    "comments only": ("nothing.obj", b"# nothing here\n", "no triangles"),
    "nan vertex": ("nan.obj", b"v 0 0 nan\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "NaN or infinite"),
    "inf vertex": ("inf.ply", ascii_ply(TETRA_P, TETRA_F).replace(b"\n1 0 0\n", b"\ninf 0 0\n"), "NaN or infinite"),
    "index out of range ply": ("range.ply", ascii_ply(TETRA_P, [[0, 1, 9]]), "index out of range"),
    "index out of range obj": ("range.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 7\n", "out of range"),
    "truncated stl": ("cut.stl", bytes(80) + (10 ** 9).to_bytes(4, "little") + bytes(50),
                      "truncated binary STL: 134 bytes, its header says 1000000000 triangles"),
    "tiny stl": ("tiny.stl", b"\x00\x01\x02\x03\x04", "truncated binary STL: 5 bytes"),
    "obj index 0": ("zero.obj", b"v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1 2 3\nf 0 2 4\n",
                    "vertex index 0 (line 6); OBJ counts vertices from 1"),
}


@pytest.mark.parametrize("case", list(BAD_FILES))
def test_bad_mesh_files_are_one_line_at_the_file_key(tmp_path, case):
    name, data, words = BAD_FILES[case]
    if data == "dir":
        (tmp_path / name).mkdir()
    elif data is not None:
        write(tmp_path, name, data)
    error = error_of(tmp_path, f'file = "{name}"\n')
    assert error.key_path == "object[0].file" and error.line == 5
    assert words in error.message, str(error)


def test_a_fifo_or_a_link_loop_is_refused_without_waiting(tmp_path):
    import os
    os.mkfifo(tmp_path / "pipe.ply")                 # open() would wait for a writer
    error = error_of(tmp_path, 'file = "pipe.ply"\n')
    assert error.key_path == "object[0].file" and "not a regular file" in error.message
    os.symlink(tmp_path / "loop.ply", tmp_path / "loop.ply")
    error = error_of(tmp_path, 'file = "loop.ply"\n')
    assert error.key_path == "object[0].file" and "cannot be read" in error.message


@pytest.mark.parametrize("body, key, words", [
    ("", "object[0].file", "is required"),
    ("file = 3\n", "object[0].file", "must be a mesh file path"),
    ('file = ""\n', "object[0].file", "must be a mesh file path"),
    ('file = "t.ply"\nnormals = "smoth"\n', "object[0].normals", "did you mean 'smooth'?"),
    ('file = "t.ply"\nnormals = "Flat"\n', "object[0].normals", "did you mean 'flat'?"),
    ('file = "t.ply"\nnormals = true\n', "object[0].normals", 'one of "file", "smooth", "flat"'),
    ('file = "t.ply"\ntessellation = [8, 8]\n', "object[0].tessellation", "does not apply"),
    ('file = "t.ply"\nradius = 1.0\n', "object[0].radius", "not a known key"),
])
def test_bad_mesh_keys(tmp_path, body, key, words):
    write(tmp_path, "t.ply", ascii_ply(TETRA_P, TETRA_F))
    error = error_of(tmp_path, body)
    assert error.key_path == key and words in str(error), str(error)


def test_a_mesh_over_the_memory_budget_says_its_size(tmp_path):
    sphere = trimesh.creation.icosphere(subdivisions=2)          # 162 vertices, 320 triangles
    write(tmp_path, "ico.ply", trimesh.exchange.ply.export_ply(sphere, encoding="binary"))
    size = 162 * 32 + 320 * 3 * 4                                 # 9,024 bytes: 8.81 KiB
    error = error_of(tmp_path, 'file = "ico.ply"\n', memory_budget=size - 1)
    assert error.key_path == "object[0].file"
    assert "320 triangles" in error.message and "162 vertices" in error.message and "8.81 KiB" in error.message
    scene = tmp_path / "scene.toml"
    scene.write_text(f"[image]\nmemory_budget = {size}\n" + HEADER + 'file = "ico.ply"\n')
    assert load_scene(scene).objects[0].shape.triangle_count == 320       # at the budget: fits


def test_a_mesh_over_the_cap_on_one_vertex_buffer(tmp_path, monkeypatch):
    from vkpipe import scene_budget
    monkeypatch.setattr(scene_budget, "MAX_VERTEX_BYTES", 4 * 32 - 1)      # one byte short of 4 vertices
    write(tmp_path, "t.ply", ascii_ply(TETRA_P, TETRA_F))
    error = error_of(tmp_path, 'file = "t.ply"\n')
    assert error.key_path == "object[0].file"
    assert "4 vertices need 128 bytes of vertex memory" in error.message and "one vertex buffer" in error.message


def test_a_mesh_file_path_is_relative_to_the_scene_file(tmp_path, monkeypatch):
    (tmp_path / "models").mkdir()
    write(tmp_path, "models/t.ply", ascii_ply(TETRA_P, TETRA_F))
    monkeypatch.chdir(ROOT)
    assert load_text(tmp_path, 'file = "models/t.ply"\n').shape.closed
    shape = parse_scene(HEADER + 'file = "models/t.ply"\n', base_dir=str(tmp_path)).objects[0].shape
    assert shape.vertex_count == 4


def test_without_trimesh_the_error_says_how_to_install_it(tmp_path, monkeypatch):
    write(tmp_path, "t.ply", ascii_ply(TETRA_P, TETRA_F))
    monkeypatch.setitem(sys.modules, "trimesh", None)            # import trimesh raises ImportError
    error = error_of(tmp_path, 'file = "t.ply"\n')
    assert error.key_path == "object[0].file" and "pip install 'vkpipe[mesh]'" in str(error)


def test_the_cli_exits_2_with_one_line(tmp_path, capfd):
    from vkpipe.cli import main
    write(tmp_path, "nan.obj", b"v 0 0 nan\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    scene = tmp_path / "scene.toml"
    scene.write_text(HEADER + 'file = "nan.obj"\n')
    capfd.readouterr()
    with warnings.catch_warnings():
        warnings.simplefilter("always")
        try:
            code = main(["render", str(scene), "-o", str(tmp_path / "out.png"), "--width", "16", "--height", "12"])
        except SystemExit as stop:
            code = stop.code
    out, err = capfd.readouterr()
    assert code == 2 and out == ""
    assert err.strip().splitlines() == [err.strip()] and "object[0].file" in err and "NaN" in err
    assert not (tmp_path / "out.png").exists()
