"""The exact reference of formula surfaces (vkpipe/shapes/formula_reference.py): Newton on
(u, v, s) seeded from a fine tessellation.

Checked against what does not use it: the built-ins' own closed-form intersectors (the
sphere's quadratic, the torus's quartic, the flag's monotone pieces, the plane, the
cylinder) with the built-ins written as formulas; rays built through known points of
surfaces no built-in covers (Enneper's surface, a seashell), grazing ones included; a much
finer seed tessellation; and reference images of whole scenes.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from vkpipe.reference import render_reference
from vkpipe.reference.render import to_uint8
from vkpipe.scene import parse_scene
from vkpipe.shapes.formula import FormulaSurface
from vkpipe.shapes import formula_cells
from vkpipe.shapes.formula_reference import formula_hits
from vkpipe.surfaces import make_surface

from formula_forms import equivalent

# The built-ins and their formula forms (tests/formula_forms.py): built-in params, r,
# constants, closed.
EQUIVALENT = {name: equivalent(name, params) for name, params in {
    "sphere": {"radius": 1.2}, "torus": {"R": 1.0, "r": 0.4},
    "flag": {"W": 2.0, "H": 1.2, "D": 0.2, "K": 12.0, "phase": 0.3},
    "plane": {"width": 2.5, "height": 1.5}, "cylinder": {"radius": 0.7, "height": 1.8}}.items()}
# Which of u, v wrap around (a hit on the seam may come as 0 or as 1).
PERIODIC = {"sphere": (True, False), "torus": (True, True), "flag": (False, False),
            "plane": (False, False), "cylinder": (True, False)}
# Surfaces no built-in covers. Enneper's minimal surface in polar form (no self-intersection
# for radius < √3; degenerate at the centre); a seashell (three turns of a growing tube,
# collapsing to a point at u = 0).
ENNEPER = FormulaSurface(["a * v * cos(tau * u) - (a * v) ** 3 / 3 * cos(3 * tau * u)",
                          "-a * v * sin(tau * u) - (a * v) ** 3 / 3 * sin(3 * tau * u)",
                          "(a * v) ** 2 * cos(2 * tau * u)"], {"a": 1.2})


def seashell() -> FormulaSurface:
    turn = "(6 * pi * u)"
    grow = f"exp({turn} / (6 * pi))"
    return FormulaSurface([f"2 * (1 - {grow}) * cos({turn}) * cos(pi * v) ** 2",
                           f"2 * ({grow} - 1) * sin({turn}) * cos(pi * v) ** 2",
                           f"1 - exp({turn} / (3 * pi)) - sin(tau * v) + {grow} * sin(tau * v)"])


def pair(name: str):
    params, r, constants, closed = EQUIVALENT[name]
    return make_surface(name, params), FormulaSurface(r, constants, closed)


def random_rays(shape, count: int, seed: int):
    """Rays from a sphere three bounding radii out toward random points of the bounding ball."""
    rng = np.random.default_rng(seed)
    centre, radius = shape.bounding_sphere()
    o = rng.normal(size=(count, 3))
    o = centre + 3 * radius * o / np.linalg.norm(o, axis=1, keepdims=True)
    d = centre + rng.uniform(-radius, radius, (count, 3)) - o
    return o, d / np.linalg.norm(d, axis=1, keepdims=True)


def rays_through_points(shape, count: int, seed: int, min_deg: float, max_deg: float):
    """Rays that cross the surface at known points p = r(u, v) (u, v in [0.05, 0.95]) at
    an angle of min_deg … max_deg to the tangent plane, from 3 bounding radii before p:
    (o, d, distance to p, (u, v))."""
    rng = np.random.default_rng(seed)
    uv = rng.uniform(0.05, 0.95, (count, 2))
    p = shape.position(uv[:, 0], uv[:, 1])
    n = shape.normal(uv[:, 0], uv[:, 1])
    ru, _ = shape.derivatives(uv[:, 0], uv[:, 1])
    e1 = ru - np.sum(ru * n, axis=1, keepdims=True) * n
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(n, e1)
    turn = rng.uniform(0.0, 2 * math.pi, count)
    tilt = np.radians(rng.uniform(min_deg, max_deg, count)) * rng.choice([-1.0, 1.0], count)
    along = np.cos(turn)[:, None] * e1 + np.sin(turn)[:, None] * e2
    d = np.cos(tilt)[:, None] * along + np.sin(tilt)[:, None] * n
    distance = 3.0 * shape.bounding_sphere()[1]
    return p - distance * d, d, np.full(count, distance), uv


def same_width(*arrays):
    width = max(a.shape[1] for a in arrays)
    return [np.concatenate([a, np.full((a.shape[0], width - a.shape[1]) + a.shape[2:], np.nan)], axis=1)
            for a in arrays]


def unit(n):
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


@pytest.mark.parametrize("name", EQUIVALENT)
def test_hits_normals_and_uv_agree_with_the_closed_forms(name):
    built_in, formula = pair(name)
    o1, d1 = random_rays(built_in, 1500, seed=1)
    o2, d2, _, _ = rays_through_points(built_in, 500, seed=2, min_deg=0.5, max_deg=10.0)
    o, d = np.concatenate([o1, o2]), np.concatenate([d1, d2])
    smin, smax = np.zeros(len(o)), np.full(len(o), 10.0 * built_in.bounding_sphere()[1])
    s, n, uv = formula_hits(formula, o, d, smin, smax)
    s_ref, n_ref, uv_ref = built_in.reference_hits(o, d, smin, smax)
    s, s_ref, n, n_ref, uv, uv_ref = same_width(s, s_ref, n, n_ref, uv, uv_ref)
    np.testing.assert_array_equal(np.isfinite(s), np.isfinite(s_ref))   # every hit, in order
    hit = np.isfinite(s)
    assert hit.sum() > 600        # the 500 built through points, and more
    np.testing.assert_allclose(s[hit], s_ref[hit], rtol=0, atol=1e-9)
    np.testing.assert_allclose(n[hit], unit(n_ref[hit]), rtol=0, atol=1e-9)
    gap = np.abs(uv[hit] - uv_ref[hit])
    gap = np.where(PERIODIC[name], np.minimum(gap, 1.0 - gap), gap)
    assert gap.max() <= 1e-9


def test_rays_grazing_the_torus_lose_no_hits():
    # Rays tangent to the torus, moved off it along the normal by 10⁻⁹ … 10⁻²: outward
    # they miss there, inward they cut it twice, very close together. The quartic's roots
    # decide.
    built_in, formula = pair("torus")
    rng = np.random.default_rng(7)
    count = 600
    o, d, distance, uv = rays_through_points(built_in, count, seed=8, min_deg=0.0, max_deg=0.0)
    offset = 10.0 ** rng.uniform(-9, -2, count) * rng.choice([-1.0, 1.0], count)
    o = o + offset[:, None] * built_in.normal(uv[:, 0], uv[:, 1])
    smin, smax = np.zeros(count), np.full(count, 10.0)
    s, _, _ = formula_hits(formula, o, d, smin, smax)
    s_ref = built_in.reference_roots(o, d, smin, smax)
    s, s_ref = same_width(s, s_ref)
    np.testing.assert_array_equal(np.isfinite(s).sum(axis=1), np.isfinite(s_ref).sum(axis=1))
    both = np.isfinite(s) & np.isfinite(s_ref)
    # Hits 10⁻⁹ inside a tangent are a double root: s is defined to about √10⁻⁹ there.
    np.testing.assert_allclose(s[both], s_ref[both], rtol=0, atol=1e-6)
    assert (np.isfinite(s_ref).sum(axis=1) >= 2).sum() > 100     # many rays do cut it near the tangent


@pytest.mark.parametrize("shape", [ENNEPER, seashell()], ids=["enneper", "seashell"])
def test_a_surface_no_built_in_covers_loses_no_hit_near_its_silhouettes(shape):
    # Rays through known points at 0.2° … 3° to the tangent plane (where the ray meets the
    # surface again close by, as along a silhouette), and random rays.
    o1, d1, distance, _ = rays_through_points(shape, 300, seed=3, min_deg=0.2, max_deg=3.0)
    o2, d2 = random_rays(shape, 300, seed=4)
    o, d = np.concatenate([o1, o2]), np.concatenate([d1, d2])
    smin, smax = np.zeros(len(o)), np.full(len(o), 10.0 * shape.bounding_sphere()[1])
    s, n, uv = formula_hits(shape, o, d, smin, smax)
    hit = np.isfinite(s)
    # The known point is among the hits.
    assert np.all(np.nanmin(np.abs(s[:300] - distance[:, None]), axis=1) <= 1e-9)
    # Every hit lies on r(u, v), with the oriented normal r_u × r_v there.
    rows, k = np.nonzero(hit)
    q = o[rows] + s[rows, k, None] * d[rows]
    scale = shape.bounding_sphere()[1]
    assert np.abs(shape.position(uv[rows, k, 0], uv[rows, k, 1]) - q).max() <= 1e-11 * scale
    ru, rv = shape.derivatives(uv[rows, k, 0], uv[rows, k, 1])
    np.testing.assert_allclose(n[rows, k], unit(shape.orientation * np.cross(ru, rv)), atol=1e-9)
    # The hits do not depend on the seed tessellation: one 4 to 8 times coarser in each
    # direction than the default (512 × 256 here) finds the same ones.
    assert formula_cells.tessellation(shape, None).nu >= 256
    s_coarse, _, _ = formula_hits(shape, o, d, smin, smax, grid=(64, 64))
    s, s_coarse = same_width(s, s_coarse)
    np.testing.assert_array_equal(np.isfinite(s), np.isfinite(s_coarse))
    np.testing.assert_allclose(s[hit], s_coarse[hit], rtol=0, atol=1e-9)


def scene_text(objects: str) -> str:
    return ('[image]\nwidth = 96\nheight = 72\nbackground = [0.1, 0.1, 0.15]\n'
            '[camera]\neye = [0.3, -6.5, 3.0]\nlookat = [0.0, 0.0, 0.0]\nvup = [0, 0, 1]\nfov = 45\n'
            '[[light]]\nposition = [3.0, -4.0, 5.0]\n'
            '[material.m]\nkd = [0.8, 0.5, 0.3]\nks = [0.4, 0.4, 0.4]\nshininess = 30\ntexture = "checker"\n'
            'checker = [8, 4]\n[material.glass]\nkd = [0.3, 0.6, 0.9]\nopacity = 0.5\n' + objects)


# translate, rotation about x (degrees), material
PLACES = {"sphere": ([-1.5, 0.0, 0.9], 70, "m"), "torus": ([1.4, 0.0, 1.0], 50, "glass"),
          "flag": ([-2.3, 0.0, -1.5], 80, "m"), "plane": ([0.0, 1.5, -0.3], 25, "m"),
          "cylinder": ([1.6, 0.0, -1.0], 20, "m")}


def object_text(name: str, formula: bool) -> str:
    params, r, constants, closed = EQUIVALENT[name]
    translate, angle, material = PLACES[name]
    if formula:
        body = ('surface = "formula"\nr = [' + ", ".join(f'"{e}"' for e in r) + "]\n"
                + "constants = { " + ", ".join(f"{k} = {v}" for k, v in constants.items()) + " }\n"
                + f"closed = {'true' if closed else 'false'}\n")
    else:
        body = f'surface = "{name}"\n' + "".join(f"{k} = {v}\n" for k, v in params.items())
    cull = 'cull = "none"\n' if material == "glass" else ""
    return (f"[[object]]\n{body}translate = {translate}\nrotate = {{ axis = [1, 0, 0], angle = {angle} }}\n"
            f'material = "{material}"\n{cull}')


def test_reference_images_of_formulas_match_the_built_ins():
    # Every built-in shape and its formula form in one scene, the torus translucent (every
    # hit composited), checker textures (the uv): the same 8-bit image within one level.
    theirs = parse_scene(scene_text("".join(object_text(name, False) for name in EQUIVALENT)))
    mine = parse_scene(scene_text("".join(object_text(name, True) for name in EQUIVALENT)))
    assert [o.shape.name for o in mine.objects] == ["formula"] * len(EQUIVALENT)
    a, b = to_uint8(render_reference(theirs)), to_uint8(render_reference(mine))
    assert a.std() > 10                            # the objects are in view
    # Tolerance: 1/255, the contract's.
    assert np.abs(a.astype(int) - b.astype(int)).max() <= 1


def test_a_rim_where_a_derivative_is_infinite_loses_no_hit():
    # The half cylinder z = √(1 − x²), x = 2u − 1, y = v: r_u is infinite at u = 0 and 1.
    # Its hits are those of x² + z² = 1 with z ≥ 0 and 0 ≤ y ≤ 1 (a quadratic).
    shape = FormulaSurface(["2 * u - 1", "v", "sqrt(max(0, 1 - (2 * u - 1) ** 2))"])
    rng = np.random.default_rng(5)
    count = 1500
    o = rng.normal(size=(count, 3))
    o = 3 * o / np.linalg.norm(o, axis=1, keepdims=True) + [0.0, 0.5, 0.0]
    d = rng.uniform(-1, 1, (count, 3)) * [1.0, 0.5, 1.0] + [0.0, 0.5, 0.3] - o
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    smin, smax = np.zeros(count), np.full(count, 10.0)
    s, _, _ = formula_hits(shape, o, d, smin, smax)
    a = d[:, 0] ** 2 + d[:, 2] ** 2
    b = o[:, 0] * d[:, 0] + o[:, 2] * d[:, 2]
    disc = b * b - a * (o[:, 0] ** 2 + o[:, 2] ** 2 - 1)
    root = np.stack([-b - np.sqrt(np.maximum(disc, 0)), -b + np.sqrt(np.maximum(disc, 0))], axis=1) / a[:, None]
    q = o[:, None] + root[..., None] * d[:, None]
    ok = (disc >= 0)[:, None] & (q[..., 2] >= 0) & (q[..., 1] >= 0) & (q[..., 1] <= 1)
    expected = np.sort(np.where(ok, root, np.nan), axis=1)
    s, expected = same_width(s, expected)
    np.testing.assert_array_equal(np.isfinite(s), np.isfinite(expected))
    assert np.isfinite(s).sum() > 500
    np.testing.assert_allclose(s[np.isfinite(s)], expected[np.isfinite(s)], rtol=0, atol=1e-9)


def test_rays_are_split_until_their_cells_fit_and_the_hits_stay_the_same(monkeypatch):
    _, formula = pair("torus")
    o, d = random_rays(formula, 400, seed=9)
    smin, smax = np.zeros(len(o)), np.full(len(o), 10.0)
    whole = formula_hits(formula, o, d, smin, smax)
    monkeypatch.setattr(formula_cells, "MAX_CELLS_AT_ONCE", 300)     # a few rays at a time
    split = formula_hits(formula, o, d, smin, smax)
    for a, b in zip(whole, split):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("name, point, nearest", [("sphere", [0.0, 0.0, 1.2], -9), ("cone", [0.0, 0.0, 1.0], -5)],
                         ids=["sphere pole", "cone apex"])
def test_rays_near_a_degenerate_point_lose_no_hit(name, point, nearest):
    # Where r_u vanishes (the sphere's pole, the cone's apex) a whole row of cells meets
    # in one point: rays aimed 10^nearest … 10⁻³ from it, against the closed forms. (Closer
    # than 10⁻⁵ to the apex, a point of the surface without a tangent plane, a ray's hits
    # are too ill-conditioned for either method to decide.)
    if name == "sphere":
        built_in, formula = pair("sphere")
    else:
        built_in = make_surface("cone", {"radius": 1.0, "height": 2.0})
        formula = FormulaSurface(["R * (1 - v) * cos(tau * u)", "R * (1 - v) * sin(tau * u)", "(v - 0.5) * h"],
                                 {"R": 1.0, "h": 2.0})
    rng = np.random.default_rng(11)
    count = 100
    aim = np.asarray(point) + 10.0 ** rng.uniform(nearest, -3, (count, 1)) * rng.normal(size=(count, 3))
    o = rng.normal(size=(count, 3))
    o = 4.0 * o / np.linalg.norm(o, axis=1, keepdims=True)
    d = (aim - o) / np.linalg.norm(aim - o, axis=1, keepdims=True)
    smin, smax = np.zeros(count), np.full(count, 20.0)
    s, _, _ = formula_hits(formula, o, d, smin, smax)
    s_ref, _, _ = built_in.reference_hits(o, d, smin, smax)
    s, s_ref = same_width(s, s_ref)
    np.testing.assert_array_equal(np.isfinite(s).sum(axis=1), np.isfinite(s_ref).sum(axis=1))
    both = np.isfinite(s) & np.isfinite(s_ref)
    np.testing.assert_allclose(s[both], s_ref[both], rtol=0, atol=1e-6)
