"""The renderer's shader modules and graphics pipelines, made on first use and kept.

Also where the pipeline cache persists between processes and which SPIR-V
files the renderer may load (the built ones, and the generated shaders that
vkpipe/runtime_shaders.py compiled).
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Callable

import vulkan as vk

from . import runtime_shaders
from .shaders import AOV_FRAGMENT, spirv_names, user_cache_dir
from .vk import Device
from .vk.pipeline import DescriptorLayout, GraphicsPipeline, PipelineState, ShaderModule

AOV_PROGRAM = ("textured/surface.vert", AOV_FRAGMENT)
"""The AOV pass's program (vkpipe/aov_pass.py): the vertex stage's textured variant, for its uv."""
GBUFFER_PROGRAM = ("textured/surface.vert", "")
"""The deferred path's visibility pass's program (vkpipe/deferred.py): the same vertex stage and
no fragment stage (depth and stencil only)."""


def shader_names() -> frozenset[str]:
    """Every SPIR-V file the renderer may load: the shading models' programs, the
    composite passes', the AOV pass's and the surfaces' compute kernels (read when a
    module is first loaded: a model or shape registered later counts)."""
    return spirv_names()     # the build list of `make spirv`: what is built is what may be loaded


def pipeline_cache_path(device: Device) -> Path | None:
    """Where this device's pipeline cache persists between processes, or None
    when disabled (``VKPIPE_PIPELINE_CACHE=0``). Keyed by device, driver
    version and vkpipe version, so an upgrade never reads a stale cache."""
    if os.environ.get("VKPIPE_PIPELINE_CACHE", "1") == "0":
        return None
    from . import __version__

    props = device.properties
    uuid = bytes(vk.ffi.buffer(props.pipelineCacheUUID, 16)).hex()
    name = (f"pipelines-{props.vendorID:04x}-{props.deviceID:04x}-{props.driverVersion:x}-{uuid}"
            f"-vkpipe{__version__}.bin")
    return user_cache_dir() / name


def spirv_dir() -> Path:
    """The folder the shaders are read from (vkpipe.shaders: $VKPIPE_SPIRV_DIR, the
    package data, or a checkout's spirv/); a Path for any package on disk."""
    from .shaders import spirv_dir as locate

    return locate()  # type: ignore[return-value]


def save_pipeline_cache(path: Path, data: bytes) -> None:
    """Write a pipeline cache's bytes to ``path`` through imageio.write_atomically
    (the one atomic-write path; vk/ imports nothing above it, so PipelineCache is
    given this as its ``save_file``), making its folder first. Raises OSError or
    SceneError, which PipelineCache turns into a warning."""
    from .imageio import write_atomically

    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomically(path, lambda handle: handle.write(data))



class Pipelines:
    """Shader modules (made when a pipeline first needs them: a cold start uses
    two of the fifteen) and one pipeline per distinct PipelineState.
    ``read_spirv(name)`` gives a shader's bytes; close() destroys the pipelines,
    then the modules."""

    def __init__(self, device: Device, layout: DescriptorLayout, cache_handle,
                 read_spirv: Callable[[str], bytes]) -> None:
        self.device = device
        self.layout = layout
        self.cache_handle = cache_handle
        self.read_spirv = read_spirv
        self.shaders: dict[str, ShaderModule] = {}
        self.pipelines: dict[PipelineState, GraphicsPipeline] = {}

    def shader(self, name: str) -> ShaderModule:
        """The module of a built SPIR-V file (``shader_names``) or of a shader compiled at
        run time (vkpipe/runtime_shaders.py's names)."""
        module = self.shaders.get(name)
        if module is None:
            if runtime_shaders.is_generated(name):
                code = runtime_shaders.generated_spirv(name)
                if code is None:
                    raise ValueError(f"no compiled shader {name!r}")
            elif name not in shader_names():
                raise ValueError(f"unknown shader {name!r}")
            else:
                code = self.read_spirv(name)
            module = self.shaders[name] = ShaderModule(self.device, code)
        return module

    def pipeline(self, state: PipelineState) -> GraphicsPipeline:
        pipeline = self.pipelines.get(state)
        if pipeline is None:
            # No fragment stage (fragment_shader ""): the vertex module stands in, unused.
            pipeline = GraphicsPipeline(self.device, state, self.layout, self.shader(state.vertex_shader),
                                        self.shader(state.fragment_shader or state.vertex_shader), self.cache_handle)
            self.pipelines[state] = pipeline
        return pipeline

    def close_pipelines(self) -> None:
        for pipeline in self.pipelines.values():
            pipeline.close()
        self.pipelines.clear()

    def close_shaders(self) -> None:
        for module in reversed(list(self.shaders.values())):
            module.close()
        self.shaders.clear()
