"""Texture coordinates of mesh files: where they come from and which way up an image
texture shows on them (OBJ and PLY count t from the image's bottom row, glTF from its top;
vkpipe's (u, v) count v from the top)."""
from __future__ import annotations

import json
import struct

import numpy as np
import pytest

from vkpipe.scene import parse_scene
from vkpipe.shapes.mesh import MeshShape

from mesh_samples import TETRA_F, TETRA_P, fresh_cache  # noqa: F401  (fresh_cache: autouse)

trimesh = pytest.importorskip("trimesh")


def test_obj_with_texture_coordinates_and_normals(tmp_path):
    obj = ("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nvn 0 0 2\n"
           "f 1/1/1 2/2/1 3/3/1\nf 1/1/1 3/3/1 4/4/1\n")
    (tmp_path / "quad.obj").write_text(obj)
    m = MeshShape.from_file(tmp_path / "quad.obj")
    np.testing.assert_array_equal(m.positions, [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]])
    np.testing.assert_array_equal(m.indices, [0, 1, 2, 0, 2, 3])
    assert m.has_uvs      # OBJ's t counts from the image's bottom, vkpipe's v from its top
    np.testing.assert_array_equal(m.uvs, [[0, 1], [1, 1], [1, 0], [0, 0]])
    np.testing.assert_array_equal(m.normals, [[0, 0, 1]] * 4)
    assert not m.closed


def test_glb_texture_coordinates_are_used_as_stored(tmp_path):
    """glTF counts v from the image's top row, as vkpipe does: the mesh's uvs are the
    file's TEXCOORD_0 (read here from the GLB's own bytes) as stored; trimesh, which counts
    from the bottom as OBJ and PLY do, was given (s, 1 − t) to write."""
    from PIL import Image
    uv = np.array([[0.25, 0.1], [0.5, 0.2], [0.75, 0.3], [0.125, 0.6]])
    visual = trimesh.visual.TextureVisuals(uv=uv, image=Image.new("RGB", (4, 4)))
    glb = trimesh.Scene([trimesh.Trimesh(TETRA_P, TETRA_F, visual=visual, process=False)]).export(file_type="glb")
    (tmp_path / "uv.glb").write_bytes(glb)
    size = struct.unpack("<I", glb[12:16])[0]
    document, chunk = json.loads(glb[20:20 + size]), 20 + size + 8
    [accessor] = [a for a in document["accessors"] if a["type"] == "VEC2"]
    view = document["bufferViews"][accessor["bufferView"]]
    start = chunk + view.get("byteOffset", 0) + accessor.get("byteOffset", 0)
    stored = np.frombuffer(glb[start:start + 8 * accessor["count"]], "<f4").reshape(-1, 2)
    m = MeshShape.from_file(tmp_path / "uv.glb")
    assert m.has_uvs and m.vertex_count == 4
    # Match vertices by position: the file may order them its own way.
    p_accessor = document["accessors"][document["meshes"][0]["primitives"][0]["attributes"]["POSITION"]]
    p_view = document["bufferViews"][p_accessor["bufferView"]]
    p_start = chunk + p_view.get("byteOffset", 0) + p_accessor.get("byteOffset", 0)
    positions = np.frombuffer(glb[p_start:p_start + 12 * p_accessor["count"]], "<f4").reshape(-1, 3)
    for where, (s, t) in zip(positions, stored):
        [k] = np.flatnonzero((m.positions == where).all(axis=1))
        np.testing.assert_allclose(m.uvs[k], [s, t], atol=1e-6)
        [given] = np.flatnonzero((TETRA_P == where).all(axis=1))
        np.testing.assert_allclose(m.uvs[k], [uv[given][0], 1 - uv[given][1]], atol=1e-6)


def test_an_obj_image_texture_shows_upright_as_other_viewers_show_it(renderer, tmp_path):
    """OBJ's vt (0, 0) is the image's bottom-left corner (OpenGL's convention, which
    three.js, pyrender and Blender follow): a quad whose top vertices have t = 1 shows the
    image's top row at its top."""
    from PIL import Image
    image = np.zeros((2, 2, 3), np.uint8)
    image[0] = (255, 0, 0)          # top row red
    image[1] = (0, 0, 255)          # bottom row blue
    Image.fromarray(image).save(tmp_path / "rows.png")
    (tmp_path / "quad.obj").write_text(
        "v -1 -1 0\nv 1 -1 0\nv 1 1 0\nv -1 1 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\n"
        "f 1/1 2/2 3/3\nf 1/1 3/3 4/4\n")
    scene = parse_scene(
        '[image]\nwidth = 64\nheight = 64\n[camera]\neye = [0, 0, 3]\nlookat = [0, 0, 0]\nfov = 40\n'
        '[[light]]\nposition = [0, 0, 3]\nLe = [1, 1, 1]\nLa = [0, 0, 0]\n'
        '[[object]]\nsurface = "mesh"\nfile = "quad.obj"\n'
        'material = { kd = [1, 1, 1], ks = [0, 0, 0], ka = [0, 0, 0], texture = "rows.png" }\n',
        base_dir=str(tmp_path))
    rendered = renderer.render(scene).astype(int)
    upper, lower = rendered[22, 32], rendered[42, 32]
    assert upper[0] > 150 and upper[2] < 60, upper      # red above
    assert lower[2] > 150 and lower[0] < 60, lower      # blue below
