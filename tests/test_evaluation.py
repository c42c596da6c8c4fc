"""Surfaces evaluated on the device by a compute kernel (vkpipe/evaluation.py)
against numpy's evaluation of the same surface."""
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


@pytest.mark.parametrize("frame", [0, 13, 39])
def test_device_evaluated_flag_equals_numpy(renderer, frame):
    scene = scene_at(parse_scene(FLAG_SCENE), frame)
    renderer.render(scene)
    obj = scene.objects[0]
    mesh = renderer.meshes[renderer.object_meshes[obj.index]]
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


def test_device_and_numpy_evaluation_draw_the_same_picture():
    from vkpipe.renderer import Renderer

    animated = parse_scene(FLAG_SCENE)
    with Renderer(validation=True) as device, Renderer(validation=True, gpu_tessellation=False) as host:
        for frame in (0, 7, 21):
            scene = scene_at(animated, frame)
            a, b = device.render(scene), host.render(scene)
            delta = np.abs(a.astype(int) - b.astype(int)).max(axis=-1)
            # Rounding differences move a few edge pixels by one level.
            assert delta.max() <= 2 and (delta > 0).mean() < 0.002, (frame, delta.max(), (delta > 0).sum())
            assert a.std() > 10
        assert all(m.evaluation is None for m in host.meshes.values())
        # One evaluated mesh, rewritten in place each frame; the commands recorded once.
        assert len(device.meshes) == 1 and device.recordings == 1
    assert device.validation_messages == [] and host.validation_messages == []
