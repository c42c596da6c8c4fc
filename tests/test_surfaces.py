"""Surfaces and tessellation against independent closed forms."""
from __future__ import annotations

import math

import numpy as np
import pytest

from vkpipe import surfaces
from vkpipe.errors import SceneError
from vkpipe.surfaces import (SURFACE_PARAMS, SURFACES, Cone, Cylinder, Flag, Mesh, Mobius, Plane,
                             Sphere, Surface, Torus, make_surface, tessellate)

ALL = [Sphere(1.3), Torus(1.0, 0.3), Flag(2.0, 1.2, 0.1, 10.0, 0.7), Plane(3.0, 2.0),
       Cylinder(0.8, 2.5), Mobius(1.0, 0.4), Cone(0.9, 1.7), Cone(2.0, 0.5)]
IDS = [s.name for s in ALL[:-1]] + ["cone-flat"]
F32 = 4e-7   # relative float32 precision, a few ulps


def test_every_built_in_shape_is_checked_here():
    """A new shape file needs an instance in ALL (and its closed form below), so that
    every test of this module covers it. The shapes defined by more than parameters have
    their own test files (tests/test_formula_surface.py, tests/test_mesh_files.py)."""
    assert [name for name in SURFACES if name not in ("formula", "mesh")] == list(dict.fromkeys(s.name for s in ALL))


def on_surface_residual(s: Surface, p: np.ndarray) -> np.ndarray:
    """Independent implicit/closed form of each surface: 0 on the surface."""
    x, y, z = p[:, 0].astype(float), p[:, 1].astype(float), p[:, 2].astype(float)
    if isinstance(s, Sphere):
        return np.sqrt(x * x + y * y + z * z) - s.radius
    if isinstance(s, Torus):
        return (np.sqrt(x * x + y * y) - s.R) ** 2 + z * z - s.r ** 2
    if isinstance(s, Cylinder):
        return np.sqrt(x * x + y * y) - s.radius
    if isinstance(s, Flag):
        return z - s.D * np.sin(s.K * x / s.W + s.phase)
    if isinstance(s, Plane):
        return y
    if isinstance(s, Cone):
        # Radius R at the base z = −h/2 shrinking linearly to 0 at the apex z = +h/2.
        return np.sqrt(x * x + y * y) - s.radius * (0.5 - z / s.height)
    raise AssertionError(s)


def mobius_formula(u, v, R, w):
    s = (v - 0.5) * w
    return np.stack([(R + s * np.cos(np.pi * u)) * np.cos(2 * np.pi * u),
                     (R + s * np.cos(np.pi * u)) * np.sin(2 * np.pi * u),
                     s * np.sin(np.pi * u)], axis=-1)


@pytest.mark.parametrize("s", ALL, ids=IDS)
def test_vertices_on_surface(s):
    mesh = tessellate(s, 48, 24)
    p = mesh.positions
    assert p.dtype == np.float32 and p.shape == (49 * 25, 3)
    size = s.bounding_sphere()[1]
    if isinstance(s, Mobius):
        exact = mobius_formula(mesh.uvs[:, 0].astype(float), mesh.uvs[:, 1].astype(float),
                               s.radius, s.width)
        np.testing.assert_allclose(p, exact, atol=F32 * size * 4)
    else:
        assert np.max(np.abs(on_surface_residual(s, p))) < F32 * size * 4
    # Plane and cylinder extents, independent of the formula in the module.
    if isinstance(s, Plane):
        assert p[:, 0].min() == pytest.approx(-1.5) and p[:, 0].max() == pytest.approx(1.5)
        assert p[:, 2].min() == pytest.approx(-1.0) and p[:, 2].max() == pytest.approx(1.0)
    if isinstance(s, Cylinder):
        assert p[:, 2].min() == pytest.approx(-1.25) and p[:, 2].max() == pytest.approx(1.25)
    if isinstance(s, Cone):
        h = s.height
        assert p[:, 2].min() == pytest.approx(-h / 2) and p[:, 2].max() == pytest.approx(h / 2)
        apex = mesh.uvs[:, 1] == 1.0
        np.testing.assert_allclose(p[apex], np.tile([0, 0, h / 2], (apex.sum(), 1)), atol=1e-7)


@pytest.mark.parametrize("s", ALL, ids=IDS)
def test_vertices_inside_bounding_sphere(s):
    centre, radius = s.bounding_sphere()
    p = tessellate(s, 200, 100).positions.astype(float)
    d = np.linalg.norm(p - centre, axis=1)
    assert d.max() <= radius * (1 + 1e-6)
    assert d.max() >= radius * 0.9     # and reasonably tight


def test_uvs_and_layout():
    mesh = tessellate(Torus(), 4, 3)
    assert mesh.uvs.dtype == np.float32
    # Vertex k = j·(M+1) + i at (i/M, j/N).
    np.testing.assert_allclose(mesh.uvs[0], [0, 0])
    np.testing.assert_allclose(mesh.uvs[1], [0.25, 0])
    np.testing.assert_allclose(mesh.uvs[5], [0, 1 / 3])
    np.testing.assert_allclose(mesh.uvs[-1], [1, 1])
    inter = mesh.interleaved()
    assert inter.dtype == np.float32 and inter.shape == (20, 8) and inter.strides == (32, 4)
    np.testing.assert_array_equal(inter[:, 0:3], mesh.positions)
    np.testing.assert_array_equal(inter[:, 3:6], mesh.normals)
    np.testing.assert_array_equal(inter[:, 6:8], mesh.uvs)
    assert mesh.indices.dtype == np.uint32 and mesh.indices.ndim == 1
    assert mesh.indices.max() == 19 and mesh.indices.min() == 0


@pytest.mark.parametrize("m,n", [(1, 1), (3, 2), (64, 32), (7, 5)])
def test_triangle_count(m, n):
    for s in ALL:
        mesh = tessellate(s, m, n)
        assert mesh.triangle_count == 2 * m * n
        assert mesh.indices.shape == (6 * m * n,)
        assert (mesh.m, mesh.n) == (m, n)
    assert tessellate(Sphere(), 64, 32).triangle_count == 4096   # W1


@pytest.mark.parametrize("s", ALL, ids=IDS)
def test_normals_unit_finite(s):
    mesh = tessellate(s, 64, 32)
    assert np.all(np.isfinite(mesh.normals))
    np.testing.assert_allclose(np.linalg.norm(mesh.normals, axis=1), 1.0, atol=1e-6)
    # Exact edges of the square, where degeneracies live.
    u, v = np.meshgrid([0.0, 0.5, 1.0], [0.0, 1e-9, 0.5, 1.0 - 1e-9, 1.0])
    n = s.normal(u, v)
    assert n.shape == (5, 3, 3)
    assert np.all(np.isfinite(n))
    np.testing.assert_allclose(np.linalg.norm(n, axis=-1), 1.0, atol=1e-9)


def test_outward_normals_closed_forms():
    s = Sphere(1.3)
    mesh = tessellate(s, 32, 16)
    np.testing.assert_allclose(mesh.normals, mesh.positions / 1.3, atol=1e-6)
    # Poles exactly.
    np.testing.assert_allclose(s.normal(0.3, 0.0), [0, 0, 1], atol=1e-15)
    np.testing.assert_allclose(s.normal(0.7, 1.0), [0, 0, -1], atol=1e-15)

    t = Torus(1.0, 0.3)
    mesh = tessellate(t, 32, 16)
    p = mesh.positions.astype(float)
    ring = p.copy()
    ring[:, 2] = 0
    ring *= 1.0 / np.linalg.norm(ring, axis=1, keepdims=True)
    np.testing.assert_allclose(mesh.normals, (p - ring) / 0.3, atol=1e-5)

    c = Cylinder(0.8, 2.5)
    mesh = tessellate(c, 32, 4)
    expected = mesh.positions.astype(float) / 0.8
    expected[:, 2] = 0
    np.testing.assert_allclose(mesh.normals, expected, atol=1e-6)

    np.testing.assert_allclose(tessellate(Plane(), 3, 3).normals, np.tile([0, 1, 0], (16, 1)))
    # Flag: normalize([−KD cos(Ku + phase), 0, W]) by hand at u = 0, phase 0: [−1, 0, 2]/√5.
    np.testing.assert_allclose(Flag().normal(0.0, 0.3), np.array([-1, 0, 2]) / math.sqrt(5))


@pytest.mark.parametrize("m,n", [(3, 1), (3, 2), (7, 1), (64, 32), (1000, 3)])
def test_cone_normals_closed_form_and_finite_at_the_apex(m, n):
    s = Cone(0.9, 1.7)
    mesh = tessellate(s, m, n)
    assert np.all(np.isfinite(mesh.normals)) and np.all(np.isfinite(mesh.positions))
    # n = [h cos 2πu, h sin 2πu, R] / √(h² + R²) along each generator, apex included:
    # the limit along the generator, not NaN.
    a = 2 * np.pi * mesh.uvs[:, 0].astype(float)
    expected = np.stack([1.7 * np.cos(a), 1.7 * np.sin(a), np.full_like(a, 0.9)], axis=1) / math.hypot(1.7, 0.9)
    np.testing.assert_allclose(mesh.normals, expected, atol=1e-6)
    apex = mesh.uvs[:, 1] == 1.0
    assert apex.sum() == m + 1
    # Hand value: u = 0 is the generator in the xz plane, tilted up by atan(R/h).
    np.testing.assert_allclose(s.normal(0.0, 1.0), [1.7 / math.hypot(1.7, 0.9), 0, 0.9 / math.hypot(1.7, 0.9)],
                               atol=1e-15)
    # The generic cross product vanishes at the apex; its limit fallback agrees.
    u = np.linspace(0, 1, 9)
    assert not np.any(np.linalg.norm(np.cross(*s.derivatives(u, 1.0)), axis=-1))
    np.testing.assert_allclose(Surface.normal(s, u, 1.0), s.normal(u, 1.0), atol=1e-9)


def test_cone_bounding_sphere_is_the_circumsphere():
    # Tall cone: centre on the axis at z = −R²/(2h), through the base circle and the apex.
    centre, radius = Cone(1.0, 2.0).bounding_sphere()
    np.testing.assert_allclose(centre, [0, 0, -0.25])
    assert radius == pytest.approx(1.25)
    # Flat cone (R ≥ h): the base circle's own sphere already holds the apex.
    centre, radius = Cone(2.0, 0.5).bounding_sphere()
    np.testing.assert_allclose(centre, [0, 0, -0.25])
    assert radius == pytest.approx(2.0)


def test_generic_limit_normal_at_poles():
    # The base class's cross-product path (with its limit fallback), not the
    # sphere's analytic override, must also give the outward pole normal.
    s = Sphere(2.0)
    u = np.linspace(0, 1, 9)
    north = Surface.normal(s, u, 0.0)
    south = Surface.normal(s, u, 1.0)
    np.testing.assert_allclose(north, np.tile([0, 0, 1], (9, 1)), atol=1e-5)
    np.testing.assert_allclose(south, np.tile([0, 0, -1], (9, 1)), atol=1e-5)
    mid = Surface.normal(s, u, 0.4)
    np.testing.assert_allclose(mid, s.position(u, 0.4) / 2.0, atol=1e-12)


def test_orientation_signs():
    assert (Sphere.orientation, Torus.orientation, Flag.orientation,
            Plane.orientation, Cylinder.orientation) == (-1, 1, 1, 1, 1)
    for s in ALL:
        ru, rv = s.derivatives(0.3, 0.4)
        c = s.orientation * np.cross(ru, rv)
        np.testing.assert_allclose(s.normal(0.3, 0.4), c / np.linalg.norm(c), atol=1e-12)


def _fd_grid():
    # Interior points (central differences need room on both sides).
    u, v = np.meshgrid(np.linspace(0.05, 0.95, 9), np.linspace(0.05, 0.95, 7))
    return u, v


@pytest.mark.parametrize("s", ALL, ids=IDS)
def test_first_derivatives_finite_difference(s):
    u, v = _fd_grid()
    h = 1e-6
    ru, rv = s.derivatives(u, v)
    fu = (s.position(u + h, v) - s.position(u - h, v)) / (2 * h)
    fv = (s.position(u, v + h) - s.position(u, v - h)) / (2 * h)
    scale = 1 + np.max(np.abs(ru))
    np.testing.assert_allclose(ru, fu, atol=1e-6 * scale)
    np.testing.assert_allclose(rv, fv, atol=1e-6 * scale)


@pytest.mark.parametrize("s", ALL, ids=IDS)
def test_second_derivatives_finite_difference(s):
    u, v = _fd_grid()
    h = 1e-4
    ruu, ruv, rvv = s.second_derivatives(u, v)
    p = s.position
    fuu = (p(u + h, v) - 2 * p(u, v) + p(u - h, v)) / h ** 2
    fvv = (p(u, v + h) - 2 * p(u, v) + p(u, v - h)) / h ** 2
    fuv = (p(u + h, v + h) - p(u + h, v - h) - p(u - h, v + h) + p(u - h, v - h)) / (4 * h * h)
    scale = 1 + np.max(np.abs(ruu))
    for analytic, fd in ((ruu, fuu), (ruv, fuv), (rvv, fvv)):
        np.testing.assert_allclose(analytic, fd, atol=2e-5 * scale)
    # And consistent with the analytic first derivatives.
    ru_p, rv_p = s.derivatives(u + h, v)
    ru_m, rv_m = s.derivatives(u - h, v)
    np.testing.assert_allclose(ruu, (ru_p - ru_m) / (2 * h), atol=1e-6 * scale)
    np.testing.assert_allclose(ruv, (rv_p - rv_m) / (2 * h), atol=1e-6 * scale)


@pytest.mark.parametrize("s", ALL, ids=IDS)
def test_normals_perpendicular_to_fd_tangents(s):
    u, v = np.meshgrid(np.linspace(0.0, 1.0, 11), np.linspace(0.0, 1.0, 11))
    u, v = u.ravel(), v.ravel()
    h = 1e-6
    uc, vc = np.clip(u, h, 1 - h), np.clip(v, h, 1 - h)   # one-sided room at the edges
    tu = s.position(uc + h, vc) - s.position(uc - h, vc)
    tv = s.position(uc, vc + h) - s.position(uc, vc - h)
    n = s.normal(uc, vc)
    for t in (tu, tv):
        length = np.linalg.norm(t, axis=1)
        ok = length > 1e-9      # the sphere's r_u vanishes at the poles
        cos = np.abs(np.sum(n * t, axis=1))[ok] / length[ok]
        assert cos.max() < 1e-5


def face_normals(mesh: Mesh) -> tuple[np.ndarray, np.ndarray]:
    tri = mesh.indices.reshape(-1, 3).astype(np.int64)
    p = mesh.positions.astype(np.float64)
    fn = np.cross(p[tri[:, 1]] - p[tri[:, 0]], p[tri[:, 2]] - p[tri[:, 0]])
    return tri, fn


@pytest.mark.parametrize("s", ALL, ids=IDS)
@pytest.mark.parametrize("m,n", [(3, 2), (16, 8), (64, 32)])
def test_consistent_winding(s, m, n):
    mesh = tessellate(s, m, n)
    tri, fn = face_normals(mesh)
    area2 = np.linalg.norm(fn, axis=1)
    good = area2 > 1e-9 * area2.max()
    vn = mesh.normals[tri].astype(np.float64).mean(axis=1)
    dots = np.sum(fn * vn, axis=1)[good]
    assert np.all(dots > 0), f"{np.sum(dots <= 0)} of {good.sum()} triangles wound backwards"
    if isinstance(s, Sphere):
        # Exactly the pole triangles are degenerate: M at each pole.
        assert np.sum(~good) == 2 * m


def signed_volume(mesh: Mesh) -> float:
    tri = mesh.indices.reshape(-1, 3).astype(np.int64)
    p = mesh.positions.astype(np.float64)
    return float(np.sum(np.einsum("ij,ij->i", p[tri[:, 0]],
                                  np.cross(p[tri[:, 1]], p[tri[:, 2]]))) / 6.0)


def test_closed_surfaces_enclose_their_volume():
    r = 1.3
    assert signed_volume(tessellate(Sphere(r), 256, 128)) == pytest.approx(4 / 3 * math.pi * r ** 3,
                                                                        rel=1e-3)
    big, small = 1.0, 0.3
    assert signed_volume(tessellate(Torus(big, small), 256, 128)) == pytest.approx(
        2 * math.pi ** 2 * big * small ** 2, rel=1e-3)
    # Coarse meshes are inscribed: positive but smaller.
    coarse = signed_volume(tessellate(Sphere(r), 8, 4))
    assert 0 < coarse < 4 / 3 * math.pi * r ** 3


def test_mobius_seam_and_formula():
    s = Mobius(1.0, 0.4)
    v = np.linspace(0, 1, 7)
    # The band's half twist: the edge u = 1 is the edge u = 0 read backwards,
    # with the normal flipped (not orientable).
    np.testing.assert_allclose(s.position(1.0, v), s.position(0.0, 1 - v), atol=1e-12)
    np.testing.assert_allclose(s.normal(1.0, v), -s.normal(0.0, 1 - v), atol=1e-12)
    # Hand values: u = 0 is the segment from (0.8, 0, 0) to (1.2, 0, 0);
    # u = ½ is vertical at (−1, 0, z), z from −0.2 to 0.2.
    np.testing.assert_allclose(s.position(0.0, 0.0), [0.8, 0, 0], atol=1e-15)
    np.testing.assert_allclose(s.position(0.0, 1.0), [1.2, 0, 0], atol=1e-15)
    np.testing.assert_allclose(s.position(0.5, 0.0), [-1, 0, -0.2], atol=1e-15)
    np.testing.assert_allclose(s.position(0.5, 1.0), [-1, 0, 0.2], atol=1e-15)


def test_make_surface_names_params_defaults():
    assert set(SURFACES) - {"formula", "mesh"} == {"sphere", "torus", "flag", "plane", "cylinder", "mobius",
                                                   "cone"}
    assert "formula" in SURFACES and dict(SURFACE_PARAMS["formula"]) == {}
    assert dict(SURFACE_PARAMS["torus"]) == {"R": 1.0, "r": 0.3}
    assert dict(SURFACE_PARAMS["flag"]) == {"W": 2.0, "H": 1.2, "D": 0.1, "K": 10.0, "phase": 0.0}
    assert dict(SURFACE_PARAMS["sphere"]) == {"radius": 1.0}
    assert dict(SURFACE_PARAMS["plane"]) == {"width": 2.0, "height": 2.0}
    assert dict(SURFACE_PARAMS["cylinder"]) == {"radius": 1.0, "height": 2.0}
    assert dict(SURFACE_PARAMS["mobius"]) == {"radius": 1.0, "width": 0.4}
    assert dict(SURFACE_PARAMS["cone"]) == {"radius": 1.0, "height": 2.0}
    assert not make_surface("cone", {}).closed
    t = make_surface("torus", {"r": 0.5})
    assert isinstance(t, Torus) and (t.R, t.r) == (1.0, 0.5) and t.closed
    f = make_surface("flag", {"D": -0.2, "phase": -1.0, "K": 0})
    assert (f.D, f.phase, f.K) == (-0.2, -1.0, 0.0) and not f.closed
    assert make_surface("sphere", {}).params == {"radius": 1.0}


@pytest.mark.parametrize("name,params,fragment", [
    ("sphre", {}, "did you mean 'sphere'"),
    ("sphere", {"radus": 1}, "did you mean 'radius'"),
    ("sphere", {"radius": -1}, "must be > 0"),
    ("torus", {"r": 0}, "must be > 0"),
    ("sphere", {"radius": float("nan")}, "finite"),
    ("plane", {"width": float("inf")}, "finite"),
    ("sphere", {"radius": "1"}, "number"),
    ("sphere", {"radius": True}, "number"),
])
def test_make_surface_errors(name, params, fragment):
    with pytest.raises(SceneError, match=fragment):
        make_surface(name, params)


def test_index_topology_is_cached_and_read_only():
    a = tessellate(Flag(phase=0.0), 20, 10)
    b = tessellate(Flag(phase=0.5), 20, 10)
    assert a.indices is b.indices
    assert not a.indices.flags.writeable


def test_tessellate_rejects_empty_grid():
    with pytest.raises(ValueError):
        tessellate(Sphere(), 0, 4)


def test_grid_caches_are_bounded_by_bytes():
    # A grid above the bound is made but not kept; small ones are kept and reused.
    surfaces.grid_indices.cache_clear()
    big = 1500     # 1500 x 1500 quads: 54 MB of indices, over the bound
    first = surfaces.grid_indices(big, big, False)
    assert first.nbytes > surfaces.GRID_CACHE_BYTES
    assert surfaces.grid_indices.cache_bytes() == 0
    assert surfaces.grid_indices(big, big, False) is not first
    small = surfaces.grid_indices(8, 4, False)
    assert surfaces.grid_indices(8, 4, False) is small
    assert surfaces.grid_indices.cache_bytes() == small.nbytes
    # Filling past the bound evicts the oldest entries, never holding more than the bound.
    for m in range(200, 400, 10):
        surfaces.grid_indices(m, m, True)
        assert surfaces.grid_indices.cache_bytes() <= surfaces.GRID_CACHE_BYTES
    assert surfaces.grid_indices(8, 4, False) is not small
