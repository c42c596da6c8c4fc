"""The deferred path's "G-buffer" (vkpipe/deferred.py): nothing but the frame's own
depth/stencil image. The visibility pass writes the nearest deferred surface's depth
and, in the stencil, its object's reference (its place among the frame's deferred
objects + 1; 0 where none is); the shading pass tests the stencil for each object's
reference while it samples the same image's depth, the image then in
DEPTH_STENCIL_READ_ONLY_OPTIMAL as both attachment and sampled image.

``GBuffer`` is the sampling descriptor set (layout set 2) of the target's depth-only view
(vk/target.py), made per depth image and kept until the next one or the renderer's close.

Measured on lavapipe (2 cores; W1 1024² sphere, W3 640×480 flag, W2 1920×1080 4.2 M
triangles), against the first design's RGBA32F G-buffer of (u, v, tag, depth): the
visibility pass without colour attachment or fragment stage is lavapipe's cheapest
pass (its clear 1.3 ms at 1024² against 4.5), and the stencil test rejects the other
objects' pixels of a shading draw's rectangle before its fragment shader, which
``discard`` does not (llvmpipe runs the whole shader for a discarded pixel: W1's
shading pass over an empty G-buffer 30.9 ms with discard, 2.7 with the stencil).
"""
from __future__ import annotations

import vulkan as vk

from .pipeline import DescriptorLayout
from .texture import Sampler
from .target import Usage

# The shading pass's use of the depth/stencil image: read-only attachment (the stencil
# test) and sampled (the depth) at once.
DEPTH_READ = Usage(vk.VK_IMAGE_LAYOUT_DEPTH_STENCIL_READ_ONLY_OPTIMAL,
                   vk.VK_PIPELINE_STAGE_EARLY_FRAGMENT_TESTS_BIT | vk.VK_PIPELINE_STAGE_LATE_FRAGMENT_TESTS_BIT
                   | vk.VK_PIPELINE_STAGE_FRAGMENT_SHADER_BIT,
                   vk.VK_ACCESS_DEPTH_STENCIL_ATTACHMENT_READ_BIT | vk.VK_ACCESS_SHADER_READ_BIT)


class GBuffer:
    """The sampling set (``sampling_set``) of a target's depth (its ``depth_sampling_view``),
    for the shading pass; ``depth`` is the target's depth image it was made for."""

    def __init__(self, layout: DescriptorLayout, sampler: Sampler, target) -> None:
        self.layout = layout
        self.depth = target.depth       # held: compared by identity, never a reused handle
        self.sampling_set = layout.texture_set(target.depth_sampling_view, sampler.handle,
                                               vk.VK_IMAGE_LAYOUT_DEPTH_STENCIL_READ_ONLY_OPTIMAL)

    def close(self) -> None:
        if self.sampling_set is not None:
            self.layout.free_texture_set(self.sampling_set)
            self.sampling_set = None
