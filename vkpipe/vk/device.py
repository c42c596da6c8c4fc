"""Logical device, one graphics queue, a command pool and memory-type choice."""
from __future__ import annotations

import contextlib
import ctypes
import os
import sys
from typing import Iterator

import vulkan as vk

from ..errors import DeviceError
from .instance import Instance, PhysicalDeviceInfo

FENCE_TIMEOUT_NS = 60 * 1_000_000_000
# glibc returns freed memory at the top of the heap to the kernel once more
# than 128 KiB are free there. llvmpipe frees its binning memory after every
# frame and allocates it again for the next, so each frame page-faults
# megabytes back in (kernel time in clear_page: docs/performance.md).
# Keeping up to this much free memory in the heap removes that.
CPU_DRIVER_TRIM_THRESHOLD = 256 << 20
# Setting the trim threshold turns off glibc's sliding mmap threshold, so
# frame-sized arrays (a 1024² RGB image is 3 MiB) would each be a fresh mmap,
# page-faulted in and unmapped every frame (a slower readback): set it too,
# to glibc's maximum.
CPU_DRIVER_MMAP_THRESHOLD = 32 << 20
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3


def keep_freed_memory_for_cpu_driver() -> bool:
    """mallopt(M_TRIM_THRESHOLD, M_MMAP_THRESHOLD) for software Vulkan (process-wide; glibc only).

    Not called by Device: it changes the whole process's malloc, so the owner
    that renders frame after frame on a CPU device opts in (the Renderer, before
    it creates its Device); docs/performance.md has the measurements.
    ``VKPIPE_MALLOC_TRIM=0`` leaves malloc alone. Returns whether it was set."""
    if os.environ.get("VKPIPE_MALLOC_TRIM", "1") == "0" or not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL("libc.so.6")
        return bool(libc.mallopt(_M_TRIM_THRESHOLD, CPU_DRIVER_TRIM_THRESHOLD)
                    and libc.mallopt(_M_MMAP_THRESHOLD, CPU_DRIVER_MMAP_THRESHOLD))
    except (OSError, AttributeError):   # not glibc
        return False


def release_freed_memory() -> None:
    """malloc_trim(0): hand free heap pages back to the kernel (glibc only).

    The trim threshold above keeps freed memory in the process on purpose, so
    after a large mesh or image is released (hundreds of MiB, much of it in
    allocations under the mmap threshold) nothing would return it. Called only
    after releasing large buffers and on close, never per frame."""
    if not sys.platform.startswith("linux"):
        return
    try:
        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):   # not glibc
        pass



def format_name(vk_format: int) -> str:
    """A VkFormat's name for messages ("VK_FORMAT_R32G32B32A32_SFLOAT"), not its number."""
    names = [name for name, value in vars(vk).items()
             if name.startswith("VK_FORMAT_") and not name.startswith("VK_FORMAT_FEATURE_")
             and isinstance(value, int) and value == vk_format
             and not name.endswith(("_RANGE", "_RANGE_SIZE", "_MAX_ENUM"))]
    # The core name before a vendor's alias of it (..._KHR, ..._EXT).
    names.sort(key=lambda name: (name.endswith(("_KHR", "_EXT", "_IMG", "_NV", "_AMD", "_ARM", "_QCOM")),
                                 len(name)))
    return names[0] if names else f"format {vk_format}"


class Device:
    """A VkDevice with one graphics queue.

    ``submit_and_wait`` is the only way work reaches the queue: vkpipe renders
    offscreen and reads every frame back, so a single fence suffices.

    ``lost`` is None while the device can be trusted, else one line saying why
    not: a submission or fence wait that failed (or was interrupted) leaves
    the queue, the fence and every resource the commands wrote in an unknown
    state, so nothing may be submitted again.
    """

    def __init__(self, instance: Instance, physical: PhysicalDeviceInfo) -> None:
        self.instance = instance
        self.physical = physical
        self.handle = None
        self.command_pool = None
        self._fence = None
        self.lost: str | None = None
        handle = physical.handle
        self.properties = vk.vkGetPhysicalDeviceProperties(handle)
        self.limits = self.properties.limits
        self.memory_properties = vk.vkGetPhysicalDeviceMemoryProperties(handle)
        families = vk.vkGetPhysicalDeviceQueueFamilyProperties(handle)
        graphics = [i for i, f in enumerate(families) if f.queueFlags & vk.VK_QUEUE_GRAPHICS_BIT]
        if not graphics:
            raise DeviceError(f"Vulkan device {physical.name!r} has no graphics queue")
        self.queue_family = graphics[0]
        self.timestamp_valid_bits = families[self.queue_family].timestampValidBits
        self.timestamp_period_ns = float(self.limits.timestampPeriod)
        major, minor = (int(x) for x in physical.api_version.split(".")[:2])
        if (major, minor) < (1, 3):
            raise DeviceError(f"Vulkan device {physical.name!r} supports Vulkan "
                              f"{physical.api_version}; vkpipe needs 1.3 (dynamic rendering)")

        extensions = {e.extensionName for e in vk.vkEnumerateDeviceExtensionProperties(handle, None)}
        # Depth peeling skips the layers after the first empty one with conditional
        # rendering on an occlusion count, where the device has it (lavapipe does).
        enabled_extensions = []
        conditional = None
        if vk.VK_EXT_CONDITIONAL_RENDERING_EXTENSION_NAME in extensions:
            enabled_extensions.append(vk.VK_EXT_CONDITIONAL_RENDERING_EXTENSION_NAME)
            conditional = vk.VkPhysicalDeviceConditionalRenderingFeaturesEXT(
                sType=vk.VK_STRUCTURE_TYPE_PHYSICAL_DEVICE_CONDITIONAL_RENDERING_FEATURES_EXT,
                conditionalRendering=vk.VK_TRUE)
        features13 = vk.VkPhysicalDeviceVulkan13Features(
            sType=vk.VK_STRUCTURE_TYPE_PHYSICAL_DEVICE_VULKAN_1_3_FEATURES, dynamicRendering=vk.VK_TRUE,
            # Required of every Vulkan 1.3 device; glslang's vulkan1.3 compute shaders use LocalSizeId.
            maintenance4=vk.VK_TRUE, pNext=conditional)
        # Cluster culling (vkpipe/clusters.py) draws the kept runs of a mesh with one
        # vkCmdDrawIndexedIndirectCount: it needs drawIndirectCount and multiDrawIndirect.
        supported12 = vk.VkPhysicalDeviceVulkan12Features(sType=vk.VK_STRUCTURE_TYPE_PHYSICAL_DEVICE_VULKAN_1_2_FEATURES)
        vk.vkGetPhysicalDeviceFeatures2(handle, vk.VkPhysicalDeviceFeatures2(
            sType=vk.VK_STRUCTURE_TYPE_PHYSICAL_DEVICE_FEATURES_2, pNext=supported12))
        core_features = vk.vkGetPhysicalDeviceFeatures(handle)
        self.indirect_count = bool(supported12.drawIndirectCount and core_features.multiDrawIndirect)
        features12 = vk.VkPhysicalDeviceVulkan12Features(
            sType=vk.VK_STRUCTURE_TYPE_PHYSICAL_DEVICE_VULKAN_1_2_FEATURES, pNext=features13,
            hostQueryReset=vk.VK_TRUE, drawIndirectCount=vk.VK_TRUE if self.indirect_count else vk.VK_FALSE)
        queue_info = vk.VkDeviceQueueCreateInfo(
            sType=vk.VK_STRUCTURE_TYPE_DEVICE_QUEUE_CREATE_INFO, queueFamilyIndex=self.queue_family,
            queueCount=1, pQueuePriorities=[1.0])
        # Weighted blended OIT blends its two targets differently (sum and product).
        self.independent_blend = bool(core_features.independentBlend)
        create_info = vk.VkDeviceCreateInfo(
            sType=vk.VK_STRUCTURE_TYPE_DEVICE_CREATE_INFO, pNext=features12,
            queueCreateInfoCount=1, pQueueCreateInfos=[queue_info],
            enabledExtensionCount=len(enabled_extensions), ppEnabledExtensionNames=enabled_extensions or None,
            pEnabledFeatures=vk.VkPhysicalDeviceFeatures(
                independentBlend=vk.VK_TRUE if self.independent_blend else vk.VK_FALSE,
                multiDrawIndirect=vk.VK_TRUE if self.indirect_count else vk.VK_FALSE))
        try:
            self.handle = vk.vkCreateDevice(handle, create_info, None)
        except vk.VkError as error:
            raise DeviceError(f"cannot create a Vulkan device on {physical.name!r}: "
                              f"{type(error).__name__}") from None
        self.queue = vk.vkGetDeviceQueue(self.handle, self.queue_family, 0)
        # (begin, end) of VK_EXT_conditional_rendering, or None without it.
        self.conditional_rendering = None
        if enabled_extensions:
            self.conditional_rendering = (
                vk.vkGetDeviceProcAddr(self.handle, "vkCmdBeginConditionalRenderingEXT"),
                vk.vkGetDeviceProcAddr(self.handle, "vkCmdEndConditionalRenderingEXT"))
        self.command_pool = vk.vkCreateCommandPool(self.handle, vk.VkCommandPoolCreateInfo(
            sType=vk.VK_STRUCTURE_TYPE_COMMAND_POOL_CREATE_INFO,
            flags=vk.VK_COMMAND_POOL_CREATE_RESET_COMMAND_BUFFER_BIT,
            queueFamilyIndex=self.queue_family), None)
        self._fence = vk.vkCreateFence(self.handle, vk.VkFenceCreateInfo(
            sType=vk.VK_STRUCTURE_TYPE_FENCE_CREATE_INFO), None)

    # -- memory ---------------------------------------------------------------
    def memory_type(self, type_bits: int, required: int, preferred: int = 0) -> int:
        """Index of a memory type allowed by ``type_bits`` with ``required`` flags;
        among those, the first that also has ``preferred`` flags."""
        candidates = []
        for index in range(self.memory_properties.memoryTypeCount):
            flags = self.memory_properties.memoryTypes[index].propertyFlags
            if type_bits & (1 << index) and (flags & required) == required:
                candidates.append((index, flags))
        if not candidates:
            raise DeviceError(f"no Vulkan memory type with flags {required:#x} "
                              f"on {self.physical.name!r}")
        for index, flags in candidates:
            if (flags & preferred) == preferred:
                return index
        return candidates[0][0]

    def format_features(self, vk_format: int, tiling_optimal: bool = True) -> int:
        props = vk.vkGetPhysicalDeviceFormatProperties(self.physical.handle, vk_format)
        return props.optimalTilingFeatures if tiling_optimal else props.linearTilingFeatures

    # -- commands -------------------------------------------------------------
    def allocate_command_buffer(self):
        return vk.vkAllocateCommandBuffers(self.handle, vk.VkCommandBufferAllocateInfo(
            sType=vk.VK_STRUCTURE_TYPE_COMMAND_BUFFER_ALLOCATE_INFO, commandPool=self.command_pool,
            level=vk.VK_COMMAND_BUFFER_LEVEL_PRIMARY, commandBufferCount=1))[0]

    def free_command_buffer(self, command_buffer) -> None:
        vk.vkFreeCommandBuffers(self.handle, self.command_pool, 1, [command_buffer])

    def submit_and_wait(self, command_buffer) -> None:
        """Submit and wait for the fence; any failure marks the device ``lost``."""
        if self.lost is not None:
            raise DeviceError(self.lost)
        submit = vk.VkSubmitInfo(sType=vk.VK_STRUCTURE_TYPE_SUBMIT_INFO,
                                 commandBufferCount=1, pCommandBuffers=[command_buffer])
        try:
            vk.vkQueueSubmit(self.queue, 1, [submit], self._fence)
            vk.vkWaitForFences(self.handle, 1, [self._fence], vk.VK_TRUE, FENCE_TIMEOUT_NS)
        except BaseException as error:
            # The fence may still be pending: resetting it, or submitting again, is not allowed.
            self.lost = (f"the Vulkan device is unusable after a failed submission "
                         f"({type(error).__name__}); create a new Renderer")
            if isinstance(error, (vk.VkError, vk.VkException)):
                raise DeviceError(f"Vulkan queue submission failed: {type(error).__name__}") from None
            raise
        vk.vkResetFences(self.handle, 1, [self._fence])

    @contextlib.contextmanager
    def one_time_commands(self) -> Iterator[object]:
        """Record commands into a temporary command buffer, submit and wait on exit."""
        command_buffer = self.allocate_command_buffer()
        try:
            vk.vkBeginCommandBuffer(command_buffer, vk.VkCommandBufferBeginInfo(
                sType=vk.VK_STRUCTURE_TYPE_COMMAND_BUFFER_BEGIN_INFO,
                flags=vk.VK_COMMAND_BUFFER_USAGE_ONE_TIME_SUBMIT_BIT))
            yield command_buffer
            vk.vkEndCommandBuffer(command_buffer)
            self.submit_and_wait(command_buffer)
        finally:
            self.settle()
            self.free_command_buffer(command_buffer)

    def settle(self) -> None:
        """Once ``lost``: wait until nothing runs any more (a timed-out frame may still
        be executing), so what it uses can be destroyed. A no-op otherwise."""
        if self.lost is not None and self.handle is not None:
            with contextlib.suppress(vk.VkError):
                vk.vkDeviceWaitIdle(self.handle)

    def wait_idle(self) -> None:
        """vkDeviceWaitIdle; a failure marks the device ``lost`` (and raises)."""
        if self.handle is None:
            return
        try:
            vk.vkDeviceWaitIdle(self.handle)
        except BaseException as error:
            self.lost = self.lost or (f"the Vulkan device is unusable ({type(error).__name__} while "
                                      f"waiting for it); create a new Renderer")
            raise

    def close(self) -> None:
        if self.handle is None:
            return
        with contextlib.suppress(vk.VkError):     # a lost device is destroyed all the same
            vk.vkDeviceWaitIdle(self.handle)
        vk.vkDestroyFence(self.handle, self._fence, None)
        vk.vkDestroyCommandPool(self.handle, self.command_pool, None)
        vk.vkDestroyDevice(self.handle, None)
        self.handle = None

    def __enter__(self) -> "Device":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
