"""Geometry and camera for the peer benchmarks, written independently of vkpipe.

The surfaces are the contract's r(u, v) (docs/scene-format.md):

* sphere  R [cos 2πu sin πv, sin 2πu sin πv, cos πv]
* flag    [u W, v H, D sin(K u + phase)]

sampled on an (M+1) × (N+1) grid (u fastest, seam and pole vertices
duplicated, pole triangles included) into 2·M·N triangles, wound
counter-clockwise seen from the side the normal points to (outward on the
sphere, +z on the flag). Vertices are interleaved float32 position + normal
(24 bytes), indices uint32.
"""
from __future__ import annotations

import math

import numpy as np

VERTEX_BYTES = 24


def grid_indices(m: int, n: int, flip: bool) -> np.ndarray:
    """(6·m·n,) uint32 for the (m+1) × (n+1) grid; ``flip`` reverses the winding."""
    i = np.arange(m, dtype=np.uint32)
    j = np.arange(n, dtype=np.uint32)
    a = (j[:, None] * np.uint32(m + 1) + i[None, :]).ravel()
    b = a + np.uint32(1)
    d = a + np.uint32(m + 1)
    c = d + np.uint32(1)
    # (a, b, c) winds along r_u × r_v.
    tris = np.stack([a, c, b, a, d, c] if flip else [a, b, c, a, c, d], axis=-1)
    return np.ascontiguousarray(tris.reshape(-1))


def _uv(m: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    u = np.linspace(0.0, 1.0, m + 1)
    v = np.linspace(0.0, 1.0, n + 1)
    uu, vv = np.meshgrid(u, v)
    return uu.ravel(), vv.ravel()


def sphere(m: int, n: int, radius: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (V, 6) float32, indices) of the UV sphere. r_u × r_v points inward,
    so the winding is flipped to make the outside front-facing."""
    uu, vv = _uv(m, n)
    a, b = 2.0 * math.pi * uu, math.pi * vv
    unit = np.stack([np.cos(a) * np.sin(b), np.sin(a) * np.sin(b), np.cos(b)], axis=-1)
    vertices = np.empty((uu.size, 6), np.float32)
    vertices[:, 0:3] = radius * unit
    vertices[:, 3:6] = unit            # the outward normal, exact at the poles too
    return vertices, grid_indices(m, n, flip=True)


class Flag:
    """The seed's flag, re-tessellated per phase into a reused vertex array."""

    def __init__(self, m: int = 200, n: int = 100, W: float = 2.0, H: float = 1.2,
                 D: float = 0.1, K: float = 10.0) -> None:
        self.m, self.n, self.W, self.H, self.D, self.K = m, n, W, H, D, K
        uu, vv = _uv(m, n)
        self.u = uu
        self.vertices = np.empty((uu.size, 6), np.float32)
        self.vertices[:, 0] = uu * W
        self.vertices[:, 1] = vv * H
        self.vertices[:, 4] = 0.0
        self.indices = grid_indices(m, n, flip=False)

    def tessellate(self, phase: float) -> np.ndarray:
        """Positions and normals for ``phase`` (vectorized); returns the (V, 6) array."""
        arg = self.K * self.u + phase
        self.vertices[:, 2] = self.D * np.sin(arg)
        # r_u × r_v = [−K D H cos(K u + phase), 0, W H], normalized.
        nx = -self.K * self.D * np.cos(arg)
        inv = 1.0 / np.sqrt(nx * nx + self.W * self.W)
        self.vertices[:, 3] = nx * inv
        self.vertices[:, 5] = self.W * inv
        return self.vertices


# -- camera -----------------------------------------------------------------

def look_at(eye, target, up) -> np.ndarray:
    eye, target, up = (np.asarray(x, np.float64) for x in (eye, target, up))
    f = target - eye
    f /= np.linalg.norm(f)
    s = np.cross(f, up)
    s /= np.linalg.norm(s)
    u = np.cross(s, f)
    view = np.eye(4)
    view[0, :3], view[1, :3], view[2, :3] = s, u, -f
    view[:3, 3] = -view[:3, :3] @ eye
    return view


def perspective(fov_degrees: float, aspect: float, near: float, far: float, *,
                zero_to_one: bool) -> np.ndarray:
    """Right-handed perspective, NDC y up; depth −1..1 (GL) or 0..1 (WebGPU)."""
    f = 1.0 / math.tan(math.radians(fov_degrees) / 2.0)
    p = np.zeros((4, 4))
    p[0, 0], p[1, 1], p[3, 2] = f / aspect, f, -1.0
    if zero_to_one:
        p[2, 2], p[2, 3] = far / (near - far), near * far / (near - far)
    else:
        p[2, 2], p[2, 3] = (far + near) / (near - far), 2.0 * far * near / (near - far)
    return p


def translation(t) -> np.ndarray:
    m = np.eye(4)
    m[:3, 3] = t
    return m
