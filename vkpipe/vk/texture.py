"""Sampled 2D textures: mip chain built on the CPU, one staging upload, a sampler."""
from __future__ import annotations

import numpy as np
import vulkan as vk

from ..errors import DeviceError
from .device import Device
from .memory import Buffer, Image


def mip_chain(pixels: np.ndarray) -> list[np.ndarray]:
    """Box-filtered mip levels of uint8 (H, W, 4) pixels, down to 1×1.

    Built with numpy rather than vkCmdBlitImage so the result does not depend
    on the driver's blit filter (and needs no format-feature checks)."""
    levels = [pixels]
    current = pixels.astype(np.float32)
    while current.shape[0] > 1 or current.shape[1] > 1:
        height, width = current.shape[:2]
        # Odd sizes: repeat the last row/column so every output texel averages 2×2.
        if height > 1 and height % 2:
            current = np.concatenate([current, current[-1:]], axis=0)
        if width > 1 and width % 2:
            current = np.concatenate([current, current[:, -1:]], axis=1)
        rows = 2 if current.shape[0] > 1 else 1
        cols = 2 if current.shape[1] > 1 else 1
        h2, w2 = current.shape[0] // rows, current.shape[1] // cols
        current = current.reshape(h2, rows, w2, cols, 4).mean(axis=(1, 3))
        levels.append(np.round(current).astype(np.uint8))
    return levels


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
            raise DeviceError(f"texture of {width}x{height} exceeds the device limit {limit}")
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
                addressModeW=vk.VK_SAMPLER_ADDRESS_MODE_REPEAT, minLod=0.0, maxLod=float(len(levels)),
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
