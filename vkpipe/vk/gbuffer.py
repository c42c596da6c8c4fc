"""The deferred path's G-buffer (vkpipe/deferred.py): one RGBA32F colour image of the
frame's size, single-sample, written by the visibility pass and read texel for texel
by the shading pass through one sampling descriptor set (layout set 2).

Each texel holds (u, v, tag, window depth) of the nearest deferred surface: the
interpolated texture coordinates, ±(object index + 1) (negative on a back face; 0
where no deferred object is) and gl_FragCoord.z (shaders_glsl/gbuffer.frag). The
frame's own depth image is the pass's depth attachment. Made for a size and kept until
the next size or the renderer's close: 16 bytes a pixel.
"""
from __future__ import annotations

import vulkan as vk

from .device import Device
from .pipeline import DescriptorLayout
from .texture import Sampler
from .transparency import COLOR, _PassImages, _require

GBUFFER_FORMAT = vk.VK_FORMAT_R32G32B32A32_SFLOAT
GBUFFER_CLEAR = (0.0, 0.0, 0.0, 0.0)     # tag 0: no deferred object


class GBuffer(_PassImages):
    """The G-buffer image of one size and its sampling set (``image``, ``sampling_set``)."""

    def __init__(self, device: Device, layout: DescriptorLayout, sampler: Sampler, width: int,
                 height: int) -> None:
        super().__init__(device, layout, sampler)
        self.key = (width, height)
        _require(device, GBUFFER_FORMAT,
                 vk.VK_FORMAT_FEATURE_COLOR_ATTACHMENT_BIT | vk.VK_FORMAT_FEATURE_SAMPLED_IMAGE_BIT,
                 'path = "deferred" (the G-buffer)')
        try:
            self.image = self._image(width, height, GBUFFER_FORMAT,
                                     vk.VK_IMAGE_USAGE_COLOR_ATTACHMENT_BIT | vk.VK_IMAGE_USAGE_SAMPLED_BIT, COLOR)
            self.sampling_set = self._sampling_set(self.image)
        except BaseException:
            self.close()
            raise
