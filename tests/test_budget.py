"""The memory budget: grids are chosen within ``[image] memory_budget`` before
anything is allocated, a tiny tolerance or field of view cannot run memory
away, and the memory of a large mesh is given back once it is not drawn.

The budget counts vertex and index bytes: (M + 1)(N + 1) vertices of 32 bytes
and 6 M N indices of 4 bytes per grid (written out here, independently of the
renderer)."""
from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from vkpipe import tessellation, transforms
from vkpipe.errors import SceneError
from vkpipe.scene import scene_from_dict
from vkpipe.surfaces import make_surface

ROOT = Path(__file__).resolve().parent.parent
MIB = 1 << 20


def grid_bytes(m: int, n: int) -> int:
    return (m + 1) * (n + 1) * 32 + 6 * m * n * 4


def _scene(objects, *, width=96, height=72, budget=None, tolerance=None, fov=None):
    scene = scene_from_dict({"image": {"width": width, "height": height}, "camera": {"eye": [0.0, 0.0, 4.0]},
                             "object": objects})
    image = scene.image
    if budget is not None:
        image = dataclasses.replace(image, memory_budget=budget)
    if tolerance is not None:      # below what a scene file may say: a Scene made in code
        image = dataclasses.replace(image, tolerance=tolerance)
    camera = scene.camera if fov is None else dataclasses.replace(scene.camera, fov=fov)
    return dataclasses.replace(scene, image=image, camera=camera)


def _render(renderer, scene) -> list[dict]:
    stats: dict = {}
    renderer.render(scene, stats=stats)
    return stats["objects"]


def test_fixed_grids_over_the_budget_are_refused_before_anything_is_allocated(renderer):
    objects = [{"surface": "sphere", "radius": 0.5, "tessellation": [64, 32], "translate": [-1.0, 0.0, 0.0]},
               {"surface": "torus", "tessellation": [512, 256]},
               {"surface": "sphere", "radius": 0.3, "tessellation": [256, 128], "translate": [1.0, 0.0, 0.0]}]
    total = grid_bytes(64, 32) + grid_bytes(512, 256) + grid_bytes(256, 128)
    meshes = dict(renderer.mesh_cache.meshes)
    with pytest.raises(SceneError) as raised:
        renderer.render(_scene(objects, budget=total - 1))
    error = raised.value
    assert error.key_path == "object[1].tessellation"
    message = str(error)
    # The largest first, with the estimate of the whole.
    assert message.index("object[1] [512, 256]") < message.index("object[2] [256, 128]")
    assert f"{total / MIB:.3g} MiB" in message and "\n" not in message
    assert renderer.mesh_cache.meshes == meshes       # nothing of the refused scene was made
    renderer.render(_scene(objects, budget=total))   # at the budget: fits


def test_a_mesh_shared_by_many_objects_counts_once(renderer):
    objects = [{"surface": "sphere", "radius": 0.1, "tessellation": [64, 32],
                "translate": [0.25 * (i % 10) - 1.2, 0.25 * (i // 10) - 1.2, 0.0]} for i in range(100)]
    stats = _render(renderer, _scene(objects, budget=grid_bytes(64, 32)))
    assert [o["reason"] for o in stats] == ["fixed"] * 100


@pytest.mark.parametrize("extreme", [{"tolerance": 1e-9}, {"fov": 1e-7}])
def test_a_tiny_tolerance_or_field_of_view_gets_the_finest_grid_that_fits(renderer, extreme):
    """With the default budget, the pixel cap (16 vertices per pixel) holds a
    96 x 72 image's sphere to a grid of at most 110,592 vertices; with a small
    budget on a large image, the budget itself."""
    [sphere] = _render(renderer, _scene([{"surface": "sphere", "tessellation": "auto"}], **extreme))
    assert sphere["reason"] == "budget"
    vertices = (sphere["m"] + 1) * (sphere["n"] + 1)
    assert 16 * 96 * 72 // 2 < vertices <= 16 * 96 * 72
    budget = 3 * MIB
    [sphere] = _render(renderer, _scene([{"surface": "sphere", "tessellation": "auto"}], width=1024, height=768,
                                        budget=budget, **extreme))
    assert sphere["reason"] == "budget"
    assert budget // 2 < grid_bytes(sphere["m"], sphere["n"]) <= budget


def test_the_budget_is_shared_fairly_among_auto_objects(renderer):
    """A small, far object asks for little and keeps its own choice; two greedy
    ones split the rest evenly."""
    far = {"surface": "sphere", "radius": 0.01, "tessellation": "auto", "translate": [0.0, 0.8, -15.0]}
    greedy = [{"surface": "sphere", "radius": 0.5, "tessellation": "auto", "translate": [x, 0.0, 0.0]}
              for x in (-0.7, 0.7)]
    budget = 2 * MIB
    scene = _scene([far, *greedy], width=800, height=600, budget=budget, tolerance=0.002)
    small, left, right = _render(renderer, scene)
    # The far sphere's grid is what the auto rule picks for it with no budget at all.
    model = transforms.model_matrix(1.0, (0.0, 1.0, 0.0), 0.0, (0.0, 0.8, -15.0))
    view = transforms.look_at((0.0, 0.0, 4.0), (0.0, 0.0, 0.0), (0.0, 1.0, 0.0))
    alone = tessellation.choose_tessellation(make_surface("sphere", {"radius": 0.01}), model, view, 40.0, 600,
                                             1.0, 20.0, 0.002, max_vertices=1 << 40, aspect=800 / 600)
    assert (small["m"], small["n"], small["reason"]) == (alone.m, alone.n, "auto")
    assert left["reason"] == right["reason"] == "budget"
    share = (budget - grid_bytes(small["m"], small["n"])) / 2
    for obj in (left, right):
        assert share / 2 < grid_bytes(obj["m"], obj["n"]) <= share
    assert sum(grid_bytes(o["m"], o["n"]) for o in (small, left, right)) <= budget


def _run_python(code: str) -> dict:
    """Run ``code`` in a fresh interpreter (its own peak RSS); it prints one JSON line."""
    result = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True,
                            cwd=ROOT, env={**os.environ}, timeout=600)
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout.strip().splitlines()[-1])


MEMORY_PROBE = """
    import dataclasses, json
    from vkpipe.renderer import Renderer
    from vkpipe.scene import scene_from_dict

    def status(key):
        for line in open("/proc/self/status"):
            if line.startswith(key + ":"):
                return int(line.split()[1]) // 1024     # MiB

    def scene(tessellation, width=96, height=72, **image):
        base = scene_from_dict({"image": {"width": width, "height": height},
                                "object": [{"surface": "sphere", "tessellation": tessellation}]})
        return dataclasses.replace(base, image=dataclasses.replace(base.image, **image))
"""


def test_no_render_of_a_small_image_needs_much_memory():
    """A 96 x 72 image with an auto sphere at a tolerance of 1e-9 pixels or a
    field of view of 1e-7 degrees asked for gigabytes; now its peak RSS stays
    at a few hundred MB (the interpreter, numpy and the driver included)."""
    probe = _run_python(MEMORY_PROBE + """
    with Renderer() as renderer:
        renderer.render(scene("auto", tolerance=1e-9))
        base = scene("auto")
        renderer.render(dataclasses.replace(base, camera=dataclasses.replace(base.camera, fov=1e-7)))
        messages = len(renderer.validation_messages)
    print(json.dumps({"peak": status("VmHWM"), "messages": messages}))
    """)
    assert probe["messages"] == 0
    assert probe["peak"] < 400, probe


def test_memory_of_a_large_mesh_is_given_back():
    """After a [4096, 2048] sphere (470 MB of buffers) RSS falls back to within
    100 MB of what it was before it, once later frames stop drawing it, and
    after close()."""
    probe = _run_python(MEMORY_PROBE + """
    renderer = Renderer()
    for tessellation in ([16, 8], [24, 12]):
        renderer.render(scene(tessellation))
    before = status("VmRSS")
    renderer.render(scene([4096, 2048]))
    during = status("VmRSS")
    for tessellation in ([16, 8], [24, 12], [20, 10]):
        renderer.render(scene(tessellation))
    after = status("VmRSS")
    messages = len(renderer.validation_messages)
    renderer.close()
    print(json.dumps({"before": before, "during": during, "after": after, "closed": status("VmRSS"),
                      "messages": messages}))
    """)
    assert probe["messages"] == 0
    assert probe["during"] > probe["before"] + 400, probe       # the mesh was really there
    assert probe["after"] <= probe["before"] + 100, probe
    assert probe["closed"] <= probe["before"] + 100, probe


def test_a_mesh_counts_its_vertices_and_indices_against_the_budget(renderer):
    """A triangle mesh takes V · 32 + T · 12 bytes; over the budget of a Scene made in
    code it is refused at object[i].file with its size, as the loader refuses it."""
    from vkpipe.shapes.mesh import MeshShape
    # An octahedron: 6 vertices, 8 triangles, outward.
    positions = [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]]
    triangles = [[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]]
    mesh = MeshShape(positions, triangles)
    size = 6 * 32 + 8 * 3 * 4
    base = _scene([{"surface": "sphere", "tessellation": [8, 4]}], budget=size + grid_bytes(8, 4))
    placed = dataclasses.replace(base.objects[0], surface="mesh", params={})
    placed.__dict__["_shape"] = mesh       # as the loader places a shape
    scene = dataclasses.replace(base, objects=(placed,))
    renderer.render(scene)                 # fits
    small = dataclasses.replace(scene, image=dataclasses.replace(scene.image, memory_budget=size - 1))
    with pytest.raises(SceneError) as raised:
        renderer.render(small)
    assert raised.value.key_path == "object[0].file"
    assert f"needs {size} bytes" in str(raised.value) and "8 triangles and 6 vertices" in str(raised.value)
