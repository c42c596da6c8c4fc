"""The reference ray caster (vkpipe.reference) checked against closed-form values."""
from __future__ import annotations

import math

import numpy as np
import pytest

from vkpipe.reference.raycast import (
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


# ---------------------------------------------------------------------------
# Transforms, more surfaces, scenes (raycast_scene), npr, textures, transparency

from vkpipe.reference.raycast import (  # noqa: E402
    CHECKER_A, CHECKER_B, RayObject, Transform, checker_colour, checker_index, checker_interior,
    intersect_surface, model_matrix, raycast_scene, rotation_matrix, shade_npr,
)
from vkpipe.shapes.flag import flag_ray_roots  # noqa: E402

KD, KS, KA = np.array(MAT.kd), np.array(MAT.ks), np.array(MAT.ka)


def test_rotation_is_right_handed_and_model_matrix_is_trs() -> None:
    np.testing.assert_allclose(rotation_matrix((0, 0, 1), 90) @ [1, 0, 0], [0, 1, 0], atol=1e-15)
    np.testing.assert_allclose(rotation_matrix((1, 0, 0), 90) @ [0, 1, 0], [0, 0, 1], atol=1e-15)
    np.testing.assert_allclose(rotation_matrix((0, 2, 0), 90) @ [0, 0, 1], [1, 0, 0], atol=1e-15)
    axis, ang, s, tr = (1.0, -2.0, 0.5), 37.0, (2.0, 0.5, 3.0), (0.3, -1.0, 2.0)
    M = model_matrix(s, (axis, ang), tr)
    p = np.array([0.7, -0.2, 1.1])
    # Scale, then rotate, then translate.
    np.testing.assert_allclose(M[:3, :3] @ p + M[:3, 3], rotation_matrix(axis, ang) @ (np.array(s) * p) + tr,
                               atol=1e-14)
    T = Transform.from_srt(s, (axis, ang), tr)
    np.testing.assert_allclose(T.inverse, np.linalg.inv(M)[:3, :3], atol=1e-14)
    np.testing.assert_allclose(T.point_to_world(p[None]), (M @ np.append(p, 1))[None, :3], atol=1e-14)


def _torus_f(q: np.ndarray, R: float, r: float) -> np.ndarray:
    return (np.sum(q * q, axis=-1) + R * R - r * r) ** 2 - 4 * R * R * (q[..., 0] ** 2 + q[..., 1] ** 2)


@pytest.mark.parametrize("transformed", [False, True])
def test_torus_all_roots_match_brute_force(transformed: bool) -> None:
    rng = np.random.default_rng(7 + transformed)
    R, r, n = 1.0, 0.35, 300
    srt = ((1.3, 0.8, 1.0), ((1.0, 2.0, -0.5), 50.0), (0.2, -0.3, 0.4)) if transformed else \
        ((1.0, 1.0, 1.0), ((0.0, 1.0, 0.0), 0.0), (0.0, 0.0, 0.0))
    M = model_matrix(*srt)
    Minv = np.linalg.inv(M)
    # Rays from all around to points near the torus; a third from near its
    # mid-plane through the far side of the tube, so many cross it 4 times.
    oq = rng.uniform(-4, 4, size=(n, 3))
    oq[: n // 3, 2] = rng.uniform(-0.15, 0.15, n // 3)
    phi = rng.uniform(0, 2 * np.pi, n)
    rad = R + rng.uniform(-1.5 * r, 1.5 * r, n)
    tq = np.stack([rad * np.cos(phi), rad * np.sin(phi), rng.uniform(-r, r, n)], axis=1)
    tq[: n // 3, 2] *= 0.2
    o = oq @ M[:3, :3].T + M[:3, 3]
    tgt = tq @ M[:3, :3].T + M[:3, 3]
    d = tgt - o
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    tmin, tmax = np.full(n, 0.01), np.full(n, 14.0)
    h = intersect_surface("torus", {"R": R, "r": r}, o, d, tmin, tmax, Transform.from_srt(*srt))
    assert h.t.shape == (n, 4)

    ts = np.linspace(0.01, 14.0, 140_001)
    step = ts[1] - ts[0]
    counts = np.zeros(n, int)
    for s in range(0, n, 20):
        p = o[s:s + 20, None, :] + ts[None, :, None] * d[s:s + 20, None, :]
        f = _torus_f(p @ Minv[:3, :3].T + Minv[:3, 3], R, r)
        cross = np.sign(f[:, :-1]) != np.sign(f[:, 1:])
        for j in range(cross.shape[0]):
            bt = ts[:-1][cross[j]]
            counts[s + j] = bt.size
            got = h.t[s + j][np.isfinite(h.t[s + j])]
            assert got.size == bt.size, (s + j, got, bt)
            assert np.all(np.abs(got - bt) <= step + 1e-12)
    assert (counts == 4).sum() > 20 and (counts == 2).sum() > 20 and (counts == 0).sum() > 10
    # Each t is a root to near double precision, and the hit data agree with it.
    ok = h.valid
    q = h.p[ok] @ Minv[:3, :3].T + Minv[:3, 3]
    assert np.abs(_torus_f(q, R, r)).max() < 1e-12
    np.testing.assert_allclose(h.p[ok], (o[:, None] + h.t[..., None] * d[:, None])[ok], atol=0)
    # Normals: the world gradient of f(M^-1 p) (independent of the code's tube-centre formula).
    g = 4 * (np.sum(q * q, axis=1) + R * R - r * r)[:, None] * q - 8 * R * R * q * [1, 1, 0]
    gw = g @ Minv[:3, :3]
    gw /= np.linalg.norm(gw, axis=1, keepdims=True)
    np.testing.assert_allclose(h.n[ok], gw, atol=1e-9)
    # Alternating front/back along each ray from outside: entering, leaving, ...
    first = h.front[:, 0][ok[:, 0]]
    assert first.mean() > 0.9


def test_torus_head_on_hole_and_exact_centre_row() -> None:
    Wd, R, r, dist = 201, 1.0, 0.3, 5.0
    cam = RayCamera(eye=(0, 0, dist), fov=40, width=Wd, height=Wd)
    _, mask = raycast_scene(cam, None, [RayObject("torus", {"R": R, "r": r})])
    c = Wd // 2
    assert not mask[c, c]  # the ray through the hole's centre misses
    assert not mask[c - 3:c + 4, c - 3:c + 4].any()
    # The centre row lies in the plane y = 0, where the torus is two circles of
    # radius r around (+-R, 0, 0): a ray hits iff it passes within r of a centre.
    o, d = camera_rays(cam)
    dx, dz = d[c, :, 0], d[c, :, 2]
    assert np.all(d[c, :, 1] == 0)
    dists = np.min([np.abs((sx * R - 0.0) * dz - (0.0 - dist) * dx) for sx in (-1, 1)], axis=0)
    assert np.all(np.abs(dists - r) > 1e-9)
    np.testing.assert_array_equal(mask[c], dists <= r)
    assert mask[c].sum() > 20


def test_torus_outer_equator_colour_by_hand() -> None:
    # Rotating 90 degrees about +x takes model +y to world +z (right-handed), so
    # the centre ray along -z hits the outer equator at u = 0.25, v = 0.
    R, r, tr = 1.0, 0.3, np.array([0.4, -0.2, 0.3])
    cam = RayCamera(eye=tuple(tr + [0, 0, 5]), lookat=tuple(tr), width=21, height=21)
    Ld = np.array([0.3, 0.4, 1.0])
    img, mask, uv = raycast_scene(cam, [RayLight(direction=tuple(Ld))],
                                  [RayObject("torus", {"R": R, "r": r}, rotate=((1, 0, 0), 90), translate=tuple(tr))],
                                  return_uv=True)
    N = V = np.array([0.0, 0.0, 1.0])
    L = Ld / np.linalg.norm(Ld)
    Hv = (L + V) / np.linalg.norm(L + V)
    want = KA * 0.1 + KD * (N @ L) + KS * (N @ Hv) ** 50
    assert mask[10, 10]
    np.testing.assert_allclose(centre_pixel(img), np.clip(want, 0, 1), atol=1e-12)
    np.testing.assert_allclose(centre_pixel(uv), [0.25, 0.0], atol=1e-12)


def test_cylinder_hits_normals_and_open_ends() -> None:
    R, h = 1.0, 2.0
    o = np.array([[3.0, 0.2, 0.5],     # from outside at an angle, through both sides
                  [0.3, 0.1, 1.5],     # in through the open top, out through the side
                  [0.2, -0.1, 5.0],    # along the axis: through both open ends
                  [3.0, 0.0, 2.0]])    # passes above the top rim
    d = np.array([[-1.0, -0.1, -0.2], [0.4, 0.05, -1.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]])
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    hits = intersect_surface("cylinder", {"radius": R, "height": h}, o, d, np.zeros(4), np.full(4, 50.0))
    np.testing.assert_array_equal(hits.valid.sum(axis=1), [2, 1, 0, 0])
    # Closed form: |o_xy + t d_xy|^2 = R^2.
    a, b, c = d[0, :2] @ d[0, :2], o[0, :2] @ d[0, :2], o[0, :2] @ o[0, :2] - R * R
    t0 = np.array([-b - math.sqrt(b * b - a * c), -b + math.sqrt(b * b - a * c)]) / a
    np.testing.assert_allclose(hits.t[0], t0, atol=1e-12)
    p = hits.p[0]
    np.testing.assert_allclose(hits.n[0], np.c_[p[:, :2] / R, [0, 0]], atol=1e-12)
    assert hits.front[0].tolist() == [True, False]  # outside of the near wall, inside of the far one
    assert not hits.front[1, 0]  # seen from inside
    z = o[1, 2] + hits.t[1, 0] * d[1, 2]
    assert -h / 2 <= z <= h / 2
    np.testing.assert_allclose(hits.uv[0, :, 1], p[:, 2] / h + 0.5, atol=1e-12)


def test_cylinder_in_scene_transformed_shows_two_walls_with_cull_none() -> None:
    # Axis turned to world y; looking down the axis from above: the ring of the
    # wall, seen from inside (flipped normal), and the hole through both ends.
    cam = RayCamera(eye=(0, 6, 0), lookat=(0, 0, 0), vup=(0, 0, -1), width=101, height=101)
    obj = RayObject("cylinder", {"radius": 1.0, "height": 2.0}, rotate=((1, 0, 0), -90))
    _, mask = raycast_scene(cam, None, [obj])
    assert not mask[50, 50] and mask.any()
    _, mask_back = raycast_scene(cam, None, [RayObject(**{**obj.__dict__, "cull": "back"})])
    assert not mask_back.any()  # only the inside of the wall is visible from here


def test_plane_uv_at_known_pixels_and_culling() -> None:
    w, h, Wd, Hd = 4.0, 3.0, 64, 48
    cam = RayCamera(eye=(0, 5, 0), lookat=(0, 0, 0), vup=(0, 0, -1), width=Wd, height=Hd)
    img, mask, uv = raycast_scene(cam, None, [RayObject("plane", {"width": w, "height": h})], return_uv=True)
    # Right = +x, image up = -z; the plane is 5 below the eye.
    t = math.tan(math.radians(20))
    xn = 2 * (np.arange(Wd) + 0.5) / Wd - 1
    yn = 1 - 2 * (np.arange(Hd) + 0.5) / Hd
    u = np.broadcast_to(0.5 + 5 * xn[None, :] * t * (Wd / Hd) / w, (Hd, Wd))
    v = np.broadcast_to(0.5 + 5 * yn[:, None] * t / h, (Hd, Wd))
    inside = (u >= 0) & (u <= 1) & (v >= 0) & (v <= 1)
    np.testing.assert_array_equal(mask, inside)
    assert 0 < inside.sum() < inside.size
    np.testing.assert_allclose(uv[inside], np.stack([u, v], -1)[inside], atol=1e-12)
    assert np.isnan(uv[~inside]).all()
    # Seen from below: the back (cull "none" default for open surfaces), or nothing with cull "back".
    below = RayCamera(eye=(0, -5, 0), lookat=(0, 0, 0), vup=(0, 0, -1), width=Wd, height=Hd)
    img_b, mask_b = raycast_scene(below, None, [RayObject("plane", {"width": w, "height": h})])
    assert mask_b.sum() == inside.sum()
    small = RayCamera(eye=(0, -5, 0), lookat=(0, 0, 0), vup=(0, 0, -1), width=21, height=21)
    img_b, _ = raycast_scene(small, None, [RayObject("plane", {"width": w, "height": h})])
    # Centre: flipped normal -y = V = L (light at the eye).
    np.testing.assert_allclose(centre_pixel(img_b), np.clip(0.02 + KD + KS, 0, 1), atol=1e-12)
    assert not raycast_scene(below, None, [RayObject("plane", {"width": w, "height": h}, cull="back")])[1].any()


def test_ellipsoid_normal_is_the_implicit_gradient() -> None:
    rng = np.random.default_rng(3)
    abc = np.array([1.5, 0.7, 1.1])
    rot, tr = ((1.0, 2.0, 3.0), 35.0), np.array([0.3, -0.4, 0.2])
    Rm = rotation_matrix(*rot)
    n = 500
    o = rng.normal(size=(n, 3))
    o = 6 * o / np.linalg.norm(o, axis=1, keepdims=True) + tr
    d = tr + rng.uniform(-1.2, 1.2, size=(n, 3)) - o
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    h = intersect_surface("sphere", {"radius": 1.0}, o, d, np.zeros(n), np.full(n, 20.0),
                          Transform.from_srt(tuple(abc), rot, tuple(tr)))
    ok = h.valid
    assert 100 < ok[:, 0].sum() < n and np.array_equal(ok[:, 0], ok[:, 1])
    q = (h.p[ok] - tr) @ Rm  # R^T (p - T): ellipsoid coordinates
    np.testing.assert_allclose(np.sum((q / abc) ** 2, axis=1), 1.0, atol=1e-12)
    g = Rm @ (q / abc ** 2).T  # world gradient of x^2/a^2 + y^2/b^2 + z^2/c^2
    g = (g / np.linalg.norm(g, axis=0)).T
    np.testing.assert_allclose(h.n[ok], g, atol=1e-12)
    assert h.front[ok[:, 0], 0].all() and not h.front[ok[:, 1], 1].any()


def test_scene_sphere_and_flag_agree_with_the_single_surface_casters() -> None:
    cam = RayCamera(eye=(0.5, 0.2, 4), width=80, height=60)
    lights = [RayLight(position=(3, 4, 5))]
    ref, rmask = raycast_sphere(cam, lights, MAT, centre=(0.3, -0.2, 0.1), radius=0.8)
    img, mask = raycast_scene(cam, lights, [RayObject("sphere", {"radius": 0.8}, MAT, translate=(0.3, -0.2, 0.1))])
    np.testing.assert_array_equal(mask, rmask)
    np.testing.assert_allclose(img, ref, atol=1e-12)
    cam = RayCamera(eye=(1.5, 0.4, -3), lookat=(0.7, 0.3, 0.2), width=80, height=60)
    ref, rmask = raycast_flag(cam, lights, MAT, D=0.2, phase=0.4, translate=(0.2, -0.3, 0.2))
    img, mask = raycast_scene(cam, lights, [RayObject("flag", {"D": 0.2, "phase": 0.4}, MAT, translate=(0.2, -0.3, 0.2))])
    np.testing.assert_array_equal(mask, rmask)
    np.testing.assert_allclose(img, ref, atol=1e-10)


def test_flag_all_roots_match_brute_force_counts() -> None:
    rng = np.random.default_rng(99)
    n, W, Hf, D, K, ph = 120, 2.0, 1.2, 0.3, 10.0, 0.7
    o = rng.uniform([-3, -2, -4], [5, 3, 5], size=(n, 3))
    tgt = rng.uniform([-0.2, -0.1, -D], [W + 0.2, Hf + 0.1, D], size=(n, 3))
    d = tgt - o
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    roots = flag_ray_roots(o, d, np.full(n, 0.05), np.full(n, 15.0), W, Hf, D, K, ph)
    np.testing.assert_array_equal(roots[:, 0], intersect_flag(o, d, np.full(n, 0.05), np.full(n, 15.0),
                                                              W, Hf, D, K, ph))
    ts = np.linspace(0.05, 15.0, 150_001)
    p = o[:, None, :] + ts[None, :, None] * d[:, None, :]
    u, v = p[..., 0] / W, p[..., 1] / Hf
    f = p[..., 2] - D * np.sin(K * u + ph)
    ok = (u >= 0) & (u <= 1) & (v >= 0) & (v <= 1)
    cross = ok[:, :-1] & ok[:, 1:] & (np.sign(f[:, :-1]) != np.sign(f[:, 1:]))
    counts = np.isfinite(roots).sum(axis=1)
    np.testing.assert_array_equal(counts, cross.sum(axis=1))
    assert counts.max() >= 3
    for j in np.nonzero(counts)[0]:
        assert np.all(np.abs(roots[j, :counts[j]] - ts[:-1][cross[j]]) <= ts[1] - ts[0])


def _two_spheres(front_opacity: float, cull: str | None = None, swap: bool = False):
    back_mat = RayMaterial(kd=(0.2, 0.6, 0.3), ks=(0.1, 0.1, 0.1), ka=(0.3, 0.3, 0.3))
    objs = [RayObject("sphere", {"radius": 0.5}, MAT, cull=cull, opacity=front_opacity, translate=(0, 0, 2)),
            RayObject("sphere", {"radius": 1.0}, back_mat)]
    if swap:
        objs = objs[::-1]
    cam = RayCamera(eye=(0, 0, 6), width=41, height=41)
    return raycast_scene(cam, [RayLight(position=(0, 0, 10))], objs)


def test_translucent_sphere_over_opaque_hand_composite() -> None:
    # Centre ray: N = L = V = +z on every hit (the inner back face flipped too).
    c_front = np.clip(0.1 * KA + KD + KS, 0, 1)                           # [1, 0.82, 0.72]
    c_back = np.clip(0.1 * np.array([0.3] * 3) + np.array([0.2, 0.6, 0.3]) + 0.1, 0, 1)
    img, mask = _two_spheres(0.5)
    np.testing.assert_allclose(centre_pixel(img), 0.5 * c_front + 0.5 * c_back, atol=1e-12)
    # Culling off: the translucent sphere's own back face composites too.
    img_n, _ = _two_spheres(0.5, cull="none")
    np.testing.assert_allclose(centre_pixel(img_n), 0.5 * c_front + 0.5 * (0.5 * c_front + 0.5 * c_back),
                               atol=1e-12)
    # Object order in the list does not matter; opaque in front hides the other completely.
    np.testing.assert_allclose(_two_spheres(0.5, swap=True)[0], img, atol=0)
    np.testing.assert_allclose(centre_pixel(_two_spheres(1.0)[0]), c_front, atol=1e-12)
    # Where only the translucent sphere's rim is over the background: blended with black.
    assert mask.sum() == _two_spheres(1.0)[1].sum()


def test_translucent_torus_composites_every_layer_in_t_order() -> None:
    # Edge-on torus, centre row through both tubes: up to 4 layers over a white background.
    cam = RayCamera(eye=(0, 0, 5), width=61, height=61)
    tor = RayObject("torus", {"R": 1.0, "r": 0.3}, rotate=((1, 0, 0), 90), opacity=0.4, cull="none")
    bg = (1.0, 1.0, 1.0)
    img, mask = raycast_scene(cam, None, [tor], background=bg)
    o, d = (a.reshape(-1, 3) for a in camera_rays(cam))
    tmin, tmax = np.full(len(o), 1.0), np.full(len(o), 20.0)
    h = intersect_surface("torus", tor.params, o, d, tmin / -d[:, 2], tmax / -d[:, 2],
                          Transform.from_srt(1.0, tor.rotate))
    assert (h.valid.sum(axis=1) == 4).sum() > 10
    want = np.ones((len(o), 3))
    for j in range(3, -1, -1):  # slots are sorted by t: far to near
        ok = h.valid[:, j]
        c = shade_phong(h.p[ok, j], h.n[ok, j], cam.eye, None, MAT, h.front[ok, j])
        want[ok] = 0.4 * c + 0.6 * want[ok]
    np.testing.assert_allclose(img.reshape(-1, 3), want, atol=1e-12)
    np.testing.assert_array_equal(mask.ravel(), h.valid.any(axis=1))


def test_npr_known_pixels() -> None:
    Wd = 201
    cam = RayCamera(eye=(0, 0, 4), width=Wd, height=Wd)
    img, mask = raycast_scene(cam, None, [RayObject("sphere", material=MAT, shading="npr")])
    np.testing.assert_allclose(centre_pixel(img), KD, atol=1e-15)  # lit: 1 kd
    # Centre row by hand: unit sphere, light at the eye.
    o, d = camera_rays(cam)
    dr = d[Wd // 2]
    b = dr @ np.array([0, 0, 4.0])
    disc = b * b - 15.0
    hitr = disc >= 0
    t = -b - np.sqrt(np.where(hitr, disc, 0))
    p = np.array([0, 0, 4.0]) + t[:, None] * dr
    V = (np.array([0, 0, 4.0]) - p) / np.linalg.norm(np.array([0, 0, 4.0]) - p, axis=1, keepdims=True)
    ndv = np.sum(p * V, axis=1)
    want = np.where((np.abs(ndv) < 0.2)[:, None], 0.0, np.where((ndv > 0.5)[:, None], 1.0, 0.5) * KD)
    np.testing.assert_array_equal(mask[Wd // 2], hitr)
    np.testing.assert_allclose(img[Wd // 2][hitr], want[hitr], atol=1e-12)
    sil = hitr & (np.abs(ndv) < 0.2)
    assert sil.sum() >= 2 and np.all(img[Wd // 2][sil] == 0)  # black silhouette on both sides
    assert np.any(hitr & (np.abs(ndv) >= 0.2) & (ndv <= 0.5))  # a dark band too
    # Light from +x: the centre is dark (N.L = 0): 0.5 kd; the right side is lit.
    img2, _ = raycast_scene(cam, [RayLight(direction=(1, 0, 0)), RayLight(direction=(-1, 0, 0))],
                            [RayObject("sphere", material=MAT, shading="npr")])
    np.testing.assert_allclose(centre_pixel(img2), 0.5 * KD, atol=1e-15)  # first light only
    right = np.nonzero(hitr)[0].max() - 8
    assert abs(ndv[right]) >= 0.2 and p[right, 0] > 0.5
    np.testing.assert_allclose(img2[Wd // 2, right], KD, atol=1e-15)


def test_shade_npr_back_face_and_texture() -> None:
    p = np.zeros((3, 3))
    n = np.array([[0, 0, 1.0]] * 3)
    tex = RayMaterial(kd=(0.8, 0.6, 0.4), texture=("checker", 2, 2))
    out = shade_npr(p, n, (0, 0, -3), None, tex, np.array([False, False, True]),
                    uv=np.array([[0.1, 0.1], [0.6, 0.1], [0.1, 0.1]]))
    # Back faces (eye at -z) use -N: lit. A front face facing away: |N.V| = 1, N.L = -1: dark.
    np.testing.assert_allclose(out, [[0.8, 0.6, 0.4], np.multiply(0.25, [0.8, 0.6, 0.4]),
                                     np.multiply(0.5, [0.8, 0.6, 0.4])], atol=1e-15)


def test_checker_colours_at_known_uv() -> None:
    uv = np.array([[0.05, 0.05], [0.15, 0.05], [0.05, 0.3], [0.99, 0.1], [1.0, 1.0], [0.0, 1.0], [0.5, 0.5]])
    A, B = list(CHECKER_A), list(CHECKER_B)
    assert A == [1.0, 1.0, 1.0] and B == [0.25, 0.25, 0.25]
    # 8 x 4: (iu, iv) = (0,0) (1,0) (0,1) (7,0) (7,3) (0,3) (4,2).
    np.testing.assert_array_equal(checker_colour(uv, 8, 4), [A, B, B, B, A, B, A])
    idx = checker_index(np.array([[[0.05, 0.05], [np.nan, np.nan]]]), 8, 4)
    np.testing.assert_array_equal(idx, [[0, -1]])


def test_textured_plane_pixels_and_interior_mask() -> None:
    w, h, Wd, Hd, nu, nv = 4.0, 3.0, 96, 72, 8, 6
    cam = RayCamera(eye=(0, 5, 0), lookat=(0, 0, 0), vup=(0, 0, -1), width=Wd, height=Hd)
    mat = RayMaterial(kd=(0.6, 0.5, 0.4), ks=(0, 0, 0), ka=(0.5, 0.5, 0.5))
    light = RayLight(direction=(0, 1, 0))  # N.L = 1 everywhere
    img, mask, uv = raycast_scene(cam, [light], [RayObject("plane", {"width": w, "height": h}, mat,
                                                           texture=("checker", nu, nv))], return_uv=True)
    tex = checker_colour(uv[mask], nu, nv)
    np.testing.assert_allclose(img[mask], (0.05 + np.array(mat.kd)) * tex, atol=1e-12)
    assert {tuple(c) for c in np.round(img[mask], 12)} == {(0.65, 0.55, 0.45), (0.1625, 0.1375, 0.1125)}
    idx = checker_index(uv, nu, nv)
    inner = checker_interior(idx)
    assert 0 < inner.sum() < mask.sum() and not (inner & ~mask).any()
    # Interior pixels: every 3x3 neighbour has the same square, hence the same colour.
    j, i = np.nonzero(inner)
    for dj in (-1, 0, 1):
        for di in (-1, 0, 1):
            np.testing.assert_array_equal(img[j + dj, i + di], img[j, i])
    # The first square (u, v near 0: bottom-left of the image) is colour A.
    np.testing.assert_array_equal(idx[mask].min(), 0)


def test_front_culling_shows_the_inside() -> None:
    cam = RayCamera(eye=(0, 0, 4), width=21, height=21)
    img, mask = raycast_scene(cam, None, [RayObject("sphere", material=MAT, cull="front")])
    # The back pole, lit with the flipped normal +z, light at the eye.
    np.testing.assert_allclose(centre_pixel(img), [1.0, 0.82, 0.72], atol=1e-12)
    assert mask.sum() == raycast_sphere(cam, None, MAT)[1].sum()


def test_compare_with_explicit_render_mask() -> None:
    cam = RayCamera(eye=(0, 0, 4), width=48, height=36)
    img, mask = raycast_sphere(cam, None, MAT)
    blank = np.zeros_like(img)
    res = compare(blank, img, mask, render_mask=mask)
    assert res["iou"] == 1.0 and res["max_abs_error"] > 0.5
    with pytest.raises(ValueError):
        compare(img, img, mask, render_mask=mask[:, :-1])


def test_mixed_scene_is_finite_and_covered() -> None:
    # (Speed is measured in benchmarks, never asserted here.)
    cam = RayCamera(eye=(0, 2, 5), width=256, height=256)
    objs = [RayObject("torus", rotate=((1, 0, 0), 60), opacity=0.5, cull="none"),
            RayObject("sphere", {"radius": 0.5}, scale=(1, 2, 1)),
            RayObject("plane", {"width": 6, "height": 6}, translate=(0, -1, 0), texture=("checker", 8, 8))]
    img, mask = raycast_scene(cam, [RayLight(position=(3, 5, 4))], objs)
    assert mask.mean() > 0.3 and np.isfinite(img).all()
