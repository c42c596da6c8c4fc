"""Cluster culling: whole blocks of triangles that face away are not drawn.

A culled object (``cull = "back"`` or ``"front"``) still sends every triangle
through the vertex shader, clipping and triangle set-up before the
rasterizer discards the ones facing the wrong way. On lavapipe that front
end is one thread and it bounds W2 (4.2 M triangles: ~55 % of the frame's
CPU time is that thread). So a tessellated grid is split into clusters of a
few hundred triangles (``cluster_shape``), its index buffer is written cluster by cluster, and each
cluster carries a bounding sphere and a cone that holds all its face normals.
Per frame, in numpy, a cluster whose every triangle provably faces the culled
way from the eye is dropped, and the runs of the remaining clusters become
indirect draws (vkCmdDrawIndexedIndirectCount: the recorded commands stay
valid when the camera moves).

The test is exact-conservative (below), done in object space with the eye
mapped by the inverse model matrix: for an affine model with linear part L,
``dot(N_world, P_world − E_world) = det(L)·dot(N_obj, P_obj − E_obj)`` and the
renderer flips the front face when det(L) < 0, so in object space a triangle
is back-facing exactly when ``dot(n, E − a) < 0`` for its face normal n and
any of its vertices a. Dropping a cluster therefore never removes a pixel:
the image is bit-identical, only the triangle order within a mesh (cluster by
cluster instead of row by row) differs, which matters only for a translucent
surface whose front faces overlap each other (documented in docs/performance.md).
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

# A grid is cut into at most CLUSTERS_PER_SIDE² clusters of at least MIN_CLUSTER_QUADS
# quads a side: small enough for a tight normal cone on a smooth surface (a W2 sphere,
# 256 x 128, gets 16 x 8-quad clusters spanning 22.5 x 11 degrees), few enough that
# the indirect draws stay cheap (at most 128 runs per object).
CLUSTERS_PER_SIDE = 16
MIN_CLUSTER_QUADS = 4
MIN_TRIANGLES = 2048             # fewer: the whole mesh costs less than the test
# Margins on the cone test. The rasterizer decides facing from the sign of the
# screen area of vertices snapped to its sub-pixel grid (llvmpipe: 1/256 px), so a
# triangle seen within an angle θ of edge-on can flip when sin θ · its area is
# below the snapping error, about (perimeter · 1/512 px): θ < ~6/512 px divided by
# its smallest altitude in pixels. A cluster is dropped only if it faces away by
# more than max(ANGLE_MARGIN, SNAP_PIXELS / its smallest projected altitude),
# SNAP_PIXELS ~1.3× that bound (what W2 then draws: docs/performance.md).
ANGLE_MARGIN = 0.02
SNAP_PIXELS = 1.0 / 64.0
DRAW_COMMAND_WORDS = 5           # VkDrawIndexedIndirectCommand: 5 uint32
# A mesh's clusters: this many consecutive triangles of the Morton order, more for a
# very large mesh, so that it has at most MAX_MESH_CLUSTERS (its indirect draws stay few).
CLUSTER_TRIANGLES = 64
MAX_MESH_CLUSTERS = 4096
MORTON_BITS = 16                 # bits per axis (65,536 cells a side; the spread is one table look-up)


@dataclass(frozen=True, eq=False)
class Clusters:
    """Per cluster: its index range and bounds, in object space."""
    first_index: np.ndarray      # (C,) uint32
    index_count: np.ndarray      # (C,) uint32
    centre: np.ndarray           # (C, 3) bounding-sphere centre
    radius: np.ndarray           # (C,)
    axis: np.ndarray             # (C, 3) unit axis of the normal cone
    half_angle: np.ndarray       # (C,) radians; >= pi/2 means never culled
    min_altitude: np.ndarray     # (C,) smallest altitude of its triangles (inf: none has an area)

    @property
    def count(self) -> int:
        return int(self.first_index.size)

    @property
    def max_runs(self) -> int:
        """The most indirect draws a frame can need (alternating kept and dropped clusters)."""
        return (self.count + 1) // 2


def cluster_shape(m: int, n: int) -> tuple[int, int] | None:
    """Quads per cluster along u and v for an m × n grid, or None: not worth clustering."""
    if 2 * m * n < MIN_TRIANGLES:
        return None
    return max(MIN_CLUSTER_QUADS, -(-m // CLUSTERS_PER_SIDE)), max(MIN_CLUSTER_QUADS, -(-n // CLUSTERS_PER_SIDE))


def cluster_order(indices: np.ndarray, m: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    """The grid's triangles (two per quad, quads row by row as surfaces.grid_indices
    writes them) regrouped cluster by cluster (``cluster_shape``), and each
    cluster's triangle count. Within a cluster the quads keep their row-by-row order."""
    bu, bv = cluster_shape(m, n) or (m, n)
    quad_i = np.tile(np.arange(m), n)
    quad_j = np.repeat(np.arange(n), m)
    blocks_u = -(-m // bu)
    block = (quad_j // bv) * blocks_u + quad_i // bu
    order = np.argsort(block, kind="stable")
    reordered = indices.reshape(m * n, 6)[order].reshape(-1)
    quads_per_cluster = np.bincount(block, minlength=blocks_u * -(-n // bv))
    return np.ascontiguousarray(reordered), 2 * quads_per_cluster


def worth_clustering(triangles: int) -> bool:
    """Whether a mesh of this many triangles is worth cutting into clusters."""
    return triangles >= MIN_TRIANGLES


def mesh_cluster_size(triangles: int) -> int:
    """Triangles per cluster of a mesh of ``triangles`` triangles."""
    return max(CLUSTER_TRIANGLES, -(-triangles // MAX_MESH_CLUSTERS))


@functools.lru_cache(maxsize=1)
def _spread_bits() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per axis k, (2**MORTON_BITS,) uint64: each value's bit i moved to bit 3i + k."""
    q = np.arange(1 << MORTON_BITS, dtype=np.uint64)
    spread = np.zeros_like(q)
    for bit in range(MORTON_BITS):
        spread |= ((q >> np.uint64(bit)) & np.uint64(1)) << np.uint64(3 * bit)
    tables = (spread, spread << np.uint64(1), spread << np.uint64(2))
    for table in tables:
        table.flags.writeable = False
    return tables


def morton_codes(points: np.ndarray) -> np.ndarray:
    """(K,) uint64 Morton codes of (K, 3) finite points: each coordinate quantized
    to MORTON_BITS bits over the points' bounding box, the bits interleaved x, y, z
    from the lowest (bit 3i + axis of the code is bit i of that axis)."""
    points = np.asarray(points)
    return _morton([points[:, axis] for axis in range(3)])


def _morton(columns: list[np.ndarray]) -> np.ndarray:
    """``morton_codes`` of the points whose x, y and z are ``columns`` (1-D arrays:
    a min or max over a (K, 3) array's axis 0 is several times slower)."""
    top = (1 << MORTON_BITS) - 1
    code = np.zeros(len(columns[0]), np.uint64)
    for column, table in zip(columns, _spread_bits()):
        low, high = float(column.min()), float(column.max())
        scale = top / (high - low) if high > low else 0.0
        # In [0, top + a rounding error]: truncation gives 0 ... top.
        code |= table[((column - low) * scale).astype(np.intp)]
    return code


def spatial_order(positions: np.ndarray, indices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A mesh's triangles (``indices``, (3T,)) regrouped into spatial clusters, and
    each cluster's triangle count: sorted by the Morton code of their centroids
    (ties keep file order) and cut into runs of ``mesh_cluster_size(T)``."""
    tri = np.asarray(indices).reshape(-1, 3)
    count = len(tri)
    if count == 0:
        return np.asarray(indices).reshape(-1), np.zeros(0, np.int64)
    # Centroids times three (the scale does not change the order), one axis at a time.
    corners = [np.ascontiguousarray(tri[:, k]) for k in range(3)]
    centroids = []
    for axis in range(3):
        column = np.ascontiguousarray(positions[:, axis])
        centroids.append(column[corners[0]] + column[corners[1]] + column[corners[2]])
    order = np.argsort(_morton(centroids), kind="stable")
    size = mesh_cluster_size(count)
    full, rest = divmod(count, size)
    triangles = np.full(full + (rest > 0), size, np.int64)
    if rest:
        triangles[-1] = rest
    return tri.take(order, axis=0).reshape(-1), triangles


def build(positions: np.ndarray, indices: np.ndarray, triangles_per_cluster: np.ndarray) -> Clusters:
    """Bounds of each cluster of consecutive triangles of ``indices`` (in cluster order).

    Each cluster is a contiguous run of triangles, so every per-cluster
    minimum, maximum and sum is one ``reduceat`` over the runs' starts."""
    count = triangles_per_cluster.size
    starts = np.concatenate([[0], np.cumsum(triangles_per_cluster)[:-1]])
    tri = indices.reshape(-1, 3)
    a, b, c = (positions[tri[:, k]].astype(np.float64) for k in range(3))
    ab, bc, ca = b - a, c - b, a - c
    normal = np.cross(ab, -ca)
    length = np.sqrt(np.einsum("ij,ij->i", normal, normal))
    nondegenerate = length > 0      # a zero-area triangle (at a pole) is never rasterized
    unit = normal / np.where(nondegenerate, length, 1.0)[:, None]
    # Bounding sphere: centre of the vertices' box, radius to the farthest vertex.
    low = np.minimum.reduceat(np.minimum(np.minimum(a, b), c), starts, axis=0)
    high = np.maximum.reduceat(np.maximum(np.maximum(a, b), c), starts, axis=0)
    centre = 0.5 * (low + high)
    owner_centre = np.repeat(centre, triangles_per_cluster, axis=0)
    farthest = np.max([np.einsum("ij,ij->i", p - owner_centre, p - owner_centre) for p in (a, b, c)], axis=0)
    radius = np.sqrt(np.maximum.reduceat(farthest, starts))
    # Normal cone: the mean direction, opened to the farthest face normal.
    summed = np.add.reduceat(unit, starts, axis=0)
    summed_length = np.linalg.norm(summed, axis=1)
    axis = summed / np.where(summed_length > 0, summed_length, 1.0)[:, None]
    cosine = np.where(nondegenerate, np.einsum("ij,ij->i", unit, np.repeat(axis, triangles_per_cluster, axis=0)), 1.0)
    half_angle = np.arccos(np.clip(np.minimum.reduceat(cosine, starts), -1.0, 1.0))
    half_angle[summed_length <= 1e-9] = math.pi      # normals cancel out: no cone
    # Altitude onto the longest edge = 2 · area / longest edge = |normal| / longest edge.
    longest = np.sqrt(np.max([np.einsum("ij,ij->i", e, e) for e in (ab, bc, ca)], axis=0))
    altitude = np.where(nondegenerate, length / np.where(longest > 0, longest, 1.0), np.inf)
    min_altitude = np.minimum.reduceat(altitude, starts)
    return Clusters(first_index=(3 * starts).astype(np.uint32), index_count=(3 * triangles_per_cluster).astype(np.uint32),
                    centre=centre, radius=radius, axis=axis, half_angle=half_angle, min_altitude=min_altitude)


def facing_away(clusters: Clusters, eye_object: np.ndarray, cull: str, *,
                pixels_per_unit: float = math.inf, scale_range: tuple[float, float] = (1.0, 1.0)) -> np.ndarray:
    """(C,) bool: every triangle of the cluster faces the way ``cull`` discards,
    seen from ``eye_object`` (the eye in the object's own coordinates), by more
    than the margins above. ``pixels_per_unit`` is the focal length in pixels
    (a world length L at distance z spans L · pixels_per_unit / z pixels) and
    ``scale_range`` the model's smallest and largest singular values, which
    bound how object-space lengths and distances map to world ones.

    For a triangle with unit normal n and a vertex a = c + r (|r| <= rho) of a
    cluster centred at c: dot(n, a − E) >= dot(n, d) − rho with d = c − E, and
    dot(n, d) >= |d|·cos(angle(axis, d) + half_angle). So when
    angle(axis, d) + half_angle < arccos(rho / |d|), dot(n, a − E) > 0: the
    triangle faces away (back-facing). ``cull = "front"`` tests −axis."""
    axis = clusters.axis if cull == "back" else -clusters.axis
    d = clusters.centre - eye_object
    distance = np.linalg.norm(d, axis=1)
    outside = distance > clusters.radius
    safe = np.where(distance > 0, distance, 1.0)
    angle = np.arccos(np.clip(np.einsum("ij,ij->i", axis, d) / safe, -1.0, 1.0))
    limit = np.arccos(np.clip(clusters.radius / safe, 0.0, 1.0))
    smallest, largest = scale_range
    # Smallest altitude on screen: world altitude >= smallest · object one, world
    # distance <= largest · (object distance + radius).
    altitude_pixels = (smallest * clusters.min_altitude * pixels_per_unit
                       / (largest * (distance + clusters.radius)))
    with np.errstate(divide="ignore"):
        margin = np.maximum(ANGLE_MARGIN, SNAP_PIXELS / altitude_pixels)
    return outside & (clusters.half_angle < math.pi / 2) & (angle + clusters.half_angle < limit - margin)


def draw_commands(clusters: Clusters, dropped: np.ndarray) -> np.ndarray:
    """(R, 5) uint32 VkDrawIndexedIndirectCommand rows, one per run of kept clusters."""
    kept = ~dropped
    edges = np.diff(np.concatenate([[False], kept, [False]]).astype(np.int8))
    starts = np.flatnonzero(edges == 1)
    stops = np.flatnonzero(edges == -1)          # one past the run's last cluster
    commands = np.zeros((starts.size, DRAW_COMMAND_WORDS), np.uint32)
    ends = clusters.first_index[stops - 1] + clusters.index_count[stops - 1] if starts.size else starts
    commands[:, 0] = ends - clusters.first_index[starts]      # indexCount
    commands[:, 1] = 1                                        # instanceCount
    commands[:, 2] = clusters.first_index[starts]             # firstIndex
    return commands
