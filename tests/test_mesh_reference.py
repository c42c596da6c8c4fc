"""The exact reference on triangle meshes (vkpipe.shapes.mesh_reference): every hit
against a brute-force Möller–Trumbore over every ray × triangle pair
(tests/meshcast.py), hand values, rays exactly through edges and vertices, the
analytic sphere a fine mesh inscribes, and the rasterizer's images of mesh
scenes."""
from __future__ import annotations

import math

import numpy as np
import pytest

import meshcast
from vkpipe.compare import silhouette_band
from vkpipe.reference import trace_scene, to_uint8
from vkpipe.reference.geometry import Transform, intersect_surface
from vkpipe.reference.raycast import RayObject, object_hits
from vkpipe.scene import parse_scene
from vkpipe.shapes import mesh_reference
from vkpipe.shapes.mesh import MeshShape
from vkpipe.shapes.mesh_reference import mesh_bvh, mesh_hits


# --------------------------------------------------------------------------
# Meshes written out here

def sphere_mesh(m: int, n: int, radius: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """A closed UV sphere: m columns × (n − 1) rings sharing their seam, one vertex per
    pole; triangles counter-clockwise seen from outside."""
    u, v = np.meshgrid(np.arange(m) / m, np.arange(1, n) / n, indexing="ij")
    ring = radius * np.stack([np.cos(2 * np.pi * u) * np.sin(np.pi * v),
                              np.sin(2 * np.pi * u) * np.sin(np.pi * v), np.cos(np.pi * v)], -1)
    points = np.vstack([ring.reshape(-1, 3), [[0.0, 0.0, radius], [0.0, 0.0, -radius]]])
    index = np.arange(m * (n - 1)).reshape(m, n - 1)
    a, b = index, np.roll(index, -1, axis=0)
    top, bottom = m * (n - 1), m * (n - 1) + 1
    faces = np.concatenate([
        np.stack([a[:, :-1], b[:, 1:], b[:, :-1]], -1).reshape(-1, 3),
        np.stack([a[:, :-1], a[:, 1:], b[:, 1:]], -1).reshape(-1, 3),
        np.stack([np.full(m, top), a[:, 0], b[:, 0]], -1),
        np.stack([np.full(m, bottom), b[:, -1], a[:, -1]], -1)])
    return points, faces


def torus_mesh(m: int, n: int, R: float = 1.0, r: float = 0.4, jitter: float = 0.0, seed: int = 0
               ) -> tuple[np.ndarray, np.ndarray]:
    """A closed torus grid (periodic both ways), vertices optionally moved at random."""
    u, v = np.meshgrid(np.arange(m) / m, np.arange(n) / n, indexing="ij")
    a, b = 2 * np.pi * u, 2 * np.pi * v
    points = np.stack([(R + r * np.cos(b)) * np.cos(a), (R + r * np.cos(b)) * np.sin(a), r * np.sin(b)], -1)
    points = points.reshape(-1, 3) + jitter * np.random.default_rng(seed).uniform(-1, 1, (m * n, 3))
    index = np.arange(m * n).reshape(m, n)
    i00, i10 = index, np.roll(index, -1, axis=0)
    i01, i11 = np.roll(index, -1, axis=1), np.roll(i10, -1, axis=1)
    faces = np.concatenate([np.stack([i00, i10, i11], -1).reshape(-1, 3),
                            np.stack([i00, i11, i01], -1).reshape(-1, 3)])
    return points, faces


def shape_triangles(shape: MeshShape) -> np.ndarray:
    return shape.positions.astype(np.float64)[shape.indices.astype(np.int64).reshape(-1, 3)]


def expected_geometry(shape: MeshShape, tri: np.ndarray, bary: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit interpolated normals and (u, v) at brute-force hits (triangle, barycentrics)."""
    corner = shape.indices.astype(np.int64).reshape(-1, 3)[np.maximum(tri, 0)]
    n = np.einsum("...k,...kj->...j", bary, shape.normals.astype(np.float64)[corner])
    uv = np.einsum("...k,...kj->...j", bary, shape.uvs.astype(np.float64)[corner])
    return n / np.linalg.norm(n, axis=-1, keepdims=True), uv


def random_rays(rng: np.random.Generator, count: int, distance: float, spread: float
                ) -> tuple[np.ndarray, np.ndarray]:
    """Rays from a sphere of radius ``distance`` toward random points of the cube [-spread, spread]³."""
    o = rng.normal(size=(count, 3))
    o *= distance / np.linalg.norm(o, axis=1, keepdims=True)
    d = rng.uniform(-spread, spread, (count, 3)) - o
    return o, d / np.linalg.norm(d, axis=1, keepdims=True)


def assert_same_as_brute_force(shape: MeshShape, o: np.ndarray, d: np.ndarray, smax: float) -> int:
    n_rays = len(o)
    s, n, uv = mesh_hits(shape, o, d, np.zeros(n_rays), np.full(n_rays, smax))
    want_s, want_tri, want_b = meshcast.all_hits(o, d, shape_triangles(shape), np.zeros(n_rays),
                                                 np.full(n_rays, smax))
    assert s.shape == want_s.shape
    np.testing.assert_array_equal(np.isfinite(s), np.isfinite(want_s))
    ok = np.isfinite(want_s)
    np.testing.assert_allclose(s[ok], want_s[ok], rtol=0, atol=1e-12)
    want_n, want_uv = expected_geometry(shape, want_tri, want_b)
    # Same triangle in the same slot: the normals and (u, v) (distinct per vertex) agree.
    np.testing.assert_allclose(n[ok], want_n[ok], atol=1e-9)
    np.testing.assert_allclose(uv[ok], want_uv[ok], atol=1e-9)
    assert np.all(np.isnan(n[~ok])) and np.all(np.isnan(uv[~ok]))
    return int(ok.sum())


# --------------------------------------------------------------------------
# Hits

@pytest.mark.parametrize("seed", [0, 1, 2])
def test_random_triangle_soup_matches_brute_force(seed):
    rng = np.random.default_rng(seed)
    count = 120
    positions = rng.uniform(-1, 1, (3 * count, 3))
    shape = MeshShape(positions, np.arange(3 * count).reshape(-1, 3),
                      normals=rng.normal(size=(3 * count, 3)), uvs=rng.uniform(0, 1, (3 * count, 2)))
    o, d = random_rays(rng, 600, 3.0, 1.0)
    hits = assert_same_as_brute_force(shape, o, d, 10.0)
    assert hits > 300          # the soup is hit, several times along many rays


def test_hits_are_kept_only_within_the_interval():
    rng = np.random.default_rng(5)
    points, faces = torus_mesh(24, 12)
    shape = MeshShape(points, faces)
    o, d = random_rays(rng, 400, 3.0, 1.2)
    lo, hi = rng.uniform(1.5, 3.0, 400), rng.uniform(3.0, 4.5, 400)
    s, _, _ = mesh_hits(shape, o, d, lo, hi)
    want, _, _ = meshcast.all_hits(o, d, shape_triangles(shape), lo, hi)
    np.testing.assert_allclose(s[:, :want.shape[1]], want, rtol=0, atol=1e-12)
    assert np.all(np.isnan(s[:, want.shape[1]:]))
    assert np.isfinite(want).sum() > 100


def test_bvh_equals_brute_force_on_a_20k_triangle_mesh():
    points, faces = torus_mesh(100, 100, jitter=0.004, seed=3)
    rng = np.random.default_rng(7)
    shape = MeshShape(points, faces, normals=rng.normal(size=points.shape), uvs=rng.uniform(0, 1, (len(points), 2)))
    assert shape.triangle_count == 20000
    o, d = random_rays(rng, 300, 3.0, 1.3)
    assert assert_same_as_brute_force(shape, o, d, 10.0) > 300


def test_every_ray_crosses_a_closed_mesh_an_even_number_of_times_in_and_out():
    points, faces = torus_mesh(64, 32)
    shape = MeshShape(points, faces)
    assert shape.closed
    o, d = random_rays(np.random.default_rng(11), 4000, 4.0, 1.4)
    s, _, _, face = mesh_hits(shape, o, d, np.zeros(len(o)), np.full(len(o), 20.0), face_normals=True)
    count = np.isfinite(s).sum(axis=1)
    assert np.all(count % 2 == 0)
    assert np.bincount(count)[[2, 4]].min() > 100
    # In through a front face, out through a back face, alternately.
    facing = np.einsum("nkj,nj->nk", face, d)
    slot = np.arange(s.shape[1])[None, :]
    valid = slot < count[:, None]
    assert np.all(np.where(valid & (slot % 2 == 0), facing < 0, True))
    assert np.all(np.where(valid & (slot % 2 == 1), facing > 0, True))


def test_barycentric_normal_and_uv_are_hand_values():
    positions = [[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 2.0, 0.0]]
    normals = [[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]
    uvs = [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]
    shape = MeshShape(positions, [[0, 1, 2]], normals=normals, uvs=uvs)
    # The point (0.5, 1.0, 0): barycentrics 1 − x/2 − y/2 = 0.25, x/2 = 0.25, y/2 = 0.5.
    o = np.array([[0.5, 1.0, 3.0], [0.5, 1.0, -2.0], [3.0, 3.0, 3.0]])
    d = np.array([[0.0, 0.0, -1.0], [0.0, 0.0, 1.0], [0.0, 0.0, -1.0]])
    s, n, uv, face = mesh_hits(shape, o, d, np.zeros(3), np.full(3, 10.0), face_normals=True)
    assert s.shape == (3, 1)
    np.testing.assert_allclose(s[:, 0], [3.0, 2.0, np.nan])
    want_n = np.array([0.25, 0.5, 0.25]) / math.sqrt(0.25 ** 2 + 0.5 ** 2 + 0.25 ** 2)
    np.testing.assert_allclose(n[0, 0], want_n, atol=1e-15)
    np.testing.assert_allclose(n[1, 0], want_n, atol=1e-15)
    np.testing.assert_allclose(uv[:2, 0], [[0.25, 0.5], [0.25, 0.5]], atol=1e-15)
    np.testing.assert_array_equal(face[:2, 0], [[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]])
    assert np.all(np.isnan(n[2])) and np.all(np.isnan(uv[2])) and np.all(np.isnan(face[2]))


def grid_mesh(size: int) -> MeshShape:
    """A flat grid in z = 0 over integer points, two triangles a square (both diagonals
    used, alternately), counter-clockwise from +z."""
    i, j = np.meshgrid(np.arange(size + 1), np.arange(size + 1), indexing="ij")
    points = np.stack([i, j, np.zeros_like(i)], -1).reshape(-1, 3).astype(float)
    k = np.arange((size + 1) ** 2).reshape(size + 1, size + 1)
    a, b, c, d = k[:-1, :-1], k[1:, :-1], k[1:, 1:], k[:-1, 1:]
    even = ((i[:-1, :-1] + j[:-1, :-1]) % 2 == 0)[..., None]
    first = np.where(even, np.stack([a, b, c], -1), np.stack([a, b, d], -1)).reshape(-1, 3)
    second = np.where(even, np.stack([a, c, d], -1), np.stack([b, c, d], -1)).reshape(-1, 3)
    return MeshShape(points, np.concatenate([first, second]))


def test_rays_exactly_through_edges_and_vertices_hit_once():
    shape = grid_mesh(6)
    # Every interior vertex (a fan of 4 or 8 triangles), edge midpoint and diagonal midpoint.
    steps = np.arange(1, 12) / 2.0
    x, y = (a.ravel() for a in np.meshgrid(steps, steps, indexing="ij"))
    targets = np.stack([x, y, np.zeros_like(x)], 1)
    for direction in ([0.0, 0.0, -1.0], [0.0, 0.0, 1.0]):
        d = np.broadcast_to(direction, targets.shape).copy()
        o = targets - 2.0 * d
        s, _, _ = mesh_hits(shape, o, d, np.zeros(len(o)), np.full(len(o), 5.0))
        assert np.all(np.isfinite(s).sum(axis=1) == 1)
        np.testing.assert_array_equal(s[:, 0], 2.0)
        # These rays are exactly on shared edges: an inclusive test counts them 2 to 8 times.
        brute, _, _ = meshcast.all_hits(o, d, shape_triangles(shape), np.zeros(len(o)), np.full(len(o), 5.0))
        assert np.isfinite(brute).sum(axis=1).min() >= 2
    # Oblique rays aimed at the same points (their rounding lands anywhere near the edge).
    rng = np.random.default_rng(2)
    d = np.column_stack([rng.uniform(-0.6, 0.6, (len(targets), 2)), -np.ones(len(targets))])
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    o = targets - 3.0 * d
    s, _, _ = mesh_hits(shape, o, d, np.zeros(len(o)), np.full(len(o), 6.0))
    assert np.all(np.isfinite(s).sum(axis=1) == 1)
    # Möller–Trumbore, not watertight, misses some of them and counts others twice.
    brute, _, _ = meshcast.all_hits(o, d, shape_triangles(shape), np.zeros(len(o)), np.full(len(o), 6.0))
    assert np.any(np.isfinite(brute).sum(axis=1) != 1)


def test_rays_from_inside_a_sphere_mesh_through_its_vertices_and_edges_hit_once():
    points, faces = sphere_mesh(40, 21)
    shape = MeshShape(points, faces)
    assert shape.closed
    tri = shape_triangles(shape)
    targets = np.concatenate([shape.positions.astype(np.float64), (tri[:, 0] + tri[:, 1]) / 2,
                              (tri[:, 1] + tri[:, 2]) / 2, (tri[:, 2] + tri[:, 0]) / 2])
    d = targets / np.linalg.norm(targets, axis=1, keepdims=True)
    o = np.zeros_like(d)
    s, _, _ = mesh_hits(shape, o, d, np.zeros(len(d)), np.full(len(d), 3.0))
    assert np.all(np.isfinite(s).sum(axis=1) == 1)
    brute, _, _ = meshcast.all_hits(o, d, tri, np.zeros(len(d)), np.full(len(d), 3.0))
    assert np.sum(np.isfinite(brute).sum(axis=1) == 0) > 10       # cracks of the plain test


def test_fine_sphere_mesh_is_within_its_chord_error_of_the_analytic_sphere():
    radius = 1.5
    points, faces = sphere_mesh(128, 64, radius)
    shape = MeshShape(points, faces)       # smooth normals, computed by the mesh
    tri = shape_triangles(shape)
    # Every face plane is at least h from the centre (h² = R² − (largest circumradius)²),
    # so the convex mesh lies between the balls of radius h and R.
    a, b, c = (np.linalg.norm(tri[:, i] - tri[:, j], axis=1) for i, j in ((1, 2), (2, 0), (0, 1)))
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    ok = area > 0
    h = math.sqrt(radius ** 2 - np.max((a * b * c)[ok] / (4 * area[ok])) ** 2)
    assert 0 < radius - h < 2e-3 * radius
    rng = np.random.default_rng(4)
    # From outside: the first hit lies between entering the ball of radius R and that of h.
    o = np.tile([0.3, -0.2, 6.0], (3000, 1))
    angle, reach = rng.uniform(0, 2 * np.pi, 3000), 0.95 * h * np.sqrt(rng.uniform(0, 1, 3000))
    aim = np.stack([reach * np.cos(angle), reach * np.sin(angle), np.zeros(3000)], 1)   # within h of the centre
    d = aim - o
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    s, n, _ = mesh_hits(shape, o, d, np.zeros(len(o)), np.full(len(o), 20.0))
    b_ = np.sum(o * d, axis=1)
    c_ = np.sum(o * o, axis=1)
    enter_R = -b_ - np.sqrt(b_ ** 2 - (c_ - radius ** 2))
    enter_h = -b_ - np.sqrt(b_ ** 2 - (c_ - h ** 2))
    assert np.all(np.isfinite(s).sum(axis=1) == 2)
    assert np.all((s[:, 0] >= enter_R - 1e-12) & (s[:, 0] <= enter_h + 1e-12))
    # The interpolated normal is within a triangle's angular size of the analytic one.
    p = o + s[:, :1] * d
    exact = p / np.linalg.norm(p, axis=1, keepdims=True)
    edge_angle = np.max(np.maximum(a, np.maximum(b, c))) / h
    assert np.max(np.arccos(np.clip(np.sum(n[:, 0] * exact, axis=1), -1, 1))) < edge_angle


def test_results_do_not_depend_on_the_ray_chunk_and_the_hierarchy_is_cached(monkeypatch):
    points, faces = torus_mesh(30, 16)
    shape = MeshShape(points, faces)
    o, d = random_rays(np.random.default_rng(9), 500, 3.0, 1.2)
    whole = mesh_hits(shape, o, d, np.zeros(500), np.full(500, 10.0))
    monkeypatch.setattr(mesh_reference, "RAY_CHUNK", 7)
    parts = mesh_hits(shape, o, d, np.zeros(500), np.full(500, 10.0))
    for x, y in zip(whole, parts):
        np.testing.assert_array_equal(x, y)
    assert mesh_bvh(MeshShape(points, faces)) is mesh_bvh(shape)      # equal content: one hierarchy


# --------------------------------------------------------------------------
# Front and back: the triangle's winding, as the rasterizer culls

def test_front_follows_the_winding_while_shading_keeps_the_interpolated_normal():
    # Counter-clockwise seen from +z, but every vertex normal says -z.
    shape = MeshShape([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], [[0, 1, 2]],
                      normals=[[0.0, 0.0, -1.0]] * 3)
    o = np.array([[0.2, 0.2, 2.0], [0.2, 0.2, -2.0]])
    d = np.array([[0.0, 0.0, -1.0], [0.0, 0.0, 1.0]])
    for scale, front in (((1.0, 1.0, 1.0), [True, False]), ((1.0, 1.0, 2.0), [True, False])):
        h = intersect_surface(shape, None, o, d, np.zeros(2), np.full(2, 5.0), Transform.from_srt(scale))
        np.testing.assert_array_equal(h.front[:, 0], front)
        np.testing.assert_allclose(h.n[:, 0], [[0.0, 0.0, -1.0]] * 2)
    # Mirrored in x: the winding flips on screen, and so does the renderer's front face.
    # The world triangle (0,0,0), (-1,0,0), (0,1,0) turns clockwise seen from +z.
    mirrored = o * [-1.0, 1.0, 1.0]
    h = intersect_surface(shape, None, mirrored, d, np.zeros(2), np.full(2, 5.0),
                          Transform.from_srt((-1.0, 1.0, 1.0)))
    np.testing.assert_array_equal(h.front[:, 0], [True, False])
    kept = object_hits(RayObject("mesh", shape=shape, cull="back"), o, d, np.zeros(2), np.full(2, 5.0), None)
    np.testing.assert_array_equal(kept.valid[:, 0], [True, False])


def test_a_coarse_sphere_has_front_faces_whose_smooth_normal_looks_away():
    # The case the winding rule is for: near the silhouette of a coarse mesh the
    # interpolated normal turns away from the eye on triangles that face it.
    points, faces = sphere_mesh(10, 6)
    shape = MeshShape(points, faces)
    eye = np.array([0.0, 0.0, 4.0])
    rng = np.random.default_rng(1)
    d = np.column_stack([rng.uniform(-0.3, 0.3, (5000, 2)), -np.ones(5000)])
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    o = np.broadcast_to(eye, d.shape)
    h = object_hits(RayObject("mesh", shape=shape), o, d, np.zeros(len(d)), np.full(len(d), 10.0), eye)
    first = h.valid[:, 0]
    away = np.sum(h.n[:, 0] * (eye - h.p[:, 0]), axis=1) < 0
    assert (first & away).sum() > 20          # kept (front by winding) though the normal looks away
    # Every ray that enters the convex mesh keeps exactly its entering hit.
    count = h.valid.sum(axis=1)
    all_hits, _, _ = mesh_hits(shape, o, d, np.zeros(len(d)), np.full(len(d), 10.0))
    np.testing.assert_array_equal(count, np.isfinite(all_hits).sum(axis=1) // 2)


# --------------------------------------------------------------------------
# Accuracy of the rasterizer against the reference, on mesh scenes

def write_obj(path, points: np.ndarray, faces: np.ndarray, uvs: np.ndarray | None = None) -> None:
    lines = [f"v {x:.17g} {y:.17g} {z:.17g}" for x, y, z in points]
    if uvs is not None:
        lines += [f"vt {u:.17g} {v:.17g}" for u, v in uvs]
        lines += [f"f {a + 1}/{a + 1} {b + 1}/{b + 1} {c + 1}/{c + 1}" for a, b, c in faces]
    else:
        lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces]
    path.write_text("\n".join(lines) + "\n")


def sheet_mesh(m: int, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """An open wavy sheet over [-1, 1]² with (u, v) = the grid position."""
    u, v = np.meshgrid(np.linspace(0, 1, m + 1), np.linspace(0, 1, n + 1), indexing="ij")
    points = np.stack([2 * u - 1, 2 * v - 1, 0.15 * np.sin(5 * u + 2 * v)], -1).reshape(-1, 3)
    k = np.arange((m + 1) * (n + 1)).reshape(m + 1, n + 1)
    a, b, c, d = k[:-1, :-1], k[1:, :-1], k[1:, 1:], k[:-1, 1:]
    faces = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    return points, faces, np.stack([u, v], -1).reshape(-1, 2)


SCENE = """
[image]
width = 128
height = 96
background = [0.1, 0.1, 0.15]
[camera]
eye = [0.4, 0.6, 4.0]
[[light]]
position = [4.0, 5.0, 6.0]
{objects}
"""


def interior_difference(renderer, scene) -> tuple[np.ndarray, np.ndarray]:
    """(largest channel difference in 8-bit levels per pixel, the pixels that are at
    least 2 px from any silhouette of the reference)."""
    image = renderer.render(scene)[..., :3].astype(int)
    ref = trace_scene(scene)
    want = to_uint8(ref.image)[..., :3].astype(int)
    diff = np.abs(image - want).max(axis=2)
    return diff, ~silhouette_band(ref.centre_mask, band=2)


def test_rasterized_closed_mesh_matches_the_reference(renderer, tmp_path):
    # Very coarse: near the silhouette the smooth normals turn away from the eye on
    # triangles that face it (culling by them would cut ~100 pixels out).
    points, faces = sphere_mesh(6, 4)
    write_obj(tmp_path / "ball.obj", points, faces)
    objects = """
[[object]]
surface = "mesh"
file = "ball.obj"
normals = "smooth"
rotate = { axis = [1.0, 0.2, 0.0], angle = 35.0 }
material = { kd = [0.8, 0.3, 0.2], ks = [0.4, 0.4, 0.4], shininess = 30.0 }
"""
    scene = parse_scene(SCENE.format(objects=objects), base_dir=tmp_path)
    assert scene.objects[0].cull == "back"
    diff, interior = interior_difference(renderer, scene)
    assert interior.sum() > 8000
    # Tolerance: 2 levels away from silhouettes (float32 interpolation and rounding).
    assert diff[interior].max() <= 2, np.bincount(diff[interior])
    # The same triangles either way: only a pixel centre on an edge (within the
    # rasterizer's 1/256 px vertex snapping) may be covered by one and not the other.
    assert (diff > 2).mean() < 0.005


def test_rasterized_open_textured_translucent_mesh_matches_the_reference(renderer, tmp_path):
    points, faces, uvs = sheet_mesh(24, 16)
    write_obj(tmp_path / "sheet.obj", points, faces, uvs)
    points, faces = sphere_mesh(12, 7)
    write_obj(tmp_path / "ball.obj", points, faces)
    # A checkered sheet seen from its back (two-sided lighting), translucent over a ball.
    objects = """
[[object]]
surface = "mesh"
file = "ball.obj"
scale = 0.6
translate = [0.2, 0.1, -1.0]
material = { kd = [0.2, 0.6, 0.3] }
[[object]]
surface = "mesh"
file = "sheet.obj"
rotate = { axis = [0.3, 1.0, 0.0], angle = 140.0 }
material = { texture = "checker", checker = [6, 4], opacity = 0.6 }
"""
    scene = parse_scene(SCENE.format(objects=objects), base_dir=tmp_path)
    assert scene.objects[1].cull == "none" and scene.objects[1].shape.has_uvs
    diff, interior = interior_difference(renderer, scene)
    assert interior.sum() > 8000
    # Tolerance: 2 levels away from silhouettes, as above.
    assert diff[interior].max() <= 2, np.bincount(diff[interior])
    assert (diff > 2).mean() < 0.005
