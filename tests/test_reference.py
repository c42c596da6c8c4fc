"""vkpipe.reference: the exact ray-cast renderer of whole scenes, checked against
closed-form values, brute-force sampling and very fine tessellations (its own
error is documented in docs/accuracy.md)."""
from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from vkpipe.compare import compare_images
from vkpipe.imageio import read_image, write_png
from vkpipe.reference import render_reference, to_uint8, trace_scene
from vkpipe.reference.geometry import intersect_surface, mobius_coords
from vkpipe.reference.raycast import RayCamera, RayObject, covered_at, raycast_scene
from vkpipe.reference.render import srgb_encode
from vkpipe.scene import scene_from_dict

KD, KS, KA = np.array([0.8, 0.3, 0.2]), np.array([0.5, 0.5, 0.5]), np.array([0.2, 0.2, 0.2])


def scene(objects, lights=None, camera=None, **image):
    data = {"image": {"width": 101, "height": 101, **image},
            "camera": camera or {"eye": [0.0, 0.0, 4.0]}, "object": objects}
    if lights is not None:
        data["light"] = lights
    return scene_from_dict(data)


def test_sphere_pixel_at_a_known_angle_closed_form():
    W = H = 101
    sc = scene([{"surface": "sphere"}], lights=[{"position": [5.0, 5.0, 5.0]}])
    img = render_reference(sc)
    assert img.shape == (H, W, 3) and img.dtype == np.float64
    t = math.tan(math.radians(20))
    eye = np.array([0.0, 0.0, 4.0])
    checked = 0
    for i, j in ((50, 50), (70, 40), (33, 61), (62, 20), (50, 82)):
        d = np.array([(2 * (i + 0.5) / W - 1) * t, (1 - 2 * (j + 0.5) / H) * t, -1.0])
        d /= np.linalg.norm(d)
        b, c = eye @ d, eye @ eye - 1.0
        assert b * b - c > 0, (i, j)
        p = eye + (-b - math.sqrt(b * b - c)) * d          # the near root of |o + s d| = 1
        n = p                                               # unit sphere: the normal is the point
        incidence = math.degrees(math.acos(-d @ n))        # the angle the test is "at"
        L = np.array([5.0, 5.0, 5.0]) - p
        L /= np.linalg.norm(L)
        V = -d
        Hv = (L + V) / np.linalg.norm(L + V)
        want = KA * 0.1 + (KD * max(n @ L, 0.0) + KS * max(n @ Hv, 0.0) ** 50)
        np.testing.assert_allclose(img[j, i], np.clip(want, 0, 1), atol=1e-12, err_msg=f"{incidence:.1f} deg")
        checked += 1
    assert checked == 5
    # The centre pixel (incidence 0) is clamped red; the silhouette is the exact circle.
    r_px = (H / 2) * (1 / math.sqrt(15)) / t
    jj, ii = np.mgrid[0:H, 0:W]
    inside = np.hypot(ii + 0.5 - W / 2, jj + 0.5 - H / 2)
    covered = np.any(img != 0, axis=2)
    assert np.all(covered[inside < r_px - 0.01]) and not np.any(covered[inside > r_px + 0.01])


def test_default_light_background_alpha_and_clipping():
    sc = scene([{"surface": "sphere", "material": {"opacity": 0.5}, "translate": [0.6, 0, 0]},
                {"surface": "sphere", "radius": 0.5, "translate": [-0.6, 0, 0]}],
               background=[0.2, 0.4, 0.6], alpha=True)
    img = render_reference(sc)
    assert img.shape == (101, 101, 4)
    assert np.all(img[0, 0] == [0.2, 0.4, 0.6, 0.0])         # background, alpha 0
    j, i_opaque, i_half = 50, 38, 66
    assert img[j, i_opaque, 3] == 1.0 and img[j, i_half, 3] == pytest.approx(0.5)
    # The default light sits at the eye: the opaque sphere's nearest point is
    # N = L = V = +z: ka·La + kd + ks, clamped.
    centre_left = int(round(50 - 0.6 / (4 * math.tan(math.radians(20))) * 50.5))
    np.testing.assert_allclose(img[50, centre_left, :3], np.clip(0.1 * KA + KD + KS, 0, 1), atol=0.02)
    # Translucent over background: c·a + bg·(1 − a).
    half = render_reference(scene([{"surface": "sphere", "material": {"opacity": 0.5}}],
                                  background=[0.2, 0.4, 0.6]))
    np.testing.assert_allclose(half[50, 50], 0.5 * np.clip(0.1 * KA + KD + KS, 0, 1) + 0.5 * np.array([0.2, 0.4, 0.6]),
                               atol=1e-12)
    # Far plane in front of the sphere: nothing; near plane through it: the inside,
    # lit two-sided with cull = "none", culled (the default for a closed surface) otherwise.
    assert not np.any(render_reference(scene([{"surface": "sphere"}], camera={"eye": [0, 0, 4], "far": 2.5})))
    cut = render_reference(scene([{"surface": "sphere", "cull": "none"}], camera={"eye": [0, 0, 4], "near": 4.0}))
    np.testing.assert_allclose(cut[50, 50], np.clip(0.1 * KA + KD + KS, 0, 1), atol=1e-12)
    assert not np.any(render_reference(scene([{"surface": "sphere"}], camera={"eye": [0, 0, 4], "near": 4.0})))


def test_gouraud_and_flat_are_rendered_as_the_phong_truth():
    ref = {s: render_reference(scene([{"surface": "torus", "material": {"shading": s}}])) for s in
           ("phong", "gouraud", "flat")}
    np.testing.assert_array_equal(ref["gouraud"], ref["phong"])
    np.testing.assert_array_equal(ref["flat"], ref["phong"])
    npr = render_reference(scene([{"surface": "torus", "material": {"shading": "npr"}}]))
    assert not np.array_equal(npr, ref["phong"])
    assert {tuple(np.round(c, 9)) for c in npr.reshape(-1, 3)} <= {(0, 0, 0), (0.8, 0.3, 0.2), (0.4, 0.15, 0.1)}


def test_srgb_encodes_the_linear_result():
    lin = render_reference(scene([{"surface": "sphere"}]))
    enc = render_reference(scene([{"surface": "sphere"}], srgb=True))
    np.testing.assert_allclose(enc, srgb_encode(lin), atol=1e-15)
    assert srgb_encode(np.array([0.0, 0.0031308, 0.5, 1.0])) == pytest.approx([0.0, 0.04045, 0.7353569, 1.0], abs=1e-6)


def test_image_texture_is_sampled_bilinearly_at_the_exact_uv(tmp_path, renderer):
    texels = np.array([[[255, 0, 0], [0, 255, 0]], [[0, 0, 255], [255, 255, 255]]], np.uint8)
    write_png(tmp_path / "t.png", texels)
    data = {"image": {"width": 64, "height": 64},
            "camera": {"eye": [0.0, 5.0, 0.0], "lookat": [0, 0, 0], "vup": [0, 0, -1]},
            "light": [{"direction": [0.0, 1.0, 0.0], "La": [0.0, 0.0, 0.0]}],
            "material": {"m": {"texture": str(tmp_path / "t.png"), "kd": [1, 1, 1], "ks": [0, 0, 0]}},
            "object": [{"surface": "plane", "width": 3.0, "height": 3.0, "material": "m"}]}
    sc = scene_from_dict(data)
    img = render_reference(sc)
    # Pixel centre -> (u, v) on the plane in closed form; bilinear with repeat, texel centres at 1/4, 3/4.
    t = math.tan(math.radians(20))
    tex = texels.astype(float) / 255
    for i, j in ((10, 12), (31, 31), (45, 20), (20, 50)):
        x = (2 * (i + 0.5) / 64 - 1) * t * 5
        z = -(1 - 2 * (j + 0.5) / 64) * t * 5
        u, v = x / 3 + 0.5, 0.5 - z / 3
        fx, fy = u * 2 - 0.5, v * 2 - 0.5
        x0, y0 = math.floor(fx), math.floor(fy)
        ax, ay = fx - x0, fy - y0
        tl, tr = tex[y0 % 2, x0 % 2], tex[y0 % 2, (x0 + 1) % 2]
        bl, br = tex[(y0 + 1) % 2, x0 % 2], tex[(y0 + 1) % 2, (x0 + 1) % 2]
        want = (tl * (1 - ax) + tr * ax) * (1 - ay) + (bl * (1 - ax) + br * ax) * ay
        np.testing.assert_allclose(img[j, i], want, atol=1e-12)
    # The rasterizer samples the same texture (magnified: mip level 0) within a few levels.
    result = compare_images(to_uint8(img), renderer.render(sc), tolerance=3, flip=False)
    assert result.fraction_over < 0.01, result.summary()


def _mobius_brute_force(o, d, R, w, tmax, samples=40_000):
    """Hits of rays on the Möbius band without the cubic: the ray meets the ruling
    through c(φ) = R(cos 2φ, sin 2φ, 0) along a(φ) = (cos φ cos 2φ, cos φ sin 2φ, sin φ)
    where the three vectors c − o, d, a are coplanar; solve for (t, s) there."""
    phi = np.linspace(0.0, np.pi, samples)
    c = R * np.stack([np.cos(2 * phi), np.sin(2 * phi), np.zeros_like(phi)], 1)
    a = np.stack([np.cos(phi) * np.cos(2 * phi), np.cos(phi) * np.sin(2 * phi), np.sin(phi)], 1)
    out = []
    for oo, dd in zip(o, d):
        g = np.einsum("kj,kj->k", c - oo, np.cross(dd, a))
        hits = []
        for k in np.nonzero(np.sign(g[:-1]) * np.sign(g[1:]) < 0)[0]:
            lo, hi = phi[k], phi[k + 1]
            for _ in range(60):          # bisect the coplanarity condition
                mid = 0.5 * (lo + hi)
                cm = R * np.array([np.cos(2 * mid), np.sin(2 * mid), 0.0])
                am = np.array([np.cos(mid) * np.cos(2 * mid), np.cos(mid) * np.sin(2 * mid), np.sin(mid)])
                gm = (cm - oo) @ np.cross(dd, am)
                glo = (R * np.array([np.cos(2 * lo), np.sin(2 * lo), 0.0]) - oo) @ np.cross(
                    dd, np.array([np.cos(lo) * np.cos(2 * lo), np.cos(lo) * np.sin(2 * lo), np.sin(lo)]))
                lo, hi = (mid, hi) if np.sign(gm) == np.sign(glo) else (lo, mid)
            cm = R * np.array([np.cos(2 * lo), np.sin(2 * lo), 0.0])
            am = np.array([np.cos(lo) * np.cos(2 * lo), np.cos(lo) * np.sin(2 * lo), np.sin(lo)])
            # o + t d = c + s a, least squares in (t, s).
            (t, s), *_ = np.linalg.lstsq(np.stack([dd, -am], 1), cm - oo, rcond=None)
            if abs(s) <= w / 2 and 0 < t < tmax:
                hits.append(t)
        out.append(sorted(hits))
    return out


def test_mobius_hits_match_brute_force_along_the_rulings():
    rng = np.random.default_rng(5)
    R, w, n = 1.0, 0.5, 160
    o = rng.normal(size=(n, 3))
    o = 4.0 * o / np.linalg.norm(o, axis=1, keepdims=True)
    phi = rng.uniform(0, np.pi, n)
    s = rng.uniform(-0.6 * w, 0.6 * w, n)
    target = np.stack([(R + s * np.cos(phi)) * np.cos(2 * phi), (R + s * np.cos(phi)) * np.sin(2 * phi),
                       s * np.sin(phi)], 1) + rng.normal(scale=0.03, size=(n, 3))
    d = target - o
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    h = intersect_surface("mobius", {"radius": R, "width": w}, o, d, np.zeros(n), np.full(n, 10.0))
    brute = _mobius_brute_force(o, d, R, w, 10.0)
    counts = h.valid.sum(axis=1)
    np.testing.assert_array_equal(counts, [len(b) for b in brute])
    assert (counts >= 2).sum() > 10 and (counts == 0).sum() > 5 and (counts == 1).sum() > 20
    for k in range(n):
        np.testing.assert_allclose(h.t[k, :counts[k]], brute[k], atol=1e-7)
    # Each hit is on r(u, v), with v in [0, 1], and its normal is r_u × r_v there.
    ok = h.valid
    u, v = h.uv[ok][:, 0], h.uv[ok][:, 1]
    sb = (v - 0.5) * w

    def r(uu, ss):
        return np.stack([(R + ss * np.cos(np.pi * uu)) * np.cos(2 * np.pi * uu),
                         (R + ss * np.cos(np.pi * uu)) * np.sin(2 * np.pi * uu), ss * np.sin(np.pi * uu)], 1)

    np.testing.assert_allclose(r(u, sb), h.p[ok], atol=1e-10)
    assert np.all((u >= 0) & (u < 1) & (v >= 0) & (v <= 1))
    e = 1e-6
    ru = (r(u + e, sb) - r(u - e, sb)) / (2 * e)
    rv = (r(u, sb + e * w) - r(u, sb - e * w)) / (2 * e)
    nn = np.cross(ru, rv)
    np.testing.assert_allclose(h.n[ok], nn / np.linalg.norm(nn, axis=1, keepdims=True), atol=1e-6)
    # The seam: (u, v) and (u + 1, 1 − v) are the same point.
    q = r(np.array([0.0, 0.3]), np.array([0.1, -0.05]))
    uu, ss, res = mobius_coords(q)
    np.testing.assert_allclose(r(uu, ss), q, atol=1e-14)
    assert np.all(res < 1e-14)


@pytest.mark.parametrize("surface,params,tess", [
    ("torus", {"R": 1.0, "r": 0.35}, [768, 384]),
    ("mobius", {"radius": 1.0, "width": 0.5}, [1536, 4]),
    ("flag", {"D": 0.15}, [1536, 2]),
    ("cone", {"radius": 1.0, "height": 2.0}, [1024, 64]),
])
def test_matches_a_very_fine_tessellation(renderer, surface, params, tess):
    """Brute force the other way: vkpipe with far more triangles than pixels
    agrees with the reference everywhere but a few silhouette pixels."""
    obj = {"surface": surface, **params, "tessellation": tess,
           "rotate": {"axis": [1.0, 0.3, 0.0], "angle": 55.0},
           "translate": [-1.0, -0.6, 0.0] if surface == "flag" else [0.0, 0.0, 0.0]}
    sc = scene([obj], lights=[{"position": [3.0, 4.0, 5.0]}], width=160, height=120)
    ref = to_uint8(render_reference(sc))
    result = compare_images(ref, renderer.render(sc), tolerance=3, flip=False)
    assert result.mean_abs_diff < 0.25, result.summary()
    assert result.fraction_over < 0.004, result.summary()


def test_supersampled_coverage_converges_to_the_exact_area():
    """Box filter error: coverage of the sphere's silhouette pixels against the
    area of the exact projected disc inside each pixel (dense sampling, 400²)."""
    W = H = 41
    cam = RayCamera(eye=(0, 0, 4), width=W, height=H)
    t = math.tan(math.radians(20))
    r_px = (H / 2) * (1 / math.sqrt(15)) / t
    jj, ii = np.mgrid[0:H, 0:W]
    dist = np.hypot(ii + 0.5 - W / 2, jj + 0.5 - H / 2)
    edge = np.abs(dist - r_px) < 1.0
    fine = (np.arange(400) + 0.5) / 400
    exact = np.zeros((H, W))
    for j, i in zip(*np.nonzero(edge)):
        x, y = i + fine[None, :] - W / 2, j + fine[:, None] - H / 2
        exact[j, i] = np.mean(np.hypot(x, y) < r_px)
    errors = []
    sc = scene([{"surface": "sphere"}], width=W, height=H)
    for k in (1, 2, 4, 8):
        cov = trace_scene(sc, k).coverage
        errors.append(float(np.abs(cov - exact)[edge].mean()))
    assert errors == sorted(errors, reverse=True) and errors[-1] < 0.01, errors
    assert errors[2] < 0.03, errors      # 4×4: the documented bound
    # And covered_at is the exact test at any point: the disc's boundary.
    probe = covered_at(cam, [RayObject("sphere")], np.array([W / 2 + r_px - 1e-6, W / 2 + r_px + 1e-6]),
                       np.array([H / 2, H / 2]))
    assert probe.tolist() == [True, False]


def test_supersample_centre_is_the_pixel_centre_ray_and_scene_cast_agrees():
    sc = scene([{"surface": "torus", "rotate": {"axis": [1, 0, 0], "angle": 40}}], width=48, height=36)
    one = trace_scene(sc, 1)
    three = trace_scene(sc, 3, keep_samples=True)
    np.testing.assert_allclose(three.centre[..., :3], one.image, atol=1e-12)
    np.testing.assert_array_equal(three.centre_mask, three.sample_masks[1, 1])
    assert three.sample_masks.shape == (3, 3, 36, 48)
    np.testing.assert_allclose(three.coverage, three.sample_masks.mean(axis=(0, 1)))
    # The scene path equals the lower-level raycast_scene on the same objects.
    img, mask = raycast_scene(RayCamera(eye=(0, 0, 4), width=48, height=36), None,
                              [RayObject("torus", rotate=((1, 0, 0), 40))])
    np.testing.assert_allclose(one.image, img, atol=1e-15)


def test_cli_reference_render(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text('[image]\nwidth = 40\nheight = 30\n[[object]]\nsurface = "mobius"\n')
    out = tmp_path / "ref.png"
    run = subprocess.run([sys.executable, "-m", "vkpipe", "render", str(path), "--reference", "--supersample", "3",
                          "-o", str(out), "--stats"], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    assert '"reference": true' in run.stdout and '"supersample": 3' in run.stdout
    from vkpipe.scene import load_scene
    np.testing.assert_array_equal(read_image(out), to_uint8(render_reference(load_scene(path), 3)))
    bad = subprocess.run([sys.executable, "-m", "vkpipe", "render", str(path), "--supersample", "3",
                          "-o", str(out)], capture_output=True, text=True)
    assert bad.returncode == 2 and "--supersample needs --reference" in bad.stderr


def test_reference_is_independent_of_the_rasterizer_code():
    code = ("import sys, vkpipe.reference, vkpipe.reference.render;"
            "print(sorted(m for m in sys.modules if m in ('vkpipe.surfaces', 'vkpipe.transforms',"
            " 'vkpipe.tessellation', 'vkpipe.renderer', 'vulkan')))")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip() == "[]"


def test_cli_reference_memory_is_bounded_by_the_band_not_the_image(tmp_path):
    # 4096 x 4096 of a small torus: the whole float image alone would be 384 MiB
    # (and several times that while tracing); the bands need a few MiB.
    path = tmp_path / "s.toml"
    path.write_text('[image]\nwidth = 4096\nheight = 4096\n[[object]]\nsurface = "torus"\nR = 0.05\nr = 0.02\n')
    out = tmp_path / "ref.png"
    # VmHWM, not ru_maxrss: the latter survives exec, so a child would report its parent's peak.
    code = ("import sys; from vkpipe.cli import main; code = main(sys.argv[1:]); "
            "print([int(line.split()[1]) // 1024 for line in open('/proc/self/status') "
            "if line.startswith('VmHWM:')][0]); sys.exit(code)")
    run = subprocess.run([sys.executable, "-c", code, "render", str(path), "--reference", "-o", str(out)],
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr
    assert int(run.stdout.split()[-1]) < 300, run.stdout     # MiB of peak RSS
    assert read_image(out).shape == (4096, 4096, 3)
