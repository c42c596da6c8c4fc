"""Transforms against hand-computed values and Vulkan's clip conventions."""
from __future__ import annotations

import math

import numpy as np
import pytest

from vkpipe import transforms
from vkpipe.transforms import (look_at, model_matrices, model_matrix, ndc_to_pixel, normal_matrix,
                               perspective, rotation, scaling, translation)


def apply(m: np.ndarray, p) -> np.ndarray:
    """Transform a point and divide by w."""
    h = m @ np.append(np.asarray(p, dtype=float), 1.0)
    return h[:3] / h[3]


def test_translation_and_scaling_literal():
    np.testing.assert_array_equal(translation([1, 2, 3]), [[1, 0, 0, 1],
                                                          [0, 1, 0, 2],
                                                          [0, 0, 1, 3],
                                                          [0, 0, 0, 1]])
    np.testing.assert_array_equal(scaling([2, 3, 4]), np.diag([2.0, 3.0, 4.0, 1.0]))
    np.testing.assert_array_equal(scaling(2), np.diag([2.0, 2.0, 2.0, 1.0]))
    np.testing.assert_allclose(apply(translation([1, 2, 3]), [1, 1, 1]), [2, 3, 4])


def test_rotation_90_about_axes():
    # Right-handed: x -> y about z, y -> z about x, z -> x about y.
    np.testing.assert_allclose(apply(rotation([0, 0, 1], 90), [1, 0, 0]), [0, 1, 0], atol=1e-15)
    np.testing.assert_allclose(apply(rotation([1, 0, 0], 90), [0, 1, 0]), [0, 0, 1], atol=1e-15)
    np.testing.assert_allclose(apply(rotation([0, 1, 0], 90), [0, 0, 1]), [1, 0, 0], atol=1e-15)
    np.testing.assert_allclose(rotation([0, 0, 1], 90)[:3, :3], [[0, -1, 0],
                                                                 [1, 0, 0],
                                                                 [0, 0, 1]], atol=1e-15)


def test_rotation_axis_is_normalized_and_general_axis():
    # 120° about (1,1,1) cycles the axes x -> y -> z -> x.
    r = rotation([5, 5, 5], 120)
    np.testing.assert_allclose(r[:3, :3], [[0, 0, 1],
                                           [1, 0, 0],
                                           [0, 1, 0]], atol=1e-15)
    np.testing.assert_allclose(r[:3, :3] @ r[:3, :3].T, np.eye(3), atol=1e-15)
    assert np.linalg.det(r[:3, :3]) == pytest.approx(1.0)
    np.testing.assert_array_equal(r[3], [0, 0, 0, 1])
    # 45° about z: (1, 0, 0) -> (√½, √½, 0).
    h = math.sqrt(0.5)
    np.testing.assert_allclose(apply(rotation([0, 0, 2], 45), [1, 0, 0]), [h, h, 0], atol=1e-15)


def test_rotation_zero_axis_rejected():
    with pytest.raises(ValueError):
        rotation([0, 0, 0], 10)


def test_model_matrix_order_trs():
    # Scale (2,1,1), rotate 90° about z, translate (10,0,0), applied to (1,1,0):
    # scale -> (2,1,0); rotate -> (-1,2,0); translate -> (9,2,0).
    m = model_matrix([2, 1, 1], [0, 0, 1], 90, [10, 0, 0])
    np.testing.assert_allclose(apply(m, [1, 1, 0]), [9, 2, 0], atol=1e-14)
    np.testing.assert_allclose(m, [[0, -1, 0, 10],
                                   [2, 0, 0, 0],
                                   [0, 0, 1, 0],
                                   [0, 0, 0, 1]], atol=1e-15)


def test_normal_matrix_keeps_ellipsoid_normals_perpendicular():
    # Unit sphere scaled to the ellipsoid x²/9 + y²/1 + z²/0.25 = 1 and rotated.
    m = model_matrix([3, 1, 0.5], [1, 2, 3], 37, [1, -2, 0.5])
    nm = normal_matrix(m)
    np.testing.assert_allclose(nm, np.linalg.inv(m[:3, :3]).T)
    rng = np.random.default_rng(1)
    p = rng.normal(size=(200, 3))
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    # Two tangents of the sphere at p, and its normal p.
    t1 = np.cross(p, [0.3, 0.5, 0.7])
    t2 = np.cross(p, t1)
    lin = m[:3, :3]
    n_good = p @ nm.T
    n_bad = p @ lin.T
    for t in (t1, t2):
        tw = t @ lin.T
        cos_good = np.sum(n_good * tw, 1) / np.linalg.norm(n_good, axis=1) / np.linalg.norm(tw, axis=1)
        cos_bad = np.sum(n_bad * tw, 1) / np.linalg.norm(n_bad, axis=1) / np.linalg.norm(tw, axis=1)
        assert np.max(np.abs(cos_good)) < 1e-12
        assert np.max(np.abs(cos_bad)) > 0.3     # transforming normals by M is wrong
    # Hand case: scale (2,1,1) leaves the normal (1,1,0)/√2 of the plane x+y=1 as (1/2,1,0).
    np.testing.assert_allclose(normal_matrix(scaling([2, 1, 1])) @ [1, 1, 0], [0.5, 1, 0])


def test_look_at_hand_example():
    v = look_at([0, 0, 5], [0, 0, 0], [0, 1, 0])
    np.testing.assert_allclose(v, [[1, 0, 0, 0],
                                   [0, 1, 0, 0],
                                   [0, 0, 1, -5],
                                   [0, 0, 0, 1]], atol=1e-15)
    np.testing.assert_allclose(apply(v, [0, 0, 0]), [0, 0, -5])


def test_look_at_from_the_side():
    # eye (5,0,0) looking at the origin: w = +x, u = y × x = −z, v = w × u = +y.
    v = look_at([5, 0, 0], [0, 0, 0], [0, 1, 0])
    np.testing.assert_allclose(v, [[0, 0, -1, 0],
                                   [0, 1, 0, 0],
                                   [1, 0, 0, -5],
                                   [0, 0, 0, 1]], atol=1e-15)
    # The lookat point is straight ahead at distance 5, and world +y is up.
    np.testing.assert_allclose(apply(v, [0, 0, 0]), [0, 0, -5], atol=1e-15)
    np.testing.assert_allclose(apply(v, [5, 1, 0]), [0, 1, 0], atol=1e-15)


@pytest.mark.parametrize("vup", [[0, 0, 0], [0, 0, 1], [0, 0, -3]])
def test_look_at_rejects_bad_vup(vup):
    with pytest.raises(ValueError):
        look_at([0, 0, 5], [0, 0, 0], vup)


def test_perspective_literal_standard_and_reversed():
    # fov 90 -> f = 1/tan 45° = 1; near 1, far 3:
    # standard A = −far/(far−near) = −1.5, B = −near·far/(far−near) = −1.5
    # reversed A = near/(far−near) = 0.5, B = near·far/(far−near) = 1.5
    np.testing.assert_allclose(perspective(90, 1, 1, 3), [[1, 0, 0, 0],
                                                          [0, -1, 0, 0],
                                                          [0, 0, -1.5, -1.5],
                                                          [0, 0, -1, 0]], atol=1e-15)
    np.testing.assert_allclose(perspective(90, 1, 1, 3, reversed_z=True),
                               [[1, 0, 0, 0],
                                [0, -1, 0, 0],
                                [0, 0, 0.5, 1.5],
                                [0, 0, -1, 0]], atol=1e-15)
    # fov 60, aspect 2: f = 1/tan 30° = √3, x scale √3/2.
    p = perspective(60, 2, 1, 3)
    assert p[0, 0] == pytest.approx(math.sqrt(3) / 2)
    assert p[1, 1] == pytest.approx(-math.sqrt(3))


@pytest.mark.parametrize("near,far", [(1.0, 3.0), (0.1, 100.0), (1.0, 20.0)])
def test_depth_at_near_and_far(near, far):
    std = perspective(40, 1.5, near, far)
    rev = perspective(40, 1.5, near, far, reversed_z=True)
    for xy in ([0, 0], [0.1, -0.05]):
        assert apply(std, [*xy, -near])[2] == pytest.approx(0.0, abs=1e-12)
        assert apply(std, [*xy, -far])[2] == pytest.approx(1.0, abs=1e-12)
        assert apply(rev, [*xy, -near])[2] == pytest.approx(1.0, abs=1e-12)
        assert apply(rev, [*xy, -far])[2] == pytest.approx(0.0, abs=1e-12)
    # Monotonic in between: farther is deeper (standard), shallower (reversed).
    z = -np.linspace(near, far, 50)
    d_std = [apply(std, [0, 0, zz])[2] for zz in z]
    d_rev = [apply(rev, [0, 0, zz])[2] for zz in z]
    assert np.all(np.diff(d_std) > 0) and np.all(np.diff(d_rev) < 0)
    # w_clip = −z_view.
    assert (std @ [0, 0, -7.0, 1])[3] == pytest.approx(7.0)


def test_perspective_x_right_y_top():
    p = perspective(90, 1, 1, 3)
    right = apply(p, [1, 0, -2])
    up = apply(p, [0, 1, -2])
    assert right[0] > 0 and right[0] == pytest.approx(0.5)
    assert up[1] < 0 and up[1] == pytest.approx(-0.5)    # Vulkan: y_ndc = −1 is the top row
    # Edge of the vertical field of view maps to the edge of NDC.
    assert apply(p, [0, 2, -2])[1] == pytest.approx(-1.0)
    # Through the whole chain: a point above lookat (vup side) lands in the upper rows.
    v = look_at([0, 0, 5], [0, 0, 0], [0, 1, 0])
    mvp = perspective(40, 1, 1, 20) @ v
    px_up = ndc_to_pixel(apply(mvp, [0, 0.5, 0])[:2], 100, 100)
    px_right = ndc_to_pixel(apply(mvp, [0.5, 0, 0])[:2], 100, 100)
    assert px_up[1] < 50 and px_up[0] == pytest.approx(50)
    assert px_right[0] > 50 and px_right[1] == pytest.approx(50)


def test_counter_clockwise_in_view_is_vulkan_front_face_ccw():
    # Vulkan's signed area a = −½ Σ (x_i y_{i+1} − x_{i+1} y_i) in framebuffer
    # coordinates; a > 0 is front-facing under VK_FRONT_FACE_COUNTER_CLOCKWISE.
    p = perspective(60, 1, 1, 10)
    tri_view = [[0, 0, -3], [1, 0, -3], [0, 1, -3]]   # CCW seen from the camera (y up)
    fb = np.array([ndc_to_pixel(apply(p, q)[:2], 64, 64) for q in tri_view])
    x, y = fb[:, 0], fb[:, 1]
    area = -0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)
    assert area > 0


def test_ndc_to_pixel():
    np.testing.assert_allclose(ndc_to_pixel([-1, -1], 640, 480), [0, 0])
    np.testing.assert_allclose(ndc_to_pixel([1, 1], 640, 480), [640, 480])
    np.testing.assert_allclose(ndc_to_pixel([[0, 0]], 640, 480), [[320, 240]])
    # The centre of pixel (0, 0) is at NDC (−1 + 1/W, −1 + 1/H).
    np.testing.assert_allclose(ndc_to_pixel([-1 + 1 / 640, -1 + 1 / 480], 640, 480), [0.5, 0.5])


@pytest.mark.parametrize("args", [(0, 1, 1, 2), (180, 1, 1, 2), (40, 0, 1, 2), (40, 1, 0, 2),
                                  (40, 1, 2, 2), (40, 1, 3, 2), (40, 1, -1, 2)])
def test_perspective_rejects_bad_arguments(args):
    with pytest.raises(ValueError):
        perspective(*args)


def test_perspective_infinite_far_literal():
    # fov 90 -> f = 1; near 0.5; far ignored (None or any value).
    # standard: z_clip = −z − n, w = −z, so z_ndc = 1 − n/d: A = −1, B = −n = −0.5
    # reversed: z_clip = n, w = −z, so z_ndc = n/d: A = 0, B = n = 0.5
    expected_std = [[1, 0, 0, 0], [0, -1, 0, 0], [0, 0, -1, -0.5], [0, 0, -1, 0]]
    expected_rev = [[1, 0, 0, 0], [0, -1, 0, 0], [0, 0, 0, 0.5], [0, 0, -1, 0]]
    np.testing.assert_allclose(perspective(90, 1, 0.5, infinite_far=True), expected_std, atol=1e-15)
    np.testing.assert_allclose(perspective(90, 1, 0.5, 20, infinite_far=True), expected_std, atol=1e-15)
    np.testing.assert_allclose(perspective(90, 1, 0.5, None, reversed_z=True, infinite_far=True),
                               expected_rev, atol=1e-15)
    # Hand values of the reversed infinite depth n/d: 1 at the near plane, ½ at 2n,
    # 10⁻³ at 1000 n, and it stays > 0 (never clipped) however far.
    rev = perspective(40, 1.5, 0.1, reversed_z=True, infinite_far=True)
    for d, z in ((0.1, 1.0), (0.2, 0.5), (100.0, 1e-3), (1e12, 1e-13)):
        assert apply(rev, [0.3, -0.2, -d])[2] == pytest.approx(z, rel=1e-12)
    std = perspective(40, 1.5, 0.1, infinite_far=True)
    assert apply(std, [0, 0, -0.1])[2] == pytest.approx(0.0, abs=1e-15)
    assert apply(std, [0, 0, -0.4])[2] == pytest.approx(0.75)
    # The infinite matrices are the limits of finite ones as far grows.
    np.testing.assert_allclose(perspective(40, 1.5, 0.1, 1e12, reversed_z=True), rev, atol=1e-12)
    np.testing.assert_allclose(perspective(40, 1.5, 0.1, 1e12), std, atol=1e-12)


def test_reversed_infinite_depth_resolution_at_100m():
    # Two planes 1 mm apart at 100 m, near 0.1: reversed infinite depths n/d are
    # 1.00001e-3 and 1e-3, a relative gap of 1e-5, far above float32's step 2⁻²³ ≈ 1.2e-7.
    rev = perspective(40, 1.0, 0.1, reversed_z=True, infinite_far=True)
    near_z = np.float32(apply(rev, [0, 0, -99.999])[2])
    far_z = np.float32(apply(rev, [0, 0, -100.0])[2])
    assert near_z > far_z
    # Standard d24 with far = 1000 cannot separate them: same 24-bit value.
    std = perspective(40, 1.0, 0.1, 1000.0)
    q = [round(apply(std, [0, 0, -d])[2] * (2 ** 24 - 1)) for d in (99.999, 100.0)]
    assert q[1] - q[0] <= 1


def test_perspective_infinite_far_rejects_bad_near():
    for near in (0.0, -1.0, math.inf):
        with pytest.raises(ValueError):
            perspective(40, 1, near, infinite_far=True)
    with pytest.raises(ValueError):
        perspective(40, 1, 1.0)      # a finite projection needs far


def test_window_to_world_hand_computed():
    # Camera at the origin looking down -z (view = identity), fov 90 deg (f = 1), square,
    # near 1, far 3: A = B = -1.5, so view depth z = -2 is z_ndc = (3 - 1.5) / 2 = 0.75.
    view = transforms.look_at((0.0, 0.0, 0.0), (0.0, 0.0, -1.0), (0.0, 1.0, 0.0))
    projection = transforms.perspective(90.0, 1.0, 1.0, 3.0)
    matrix = transforms.window_to_world(view, projection, 200, 200)

    def world(x, y, depth):
        h = matrix @ np.array([x, y, depth, 1.0])
        return h[:3] / h[3]

    np.testing.assert_allclose(world(100.0, 100.0, 0.75), [0.0, 0.0, -2.0], atol=1e-12)
    # Window (0, 0) is the top-left corner: x_ndc = y_ndc = -1, i.e. x = -2 and (y down) y = +2.
    np.testing.assert_allclose(world(0.0, 0.0, 0.75), [-2.0, 2.0, -2.0], atol=1e-12)
    np.testing.assert_allclose(world(200.0, 100.0, 0.0), [1.0, 0.0, -1.0], atol=1e-12)   # near plane


def test_window_to_world_inverts_the_projection():
    view = transforms.look_at((1.0, 2.0, 5.0), (0.0, 0.0, 0.0), (0.0, 1.0, 0.0))
    for reversed_z, infinite in ((False, False), (True, False), (True, True)):
        projection = transforms.perspective(50.0, 4 / 3, 0.5, 30.0, reversed_z=reversed_z, infinite_far=infinite)
        matrix = transforms.window_to_world(view, projection, 640, 480)
        point = np.array([0.3, -0.4, 0.2, 1.0])
        clip = projection @ view @ point
        ndc = clip[:3] / clip[3]
        back = matrix @ np.array([(ndc[0] + 1) * 320, (ndc[1] + 1) * 240, ndc[2], 1.0])
        np.testing.assert_allclose(back[:3] / back[3], point[:3], atol=1e-12)


def test_model_matrices_stack_equals_each_trs_product():
    rng = np.random.default_rng(7)
    count = 50
    scale = rng.uniform(0.2, 3.0, (count, 3)) * rng.choice([-1.0, 1.0], (count, 3))
    axis = rng.normal(size=(count, 3)) * 10.0 ** rng.uniform(-200, 200, (count, 1))
    angle = rng.uniform(-720, 720, count)
    translate = rng.uniform(-5, 5, (count, 3))
    stack = model_matrices(scale, axis, angle, translate)
    for i in range(count):
        direction = axis[i] / np.abs(axis[i]).max()
        product = translation(translate[i]) @ rotation(direction, angle[i]) @ scaling(scale[i])
        np.testing.assert_allclose(stack[i], product, rtol=0, atol=1e-12)
    with pytest.raises(ValueError):
        model_matrices(scale[:1], np.zeros((1, 3)), angle[:1], translate[:1])
