"""The frame's commands: the plan's items as draw calls, and the one command
buffer that records them (resubmitted as recorded when nothing changed)."""
from __future__ import annotations

import dataclasses
from typing import Sequence

import vulkan as vk

from .gpu_layout import TEXTURE_IMAGE
from .meshes import MeshBuffers, MeshCache
from .passes import Pass
from .plan import DrawItem, FramePlan, cull_clusters
from .recording import Draw, Frame, LastFrame, RecordContext, definitions_revision
from .textures import TextureCache
from .vk import Device
from .vk.compute import ComputeKernel
from .vk.pipeline import PipelineState
from .vk.target import Timestamps


def frame_draws(plan: FramePlan, meshes: Sequence[MeshBuffers], texture_sets: Sequence[object],
                color_format: int, depth_format: int, translucent_pass: Pass) -> tuple[list[Draw], list[Draw]]:
    """The plan's (opaque, translucent) items as draw calls into a target of these
    formats, given each item's mesh and texture set by slot: one draw per entry
    of ``item.culls``, the translucent ones in ``translucent_pass``'s state."""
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

    return draws(plan.opaque, False), draws(plan.translucent, True)


def device_draws(plan: FramePlan, mesh_cache: MeshCache, textures: TextureCache, color_format: int, depth: int,
                 translucent_pass: Pass, timing: dict) -> LastFrame:
    """The plan's items with their meshes, textures and pipeline states, as draw calls."""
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
    opaque, translucent = frame_draws(plan, meshes, texture_sets, color_format, depth, translucent_pass)
    reusable = not plan.reads_files and not any(mesh.cluster_triangles is not None for mesh in meshes)
    return LastFrame(scene, reusable, plan, opaque, translucent, mesh_cache.frame_evaluations,
                     definitions_revision(), color_format)


class CommandRecorder:
    """The renderer's one command buffer and its timestamps (frame start, passes
    start after device evaluation, passes end, frame end).

    A frame that draws the same meshes with the same pipelines into the same
    target as the last one (a steady-state render; an animation that rewrites
    its meshes in place) is resubmitted as recorded: its per-object data live
    in the object buffer, rewritten every frame. Re-recording costs more Python
    time than lavapipe needs for a small frame."""

    def __init__(self, device: Device) -> None:
        self.device = device
        self.timestamps = Timestamps(device, 4)
        try:
            self.command_buffer = device.allocate_command_buffer()
        except BaseException:
            self.timestamps.close()
            raise
        self.recorded = None          # the key of what the command buffer holds (None: nothing reusable)
        self.recordings = 0           # command buffers recorded so far

    def record(self, context: RecordContext, frame: Frame, frame_pass: Pass) -> None:
        """Record the frame's commands, unless the command buffer already holds them."""
        key = self._key(context, frame, frame_pass)
        if key is not None and key == self.recorded:
            return
        # Only a finished recording is one to resubmit (an exception may stop this one half-way).
        self.recorded = None
        self.recordings += 1
        cmd, timestamps = self.command_buffer, self.timestamps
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
        self.recorded = key

    @staticmethod
    def _key(context: RecordContext, frame: Frame, frame_pass: Pass):
        """Everything the recorded commands depend on (None: always re-record)."""
        pass_key = frame_pass.recording_key(frame)
        if pass_key is None:
            return None
        draws = tuple((d.mesh.vertices, d.mesh.indices, d.mesh.index_count, d.state, d.texture_set, d.slot,
                       d.draw_commands is None, d.indirect_slot, d.count_slot)
                      for d in frame.opaque + frame.translucent)
        return (frame_pass, pass_key, context.buffers.version, frame.target, frame.clear_color, frame.clear_depth,
                tuple(frame.evaluations), draws)

    def close(self) -> None:
        self.device.free_command_buffer(self.command_buffer)
        self.timestamps.close()
