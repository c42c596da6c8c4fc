"""A compute kernel that writes one storage buffer from one uniform block.

Set 0 of every kernel: binding 0 the storage buffer it writes, binding 1 its
parameters (a uniform buffer). One descriptor set per (output, parameters)
pair, allocated from the kernel's own pool, so the kernel knows nothing of
scenes or meshes.
"""
from __future__ import annotations

import vulkan as vk

from ..errors import DeviceError
from .device import Device
from .pipeline import ShaderModule


class ComputeKernel:
    SETS_PER_POOL = 64          # one set per mesh it writes; another pool when they run out

    def __init__(self, device: Device, shader: ShaderModule, local_size: int, cache: object | None = None) -> None:
        self.device = device
        self.local_size = local_size
        self.set_layout = self.pipeline_layout = self.handle = None
        self.pools: list = []
        self._pool_of: dict = {}         # descriptor set -> the pool it came from
        stage = vk.VK_SHADER_STAGE_COMPUTE_BIT
        bindings = [vk.VkDescriptorSetLayoutBinding(binding=0, descriptorCount=1, stageFlags=stage,
                                                    descriptorType=vk.VK_DESCRIPTOR_TYPE_STORAGE_BUFFER),
                    vk.VkDescriptorSetLayoutBinding(binding=1, descriptorCount=1, stageFlags=stage,
                                                    descriptorType=vk.VK_DESCRIPTOR_TYPE_UNIFORM_BUFFER)]
        try:
            self.set_layout = vk.vkCreateDescriptorSetLayout(device.handle, vk.VkDescriptorSetLayoutCreateInfo(
                sType=vk.VK_STRUCTURE_TYPE_DESCRIPTOR_SET_LAYOUT_CREATE_INFO, bindingCount=2,
                pBindings=bindings), None)
            self.pipeline_layout = vk.vkCreatePipelineLayout(device.handle, vk.VkPipelineLayoutCreateInfo(
                sType=vk.VK_STRUCTURE_TYPE_PIPELINE_LAYOUT_CREATE_INFO, setLayoutCount=1,
                pSetLayouts=[self.set_layout]), None)
            self._add_pool()
            # Kept in a local: the bindings free a temporary's "main" string before the call.
            stage_info = vk.VkPipelineShaderStageCreateInfo(
                sType=vk.VK_STRUCTURE_TYPE_PIPELINE_SHADER_STAGE_CREATE_INFO, stage=stage,
                module=shader.handle, pName="main")
            create_info = vk.VkComputePipelineCreateInfo(
                sType=vk.VK_STRUCTURE_TYPE_COMPUTE_PIPELINE_CREATE_INFO, layout=self.pipeline_layout,
                stage=stage_info, basePipelineIndex=-1)
            self.handle = vk.vkCreateComputePipelines(device.handle, cache or vk.VK_NULL_HANDLE, 1,
                                                      [create_info], None)[0]
        except vk.VkError as error:
            self.close()
            raise DeviceError(f"cannot create a compute pipeline: {type(error).__name__}") from None
        except BaseException:
            self.close()
            raise

    def _add_pool(self) -> None:
        sizes = [vk.VkDescriptorPoolSize(type=kind, descriptorCount=self.SETS_PER_POOL)
                 for kind in (vk.VK_DESCRIPTOR_TYPE_STORAGE_BUFFER, vk.VK_DESCRIPTOR_TYPE_UNIFORM_BUFFER)]
        self.pools.append(vk.vkCreateDescriptorPool(self.device.handle, vk.VkDescriptorPoolCreateInfo(
            sType=vk.VK_STRUCTURE_TYPE_DESCRIPTOR_POOL_CREATE_INFO,
            flags=vk.VK_DESCRIPTOR_POOL_CREATE_FREE_DESCRIPTOR_SET_BIT, maxSets=self.SETS_PER_POOL,
            poolSizeCount=len(sizes), pPoolSizes=sizes), None))

    def _allocate_set(self):
        for pool in reversed(self.pools):
            try:
                descriptor_set = vk.vkAllocateDescriptorSets(self.device.handle, vk.VkDescriptorSetAllocateInfo(
                    sType=vk.VK_STRUCTURE_TYPE_DESCRIPTOR_SET_ALLOCATE_INFO, descriptorPool=pool,
                    descriptorSetCount=1, pSetLayouts=[self.set_layout]))[0]
            except (vk.VkErrorOutOfPoolMemory, vk.VkErrorFragmentedPool):
                continue
            self._pool_of[descriptor_set] = pool
            return descriptor_set
        self._add_pool()
        return self._allocate_set()

    def descriptor_set(self, output: object, output_size: int, parameters: object, parameters_size: int) -> object:
        """A set binding ``output`` (storage) and ``parameters`` (uniform); free it with ``free_set``."""
        descriptor_set = self._allocate_set()
        writes = [vk.VkWriteDescriptorSet(
            sType=vk.VK_STRUCTURE_TYPE_WRITE_DESCRIPTOR_SET, dstSet=descriptor_set, dstBinding=binding,
            descriptorCount=1, descriptorType=kind,
            pBufferInfo=[vk.VkDescriptorBufferInfo(buffer=buffer, offset=0, range=size)])
            for binding, kind, buffer, size in (
                (0, vk.VK_DESCRIPTOR_TYPE_STORAGE_BUFFER, output, output_size),
                (1, vk.VK_DESCRIPTOR_TYPE_UNIFORM_BUFFER, parameters, parameters_size))]
        vk.vkUpdateDescriptorSets(self.device.handle, 2, writes, 0, None)
        return descriptor_set

    def free_set(self, descriptor_set: object) -> None:
        vk.vkFreeDescriptorSets(self.device.handle, self._pool_of.pop(descriptor_set), 1, [descriptor_set])

    def dispatch(self, cmd: object, descriptor_set: object, invocations: int) -> None:
        vk.vkCmdBindPipeline(cmd, vk.VK_PIPELINE_BIND_POINT_COMPUTE, self.handle)
        vk.vkCmdBindDescriptorSets(cmd, vk.VK_PIPELINE_BIND_POINT_COMPUTE, self.pipeline_layout, 0, 1,
                                   [descriptor_set], 0, None)
        vk.vkCmdDispatch(cmd, -(-invocations // self.local_size), 1, 1)

    @staticmethod
    def barrier_before_vertex_input(cmd: object) -> None:
        """Make the kernels' writes visible to the vertex fetch of the draws that follow."""
        vk.vkCmdPipelineBarrier(
            cmd, vk.VK_PIPELINE_STAGE_COMPUTE_SHADER_BIT, vk.VK_PIPELINE_STAGE_VERTEX_INPUT_BIT, 0,
            1, [vk.VkMemoryBarrier(sType=vk.VK_STRUCTURE_TYPE_MEMORY_BARRIER,
                                   srcAccessMask=vk.VK_ACCESS_SHADER_WRITE_BIT,
                                   dstAccessMask=vk.VK_ACCESS_VERTEX_ATTRIBUTE_READ_BIT)],
            0, None, 0, None)

    def close(self) -> None:
        handle = self.device.handle
        if self.handle is not None:
            vk.vkDestroyPipeline(handle, self.handle, None)
        for pool in self.pools:
            vk.vkDestroyDescriptorPool(handle, pool, None)
        self.pools.clear()
        self._pool_of.clear()
        if self.pipeline_layout is not None:
            vk.vkDestroyPipelineLayout(handle, self.pipeline_layout, None)
        if self.set_layout is not None:
            vk.vkDestroyDescriptorSetLayout(handle, self.set_layout, None)
        self.handle = self.pipeline_layout = self.set_layout = None

    def __enter__(self) -> "ComputeKernel":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
