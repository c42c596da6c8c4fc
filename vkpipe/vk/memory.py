"""Buffers and images with their device memory."""
from __future__ import annotations

import numpy as np
import vulkan as vk

from ..errors import DeviceError
from .device import Device

HOST_VISIBLE = vk.VK_MEMORY_PROPERTY_HOST_VISIBLE_BIT | vk.VK_MEMORY_PROPERTY_HOST_COHERENT_BIT
DEVICE_LOCAL = vk.VK_MEMORY_PROPERTY_DEVICE_LOCAL_BIT


def _allocate(device: Device, requirements, required: int, preferred: int):
    type_index = device.memory_type(requirements.memoryTypeBits, required, preferred)
    try:
        return vk.vkAllocateMemory(device.handle, vk.VkMemoryAllocateInfo(
            sType=vk.VK_STRUCTURE_TYPE_MEMORY_ALLOCATE_INFO, allocationSize=requirements.size,
            memoryTypeIndex=type_index), None), type_index
    except vk.VkError as error:
        raise DeviceError(f"cannot allocate {requirements.size} bytes of Vulkan memory: "
                          f"{type(error).__name__}") from None


class Buffer:
    """A VkBuffer and its memory.

    ``host_visible=True`` buffers are persistently mapped: ``array(dtype)``
    is a numpy view of the mapping, so writes go straight to the buffer.
    """

    def __init__(self, device: Device, size: int, usage: int, *, host_visible: bool = True,
                 host_cached: bool = False) -> None:
        self.device = device
        self.size = max(int(size), 4)
        self.memory = None
        self.mapped = None
        self.handle = vk.vkCreateBuffer(device.handle, vk.VkBufferCreateInfo(
            sType=vk.VK_STRUCTURE_TYPE_BUFFER_CREATE_INFO, size=self.size, usage=usage,
            sharingMode=vk.VK_SHARING_MODE_EXCLUSIVE), None)
        try:
            requirements = vk.vkGetBufferMemoryRequirements(device.handle, self.handle)
            if host_visible:
                preferred = HOST_VISIBLE | (vk.VK_MEMORY_PROPERTY_HOST_CACHED_BIT if host_cached else 0)
                self.memory, type_index = _allocate(device, requirements, HOST_VISIBLE, preferred)
            else:
                self.memory, type_index = _allocate(device, requirements, 0, DEVICE_LOCAL)
            self.memory_flags = device.memory_properties.memoryTypes[type_index].propertyFlags
            vk.vkBindBufferMemory(device.handle, self.handle, self.memory, 0)
            if host_visible:
                self.mapped = vk.vkMapMemory(device.handle, self.memory, 0, self.size, 0)
        except BaseException:
            self.close()     # a failed allocation leaks no buffer
            raise

    def array(self, dtype=np.uint8, count: int | None = None, offset: int = 0) -> np.ndarray:
        if self.mapped is None:
            raise RuntimeError("buffer is not host visible")
        return np.frombuffer(self.mapped, dtype=dtype, count=-1 if count is None else count,
                             offset=offset)

    def write(self, data: np.ndarray, offset: int = 0) -> None:
        raw = np.ascontiguousarray(data).view(np.uint8).reshape(-1)
        self.array(np.uint8, raw.size, offset)[:] = raw

    def close(self) -> None:
        if self.handle is None:
            return
        self.device.settle()     # after a failed submission, commands may still read it
        if self.mapped is not None:
            vk.vkUnmapMemory(self.device.handle, self.memory)
            self.mapped = None
        vk.vkDestroyBuffer(self.device.handle, self.handle, None)
        if self.memory is not None:
            vk.vkFreeMemory(self.device.handle, self.memory, None)
            self.memory = None
        self.handle = None

    def __enter__(self) -> "Buffer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def buffer_with_data(device: Device, data: np.ndarray, usage: int, *,
                     staging: bool | None = None) -> Buffer:
    """A buffer holding ``data``.

    Where the device has memory that is both device-local and host-visible
    (every CPU driver, lavapipe included) the data is written in place; else
    (or with ``staging=True``) it goes through a staging buffer and a copy.
    """
    raw = np.ascontiguousarray(data).view(np.uint8).reshape(-1)
    if staging is None:
        staging = not _has_host_visible_device_local(device)
    if not staging:
        buffer = Buffer(device, raw.size, usage, host_visible=True)
    else:
        buffer = Buffer(device, raw.size, usage | vk.VK_BUFFER_USAGE_TRANSFER_DST_BIT, host_visible=False)
    try:
        if not staging:
            buffer.write(raw)
            return buffer
        with Buffer(device, raw.size, vk.VK_BUFFER_USAGE_TRANSFER_SRC_BIT) as stage:
            stage.write(raw)
            with device.one_time_commands() as cmd:
                vk.vkCmdCopyBuffer(cmd, stage.handle, buffer.handle, 1,
                                   [vk.VkBufferCopy(srcOffset=0, dstOffset=0, size=raw.size)])
        return buffer
    except BaseException:
        buffer.close()
        raise


def _has_host_visible_device_local(device: Device) -> bool:
    wanted = HOST_VISIBLE | DEVICE_LOCAL
    props = device.memory_properties
    return any((props.memoryTypes[i].propertyFlags & wanted) == wanted
               for i in range(props.memoryTypeCount))


class Image:
    """A 2D VkImage, its memory and one image view (over all mip levels).

    ``view_aspect`` narrows the view (a depth-only view of a depth/stencil
    image, for sampling) while barriers still cover ``aspect``. ``last_use``
    is where ``vk.target.use`` records how the commands recorded so far left
    the image (its layout, stage and access), so the next barrier knows its source.
    ``host_mapped`` makes a linearly tiled image in host-visible (preferably
    cached) memory, persistently mapped: ``pixels()`` reads it in place.
    """

    def __init__(self, device: Device, width: int, height: int, vk_format: int, usage: int,
                 aspect: int, *, samples: int = vk.VK_SAMPLE_COUNT_1_BIT, mip_levels: int = 1,
                 view_aspect: int | None = None, host_mapped: bool = False) -> None:
        self.device = device
        self.width, self.height, self.format, self.aspect = width, height, vk_format, aspect
        self.mip_levels = mip_levels
        self.view = None
        self.last_use = None
        self.mapped = None
        self.memory = None
        self.handle = vk.vkCreateImage(device.handle, vk.VkImageCreateInfo(
            sType=vk.VK_STRUCTURE_TYPE_IMAGE_CREATE_INFO, imageType=vk.VK_IMAGE_TYPE_2D,
            format=vk_format, extent=vk.VkExtent3D(width=width, height=height, depth=1),
            mipLevels=mip_levels, arrayLayers=1, samples=samples,
            tiling=vk.VK_IMAGE_TILING_LINEAR if host_mapped else vk.VK_IMAGE_TILING_OPTIMAL,
            usage=usage, sharingMode=vk.VK_SHARING_MODE_EXCLUSIVE,
            initialLayout=vk.VK_IMAGE_LAYOUT_UNDEFINED), None)
        try:
            requirements = vk.vkGetImageMemoryRequirements(device.handle, self.handle)
            if host_mapped:
                self.memory, _ = _allocate(device, requirements, HOST_VISIBLE,
                                           HOST_VISIBLE | vk.VK_MEMORY_PROPERTY_HOST_CACHED_BIT)
            else:
                self.memory, _ = _allocate(device, requirements, 0, DEVICE_LOCAL)
            vk.vkBindImageMemory(device.handle, self.handle, self.memory, 0)
            if host_mapped:
                self.mapped = vk.vkMapMemory(device.handle, self.memory, 0, requirements.size, 0)
                layout = vk.vkGetImageSubresourceLayout(device.handle, self.handle, vk.VkImageSubresource(
                    aspectMask=aspect, mipLevel=0, arrayLayer=0))
                self.offset, self.row_pitch = int(layout.offset), int(layout.rowPitch)
            self.view = vk.vkCreateImageView(device.handle, vk.VkImageViewCreateInfo(
                sType=vk.VK_STRUCTURE_TYPE_IMAGE_VIEW_CREATE_INFO, image=self.handle,
                viewType=vk.VK_IMAGE_VIEW_TYPE_2D, format=vk_format,
                subresourceRange=self.subresource_range(view_aspect)), None)
        except BaseException:
            self.close()     # a failed allocation leaks no image
            raise

    def pixels(self, dtype: str | type | np.dtype, per_pixel: int = 1) -> np.ndarray:
        """A (height, width * per_pixel) view of a ``host_mapped`` image's rows, in place."""
        item = np.dtype(dtype).itemsize
        rows = np.frombuffer(self.mapped, dtype=np.uint8, count=self.row_pitch * self.height, offset=self.offset)
        return rows.reshape(self.height, self.row_pitch)[:, :self.width * per_pixel * item].view(dtype)

    def subresource_range(self, aspect: int | None = None):
        return vk.VkImageSubresourceRange(aspectMask=self.aspect if aspect is None else aspect, baseMipLevel=0,
                                          levelCount=self.mip_levels, baseArrayLayer=0, layerCount=1)

    def close(self) -> None:
        if self.handle is None:
            return
        self.device.settle()     # after a failed submission, commands may still use it
        if self.view is not None:
            vk.vkDestroyImageView(self.device.handle, self.view, None)
            self.view = None
        vk.vkDestroyImage(self.device.handle, self.handle, None)
        if self.mapped is not None:
            vk.vkUnmapMemory(self.device.handle, self.memory)
            self.mapped = None
        if self.memory is not None:
            vk.vkFreeMemory(self.device.handle, self.memory, None)
            self.memory = None
        self.handle = None

    def __enter__(self) -> "Image":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
