"""The offscreen render target: colour + depth images, readback, timestamps;
and the helpers the extra passes share (image use tracking, dynamic rendering)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import vulkan as vk

from ..errors import DeviceError
from .device import Device
from .memory import Buffer, Image

COLOR_ASPECT = vk.VK_IMAGE_ASPECT_COLOR_BIT
DEPTH_FORMATS = {
    "d16": (vk.VK_FORMAT_D16_UNORM,),
    # X8_D24 is the depth-only 24-bit format; some drivers only have the stencil variant.
    "d24": (vk.VK_FORMAT_X8_D24_UNORM_PACK32, vk.VK_FORMAT_D24_UNORM_S8_UINT),
    "d32f": (vk.VK_FORMAT_D32_SFLOAT,),
}
# With a stencil aspect, for the deferred path (vkpipe/deferred.py: the object index in the
# stencil); the same depth where the driver has it (lavapipe has no D16_UNORM_S8_UINT).
DEPTH_STENCIL_FORMATS = {
    "d16": (vk.VK_FORMAT_D16_UNORM_S8_UINT, vk.VK_FORMAT_D24_UNORM_S8_UINT, vk.VK_FORMAT_D32_SFLOAT_S8_UINT),
    "d24": (vk.VK_FORMAT_D24_UNORM_S8_UINT, vk.VK_FORMAT_D32_SFLOAT_S8_UINT),
    "d32f": (vk.VK_FORMAT_D32_SFLOAT_S8_UINT,),
}
_STENCIL_FORMATS = {vk.VK_FORMAT_D24_UNORM_S8_UINT, vk.VK_FORMAT_D32_SFLOAT_S8_UINT,
                    vk.VK_FORMAT_D16_UNORM_S8_UINT}
# The float colour targets (Renderer.render_layers): bytes per pixel; every other colour format has 4.
FLOAT_COLOR_FORMATS = {vk.VK_FORMAT_R32G32B32A32_SFLOAT: 16, vk.VK_FORMAT_R16G16B16A16_SFLOAT: 8}
_BLENDED_TARGET = vk.VK_FORMAT_FEATURE_COLOR_ATTACHMENT_BIT | vk.VK_FORMAT_FEATURE_COLOR_ATTACHMENT_BLEND_BIT


def float_color_format(device: Device) -> int:
    """The float colour target format: RGBA32F, else RGBA16F where 32 bits cannot be a blended target."""
    for candidate in FLOAT_COLOR_FORMATS:
        if device.format_features(candidate) & _BLENDED_TARGET == _BLENDED_TARGET:
            return candidate
    raise DeviceError(f"no float colour target format on {device.physical.name!r}")


def depth_format(device: Device, name: str, stencil: bool = False) -> int:
    """The Vulkan format for a depth name, checked for attachment support (``stencil``:
    one with a stencil aspect that can also be sampled)."""
    needed = vk.VK_FORMAT_FEATURE_DEPTH_STENCIL_ATTACHMENT_BIT
    if stencil:
        needed |= vk.VK_FORMAT_FEATURE_SAMPLED_IMAGE_BIT
    for candidate in (DEPTH_STENCIL_FORMATS if stencil else DEPTH_FORMATS)[name]:
        if device.format_features(candidate) & needed == needed:
            return candidate
    raise DeviceError(f"depth format {name!r} is not supported as a depth attachment "
                      f"on {device.physical.name!r}")


def _barrier(image: Image, old_layout: int, new_layout: int, src_access: int, dst_access: int):
    return vk.VkImageMemoryBarrier(
        sType=vk.VK_STRUCTURE_TYPE_IMAGE_MEMORY_BARRIER, srcAccessMask=src_access,
        dstAccessMask=dst_access, oldLayout=old_layout, newLayout=new_layout,
        srcQueueFamilyIndex=vk.VK_QUEUE_FAMILY_IGNORED, dstQueueFamilyIndex=vk.VK_QUEUE_FAMILY_IGNORED,
        image=image.handle, subresourceRange=image.subresource_range())


@dataclass(frozen=True)
class Usage:
    """One way a pass uses an image: the layout it needs, and the stage and
    access of that use (the source or destination scope of a barrier)."""
    layout: int
    stage: int
    access: int


UNUSED = Usage(vk.VK_IMAGE_LAYOUT_UNDEFINED, vk.VK_PIPELINE_STAGE_TOP_OF_PIPE_BIT, 0)
COLOR_TARGET = Usage(vk.VK_IMAGE_LAYOUT_COLOR_ATTACHMENT_OPTIMAL, vk.VK_PIPELINE_STAGE_COLOR_ATTACHMENT_OUTPUT_BIT,
                     vk.VK_ACCESS_COLOR_ATTACHMENT_READ_BIT | vk.VK_ACCESS_COLOR_ATTACHMENT_WRITE_BIT)
DEPTH_TARGET = Usage(vk.VK_IMAGE_LAYOUT_DEPTH_STENCIL_ATTACHMENT_OPTIMAL,
                     vk.VK_PIPELINE_STAGE_EARLY_FRAGMENT_TESTS_BIT | vk.VK_PIPELINE_STAGE_LATE_FRAGMENT_TESTS_BIT,
                     vk.VK_ACCESS_DEPTH_STENCIL_ATTACHMENT_READ_BIT
                     | vk.VK_ACCESS_DEPTH_STENCIL_ATTACHMENT_WRITE_BIT)
SHADER_INPUT = Usage(vk.VK_IMAGE_LAYOUT_SHADER_READ_ONLY_OPTIMAL, vk.VK_PIPELINE_STAGE_FRAGMENT_SHADER_BIT,
                     vk.VK_ACCESS_SHADER_READ_BIT)
COPY_SOURCE = Usage(vk.VK_IMAGE_LAYOUT_TRANSFER_SRC_OPTIMAL, vk.VK_PIPELINE_STAGE_TRANSFER_BIT,
                    vk.VK_ACCESS_TRANSFER_READ_BIT)
COPY_DEST = Usage(vk.VK_IMAGE_LAYOUT_TRANSFER_DST_OPTIMAL, vk.VK_PIPELINE_STAGE_TRANSFER_BIT,
                  vk.VK_ACCESS_TRANSFER_WRITE_BIT)


def use(cmd, image: Image, usage: Usage) -> None:
    """Record the barrier from the image's previous use in this command buffer
    (``image.last_use``; None means not yet used this frame: contents discarded)
    to ``usage``. A use after the same use (two passes blending into one image)
    still gets a barrier: the second pass reads what the first wrote."""
    before = image.last_use or UNUSED
    vk.vkCmdPipelineBarrier(cmd, before.stage, usage.stage, 0, 0, None, 0, None, 1,
                            [_barrier(image, before.layout, usage.layout, before.access, usage.access)])
    image.last_use = usage


def forget_uses(*images: Image) -> None:
    """Start a new frame: every image's contents are rewritten, so none is kept."""
    for image in images:
        image.last_use = None


def attachment(image: Image, clear: tuple[float, ...] | float | None = None, *, store: bool = True):
    """A dynamic-rendering attachment of ``image`` in its tracked layout: cleared
    to ``clear`` (a colour 4-tuple or a depth number), else loaded."""
    depth = bool(image.aspect & vk.VK_IMAGE_ASPECT_DEPTH_BIT)
    info = dict(sType=vk.VK_STRUCTURE_TYPE_RENDERING_ATTACHMENT_INFO, imageView=image.view,
                imageLayout=(image.last_use or UNUSED).layout,
                loadOp=vk.VK_ATTACHMENT_LOAD_OP_LOAD if clear is None else vk.VK_ATTACHMENT_LOAD_OP_CLEAR,
                storeOp=vk.VK_ATTACHMENT_STORE_OP_STORE if store else vk.VK_ATTACHMENT_STORE_OP_DONT_CARE)
    if clear is not None:
        info["clearValue"] = (vk.VkClearValue(depthStencil=vk.VkClearDepthStencilValue(depth=clear, stencil=0))
                              if depth else vk.VkClearValue(color=vk.VkClearColorValue(float32=list(clear))))
    return vk.VkRenderingAttachmentInfo(**info)


def begin_rendering(cmd, width: int, height: int, colors: list, depth=None, *, stencil: bool = False) -> None:
    """vkCmdBeginRendering over the whole image with these attachments (``stencil``: the
    depth attachment is the stencil one too), plus the full-size viewport and scissor
    every pipeline takes as dynamic state."""
    area = vk.VkRect2D(offset=vk.VkOffset2D(x=0, y=0), extent=vk.VkExtent2D(width=width, height=height))
    info = dict(sType=vk.VK_STRUCTURE_TYPE_RENDERING_INFO, renderArea=area, layerCount=1,
                colorAttachmentCount=len(colors), pColorAttachments=colors or vk.ffi.NULL)
    if depth is not None:
        info["pDepthAttachment"] = depth
        if stencil:
            info["pStencilAttachment"] = depth
    vk.vkCmdBeginRendering(cmd, vk.VkRenderingInfo(**info))
    vk.vkCmdSetViewport(cmd, 0, 1, [vk.VkViewport(x=0.0, y=0.0, width=float(width), height=float(height),
                                                  minDepth=0.0, maxDepth=1.0)])
    vk.vkCmdSetScissor(cmd, 0, 1, [area])


def rgba_to_rgb(rgba_words: np.ndarray) -> np.ndarray:
    """Pack little-endian RGBA words into RGB bytes, fast.

    numpy's strided ``rgba[..., :3]`` copy runs at ~0.5 GB/s; writing each
    32-bit word at a 3-byte stride (each write's 4th byte is overwritten by
    the next write, the last lands in one spare byte) runs ~25x faster.
    tests/test_vk.py checks it against the plain slice."""
    count = rgba_words.size
    packed = np.empty(count * 3 + 1, np.uint8)
    words = np.ndarray(shape=(count,), dtype="<u4", buffer=packed.data, offset=0, strides=(3,))
    words[...] = rgba_words.reshape(-1)
    return packed[:count * 3]


def copy_color_to_buffer(cmd, image: Image, layout: int, buffer, offset: int) -> None:
    """Record a copy of the whole colour ``image`` (in ``layout``) into ``buffer`` at byte ``offset``."""
    region = vk.VkBufferImageCopy(
        bufferOffset=offset, bufferRowLength=0, bufferImageHeight=0,
        imageSubresource=vk.VkImageSubresourceLayers(aspectMask=COLOR_ASPECT, mipLevel=0,
                                                     baseArrayLayer=0, layerCount=1),
        imageOffset=vk.VkOffset3D(x=0, y=0, z=0),
        imageExtent=vk.VkExtent3D(width=image.width, height=image.height, depth=1))
    vk.vkCmdCopyImageToBuffer(cmd, image.handle, layout, buffer.handle, 1, [region])


def make_buffer_host_readable(cmd, buffer) -> None:
    """Make the transfers recorded into ``buffer`` visible to the host's reads after the wait."""
    vk.vkCmdPipelineBarrier(
        cmd, vk.VK_PIPELINE_STAGE_TRANSFER_BIT, vk.VK_PIPELINE_STAGE_HOST_BIT, 0, 0, None, 1,
        [vk.VkBufferMemoryBarrier(
            sType=vk.VK_STRUCTURE_TYPE_BUFFER_MEMORY_BARRIER, srcAccessMask=vk.VK_ACCESS_TRANSFER_WRITE_BIT,
            dstAccessMask=vk.VK_ACCESS_HOST_READ_BIT, srcQueueFamilyIndex=vk.VK_QUEUE_FAMILY_IGNORED,
            dstQueueFamilyIndex=vk.VK_QUEUE_FAMILY_IGNORED, buffer=buffer.handle, offset=0,
            size=buffer.size)], 0, None)


class Timestamps:
    """A timestamp query pool; ``offsets_ms()`` after the submission has finished."""

    def __init__(self, device: Device, count: int) -> None:
        self.device = device
        self.count = count
        self.handle = vk.vkCreateQueryPool(device.handle, vk.VkQueryPoolCreateInfo(
            sType=vk.VK_STRUCTURE_TYPE_QUERY_POOL_CREATE_INFO, queryType=vk.VK_QUERY_TYPE_TIMESTAMP,
            queryCount=count), None)
        self._results = vk.ffi.new("uint64_t[]", count)

    def reset(self, cmd) -> None:
        vk.vkCmdResetQueryPool(cmd, self.handle, 0, self.count)

    def write(self, cmd, index: int, stage: int) -> None:
        vk.vkCmdWriteTimestamp(cmd, stage, self.handle, index)

    def offsets_ms(self) -> list[float] | None:
        """Every timestamp in ms after the first (None: the queue has no timestamps)."""
        if self.device.timestamp_valid_bits == 0:
            return None
        vk.vkGetQueryPoolResults(self.device.handle, self.handle, 0, self.count, 8 * self.count,
                                 self._results, 8,
                                 vk.VK_QUERY_RESULT_64_BIT | vk.VK_QUERY_RESULT_WAIT_BIT)
        first = int(self._results[0])
        return [(int(self._results[i]) - first) * self.device.timestamp_period_ns / 1e6 for i in range(self.count)]

    def close(self) -> None:
        if self.handle is not None:
            vk.vkDestroyQueryPool(self.device.handle, self.handle, None)
            self.handle = None


class OffscreenTarget:
    """Colour and depth images of one size, plus a host-visible readback buffer.

    With ``samples > 1`` the colour and depth images are multisampled and the
    colour is resolved (averaged) into a single-sample image at the end of
    rendering; that image is what is read back.

    Usage per frame: ``begin(cmd, ...)``, draws, ``end_rendering(cmd)``,
    ``copy_to_readback(cmd)``, submit, ``read()`` (uint8), or ``read_float()`` for a
    float target (``FLOAT_COLOR_FORMATS``: render_layers' colour, float32 whatever
    the format's own precision).
    Passes that follow the first (transparency compositing) use
    ``begin(..., keep_depth=True)``, ``end_rendering``, their own passes,
    then ``copy_to_readback``. The depth image can be a copy source (depth
    peeling copies the opaque depth into each layer's depth).

    On a CPU device (lavapipe) a single-sample colour image is rendered into
    linearly tiled, host-visible memory (where the format can be a blended
    attachment in linear tiling) and read in place: no image-to-buffer
    copy (~0.35 ms of a 1024² frame, measured). On a GPU that memory would be
    slow to render into, so there the copy stays.
    """

    def __init__(self, device: Device, width: int, height: int, color_format: int,
                 depth_format_: int, samples: int = 1, *, direct: bool | None = None) -> None:
        """``direct``: read the colour image in place (default: where that is the fast path)."""
        self.device = device
        self.width, self.height, self.samples = width, height, samples
        self.color_format, self.depth_format = color_format, depth_format_
        self.pixel_bytes = FLOAT_COLOR_FORMATS.get(color_format, 4)
        self.color = self.resolve = self.depth = self.readback = None
        self.depth_sampling_view = None    # a depth-only view of a depth/stencil image
        depth_aspect = vk.VK_IMAGE_ASPECT_DEPTH_BIT
        if depth_format_ in _STENCIL_FORMATS:
            depth_aspect |= vk.VK_IMAGE_ASPECT_STENCIL_BIT
        supported = int(device.limits.framebufferColorSampleCounts) & int(
            device.limits.framebufferDepthSampleCounts)
        if not supported & samples:
            raise DeviceError(f"{samples}x MSAA is not supported by {device.physical.name!r}")
        # In place only where a linear image can be every pass's target, blended ones included.
        possible = samples == 1 and (device.format_features(color_format, tiling_optimal=False)
                                     & _BLENDED_TARGET == _BLENDED_TARGET)
        self.direct = possible and (device.physical.device_type == "CPU" if direct is None else direct)
        try:
            attachment_usage = vk.VK_IMAGE_USAGE_COLOR_ATTACHMENT_BIT
            if self.direct:
                self.color = Image(device, width, height, color_format,
                                   attachment_usage | vk.VK_IMAGE_USAGE_TRANSFER_SRC_BIT, COLOR_ASPECT,
                                   host_mapped=True)
            elif samples > 1:
                self.color = Image(device, width, height, color_format,
                                   attachment_usage | vk.VK_IMAGE_USAGE_TRANSIENT_ATTACHMENT_BIT,
                                   COLOR_ASPECT, samples=samples)
                self.resolve = Image(device, width, height, color_format,
                                     attachment_usage | vk.VK_IMAGE_USAGE_TRANSFER_SRC_BIT, COLOR_ASPECT)
            else:
                self.color = Image(device, width, height, color_format,
                                   attachment_usage | vk.VK_IMAGE_USAGE_TRANSFER_SRC_BIT, COLOR_ASPECT)
            # A depth/stencil one is the deferred path's: its shading pass samples the depth.
            depth_usage = vk.VK_IMAGE_USAGE_DEPTH_STENCIL_ATTACHMENT_BIT | vk.VK_IMAGE_USAGE_TRANSFER_SRC_BIT
            if depth_format_ in _STENCIL_FORMATS:
                depth_usage |= vk.VK_IMAGE_USAGE_SAMPLED_BIT
            self.depth = Image(device, width, height, depth_format_, depth_usage, depth_aspect, samples=samples)
            if depth_usage & vk.VK_IMAGE_USAGE_SAMPLED_BIT:
                # The depth alone, for sampling (a view of a depth/stencil image samples one aspect).
                self.depth_sampling_view = vk.vkCreateImageView(device.handle, vk.VkImageViewCreateInfo(
                    sType=vk.VK_STRUCTURE_TYPE_IMAGE_VIEW_CREATE_INFO, image=self.depth.handle,
                    viewType=vk.VK_IMAGE_VIEW_TYPE_2D, format=depth_format_,
                    subresourceRange=self.depth.subresource_range(vk.VK_IMAGE_ASPECT_DEPTH_BIT)), None)
            if not self.direct:
                self.readback = Buffer(device, width * height * self.pixel_bytes,
                                       vk.VK_BUFFER_USAGE_TRANSFER_DST_BIT, host_visible=True, host_cached=True)
        except BaseException:
            self.close()
            raise

    @property
    def output(self) -> Image:
        """The single-sample image that holds the finished frame."""
        return self.resolve if self.resolve is not None else self.color

    def begin(self, cmd, clear_color: tuple[float, float, float, float] | None, clear_depth: float | None, *,
              keep_depth: bool = False) -> None:
        """Clear and start rendering into colour and depth; ``keep_depth`` stores
        the depth for later passes (else it is discarded when rendering ends).
        ``clear_color`` None loads both instead, as the passes before left them (their
        uses tracked: the deferred path's shading pass and visibility pass)."""
        load = clear_color is None
        if load:
            use(cmd, self.color, COLOR_TARGET)
            use(cmd, self.depth, DEPTH_TARGET)
            if self.resolve is not None:
                use(cmd, self.resolve, COLOR_TARGET)
        barriers = [] if load else [
            _barrier(self.color, vk.VK_IMAGE_LAYOUT_UNDEFINED, vk.VK_IMAGE_LAYOUT_COLOR_ATTACHMENT_OPTIMAL,
                     0, vk.VK_ACCESS_COLOR_ATTACHMENT_WRITE_BIT),
            _barrier(self.depth, vk.VK_IMAGE_LAYOUT_UNDEFINED,
                     vk.VK_IMAGE_LAYOUT_DEPTH_STENCIL_ATTACHMENT_OPTIMAL, 0,
                     vk.VK_ACCESS_DEPTH_STENCIL_ATTACHMENT_WRITE_BIT
                     | vk.VK_ACCESS_DEPTH_STENCIL_ATTACHMENT_READ_BIT)]
        if self.resolve is not None and not load:
            barriers.append(_barrier(self.resolve, vk.VK_IMAGE_LAYOUT_UNDEFINED,
                                     vk.VK_IMAGE_LAYOUT_COLOR_ATTACHMENT_OPTIMAL, 0,
                                     vk.VK_ACCESS_COLOR_ATTACHMENT_WRITE_BIT))
        if barriers:
            vk.vkCmdPipelineBarrier(
                cmd, vk.VK_PIPELINE_STAGE_TOP_OF_PIPE_BIT,
                vk.VK_PIPELINE_STAGE_COLOR_ATTACHMENT_OUTPUT_BIT | vk.VK_PIPELINE_STAGE_EARLY_FRAGMENT_TESTS_BIT
                | vk.VK_PIPELINE_STAGE_LATE_FRAGMENT_TESTS_BIT,
                0, 0, None, 0, None, len(barriers), barriers)
        resolve = {}
        if self.resolve is not None:
            resolve = dict(resolveMode=vk.VK_RESOLVE_MODE_AVERAGE_BIT, resolveImageView=self.resolve.view,
                           resolveImageLayout=vk.VK_IMAGE_LAYOUT_COLOR_ATTACHMENT_OPTIMAL)
        color_attachment = vk.VkRenderingAttachmentInfo(
            sType=vk.VK_STRUCTURE_TYPE_RENDERING_ATTACHMENT_INFO, imageView=self.color.view,
            imageLayout=vk.VK_IMAGE_LAYOUT_COLOR_ATTACHMENT_OPTIMAL,
            loadOp=vk.VK_ATTACHMENT_LOAD_OP_LOAD if load else vk.VK_ATTACHMENT_LOAD_OP_CLEAR,
            # The multisampled image is only needed until it is resolved.
            storeOp=vk.VK_ATTACHMENT_STORE_OP_DONT_CARE if self.resolve is not None
            else vk.VK_ATTACHMENT_STORE_OP_STORE,
            clearValue=vk.VkClearValue(color=vk.VkClearColorValue(float32=list(clear_color or (0.0,) * 4))),
            **resolve)
        depth_attachment = vk.VkRenderingAttachmentInfo(
            sType=vk.VK_STRUCTURE_TYPE_RENDERING_ATTACHMENT_INFO, imageView=self.depth.view,
            imageLayout=vk.VK_IMAGE_LAYOUT_DEPTH_STENCIL_ATTACHMENT_OPTIMAL,
            loadOp=vk.VK_ATTACHMENT_LOAD_OP_LOAD if load else vk.VK_ATTACHMENT_LOAD_OP_CLEAR,
            storeOp=vk.VK_ATTACHMENT_STORE_OP_STORE if keep_depth else vk.VK_ATTACHMENT_STORE_OP_DONT_CARE,
            clearValue=vk.VkClearValue(depthStencil=vk.VkClearDepthStencilValue(depth=clear_depth or 0.0,
                                                                                stencil=0)))
        area = vk.VkRect2D(offset=vk.VkOffset2D(x=0, y=0),
                           extent=vk.VkExtent2D(width=self.width, height=self.height))
        vk.vkCmdBeginRendering(cmd, vk.VkRenderingInfo(
            sType=vk.VK_STRUCTURE_TYPE_RENDERING_INFO, renderArea=area, layerCount=1,
            colorAttachmentCount=1, pColorAttachments=[color_attachment],
            pDepthAttachment=depth_attachment))
        vk.vkCmdSetViewport(cmd, 0, 1, [vk.VkViewport(x=0.0, y=0.0, width=float(self.width),
                                                      height=float(self.height), minDepth=0.0,
                                                      maxDepth=1.0)])
        vk.vkCmdSetScissor(cmd, 0, 1, [area])
        self.color.last_use, self.depth.last_use = COLOR_TARGET, DEPTH_TARGET
        if self.resolve is not None:
            self.resolve.last_use = COLOR_TARGET

    def end_rendering(self, cmd) -> None:
        vk.vkCmdEndRendering(cmd)

    def copy_to_readback(self, cmd) -> None:
        """Copy the finished frame (left as a colour attachment) into the readback
        buffer — or, rendered into host memory, make it readable there."""
        if self.direct:
            vk.vkCmdPipelineBarrier(
                cmd, vk.VK_PIPELINE_STAGE_COLOR_ATTACHMENT_OUTPUT_BIT, vk.VK_PIPELINE_STAGE_HOST_BIT,
                0, 0, None, 0, None, 1,
                # Host access to an image is defined in the GENERAL layout.
                [_barrier(self.color, vk.VK_IMAGE_LAYOUT_COLOR_ATTACHMENT_OPTIMAL, vk.VK_IMAGE_LAYOUT_GENERAL,
                          vk.VK_ACCESS_COLOR_ATTACHMENT_WRITE_BIT, vk.VK_ACCESS_HOST_READ_BIT)])
            return
        vk.vkCmdPipelineBarrier(
            cmd, vk.VK_PIPELINE_STAGE_COLOR_ATTACHMENT_OUTPUT_BIT, vk.VK_PIPELINE_STAGE_TRANSFER_BIT,
            0, 0, None, 0, None, 1,
            [_barrier(self.output, vk.VK_IMAGE_LAYOUT_COLOR_ATTACHMENT_OPTIMAL,
                      vk.VK_IMAGE_LAYOUT_TRANSFER_SRC_OPTIMAL, vk.VK_ACCESS_COLOR_ATTACHMENT_WRITE_BIT,
                      vk.VK_ACCESS_TRANSFER_READ_BIT)])
        copy_color_to_buffer(cmd, self.output, vk.VK_IMAGE_LAYOUT_TRANSFER_SRC_OPTIMAL, self.readback, 0)
        make_buffer_host_readable(cmd, self.readback)

    def read(self, channels: int = 4) -> np.ndarray:
        """The colour image as a new (height, width, channels) uint8 array, row 0 at the top."""
        if self.pixel_bytes != 4:
            raise ValueError("a float colour target is read with read_float()")
        count = self.width * self.height
        if self.direct:
            if self.color.row_pitch == 4 * self.width:
                words = self.color.pixels("<u4").reshape(-1)
            else:
                words = np.ascontiguousarray(self.color.pixels("<u4")).reshape(-1)
        else:
            words = self.readback.array("<u4", count)
        if channels == 4:
            return words.view(np.uint8).reshape(self.height, self.width, 4).copy()
        return rgba_to_rgb(words).reshape(self.height, self.width, 3)

    def read_float(self, channels: int = 4) -> np.ndarray:
        """A float colour target as a new (height, width, channels) float32 array, row 0 at the top."""
        scalar = {16: "<f4", 8: "<f2"}[self.pixel_bytes]
        if self.direct:
            pixels = self.color.pixels(scalar, 4)
        else:
            pixels = self.readback.array(scalar, self.width * self.height * 4)
        return pixels.reshape(self.height, self.width, 4)[..., :channels].astype(np.float32)

    def close(self) -> None:
        if self.depth_sampling_view is not None:
            vk.vkDestroyImageView(self.device.handle, self.depth_sampling_view, None)
            self.depth_sampling_view = None
        for part in (self.readback, self.depth, self.resolve, self.color):
            if part is not None:
                part.close()
        self.readback = self.depth = self.resolve = self.color = None

    def __enter__(self) -> "OffscreenTarget":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
