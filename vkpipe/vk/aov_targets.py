"""The images of the AOV pass (vkpipe/aov_pass.py): two RGBA32F colour targets,
a D32F depth image, all single-sample, and one host buffer both are copied into.

Attachment 0 holds (view distance, object index, u, v) and attachment 1 (world
normal, coverage) of the nearest surface at each pixel centre
(shaders_glsl/aov.frag). Everything is freed in ``close()`` in reverse order.
They are made for a size and kept until the next size or the renderer's close:
68 bytes a pixel (two 16-byte images, a 4-byte depth, 32 bytes of readback).
"""
from __future__ import annotations

import numpy as np
import vulkan as vk

from ..errors import DeviceError
from .device import Device, format_name
from .memory import Buffer, Image
from .target import COLOR_ASPECT, COPY_SOURCE, copy_color_to_buffer, make_buffer_host_readable, use

AOV_FORMAT = vk.VK_FORMAT_R32G32B32A32_SFLOAT
AOV_DEPTH_FORMAT = vk.VK_FORMAT_D32_SFLOAT
AOV_ATTACHMENTS = 2
_PIXEL_BYTES = 16


class AovTargets:
    """The AOV pass's images for one size; ``read()`` after the frame ran."""

    def __init__(self, device: Device, width: int, height: int) -> None:
        self.device = device
        self.key = (width, height)
        self.width, self.height = width, height
        self.images: list[Image] = []
        self.depth: Image | None = None
        self.readback: Buffer | None = None
        for vk_format, features in ((AOV_FORMAT, vk.VK_FORMAT_FEATURE_COLOR_ATTACHMENT_BIT),
                                    (AOV_DEPTH_FORMAT, vk.VK_FORMAT_FEATURE_DEPTH_STENCIL_ATTACHMENT_BIT)):
            if device.format_features(vk_format) & features != features:
                raise DeviceError(f"the AOV pass needs {format_name(vk_format)} as an attachment, "
                                  f"which {device.physical.name!r} lacks")
        try:
            for _ in range(AOV_ATTACHMENTS):
                self.images.append(Image(device, width, height, AOV_FORMAT,
                                         vk.VK_IMAGE_USAGE_COLOR_ATTACHMENT_BIT
                                         | vk.VK_IMAGE_USAGE_TRANSFER_SRC_BIT, COLOR_ASPECT))
            self.depth = Image(device, width, height, AOV_DEPTH_FORMAT,
                               vk.VK_IMAGE_USAGE_DEPTH_STENCIL_ATTACHMENT_BIT, vk.VK_IMAGE_ASPECT_DEPTH_BIT)
            self.readback = Buffer(device, AOV_ATTACHMENTS * width * height * _PIXEL_BYTES,
                                   vk.VK_BUFFER_USAGE_TRANSFER_DST_BIT, host_visible=True, host_cached=True)
        except BaseException:
            self.close()
            raise

    @property
    def all_images(self) -> tuple[Image, ...]:
        return (*self.images, self.depth)

    def copy_to_readback(self, cmd) -> None:
        """Copy both colour images (left as attachments) into the host buffer, one after the other."""
        size = self.width * self.height * _PIXEL_BYTES
        for index, image in enumerate(self.images):
            use(cmd, image, COPY_SOURCE)
            copy_color_to_buffer(cmd, image, COPY_SOURCE.layout, self.readback, index * size)
        make_buffer_host_readable(cmd, self.readback)

    def read(self) -> np.ndarray:
        """Both attachments as a (2, height, width, 4) float32 view of the host buffer, row 0
        at the top: valid until the next frame writes it (copy what is kept)."""
        count = AOV_ATTACHMENTS * self.width * self.height * 4
        return self.readback.array("<f4", count).reshape(AOV_ATTACHMENTS, self.height, self.width, 4)

    def close(self) -> None:
        if self.readback is not None:
            self.readback.close()
        if self.depth is not None:
            self.depth.close()
        for image in reversed(self.images):
            image.close()
        self.images, self.depth, self.readback = [], None, None
