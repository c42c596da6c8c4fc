"""The reference ray caster checked against closed-form values."""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from raycast import (  # noqa: E402
    RayCamera, RayLight, RayMaterial, camera_rays, compare, intersect_flag,
    raycast_flag, raycast_sphere, shade_phong,
)

MAT = RayMaterial()  # kd (0.8,0.3,0.2), ks 0.5, ka 0.2, shininess 50


def centre_pixel(img: np.ndarray) -> np.ndarray:
    return img[img.shape[0] // 2, img.shape[1] // 2]


def test_camera_rays_basis_and_orientation() -> None:
    cam = RayCamera(eye=(0, 0, 4), width=101, height=81)
    o, d = camera_rays(cam)
    assert o.shape == d.shape == (81, 101, 3)
    np.testing.assert_allclose(np.linalg.norm(d, axis=-1), 1.0, atol=1e-15)
    np.testing.assert_allclose(centre_pixel(d), [0, 0, -1], atol=1e-15)
    assert d[0, 50, 1] > 0 and d[-1, 50, 1] < 0  # row 0 is the top
    assert d[40, -1, 0] > 0  # u = vup x w points right
    # Corner pixel centre: x_ndc = 1 - 1/W, y_ndc = 1 - 1/H.
    t = math.tan(math.radians(20))
    want = np.array([(1 - 1 / 101) * t * 101 / 81, (1 - 1 / 81) * t, -1.0])
    np.testing.assert_allclose(d[0, -1], want / np.linalg.norm(want), atol=1e-15)


def test_sphere_centre_pixel_head_on() -> None:
    cam = RayCamera(eye=(0, 0, 4), width=101, height=101)
    # N = L = V = H = +z: colour = ka La + (kd + ks) Le.
    img, mask = raycast_sphere(cam, [RayLight(position=(0, 0, 10), Le=(0.5, 0.5, 0.5))], MAT)
    np.testing.assert_allclose(centre_pixel(img), [0.67, 0.42, 0.37], atol=1e-12)
    assert mask[50, 50] and not mask[0, 0]
    # Full Le saturates red: (0.02 + 1.3, 0.02 + 0.8, 0.02 + 0.7) clamped.
    img, _ = raycast_sphere(cam, [RayLight(position=(0, 0, 10))], MAT)
    np.testing.assert_allclose(centre_pixel(img), [1.0, 0.82, 0.72], atol=1e-12)
    # No lights: the default point light at the eye gives the same geometry.
    img, _ = raycast_sphere(cam, None, MAT)
    np.testing.assert_allclose(centre_pixel(img), [1.0, 0.82, 0.72], atol=1e-12)


def test_two_lights_add_two_ambient_terms() -> None:
    cam = RayCamera(eye=(0, 0, 4), width=11, height=11)
    # Light from behind the sphere: only ambient at the centre (N.L, N.H < 0).
    back = RayLight(direction=(0, 0, -1))
    img, _ = raycast_sphere(cam, [back, back], MAT)
    np.testing.assert_allclose(centre_pixel(img), [0.04, 0.04, 0.04], atol=1e-12)


def test_sphere_silhouette_radius() -> None:
    R, dist, fov, H = 1.0, 4.0, 40.0, 401
    cam = RayCamera(eye=(0, 0, dist), fov=fov, width=481, height=H)
    _, mask = raycast_sphere(cam, None, MAT, radius=R)
    r_px = (H / 2) * (R / math.sqrt(dist**2 - R**2)) / math.tan(math.radians(fov / 2))
    assert abs(mask.sum() / (math.pi * r_px**2) - 1) < 0.01
    # Horizontal extent through the centre row, to within a pixel.
    assert abs(mask[H // 2].sum() - 2 * r_px) <= 1.0


def test_sphere_off_axis_lands_up_and_right() -> None:
    cam = RayCamera(eye=(0, 0, 6), width=120, height=90)
    _, mask = raycast_sphere(cam, None, MAT, centre=(1.0, 0.8, 0.0), radius=0.5)
    rows, cols = np.nonzero(mask)
    assert rows.mean() < 45 and cols.mean() > 60


def test_near_plane_shows_interior_with_flipped_normal() -> None:
    H = 301
    # near = 4 puts the near plane through the sphere centre (z = 0).
    cam = RayCamera(eye=(0, 0, 4), near=4.0, fov=40, width=H, height=H)
    light = RayLight(position=(0, 0, 4), Le=(0.5, 0.5, 0.5))
    img, mask = raycast_sphere(cam, [light], MAT)
    # Centre ray hits the back pole (0,0,-1); outward N = -z faces away, so -N = +z
    # with L = V = +z: ka La + (kd + ks) Le. Unflipped would be ambient only (0.02).
    np.testing.assert_allclose(centre_pixel(img), [0.67, 0.42, 0.37], atol=1e-12)
    # Visible: rays whose far hit has z <= 0, i.e. inside the cone through the
    # equator, tan(alpha) = R / dist.
    r_px = (H / 2) * (1 / 4) / math.tan(math.radians(20))
    assert abs(mask.sum() / (math.pi * r_px**2) - 1) < 0.01
    # Near plane beyond the sphere, or far plane before it: nothing.
    assert not raycast_sphere(RayCamera(eye=(0, 0, 4), near=5.5, width=31, height=31), None, MAT)[1].any()
    assert not raycast_sphere(RayCamera(eye=(0, 0, 4), far=2.9, width=31, height=31), None, MAT)[1].any()


def test_eye_inside_sphere_sees_back_side() -> None:
    cam = RayCamera(eye=(0, 0, 0.5), lookat=(0, 0, -1), near=0.1, width=21, height=21)
    img, mask = raycast_sphere(cam, None, MAT)
    assert mask.all()
    # Hit (0,0,-1), flipped N = +z, light at the eye: full diffuse + specular.
    np.testing.assert_allclose(centre_pixel(img), [1.0, 0.82, 0.72], atol=1e-12)


def _flag_cam(z: float, w: int, h: int) -> RayCamera:
    return RayCamera(eye=(1.0, 0.6, z), lookat=(1.0, 0.6, 0.0), width=w, height=h, near=1.0, far=20.0)


def test_flat_flag_head_on_is_exact_rectangle() -> None:
    w, h, fov = 161, 121, 40.0
    cam = _flag_cam(5.0, w, h)
    img, mask = raycast_flag(cam, None, MAT, D=0.0)
    t = math.tan(math.radians(fov / 2))
    x = 2 * (np.arange(w) + 0.5) / w - 1
    y = 1 - 2 * (np.arange(h) + 0.5) / h
    # Flag spans +-1 in x and +-0.6 in y at distance 5 from the eye.
    want = (np.abs(y)[:, None] * t * 5 <= 0.6) & (np.abs(x)[None, :] * t * (w / h) * 5 <= 1.0)
    np.testing.assert_array_equal(mask, want)
    assert 0 < mask.sum() < mask.size
    np.testing.assert_allclose(centre_pixel(img), [1.0, 0.82, 0.72], atol=1e-12)


@pytest.mark.parametrize("eye_z,toward", [(5.0, 0.8), (-5.0, -0.8)])
def test_flag_front_and_back_hand_formula(eye_z: float, toward: float) -> None:
    # phase makes K u + phase = pi/2 at u = 0.5: there z = D and N = (0,0,1) exactly.
    K, D = 10.0, 0.1
    cam = _flag_cam(eye_z, 21, 21)
    light = RayLight(direction=(0, 0.6, toward))
    img, mask = raycast_flag(cam, [light], MAT, D=D, K=K, phase=math.pi / 2 - K / 2)
    assert mask[10, 10]
    # Viewer-side normal n = (0,0,sign): N.L = 0.8, V = n, N.H = 1.8/sqrt(3.6) = 3/sqrt(10),
    # N.H^50 = 0.9^25 = 0.0717897988; colour = 0.02 + kd*0.8 + 0.5*0.0717897988.
    spec = 0.5 * 0.9**25
    np.testing.assert_allclose(centre_pixel(img), [0.66 + spec, 0.26 + spec, 0.18 + spec], atol=1e-12)
    assert abs(spec - 0.0358948994) < 1e-9


def test_flag_from_behind_at_known_point_uses_flipped_normal() -> None:
    # A general point: hit the flag at u = 0.3 along the axis-aligned ray from behind.
    W, Hf, D, K, phase = 2.0, 1.2, 0.2, 10.0, 0.4
    u0 = 0.3
    zp = D * math.sin(K * u0 + phase)
    cam = RayCamera(eye=(u0 * W, 0.6, -4.0), lookat=(u0 * W, 0.6, 0.0), width=21, height=21)
    img, mask = raycast_flag(cam, None, MAT, W=W, H=Hf, D=D, K=K, phase=phase)
    n = np.array([-K * D * math.cos(K * u0 + phase), 0.0, W])
    n /= np.linalg.norm(n)
    N = -n  # viewer at -z sees the back
    p = np.array([u0 * W, 0.6, zp])
    V = np.array([u0 * W, 0.6, -4.0]) - p
    V /= np.linalg.norm(V)
    L = V  # default light at the eye
    ndl = max(N @ L, 0.0)
    ndh = max(N @ V, 0.0)
    want = 0.02 + np.array([0.8, 0.3, 0.2]) * ndl + 0.5 * ndh**50
    np.testing.assert_allclose(centre_pixel(img), np.clip(want, 0, 1), atol=1e-12)
    # Sanity: the flipped normal matters (unflipped gives ambient only).
    assert ndl > 0.5 and (n @ L) < 0


def test_flag_root_finder_matches_brute_force() -> None:
    rng = np.random.default_rng(1234)
    n = 400
    W, Hf, D, K, phase = 2.0, 1.2, 0.3, 10.0, 0.7
    tr = np.array([0.3, -0.2, 0.5])
    # Eyes all around (some in front, some behind, some grazing), aimed at the flag.
    o = rng.uniform([-3, -2, -4], [5, 3, 5], size=(n, 3))
    target = tr + rng.uniform([-0.2, -0.1, -D], [W + 0.2, Hf + 0.1, D], size=(n, 3))
    d = target - o
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    tmin, tmax = np.full(n, 0.05), np.full(n, 15.0)
    t = intersect_flag(o, d, tmin, tmax, W, Hf, D, K, phase, tr)

    ts = np.linspace(0.05, 15.0, 150_001)
    brute_hit, brute_t, n_multi = np.zeros(n, bool), np.zeros(n), 0
    for s in range(0, n, 25):  # chunks keep the dense samples' memory small
        oc, dc = o[s:s + 25], d[s:s + 25]
        p = oc[:, None, :] + ts[None, :, None] * dc[:, None, :]
        u = (p[..., 0] - tr[0]) / W
        v = (p[..., 1] - tr[1]) / Hf
        f = p[..., 2] - tr[2] - D * np.sin(K * u + phase)
        ok = (u >= 0) & (u <= 1) & (v >= 0) & (v <= 1)
        cross = ok[:, :-1] & ok[:, 1:] & (np.sign(f[:, :-1]) != np.sign(f[:, 1:]))
        brute_hit[s:s + 25] = cross.any(axis=1)
        brute_t[s:s + 25] = ts[np.argmax(cross, axis=1)]
        n_multi += int((cross.sum(axis=1) > 1).sum())
    step = ts[1] - ts[0]

    hit = np.isfinite(t)
    assert 50 < hit.sum() < n  # a real mix of hits and misses
    assert n_multi > 20  # many rays cross the wave several times: the FIRST root matters
    np.testing.assert_array_equal(hit, brute_hit)
    assert np.all(np.abs(t[hit] - brute_t[hit]) <= step)
    # And t is a root to ~1e-12.
    ph = o[hit] + t[hit, None] * d[hit]
    res = ph[:, 2] - tr[2] - D * np.sin(K * (ph[:, 0] - tr[0]) / W + phase)
    assert np.abs(res).max() < 1e-12


def test_flag_root_finder_degenerate_rays() -> None:
    o = np.array([[1.0, 0.6, 5.0],   # parallel to z (dx = 0): f linear in t
                  [-1.0, 0.6, 0.05],  # parallel to x, inside the wave's slab
                  [-1.0, 0.6, 0.5],   # parallel to x, above the wave: miss
                  [1.0, 2.0, 5.0]])   # misses in v
    d = np.array([[0, 0, -1.0], [1.0, 0, 0], [1.0, 0, 0], [0, 0, -1.0]])
    t = intersect_flag(o, d, np.zeros(4), np.full(4, 20.0), D=0.1, K=10.0, phase=0.0)
    assert abs(t[0] - (5.0 - 0.1 * math.sin(5.0))) < 1e-12
    # Row 2: first x in [0, 2] with 0.05 = 0.1 sin(5 x): x = asin(0.5)/5.
    assert abs(t[1] - (1.0 + math.asin(0.5) / 5.0)) < 1e-12
    assert np.isnan(t[2]) and np.isnan(t[3])


def test_shade_phong_two_sided_and_directional() -> None:
    p = np.zeros((2, 3))
    nrm = np.array([[0, 0, 1.0], [0, 0, 1.0]])
    out = shade_phong(p, nrm, (0, 0, 3), [RayLight(direction=(0, 0, 2), Le=(0.5,) * 3)], MAT,
                      np.array([True, False]))
    np.testing.assert_allclose(out, [[0.67, 0.42, 0.37], [0.02, 0.02, 0.02]], atol=1e-12)


def test_compare_self_and_shifted() -> None:
    cam = RayCamera(eye=(0, 0, 4), width=96, height=72)
    img, mask = raycast_sphere(cam, None, MAT, background=(0.1, 0.2, 0.3))
    same = compare(img, img, mask)
    assert same["mean_abs_error"] == 0.0 and same["max_abs_error"] == 0.0 and same["iou"] == 1.0
    assert same["n_render"] == same["n_ref"] == mask.sum() > 0 and same["n_band"] > 0
    q = compare(np.round(img * 255).astype(np.uint8), img, mask)
    assert q["iou"] == 1.0 and q["max_abs_error"] <= 0.5 / 255 + 1e-12
    shifted = compare(np.roll(np.round(img * 255).astype(np.uint8), 4, axis=1), img, mask)
    assert shifted["iou"] < 0.9 and shifted["mean_abs_error"] > 0.01
    assert shifted["n_compared"] < same["n_compared"]
    # Band exclusion: n_compared + interior-excluded pixels add up.
    assert same["n_compared"] == (mask & ~_band(mask)).sum()
    with pytest.raises(ValueError):
        compare(img[:, :-1], img, mask)


def _band(m: np.ndarray) -> np.ndarray:
    """Brute-force 3x3 non-uniform neighbourhood, for checking compare()."""
    out = np.zeros_like(m)
    Hh, Ww = m.shape
    for j in range(Hh):
        for i in range(Ww):
            win = m[max(j - 1, 0):j + 2, max(i - 1, 0):i + 2]
            out[j, i] = win.any() != win.all()
    return out
