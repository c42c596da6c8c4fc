"""Triangle meshes in the renderer: a mesh made of a built-in surface's own
tessellation draws the same image as that surface in every shading model and
transparency mode, frustum culling drops fixed grids and meshes that cannot be
seen, a mesh's clusters are spatial (vkpipe.clusters.spatial_order) and cull
only what faces away, and a mesh over the memory budget is refused.

The expected images are the built-in surfaces' (an independent path: grids
tessellated by vkpipe.surfaces, clustered in grid blocks). Same vertex bytes,
opaque surfaces depth-tested, translucent ones convex (no front face over
another), so the triangle order does not matter and the images are expected
bit-identical; the contract's tolerance is one 8-bit level."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from vkpipe import clusters, surfaces
from vkpipe.errors import SceneError
from vkpipe.plan import Planner
from vkpipe.scene import scene_from_dict
from vkpipe.shading import MODELS
from vkpipe.shapes.mesh import MeshShape
from vkpipe.transparency import MODES

WIDTH, HEIGHT = 128, 96
LIGHT = [{"position": [3.0, 4.0, 5.0]}]


def _scene(objects, **image):
    return scene_from_dict({"image": {"width": WIDTH, "height": HEIGHT, **image},
                            "camera": {"eye": [0.0, 1.2, 4.5], "lookat": [0.0, 0.0, 0.0]},
                            "light": LIGHT, "object": objects})


def _mesh_of(shape, m, n, order=None) -> MeshShape:
    """The mesh of ``shape``'s own [m, n] tessellation: its positions, normals,
    uvs and indices (triangles shuffled by ``order`` if given)."""
    grid = surfaces.tessellate(shape, m, n)
    indices = grid.indices if order is None else grid.indices.reshape(-1, 3)[order].reshape(-1)
    return MeshShape(grid.positions, indices, normals=grid.normals, uvs=grid.uvs)


def _as_meshes(scene, rows=None):
    """``scene`` with each fixed-grid object (of ``rows``) replaced by the mesh of
    its tessellation, as the loader places a shape (``_shape``), cull kept."""
    objects = []
    for row, obj in enumerate(scene.objects):
        if rows is None or row in rows:
            mesh = _mesh_of(obj.shape, *obj.tessellation)
            obj = dataclasses.replace(obj, surface="mesh", params={}, tessellation="auto")
            obj.__dict__["_shape"] = mesh
        objects.append(obj)
    return dataclasses.replace(scene, objects=tuple(objects))


def _render_twice(renderer, scene):
    """Two frames (the second one draws with the meshes' cluster bounds) and the second's stats."""
    first = renderer.render(scene)
    stats: dict = {}
    second = renderer.render(dataclasses.replace(scene), stats=stats)
    return first, second, stats


def _assert_same(a, b, what):
    diff = np.abs(a.astype(np.int16) - b.astype(np.int16))
    assert diff.max() <= 1, (what, int(diff.max()))
    assert np.array_equal(a, b), (what, int((diff > 0).any(axis=-1).sum()))


SPHERE = {"surface": "sphere", "radius": 1.0, "tessellation": [48, 24]}
TORUS = {"surface": "torus", "R": 1.0, "r": 0.4, "tessellation": [64, 32],
         "material": {"texture": "checker", "checker": [8, 4]}, "rotate": {"axis": [1.0, 0.0, 0.0], "angle": 60.0}}


@pytest.mark.parametrize("obj", [SPHERE, TORUS, {**SPHERE, "scale": [-1.0, 0.7, 1.3]}],
                         ids=["sphere", "torus-checker", "sphere-mirrored"])
def test_a_mesh_of_a_surface_tessellation_renders_that_surface(renderer, obj):
    built_in = _scene([obj])
    mesh = _as_meshes(built_in)
    expected = _render_twice(renderer, built_in)
    got = _render_twice(renderer, mesh)
    for frame in (0, 1):
        _assert_same(got[frame], expected[frame], frame)
    stats = got[2]["objects"][0]
    m, n = obj["tessellation"]
    assert (stats["surface"], stats["reason"], stats["m"], stats["n"]) == ("mesh", "mesh", 0, 0)
    assert stats["triangles"] == 2 * m * n and stats["evaluated_on"] == "host"
    # Closed and culled: the second frame drops clusters of back faces.
    assert stats["triangles_drawn"] < stats["triangles"]


@pytest.mark.parametrize("shading", list(MODELS))
def test_every_shading_model_draws_a_mesh_as_the_surface(renderer, shading):
    objects = [{**TORUS, "material": {"shading": shading, "texture": "checker"}}]
    built_in = _scene(objects)
    _assert_same(renderer.render(_as_meshes(built_in)), renderer.render(built_in), shading)


@pytest.mark.parametrize("mode", list(MODES))
def test_a_translucent_mesh_in_front_of_an_opaque_one_in_every_mode(renderer, mode):
    """A two-sided translucent sphere (cull none: drawn back faces first where the
    mode does that) before an opaque torus, both meshes, against the surfaces."""
    objects = [{**TORUS, "translate": [0.0, 0.0, -1.0]},
               {**SPHERE, "radius": 0.7, "translate": [0.2, 0.0, 0.8], "cull": "none",
                "material": {"opacity": 0.5, "kd": [0.2, 0.4, 0.9]}}]
    built_in = _scene(objects, transparency=mode)
    image = renderer.render(_as_meshes(built_in))
    _assert_same(image, renderer.render(built_in), mode)
    # The sphere was blended over the torus, not drawn opaque nor left out.
    alone = renderer.render(_as_meshes(_scene(objects[:1], transparency=mode)))
    opaque = renderer.render(_as_meshes(_scene([objects[0], {**objects[1], "material": {"kd": [0.2, 0.4, 0.9]}}],
                                               transparency=mode)))
    centre = (slice(HEIGHT // 2 - 4, HEIGHT // 2 + 4), slice(WIDTH // 2, WIDTH // 2 + 8))
    assert not np.array_equal(image[centre], alone[centre]) and not np.array_equal(image[centre], opaque[centre])


def test_translucent_meshes_are_sorted_back_to_front():
    # File order: nearest, farthest, middle (the eye at z = 4.5 looks down -z).
    objects = [{**SPHERE, "radius": 0.3, "translate": [0.0, 0.0, z], "material": {"opacity": 0.5}}
               for z in (1.0, -2.0, 0.0)]
    plan = Planner().plan(_as_meshes(_scene(objects)))
    assert [item.obj.index for item in plan.translucent] == [1, 2, 0]
    eye = np.array([0.0, 1.2, 4.5])
    forward = -eye / np.linalg.norm(eye)
    expected = [float(np.dot(np.array([0.0, 0.0, z]) - eye, forward)) for z in (-2.0, 0.0, 1.0)]
    assert [item.sort_depth for item in plan.translucent] == pytest.approx(expected)


# --- frustum culling ----------------------------------------------------------

FOV, NEAR, FAR = 40.0, 1.0, 20.0


def _frustum_scene(objects):
    """The eye at the origin looking down -z: the side planes are at ±FOV/2 (and
    the aspect's horizontal half-angle), near 1, far 20."""
    return scene_from_dict({"image": {"width": WIDTH, "height": HEIGHT},
                            "camera": {"eye": [0.0, 0.0, 0.0], "lookat": [0.0, 0.0, -1.0], "fov": FOV,
                                       "near": NEAR, "far": FAR}, "light": LIGHT, "object": objects})


def _beside_top_plane(depth, radius, factor):
    """The height of a sphere's centre at ``depth`` whose distance from the top
    plane is ``factor`` × its radius (outside when factor > 1)."""
    half = math.radians(FOV / 2)
    return (factor * radius + depth * math.sin(half)) / math.cos(half)


def test_fixed_and_mesh_objects_outside_the_frustum_are_not_drawn():
    r = 0.5
    ball = {"surface": "sphere", "radius": r, "tessellation": [16, 8]}
    places = {
        "behind the eye": [0.0, 0.0, 3.0],
        "before the near plane": [0.0, 0.0, -(NEAR - r - 0.05)],
        "beyond the far plane": [0.0, 0.0, -(FAR + r + 0.05)],
        "above the top plane": [0.0, _beside_top_plane(6.0, r, 1.02), -6.0],
        "left of the side plane": [-30.0, 0.0, -6.0],
        "just inside the top plane": [0.0, _beside_top_plane(6.0, r, 0.98), -6.0],
        "through the near plane": [0.0, 0.0, -NEAR],
        "in view": [0.0, 0.0, -6.0],
    }
    objects = [{**ball, "translate": t} for t in places.values()]
    for as_mesh in (False, True):
        scene = _frustum_scene(objects)
        if as_mesh:
            scene = _as_meshes(scene)
        plan = Planner().plan(scene)
        reasons = {where: stats["reason"] for where, stats in zip(places, plan.objects)}
        inside = "mesh" if as_mesh else "fixed"
        assert reasons == {where: "outside frustum" if k < 5 else inside for k, where in enumerate(places)}, as_mesh
        assert [stats["triangles"] for stats in plan.objects] == [0] * 5 + [2 * 16 * 8] * 3
        assert [item.obj.index for item in plan.items] == [5, 6, 7]
        # A fixed grid keeps its (m, n) in the stats, a mesh has none.
        assert (plan.objects[0]["m"], plan.objects[0]["n"]) == ((0, 0) if as_mesh else (16, 8))


def test_culled_objects_change_no_pixel(renderer):
    seen = [{"surface": "torus", "R": 0.8, "r": 0.3, "tessellation": [48, 24], "translate": [0.0, 0.0, -5.0]}]
    unseen = [{"surface": "sphere", "radius": 0.5, "tessellation": [24, 12], "translate": t,
               "material": {"opacity": opacity}}
              for t in ([0.0, 0.0, 3.0], [0.0, _beside_top_plane(5.0, 0.5, 1.001), -5.0], [9.0, 0.0, -5.0])
              for opacity in (1.0, 0.5)]
    for mode in ("sorted", "peel"):
        scene = _frustum_scene(seen + unseen)
        scene = dataclasses.replace(scene, image=dataclasses.replace(scene.image, transparency=mode))
        stats: dict = {}
        image = renderer.render(_as_meshes(scene, rows={0, 2, 3}), stats=stats)
        assert [o["reason"] for o in stats["objects"]] == ["mesh"] + ["outside frustum"] * 6
        alone = dataclasses.replace(scene, objects=scene.objects[:1])
        assert np.array_equal(image, renderer.render(alone)), mode


# --- spatial clusters ------------------------------------------------------------

def _morton_reference(points: np.ndarray) -> np.ndarray:
    """Morton codes bit by bit: 16 bits per axis over the points' box, x lowest
    (quantized as the code does, so that cell boundaries round alike)."""
    low, high = points.min(axis=0).astype(np.float64), points.max(axis=0).astype(np.float64)
    q = ((points - low) * (65535.0 / np.where(high > low, high - low, 1.0))).astype(np.uint64)
    code = np.zeros(len(points), np.uint64)
    for bit in range(16):
        for axis in range(3):
            code |= ((q[:, axis] >> np.uint64(bit)) & np.uint64(1)) << np.uint64(3 * bit + axis)
    return code


def _shuffled_torus(seed=3, m=96, n=48):
    torus = surfaces.make_surface("torus", {"R": 1.0, "r": 0.4})
    order = np.random.default_rng(seed).permutation(2 * m * n)
    return _mesh_of(torus, m, n, order)


def test_spatial_order_is_a_morton_sorted_regrouping_in_fixed_runs():
    mesh = _shuffled_torus()
    indices, triangles = clusters.spatial_order(mesh.positions, mesh.indices)
    t = mesh.triangle_count
    assert indices.dtype == np.uint32 and indices.size == 3 * t
    as_rows = lambda ix: np.sort(ix.reshape(-1, 3).view([("a", "u4"), ("b", "u4"), ("c", "u4")]).ravel())
    assert np.array_equal(as_rows(indices), as_rows(mesh.indices))       # the same triangles, each once
    size = clusters.mesh_cluster_size(t)
    assert 64 <= size <= 256 and triangles.sum() == t
    assert np.all(triangles[:-1] == size) and 0 < triangles[-1] <= size
    tri = indices.reshape(-1, 3)
    centroids = mesh.positions[tri[:, 0]] + mesh.positions[tri[:, 1]] + mesh.positions[tri[:, 2]]
    assert np.all(np.diff(_morton_reference(centroids).astype(np.float64)) >= 0)
    # Spatial: a cluster spans a patch of the torus, where runs of the (shuffled)
    # file order span all of it (its outer radius is 1.4).
    bounds = clusters.build(mesh.positions, indices, triangles)
    in_file_order = clusters.build(mesh.positions, mesh.indices, triangles)
    assert np.median(in_file_order.radius) > 1.0
    assert np.median(bounds.radius) < 0.4 * np.median(in_file_order.radius)


def test_spatial_clusters_of_a_closed_mesh_drop_only_triangles_facing_away():
    mesh = _shuffled_torus()
    indices, triangles = clusters.spatial_order(mesh.positions, mesh.indices)
    bounds = clusters.build(mesh.positions, indices, triangles)
    tri = indices.reshape(-1, 3)
    p = mesh.positions.astype(np.float64)
    a, b, c = p[tri[:, 0]], p[tri[:, 1]], p[tri[:, 2]]
    normal = np.cross(b - a, c - a)
    owner = np.repeat(np.arange(bounds.count), triangles)
    rng = np.random.default_rng(11)
    dropped_share = []
    for eye in rng.normal(size=(30, 3)) * rng.choice([2.5, 6.0, 30.0], size=(30, 1)):
        dropped = clusters.facing_away(bounds, eye, "back")[owner]
        facing = np.einsum("ij,ij->i", normal, a - eye)         # > 0: faces away from the eye
        assert np.all(facing[dropped] >= 0.0), eye
        dropped_share.append(dropped.mean())
    # From outside about half a torus faces away; the cones catch a good part of it
    # even though the file's triangle order was random (grid blocks of the same
    # torus: ~0.37; tests/test_clusters.py asks those for more than 0.15).
    assert np.mean(dropped_share) > 0.15, dropped_share


def test_a_closed_mesh_culled_by_clusters_draws_the_whole_mesh_image(renderer):
    from vkpipe.renderer import Renderer

    # Seen obliquely: the near side of the ring over the far one.
    scene = _scene([{"surface": "torus", "R": 1.0, "r": 0.4, "tessellation": [96, 48],
                     "rotate": {"axis": [1.0, 0.0, 0.0], "angle": 60.0}}])
    obj = dataclasses.replace(scene.objects[0], surface="mesh", params={}, tessellation="auto")
    obj.__dict__["_shape"] = _shuffled_torus()
    scene = dataclasses.replace(scene, objects=(obj,))
    # Translucent, the torus's front faces overlap: they blend in the file's order,
    # culling or not (in Morton order 163 pixels differ, by up to 62 levels).
    glass = dataclasses.replace(obj, material=dataclasses.replace(obj.material, opacity=0.5))
    glass.__dict__["_shape"] = obj.shape
    glass_scene = dataclasses.replace(scene, objects=(glass,))
    culled = _render_twice(renderer, scene)
    culled_glass = renderer.render(glass_scene)
    with Renderer(validation=True, cluster_culling=False) as whole:
        expected = _render_twice(whole, scene)
        expected_glass = whole.render(glass_scene)
        assert whole.validation_messages == []
    assert renderer.cluster_culling, "the device lacks drawIndirectCount: nothing was tested"
    for frame in (0, 1):
        assert np.array_equal(culled[frame], expected[frame]), frame
    assert np.array_equal(culled_glass, expected_glass)
    stats = culled[2]["objects"][0]
    assert stats["triangles"] == 2 * 96 * 48 and stats["triangles_drawn"] < stats["triangles"]
    assert "triangles_drawn" not in expected[2]["objects"][0]


def test_an_open_small_or_translucent_mesh_is_drawn_whole():
    plane = surfaces.make_surface("plane", {})
    big, small = _mesh_of(plane, 64, 32), _mesh_of(plane, 8, 4)
    objects = [{"surface": "plane", "tessellation": [8, 4], "cull": cull, "material": {"opacity": opacity}}
               for cull, opacity in (("none", 1.0), ("back", 1.0), ("back", 1.0), ("back", 0.5))]
    scene = _scene(objects)
    placed = []
    for obj, mesh in zip(scene.objects, (big, big, small, big)):
        obj = dataclasses.replace(obj, surface="mesh", params={}, tessellation="auto")
        obj.__dict__["_shape"] = mesh
        placed.append(obj)
    plan = Planner().plan(dataclasses.replace(scene, objects=tuple(placed)))
    # Culled, opaque and of at least clusters.MIN_TRIANGLES triangles: the only one
    # clustered (a translucent mesh's faces blend in the file's order).
    assert [item.mesh.clustered for item in plan.items] == [False, True, False, False]


# --- memory budget -------------------------------------------------------------

def test_a_mesh_over_the_memory_budget_is_refused(renderer):
    scene = _as_meshes(_scene([SPHERE]))
    m, n = SPHERE["tessellation"]
    # (m + 1)(n + 1) vertices of 32 bytes, 2mn triangles of three 4-byte indices.
    needed = (m + 1) * (n + 1) * 32 + 2 * m * n * 12
    assert scene.objects[0].shape.nbytes == needed
    over = dataclasses.replace(scene, image=dataclasses.replace(scene.image, memory_budget=needed - 1))
    with pytest.raises(SceneError) as raised:
        renderer.render(over)
    assert raised.value.key_path == "object[0].file" and "\n" not in str(raised.value)
    assert f"{2 * m * n} triangles" in str(raised.value)
    at = dataclasses.replace(scene, image=dataclasses.replace(scene.image, memory_budget=needed))
    renderer.render(at)


def _grid_bytes(m: int, n: int) -> int:
    return (m + 1) * (n + 1) * 32 + 6 * m * n * 4


def test_auto_grids_share_what_a_mesh_leaves_of_the_budget():
    objects = ([{**SPHERE, "translate": [-1.5, 0.0, 0.0]}]
               + [{"surface": "torus", "R": 0.5 + 0.01 * i, "r": 0.2, "tessellation": "auto",
                   "translate": [0.4 * i - 1.0, 0.0, 0.0]} for i in range(6)])
    free = Planner().plan(_as_meshes(_scene(objects, tolerance=0.05), rows={0}))
    demand = sum(_grid_bytes(o["m"], o["n"]) for o in free.objects[1:])
    m, n = SPHERE["tessellation"]
    mesh_bytes = (m + 1) * (n + 1) * 32 + 2 * m * n * 12
    budget = mesh_bytes + demand // 2
    plan = Planner().plan(_as_meshes(_scene(objects, tolerance=0.05, memory_budget=budget), rows={0}))
    assert plan.objects[0]["reason"] == "mesh"
    assert sum(_grid_bytes(o["m"], o["n"]) for o in plan.objects[1:]) <= budget - mesh_bytes
    assert "budget" in {o["reason"] for o in plan.objects[1:]}


def test_a_mesh_is_uploaded_once_for_every_object_and_instance_of_it(renderer):
    # (A mesh no other test draws: the shared renderer's cache would hold it already.)
    ball = {**SPHERE, "radius": 0.9, "tessellation": [50, 26]}
    scene = _as_meshes(_scene([{**ball, "translate": [-1.0, 0.0, 0.0]}, {**ball, "translate": [1.0, 0.0, 0.0]}]))
    first, second = scene.objects
    # The second object's mesh: an equal mesh made again from the same arrays.
    again = MeshShape(first.shape.positions, first.shape.indices, normals=first.shape.normals,
                      uvs=first.shape.uvs)
    assert again is not first.shape and again == first.shape
    second.__dict__["_shape"] = again
    before = set(map(id, renderer.mesh_cache.meshes.values()))
    stats: dict = {}
    renderer.render(scene, stats=stats)
    made = [mesh for mesh in renderer.mesh_cache.meshes.values() if id(mesh) not in before]
    assert len(made) == 1 and made[0].index_count == 3 * first.shape.triangle_count
    stats_again: dict = {}
    renderer.render(dataclasses.replace(scene, objects=(second,)), stats=stats_again)
    assert stats_again["tessellate_ms"] == 0.0 and stats_again["upload_ms"] == 0.0
    assert [mesh for mesh in renderer.mesh_cache.meshes.values() if id(mesh) not in before] == made


def test_a_mesh_interleaved_on_the_host_draws_the_same_image(renderer, monkeypatch):
    """Where buffers are staged into device memory (no host-visible device-local
    memory) the vertex layout is made on the host first: the same bytes."""
    built_in = _scene([{**TORUS, "tessellation": [40, 20]}])
    expected = renderer.render(built_in)
    monkeypatch.setattr(renderer.mesh_cache, "direct_upload", False)
    _assert_same(renderer.render(_as_meshes(built_in)), expected, "staged")
