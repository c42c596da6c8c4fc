"""The thin Vulkan layer on its own: validation capture, memory, staging, timestamps."""
from __future__ import annotations

import numpy as np
import vulkan as vk

from vkpipe.vk import Buffer, Device, Instance
from vkpipe.vk.memory import buffer_with_data


def test_validation_messenger_catches_a_real_error():
    """Proves that 'zero validation messages' in the suite means something."""
    with Instance(validation=True) as instance:
        with Device(instance, instance.choose_device()) as device:
            info = vk.VkBufferCreateInfo(sType=vk.VK_STRUCTURE_TYPE_BUFFER_CREATE_INFO, size=0,
                                         usage=vk.VK_BUFFER_USAGE_VERTEX_BUFFER_BIT,
                                         sharingMode=vk.VK_SHARING_MODE_EXCLUSIVE)
            try:
                handle = vk.vkCreateBuffer(device.handle, info, None)
                vk.vkDestroyBuffer(device.handle, handle, None)
            except vk.VkError:
                pass
        assert any("size" in text for text in instance.validation_errors()), instance.messages


def test_staging_upload_round_trip(renderer):
    device = renderer.device
    data = np.arange(1000, dtype=np.float32) * 0.5
    with buffer_with_data(device, data, vk.VK_BUFFER_USAGE_TRANSFER_SRC_BIT, staging=True) as gpu, \
            Buffer(device, data.nbytes, vk.VK_BUFFER_USAGE_TRANSFER_DST_BIT) as back:
        assert gpu.mapped is None  # really went through the staging copy
        with device.one_time_commands() as cmd:
            vk.vkCmdCopyBuffer(cmd, gpu.handle, back.handle, 1,
                               [vk.VkBufferCopy(srcOffset=0, dstOffset=0, size=data.nbytes)])
        assert np.array_equal(back.array(np.float32, data.size), data)


def test_device_choice_prefers_lavapipe_and_accepts_substrings():
    with Instance(validation=False) as instance:
        assert "llvmpipe" in instance.choose_device().name
        assert "llvmpipe" in instance.choose_device("LLVM").name


def test_gpu_time_is_measured(renderer):
    from vkpipe.scene import scene_from_dict

    stats: dict = {}
    renderer.render(scene_from_dict({"image": {"width": 64, "height": 64},
                                     "object": [{"surface": "sphere", "tessellation": [8, 4]}]}),
                    stats=stats)
    assert 0 < stats["gpu_ms"] < stats["total_ms"] + 1000


def test_rgba_to_rgb_packing_equals_the_plain_slice():
    from vkpipe.vk.target import rgba_to_rgb

    rng = np.random.default_rng(7)
    for shape in [(1, 1), (3, 5), (257, 129)]:
        rgba = rng.integers(0, 256, shape + (4,), dtype=np.uint8)
        packed = rgba_to_rgb(rgba.reshape(-1).view("<u4")).reshape(shape + (3,))
        assert np.array_equal(packed, rgba[..., :3])
