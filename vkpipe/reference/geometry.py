"""Surfaces of the reference ray caster: model transforms and exact ray
intersections that return EVERY hit along a ray (needed for transparency).

Each shape's exact intersector lives in its own definition
(``Surface.reference_roots`` / ``reference_geometry`` in vkpipe.shapes): a
separate derivation from the rasterizer's path, which never calls it (it
tessellates r(u, v)), so agreement between the two is evidence rather than a
tautology. This module imports nothing from vkpipe's surfaces, transforms,
tessellation or renderer. A world ray o + t d is taken to model space with the
inverse of M = T·R·S without renormalizing, so the ray parameter t is the same
in both spaces; normals go back with the inverse transpose. In model space each
surface is solved on the unit-speed ray q(s) = o' + s d' (s = t |d'|) by a
method that cannot miss a root (vkpipe.shapes.roots). Rays that miss a
surface's bounding sphere are dropped before any root finding.

Accuracy: every root is converged to |Δs| ≤ 1e-15·(1 + |s|) (or bisected to a
bracket that narrow); hit points, normals and (u, v) are then evaluated in
closed form in float64, so the geometry is exact far below 1/255 of a pixel's
colour (tests/test_reference.py measures it).
"""
from __future__ import annotations

from collections.abc import Iterator, Mapping, Set
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ..shapes import SHAPES, Surface
from ..shapes.mesh_reference import mesh_hits
from ..shapes.mobius import mobius_coords  # noqa: F401  (re-exported)
from ..shapes.roots import (  # noqa: F401  (re-exported)
    BISECT_STEPS, NEWTON_STEPS, NEWTON_TOL, ball_span, bracketed_newton, piece_roots,
)

Vec = Sequence[float]


class _Defaults(Mapping):
    """Each surface's parameter defaults, read from the shape registry when asked."""

    def __getitem__(self, name: str) -> dict[str, float]:
        return {key: spec.default for key, spec in SHAPES[name].parameters.items()}

    def __iter__(self) -> Iterator[str]:
        return iter(SHAPES)

    def __len__(self) -> int:
        return len(SHAPES)


class _Closed(Set):
    """The names of the closed surfaces (cull "back" by default), from the registry."""

    def __contains__(self, name: object) -> bool:
        shape = SHAPES.get(name) if isinstance(name, str) else None
        return shape is not None and shape.closed

    def __iter__(self) -> Iterator[str]:
        return (name for name, shape in SHAPES.items() if shape.closed)

    def __len__(self) -> int:
        return sum(1 for _ in self)


SURFACE_DEFAULTS: Mapping[str, dict[str, float]] = _Defaults()
CLOSED: Set[str] = _Closed()        # used by raycast.py's cull defaults


def _normalize(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.divide(v, n, out=np.zeros_like(v, dtype=np.float64), where=n > 0)


# --------------------------------------------------------------------------
# Transforms (own helpers, independent of vkpipe.transforms)

def rotation_matrix(axis: Vec, angle_deg: float) -> np.ndarray:
    """Right-handed rotation by angle_deg about axis (Rodrigues), 3x3."""
    k = np.asarray(axis, float)
    nk = np.linalg.norm(k)
    if not nk > 0:
        raise ValueError("rotation axis must be non-zero")
    k = k / nk
    th = np.radians(angle_deg)
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.cos(th) * np.eye(3) + np.sin(th) * kx + (1.0 - np.cos(th)) * np.outer(k, k)


def _scale3(scale: float | Vec) -> np.ndarray:
    s = np.broadcast_to(np.asarray(scale, float), (3,)).copy()
    if np.any(s == 0) or not np.all(np.isfinite(s)):
        raise ValueError(f"scale must be finite and non-zero, got {s}")
    return s


def model_matrix(scale: float | Vec = 1.0, rotate: tuple[Vec, float] = ((0.0, 1.0, 0.0), 0.0),
                 translate: Vec = (0.0, 0.0, 0.0)) -> np.ndarray:
    """M = T · R · S as a 4x4 matrix (column vectors)."""
    m = np.eye(4)
    m[:3, :3] = rotation_matrix(*rotate) @ np.diag(_scale3(scale))
    m[:3, 3] = np.asarray(translate, float)
    return m


@dataclass(frozen=True)
class Transform:
    """p_world = linear @ p_model + offset, with inverse = linear^-1 in closed form."""
    linear: np.ndarray
    inverse: np.ndarray
    offset: np.ndarray

    @staticmethod
    def from_srt(scale: float | Vec = 1.0, rotate: tuple[Vec, float] = ((0.0, 1.0, 0.0), 0.0),
                 translate: Vec = (0.0, 0.0, 0.0)) -> "Transform":
        s, rot = _scale3(scale), rotation_matrix(*rotate)
        # (R S)^-1 = S^-1 R^T: exact, no general matrix inversion.
        return Transform(rot @ np.diag(s), np.diag(1.0 / s) @ rot.T, np.asarray(translate, float))

    @staticmethod
    def identity() -> "Transform":
        return Transform(np.eye(3), np.eye(3), np.zeros(3))

    def ray_to_model(self, o: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rows o, d in world -> model; d is NOT renormalized (same t)."""
        return (o - self.offset) @ self.inverse.T, d @ self.inverse.T

    def point_to_world(self, q: np.ndarray) -> np.ndarray:
        return q @ self.linear.T + self.offset

    def normal_to_world(self, n: np.ndarray) -> np.ndarray:
        """Unit world normal from a model normal: inverse transpose of M."""
        return _normalize(n @ self.inverse)



def bounding_sphere(surface: "str | Surface", params: dict | None = None) -> tuple[np.ndarray, float]:
    """Model-space (centre, radius) of a sphere that contains the whole surface."""
    return _shape(surface, params).reference_bounding_sphere()


def surface_params(surface: str, params: dict | None) -> dict[str, float]:
    if surface not in SHAPES:
        raise ValueError(f"unknown surface {surface!r}; known: {sorted(SHAPES)}")
    p = SURFACE_DEFAULTS[surface]
    for k, v in (params or {}).items():
        if k not in p:
            raise ValueError(f"{surface} has no parameter {k!r}; known: {sorted(p)}")
        p[k] = float(v)
    return p


def _shape(surface: "str | Surface", params: dict | None) -> Surface:
    if isinstance(surface, Surface):     # a shape instance (a formula, a mesh): as it is
        return surface
    values = surface_params(surface, params)     # checks the name first
    return SHAPES[surface](**values)


@dataclass
class Hits:
    """Every hit of N rays, K slots per ray (slot j of a ray: its j-th hit by t).

    t (N,K) NaN where no hit; p (N,K,3) world points; n (N,K,3) unit world
    oriented normals; uv (N,K,2); front (N,K): n . (eye - p) > 0, where for a
    mesh n is the hit triangle's winding normal, not the interpolated one.
    Unused slots hold NaN (t, p, n, uv) and False (front).
    """
    t: np.ndarray
    p: np.ndarray
    n: np.ndarray
    uv: np.ndarray
    front: np.ndarray

    @property
    def valid(self) -> np.ndarray:
        return np.isfinite(self.t)

    def keep(self, sel: np.ndarray) -> "Hits":
        """The hits where sel (N,K) is True, the others emptied (slots not re-sorted)."""
        sel = sel & self.valid
        nan = np.nan
        return Hits(np.where(sel, self.t, nan), np.where(sel[..., None], self.p, nan),
                    np.where(sel[..., None], self.n, nan), np.where(sel[..., None], self.uv, nan),
                    self.front & sel)


def intersect_surface(surface: "str | Surface", params: dict | None, o: np.ndarray, d: np.ndarray,
                      tmin: np.ndarray, tmax: np.ndarray, transform: Transform | None = None,
                      eye: Vec | None = None) -> Hits:
    """All hits with t in [tmin, tmax] of world rays o + t d (N,3) on a transformed surface.

    `eye` decides front/back (n . (eye - p) > 0); default: each ray's origin.
    ``surface`` is a shape's name (with ``params``) or a shape instance.

    A mesh (a shape that brings its own triangles) is shaded with its interpolated
    normal but faces front or back by its triangle's winding, as the rasterizer culls:
    near a silhouette the two can disagree.
    """
    shape = _shape(surface, params)
    tr = transform or Transform.identity()
    o, d = np.asarray(o, float), np.asarray(d, float)
    tmin, tmax = np.asarray(tmin, float), np.asarray(tmax, float)
    om, dm = tr.ray_to_model(o, d)
    L = np.linalg.norm(dm, axis=1)
    dn = dm / L[:, None]
    # Only rays that cross the bounding sphere within [tmin, tmax] can hit.
    centre, radius = shape.reference_bounding_sphere()
    _, _, _, near = ball_span(om, dn, tmin * L, tmax * L, radius * (1.0 + 1e-9) + 1e-12, centre)
    live = np.nonzero(near)[0]
    s_live, n_live, uv_live, facing_live = _model_hits(shape, om[live], dn[live], tmin[live] * L[live],
                                                      tmax[live] * L[live])
    width = max(1, s_live.shape[1])
    s = np.full((len(o), width), np.nan)
    s[live, :s_live.shape[1]] = s_live
    t = s / L[:, None]
    ok = np.isfinite(t) & (t >= tmin[:, None]) & (t <= tmax[:, None])
    t = np.where(ok, t, np.nan)
    N, K = t.shape
    pw = np.full((N, K, 3), np.nan)
    nw = np.full((N, K, 3), np.nan)
    uv = np.full((N, K, 2), np.nan)
    rows, k = np.nonzero(ok)
    where = np.full(len(o), -1)
    where[live] = np.arange(len(live))
    nw[rows, k] = tr.normal_to_world(n_live[where[rows], k])
    uv[rows, k] = uv_live[where[rows], k]
    pw[rows, k] = o[rows] + t[rows, k, None] * d[rows]
    e = o[rows] if eye is None else np.asarray(eye, float)
    facing = nw[rows, k] if facing_live is None else tr.normal_to_world(facing_live[where[rows], k])
    front = np.zeros((N, K), bool)
    front[rows, k] = np.sum(facing * (e - pw[rows, k]), axis=1) > 0
    return Hits(t, pw, nw, uv, front)


def _model_hits(shape: Surface, o: np.ndarray, d: np.ndarray, smin: np.ndarray, smax: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    """The shape's model-space hits (s, n, uv) and the normals (N, K, 3) that decide front
    and back: a mesh's triangle winding normals, else None (the shading normal n)."""
    if not shape.gridded:       # brings its own triangles: the rasterizer culls them by winding
        return mesh_hits(shape, o, d, smin, smax, face_normals=True)
    return (*shape.reference_hits(o, d, smin, smax), None)
