"""Cluster culling (vkpipe/clusters.py): the grid regrouped, the cone test
never drops a triangle that faces the eye, and rendering with it draws the
same image with fewer triangles."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from vkpipe import clusters, surfaces
from vkpipe.folding import FOLD_LIMIT
from vkpipe.scene import load_scene, scene_from_dict

ROOT = Path(__file__).resolve().parent.parent
SURFACES = [("sphere", {"radius": 1.0}, 64, 32), ("torus", {"R": 1.0, "r": 0.4}, 96, 48),
            ("cylinder", {"radius": 0.5, "height": 2.0}, 64, 24), ("cone", {"radius": 0.7, "height": 1.5}, 64, 24),
            ("mobius", {}, 64, 16)]


def _clustered(name, params, m, n):
    mesh = surfaces.tessellate(surfaces.make_surface(name, params), m, n)
    indices, triangles = clusters.cluster_order(mesh.indices, m, n)
    return mesh, indices, clusters.build(mesh.positions, indices, triangles)


def test_cluster_order_is_a_regrouping_of_the_same_triangles():
    m, n = 70, 39                                   # partial clusters at both far edges
    indices = surfaces.grid_indices(m, n, False)
    reordered, triangles = clusters.cluster_order(indices, m, n)
    bu, bv = clusters.cluster_shape(m, n)
    assert triangles.size == -(-m // bu) * -(-n // bv) and triangles.sum() == 2 * m * n
    as_set = lambda ix: sorted(map(tuple, ix.reshape(-1, 3).tolist()))
    assert as_set(reordered) == as_set(indices)
    # The first cluster is the top-left block of quads, row by row.
    first = reordered[:6 * bu * bv].reshape(bv, bu, 6)
    expected = indices.reshape(n, m, 6)[:bv, :bu]
    assert np.array_equal(first, expected)


@pytest.mark.parametrize("name, params, m, n", SURFACES, ids=[s[0] for s in SURFACES])
def test_dropped_clusters_hold_only_triangles_facing_away(name, params, m, n):
    mesh, indices, bounds = _clustered(name, params, m, n)
    tri = indices.reshape(-1, 3)
    p = mesh.positions.astype(np.float64)
    a, b, c = p[tri[:, 0]], p[tri[:, 1]], p[tri[:, 2]]
    normal = np.cross(b - a, c - a)
    owner = np.repeat(np.arange(bounds.count), bounds.index_count // 3)
    rng = np.random.default_rng(7)
    dropped_total = 0
    for eye in rng.normal(size=(40, 3)) * rng.choice([1.5, 4.0, 30.0], size=(40, 1)):
        for cull, sign in (("back", 1.0), ("front", -1.0)):
            dropped = clusters.facing_away(bounds, eye, cull)
            facing = np.einsum("ij,ij->i", normal, a - eye)      # > 0: back-facing
            in_dropped = dropped[owner]
            # Every triangle of a dropped cluster faces the culled way (or has no area).
            assert np.all(sign * facing[in_dropped] >= 0.0), (name, eye, cull)
            dropped_total += int(in_dropped.sum())
    # ... and the test is not vacuous: from outside, a good share is dropped.
    assert dropped_total > 0.15 * 80 * len(tri)


def test_draw_commands_cover_exactly_the_kept_clusters():
    _, _, bounds = _clustered("sphere", {"radius": 1.0}, 64, 32)
    dropped = np.zeros(bounds.count, bool)
    dropped[[0, 1, 5, 9, 10, 11, bounds.count - 1]] = True
    commands = clusters.draw_commands(bounds, dropped)
    covered = np.concatenate([np.arange(first, first + count) for count, _, first, _, _ in commands])
    expected = np.concatenate([np.arange(f, f + c) for f, c, d in
                               zip(bounds.first_index, bounds.index_count, dropped) if not d])
    assert np.array_equal(covered, expected)
    assert len(commands) <= bounds.max_runs and np.all(commands[:, 1] == 1)
    assert len(clusters.draw_commands(bounds, np.ones(bounds.count, bool))) == 0


def _render_both(scenes, *, warm: bool = False):
    """Each scene with and without cluster culling. A mesh's cluster bounds are
    made on its second frame; ``warm`` renders each scene once before."""
    from vkpipe.renderer import Renderer

    with Renderer(validation=True) as culling, Renderer(validation=True, cluster_culling=False) as whole:
        results, recordings = [], []
        for scene in scenes:
            if warm:
                culling.render(scene)
            stats: dict = {}
            a = culling.render(scene, stats=stats)
            b = whole.render(scene)
            results.append((a, b, stats))
            recordings.append(culling.recordings)
        assert culling.cluster_culling, "the device lacks drawIndirectCount: nothing was tested"
    assert culling.validation_messages == [] and whole.validation_messages == []
    return results, recordings


def test_cluster_culling_draws_bit_identical_images_of_every_test_scene():
    paths = sorted((ROOT / "tests" / "scenes").glob("*.toml")) + sorted((ROOT / "examples").glob("*.toml"))
    results, _ = _render_both([load_scene(p) for p in paths], warm=True)
    differing = [p.name for p, (a, b, _) in zip(paths, results) if not np.array_equal(a, b)]
    assert not differing
    drawn = sum(o.get("triangles_drawn", o["triangles"]) for _, _, s in results for o in s["objects"])
    total = sum(o["triangles"] for _, _, s in results for o in s["objects"])
    assert drawn < 0.95 * total, (drawn, total)     # most test scenes are small: few objects cluster


def test_an_orbiting_camera_keeps_the_recorded_commands_and_the_image():
    """The kept runs change every frame; the draw count is read from a buffer,
    so the commands are not re-recorded for them (only while constant folding
    still compiles the moving eye into new pipelines, the first FOLD_LIMIT + 1
    frames, and once when the cluster bounds arrive on the second frame) —
    and each frame equals drawing every triangle."""
    def scene(angle):
        eye = [6.0 * np.sin(angle), 1.5, 6.0 * np.cos(angle)]
        return scene_from_dict({
            "image": {"width": 96, "height": 72},
            "camera": {"eye": eye, "lookat": [0.0, 0.0, 0.0], "vup": [0.0, 1.0, 0.0]},
            "light": [{"position": [3.0, 4.0, 5.0]}],
            "object": [
                {"surface": "torus", "R": 1.0, "r": 0.4, "tessellation": [96, 48]},
                {"surface": "sphere", "radius": 0.8, "tessellation": [64, 32], "translate": [2.0, 0.0, 0.0],
                 # mirrored and non-uniform: the test runs in object space with the flipped front face
                 "scale": [-1.0, 0.7, 1.3]},
                {"surface": "sphere", "radius": 0.6, "tessellation": [64, 32], "translate": [-2.0, 0.0, 0.0],
                 "cull": "front"},
            ]})
    results, recordings = _render_both([scene(0.4 * k) for k in range(FOLD_LIMIT + 6)])
    for k, (a, b, stats) in enumerate(results):
        assert np.array_equal(a, b), k
        # Frame 0 draws every triangle: the meshes' cluster bounds are made when they are drawn again.
        assert all(o.get("triangles_drawn", o["triangles"]) < o["triangles"] for o in stats["objects"]) == (k > 0), k
    assert recordings[FOLD_LIMIT:] == [FOLD_LIMIT + 1] * 6, recordings


def test_the_margin_widens_for_triangles_small_on_screen():
    """A triangle a fraction of a pixel across can flip its facing when the
    rasterizer snaps it: the farther (smaller on screen), the fewer clusters dropped."""
    _, _, bounds = _clustered("sphere", {"radius": 1.0}, 256, 128)
    eye = np.array([0.3, 0.2, 6.0])
    dropped = [int(clusters.facing_away(bounds, eye, "back", pixels_per_unit=focal).sum())
               for focal in (np.inf, 5000.0, 500.0, 50.0)]
    assert dropped[0] >= dropped[1] >= dropped[2] >= dropped[3]
    assert dropped[0] > dropped[3] and dropped[1] > 0
    # Pole clusters hold slivers (tiny altitude): from close up they are still kept longest.
    assert np.isfinite(bounds.min_altitude).all() and bounds.min_altitude.min() < 1e-3
