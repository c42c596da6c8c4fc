"""vkpipe.formulas: vectorized formula expressions with exact first and second derivatives.

Every expected value here is written by hand (closed-form derivatives) or computed by an
independent route (finite differences of order-0 values, numpy directly, the scalar
evaluator), never taken from the module's own derivative output.
"""
import math

import numpy as np
import pytest

from vkpipe import expressions
from vkpipe.formulas import (MAX_DEPTH, MAX_LENGTH, Derivatives, ExpressionError, compile_formula,
                             first_non_finite)

UV = ("u", "v")


def grid(m=23, n=29, u=(0.13, 2.91), v=(0.27, 2.43)):
    return np.meshgrid(np.linspace(*u, m), np.linspace(*v, n), indexing="ij")


def jets(texts, variables, values):
    return [compile_formula(t, variables).evaluate(values, order=2) for t in texts]


def assert_jet(d: Derivatives, expected, rtol=1e-12, atol=1e-12):
    for name, want in zip(("value", "u", "v", "uu", "uv", "vv"), expected):
        got = getattr(d, name)
        assert got.shape == np.broadcast_shapes(np.shape(want), got.shape), name
        np.testing.assert_allclose(got, np.broadcast_to(want, got.shape), rtol=rtol, atol=atol,
                                   err_msg=name)


def test_sphere_exact():
    u, v = grid()
    R = 1.7
    x, y, z = jets(["R * sin(v) * cos(u)", "R * sin(v) * sin(u)", "R * cos(v)"],
                   ("u", "v", "R"), {"u": u, "v": v, "R": R})
    su, cu, sv, cv = np.sin(u), np.cos(u), np.sin(v), np.cos(v)
    assert_jet(x, [R * sv * cu, -R * sv * su, R * cv * cu, -R * sv * cu, -R * cv * su, -R * sv * cu])
    assert_jet(y, [R * sv * su, R * sv * cu, R * cv * su, -R * sv * su, R * cv * cu, -R * sv * su])
    assert_jet(z, [R * cv, 0, -R * sv, 0, 0, -R * cv])


def test_torus_exact():
    u, v = grid()
    R, r = 2.0, 0.6
    x, y, z = jets(["(R + r * cos(v)) * cos(u)", "(R + r * cos(v)) * sin(u)", "r * sin(v)"],
                   ("u", "v", "R", "r"), {"u": u, "v": v, "R": R, "r": r})
    w = R + r * np.cos(v)
    su, cu, sv, cv = np.sin(u), np.cos(u), np.sin(v), np.cos(v)
    assert_jet(x, [w * cu, -w * su, -r * sv * cu, -w * cu, r * sv * su, -r * cv * cu])
    assert_jet(y, [w * su, w * cu, -r * sv * su, -w * su, -r * sv * cu, -r * cv * su])
    assert_jet(z, [r * sv, 0, r * cv, 0, 0, -r * sv])


def test_flag_exact_with_time():
    u, v = grid(u=(0, 1), v=(0, 1))
    W, H, D, K, t = 3.0, 2.0, 0.15, 7.0, 0.4
    names = ("u", "v", "t", "frame", "W", "H", "D", "K")
    values = {"u": u, "v": v, "t": t, "W": W, "H": H, "D": D, "K": K}
    x, y, z = jets(["W * u", "H * v", "D * sin(K * u + 2 * pi * t)"], names, values)
    phase = K * u + 2 * math.pi * t
    assert_jet(x, [W * u, W, 0, 0, 0, 0])
    assert_jet(y, [H * v, 0, H, 0, 0, 0])
    assert_jet(z, [D * np.sin(phase), D * K * np.cos(phase), 0, -D * K * K * np.sin(phase), 0, 0])


def test_composite_chain_rule():
    u, v = grid(u=(-1.5, 1.5))
    d = compile_formula("exp(sin(u*v)) / sqrt(1 + u*u)", UV).evaluate({"u": u, "v": v}, order=2)
    s, c, E = np.sin(u * v), np.cos(u * v), np.exp(np.sin(u * v))
    S = (1 + u * u) ** -0.5
    S_u = -u * (1 + u * u) ** -1.5
    S_uu = -(1 + u * u) ** -1.5 + 3 * u * u * (1 + u * u) ** -2.5
    E_u, E_v = E * c * v, E * c * u
    E_uu, E_uv, E_vv = E * v * v * (c * c - s), E * (u * v * c * c - u * v * s + c), E * u * u * (c * c - s)
    assert_jet(d, [E * S, E_u * S + E * S_u, E_v * S, E_uu * S + 2 * E_u * S_u + E * S_uu,
                   E_uv * S + E_v * S_u, E_vv * S])


def test_variable_exponents():
    u, v = grid(u=(0.2, 2.5), v=(-1.5, 2.5))
    d = compile_formula("u ** v", UV).evaluate({"u": u, "v": v}, order=2)
    L = np.log(u)
    assert_jet(d, [u ** v, v * u ** (v - 1), u ** v * L, v * (v - 1) * u ** (v - 2),
                   u ** (v - 1) * (1 + v * L), u ** v * L * L])
    d = compile_formula("2 ** (u * v)", UV).evaluate({"u": u, "v": v}, order=2)
    f, l2 = 2.0 ** (u * v), math.log(2)
    assert_jet(d, [f, f * l2 * v, f * l2 * u, f * l2 ** 2 * v * v, f * (l2 ** 2 * u * v + l2),
                   f * l2 ** 2 * u * u])


def test_constant_exponents_are_exact_at_zero_and_for_negative_bases():
    u = np.array([-2.0, -0.5, 0.0, 0.5, 2.0])
    d = compile_formula("u ** 2 + u ** 3 + u ** 1 + u ** 0", UV).evaluate({"u": u, "v": 0.0}, order=2)
    assert_jet(d, [u * u + u ** 3 + u + 1, 2 * u + 3 * u * u + 1, 0, 2 + 6 * u, 0, 0])
    d = compile_formula("u ** -1 + u ** 0.5", UV).evaluate({"u": 2.0, "v": 0.0}, order=2)
    r = math.sqrt(2)
    assert_jet(d, [0.5 + r, -0.25 + 0.5 / r, 0, 0.25 - 0.25 / (2 * r), 0, 0])
    # An exponent that is a (non-u, v) variable, as an array: coefficients zero where it is 0 or 1.
    c = np.array([0.0, 1.0, 2.0, 3.0])
    d = compile_formula("u ** c", ("u", "v", "c")).evaluate({"u": 0.0, "v": 0.0, "c": c}, order=2)
    assert_jet(d, [[1, 0, 0, 0], [0, 1, 0, 0], 0, [0, 0, 2, 0], 0, 0])


FD_CASES = [
    "tan(0.4 * u) * v", "asin(0.3 * u * v)", "acos(0.2 * u + 0.1 * v)", "atan(u * v - 1)",
    "atan2(v - 1, u + 0.5)", "atan2(u * v, 2)", "sqrt(u + v * v)", "log(u * v)", "log(u + v, 2 + v)",
    "radians(u * v)", "degrees(u) / v", "abs(u - 1.05) * v", "min(u, v * v)", "max(u * u, v, 1.2)",
    "floor(3 * u) + v * ceil(u)", "(u % 0.7) * v", "(u // 0.7) + v", "(v + 2) % (u + 0.9)", "-u * +v",
    "u / (v + u)",
    "u ** v ** 0.5", "exp(-u * u - v * v) * cos(3 * u)", "e ** u - tau * v", "(1 + u) ** (v - u)",
]


@pytest.mark.parametrize("text", FD_CASES)
def test_derivatives_agree_with_finite_differences(text):
    u, v = grid(m=19, n=17, u=(0.131, 2.071), v=(0.217, 1.943))
    formula = compile_formula(text, UV)
    d = formula.evaluate({"u": u, "v": v}, order=2)

    def f(du=0.0, dv=0.0):
        return formula.evaluate({"u": u + du, "v": v + dv})
    h, k = 1e-6, 1e-4
    scale = max(1.0, float(np.abs(f()).max()))       # rounding noise of the differences
    np.testing.assert_allclose(d.value, f(), rtol=0, atol=0)
    np.testing.assert_allclose(d.u, (f(h) - f(-h)) / (2 * h), rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(d.v, (f(0, h) - f(0, -h)) / (2 * h), rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(d.uu, (f(k) - 2 * f() + f(-k)) / k ** 2, rtol=1e-5, atol=1e-5 * scale)
    np.testing.assert_allclose(d.vv, (f(0, k) - 2 * f() + f(0, -k)) / k ** 2, rtol=1e-5, atol=1e-5 * scale)
    np.testing.assert_allclose(d.uv, (f(k, k) - f(k, -k) - f(-k, k) + f(-k, -k)) / (4 * k * k),
                               rtol=1e-5, atol=1e-5 * scale)
    first = formula.evaluate({"u": u, "v": v}, order=1)
    assert first.uu is None and first.uv is None and first.vv is None
    np.testing.assert_array_equal(first.u, d.u)
    np.testing.assert_array_equal(first.v, d.v)


@pytest.mark.parametrize("text, numpy_value", [
    ("sin(u) + cos(v)", lambda u, v: np.sin(u) + np.cos(v)),
    ("atan2(u, v) * degrees(1)", lambda u, v: np.arctan2(u, v) * 180 / np.pi),
    ("min(u, v) - max(u, 1) + abs(-v)", lambda u, v: np.minimum(u, v) - np.maximum(u, 1) + v),
    ("u % 0.3 + u // 0.3 + floor(v) + ceil(u)",
     lambda u, v: u % 0.3 + u // 0.3 + np.floor(v) + np.ceil(u)),
    ("log(u, 10) + sqrt(v) + exp(u)", lambda u, v: np.log10(u) + np.sqrt(v) + np.exp(u)),
])
def test_values_match_numpy(text, numpy_value):
    u, v = grid()
    np.testing.assert_allclose(compile_formula(text, UV).evaluate({"u": u, "v": v}), numpy_value(u, v),
                               rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize("text", ["0.1 * frame", "4 * sin(t) + t ** 2", "30 + 10 * cos(2 * pi * t)",
                                  "atan2(t, 2) + min(t, 1, frame) - 7 // 2 + 7 % 3 + log(t + 1, 3)"])
def test_agrees_with_the_scalar_evaluator(text):
    for frame in (0, 3, 17):
        values = {"frame": frame, "t": frame / 24}
        got = compile_formula(text, ("u", "v", "t", "frame")).evaluate(values)
        assert got.shape == () and got == pytest.approx(expressions.evaluate(text, values), rel=1e-14)


def test_kinks_use_documented_one_sided_derivatives():
    d = compile_formula("abs(u) + floor(v) + min(u, v)", UV).evaluate({"u": 0.0, "v": 0.0}, order=2)
    assert_jet(d, [0, 1, 0, 0, 0, 0])   # abs'(0) = 0, floor' = 0, min: the first on a tie


def test_independent_variables_have_zero_derivatives():
    u, v = grid(5, 4)
    d = compile_formula("a * t + sin(frame)", ("u", "v", "t", "frame", "a")).evaluate(
        {"u": u, "v": v, "t": 0.5, "frame": 12, "a": 2.0}, order=2)
    assert_jet(d, [1 + math.sin(12), 0, 0, 0, 0, 0])
    assert d.value.shape == (5, 4) and d.uv.shape == (5, 4)
    d = compile_formula("s * w * w", ("s", "w"), wrt=("s", "w")).evaluate({"s": 2.0, "w": 3.0}, order=2)
    assert_jet(d, [18, 9, 12, 0, 6, 4])


def test_broadcasting_and_one_call_over_a_large_grid():
    d = compile_formula("u * v", UV).evaluate({"u": np.arange(3.0)[:, None], "v": np.arange(4.0)}, order=2)
    assert d.value.shape == (3, 4)
    np.testing.assert_array_equal(d.u, np.broadcast_to(np.arange(4.0), (3, 4)))
    assert compile_formula("2 * pi", UV).evaluate({"u": np.zeros((2, 5)), "v": 0}).shape == (2, 5)
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, 1000), np.linspace(0, np.pi, 1000), indexing="ij")
    d = compile_formula("(2 + 0.5 * cos(v)) * cos(u)", UV).evaluate({"u": u, "v": v}, order=2)
    assert all(a.shape == (1000, 1000) and a.dtype == np.float64 for a in d)
    np.testing.assert_allclose(d.uv, 0.5 * np.sin(v) * np.sin(u), atol=1e-12)
    assert np.shares_memory(compile_formula("u", UV).evaluate({"u": u, "v": v}), u) is False


def test_non_finite_values_are_located():
    u, v = np.meshgrid(np.linspace(-1, 1, 5), np.linspace(0, 2, 3), indexing="ij")
    value = compile_formula("v / u", UV).evaluate({"u": u, "v": v})
    assert first_non_finite(value, u, v) == (0.0, 0.0)              # 0 / 0 at u = 0, v = 0
    value = compile_formula("log(u) + v", UV).evaluate({"u": u, "v": v})
    assert first_non_finite(value, u, v) == (-1.0, 0.0)
    assert first_non_finite(compile_formula("u + v", UV).evaluate({"u": u, "v": v}), u, v) is None
    stack = np.stack([u, v, compile_formula("sqrt(u - 0.4) * 0 + v", UV).evaluate({"u": u, "v": v})])
    assert first_non_finite(stack, u, v) == (-1.0, 0.0)
    overflow = compile_formula("9 ** 999 ** 999 * u", UV).evaluate({"u": 1, "v": 0})
    assert first_non_finite(overflow, 1, 0) == (1, 0)
    d = compile_formula("sqrt(u)", UV).evaluate({"u": u, "v": v}, order=1)
    assert first_non_finite(d.value, u, v) == (-1.0, 0.0)
    assert first_non_finite(d.u[2:], u[2:], v[2:]) == (0.0, 0.0)    # sqrt'(0) = inf


@pytest.mark.parametrize("text, variables, message", [
    ("phi * u", UV, "unknown name 'phi' (did you mean 'pi'?"),
    ("uu + v", UV, "unknown name 'uu' (did you mean 'u'?"),
    ("amplitde * sin(u)", ("u", "v", "amplitude"), "did you mean 'amplitude'?"),
    ("zzz", UV, "unknown name 'zzz' (use u, v, pi, e, tau)"),
    ("sine(u)", UV, "unknown function 'sine'"),
    ("sin(u, v)", UV, "sin() takes 1 argument, got 2"),
    ("atan2(u)", UV, "atan2() takes 2 arguments, got 1"),
    ("min(u)", UV, "min() takes at least 2 arguments, got 1"),
    ("log(u, v, 2)", UV, "log() takes 1 to 2 arguments, got 3"),
    ("u +* v", UV, "is not an arithmetic expression: 'u +* v'"),
    ("sin", UV, "'sin' is a function"),
    ("__import__('os')", UV, "unknown function '__import__'"),
    ("u.real", UV, "Attribute is not allowed"),
    ("[u for u in v]", UV, "ListComp is not allowed"),
    ("u < v", UV, "Compare is not allowed"),
    ("u @ v", UV, "operator MatMult is not allowed"),
    ("'u'", UV, "only numbers are allowed"),
    ("u", ("u", "v", "sin"), "'sin' cannot name a variable: it is a built-in function"),
    ("u", ("u", "v", "pi"), "'pi' cannot name a variable: it is a built-in constant"),
    ("u", ("u", "v", "lambda"), "cannot name a variable"),
])
def test_errors_say_what_is_wrong(text, variables, message):
    with pytest.raises(ExpressionError) as error:
        compile_formula(text, variables)
    assert message in str(error.value)


def test_missing_value_and_bad_wrt():
    with pytest.raises(ExpressionError, match="no value for 'a'"):
        compile_formula("a * u", ("u", "v", "a")).evaluate({"u": 1.0, "v": 2.0})
    assert compile_formula("u", ("u", "v", "a")).evaluate({"u": 1.0, "v": 2.0}) == 1.0
    with pytest.raises(ValueError, match="wrt"):
        compile_formula("u", ("u", "t"))
    with pytest.raises(ValueError, match="order"):
        compile_formula("u", UV).evaluate({"u": 1.0}, order=3)


def test_length_and_depth_limits_are_inherited():
    assert (MAX_LENGTH, MAX_DEPTH) == (expressions.MAX_LENGTH, expressions.MAX_DEPTH)
    at_limit = "u + 0." + "1" * (MAX_LENGTH - 6)
    assert len(at_limit) == MAX_LENGTH
    assert compile_formula(at_limit, UV).evaluate({"u": 1.0, "v": 0.0}) == pytest.approx(1 + 1 / 9)
    with pytest.raises(ExpressionError, match=f"longer than {MAX_LENGTH} characters"):
        compile_formula(at_limit + "1", UV)
    # Renamed variables could make the text shorter: the limit applies to the text as written.
    long_names = "abcdefghij" + " + abcdefghij" * 40
    with pytest.raises(ExpressionError, match="longer than"):
        compile_formula(long_names, ("u", "v", "abcdefghij"))
    with pytest.raises(ExpressionError, match=f"nested more than {MAX_DEPTH} levels"):
        compile_formula("-" * (MAX_DEPTH + 5) + "u", UV)
    with pytest.raises(ExpressionError, match=f"nested more than {MAX_DEPTH} levels"):
        compile_formula("u * " * (MAX_DEPTH + 20) + "v", UV)           # a chain of products
    deep = "sin(" * 40 + "u * v" + ")" * 40
    d = compile_formula(deep, UV).evaluate({"u": 0.3, "v": 0.7}, order=2)
    assert np.isfinite(d.uv)


def test_compiled_once():
    assert compile_formula("u * v", ["u", "v"]) is compile_formula("u * v", ("u", "v"))


def test_unbroadcast_results_keep_the_shape_of_their_own_computation():
    # With u a row and v a column, what depends on u only stays a row (and costs one).
    u, v = np.linspace(0, 1, 5)[None, :], np.linspace(0, 1, 4)[:, None]
    row = compile_formula("3 * u + 2", ("u", "v")).evaluate({"u": u, "v": v}, 2, broadcast=False)
    assert all(np.shape(part) in ((1, 5), ()) for part in row) and row.value.shape == (1, 5)
    np.testing.assert_allclose(row.value, 3 * u + 2)
    np.testing.assert_allclose(np.broadcast_to(row.u, (1, 5)), 3.0)
    column = compile_formula("sin(v)", ("u", "v")).evaluate({"u": u, "v": v}, 2, broadcast=False)
    assert column.value.shape == (4, 1)
    np.testing.assert_allclose(column.vv, -np.sin(v))
    full = compile_formula("3 * u + sin(v)", ("u", "v")).evaluate({"u": u, "v": v}, 2)
    assert all(part.shape == (4, 5) for part in full)


def test_errors_raise_names_the_first_floating_point_error():
    f = compile_formula("1 / (u - 1) + sqrt(v)", ("u", "v"))
    assert not np.isfinite(f.evaluate({"u": 1.0, "v": 0.0}))
    with pytest.raises(FloatingPointError, match="divide by zero"):
        f.evaluate({"u": 1.0, "v": 0.0}, errors="raise")
    with pytest.raises(FloatingPointError, match="invalid value encountered in sqrt"):
        f.evaluate({"u": 0.0, "v": -1.0}, errors="raise")


def test_a_derivative_that_is_zero_by_construction_is_exactly_zero_and_costs_no_array():
    u, v = np.linspace(0, 1, 5)[None, :], np.linspace(0, 1, 4)[:, None]
    jet = compile_formula("sqrt(u) + 2 * v", ("u", "v")).evaluate({"u": u, "v": v}, 2, broadcast=False)
    # d/du sqrt(u) is infinite at u = 0; d/dv of it is still exactly 0, so r_v is 2 there.
    assert np.isinf(jet.u[0, 0]) and jet.u.shape == (1, 5)
    assert jet.v.shape == () and float(jet.v) == 2.0 and float(jet.uv) == 0.0 and float(jet.vv) == 0.0
