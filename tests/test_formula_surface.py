"""Formula surfaces (surface = "formula"): the shape against the closed forms of the
built-ins written as formulas, its limit normals, orientation, bounds, checks, the loader
and its errors, the auto rule and the rendered images."""
from __future__ import annotations

import math

import numpy as np
import pytest

from vkpipe.errors import SceneError
from vkpipe.shapes.formula import FormulaSurface

TAU, PI = 2 * math.pi, math.pi
SPHERE = ["R * cos(tau * u) * sin(pi * v)", "R * sin(tau * u) * sin(pi * v)", "R * cos(pi * v)"]
GRID = np.meshgrid(np.linspace(0, 1, 17), np.linspace(0, 1, 9))


def sphere_closed_form(R, u, v):
    """The sphere's r, r_u, r_v and outward normal, written out by hand."""
    a, b = TAU * u, PI * v
    r = R * np.stack([np.cos(a) * np.sin(b), np.sin(a) * np.sin(b), np.cos(b)], axis=-1)
    ru = TAU * R * np.stack([-np.sin(a) * np.sin(b), np.cos(a) * np.sin(b), 0 * a], axis=-1)
    rv = PI * R * np.stack([np.cos(a) * np.cos(b), np.sin(a) * np.cos(b), -np.sin(b)], axis=-1)
    return r, ru, rv, r / R


def test_a_formula_sphere_has_the_closed_form_position_derivatives_and_normal():
    s = FormulaSurface(SPHERE, {"R": 1.5}, closed=True)
    u, v = GRID
    r, ru, rv, n = sphere_closed_form(1.5, u, v)
    np.testing.assert_allclose(s.position(u, v), r, atol=1e-14)
    su, sv = s.derivatives(u, v)
    np.testing.assert_allclose(su, ru, atol=1e-13)
    np.testing.assert_allclose(sv, rv, atol=1e-13)
    # r_u × r_v points inward for this parametrization; closed = true turns it outward,
    # poles (v = 0, 1) included.
    assert s.orientation == -1
    np.testing.assert_allclose(s.normal(u, v), n, atol=1e-12)
    centre, radius = s.bounding_sphere()
    assert np.linalg.norm(centre) + 1.5 <= radius + 1e-12
