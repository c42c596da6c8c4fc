"""The deferred path's G-buffer (vkpipe/deferred.py): one colour image of the frame's
size and samples (multisampled with MSAA: one word per sample), written by the visibility pass and read texel for texel
by the shading pass through one sampling descriptor set (layout set 2).

Each texel is one word (shaders_glsl/gbuffer.glsl): the nearest deferred object's tag
(its place among the frame's deferred objects + 1, at most MAX_TAGS; 0 where none is),
whether it shows its back face, and its interpolated (u, v) to 12 bits each, where the
shading pass starts the exact surface's refinement. No depth: the pixel's ray is known
without it. On llvmpipe the shading pass's fetch of a texel with two or more channels,
and a wider attachment in the visibility pass, each cost about what the shading they
save (measured with RGBA32F, RG32_UINT and RGBA16_UINT). The frame's own depth image is
the pass's depth attachment. Made for a size and kept until the next size or the
renderer's close: 4 bytes a pixel.
"""
from __future__ import annotations

import vulkan as vk

from .device import Device
from .pipeline import DescriptorLayout
from .texture import Sampler
from .transparency import COLOR, _PassImages, _require

GBUFFER_FORMAT = vk.VK_FORMAT_R8G8B8A8_UNORM
GBUFFER_CLEAR = (0.0, 0.0, 0.0, 0.0)     # all bits 0 (tag 0: no deferred object)


class GBuffer(_PassImages):
    """The G-buffer image of one size and its sampling set (``image``, ``sampling_set``)."""

    def __init__(self, device: Device, layout: DescriptorLayout, sampler: Sampler, width: int,
                 height: int, samples: int = 1) -> None:
        super().__init__(device, layout, sampler)
        self.key = (width, height, samples)
        _require(device, GBUFFER_FORMAT,
                 vk.VK_FORMAT_FEATURE_COLOR_ATTACHMENT_BIT | vk.VK_FORMAT_FEATURE_SAMPLED_IMAGE_BIT,
                 'path = "deferred" (the G-buffer)')
        try:
            self.image = self._image(width, height, GBUFFER_FORMAT,
                                     vk.VK_IMAGE_USAGE_COLOR_ATTACHMENT_BIT | vk.VK_IMAGE_USAGE_SAMPLED_BIT, COLOR,
                                     samples=samples)
            self.sampling_set = self._sampling_set(self.image)
        except BaseException:
            self.close()
            raise
