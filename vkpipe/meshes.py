"""The mesh cache: tessellated surfaces uploaded once and reused across frames.

Each draw item's mesh source (vkpipe/plan.py) becomes buffers here. Meshes
are keyed by (shape instance, M, N, clustered); a triangle mesh
(vkpipe.shapes.mesh) by its content digest, its arrays written straight into
the mapped vertex buffer and uploaded once; a surface the vertex
shader evaluates (vkpipe/evaluation.py, mode "vertex") is one static grid for
every parameter set. An object whose parameters change between
frames (an animation) rewrites its previous mesh in place: numpy writes the
mapped buffer, or a compute kernel writes it from the frame's commands.
Evicted meshes give their buffers to the next mesh of the same size, so an
animated surface allocates nothing per frame. Knows nothing of pipelines or
scenes beyond the object it is asked for.

Memory: beyond MESH_CACHE_SIZE meshes, or MAX_IDLE_BYTES of meshes the last
frame did not draw, the least recently used go at the end of a frame; spare
buffers are kept up to MAX_SPARE_BYTES, so a large mesh is freed (and the
heap trimmed) as soon as a frame no longer draws it. After a failed frame
``abandon_frame()`` drops every mesh that frame touched: its contents may be
half-written.
"""
from __future__ import annotations

import contextlib
import time
from collections import OrderedDict
from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable

import numpy as np
import vulkan as vk

from . import clusters, evaluation, runtime_shaders, surfaces
from .errors import SceneError
from .gpu_layout import VERTEX, VERTEX_BYTES
from .scene import MAX_VERTEX_BYTES
from .surfaces import Surface
from .vk import Device
from .vk.compute import ComputeKernel
from .vk.device import release_freed_memory
from .vk.memory import Buffer, buffer_with_data
from .vk.pipeline import ShaderModule

if TYPE_CHECKING:
    from .plan import MeshSource
    from .scene import SceneObject

MESH_CACHE_SIZE = 64
MAX_SPARE_BUFFERS = 16
# Meshes a frame does not draw are kept up to this many bytes (an alternating
# pair of W2-sized scenes stays cached); a larger one is freed when not drawn.
MAX_IDLE_BYTES = 128 << 20
MAX_SPARE_BYTES = 32 << 20
# Freeing this much at once is worth a malloc_trim (vk/device.py keeps freed memory otherwise).
TRIM_BYTES = 16 << 20


@dataclass(eq=False)
class DeviceEvaluation:
    """A mesh whose vertices a compute kernel writes (vkpipe/evaluation.py)."""
    kernel: ComputeKernel
    parameters: Buffer
    descriptor_set: object
    vertex_count: int


@dataclass(eq=False)
class MeshBuffers:
    """An uploaded mesh: its buffers and how its vertices are made."""
    vertices: Buffer
    indices: Buffer
    index_count: int
    grid: tuple                    # (m, n, orientation, clustered): equal grids have equal indices
    evaluation: DeviceEvaluation | None = None       # written by a compute kernel each frame
    clusters: clusters.Clusters | None = None   # bounds for cluster culling (None: drawn whole)
    # Cluster order but no bounds yet: they are built when the mesh is drawn again
    # (one render of a mesh gains less from culling than building its bounds costs).
    cluster_triangles: np.ndarray | None = None
    vertex_source: int = 0        # common.glsl VERTEX_SOURCE: 0 the buffer, else the surface the shader evaluates

    @property
    def nbytes(self) -> int:
        extra = self.evaluation.parameters.size if self.evaluation is not None else 0
        return self.vertices.size + self.indices.size + extra


def interleaved(shape: Surface) -> np.ndarray:
    """(V, 8) float32 rows px, py, pz, nx, ny, nz, u, v of a triangle mesh's arrays."""
    out = np.empty((shape.vertex_count, 8), dtype=np.float32)
    out[:, 0:3] = shape.positions
    out[:, 3:6] = shape.normals
    out[:, 6:8] = shape.uvs
    return out


class MeshCache:
    """``mesh(obj, surface, m, n, timing)`` per object per frame, between
    ``begin_frame()`` and ``end_frame()``; ``abandon_frame()`` if the frame failed."""

    def __init__(self, device: Device, shader: Callable[[str], ShaderModule], pipeline_cache: object, *,
                 size: int = MESH_CACHE_SIZE, max_idle_bytes: int = MAX_IDLE_BYTES) -> None:
        self.device = device
        self._shader = shader
        self._pipeline_cache = pipeline_cache
        self.size = size
        self.max_idle_bytes = max_idle_bytes
        self.meshes: OrderedDict[tuple, MeshBuffers] = OrderedDict()
        self.object_meshes: dict[int, tuple] = {}          # object index -> its mesh key last frame
        self.frame_keys: set[tuple] = set()                # mesh keys drawn by the frame being built
        self.frame_evaluations: list[DeviceEvaluation] = []   # kernels the frame being built runs
        self.kernels: dict[str, ComputeKernel] = {}
        # Buffers of evicted meshes, by (usage, size), reused by the next mesh of that size.
        self.spare_buffers: dict[tuple[int, int], list[Buffer]] = {}
        self._released = 0        # bytes freed since the heap was last trimmed
        self.building = False     # between begin_frame() and end_frame()
        # Whether buffers can be written in place (memory both device-local and host-visible,
        # as on every CPU driver); else vk.memory stages them.
        wanted = vk.VK_MEMORY_PROPERTY_HOST_VISIBLE_BIT | vk.VK_MEMORY_PROPERTY_DEVICE_LOCAL_BIT
        properties = device.memory_properties
        self.direct_upload = any((properties.memoryTypes[i].propertyFlags & wanted) == wanted
                                 for i in range(properties.memoryTypeCount))

    def begin_frame(self) -> None:
        self.frame_keys = set()
        self.frame_evaluations = []
        self.building = True

    def end_frame(self) -> None:
        """Evict the least recently used meshes this frame does not draw, beyond
        ``size`` meshes or ``max_idle_bytes`` of them (never one the frame draws:
        its buffers would be reused under it, so a frame of more distinct meshes
        keeps them all until a later frame)."""
        excess = len(self.meshes) - self.size
        idle = [key for key in self.meshes if key not in self.frame_keys]
        idle_bytes = sum(self.meshes[key].nbytes for key in idle)
        for key in idle:
            if excess <= 0 and idle_bytes <= self.max_idle_bytes:
                break
            mesh = self.meshes.pop(key)
            excess -= 1
            idle_bytes -= mesh.nbytes
            self._retire(mesh)
        self.building = False
        self._trim()

    def abandon_frame(self) -> None:
        """After a frame failed (the device idle): if it failed while its meshes were
        being chosen, close every mesh it touched and forget which object drew which
        mesh, so nothing half-written is drawn again. (A frame that failed later
        left its meshes complete: each is stored only once written, and a kernel's
        output is written again by every frame that draws it.)"""
        if not self.building:
            return
        for key in self.frame_keys:
            mesh = self.meshes.pop(key, None)
            if mesh is not None:
                self.close_mesh(mesh)
        self.frame_keys = set()
        self.frame_evaluations = []
        self.object_meshes.clear()
        self.building = False
        self._trim()

    def mesh(self, obj: "SceneObject", source: "MeshSource", timing: dict) -> MeshBuffers:
        """The buffers of ``obj``'s mesh source (vkpipe/plan.py: surface, grid,
        evaluation mode) for the frame being built: cached, rewritten in place
        (an animation), or made; adds the time spent to ``timing``
        (tessellate_ms, upload_ms)."""
        surface, m, n, mode, clustered = source.shape, source.m, source.n, source.evaluation, source.clustered
        if not surface.gridded:
            # A triangle mesh: its own arrays, keyed by its content (equal meshes are equal shapes).
            key: tuple = ("mesh", surface, clustered)
        elif mode == "vertex":
            # The vertex shader evaluates the surface: every parameter set shares one static grid.
            key = (surface.name, "grid", m, n)
        else:
            key = (surface, m, n, clustered)     # shape instances are equal by name and parameters
        previous_key = self.object_meshes.get(obj.index)
        self.object_meshes[obj.index] = key
        cached = self.meshes.get(key)
        if cached is not None:
            self.meshes.move_to_end(key)
            self.frame_keys.add(key)
            if cached.cluster_triangles is not None:
                self._build_clusters(cached)
            if cached.evaluation is not None and cached.evaluation not in self.frame_evaluations:
                # Its vertices are still right; dispatching again keeps the frame's commands the same.
                self.frame_evaluations.append(cached.evaluation)
            return cached
        if not surface.gridded:
            if surface.vertex_count * VERTEX_BYTES > MAX_VERTEX_BYTES:
                self.object_meshes.pop(obj.index, None)
                raise SceneError(f"the mesh's {surface.vertex_count} vertices exceed the {MAX_VERTEX_BYTES >> 20} "
                                 "MiB vertex memory cap", key_path=f"object[{obj.index}].file")
        elif (m + 1) * (n + 1) * VERTEX_BYTES > MAX_VERTEX_BYTES:
            raise SceneError(f"tessellation [{m}, {n}] exceeds the {MAX_VERTEX_BYTES >> 20} MiB "
                             "vertex memory cap", key_path=f"object[{obj.index}].tessellation")
        # What this call made or took out of the cache: closed if it fails half-way.
        pending: list = []
        try:
            if surface.gridded:
                buffers = self._make(surface, m, n, mode, clustered, source.vertex_source, previous_key, timing,
                                     pending)
            else:
                buffers = self._triangle_mesh(surface, clustered, timing, pending)
        except BaseException as error:
            del self.object_meshes[obj.index]
            for item in reversed(pending):
                self.close_mesh(item) if isinstance(item, MeshBuffers) else item.close()
            if isinstance(error, SceneError) and error.key_path and not error.key_path.startswith("object["):
                # The shape's own key (a formula's r[2], not finite on this grid): the object's.
                raise SceneError(error.message, key_path=f"object[{obj.index}].{error.key_path}",
                                 hint=error.hint) from None
            raise
        self.frame_keys.add(key)
        self.meshes[key] = buffers
        return buffers

    def _make(self, surface: Surface, m: int, n: int, mode: str, clustered: bool, vertex_source: int,
              previous_key, timing: dict, pending: list) -> MeshBuffers:
        t0 = time.perf_counter()
        grid = (m, n, surface.orientation, clustered)
        # None: numpy writes them (a formula's kernel that could not be compiled).
        kernel = runtime_shaders.device_kernel(surface) if mode == "compute" else None
        if kernel is not None:
            # The vertices are written by the frame's commands (see _record), unchecked there:
            # the values are checked on the grid first, as numpy's tessellation checks them.
            surface.check_grid(m, n)
            t1 = t0
            buffers = self._take_animated(previous_key, grid, kernel)
            if buffers is None:
                buffers = self._evaluated_mesh(kernel, grid, evaluation.parameter_bytes(surface))
            pending.append(buffers)
            buffers.evaluation.parameters.write(evaluation.parameters(surface, m, n))
            self.frame_evaluations.append(buffers.evaluation)
        else:
            mesh = surfaces.tessellate(surface, m, n)
            vertices = mesh.interleaved()
            t1 = time.perf_counter()
            # (mode "vertex": the grid's positions and normals are ignored, its (u, v) used.)
            buffers = None if mode == "vertex" else self._take_animated(previous_key, grid, None)
            if buffers is not None:
                pending.append(buffers)
                buffers.vertices.write(vertices)
                # Bounds of the old shape: an animated mesh is drawn whole.
                buffers.clusters = buffers.cluster_triangles = None
            else:
                indices, triangles = mesh.indices, None
                if clustered:
                    indices, triangles = clusters.cluster_order(mesh.indices, m, n)
                vertex_buffer = self.buffer(vertices, vk.VK_BUFFER_USAGE_VERTEX_BUFFER_BIT)
                pending.append(vertex_buffer)
                index_buffer = self.buffer(indices, vk.VK_BUFFER_USAGE_INDEX_BUFFER_BIT)
                pending.append(index_buffer)
                buffers = MeshBuffers(vertices=vertex_buffer, indices=index_buffer,
                                      index_count=int(indices.size), grid=grid, cluster_triangles=triangles,
                                      vertex_source=vertex_source)
                if clustered and (buffers.vertices.mapped is None or buffers.indices.mapped is None):
                    # Staged into device memory: the bounds cannot be built later from the buffers.
                    buffers.clusters = clusters.build(mesh.positions, indices, triangles)
                    buffers.cluster_triangles = None
            del mesh, vertices
        t2 = time.perf_counter()
        timing["tessellate_ms"] += (t1 - t0) * 1e3
        timing["upload_ms"] += (t2 - t1) * 1e3
        return buffers

    def _triangle_mesh(self, shape: Surface, clustered: bool, timing: dict, pending: list) -> MeshBuffers:
        """Buffers of a triangle mesh (vkpipe.shapes.mesh): its arrays written straight
        into the mapped vertex buffer in the interleaved layout (no copy on the
        host), its indices as they are or in spatial cluster order."""
        t0 = time.perf_counter()
        indices, triangles = shape.indices, None
        if clustered:
            indices, triangles = clusters.spatial_order(shape.positions, shape.indices)
        t1 = time.perf_counter()
        count = shape.vertex_count
        vertex_buffer = self._mapped_buffer(count * VERTEX_BYTES, vk.VK_BUFFER_USAGE_VERTEX_BUFFER_BIT)
        if vertex_buffer is not None:
            pending.append(vertex_buffer)
            rows = vertex_buffer.array(np.float32, count * 8).reshape(count, 8)
            rows[:, 0:3] = shape.positions
            rows[:, 3:6] = shape.normals
            rows[:, 6:8] = shape.uvs
        else:         # staged into device memory: the layout is made on the host first
            vertex_buffer = self.buffer(interleaved(shape), vk.VK_BUFFER_USAGE_VERTEX_BUFFER_BIT)
            pending.append(vertex_buffer)
        index_buffer = self.buffer(indices, vk.VK_BUFFER_USAGE_INDEX_BUFFER_BIT)
        pending.append(index_buffer)
        buffers = MeshBuffers(vertices=vertex_buffer, indices=index_buffer, index_count=int(indices.size),
                              grid=("mesh", shape.digest, clustered), cluster_triangles=triangles)
        if clustered and (vertex_buffer.mapped is None or index_buffer.mapped is None):
            buffers.clusters = clusters.build(shape.positions, indices, triangles)
            buffers.cluster_triangles = None
        timing["tessellate_ms"] += (t1 - t0) * 1e3
        timing["upload_ms"] += (time.perf_counter() - t1) * 1e3
        return buffers

    def _mapped_buffer(self, size: int, usage: int) -> Buffer | None:
        """A host-visible buffer of ``size`` bytes to write in place (a spare one if
        there is one), or None where buffers are staged into device memory."""
        spares = self.spare_buffers.get((usage, max(size, 4)))
        if spares:
            buffer = spares.pop()
            if not spares:
                del self.spare_buffers[(usage, max(size, 4))]
            return buffer
        if not self.direct_upload:
            return None
        return Buffer(self.device, size, usage, host_visible=True)

    @staticmethod
    def _build_clusters(mesh: MeshBuffers) -> None:
        """Cluster bounds from the mesh's own mapped buffers (its second frame)."""
        positions = mesh.vertices.array(VERTEX, mesh.vertices.size // VERTEX_BYTES)["position"]
        indices = mesh.indices.array(np.uint32, mesh.index_count)
        mesh.clusters = clusters.build(positions, indices, mesh.cluster_triangles)
        mesh.cluster_triangles = None

    def _take_animated(self, previous_key, grid, kernel: str | None) -> MeshBuffers | None:
        """An object whose surface changed since the last frame (an animation)
        rewrites its previous mesh in place: same grid, so the indices stay, and
        the cache holds one mesh per animated object instead of one per frame.
        Returns that mesh, taken out of the cache (the caller rewrites it: by
        its kernel if ``kernel`` is set, else by writing its mapped vertices)."""
        previous = self.meshes.get(previous_key) if previous_key is not None else None
        if (previous is None or previous.grid != grid or previous_key in self.frame_keys
                or (previous.evaluation is None) != (kernel is None)
                or (kernel is None and previous.vertices.mapped is None)
                or (kernel is not None and previous.evaluation.kernel is not self._kernel(kernel))):
            return None
        del self.meshes[previous_key]
        return previous

    def _evaluated_mesh(self, kernel_name: str, grid: tuple[int, int, int, bool],
                        parameter_bytes: int) -> MeshBuffers:
        """Buffers for a mesh written by ``kernel_name``: only its indices come from the host."""
        kernel = self._kernel(kernel_name)
        m, n, orientation, _ = grid
        vertex_count = (m + 1) * (n + 1)
        indices = surfaces.grid_indices(m, n, orientation < 0)
        with contextlib.ExitStack() as stack:
            vertices = stack.enter_context(Buffer(
                self.device, vertex_count * VERTEX_BYTES,
                (vk.VK_BUFFER_USAGE_VERTEX_BUFFER_BIT | vk.VK_BUFFER_USAGE_STORAGE_BUFFER_BIT
                              | vk.VK_BUFFER_USAGE_TRANSFER_SRC_BIT),     # readable by copy (tests)
                host_visible=False))
            parameters = stack.enter_context(Buffer(self.device, parameter_bytes,
                                                    vk.VK_BUFFER_USAGE_UNIFORM_BUFFER_BIT))
            index_buffer = stack.enter_context(self.buffer(indices, vk.VK_BUFFER_USAGE_INDEX_BUFFER_BIT))
            descriptor_set = kernel.descriptor_set(vertices.handle, vertices.size, parameters.handle,
                                                   parameter_bytes)
            stack.pop_all()
        return MeshBuffers(vertices=vertices, indices=index_buffer, index_count=int(indices.size),
                            grid=grid, evaluation=DeviceEvaluation(kernel, parameters, descriptor_set, vertex_count))

    def _kernel(self, name: str) -> ComputeKernel:
        kernel = self.kernels.get(name)
        if kernel is None:
            kernel = self.kernels[name] = ComputeKernel(self.device, self._shader(name), evaluation.LOCAL_SIZE,
                                                        self._pipeline_cache)
        return kernel

    def close_mesh(self, mesh: MeshBuffers) -> None:
        self._released += mesh.nbytes
        if mesh.evaluation is not None:
            mesh.evaluation.kernel.free_set(mesh.evaluation.descriptor_set)
            mesh.evaluation.parameters.close()
        mesh.indices.close()
        mesh.vertices.close()

    def _retire(self, evicted: MeshBuffers) -> None:
        if evicted.evaluation is not None:
            self.close_mesh(evicted)
            return
        for buffer, usage in ((evicted.vertices, vk.VK_BUFFER_USAGE_VERTEX_BUFFER_BIT),
                              (evicted.indices, vk.VK_BUFFER_USAGE_INDEX_BUFFER_BIT)):
            if buffer.mapped is None or buffer.size > MAX_SPARE_BYTES:
                # Device-local (staged) buffers are not rewritable in place; large ones not worth keeping.
                self._close_buffer(buffer)
            else:
                self.spare_buffers.setdefault((usage, buffer.size), []).append(buffer)
        spare_bytes = sum(buffer.size for spares in self.spare_buffers.values() for buffer in spares)
        count = sum(map(len, self.spare_buffers.values()))
        while count > MAX_SPARE_BUFFERS or spare_bytes > MAX_SPARE_BYTES:
            oldest = next(key for key, spares in self.spare_buffers.items() if spares)
            buffer = self.spare_buffers[oldest].pop(0)
            if not self.spare_buffers[oldest]:
                del self.spare_buffers[oldest]
            count -= 1
            spare_bytes -= buffer.size
            self._close_buffer(buffer)

    def _close_buffer(self, buffer: Buffer) -> None:
        self._released += buffer.size
        buffer.close()

    def _trim(self) -> None:
        if self._released >= TRIM_BYTES:
            release_freed_memory()
        self._released = 0

    def buffer(self, data: np.ndarray, usage: int) -> Buffer:
        key = (usage, max(data.nbytes, 4))
        spares = self.spare_buffers.get(key)
        if spares:
            # Safe to overwrite: every frame waits for its fence before the next starts.
            buffer = spares.pop()
            if not spares:
                del self.spare_buffers[key]
            try:
                buffer.write(data)
            except BaseException:
                buffer.close()
                raise
            return buffer
        return buffer_with_data(self.device, data, usage)

    def close(self) -> None:
        """Destroy every mesh, spare buffer and kernel (the device must be idle)."""
        for mesh in self.meshes.values():
            self.close_mesh(mesh)
        self.meshes.clear()
        for spares in self.spare_buffers.values():
            for buffer in spares:
                buffer.close()
        self.spare_buffers.clear()
        for kernel in self.kernels.values():
            kernel.close()
        self.kernels.clear()
        self.object_meshes.clear()
        self.frame_keys = set()
        self.frame_evaluations = []
