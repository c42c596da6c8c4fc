"""Sampled 2D textures: mip chain built on the CPU, one staging upload, a sampler."""
from __future__ import annotations

import numpy as np
import vulkan as vk

from .device import Device
from .memory import Buffer, Image


def mip_level_count(width: int, height: int) -> int:
    """Vulkan's full mip chain length, floor(log2(max(width, height))) + 1."""
    return max(int(width), int(height), 1).bit_length()


def mip_chain(pixels: np.ndarray) -> list[np.ndarray]:
    """Box-filtered mip levels of uint8 (H, W, C) pixels, down to 1×1, in Vulkan's
    sizes: level l is max(1, size >> l) per axis.

    Each level is the area average of the level above (kept in float32, so
    rounding does not accumulate) over each new texel's footprint; built with
    numpy rather than vkCmdBlitImage so the result does not depend on the
    driver's blit filter (and needs no format-feature checks)."""
    height, width = pixels.shape[:2]
    levels = [pixels]
    current = pixels
    for level in range(1, mip_level_count(width, height)):
        current = np.ascontiguousarray(_halve(_halve(current, 0), 1))
        levels.append(np.rint(current).astype(np.uint8))
    return levels


def _halve(values: np.ndarray, axis: int) -> np.ndarray:
    """The box filter from n samples to max(1, n // 2) along ``axis``, as float32.

    An even n averages pairs. An odd n = 2m + 1 cannot: output k covers input
    [k·n/m, (k+1)·n/m], which takes part of texel 2k, all of 2k+1 and part of
    2k+2, so the weights are ((m−k)/n, m/n, (k+1)/n): the exact area
    average, summing to 1. (Padding to n + 1 by repeating the last texel
    weights that edge twice and gives (n + 1) / 2 texels, where Vulkan's
    level has n // 2.)"""
    n = values.shape[axis]
    if n == 1:
        return values.astype(np.float32, copy=False)
    along = np.moveaxis(values, axis, 0)
    m = n // 2
    if n % 2 == 0:
        out = np.add(along[0::2], along[1::2], dtype=np.float32)
        out *= np.float32(0.5)
    else:
        k = np.arange(m, dtype=np.float64)
        shape = (m,) + (1,) * (along.ndim - 1)
        out = np.multiply(along[0:2 * m:2], ((m - k) / n).astype(np.float32).reshape(shape), dtype=np.float32)
        out += np.multiply(along[1:2 * m:2], np.float32(m / n), dtype=np.float32)
        out += np.multiply(along[2:2 * m + 1:2], ((k + 1) / n).astype(np.float32).reshape(shape),
                           dtype=np.float32)
    return np.moveaxis(out, 0, axis)


class Sampler:
    """Nearest filtering, clamped, one mip level: for the transparency passes'
    inputs, which are read texel for texel (``texelFetch``); nearest also
    keeps depth formats legal, which need not support linear filtering."""

    def __init__(self, device: Device) -> None:
        self.device = device
        self.handle = vk.vkCreateSampler(device.handle, vk.VkSamplerCreateInfo(
            sType=vk.VK_STRUCTURE_TYPE_SAMPLER_CREATE_INFO, magFilter=vk.VK_FILTER_NEAREST,
            minFilter=vk.VK_FILTER_NEAREST, mipmapMode=vk.VK_SAMPLER_MIPMAP_MODE_NEAREST,
            addressModeU=vk.VK_SAMPLER_ADDRESS_MODE_CLAMP_TO_EDGE,
            addressModeV=vk.VK_SAMPLER_ADDRESS_MODE_CLAMP_TO_EDGE,
            addressModeW=vk.VK_SAMPLER_ADDRESS_MODE_CLAMP_TO_EDGE, minLod=0.0, maxLod=0.0,
            borderColor=vk.VK_BORDER_COLOR_FLOAT_OPAQUE_WHITE), None)

    def close(self) -> None:
        if self.handle is not None:
            vk.vkDestroySampler(self.device.handle, self.handle, None)
            self.handle = None

    def __enter__(self) -> "Sampler":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class Texture:
    """A sampled RGBA8 texture with mipmaps, linear filtering and repeat addressing."""

    def __init__(self, device: Device, pixels: np.ndarray, *, vk_format: int = vk.VK_FORMAT_R8G8B8A8_UNORM) -> None:
        self.device = device
        self.image = None
        self.sampler = None
        if pixels.dtype != np.uint8 or pixels.ndim != 3 or pixels.shape[2] != 4:
            raise ValueError(f"expected uint8 (H, W, 4) pixels, got {pixels.dtype} {pixels.shape}")
        height, width = pixels.shape[:2]
        limit = int(device.limits.maxImageDimension2D)
        if max(width, height) > limit:
            # Callers refuse such images as bad input (textures.TextureCache.image_texture); here it is a bug.
            raise ValueError(f"texture of {width}x{height} exceeds the device limit {limit}")
        levels = mip_chain(np.ascontiguousarray(pixels))
        self.image = Image(device, width, height, vk_format,
                           vk.VK_IMAGE_USAGE_SAMPLED_BIT | vk.VK_IMAGE_USAGE_TRANSFER_DST_BIT,
                           vk.VK_IMAGE_ASPECT_COLOR_BIT, mip_levels=len(levels))
        try:
            self._upload(levels)
            self.sampler = vk.vkCreateSampler(device.handle, vk.VkSamplerCreateInfo(
                sType=vk.VK_STRUCTURE_TYPE_SAMPLER_CREATE_INFO, magFilter=vk.VK_FILTER_LINEAR,
                minFilter=vk.VK_FILTER_LINEAR, mipmapMode=vk.VK_SAMPLER_MIPMAP_MODE_LINEAR,
                addressModeU=vk.VK_SAMPLER_ADDRESS_MODE_REPEAT, addressModeV=vk.VK_SAMPLER_ADDRESS_MODE_REPEAT,
                addressModeW=vk.VK_SAMPLER_ADDRESS_MODE_REPEAT, minLod=0.0, maxLod=float(len(levels) - 1),
                borderColor=vk.VK_BORDER_COLOR_FLOAT_OPAQUE_WHITE), None)
        except Exception:
            self.close()
            raise

    def _upload(self, levels: list[np.ndarray]) -> None:
        offsets = np.cumsum([0] + [level.nbytes for level in levels])
        with Buffer(self.device, int(offsets[-1]), vk.VK_BUFFER_USAGE_TRANSFER_SRC_BIT) as staging:
            for level, offset in zip(levels, offsets):
                staging.write(level, int(offset))
            regions = [vk.VkBufferImageCopy(
                bufferOffset=int(offset), bufferRowLength=0, bufferImageHeight=0,
                imageSubresource=vk.VkImageSubresourceLayers(aspectMask=vk.VK_IMAGE_ASPECT_COLOR_BIT,
                                                             mipLevel=index, baseArrayLayer=0, layerCount=1),
                imageOffset=vk.VkOffset3D(x=0, y=0, z=0),
                imageExtent=vk.VkExtent3D(width=level.shape[1], height=level.shape[0], depth=1))
                for index, (level, offset) in enumerate(zip(levels, offsets))]
            with self.device.one_time_commands() as cmd:
                self._transition(cmd, vk.VK_IMAGE_LAYOUT_UNDEFINED, vk.VK_IMAGE_LAYOUT_TRANSFER_DST_OPTIMAL,
                                 0, vk.VK_ACCESS_TRANSFER_WRITE_BIT, vk.VK_PIPELINE_STAGE_TOP_OF_PIPE_BIT,
                                 vk.VK_PIPELINE_STAGE_TRANSFER_BIT)
                vk.vkCmdCopyBufferToImage(cmd, staging.handle, self.image.handle,
                                          vk.VK_IMAGE_LAYOUT_TRANSFER_DST_OPTIMAL, len(regions), regions)
                self._transition(cmd, vk.VK_IMAGE_LAYOUT_TRANSFER_DST_OPTIMAL,
                                 vk.VK_IMAGE_LAYOUT_SHADER_READ_ONLY_OPTIMAL, vk.VK_ACCESS_TRANSFER_WRITE_BIT,
                                 vk.VK_ACCESS_SHADER_READ_BIT, vk.VK_PIPELINE_STAGE_TRANSFER_BIT,
                                 vk.VK_PIPELINE_STAGE_FRAGMENT_SHADER_BIT)

    def _transition(self, cmd, old: int, new: int, src_access: int, dst_access: int, src_stage: int,
                    dst_stage: int) -> None:
        barrier = vk.VkImageMemoryBarrier(
            sType=vk.VK_STRUCTURE_TYPE_IMAGE_MEMORY_BARRIER, srcAccessMask=src_access, dstAccessMask=dst_access,
            oldLayout=old, newLayout=new, srcQueueFamilyIndex=vk.VK_QUEUE_FAMILY_IGNORED,
            dstQueueFamilyIndex=vk.VK_QUEUE_FAMILY_IGNORED, image=self.image.handle,
            subresourceRange=self.image.subresource_range())
        vk.vkCmdPipelineBarrier(cmd, src_stage, dst_stage, 0, 0, None, 0, None, 1, [barrier])

    def close(self) -> None:
        if self.sampler is not None:
            vk.vkDestroySampler(self.device.handle, self.sampler, None)
            self.sampler = None
        if self.image is not None:
            self.image.close()
            self.image = None

    def __enter__(self) -> "Texture":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
