"""The exact reference's ray casting of triangle meshes: every hit of a ray on a
mesh's own triangles, with barycentric normals and (u, v).

The intersection is the watertight ray–triangle test of Woop, Benthin and Wald
(JCGT 2013), in float64 on the mesh's float32 vertices (converted exactly). Per
ray, the vertices are moved into a frame where the ray is the z axis (a
permutation that puts the ray's largest direction component last, then a
shear), and the three 2D edge functions of the ray (the origin) against each
triangle are evaluated there. The edge function of an edge shared by two
triangles is computed from the same two transformed vertices, and
``fl(a·b − c·d) = −fl(c·d − a·b)`` exactly, so it is the exact negative in the
neighbour: a ray near a shared edge is inside exactly one of the two triangles
(no crack between them) whatever the rounding.

A ray exactly on an edge (an edge function exactly zero) would be inside both
with an inclusive test and inside neither with a strict one. The tie goes to
one owner, as a rasterizer's top-left rule does: the zero counts as inside iff
the edge's 2D direction, taken in the triangle's own orientation, points into
the half-plane ``y > 0 or (y == 0 and x > 0)``. Two triangles that share an
edge and face the ray the same way traverse it in opposite directions, so
exactly one owns it; a fan of triangles around a vertex the ray passes through
has exactly one triangle that owns both of its edges at the vertex. Where the
surface folds over (a silhouette edge: the two triangles face the ray opposite
ways) the ray touches it with both or neither, which keeps the number of hits
on a closed mesh even. A triangle whose projection has zero area (the ray lies
in its plane, or the triangle is degenerate) is not hit.

Acceleration: a bounding-volume hierarchy over the triangles sorted by the
Morton code of their centroids, in leaves of ``LEAF_SIZE`` triangles, as an
implicit complete binary tree (level l has 2^l boxes; the children of box i
are 2i and 2i + 1), built with numpy (no loop over triangles) and cached per
mesh content digest. It is traversed breadth first, a level at a time, over
(ray, box) pairs: every hit is wanted (transparency), so no ray stops early.
The boxes are padded by a relative 1e-9 so that rounding in the slab test
cannot drop a ray that meets a triangle. Rays go in chunks of ``RAY_CHUNK``
so the working memory is bounded whatever their number.
"""
from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

__all__ = ["LEAF_SIZE", "MeshBVH", "RAY_CHUNK", "build_bvh", "mesh_bvh", "mesh_hits", "triangle_hits"]

LEAF_SIZE = 4            # triangles per leaf box
RAY_CHUNK = 2048         # rays traced together (bounds the (ray, box) pairs held at once)
_BOX_PAD = 1e-9          # box padding, relative to the mesh's coordinate magnitude
_MORTON_BITS = 21        # per axis: 63-bit codes
_CACHE_BYTES = 1 << 30   # the hierarchies kept (the most recent always is)

_cache: OrderedDict[str, "MeshBVH"] = OrderedDict()


@dataclass(frozen=True)
class MeshBVH:
    """A mesh's triangles in Morton order and the boxes over them.

    corners (3, 3, S) float64: vertex, axis, slot: the vertices of the triangle in
    each of the S = 2^depth · leaf_size slots (zeros in padding slots), one row per
    vertex and axis (the test gathers them so); triangle (S,): its index
    in the mesh, -1 for padding; lo, hi: per level l, (3, 2^l) box corners (one
    row per axis: the traversal gathers them axis by axis);
    filled: per level, (2^l,) whether the box holds any triangle."""

    corners: np.ndarray
    triangle: np.ndarray
    lo: tuple[np.ndarray, ...]
    hi: tuple[np.ndarray, ...]
    filled: tuple[np.ndarray, ...]
    leaf_size: int

    @property
    def depth(self) -> int:
        return len(self.lo) - 1

    @property
    def nbytes(self) -> int:
        return (self.corners.nbytes + self.triangle.nbytes
                + sum(x.nbytes for x in (*self.lo, *self.hi, *self.filled)))


def _spread_bits(x: np.ndarray) -> np.ndarray:
    """Each of the low 21 bits of x moved to every third bit (for a Morton code)."""
    x = x.astype(np.uint64) & np.uint64(0x1FFFFF)
    for shift, mask in ((32, 0x1F00000000FFFF), (16, 0x1F0000FF0000FF), (8, 0x100F00F00F00F00F),
                        (4, 0x10C30C30C30C30C3), (2, 0x1249249249249249)):
        x = (x | (x << np.uint64(shift))) & np.uint64(mask)
    return x


def build_bvh(positions: np.ndarray, indices: np.ndarray, leaf_size: int = LEAF_SIZE) -> MeshBVH:
    """The hierarchy of the triangles ``indices`` (3T,) over ``positions`` (V, 3)."""
    corners = np.asarray(positions, np.float64)[np.asarray(indices, np.int64).reshape(-1, 3)]
    count = len(corners)
    centroid = corners.sum(axis=1)
    order = np.arange(count)
    if count > 1:
        low, high = centroid.min(axis=0), centroid.max(axis=0)
        span = np.where(high > low, high - low, 1.0)
        top = (1 << _MORTON_BITS) - 1
        cell = np.clip((centroid - low) / span * top, 0, top).astype(np.uint64)
        code = (_spread_bits(cell[:, 0]) | (_spread_bits(cell[:, 1]) << np.uint64(1))
                | (_spread_bits(cell[:, 2]) << np.uint64(2)))
        order = np.argsort(code, kind="stable")
    leaves = max(1, -(-count // leaf_size))
    depth = (leaves - 1).bit_length()
    slots = (1 << depth) * leaf_size
    sorted_corners = np.zeros((slots, 3, 3))
    sorted_corners[:count] = corners[order]
    triangle = np.full(slots, -1, np.int64)
    triangle[:count] = order
    low = np.full((slots, 3), np.inf)
    high = np.full((slots, 3), -np.inf)
    low[:count] = sorted_corners[:count].min(axis=1)
    high[:count] = sorted_corners[:count].max(axis=1)
    magnitude = float(np.abs(corners).max()) if count else 1.0
    pad = _BOX_PAD * max(magnitude, 1e-30)
    lo = [low.reshape(-1, leaf_size, 3).min(axis=1) - pad]
    hi = [high.reshape(-1, leaf_size, 3).max(axis=1) + pad]
    filled = [triangle.reshape(-1, leaf_size)[:, 0] >= 0]
    while len(lo[0]) > 1:
        lo.insert(0, np.minimum(lo[0][0::2], lo[0][1::2]))
        hi.insert(0, np.maximum(hi[0][0::2], hi[0][1::2]))
        filled.insert(0, filled[0][0::2] | filled[0][1::2])
    return MeshBVH(np.ascontiguousarray(sorted_corners.transpose(1, 2, 0)), triangle,
                   tuple(np.ascontiguousarray(x.T) for x in lo), tuple(np.ascontiguousarray(x.T) for x in hi),
                   tuple(filled), leaf_size)


def mesh_bvh(shape) -> MeshBVH:
    """The hierarchy of a mesh shape (``positions``, ``indices``), cached by ``shape.digest``
    (the reference asks for it once per tile); the least recently used go first once the
    cache holds more than ``_CACHE_BYTES``."""
    key = shape.digest
    bvh = _cache.get(key)
    if bvh is None:
        bvh = build_bvh(shape.positions, shape.indices)
        _cache[key] = bvh
        while len(_cache) > 1 and sum(x.nbytes for x in _cache.values()) > _CACHE_BYTES:
            _cache.popitem(last=False)
    else:
        _cache.move_to_end(key)
    return bvh


def _candidates(bvh: MeshBVH, o: np.ndarray, d: np.ndarray, smin: np.ndarray, smax: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """(ray, slot) pairs: each triangle slot whose leaf box the ray crosses within [smin, smax]."""
    empty = np.zeros(0, np.int64)
    if not bvh.filled[0][0]:
        return empty, empty
    with np.errstate(divide="ignore"):
        inv = np.ascontiguousarray((1.0 / d).T)
    origin = np.ascontiguousarray(o.T)
    ray = np.arange(len(o))
    node = np.zeros(len(o), np.int64)
    for level in range(bvh.depth + 1):
        if level:
            ray = np.repeat(ray, 2)
            node = (2 * node[:, None] + np.array([0, 1])).ravel()
            keep = bvh.filled[level][node]
            ray, node = ray[keep], node[keep]
        near, far = smin[ray], smax[ray]
        for axis in range(3):
            oa, ia = origin[axis][ray], inv[axis][ray]
            # 0 · inf (a ray parallel to a slab, in its plane) is NaN: fmin / fmax ignore it.
            with np.errstate(invalid="ignore"):
                t1 = (bvh.lo[level][axis][node] - oa) * ia
                t2 = (bvh.hi[level][axis][node] - oa) * ia
            near = np.fmax(near, np.fmin(t1, t2))
            far = np.fmin(far, np.fmax(t1, t2))
        keep = near <= far
        ray, node = ray[keep], node[keep]
    size = bvh.leaf_size
    slot = (node[:, None] * size + np.arange(size)).ravel()
    ray = np.repeat(ray, size)
    keep = bvh.triangle[slot] >= 0
    return ray[keep], slot[keep]


def _owned(ex: np.ndarray, ey: np.ndarray) -> np.ndarray:
    """Whether an edge with 2D direction (ex, ey) owns the points on it (see the module doc)."""
    return (ey > 0) | ((ey == 0) & (ex > 0))


# Per ray, the axes (x', y', z') of its frame: z' the largest component of d, and x', y'
# swapped where that component is negative so the frame stays right-handed (the sign of
# a triangle's projected area is then its facing). Index: 2 · z' + (d[z'] < 0).
_FRAME_AXES = tuple(((kz + 2) % 3, (kz + 1) % 3, kz) if flip else ((kz + 1) % 3, (kz + 2) % 3, kz)
                    for kz in range(3) for flip in (False, True))


def _ray_frames(d: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per ray: its frame's index in _FRAME_AXES and the shear (sx, sy, sz) that takes
    its direction to z'."""
    rows = np.arange(len(d))
    kz = np.argmax(np.abs(d), axis=1)
    dz = d[rows, kz]
    flip = dz < 0
    kx = np.where(flip, (kz + 2) % 3, (kz + 1) % 3)
    ky = np.where(flip, (kz + 1) % 3, (kz + 2) % 3)
    return 2 * kz + flip, d[rows, kx] / dz, d[rows, ky] / dz, 1.0 / dz


def _frame_hits(corners: np.ndarray, origin: np.ndarray, frames: tuple, ray: np.ndarray, slot: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The watertight test of the pairs (ray, slot): rays of ``origin`` (3, N) with their
    ``frames`` (_ray_frames), triangles ``corners`` (3 vertices, 3 axes, S). Returns the
    pairs that hit (indices into ray / slot, ascending), their s and their barycentrics
    (H, 3) of the triangle's vertices 0, 1, 2."""
    code, shear_x, shear_y, shear_z = frames
    found = []
    pair_code = code[ray]
    for index, (kx, ky, kz) in enumerate(_FRAME_AXES):
        group = np.nonzero(pair_code == index)[0]
        if not group.size:
            continue
        r, t = ray[group], slot[group]
        fx, fy = shear_x[r], shear_y[r]
        ox, oy, oz = origin[kx][r], origin[ky][r], origin[kz][r]
        plane, depth = [], []
        for vertex in corners:
            rz = vertex[kz][t] - oz
            plane.append(((vertex[kx][t] - ox) - fx * rz, (vertex[ky][t] - oy) - fy * rz))
            depth.append(rz)
        (ax, ay), (bx, by), (cx, cy) = plane
        # Edge functions of the ray: U of edge b→c, V of c→a, W of a→b (each fl(q_x p_y − q_y p_x)
        # for edge p→q, so a shared edge gives exactly opposite values in its two triangles).
        u = cx * by - cy * bx
        v = ax * cy - ay * cx
        w = bx * ay - by * ax
        det = u + v + w
        sign = np.sign(det)
        su, sv, sw = u * sign, v * sign, w * sign
        inside = (su > 0) & (sv > 0) & (sw > 0)
        # On an edge (an edge function exactly 0, the others of the triangle's sign): the
        # tie rule, with the edges' directions taken in the triangle's own orientation,
        # -sign(det).
        tie = np.nonzero((det != 0) & (su >= 0) & (sv >= 0) & (sw >= 0) & ~inside)[0]
        if tie.size:
            ok = np.ones(tie.size, bool)
            flip = -sign[tie]
            for e, (px, py), (qx, qy) in ((su, (bx, by), (cx, cy)), (sv, (cx, cy), (ax, ay)),
                                          (sw, (ax, ay), (bx, by))):
                e = e[tie]
                ok &= (e > 0) | ((e == 0) & _owned(flip * (qx[tie] - px[tie]), flip * (qy[tie] - py[tie])))
            inside[tie[ok]] = True
        hit = np.nonzero(inside)[0]
        fz = shear_z[r[hit]]
        uh, vh, wh, dh = u[hit], v[hit], w[hit], det[hit]
        s = (uh * (fz * depth[0][hit]) + vh * (fz * depth[1][hit]) + wh * (fz * depth[2][hit])) / dh
        finite = np.isfinite(s)
        found.append((group[hit[finite]], s[finite], np.stack([uh, vh, wh], axis=1)[finite] / dh[finite, None]))
    if not found:
        return np.zeros(0, np.int64), np.zeros(0), np.zeros((0, 3))
    pairs, s, bary = (np.concatenate(x) for x in zip(*found))
    order = np.argsort(pairs, kind="stable")
    return pairs[order], s[order], bary[order]


def triangle_hits(o: np.ndarray, d: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The watertight test of rays o + s d (M, 3, d of unit length) against triangles
    (a, b, c) (M, 3 each), pairwise: (hit (M,) bool, s (M,), barycentrics (M, 3) of a, b, c)."""
    pairs = np.arange(len(o))
    corners = np.stack([np.asarray(x, np.float64).T for x in (a, b, c)])
    found, s_found, bary_found = _frame_hits(corners, np.ascontiguousarray(np.asarray(o, np.float64).T),
                                             _ray_frames(np.asarray(d, np.float64)), pairs, pairs)
    hit = np.zeros(len(o), bool)
    s = np.full(len(o), np.nan)
    bary = np.full((len(o), 3), np.nan)
    hit[found], s[found], bary[found] = True, s_found, bary_found
    return hit, s, bary


def _normalized(v: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    length = np.linalg.norm(v, axis=-1, keepdims=True)
    ok = length > 1e-12 * np.linalg.norm(fallback, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(ok, v / length, fallback / np.linalg.norm(fallback, axis=-1, keepdims=True))


def mesh_hits(shape, o: np.ndarray, d: np.ndarray, smin: np.ndarray, smax: np.ndarray, *,
              face_normals: bool = False) -> tuple[np.ndarray, ...]:
    """Every hit with s in [smin, smax] of the model-space rays o + s d (N, 3 each, d of
    unit length) on a mesh shape (``positions``, ``indices``, ``normals``, ``uvs``,
    ``digest``): s (N, K) sorted per ray (equal s: by triangle index) and NaN-padded, K
    the most hits any ray has (at least 1); the unit normal (N, K, 3) interpolated from
    the vertex normals with the hit's barycentrics (the face normal where they cancel),
    and (u, v) (N, K, 2) likewise; NaN in unused slots. With ``face_normals`` a fourth
    array (N, K, 3): each hit triangle's unit winding normal (b − a) × (c − a), by which
    front and back are decided as the rasterizer does."""
    o, d = np.asarray(o, np.float64), np.asarray(d, np.float64)
    smin = np.broadcast_to(np.asarray(smin, np.float64), (len(o),))
    smax = np.broadcast_to(np.asarray(smax, np.float64), (len(o),))
    bvh = mesh_bvh(shape)
    found = []
    for start in range(0, len(o), RAY_CHUNK):
        part = slice(start, start + RAY_CHUNK)
        oc, dc, lo, hi = o[part], d[part], smin[part], smax[part]
        ray, slot = _candidates(bvh, oc, dc, lo, hi)
        pair, s, bary = _frame_hits(bvh.corners, np.ascontiguousarray(oc.T), _ray_frames(dc), ray, slot)
        ray, slot = ray[pair], slot[pair]
        within = (s >= lo[ray]) & (s <= hi[ray])
        found.append((ray[within] + start, s[within], bvh.triangle[slot[within]], bary[within]))
    if found:
        ray, s, tri, bary = (np.concatenate(x) for x in zip(*found))
    else:
        ray = tri = np.zeros(0, np.int64)
        s, bary = np.zeros(0), np.zeros((0, 3))
    order = np.lexsort((tri, s, ray))
    ray, s, tri, bary = ray[order], s[order], tri[order], bary[order]
    counts = np.bincount(ray, minlength=len(o))
    width = max(1, int(counts.max()) if len(o) else 1)
    first = np.cumsum(counts) - counts
    slot = np.arange(len(ray)) - first[ray]
    corner = np.asarray(shape.indices, np.int64).reshape(-1, 3)[tri]
    positions = np.asarray(shape.positions, np.float64)[corner]
    face = np.cross(positions[:, 1] - positions[:, 0], positions[:, 2] - positions[:, 0])
    normal = np.einsum("mk,mkj->mj", bary, np.asarray(shape.normals, np.float64)[corner])
    uv = np.einsum("mk,mkj->mj", bary, np.asarray(shape.uvs, np.float64)[corner])
    out_s = np.full((len(o), width), np.nan)
    out_n = np.full((len(o), width, 3), np.nan)
    out_uv = np.full((len(o), width, 2), np.nan)
    out_s[ray, slot] = s
    out_n[ray, slot] = _normalized(normal, face)
    out_uv[ray, slot] = uv
    if not face_normals:
        return out_s, out_n, out_uv
    out_face = np.full((len(o), width, 3), np.nan)
    out_face[ray, slot] = face / np.linalg.norm(face, axis=1, keepdims=True)
    return out_s, out_n, out_uv, out_face
