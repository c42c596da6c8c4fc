"""A thin Vulkan layer: instance, device, memory, pipelines, offscreen target,
and the extra images of the order-independent transparency modes (transparency.py).

It knows nothing about scenes: the renderer translates a scene into the
buffers, pipelines and draw calls defined here. Every Vulkan object is owned
by a Python object with ``close()`` and context-manager support; owners are
closed in reverse order of creation (the renderer keeps them on an
``ExitStack``).
"""
from .instance import Instance, PhysicalDeviceInfo
from .device import Device
from .memory import Buffer, Image
from .pipeline import GraphicsPipeline, PipelineState, ShaderModule, DescriptorLayout
from .target import OffscreenTarget

__all__ = ["Instance", "PhysicalDeviceInfo", "Device", "Buffer", "Image", "GraphicsPipeline",
           "PipelineState", "ShaderModule", "DescriptorLayout", "OffscreenTarget"]
