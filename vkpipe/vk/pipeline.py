"""Shader modules, the descriptor layout, and graphics pipelines keyed by state."""
from __future__ import annotations

import os
import struct
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import vulkan as vk

from ..errors import DeviceError, VkpipeError
from .device import Device

# The vertex buffer layout: position, normal, texture coordinate (32 bytes).
VERTEX_STRIDE = 32
VERTEX_ATTRIBUTES = ((0, vk.VK_FORMAT_R32G32B32_SFLOAT, 0),
                     (1, vk.VK_FORMAT_R32G32B32_SFLOAT, 12),
                     (2, vk.VK_FORMAT_R32G32_SFLOAT, 24))

CULL_MODES = {"none": vk.VK_CULL_MODE_NONE, "back": vk.VK_CULL_MODE_BACK_BIT,
              "front": vk.VK_CULL_MODE_FRONT_BIT}
_SRC_ALPHA, _ONE_MINUS_SRC_ALPHA = vk.VK_BLEND_FACTOR_SRC_ALPHA, vk.VK_BLEND_FACTOR_ONE_MINUS_SRC_ALPHA
_ONE, _ZERO = vk.VK_BLEND_FACTOR_ONE, vk.VK_BLEND_FACTOR_ZERO
# name -> (src colour, dst colour, src alpha, dst alpha) factors, all with BLEND_OP_ADD.
BLEND_MODES = {
    "none": None,
    # Straight alpha "over": src·α + dst·(1 − α); alpha α + dst_α·(1 − α) (sorted transparency).
    "alpha": (_SRC_ALPHA, _ONE_MINUS_SRC_ALPHA, _ONE, _ONE_MINUS_SRC_ALPHA),
    # Premultiplied "over": src + dst·(1 − src_α) (a peeled sum over the opaque image).
    "premultiplied": (_ONE, _ONE_MINUS_SRC_ALPHA, _ONE, _ONE_MINUS_SRC_ALPHA),
    # Premultiplied "under": dst + src·(1 − dst_α) (front-to-back peeled layers).
    "under": (vk.VK_BLEND_FACTOR_ONE_MINUS_DST_ALPHA, _ONE, vk.VK_BLEND_FACTOR_ONE_MINUS_DST_ALPHA, _ONE),
    # Sum (the OIT accumulation).
    "add": (_ONE, _ONE, _ONE, _ONE),
    # dst·(1 − src): the OIT revealage, a product of (1 − α) over fragments.
    "revealage": (_ZERO, vk.VK_BLEND_FACTOR_ONE_MINUS_SRC_COLOR, _ZERO, _ONE_MINUS_SRC_ALPHA),
}
COMPARE_OPS = {"less": vk.VK_COMPARE_OP_LESS, "greater": vk.VK_COMPARE_OP_GREATER,
               "less_or_equal": vk.VK_COMPARE_OP_LESS_OR_EQUAL,
               "greater_or_equal": vk.VK_COMPARE_OP_GREATER_OR_EQUAL,
               "always": vk.VK_COMPARE_OP_ALWAYS}


class ShaderModule:
    def __init__(self, device: Device, spirv: bytes) -> None:
        self.device = device
        if len(spirv) % 4 or spirv[:4] != b"\x03\x02\x23\x07":
            raise DeviceError("not a SPIR-V module (bad magic or size)")
        self.handle = vk.vkCreateShaderModule(device.handle, vk.VkShaderModuleCreateInfo(
            sType=vk.VK_STRUCTURE_TYPE_SHADER_MODULE_CREATE_INFO, codeSize=len(spirv),
            pCode=spirv), None)

    def close(self) -> None:
        if self.handle is not None:
            vk.vkDestroyShaderModule(self.device.handle, self.handle, None)
            self.handle = None

    def __enter__(self) -> "ShaderModule":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class DescriptorLayout:
    """Set 0: binding 0 a uniform buffer (per frame), binding 1 a dynamic uniform
    buffer (per object, selected by a dynamic offset per draw). Set 1: one
    combined image sampler (the object's texture), one set per texture.
    Set 2: one combined image sampler with the same layout as set 1, the
    input of a transparency pass (the previous peeled layer's depth; the
    composite passes read their inputs from sets 1 and 2); a dummy texture
    where a pass has none. Every pipeline shares this one layout."""

    STAGES = vk.VK_SHADER_STAGE_VERTEX_BIT | vk.VK_SHADER_STAGE_FRAGMENT_BIT
    MAX_TEXTURE_SETS = 256

    def __init__(self, device: Device) -> None:
        self.device = device
        bindings = [
            vk.VkDescriptorSetLayoutBinding(binding=0, descriptorType=vk.VK_DESCRIPTOR_TYPE_UNIFORM_BUFFER,
                                            descriptorCount=1, stageFlags=self.STAGES),
            vk.VkDescriptorSetLayoutBinding(binding=1,
                                            descriptorType=vk.VK_DESCRIPTOR_TYPE_UNIFORM_BUFFER_DYNAMIC,
                                            descriptorCount=1, stageFlags=self.STAGES),
        ]
        self.set_layout = vk.vkCreateDescriptorSetLayout(device.handle, vk.VkDescriptorSetLayoutCreateInfo(
            sType=vk.VK_STRUCTURE_TYPE_DESCRIPTOR_SET_LAYOUT_CREATE_INFO, bindingCount=2,
            pBindings=bindings), None)
        self.texture_layout = vk.vkCreateDescriptorSetLayout(device.handle, vk.VkDescriptorSetLayoutCreateInfo(
            sType=vk.VK_STRUCTURE_TYPE_DESCRIPTOR_SET_LAYOUT_CREATE_INFO, bindingCount=1,
            pBindings=[vk.VkDescriptorSetLayoutBinding(
                binding=0, descriptorType=vk.VK_DESCRIPTOR_TYPE_COMBINED_IMAGE_SAMPLER, descriptorCount=1,
                stageFlags=vk.VK_SHADER_STAGE_FRAGMENT_BIT)]), None)
        self.pipeline_layout = vk.vkCreatePipelineLayout(device.handle, vk.VkPipelineLayoutCreateInfo(
            sType=vk.VK_STRUCTURE_TYPE_PIPELINE_LAYOUT_CREATE_INFO, setLayoutCount=3,
            pSetLayouts=[self.set_layout, self.texture_layout, self.texture_layout]), None)
        sizes = [vk.VkDescriptorPoolSize(type=vk.VK_DESCRIPTOR_TYPE_UNIFORM_BUFFER, descriptorCount=1),
                 vk.VkDescriptorPoolSize(type=vk.VK_DESCRIPTOR_TYPE_UNIFORM_BUFFER_DYNAMIC,
                                         descriptorCount=1),
                 vk.VkDescriptorPoolSize(type=vk.VK_DESCRIPTOR_TYPE_COMBINED_IMAGE_SAMPLER,
                                         descriptorCount=self.MAX_TEXTURE_SETS)]
        self.pool = vk.vkCreateDescriptorPool(device.handle, vk.VkDescriptorPoolCreateInfo(
            sType=vk.VK_STRUCTURE_TYPE_DESCRIPTOR_POOL_CREATE_INFO,
            flags=vk.VK_DESCRIPTOR_POOL_CREATE_FREE_DESCRIPTOR_SET_BIT, maxSets=1 + self.MAX_TEXTURE_SETS,
            poolSizeCount=len(sizes), pPoolSizes=sizes), None)
        self.set = vk.vkAllocateDescriptorSets(device.handle, vk.VkDescriptorSetAllocateInfo(
            sType=vk.VK_STRUCTURE_TYPE_DESCRIPTOR_SET_ALLOCATE_INFO, descriptorPool=self.pool,
            descriptorSetCount=1, pSetLayouts=[self.set_layout]))[0]

    def bind_buffers(self, frame_buffer, frame_size: int, object_buffer, object_size: int) -> None:
        """Point binding 0 at ``frame_buffer`` and binding 1 at one object-sized
        window of ``object_buffer`` (moved per draw by the dynamic offset)."""
        writes = [
            vk.VkWriteDescriptorSet(sType=vk.VK_STRUCTURE_TYPE_WRITE_DESCRIPTOR_SET, dstSet=self.set,
                                    dstBinding=0, descriptorCount=1,
                                    descriptorType=vk.VK_DESCRIPTOR_TYPE_UNIFORM_BUFFER,
                                    pBufferInfo=[vk.VkDescriptorBufferInfo(buffer=frame_buffer, offset=0,
                                                                           range=frame_size)]),
            vk.VkWriteDescriptorSet(sType=vk.VK_STRUCTURE_TYPE_WRITE_DESCRIPTOR_SET, dstSet=self.set,
                                    dstBinding=1, descriptorCount=1,
                                    descriptorType=vk.VK_DESCRIPTOR_TYPE_UNIFORM_BUFFER_DYNAMIC,
                                    pBufferInfo=[vk.VkDescriptorBufferInfo(buffer=object_buffer, offset=0,
                                                                           range=object_size)]),
        ]
        vk.vkUpdateDescriptorSets(self.device.handle, 2, writes, 0, None)

    def texture_set(self, view, sampler, image_layout: int = vk.VK_IMAGE_LAYOUT_SHADER_READ_ONLY_OPTIMAL):
        """A new set 1 that samples ``view`` (in ``image_layout``) with ``sampler``; free it
        with ``free_texture_set``."""
        descriptor_set = vk.vkAllocateDescriptorSets(self.device.handle, vk.VkDescriptorSetAllocateInfo(
            sType=vk.VK_STRUCTURE_TYPE_DESCRIPTOR_SET_ALLOCATE_INFO, descriptorPool=self.pool,
            descriptorSetCount=1, pSetLayouts=[self.texture_layout]))[0]
        vk.vkUpdateDescriptorSets(self.device.handle, 1, [vk.VkWriteDescriptorSet(
            sType=vk.VK_STRUCTURE_TYPE_WRITE_DESCRIPTOR_SET, dstSet=descriptor_set, dstBinding=0,
            descriptorCount=1, descriptorType=vk.VK_DESCRIPTOR_TYPE_COMBINED_IMAGE_SAMPLER,
            pImageInfo=[vk.VkDescriptorImageInfo(sampler=sampler, imageView=view, imageLayout=image_layout)])],
            0, None)
        return descriptor_set

    def free_texture_set(self, descriptor_set) -> None:
        vk.vkFreeDescriptorSets(self.device.handle, self.pool, 1, [descriptor_set])

    def close(self) -> None:
        if self.pool is None:
            return
        vk.vkDestroyDescriptorPool(self.device.handle, self.pool, None)
        vk.vkDestroyPipelineLayout(self.device.handle, self.pipeline_layout, None)
        vk.vkDestroyDescriptorSetLayout(self.device.handle, self.texture_layout, None)
        vk.vkDestroyDescriptorSetLayout(self.device.handle, self.set_layout, None)
        self.pool = None

    def __enter__(self) -> "DescriptorLayout":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


@dataclass(frozen=True)
class PipelineState:
    """Everything that selects a distinct VkPipeline; hashable, used as a cache key."""

    vertex_shader: str
    fragment_shader: str
    color_format: int
    depth_format: int
    cull: str = "back"                 # "none" | "back" | "front"
    front_face_ccw: bool = True
    depth_test: bool = True
    depth_write: bool = True
    depth_compare: str = "less"
    blend: str = "none"                # a BLEND_MODES name, for colour attachment 0
    samples: int = 1
    specialization: tuple[int, ...] = ()   # int32 values of constant_id 0, 1, … (both stages)
    # Further colour attachments as (format, blend): the OIT revealage target.
    extra_attachments: tuple[tuple[int, str], ...] = ()
    # False for full-screen passes: no vertex buffer, the triangle comes from gl_VertexIndex.
    vertex_input: bool = True
    # The stencil test (the format's stencil aspect): "" off, "write" (always passes, writes the
    # dynamic reference), "equal" (passes where the stencil holds the dynamic reference).
    # color_format VK_FORMAT_UNDEFINED: no colour attachment; fragment_shader "": no fragment stage.
    stencil: str = ""


class GraphicsPipeline:
    def __init__(self, device: Device, state: PipelineState, layout: DescriptorLayout,
                 vertex: ShaderModule, fragment: ShaderModule, cache=None) -> None:
        self.device = device
        self.state = state
        specialization = None
        if state.specialization:
            self._constants = np.asarray(state.specialization, dtype=np.int32)
            specialization = vk.VkSpecializationInfo(
                mapEntryCount=len(self._constants),
                pMapEntries=[vk.VkSpecializationMapEntry(constantID=i, offset=4 * i, size=4)
                             for i in range(len(self._constants))],
                dataSize=self._constants.nbytes, pData=vk.ffi.from_buffer(self._constants))
        stages = [
            vk.VkPipelineShaderStageCreateInfo(sType=vk.VK_STRUCTURE_TYPE_PIPELINE_SHADER_STAGE_CREATE_INFO,
                                               stage=vk.VK_SHADER_STAGE_VERTEX_BIT, module=vertex.handle,
                                               pName="main", pSpecializationInfo=specialization),
            vk.VkPipelineShaderStageCreateInfo(sType=vk.VK_STRUCTURE_TYPE_PIPELINE_SHADER_STAGE_CREATE_INFO,
                                               stage=vk.VK_SHADER_STAGE_FRAGMENT_BIT, module=fragment.handle,
                                               pName="main", pSpecializationInfo=specialization),
        ]
        if not state.fragment_shader:
            stages = stages[:1]
        vertex_input = _vertex_input(state.vertex_input)
        input_assembly = vk.VkPipelineInputAssemblyStateCreateInfo(
            sType=vk.VK_STRUCTURE_TYPE_PIPELINE_INPUT_ASSEMBLY_STATE_CREATE_INFO,
            topology=vk.VK_PRIMITIVE_TOPOLOGY_TRIANGLE_LIST)
        viewport = vk.VkPipelineViewportStateCreateInfo(
            sType=vk.VK_STRUCTURE_TYPE_PIPELINE_VIEWPORT_STATE_CREATE_INFO, viewportCount=1, scissorCount=1)
        raster = vk.VkPipelineRasterizationStateCreateInfo(
            sType=vk.VK_STRUCTURE_TYPE_PIPELINE_RASTERIZATION_STATE_CREATE_INFO,
            polygonMode=vk.VK_POLYGON_MODE_FILL, cullMode=CULL_MODES[state.cull],
            frontFace=(vk.VK_FRONT_FACE_COUNTER_CLOCKWISE if state.front_face_ccw
                       else vk.VK_FRONT_FACE_CLOCKWISE), lineWidth=1.0)
        multisample = vk.VkPipelineMultisampleStateCreateInfo(
            sType=vk.VK_STRUCTURE_TYPE_PIPELINE_MULTISAMPLE_STATE_CREATE_INFO,
            rasterizationSamples=state.samples)
        depth = vk.VkPipelineDepthStencilStateCreateInfo(
            sType=vk.VK_STRUCTURE_TYPE_PIPELINE_DEPTH_STENCIL_STATE_CREATE_INFO,
            depthTestEnable=vk.VK_TRUE if state.depth_test else vk.VK_FALSE,
            depthWriteEnable=vk.VK_TRUE if state.depth_write else vk.VK_FALSE,
            depthCompareOp=COMPARE_OPS[state.depth_compare], minDepthBounds=0.0, maxDepthBounds=1.0,
            **_stencil(state.stencil))
        formats = [state.color_format] + [fmt for fmt, _ in state.extra_attachments]
        attachments = [_blend_attachment(mode)
                       for mode in [state.blend] + [mode for _, mode in state.extra_attachments]]
        if state.color_format == vk.VK_FORMAT_UNDEFINED:
            formats, attachments = [], []
        blend = vk.VkPipelineColorBlendStateCreateInfo(
            sType=vk.VK_STRUCTURE_TYPE_PIPELINE_COLOR_BLEND_STATE_CREATE_INFO,
            attachmentCount=len(attachments), pAttachments=attachments)
        dynamic = vk.VkPipelineDynamicStateCreateInfo(
            sType=vk.VK_STRUCTURE_TYPE_PIPELINE_DYNAMIC_STATE_CREATE_INFO, dynamicStateCount=3 if state.stencil else 2,
            pDynamicStates=[vk.VK_DYNAMIC_STATE_VIEWPORT, vk.VK_DYNAMIC_STATE_SCISSOR]
            + ([vk.VK_DYNAMIC_STATE_STENCIL_REFERENCE] if state.stencil else []))
        rendering = vk.VkPipelineRenderingCreateInfo(
            sType=vk.VK_STRUCTURE_TYPE_PIPELINE_RENDERING_CREATE_INFO, colorAttachmentCount=len(formats),
            pColorAttachmentFormats=formats or vk.ffi.NULL, depthAttachmentFormat=state.depth_format,
            stencilAttachmentFormat=state.depth_format if state.stencil else vk.VK_FORMAT_UNDEFINED)
        create_info = vk.VkGraphicsPipelineCreateInfo(
            sType=vk.VK_STRUCTURE_TYPE_GRAPHICS_PIPELINE_CREATE_INFO, pNext=rendering, stageCount=len(stages),
            pStages=stages, pVertexInputState=vertex_input, pInputAssemblyState=input_assembly,
            pViewportState=viewport, pRasterizationState=raster, pMultisampleState=multisample,
            pDepthStencilState=depth, pColorBlendState=blend, pDynamicState=dynamic,
            layout=layout.pipeline_layout)
        try:
            self.handle = vk.vkCreateGraphicsPipelines(device.handle, cache or vk.VK_NULL_HANDLE, 1,
                                                       [create_info], None)[0]
        except vk.VkError as error:
            raise DeviceError(f"cannot create a graphics pipeline: {type(error).__name__}") from None

    def close(self) -> None:
        if self.handle is not None:
            vk.vkDestroyPipeline(self.device.handle, self.handle, None)
            self.handle = None

    def __enter__(self) -> "GraphicsPipeline":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _stencil(mode: str) -> dict:
    if not mode:
        return {}
    write = mode == "write"
    face = vk.VkStencilOpState(
        failOp=vk.VK_STENCIL_OP_KEEP, passOp=vk.VK_STENCIL_OP_REPLACE if write else vk.VK_STENCIL_OP_KEEP,
        depthFailOp=vk.VK_STENCIL_OP_KEEP,
        compareOp=vk.VK_COMPARE_OP_ALWAYS if write else vk.VK_COMPARE_OP_EQUAL,
        compareMask=0xFF, writeMask=0xFF if write else 0, reference=0)
    return dict(stencilTestEnable=vk.VK_TRUE, front=face, back=face)


def _vertex_input(with_vertices: bool):
    if not with_vertices:
        return vk.VkPipelineVertexInputStateCreateInfo(
            sType=vk.VK_STRUCTURE_TYPE_PIPELINE_VERTEX_INPUT_STATE_CREATE_INFO)
    return vk.VkPipelineVertexInputStateCreateInfo(
        sType=vk.VK_STRUCTURE_TYPE_PIPELINE_VERTEX_INPUT_STATE_CREATE_INFO,
        vertexBindingDescriptionCount=1,
        pVertexBindingDescriptions=[vk.VkVertexInputBindingDescription(
            binding=0, stride=VERTEX_STRIDE, inputRate=vk.VK_VERTEX_INPUT_RATE_VERTEX)],
        vertexAttributeDescriptionCount=len(VERTEX_ATTRIBUTES),
        pVertexAttributeDescriptions=[vk.VkVertexInputAttributeDescription(
            location=loc, binding=0, format=fmt, offset=off) for loc, fmt, off in VERTEX_ATTRIBUTES])


def _blend_attachment(mode: str):
    rgba = (vk.VK_COLOR_COMPONENT_R_BIT | vk.VK_COLOR_COMPONENT_G_BIT
            | vk.VK_COLOR_COMPONENT_B_BIT | vk.VK_COLOR_COMPONENT_A_BIT)
    factors = BLEND_MODES[mode]
    if factors is None:
        return vk.VkPipelineColorBlendAttachmentState(blendEnable=vk.VK_FALSE, colorWriteMask=rgba)
    src, dst, src_alpha, dst_alpha = factors
    return vk.VkPipelineColorBlendAttachmentState(
        blendEnable=vk.VK_TRUE, srcColorBlendFactor=src, dstColorBlendFactor=dst,
        colorBlendOp=vk.VK_BLEND_OP_ADD, srcAlphaBlendFactor=src_alpha, dstAlphaBlendFactor=dst_alpha,
        alphaBlendOp=vk.VK_BLEND_OP_ADD, colorWriteMask=rgba)


class PipelineCache:
    """A VkPipelineCache shared by every pipeline of a renderer, optionally
    loaded from and saved to ``path``.

    A file that is not a cache of this exact device and driver (header length,
    version, vendor, device, pipelineCacheUUID) or that the driver refuses is
    ignored with a warning, never trusted: some drivers crash on foreign data.

    ``save_file(path, data)`` writes the cache's bytes to ``path`` (the
    caller's atomic-write helper: this layer imports nothing above it); an
    OSError or VkpipeError from it is a warning, not a failure. Without it the
    cache is loaded from ``path`` but never saved.
    """

    HEADER = struct.Struct("<IIII16s")   # length, version, vendorID, deviceID, UUID

    def __init__(self, device: Device, path: str | os.PathLike | None = None, *,
                 save_file: Callable[[Path, bytes], None] | None = None) -> None:
        self.device = device
        self.path = Path(path) if path is not None else None
        self._save_file = save_file
        self.loaded_bytes = 0
        initial = self._read_initial_data()
        self._initial_data = bytes(initial)
        info = dict(sType=vk.VK_STRUCTURE_TYPE_PIPELINE_CACHE_CREATE_INFO)
        if initial:
            self._initial = vk.ffi.from_buffer(initial)
            info.update(initialDataSize=len(initial), pInitialData=self._initial)
        try:
            self.handle = vk.vkCreatePipelineCache(device.handle, vk.VkPipelineCacheCreateInfo(**info), None)
            self.loaded_bytes = len(initial)
        except vk.VkError:
            _warn(f"ignoring pipeline cache {self.path}: the driver refused it")
            self.handle = vk.vkCreatePipelineCache(device.handle, vk.VkPipelineCacheCreateInfo(
                sType=vk.VK_STRUCTURE_TYPE_PIPELINE_CACHE_CREATE_INFO), None)

    def _expected_header(self) -> tuple[int, int, bytes]:
        props = self.device.properties
        return int(props.vendorID), int(props.deviceID), bytes(vk.ffi.buffer(props.pipelineCacheUUID, 16))

    def _read_initial_data(self) -> bytes:
        if self.path is None or not self.path.exists():
            return b""
        try:
            data = self.path.read_bytes()
        except OSError as error:
            _warn(f"ignoring pipeline cache {self.path}: {error.strerror}")
            return b""
        if len(data) < self.HEADER.size:
            _warn(f"ignoring pipeline cache {self.path}: too short ({len(data)} bytes)")
            return b""
        length, version, vendor, device, uuid = self.HEADER.unpack_from(data)
        if (length < self.HEADER.size or version != vk.VK_PIPELINE_CACHE_HEADER_VERSION_ONE
                or (vendor, device, uuid) != self._expected_header()):
            _warn(f"ignoring pipeline cache {self.path}: written by another device or driver, or corrupt")
            return b""
        return data

    def data(self) -> bytes:
        size = vk.ffi.new("size_t*")
        if vk.lib.vkGetPipelineCacheData(self.device.handle, self.handle, size, vk.ffi.NULL) != vk.VK_SUCCESS:
            return b""
        buffer = vk.ffi.new("char[]", size[0])
        if vk.lib.vkGetPipelineCacheData(self.device.handle, self.handle, size, buffer) != vk.VK_SUCCESS:
            return b""
        return bytes(vk.ffi.buffer(buffer, size[0]))

    def save(self) -> None:
        """Write the cache to ``path`` through ``save_file``, unless it holds exactly
        what was loaded (lavapipe 22.3's is a bare header every time: nothing to
        write on every run). A failure to write is a warning: the cache is an
        optimisation, and the next run builds its pipelines again."""
        if self.path is None or self._save_file is None:
            return
        data = self.data()
        if data == self._initial_data:
            return
        try:
            self._save_file(self.path, data)
        except OSError as error:
            _warn(f"cannot save pipeline cache {self.path}: {error.strerror or error}")
        except VkpipeError as error:
            _warn(f"cannot save pipeline cache {self.path}: {error}")

    def close(self) -> None:
        if self.handle is not None:
            self.save()
            vk.vkDestroyPipelineCache(self.device.handle, self.handle, None)
            self.handle = None

    def __enter__(self) -> "PipelineCache":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class VkpipeWarning(UserWarning):
    """Something vkpipe worked around (a bad cache file, ...): worth a line, not a failure."""


def _warn(message: str) -> None:
    warnings.warn(message, VkpipeWarning, stacklevel=3)
