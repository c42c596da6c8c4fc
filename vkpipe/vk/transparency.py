"""The extra images of the order-independent transparency modes.

``OitTargets``: weighted blended OIT (McGuire & Bavoil 2013): an
accumulation (Σ w·α·C, Σ w·α) and a revealage (Π (1 − α)).
``PeelTargets``: depth peeling: one peeled layer's premultiplied colour,
the front-to-back sum of the layers, two depth images
used in turn (one is the current layer's depth attachment while the other,
the previous layer's, is sampled), and one occlusion query per layer with a
buffer of their results (the predicates that skip the layers after an empty one).

Each owns its images and the descriptor sets (layout set 1 / set 2) through
which the passes sample them, and frees them in ``close()`` in reverse order.
The passes themselves are recorded by the renderer.

The accumulation images keep the colour target's precision
(``accumulation_formats``): RGBA32F and an R32F revealage behind the RGBA32F
target of ``Renderer.render_layers``, so its float colour is not rounded to
half floats on the way; RGBA16F and R16F behind every other target (the 8-bit
ones of ``render()``, and the RGBA16F fallback).
"""
from __future__ import annotations

import vulkan as vk

from ..errors import DeviceError
from .device import Device, format_name
from .memory import Buffer, Image
from .pipeline import DescriptorLayout
from .texture import Sampler

_HALF_ACCUMULATION = (vk.VK_FORMAT_R16G16B16A16_SFLOAT, vk.VK_FORMAT_R16_SFLOAT)
_ACCUMULATION = {vk.VK_FORMAT_R32G32B32A32_SFLOAT: (vk.VK_FORMAT_R32G32B32A32_SFLOAT, vk.VK_FORMAT_R32_SFLOAT)}
COLOR = vk.VK_IMAGE_ASPECT_COLOR_BIT
# VK_FORMAT_FEATURE_TRANSFER_DST_BIT (Vulkan 1.1 core); the vulkan package only has a KHR alias set to None.
FORMAT_FEATURE_TRANSFER_DST = 0x4000
_SAMPLED_TARGET = vk.VK_IMAGE_USAGE_COLOR_ATTACHMENT_BIT | vk.VK_IMAGE_USAGE_SAMPLED_BIT


def accumulation_formats(color_format: int) -> tuple[int, int]:
    """(accumulation, revealage) formats of the transparency passes into a ``color_format`` target."""
    return _ACCUMULATION.get(color_format, _HALF_ACCUMULATION)


def _require(device: Device, vk_format: int, features: int, what: str) -> None:
    if device.format_features(vk_format) & features != features:
        raise DeviceError(f"{what}: {format_name(vk_format)} lacks the needed features "
                          f"on {device.physical.name!r}")


class _PassImages:
    """Images plus one sampling descriptor set each; closed in reverse order."""

    def __init__(self, device: Device, layout: DescriptorLayout, sampler: Sampler) -> None:
        self.device, self.layout, self.sampler = device, layout, sampler
        self._images: list[Image] = []
        self._sets: list = []
        self._closers: list = []       # other owned objects, closed last-made first

    def _image(self, *args, **kwargs) -> Image:
        image = Image(self.device, *args, **kwargs)
        self._images.append(image)
        return image

    def _sampling_set(self, image: Image):
        descriptor_set = self.layout.texture_set(image.view, self.sampler.handle)
        self._sets.append(descriptor_set)
        return descriptor_set

    @property
    def images(self) -> tuple[Image, ...]:
        return tuple(self._images)

    def close(self) -> None:
        for close in reversed(self._closers):
            close()
        self._closers.clear()
        for descriptor_set in reversed(self._sets):
            self.layout.free_texture_set(descriptor_set)
        self._sets.clear()
        for image in reversed(self._images):
            image.close()
        self._images.clear()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class OitTargets(_PassImages):
    def __init__(self, device: Device, layout: DescriptorLayout, sampler: Sampler, width: int,
                 height: int, color_format: int) -> None:
        super().__init__(device, layout, sampler)
        if not device.independent_blend:
            raise DeviceError(f'transparency = "oit" needs the independentBlend feature, which '
                              f'{device.physical.name!r} lacks')
        needed = (vk.VK_FORMAT_FEATURE_COLOR_ATTACHMENT_BLEND_BIT | vk.VK_FORMAT_FEATURE_SAMPLED_IMAGE_BIT)
        accumulation, revealage = accumulation_formats(color_format)
        _require(device, accumulation, needed, 'transparency = "oit"')
        _require(device, revealage, needed, 'transparency = "oit"')
        try:
            self.accumulation = self._image(width, height, accumulation, _SAMPLED_TARGET, COLOR)
            self.revealage = self._image(width, height, revealage, _SAMPLED_TARGET, COLOR)
            self.accumulation_set = self._sampling_set(self.accumulation)
            self.revealage_set = self._sampling_set(self.revealage)
        except BaseException:
            self.close()
            raise


class PeelTargets(_PassImages):
    def __init__(self, device: Device, layout: DescriptorLayout, sampler: Sampler, width: int,
                 height: int, depth_format: int, depth_aspect: int, max_layers: int, color_format: int) -> None:
        super().__init__(device, layout, sampler)
        self.accumulation_format = accumulation_formats(color_format)[0]
        _require(device, self.accumulation_format,
                 vk.VK_FORMAT_FEATURE_COLOR_ATTACHMENT_BLEND_BIT | vk.VK_FORMAT_FEATURE_SAMPLED_IMAGE_BIT,
                 'transparency = "peel"')
        _require(device, depth_format, vk.VK_FORMAT_FEATURE_SAMPLED_IMAGE_BIT
                 | vk.VK_FORMAT_FEATURE_DEPTH_STENCIL_ATTACHMENT_BIT | FORMAT_FEATURE_TRANSFER_DST,
                 'transparency = "peel" (a sampled depth image)')
        depth_usage = (vk.VK_IMAGE_USAGE_DEPTH_STENCIL_ATTACHMENT_BIT | vk.VK_IMAGE_USAGE_SAMPLED_BIT
                       | vk.VK_IMAGE_USAGE_TRANSFER_DST_BIT)
        try:
            self.layer = self._image(width, height, self.accumulation_format, _SAMPLED_TARGET, COLOR)
            self.sum = self._image(width, height, self.accumulation_format, _SAMPLED_TARGET, COLOR)
            # Sampled through a depth-only view (a view of a depth/stencil format
            # must name one aspect to be sampled).
            self.depths = tuple(self._image(width, height, depth_format, depth_usage, depth_aspect,
                                            view_aspect=vk.VK_IMAGE_ASPECT_DEPTH_BIT) for _ in range(2))
            self.layer_set = self._sampling_set(self.layer)
            self.sum_set = self._sampling_set(self.sum)
            self.depth_sets = tuple(self._sampling_set(depth) for depth in self.depths)
            self.max_layers = max_layers
            self.occlusion = vk.vkCreateQueryPool(device.handle, vk.VkQueryPoolCreateInfo(
                sType=vk.VK_STRUCTURE_TYPE_QUERY_POOL_CREATE_INFO, queryType=vk.VK_QUERY_TYPE_OCCLUSION,
                queryCount=max_layers), None)
            self._closers.append(lambda: vk.vkDestroyQueryPool(device.handle, self.occlusion, None))
            # uint32 per layer: non-zero when that layer drew a fragment.
            self.predicates = Buffer(device, 4 * max_layers, vk.VK_BUFFER_USAGE_TRANSFER_DST_BIT
                                     | vk.VK_BUFFER_USAGE_CONDITIONAL_RENDERING_BIT_EXT, host_visible=False)
            self._closers.append(self.predicates.close)
            self._results = vk.ffi.new("uint32_t[]", max_layers)
        except BaseException:
            self.close()
            raise

    def layers_drawn(self, count: int) -> int:
        """After the frame has finished: how many of its ``count`` layers drew a fragment."""
        vk.vkGetQueryPoolResults(self.device.handle, self.occlusion, 0, count, 4 * count, self._results, 4,
                                 vk.VK_QUERY_RESULT_WAIT_BIT)
        return sum(1 for i in range(count) if self._results[i])
