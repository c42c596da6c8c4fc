"""Surfaces evaluated on the device (vkpipe/evaluation.py) against numpy's
evaluation of the same surface: the compute kernel's buffer read back, and the
pictures of all three evaluations (vertex shader, compute, numpy)."""
from __future__ import annotations

import numpy as np
import pytest
import vulkan as vk

from vkpipe import surfaces
from vkpipe.scene import parse_scene, scene_at
from vkpipe.vk.memory import Buffer

FLAG_SCENE = """
[animation]
frames = [0, 40]
[image]
width = 160
height = 120
[camera]
eye = [1.0, 0.6, 3.0]
lookat = [1.0, 0.6, 0.0]
vup = [0.0, 1.0, 0.0]
[[light]]
position = [5.0, 5.0, 5.0]
[[object]]
surface = "flag"
W = 2.0
H = 1.2
D = 0.1
K = 10.0
phase = "0.37 * frame"
tessellation = [60, 30]
cull = "none"
"""


def _device_vertices(renderer, mesh) -> np.ndarray:
    """The evaluated vertex buffer, copied into a host-visible one."""
    size = mesh.vertices.size
    with Buffer(renderer.device, size, vk.VK_BUFFER_USAGE_TRANSFER_DST_BIT, host_cached=True) as host:
        with renderer.device.one_time_commands() as cmd:
            vk.vkCmdCopyBuffer(cmd, mesh.vertices.handle, host.handle, 1, [vk.VkBufferCopy(0, 0, size)])
        return host.array(np.float32).reshape(-1, 8).copy()


@pytest.fixture(scope="module")
def compute_renderer():
    from vkpipe.renderer import Renderer

    with Renderer(validation=True, surface_evaluation="compute") as renderer:
        yield renderer
    assert renderer.validation_messages == []


@pytest.mark.parametrize("frame", [0, 13, 39])
def test_device_evaluated_flag_equals_numpy(compute_renderer, frame):
    """flag.comp runs the same flag.glsl as the vertex shaders' evaluation."""
    renderer = compute_renderer
    scene = scene_at(parse_scene(FLAG_SCENE), frame)
    renderer.render(scene)
    obj = scene.objects[0]
    mesh = renderer.mesh_cache.meshes[renderer.mesh_cache.object_meshes[obj.index]]
    assert mesh.evaluation is not None, "the flag was not evaluated on the device"
    device = _device_vertices(renderer, mesh)
    expected = surfaces.tessellate(surfaces.make_surface("flag", obj.params), 60, 30).interleaved()
    assert device.shape == expected.shape == (61 * 31, 8)
    # float32 evaluation of sin/cos at arguments up to K + phase ≈ 24.4: a few ulps of that.
    np.testing.assert_allclose(device[:, 0:3], expected[:, 0:3], rtol=0, atol=5e-7)   # seen: 1.3e-7
    np.testing.assert_allclose(device[:, 3:6], expected[:, 3:6], rtol=0, atol=2e-6)   # seen: 7.9e-7
    np.testing.assert_allclose(np.linalg.norm(device[:, 3:6], axis=1), 1.0, atol=1e-6)
    np.testing.assert_allclose(device[:, 6:8], expected[:, 6:8], rtol=0, atol=1e-7)
    # The phase really moved the surface (the comparison is not of a constant).
    if frame:
        first = surfaces.tessellate(surfaces.make_surface("flag", scene_at(parse_scene(FLAG_SCENE), 0)
                                                          .objects[0].params), 60, 30).interleaved()
        assert np.abs(first[:, 2] - device[:, 2]).max() > 0.01


@pytest.mark.parametrize("shading", ["phong", "gouraud", "flat"])
def test_vertex_compute_and_numpy_evaluation_draw_the_same_picture(shading):
    from vkpipe.renderer import Renderer

    animated = parse_scene(FLAG_SCENE.replace('cull = "none"', f'cull = "none"\nmaterial = {{ shading = "{shading}" }}'))
    modes = ("vertex", "compute", "host")
    renderers = [Renderer(validation=True, surface_evaluation=mode) for mode in modes]
    try:
        for frame in (0, 7, 21):
            scene = scene_at(animated, frame)
            stats: dict = {}
            images = [r.render(scene, stats=stats if r is renderers[0] else None) for r in renderers]
            assert stats["objects"][0]["evaluated_on"] == "vertex"
            assert stats["tessellate_ms"] == 0 or frame == 0
            for mode, image in zip(modes[1:], images[1:]):
                delta = np.abs(images[0].astype(int) - image.astype(int)).max(axis=-1)
                # float32 evaluation against float64: a few pixels move by a level or two.
                assert delta.max() <= 2 and (delta > 0).mean() < 0.002, (mode, frame, delta.max())
            assert images[0].std() > 10
        vertex, compute, host = renderers
        # The vertex shader's flag: one static grid, commands recorded once for every frame.
        assert len(vertex.mesh_cache.meshes) == 1 and vertex.recordings == 1
        assert all(m.evaluation is None and m.vertex_source for m in vertex.mesh_cache.meshes.values())
        assert all(m.evaluation is not None for m in compute.mesh_cache.meshes.values())
        assert all(m.evaluation is None and not m.vertex_source for m in host.mesh_cache.meshes.values())
        assert all(r.validation_messages == [] for r in renderers)
    finally:
        for r in renderers:
            r.close()


@pytest.mark.parametrize("surface_evaluation", ["host", "compute"])
def test_a_frame_of_more_meshes_than_the_cache_holds(surface_evaluation):
    """80 distinct meshes in one frame: none may be evicted (and its buffers
    reused) while the frame still draws it; the compute kernel's descriptor
    sets outgrow one pool."""
    from vkpipe.meshes import MESH_CACHE_SIZE
    from vkpipe.renderer import Renderer
    from vkpipe.scene import scene_from_dict

    count = MESH_CACHE_SIZE + 16
    surface = ({"surface": "sphere", "tessellation": [12, 6]} if surface_evaluation == "host"
               else {"surface": "flag", "W": 0.2, "H": 0.15, "D": 0.02, "tessellation": [12, 6], "cull": "none"})
    objects = [{**surface, **({"radius": 0.05 + 0.001 * i} if surface_evaluation == "host" else {"phase": 0.1 * i}),
                "translate": [(i % 10) * 0.25 - 1.2, (i // 10) * 0.25 - 1.0, 0.0]} for i in range(count)]
    scene = scene_from_dict({"image": {"width": 160, "height": 120}, "camera": {"eye": [0.0, 0.0, 4.0]},
                             "object": objects})
    with Renderer(validation=True, surface_evaluation=surface_evaluation) as bounded:
        image = bounded.render(scene)
        assert len(bounded.mesh_cache.meshes) == count
        again = bounded.render(scene)       # a second frame, the cache over its size: still right
    with Renderer(validation=True, surface_evaluation=surface_evaluation) as roomy:
        roomy.mesh_cache.size = 10 * count
        expected = roomy.render(scene)
    assert bounded.validation_messages == [] and roomy.validation_messages == []
    assert np.array_equal(image, expected) and np.array_equal(again, expected)
