"""Write the example mesh files of this folder (run from anywhere; the output is
committed, so this only needs running after a change here):

    python examples/models/make_models.py

- ``knot.ply``: a (2, 3) torus knot, a tube around the trefoil, as a binary PLY
  with vertex normals and texture coordinates (s, t): 160 × 16 quads, 5,120
  triangles. The tube is closed: its seams (where u and v wrap) repeat the
  first ring's and column's positions exactly, with their own texture
  coordinates, so the mesh is watertight by position and its vertices keep the
  UV seam. (s, t) = (u, v): u runs along the knot (two repeats of a texture),
  v around the tube.

Only numpy; the same bytes on every run.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ALONG, AROUND = 160, 16          # segments along the knot and around the tube
P, Q = 2, 3                      # the (p, q) torus knot: the trefoil
TUBE = 0.28                      # the tube's radius (the knot spans about 3 x 3 x 1)
STEP = 1e-4                      # for the curve's derivatives, by central differences


def knot_curve(t: np.ndarray) -> np.ndarray:
    """The trefoil on a torus of radii 1 and 0.45, centred at the origin."""
    r = 1.0 + 0.45 * np.cos(Q * t)
    return np.stack([r * np.cos(P * t), r * np.sin(P * t), 0.45 * np.sin(Q * t)], axis=-1)


def knot_tube() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(positions, normals, uvs, triangles) of the tube, ALONG + 1 by AROUND + 1 vertices."""
    i = np.arange(ALONG + 1)
    j = np.arange(AROUND + 1)
    # The last ring and column are the first ones' positions again (the same numbers,
    # from the same angles), with u = 1 and v = 1.
    t = 2 * np.pi * (i % ALONG) / ALONG
    phi = 2 * np.pi * (j % AROUND) / AROUND
    c = knot_curve(t)
    d1 = (knot_curve(t + STEP) - knot_curve(t - STEP)) / (2 * STEP)
    d2 = (knot_curve(t + STEP) - 2 * c + knot_curve(t - STEP)) / STEP ** 2
    tangent = d1 / np.linalg.norm(d1, axis=1, keepdims=True)
    binormal = np.cross(d1, d2)
    binormal /= np.linalg.norm(binormal, axis=1, keepdims=True)
    normal = np.cross(binormal, tangent)
    # Around the tube: n = cos φ N + sin φ B; the point is c + TUBE n.
    n = np.cos(phi)[None, :, None] * normal[:, None, :] + np.sin(phi)[None, :, None] * binormal[:, None, :]
    positions = c[:, None, :] + TUBE * n
    u = np.broadcast_to((2.0 * i / ALONG)[:, None], (ALONG + 1, AROUND + 1))
    v = np.broadcast_to((j / AROUND)[None, :], (ALONG + 1, AROUND + 1))
    uvs = np.stack([u, v], axis=-1)
    a = (i[:-1, None] * (AROUND + 1) + j[None, :-1]).reshape(-1)
    b, c_, d = a + (AROUND + 1), a + (AROUND + 1) + 1, a + 1
    # Counter-clockwise seen from outside: r_t × r_φ points into the tube (along −n), so
    # each quad runs a, d, c, b (the mesh's signed volume is then positive).
    triangles = np.concatenate([np.stack([a, d, c_], axis=1), np.stack([a, c_, b], axis=1)])
    return positions.reshape(-1, 3), n.reshape(-1, 3), uvs.reshape(-1, 2), triangles


def binary_ply(positions: np.ndarray, normals: np.ndarray, uvs: np.ndarray, triangles: np.ndarray) -> bytes:
    header = "\n".join([
        "ply", "format binary_little_endian 1.0", "comment vkpipe example: examples/models/make_models.py",
        f"element vertex {len(positions)}",
        *(f"property float {name}" for name in ("x", "y", "z", "nx", "ny", "nz", "s", "t")),
        f"element face {len(triangles)}", "property list uchar uint vertex_indices", "end_header", ""])
    vertices = np.concatenate([positions, normals, uvs], axis=1).astype("<f4")
    faces = np.zeros(len(triangles), dtype=[("count", "u1"), ("index", "<u4", 3)])
    faces["count"] = 3
    faces["index"] = triangles
    return header.encode("ascii") + vertices.tobytes() + faces.tobytes()


def main(out: Path = HERE) -> None:
    data = binary_ply(*knot_tube())
    (out / "knot.ply").write_bytes(data)
    print(f"{out / 'knot.ply'}: {len(data)} bytes")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else HERE)
