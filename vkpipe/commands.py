"""The frame's commands: the plan's items as draw calls, and the one command
buffer that records them (resubmitted as recorded when nothing changed)."""
from __future__ import annotations

import dataclasses
from typing import Sequence

import vulkan as vk

from .gpu_layout import SURFACE_CONSTANTS, TEXTURE_IMAGE
from .meshes import MeshBuffers, MeshCache
from .passes import Pass
from .pipelines import GBUFFER_PROGRAM
from .plan import DrawItem, FramePlan, cull_clusters
from .recording import (Draw, Frame, FrameBuffers, FrameDraws, LastFrame, RecordContext, ShadeDraw,
                        definitions_revision)
from .textures import TextureCache
from .vk import Device
from .vk.compute import ComputeKernel
from .vk.pipeline import PipelineState
from .vk.target import Timestamps


def frame_draws(plan: FramePlan, meshes: Sequence[MeshBuffers], texture_sets: Sequence[object],
                color_format: int, depth_format: int, translucent_pass: Pass) -> FrameDraws:
    """The plan's items as draw calls into a target of these formats, given each item's
    mesh and texture set by slot: one draw per entry of ``item.culls``, the translucent ones
    in ``translucent_pass``'s state; the deferred ones as a visibility draw and a shading one."""
    base = PipelineState(vertex_shader="", fragment_shader="", color_format=color_format, depth_format=depth_format,
                         depth_compare="greater" if plan.reversed_z else "less", samples=plan.scene.image.samples)
    # Items that share their constants share their states (the constants are
    # one tuple object per distinct value in a plan).
    states: dict = {}

    def draws(items: list[DrawItem], translucent: bool) -> list[Draw]:
        out = []
        for item in items:
            key = (id(item.specialization), item.program, item.front_face_ccw, item.obj.cull, translucent)
            pairs = states.get(key)
            if pairs is None:
                state = dataclasses.replace(base, vertex_shader=item.program[0], fragment_shader=item.program[1],
                                            front_face_ccw=item.front_face_ccw, specialization=item.specialization)
                if translucent:
                    state = translucent_pass.translucent_state(state)
                pairs = states[key] = [(cull, dataclasses.replace(state, cull=cull)) for cull in item.culls]
            mesh, texture_set, own_cull = meshes[item.slot], texture_sets[item.slot], item.obj.cull
            for cull, state in pairs:
                # The kept clusters are those facing the object's own culled side away.
                out.append(Draw(mesh, state, texture_set, item.slot, item.clusters if cull == own_cull else None))
        return out

    return FrameDraws(draws(plan.opaque, False), draws(plan.translucent, True),
                      *deferred_draws(plan, meshes, texture_sets, base, color_format))


def deferred_draws(plan: FramePlan, meshes: Sequence[MeshBuffers], texture_sets: Sequence[object],
                   base: PipelineState, color_format: int) -> tuple[list[Draw], list[ShadeDraw]]:
    """The deferred items' visibility draws (GBUFFER_PROGRAM's vertex stage only, into the
    frame's depth and stencil: the item's reference, its place + 1; their clusters kept; of
    their constants only VERTEX_SOURCE, so objects of one geometry share a pipeline) and
    shading draws (their own program and constants, testing the stencil for that reference)."""
    gbuffer, shading, states = [], [], {}
    for item in plan.deferred:
        vertex_source = item.mesh.vertex_source
        key = (vertex_source, item.front_face_ccw, item.obj.cull)
        state = states.get(key)
        if state is None:
            # Depth and stencil only: no colour attachment, no fragment stage.
            state = states[key] = dataclasses.replace(
                base, vertex_shader=GBUFFER_PROGRAM[0], fragment_shader="",
                color_format=vk.VK_FORMAT_UNDEFINED, front_face_ccw=item.front_face_ccw, cull=item.obj.cull,
                stencil="write", specialization=SURFACE_CONSTANTS.words({"VERTEX_SOURCE": vertex_source}))
        key = (id(item.specialization), item.deferred_program)
        shade = states.get(key)
        if shade is None:
            shade = states[key] = PipelineState(
                vertex_shader=item.deferred_program[0], fragment_shader=item.deferred_program[1],
                color_format=color_format, depth_format=base.depth_format, cull="none", depth_test=False,
                depth_write=False, stencil="equal", samples=base.samples, specialization=item.specialization,
                vertex_input=False)
        slot, reference = item.slot, len(gbuffer) + 1      # path_choice defers at most MAX_DEFERRED
        gbuffer.append(Draw(meshes[slot], state, texture_sets[slot], slot, item.clusters, stencil=reference))
        shading.append(ShadeDraw(shade, texture_sets[slot], slot, base.samples, stencil=reference))
    return gbuffer, shading


def device_draws(plan: FramePlan, mesh_cache: MeshCache, textures: TextureCache, timing: dict) -> LastFrame:
    """The plan's items with their meshes and textures (the draw calls come per colour
    format: ``draws_for``)."""
    scene = plan.scene
    mesh_cache.begin_frame()
    white = textures.white.descriptor_set
    meshes, texture_sets, files = [], [], {}
    for item in plan.items:
        meshes.append(mesh_cache.mesh(item.obj, item.mesh, timing))
        texture_set = white
        if item.texture_mode == TEXTURE_IMAGE:
            path = item.obj.material.texture
            texture_set = files.get(path)
            if texture_set is None:
                texture_set = files[path] = textures.image_texture(scene, item.obj).descriptor_set
        texture_sets.append(texture_set)
    mesh_cache.end_frame()
    cull_clusters(plan, [mesh.clusters for mesh in meshes])
    reusable = not plan.reads_files and not any(mesh.cluster_triangles is not None for mesh in meshes)
    return LastFrame(scene, reusable, plan, meshes, texture_sets, mesh_cache.frame_evaluations,
                     definitions_revision())


def draws_for(last: LastFrame, color_format: int, depth: int, translucent_pass: Pass,
              buffers: FrameBuffers) -> FrameDraws:
    """``last``'s draw calls into a ``color_format`` target: kept, or made from its plan
    (their indirect slots written: the same commands as the other formats' draws, which
    are in the same order)."""
    draws = last.draws.get(color_format)
    if draws is None:
        draws = frame_draws(last.plan, last.meshes, last.texture_sets, color_format, depth, translucent_pass)
        buffers.write_draw_commands(draws.opaque + draws.translucent + draws.gbuffer)
        last.draws[color_format] = draws
    return draws


class CommandRecorder:
    """The renderer's command buffers and their timestamps (frame start, passes
    start after device evaluation, passes end, frame end).

    A frame that draws the same meshes with the same pipelines into the same
    target as the last one (a steady-state render; an animation that rewrites
    its meshes in place) is resubmitted as recorded: its per-object data live
    in the object buffer, rewritten every frame. Re-recording costs more Python
    time than lavapipe needs for a small frame. One command buffer is kept per
    colour format and pass (up to ``SLOTS``, the least recently used dropped),
    so a renderer alternating render() and render_layers() resubmits both."""

    SLOTS = 8

    def __init__(self, device: Device) -> None:
        self.device = device
        self.timestamps = Timestamps(device, 4)
        # (colour format, pass) -> [command buffer, the key of what it holds (None: nothing reusable)]
        self._slots: dict[tuple, list] = {}
        self.command_buffer = None    # the one the last record() left to submit
        self.recordings = 0           # command buffers recorded so far

    def record(self, context: RecordContext, frame: Frame, frame_pass: Pass) -> None:
        """Make ``command_buffer`` the frame's commands, recording them unless its slot
        already holds them."""
        slot = self._slot((frame.target.color_format, frame_pass))
        self.command_buffer = cmd = slot[0]
        key = self._key(context, frame, frame_pass)
        if key is not None and key == slot[1]:
            return
        # Only a finished recording is one to resubmit (an exception may stop this one half-way).
        slot[1] = None
        self.recordings += 1
        timestamps = self.timestamps
        vk.vkResetCommandBuffer(cmd, 0)
        vk.vkBeginCommandBuffer(cmd, vk.VkCommandBufferBeginInfo(
            sType=vk.VK_STRUCTURE_TYPE_COMMAND_BUFFER_BEGIN_INFO))
        timestamps.reset(cmd)
        timestamps.write(cmd, 0, vk.VK_PIPELINE_STAGE_TOP_OF_PIPE_BIT)
        for item in frame.evaluations:
            item.kernel.dispatch(cmd, item.descriptor_set, item.vertex_count)
        if frame.evaluations:
            ComputeKernel.barrier_before_vertex_input(cmd)
        # Bottom of pipe: written once the kernels before it have finished (on a GPU too).
        timestamps.write(cmd, 1, vk.VK_PIPELINE_STAGE_BOTTOM_OF_PIPE_BIT)
        frame_pass.record(context, cmd, frame)
        timestamps.write(cmd, 2, vk.VK_PIPELINE_STAGE_BOTTOM_OF_PIPE_BIT)
        frame.target.copy_to_readback(cmd)
        timestamps.write(cmd, 3, vk.VK_PIPELINE_STAGE_BOTTOM_OF_PIPE_BIT)
        vk.vkEndCommandBuffer(cmd)
        slot[1] = key

    def _slot(self, name: tuple) -> list:
        """The slot ``name``, made most recently used (made, or the oldest's buffer reused,
        the device idle between frames)."""
        slot = self._slots.pop(name, None)
        if slot is None:
            if len(self._slots) >= self.SLOTS:
                slot = self._slots.pop(next(iter(self._slots)))
                slot[1] = None
            else:
                slot = [self.device.allocate_command_buffer(), None]
        self._slots[name] = slot
        return slot

    def forget(self) -> None:
        """Nothing recorded is to be resubmitted (after a failed frame)."""
        for slot in self._slots.values():
            slot[1] = None

    @staticmethod
    def _key(context: RecordContext, frame: Frame, frame_pass: Pass):
        """Everything the recorded commands depend on (None: always re-record)."""
        pass_key = frame_pass.recording_key(frame)
        if pass_key is None:
            return None
        draws = tuple((d.mesh.vertices, d.mesh.indices, d.mesh.index_count, d.state, d.texture_set, d.slot,
                       d.draw_commands is None, d.indirect_slot, d.count_slot, d.stencil)
                      for d in frame.opaque + frame.translucent + frame.gbuffer)
        shading = tuple((d.state, d.texture_set, d.slot, d.instances, d.stencil) for d in frame.shading)
        return (frame_pass, pass_key, context.buffers.version, frame.target, frame.clear_color, frame.clear_depth,
                tuple(frame.evaluations), draws, shading)

    def close(self) -> None:
        for command_buffer, _ in self._slots.values():
            self.device.free_command_buffer(command_buffer)
        self._slots.clear()
        self.timestamps.close()
