"""The frame plan, with no Vulkan device: every test scene plans, and what a
plan holds (draw order, passes, culled objects, grids within the budget,
uniform data, stats) is what a hand computation of the scene says."""
from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from vkpipe import clusters, surfaces
from vkpipe.errors import SceneError
from vkpipe.frame_stats import FrameStats, measured
from vkpipe.gpu_layout import PASS_COLOUR, PASS_OIT, PASS_PEEL, SURFACE_CONSTANTS
from vkpipe.plan import Planner, cull_clusters
from vkpipe.scene import load_scene, mesh_bytes, scene_from_dict

ROOT = Path(__file__).resolve().parent.parent
SCENE_FILES = sorted((ROOT / "tests" / "scenes").glob("*.toml")) + sorted((ROOT / "examples").glob("*.toml"))
# The keys of Renderer.render(stats=...), in order: the CLI, benchmarks and studies read them.
STATS_KEYS = ["device", "width", "height", "samples", "triangles", "draws", "transparency", "peel_layers_drawn",
              "tessellate_ms", "upload_ms", "prepare_ms", "wait_ms", "gpu_ms", "gpu_stages_ms", "readback_ms",
              "total_ms", "texture_uploads", "objects"]
EYE_Z = 5.0     # the camera of the scenes below: at (0, 0, 5), looking at the origin (down -z)


def scene(objects, **image):
    return scene_from_dict({"image": {"width": 64, "height": 48, **image},
                            "camera": {"eye": [0.0, 0.0, EYE_Z], "lookat": [0.0, 0.0, 0.0]},
                            "object": objects})


def sphere(z: float, opacity: float = 1.0, **extra):
    return {"surface": "sphere", "radius": 0.2, "tessellation": [8, 4], "translate": [0.0, 0.0, z],
            "material": {"opacity": opacity}, **extra}


def plan_of(scene_, **options):
    return Planner(**options).plan(scene_)


def test_every_scene_plans_in_a_process_that_never_imports_vulkan():
    code = (
        "import json, sys\n"
        "from vkpipe.plan import Planner\n"
        "from vkpipe.scene import load_scene\n"
        f"files = {[str(path) for path in SCENE_FILES]!r}\n"
        "planned = {}\n"
        "for path in files:\n"
        "    plan = Planner().plan(load_scene(path))\n"
        "    planned[path] = len(plan.items)\n"
        "print(json.dumps({'planned': planned, 'vulkan': 'vulkan' in sys.modules,\n"
        "                  'vk': sorted(m for m in sys.modules if m.startswith('vkpipe.vk'))}))\n")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert len(report["planned"]) == len(SCENE_FILES) >= 40
    assert report["vulkan"] is False and report["vk"] == []


@pytest.mark.parametrize("path", SCENE_FILES, ids=[p.stem for p in SCENE_FILES])
def test_each_scene_plan_partitions_its_visible_objects(path):
    loaded = load_scene(path)
    plan = plan_of(loaded)
    assert [o["index"] for o in plan.objects] == [o.index for o in loaded.objects]
    visible = [o.index for o, stats in zip(loaded.objects, plan.objects) if stats["reason"] != "outside frustum"]
    assert [item.obj.index for item in plan.items] == visible
    assert [item.slot for item in plan.items] == list(range(len(visible)))
    assert sorted(i.slot for i in plan.opaque + plan.deferred + plan.translucent) == list(range(len(visible)))
    assert all(item.obj.material.opacity >= 1.0 for item in plan.opaque + plan.deferred)
    assert all(item.deferred_program is not None for item in plan.deferred)
    assert all(item.obj.material.opacity < 1.0 for item in plan.translucent)
    assert plan.object_data.shape == (len(visible),)


def test_sorted_translucent_objects_are_drawn_back_to_front():
    # File order: middle, nearest, farthest, with an opaque one first.
    objects = [sphere(-1.0), sphere(0.0, 0.5), sphere(1.0, 0.5), sphere(-3.0, 0.5)]
    plan = plan_of(scene(objects, transparency="sorted"))
    assert [item.obj.index for item in plan.opaque] == [0]
    assert [item.obj.index for item in plan.translucent] == [3, 1, 2]
    # View depth of each centre: the distance from the eye along -z.
    assert [item.sort_depth for item in plan.translucent] == pytest.approx([EYE_Z + 3, EYE_Z, EYE_Z - 1])


def test_sorted_ties_keep_file_order_and_unsorted_keeps_it_always():
    objects = [sphere(0.0, 0.5), sphere(-2.0, 0.5), sphere(0.0, 0.5, translate=[0.5, 0.0, 0.0])]
    assert [i.obj.index for i in plan_of(scene(objects, transparency="sorted")).translucent] == [1, 0, 2]
    for mode in ("unsorted", "oit", "peel"):
        assert [i.obj.index for i in plan_of(scene(objects, transparency=mode)).translucent] == [0, 1, 2], mode


@pytest.mark.parametrize("mode, pass_kind", [("sorted", PASS_COLOUR), ("unsorted", PASS_COLOUR),
                                             ("oit", PASS_OIT), ("peel", PASS_PEEL)])
def test_each_mode_gives_its_translucent_draws_their_pass(mode, pass_kind):
    objects = [sphere(-1.0), sphere(0.0, 0.5, cull="none"), sphere(1.0, 0.5)]
    plan = plan_of(scene(objects, transparency=mode))
    assert [SURFACE_CONSTANTS.value(i.specialization, "PASS") for i in plan.opaque] == [PASS_COLOUR]
    assert [SURFACE_CONSTANTS.value(i.specialization, "PASS") for i in plan.translucent] == [pass_kind] * 2
    two_sided = next(item for item in plan.translucent if item.obj.index == 1)
    # Only the sorted mode draws a two-sided translucent object twice, back faces first.
    assert two_sided.culls == (("front", "back") if mode == "sorted" else ("none",))
    assert plan.draw_count == (4 if mode == "sorted" else 3)
    # The opaque pipeline constants do not depend on the mode.
    assert plan.opaque[0].specialization == plan_of(scene(objects)).opaque[0].specialization


def test_objects_outside_the_frustum_are_dropped():
    objects = [sphere(0.0, tessellation="auto"), sphere(EYE_Z + 10.0, tessellation="auto"),
               sphere(-1.0, tessellation="auto")]
    plan = plan_of(scene(objects))
    behind = plan.objects[1]
    assert behind["reason"] == "outside frustum" and behind["triangles"] == 0 and "evaluated_on" not in behind
    assert [item.obj.index for item in plan.items] == [0, 2] and [item.slot for item in plan.items] == [0, 1]
    assert all(plan.objects[i]["triangles"] == 2 * plan.objects[i]["m"] * plan.objects[i]["n"] > 0 for i in (0, 2))


def test_auto_grids_share_the_memory_budget():
    fixed = [16, 8]
    objects = ([{"surface": "sphere", "radius": 1.0, "tessellation": fixed, "translate": [-1.5, 0.0, 0.0]}]
               + [{"surface": "torus", "R": 0.5 + 0.01 * i, "r": 0.2, "tessellation": "auto",
                   "translate": [0.4 * i - 1.0, 0.0, 0.0]} for i in range(6)])
    free = plan_of(scene(objects, tolerance=0.05))
    demand = sum(mesh_bytes(o["m"], o["n"]) for o in free.objects[1:])
    budget = mesh_bytes(*fixed) + demand // 2
    plan = plan_of(scene(objects, tolerance=0.05, memory_budget=budget))
    assert (plan.objects[0]["m"], plan.objects[0]["n"]) == tuple(fixed)
    assert sum(mesh_bytes(o["m"], o["n"]) for o in plan.objects[1:]) <= budget - mesh_bytes(*fixed)
    assert "budget" in {o["reason"] for o in plan.objects[1:]}
    with pytest.raises(SceneError, match="even the smallest grids") as refused:
        plan_of(scene(objects, memory_budget=mesh_bytes(*fixed) + 1024))
    assert refused.value.key_path == "image.memory_budget"


def test_uniform_blocks_hold_the_scene_values():
    objects = [{"surface": "sphere", "radius": 0.5, "tessellation": [8, 4], "translate": [1.0, 2.0, -3.0],
                "material": {"kd": [0.25, 0.5, 0.75], "shininess": 7.0, "opacity": 0.5}}]
    plan = plan_of(scene(objects, depth="d16", depth_mode="reversed"))
    block = plan.object_data[0]
    assert block["kd"].tolist() == [0.25, 0.5, 0.75, 0.0]
    assert block["params"]["shininess"] == 7.0 and block["params"]["opacity"] == 0.5
    # Column-major, as GLSL reads it: the model's translation is its last column.
    assert block["model"][3].tolist() == [1.0, 2.0, -3.0, 1.0]
    frame = plan.frame_data
    assert frame["eye"].tolist() == [0.0, 0.0, EYE_Z, 0.0]
    assert frame["depth_peel"]["step"] == np.float32(1 / 65535) and frame["depth_peel"]["direction"] == -1.0
    assert frame["counts"]["light_count"] == len(plan.scene.lights)


def test_cluster_culling_keeps_what_faces_the_camera():
    """Step two of planning, given bounds as the mesh cache would hold them: a
    plane turned toward the eye keeps everything, one turned away nothing."""
    m = n = 64
    planes = [{"surface": "plane", "tessellation": [m, n], "cull": "back",
               "rotate": {"axis": [1.0, 0.0, 0.0], "angle": angle}} for angle in (90.0, -90.0)]
    plan = plan_of(scene(planes))
    assert all(item.mesh.clustered for item in plan.items)
    bounds = []
    for item in plan.items:
        mesh = surfaces.tessellate(item.mesh.shape, m, n)
        indices, triangles = clusters.cluster_order(mesh.indices, m, n)
        bounds.append(clusters.build(mesh.positions, indices, triangles))
    cull_clusters(plan, bounds)
    facing, away = plan.items
    assert facing.clusters is None and "triangles_drawn" not in plan.objects[0]
    assert away.clusters is not None and plan.objects[1]["triangles_drawn"] == 0
    untouched = plan_of(scene(planes))
    cull_clusters(untouched, [None, None])
    assert all(item.clusters is None for item in untouched.items)
    assert not plan_of(scene(planes), cluster_culling=False).items[0].mesh.clustered


def test_device_evaluation_is_chosen_per_surface():
    objects = [{"surface": "flag", "tessellation": [20, 10]}, sphere(0.0)]
    for mode in ("vertex", "compute", "host"):
        plan = plan_of(scene(objects), surface_evaluation=mode)
        flag, ball = plan.items
        assert (flag.mesh.evaluation, ball.mesh.evaluation) == (mode, "host")
        assert [o["evaluated_on"] for o in plan.objects] == [mode, "host"]
        assert SURFACE_CONSTANTS.value(flag.specialization, "VERTEX_SOURCE") == (1 if mode == "vertex" else 0)
        phase = plan.object_data[0]["params"]["phase"]
        assert phase == (np.float32(flag.mesh.shape.phase) if mode == "vertex" else 0.0)


def test_frame_stats_keep_the_stats_dict_keys():
    assert [field.name for field in dataclasses.fields(FrameStats)] == STATS_KEYS
    plan = plan_of(scene([sphere(0.0), sphere(EYE_Z + 10.0, tessellation="auto")]))
    clock = {"start": 1.0, "submit": 1.0025, "submitted": 1.004, "read": 1.0041, "end": 1.005}
    stats = measured(device="test", image=plan.scene.image, plan=plan, draws=1, peel_layers_drawn=None,
                     timing={"tessellate_ms": 0.12345, "upload_ms": 0.0}, clock=clock,
                     offsets=[0.0, 0.25, 1.75, 2.0], texture_uploads=0).as_dict()
    assert list(stats) == STATS_KEYS
    assert (stats["width"], stats["height"], stats["samples"], stats["transparency"]) == (64, 48, 1, "sorted")
    assert stats["triangles"] == 2 * 8 * 4
    assert (stats["prepare_ms"], stats["wait_ms"], stats["readback_ms"], stats["total_ms"]) == (2.5, 1.5, 0.9, 5.0)
    assert stats["tessellate_ms"] == 0.123 and stats["gpu_ms"] == 2.0
    assert stats["gpu_stages_ms"] == {"evaluate": 0.25, "passes": 1.5, "readback": 0.25}
    assert stats["objects"][0] == {"index": 0, "surface": "sphere", "m": 8, "n": 4, "triangles": 64,
                                   "reason": "fixed", "estimated_error_px": None, "evaluated_on": "host"}


def test_every_transparency_mode_has_a_plan_policy_and_a_pass():
    from vkpipe import transparency
    from vkpipe.passes import Pass
    from vkpipe.scene import SINGLE_SAMPLE_TRANSPARENCY, TRANSPARENCY_MODES

    assert tuple(TRANSPARENCY_MODES) == transparency.names() == ("sorted", "unsorted", "oit", "peel")
    assert set(SINGLE_SAMPLE_TRANSPARENCY) == {"oit", "peel"}
    assert all(transparency.MODES[mode].name == mode for mode in transparency.MODES)
    assert all(issubclass(transparency.pass_type(mode), Pass) for mode in TRANSPARENCY_MODES)
    assert transparency.pass_type("sorted") is transparency.pass_type("unsorted")   # one forward pass


def test_a_built_in_transparency_mode_cannot_be_replaced_or_removed():
    from vkpipe import transparency

    with pytest.raises(ValueError, match="built in"):
        transparency.unregister("oit")
    with pytest.raises(ValueError, match="already defined"):
        transparency.register(transparency.Translucency("oit", object))
    with pytest.raises(TypeError, match="pass_type"):
        transparency.register(transparency.Translucency("late", "somewhere:Pass"))
    assert transparency.names() == ("sorted", "unsorted", "oit", "peel")


def test_a_scene_changed_to_an_unknown_mode_is_refused_when_planned():
    changed = scene([sphere(0.0, 0.5)])
    changed = dataclasses.replace(changed, image=dataclasses.replace(changed.image, transparency="bogus"))
    with pytest.raises(SceneError) as info:
        plan_of(changed)
    assert info.value.key_path == "image.transparency"
    assert info.value.message == 'must be one of "sorted", "unsorted", "oit", "peel", got "bogus"'
