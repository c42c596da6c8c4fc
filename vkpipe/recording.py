"""What the passes record from: the frame's device draws, its buffers, and the
draw and composite commands every pass uses (``RecordContext``).

A pass (vkpipe/passes.py) is given a RecordContext and a ``Frame``, and only
orders its render passes and barriers; binding and drawing are here.
"""
from __future__ import annotations

import contextlib
from dataclasses import dataclass, field
from typing import Callable, Iterator

import numpy as np
import vulkan as vk

from . import clusters, gpu_layout, shading, shapes, transparency
from .gpu_layout import FRAME_DATA_BYTES, OBJECT_DATA_BYTES
from .meshes import DeviceEvaluation, MeshBuffers
from .plan import FramePlan
from .vk import Device
from .vk.memory import Buffer
from .vk.pipeline import DescriptorLayout, GraphicsPipeline, PipelineState
from .vk.target import OffscreenTarget

COMMAND_BYTES = 4 * clusters.DRAW_COMMAND_WORDS    # one VkDrawIndexedIndirectCommand


@dataclass(eq=False, slots=True)
class Draw:
    """One draw call: a mesh with a pipeline state and its object data."""
    mesh: MeshBuffers
    state: PipelineState
    texture_set: object
    slot: int = 0                  # index of its ObjectData in the object buffer
    # Cluster culling: the runs of kept clusters as indirect draw commands (None:
    # the whole mesh) and where they sit in the indirect buffer (set per frame).
    draw_commands: np.ndarray | None = None
    indirect_slot: int = 0
    count_slot: int = 0
    stencil: int = 0               # the stencil reference its pipeline writes or tests (0: none)


@dataclass(eq=False, slots=True)
class ShadeDraw:
    """One deferred object's shading (vkpipe/deferred.py): two triangles of its shading
    program over its screen rectangle (which its object data holds), with its texture."""
    state: PipelineState
    texture_set: object
    slot: int
    instances: int = 1             # one per sample with MSAA (deferred.glsl)
    stencil: int = 0               # its visibility draw's stencil reference: its pixels


@dataclass(eq=False)
class FrameDraws:
    """A plan's draw calls into one colour format: the forward ones (opaque, translucent)
    and the deferred path's (its visibility pass's, its shading pass's)."""
    opaque: list[Draw]
    translucent: list[Draw]
    gbuffer: list[Draw] = field(default_factory=list)
    shading: list[ShadeDraw] = field(default_factory=list)

    @property
    def count(self) -> int:
        """The draw calls of the meshes (the visibility pass's included)."""
        return len(self.opaque) + len(self.translucent) + len(self.gbuffer)


@dataclass(eq=False)
class Frame:
    """What one frame records: its plan, the target, the draws split by pass, the clears
    (None: load what the passes before drew, vkpipe/deferred.py)."""
    plan: FramePlan
    target: OffscreenTarget
    opaque: list[Draw]
    translucent: list[Draw]
    evaluations: list[DeviceEvaluation]   # kernels that write vertex buffers before the draws
    clear_color: tuple[float, float, float, float] | None
    clear_depth: float | None
    near_depth: float              # the depth of the near plane (0, or 1 reversed)
    peel_layers: int
    gbuffer: list[Draw] = field(default_factory=list)          # the deferred objects' visibility draws
    shading: list[ShadeDraw] = field(default_factory=list)     # and their shading

    @classmethod
    def of(cls, last: "LastFrame", target: OffscreenTarget, image) -> "Frame":
        """The frame of ``last``'s draws for the target's colour format (``last.draws``) into
        ``target``, cleared as ``image`` (the scene's [image]) says."""
        reversed_z = last.plan.reversed_z
        draws = last.draws[target.color_format]
        return cls(plan=last.plan, target=target, opaque=draws.opaque, translucent=draws.translucent,
                   evaluations=last.evaluations, clear_color=(*image.background, 0.0 if image.alpha else 1.0),
                   clear_depth=0.0 if reversed_z else 1.0, near_depth=1.0 if reversed_z else 0.0,
                   peel_layers=image.peel_layers, gbuffer=draws.gbuffer, shading=draws.shading)


@dataclass(eq=False)
class LastFrame:
    """What the previous render drew, kept to resubmit when the same scene comes again:
    its plan, each item's mesh and texture set (by slot), and its draw calls per colour
    format of the targets it went to (render()'s 8-bit and render_layers' float one:
    the pipeline states name the format), made from the plan once per format."""
    scene: object
    reusable: bool                 # no image texture to re-check, no cluster bounds due
    plan: FramePlan
    meshes: list[MeshBuffers]
    texture_sets: list[object]
    evaluations: list[DeviceEvaluation]
    # The registries' revisions it was planned under: a shading model or transparency
    # mode replaced since must not be drawn with the old one's programs or pass.
    definitions: tuple[int, int, int] = (0, 0, 0)
    draws: dict[int, FrameDraws] = field(default_factory=dict)


def definitions_revision() -> tuple[int, int, int]:
    """The shapes', shading models' and transparency modes' registry revisions."""
    return shapes.revision(), shading.revision(), transparency.revision()


class FrameBuffers:
    """The uniform buffers (FrameData; ObjectData, one slot per visible object,
    read at a dynamic offset) and cluster culling's indirect commands and counts.
    ``version`` changes whenever a buffer is replaced: commands recorded
    before name the old one."""

    def __init__(self, device: Device, layout: DescriptorLayout) -> None:
        self.device = device
        self.layout = layout
        self.version = 0
        self.frame = Buffer(device, FRAME_DATA_BYTES, vk.VK_BUFFER_USAGE_UNIFORM_BUFFER_BIT)
        alignment = int(device.limits.minUniformBufferOffsetAlignment)
        self.object_stride = -(-OBJECT_DATA_BYTES // alignment) * alignment
        self.objects: Buffer | None = None
        self.object_capacity = 0
        self.indirect: Buffer | None = None
        self.counts: Buffer | None = None
        try:
            self.ensure_object_capacity(16)
        except BaseException:
            self.frame.close()
            raise

    def write(self, plan: FramePlan, draws: list[Draw]) -> None:
        """The plan's FrameData and ObjectData blocks, and the draws' indirect commands."""
        self.write_draw_commands(draws)
        self.frame.write(gpu_layout.words(plan.frame_data))
        count = len(plan.items)
        self.ensure_object_capacity(count)
        if count:
            words = self.object_stride // 4
            slots = self.objects.array(np.float32, self.object_capacity * words).reshape(-1, words)
            slots[:count, :OBJECT_DATA_BYTES // 4] = gpu_layout.words(plan.object_data)

    def write_draw_commands(self, draws: list[Draw]) -> None:
        """Give each cluster-culled draw its slots and write its commands and count.

        Each draw owns ``max_runs`` command slots, so the slots (and the recorded
        commands) depend only on the frame's structure, not on what is kept."""
        culled = [d for d in draws if d.draw_commands is not None]
        if not culled:
            return
        capacity = sum(d.mesh.clusters.max_runs for d in culled)
        if (self.indirect is None or self.indirect.size < capacity * COMMAND_BYTES
                or self.counts.size < 4 * len(culled)):
            self._grow_indirect(capacity, len(culled))
        commands = self.indirect.array(np.uint32)
        counts = self.counts.array(np.uint32)
        words = clusters.DRAW_COMMAND_WORDS
        base = 0
        for index, draw in enumerate(culled):
            draw.indirect_slot, draw.count_slot = base, index
            rows = draw.draw_commands
            commands[base * words:(base + len(rows)) * words] = rows.reshape(-1)
            counts[index] = len(rows)
            base += draw.mesh.clusters.max_runs

    def _grow_indirect(self, commands: int, counts: int) -> None:
        # The new buffers first: if one cannot be made, the old ones stay in place.
        with contextlib.ExitStack() as stack:
            indirect = stack.enter_context(
                Buffer(self.device, 2 * commands * COMMAND_BYTES, vk.VK_BUFFER_USAGE_INDIRECT_BUFFER_BIT))
            count = stack.enter_context(Buffer(self.device, 8 * counts, vk.VK_BUFFER_USAGE_INDIRECT_BUFFER_BIT))
            stack.pop_all()
        self.version += 1     # the recorded commands name the old buffers
        for buffer in (self.indirect, self.counts):
            if buffer is not None:
                buffer.close()
        self.indirect, self.counts = indirect, count

    def ensure_object_capacity(self, count: int) -> None:
        if count <= self.object_capacity:
            return
        capacity = max(16, 1 << (count - 1).bit_length())
        # The new buffer first: if it cannot be made, the old one stays bound and valid.
        buffer = Buffer(self.device, capacity * self.object_stride, vk.VK_BUFFER_USAGE_UNIFORM_BUFFER_BIT)
        self.version += 1    # updating a bound descriptor set invalidates recorded commands
        self.layout.bind_buffers(self.frame.handle, FRAME_DATA_BYTES, buffer.handle, OBJECT_DATA_BYTES)
        if self.objects is not None:
            self.objects.close()
        self.objects, self.object_capacity = buffer, capacity

    def close_grown(self) -> None:
        """Destroy the object and indirect buffers (the device idle); the frame buffer stays."""
        for buffer in (self.objects, self.indirect, self.counts):
            if buffer is not None:
                buffer.close()
        self.objects = self.indirect = self.counts = None

    def close(self) -> None:
        self.close_grown()
        self.frame.close()


class RecordContext:
    """What every pass records with: the device, the descriptor layout, pipelines
    by state, the frame's buffers, the white texture's set and the sampler of
    the passes' input images."""

    def __init__(self, device: Device, layout: DescriptorLayout, pipeline: Callable[[PipelineState], GraphicsPipeline],
                 buffers: FrameBuffers, default_set: object, pass_sampler: object,
                 wait_idle: Callable[[], None]) -> None:
        self.device = device
        self.layout = layout
        self.pipeline = pipeline
        self.buffers = buffers
        self.default_set = default_set       # set 2 where a pass has no input
        self.pass_sampler = pass_sampler     # reads the passes' input images
        self.wait_idle = wait_idle           # before destroying what the device may use

    def draw(self, cmd, draws: list[Draw], pass_set=None) -> None:
        """Bind and draw each mesh; ``pass_set`` is set 2, the pass's input (a dummy if none).

        The per-draw commands call the driver's entry points directly (vk.lib):
        the bindings' Python wrappers convert every argument on each call, which
        dominated recording many draws. A mesh drawn again right after itself
        is not bound again."""
        lib, ffi = vk.lib, vk.ffi
        vertex_buffer, vertex_offset = ffi.new("VkBuffer[1]"), ffi.new("VkDeviceSize[1]")
        bound_mesh = None
        for draw in self._bound(cmd, draws, pass_set or self.default_set):
            mesh = draw.mesh
            if mesh is not bound_mesh:
                vertex_buffer[0] = mesh.vertices.handle
                lib.vkCmdBindVertexBuffers(cmd, 0, 1, vertex_buffer, vertex_offset)
                lib.vkCmdBindIndexBuffer(cmd, mesh.indices.handle, 0, vk.VK_INDEX_TYPE_UINT32)
                bound_mesh = mesh
            if draw.draw_commands is None:
                lib.vkCmdDrawIndexed(cmd, mesh.index_count, 1, 0, 0, 0)
            else:
                # The count is read from the buffer: the recording stays valid as the runs change.
                vk.vkCmdDrawIndexedIndirectCount(
                    cmd, self.buffers.indirect.handle, draw.indirect_slot * COMMAND_BYTES,
                    self.buffers.counts.handle, draw.count_slot * 4, mesh.clusters.max_runs, COMMAND_BYTES)

    def shade(self, cmd, draws: list[ShadeDraw], pass_set) -> None:
        """Each deferred object's rectangle (deferred.vert: six vertices, no vertex buffer)
        where the stencil holds its reference, reading its object data, texture (set 1) and
        ``pass_set`` (set 2: the frame's depth)."""
        for draw in self._bound(cmd, draws, pass_set):
            vk.lib.vkCmdDraw(cmd, 6, draw.instances, 0, 0)

    def _bound(self, cmd, draws: list, pass_set) -> Iterator:
        """Each of ``draws`` (Draw or ShadeDraw) once its pipeline (when it changes), its sets
        (set 0 at its object slot, set 1 its texture, set 2 ``pass_set``) and its stencil
        reference (when it has one) are bound."""
        lib, ffi = vk.lib, vk.ffi
        graphics = vk.VK_PIPELINE_BIND_POINT_GRAPHICS
        layout, stride = self.layout.pipeline_layout, self.buffers.object_stride
        sets = ffi.new("VkDescriptorSet[3]", [self.layout.set, ffi.NULL, pass_set])
        offset = ffi.new("uint32_t[1]")
        bound = None
        for draw in draws:
            pipeline = self.pipeline(draw.state)
            if pipeline is not bound:
                lib.vkCmdBindPipeline(cmd, graphics, pipeline.handle)
                bound = pipeline
            sets[1] = draw.texture_set
            offset[0] = draw.slot * stride
            lib.vkCmdBindDescriptorSets(cmd, graphics, layout, 0, 3, sets, 1, offset)
            if draw.stencil:
                lib.vkCmdSetStencilReference(cmd, vk.VK_STENCIL_FACE_FRONT_AND_BACK, draw.stencil)
            yield draw

    def composite(self, cmd, program: tuple[str, str], color_format: int, blend: str, mode: int, source_set,
                  second_set=None) -> None:
        """One full-screen triangle of ``program`` reading sets 1 and 2, blended with ``blend``."""
        state = PipelineState(vertex_shader=program[0], fragment_shader=program[1],
                              color_format=color_format, depth_format=vk.VK_FORMAT_UNDEFINED, cull="none",
                              depth_test=False, depth_write=False, blend=blend,
                              specialization=gpu_layout.specialization({"COMPOSITE": mode},
                                                                       gpu_layout.COMPOSITE_CONSTANTS),
                              vertex_input=False)
        vk.vkCmdBindPipeline(cmd, vk.VK_PIPELINE_BIND_POINT_GRAPHICS, self.pipeline(state).handle)
        vk.vkCmdBindDescriptorSets(cmd, vk.VK_PIPELINE_BIND_POINT_GRAPHICS, self.layout.pipeline_layout,
                                   1, 2, [source_set, second_set or source_set], 0, None)
        vk.vkCmdDraw(cmd, 3, 1, 0, 0)


class SizedSets:
    """A pass's images kept across frames: one set per colour format, all of one size
    (a renderer alternating render() and render_layers() keeps both; a new size
    releases the old ones). ``get`` makes a missing set; ``close`` frees them all."""

    def __init__(self) -> None:
        self.size: tuple | None = None
        self.sets: dict = {}

    def get(self, size: tuple, color_format, make: Callable[[], object], wait_idle: Callable[[], None]):
        """The set for ``color_format`` at ``size``: kept, else ``make()`` (after freeing
        the sets of another size, the device idle first)."""
        if size != self.size:
            if self.sets:
                wait_idle()
            self.close()
            self.size = size
        kept = self.sets.get(color_format)
        if kept is None:
            kept = self.sets[color_format] = make()
        return kept

    def close(self) -> None:
        for kept in self.sets.values():
            kept.close()
        self.sets.clear()
        self.size = None


class Targets:
    """The offscreen targets of the last size and samples: one per colour and depth
    format (render()'s 8-bit one and render_layers' float one, the deferred path's
    depth/stencil one, so alternating them allocates nothing); a renderer that changes
    size releases the old images.
    ``current`` is the target of the last frame."""

    def __init__(self, device: Device, direct_readback: bool | None) -> None:
        self.device = device
        self.direct_readback = direct_readback
        self.kept = SizedSets()
        self.current: OffscreenTarget | None = None

    def target(self, width: int, height: int, color_format: int, depth: int, samples: int) -> OffscreenTarget:
        # Kept per colour and depth format: a deferred frame's depth has a stencil, and a
        # renderer alternating the paths (an interleaved benchmark) allocates nothing.
        self.current = self.kept.get(
            (width, height, samples), (color_format, depth),
            lambda: OffscreenTarget(self.device, width, height, color_format, depth, samples,
                                    direct=self.direct_readback),
            self.device.wait_idle)
        return self.current

    def close(self) -> None:
        self.kept.close()
        self.current = None
