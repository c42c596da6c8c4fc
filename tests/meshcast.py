"""Ray casting a triangle mesh in numpy: which triangle each pixel centre sees,
and its perspective-correct barycentric coordinates (a ray–triangle hit's
barycentrics are exactly what perspective-correct interpolation computes).

Independent of vkpipe's renderer: it uses the same camera rays as
tests/raycast.py."""
from __future__ import annotations

import numpy as np

import raycast


def moller_trumbore(o: np.ndarray, d: np.ndarray, triangles: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Rays o + t d (N, 3 each) against triangles (T, 3, 3), every pair: (hit (N, T): inside
    the triangle, inclusive of its edges; t; barycentrics b1, b2 of vertices 1 and 2)."""
    p0, e1, e2 = triangles[:, 0], triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0]
    pvec = np.cross(d[:, None, :], e2[None])
    det = np.einsum("ptk,tk->pt", pvec, e1)
    ok = np.abs(det) > 1e-14
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    tvec = o[:, None, :] - p0[None]
    b1 = np.einsum("ptk,ptk->pt", tvec, pvec) * inv
    qvec = np.cross(tvec, e1[None])
    b2 = np.einsum("pk,ptk->pt", d, qvec) * inv
    t = np.einsum("tk,ptk->pt", e2, qvec) * inv
    return ok & (b1 >= 0) & (b2 >= 0) & (b1 + b2 <= 1), t, b1, b2


def cast(cam: raycast.RayCamera, triangles: np.ndarray, chunk: int = 256):
    """triangles: (T, 3, 3) world positions. Returns (triangle index (H, W) int,
    -1 where nothing is hit; barycentrics (H, W, 3) for vertices 0, 1, 2)."""
    origins, directions = raycast.camera_rays(cam)
    h, w = directions.shape[:2]
    o = origins.reshape(-1, 3)
    d = directions.reshape(-1, 3)
    best_t = np.full(len(d), np.inf)
    best_tri = np.full(len(d), -1)
    best_bary = np.zeros((len(d), 2))
    forward = raycast.camera_basis(cam)[2] * -1.0
    for start in range(0, len(triangles), chunk):
        hit, t, b1, b2 = moller_trumbore(o, d, triangles[start:start + chunk])
        depth = t * (d @ forward)[:, None]
        hit &= (depth >= cam.near) & (depth <= cam.far)
        t = np.where(hit, t, np.inf)
        index = np.argmin(t, axis=1)
        nearest = t[np.arange(len(d)), index]
        better = nearest < best_t
        best_t[better] = nearest[better]
        best_tri[better] = start + index[better]
        best_bary[better, 0] = b1[better, index[better]]
        best_bary[better, 1] = b2[better, index[better]]
    bary = np.stack([1 - best_bary[:, 0] - best_bary[:, 1], best_bary[:, 0], best_bary[:, 1]], axis=1)
    return best_tri.reshape(h, w), bary.reshape(h, w, 3)


def uv_sphere(radius: float, m: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (M+1)(N+1) of the contract's sphere r(u, v), written out here, and
    triangles (2MN, 3) of vertex indices, in no particular winding."""
    u, v = np.meshgrid(np.arange(m + 1) / m, np.arange(n + 1) / n, indexing="ij")
    points = radius * np.stack([np.cos(2 * np.pi * u) * np.sin(np.pi * v),
                                np.sin(2 * np.pi * u) * np.sin(np.pi * v), np.cos(np.pi * v)], axis=-1)
    index = np.arange((m + 1) * (n + 1)).reshape(m + 1, n + 1)
    a, b, c, d = index[:-1, :-1], index[1:, :-1], index[1:, 1:], index[:-1, 1:]
    faces = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    return points.reshape(-1, 3), faces


def all_hits(o: np.ndarray, d: np.ndarray, triangles: np.ndarray, smin: np.ndarray, smax: np.ndarray,
             chunk: int = 512) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every hit of rays o + s d (N, 3 each) on triangles (T, 3, 3) with s in [smin, smax], by
    plain Möller–Trumbore over every ray × triangle pair (inclusive barycentric test, no
    acceleration structure). Returns s (N, K) sorted per ray (equal s: by triangle index),
    the triangle index (N, K) and the barycentrics (N, K, 3) of vertices 0, 1, 2; unused
    slots NaN, -1 and NaN, K >= 1."""
    o, d = np.asarray(o, float), np.asarray(d, float)
    found = []
    for start in range(0, len(triangles), chunk):
        hit, s, b1, b2 = moller_trumbore(o, d, np.asarray(triangles[start:start + chunk], float))
        hit &= (s >= np.asarray(smin)[:, None]) & (s <= np.asarray(smax)[:, None])
        ray, t = np.nonzero(hit)
        found.append((ray, s[ray, t], start + t, b1[ray, t], b2[ray, t]))
    ray, s, tri, b1, b2 = (np.concatenate(x) for x in zip(*found))
    order = np.lexsort((tri, s, ray))
    ray, s, tri, b1, b2 = ray[order], s[order], tri[order], b1[order], b2[order]
    counts = np.bincount(ray, minlength=len(o))
    k = np.arange(len(ray)) - (np.cumsum(counts) - counts)[ray]
    width = max(1, int(counts.max(initial=0)))
    out_s = np.full((len(o), width), np.nan)
    out_tri = np.full((len(o), width), -1)
    out_b = np.full((len(o), width, 3), np.nan)
    out_s[ray, k], out_tri[ray, k] = s, tri
    out_b[ray, k] = np.stack([1 - b1 - b2, b1, b2], axis=1)
    return out_s, out_tri, out_b
