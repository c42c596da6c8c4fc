"""Automatic tessellation: counts, measured screen-space chord error, frustum, clamping."""
from __future__ import annotations

import math

import numpy as np
import pytest

from vkpipe.shapes import SHAPES
from vkpipe.surfaces import Cylinder, Flag, Mobius, Plane, Sphere, Surface, Torus, tessellate
from vkpipe.tessellation import (TessellationChoice, choose_tessellation,
                                 chord_error_coefficients, error_bound_px, screen_error_coefficients)
from vkpipe.transforms import look_at, model_matrix, normal_matrix, translation

FOV, H, NEAR, FAR = 40.0, 1024, 1.0, 20.0
BIG = 1 << 25
VIEW = look_at([0, 0, 4], [0, 0, 0], [0, 1, 0])
FOCAL = (H / 2) / math.tan(math.radians(FOV / 2))   # pixels per unit at depth 1
# The measured chord error may exceed the (leading-order) bound by this much.
MEASURED_FACTOR = 1.1


def choose(surface: Surface, model=None, view=VIEW, tol=0.5, max_vertices=BIG, **kw):
    model = np.eye(4) if model is None else model
    return choose_tessellation(surface, model, view, FOV, H, NEAR, FAR, tol,
                               max_vertices=max_vertices, **kw)


def vertices(c: TessellationChoice) -> int:
    return (c.m + 1) * (c.n + 1)


def test_pixels_per_unit_and_sphere_coefficients():
    c = choose(Sphere())
    # The largest screen scale G, checked by finite differences: how far a point's
    # image moves when it moves along its normal, on a dense grid over the sphere.
    u, v = (g.ravel() for g in np.meshgrid(np.linspace(0, 1, 721), np.linspace(0, 1, 361)))
    pts = Sphere().position(u, v)
    eps = 1e-7
    g_fd = np.linalg.norm(project(pts * (1 + eps)) - project(pts), axis=1) / eps
    assert c.pixels_per_unit == pytest.approx(g_fd.max(), rel=2e-3)
    # ... which lies between the scale at the silhouette depth (3.75) and at the nearest point (3).
    assert FOCAL / 3.75 < c.pixels_per_unit < FOCAL / 3.0
    assert c.reason == "auto"
    # Normal components by hand: |n·r_uu| ≤ 4π²R (equator), n·r_uv = 0, |n·r_vv| = π²R.
    a, b, cc = chord_error_coefficients(Sphere(1.5), np.eye(4))
    assert a == pytest.approx(4 * math.pi ** 2 * 1.5, rel=1e-6)
    assert b == pytest.approx(0.0, abs=1e-9)
    assert cc == pytest.approx(math.pi ** 2 * 1.5, rel=1e-6)
    # World space: uniform scale 2 doubles them, translation and rotation do not matter.
    m = model_matrix(2.0, [1, 1, 0], 33, [5, 6, 7])
    a2, _, c2 = chord_error_coefficients(Sphere(1.5), m)
    assert (a2, c2) == pytest.approx((2 * a, 2 * cc), rel=1e-6)
    # Cylinder: only the circle bends, 4π²R.
    assert chord_error_coefficients(Cylinder(0.5, 3), np.eye(4)) == pytest.approx(
        (4 * math.pi ** 2 * 0.5, 0.0, 0.0), abs=1e-9)
    # Screen coefficients: the world ones times G, at most G_max.
    (sa, sb, sc), g = screen_error_coefficients(Sphere(), np.eye(4), VIEW, FOV, H, NEAR, FAR)
    assert g == c.pixels_per_unit
    wa, _, wc = chord_error_coefficients(Sphere(), np.eye(4))
    assert 0.9 * wa * g <= sa <= wa * g and 0.9 * wc * g <= sc <= wc * g and sb < 1e-6 * sa


def test_object_through_near_plane_is_sized_by_what_is_drawn():
    # The eye 0.2 from the surface: nothing nearer than the near plane is drawn, so
    # G is at most f/near times the off-axis factor, and the count stays moderate.
    # The magnification is clamped at the frustum's corner (tan of the half angles).
    corner = math.hypot(1.0, math.hypot(1.0, 1.0) * math.tan(math.radians(FOV / 2)))
    c = choose(Sphere(), view=look_at([0, 0, 1.2], [0, 0, 0], [0, 1, 0]), aspect=1.0)
    assert c.pixels_per_unit <= FOCAL / NEAR * corner
    assert c.reason == "auto" and 2 * c.m * c.n < 200_000
    assert c.estimated_error_px <= 0.5
    # The eye inside the sphere: the same, for the far wall.
    inside = choose(Sphere(2.0), view=look_at([0, 0, 0.5], [0, 0, -1], [0, 1, 0]), aspect=1.0)
    assert inside.reason == "auto" and inside.pixels_per_unit <= FOCAL / NEAR * corner


def test_deviation_along_the_view_ray_costs_nothing():
    # A wavy flag seen face-on (its waves along the view ray) needs fewer segments
    # than the same flag seen at a grazing angle (waves across the view).
    flag = Flag(W=2.0, H=1.2, D=0.1, K=10.0)
    centred = translation([-1.0, -0.6, 0.0])
    face_on = choose(flag, model=centred, view=look_at([0, 0, 3], [0, 0, 0], [0, 1, 0]))
    grazing = choose(flag, model=centred, view=look_at([2.9, 0, 0.75], [0, 0, 0], [0, 1, 0]))
    assert face_on.m < grazing.m
    # Off the optical axis the screen magnification 1/cos grows the count.
    on_axis = choose(Sphere(0.5), model=translation([0, 0, -4]))
    off_axis = choose(Sphere(0.5), model=translation([0, 2.6, -4]))
    assert vertices(off_axis) > vertices(on_axis)


def test_sagitta_sanity_unit_sphere():
    c = choose(Sphere(), tol=0.5)
    d, r = 4.0, 1.0
    f = 1 / math.tan(math.radians(FOV / 2))
    r_px = (H / 2) * f * r / math.sqrt(d * d - r * r)     # projected radius, ≈ 363 px
    sagitta_segments = math.pi * math.sqrt(r_px / (2 * 0.5))
    assert sagitta_segments / 2 <= c.m <= 2 * sagitta_segments
    assert c.estimated_error_px <= 0.5


@pytest.mark.parametrize("surface", [Sphere(), Torus(), Flag(), Cylinder(), Mobius()],
                         ids=lambda s: s.name)
def test_counts_grow_as_tolerance_shrinks(surface):
    tols = [4.0, 2.0, 1.0, 0.5, 0.25, 0.1]
    counts = [vertices(choose(surface, tol=t)) for t in tols]
    assert all(b >= a for a, b in zip(counts, counts[1:])), counts
    assert counts[-1] > 3 * counts[0]
    for t in tols:
        assert choose(surface, tol=t).estimated_error_px <= t


def test_counts_grow_as_object_comes_nearer():
    counts = [vertices(choose(Sphere(), model=translation([0, 0, -z]))) for z in (15, 8, 4, 1, 0)]
    assert all(b > a for a, b in zip(counts, counts[1:])), counts


def test_small_distant_object_gets_few_triangles():
    c = choose(Sphere(0.05), model=translation([0, 0, -14]))
    assert 2 * c.m * c.n <= 200
    assert (c.m, c.n) >= (3, 2)
    # A flat plane needs nothing beyond one quad, however close.
    assert (choose(Plane()).m, choose(Plane()).n) == (1, 1)


def test_choice_is_minimal_for_its_bound():
    c = choose(Torus(), tol=0.5)
    coeffs, _ = screen_error_coefficients(Torus(), np.eye(4), VIEW, FOV, H, NEAR, FAR)
    m = np.arange(3, 2 * c.m + 1)[:, None]
    n = np.arange(3, 2 * c.n + 1)[None, :]
    feasible = error_bound_px(coeffs, m, n, 1.0) <= 0.5
    cost = (m + 1) * (n + 1)
    assert cost[feasible].min() == vertices(c)


def project(points: np.ndarray, view=VIEW) -> np.ndarray:
    """Screen position in pixels (relative to the centre) of world points."""
    q = points @ view[:3, :3].T + view[:3, 3]
    return FOCAL * q[:, :2] / -q[:, 2:3]


def measured_chord_error_px(surface: Surface, model: np.ndarray, c: TessellationChoice,
                            view=VIEW) -> float:
    """How far the flat triangles sit from the surface on screen, in pixels.

    Sampled at each triangle's edge midpoints and centroid: the deviation of the
    flat point from the surface point with the same (u, v), taken along the
    world normal there (exact to second order), and both projected exactly.
    """
    mesh = tessellate(surface, c.m, c.n)
    lin, t = model[:3, :3], model[:3, 3]
    p = mesh.positions.astype(np.float64) @ lin.T + t
    uv = mesh.uvs.astype(np.float64)
    tri = mesh.indices.reshape(-1, 3).astype(np.int64)
    worst = 0.0
    for w in ([.5, .5, 0], [0, .5, .5], [.5, 0, .5], [1 / 3, 1 / 3, 1 / 3]):
        w = np.array(w)
        flat = np.einsum("k,tkj->tj", w, p[tri])
        uvs = np.einsum("k,tkj->tj", w, uv[tri])
        surf = surface.position(uvs[:, 0], uvs[:, 1]) @ lin.T + t
        nrm = surface.normal(uvs[:, 0], uvs[:, 1]) @ normal_matrix(model).T
        nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
        off = np.sum((flat - surf) * nrm, axis=1)[:, None] * nrm
        q = surf @ view[:3, :3].T + view[:3, 3]
        drawn = (-q[:, 2] >= NEAR) & (-q[:, 2] <= FAR)
        moved = np.linalg.norm(project(surf + off, view) - project(surf, view), axis=1)
        worst = max(worst, float(np.max(moved[drawn])))
    return worst


CASES = [
    (Sphere(), np.eye(4)),
    (Sphere(), model_matrix([1.5, 0.6, 0.9], [1, 2, 0], 40, [0.2, 0, 0])),   # ellipsoid
    (Torus(1.0, 0.3), model_matrix(1.0, [1, 0, 0], 60, [0, 0, 0])),
    (Flag(), translation([-1, -0.6, 0])),
    (Cylinder(0.7, 1.5), model_matrix([1, 1, 1], [1, 0, 0], 90, [0, 0, 0])),
    (Mobius(), np.eye(4)),
]


@pytest.mark.parametrize("surface,model", CASES, ids=["sphere", "ellipsoid", "torus", "flag",
                                                      "cylinder", "mobius"])
@pytest.mark.parametrize("tol", [2.0, 0.5])
def test_measured_chord_error_within_tolerance(surface, model, tol):
    c = choose(surface, model=model, tol=tol)
    assert c.reason == "auto"
    measured = measured_chord_error_px(surface, model, c)
    assert measured <= MEASURED_FACTOR * tol, (c, measured)
    # ... and the bound is not wastefully loose on the curved closed surfaces.
    if surface.closed:
        assert measured >= 0.5 * tol, (c, measured)


def test_sphere_exact_distance_within_tolerance():
    # Independent of the normal-projection measure: the exact radial deviation of
    # the chord midpoints from the sphere, both ends projected to the screen.
    c = choose(Sphere(), tol=0.5)
    mesh = tessellate(Sphere(), c.m, c.n)
    p = mesh.positions.astype(np.float64)
    tri = mesh.indices.reshape(-1, 3)
    mids = [(p[tri[:, i]] + p[tri[:, j]]) / 2 for i, j in ((0, 1), (1, 2), (2, 0))]
    mids.append(p[tri].mean(axis=1))
    err = 0.0
    for q in mids:
        q = q[np.linalg.norm(q, axis=1) > 1e-9]
        on_sphere = q / np.linalg.norm(q, axis=1, keepdims=True)
        err = max(err, float(np.max(np.linalg.norm(project(q) - project(on_sphere), axis=1))))
    assert 0.25 < err <= MEASURED_FACTOR * 0.5


@pytest.mark.parametrize("where", [
    [0, 0, 6],        # behind the camera (eye at z = 4)
    [0, 0, 4.5],      # behind, within a radius of the eye plane but not the near plane
    [0, 0, -40],      # beyond far
    [0, 30, -6],      # above the top plane
    [0, -30, -6],     # below the bottom plane
])
def test_outside_frustum_gets_minimum(where):
    s = Sphere(1.0)
    c = choose(s, model=translation(where))
    assert (c.m, c.n, c.reason) == (3, 2, "outside frustum")
    assert c.pixels_per_unit == 0.0 and c.estimated_error_px == 0.0
    t = choose(Torus(), model=translation(where))
    assert (t.m, t.n, t.reason) == (3, 3, "outside frustum")
    f = choose(Flag(), model=translation(where))
    assert (f.m, f.n, f.reason) == (1, 1, "outside frustum")


# The gridded shapes made from their parameters alone (a formula needs its
# expressions, a mesh its arrays: tests/test_formula_surface.py, test_mesh_render.py).
PARAMETER_SHAPES = [name for name, cls in SHAPES.items() if cls.gridded and not cls.object_keys]


@pytest.mark.parametrize("name", PARAMETER_SHAPES)
def test_every_shape_gets_its_own_minimum_grid(name):
    """Outside the view, and at the tightest cap, the grid is the shape's declared min_grid."""
    shape = SHAPES[name]()
    low_m, low_n = shape.min_grid
    far_away = choose(shape, model=translation([0, 0, 6]))
    assert (far_away.m, far_away.n, far_away.reason) == (low_m, low_n, "outside frustum")
    tight = choose(shape, tol=1e-3, max_vertices=(low_m + 1) * (low_n + 1))
    assert (tight.m, tight.n) == (low_m, low_n)
    with pytest.raises(ValueError, match=f"minimum {low_m} x {low_n} grid of a {name}"):
        choose(shape, max_vertices=(low_m + 1) * (low_n + 1) - 1)


def test_side_planes_need_aspect():
    model = translation([30, 0, -6])
    assert choose(Sphere(), model=model, aspect=1.5).reason == "outside frustum"
    assert choose(Sphere(), model=model).reason == "auto"     # no aspect: left/right untested
    # Straddling a plane or the far plane is still drawn.
    assert choose(Sphere(), model=translation([0, 2.5, -6])).reason == "auto"
    assert choose(Sphere(), model=translation([0, 0, -16.5])).reason == "auto"


def test_clamping():
    free = choose(Sphere(), tol=0.1)
    assert vertices(free) > 5000
    c = choose(Sphere(), tol=0.1, max_vertices=5000)
    assert c.reason == "clamped"
    assert vertices(c) <= 5000
    assert vertices(c) > 4000          # uses the budget
    assert c.estimated_error_px > 0.1
    assert c.estimated_error_px == pytest.approx(
        error_bound_px(screen_error_coefficients(Sphere(), np.eye(4), VIEW, FOV, H, NEAR, FAR)[0],
                       c.m, c.n, 1.0))
    # Tight cap: still at least the minimum grid.
    tiny = choose(Sphere(), tol=0.1, max_vertices=12)
    assert (tiny.m, tiny.n, tiny.reason) == (3, 2, "clamped")
    with pytest.raises(ValueError):
        choose(Sphere(), tol=0.1, max_vertices=11)


def test_bad_tolerance():
    with pytest.raises(ValueError):
        choose(Sphere(), tol=0.0)
