"""The accuracy machinery (vkpipe.tools.accuracy, `vkpipe bench`): error against the
reference falls with tessellation, auto's counts follow tolerance and distance,
the Pareto front and proof logic, the silhouette measure, and the CLI's files.
Never wall time."""
from __future__ import annotations

import csv
import math
import subprocess
import sys

import numpy as np
import pytest

from vkpipe.tools.accuracy import (SweepConfig, image_errors, pareto_front, proof, read_csv,
                                   silhouette_deviation, variant, write_csv)
from vkpipe.reference import trace_scene
from vkpipe.reference.raycast import RayCamera, RayObject, raycast_scene
from vkpipe.scene import scene_from_dict

SIZE = 96


def sphere_scene(z: float = 0.0, **image) -> object:
    return scene_from_dict({
        "image": {"width": SIZE, "height": SIZE, **image},
        "camera": {"eye": [0.0, 0.5, 4.0], "far": 40.0},
        "light": [{"position": [3.0, 4.0, 5.0]}],
        "object": [{"surface": "sphere", "translate": [0.0, 0.0, z]}]})


def errors(renderer, scene, ref) -> dict:
    rgba = renderer.render(variant(scene, alpha=True))
    return image_errors(rgba[..., :3], ref.centre[..., :3], rgba[..., 3] >= 128, ref.centre_mask, flip=False)


@pytest.mark.parametrize("shading", ["phong", "gouraud", "flat"])
def test_error_falls_monotonically_with_tessellation(renderer, shading):
    scene = variant(sphere_scene(), shading=shading)
    ref = trace_scene(variant(scene, shading="phong"), 1)
    ref.centre, ref.centre_mask = ref.image, ref.coverage > 0
    found = [errors(renderer, variant(scene, tessellation=(m, m // 2)), ref) for m in (4, 8, 16, 32, 64)]
    mean = [e["mean_abs"] for e in found]
    assert all(b < a for a, b in zip(mean, mean[1:])), mean
    iou = [e["iou"] for e in found]
    assert all(b >= a for a, b in zip(iou, iou[1:])) and iou[-1] > 0.99, iou
    assert mean[-1] < mean[0] / 10


def _triangles(renderer, scene) -> int:
    stats: dict = {}
    renderer.render(scene, stats=stats)
    return stats["triangles"]


def test_auto_grows_as_tolerance_shrinks_and_as_the_object_comes_nearer(renderer):
    counts = [_triangles(renderer, variant(sphere_scene(), tessellation="auto", tolerance=t))
              for t in (4.0, 2.0, 1.0, 0.5, 0.25)]
    assert all(b > a for a, b in zip(counts, counts[1:])), counts
    near = [_triangles(renderer, variant(sphere_scene(z), tessellation="auto")) for z in (-30.0, -12.0, -4.0, 0.0, 2.0)]
    assert all(b > a for a, b in zip(near, near[1:])), near
    # Behind the camera: none at all.
    assert _triangles(renderer, variant(sphere_scene(8.0), tessellation="auto")) == 0


def test_auto_error_follows_its_tolerance(renderer):
    scene = sphere_scene()
    ref = trace_scene(variant(scene, shading="phong"), 3)
    coarse, fine = (errors(renderer, variant(scene, tessellation="auto", tolerance=t), ref) for t in (4.0, 0.25))
    assert fine["mean_abs"] < coarse["mean_abs"] / 4 and fine["iou"] > coarse["iou"]


def test_image_errors_by_hand():
    ref = np.zeros((10, 20, 3))
    ref[2:8, 5:15] = 0.5
    mask = np.any(ref > 0, axis=2)
    same = np.round(ref * 255).astype(np.uint8)
    e = image_errors(same, ref, mask, mask)
    assert e["mean_abs"] == 0 and e["max_abs"] == 0 and e["iou"] == 1.0 and e["flip_mean"] == 0.0
    moved = np.roll(same, 1, axis=1)
    e = image_errors(moved, ref, np.roll(mask, 1, axis=1), mask)
    # 12 pixels change by 128 levels in 3 channels: a mean of 12·128·3 / (200·3) levels.
    assert e["mean_abs"] == pytest.approx(12 * 128 / 200 / 255)
    assert e["max_abs"] == pytest.approx(128 / 255)
    assert e["iou"] == pytest.approx(54 / 66)
    assert e["p99_abs"] == pytest.approx(128 / 255)      # 6 % of the pixels differ
    assert e["flip_mean"] > 0
    # The FLIP crop is exact: the same value as FLIP over the whole image.
    from vkpipe.compare import flip_mean
    big_ref = np.zeros((120, 160, 3))
    big_ref[50:70, 60:90] = 0.7
    big = np.round(big_ref * 255).astype(np.uint8)
    shifted = np.roll(big, 2, axis=0)
    m = np.any(big_ref > 0, axis=2)
    cropped = image_errors(shifted, big_ref, np.roll(m, 2, axis=0), m)["flip_mean"]
    assert cropped == pytest.approx(flip_mean(big, shifted), rel=1e-4)


def test_pareto_front_and_proof_logic():
    xs = [1, 2, 3, 4, 5, 2.5]
    ys = [9, 5, 6, 2, 2, 4]
    assert pareto_front(xs, ys) == [0, 1, 5, 3]

    def row(kind, tris, err, tol=None, m="8", n="4", sil=None):
        return {"scene": "s", "kind": kind, "shading": "phong", "samples": 1, "m": m, "n": n,
                "tolerance": tol, "triangles": tris, "mean_abs": err, "silhouette_px": sil,
                "estimated_error_px": tol}

    rows = [row("fixed", 100, 0.5), row("grid", 400, 0.2, m="20", n="10"), row("fixed", 1000, 0.1),
            row("auto", 450, 0.2, tol=1.0, sil=0.6), row("auto", 600, 0.15, tol=0.5, sil=0.7),
            row("auto", 50, 0.9, tol=4.0, sil=2.0), row("auto", 900, 0.05, tol=0.25, sil=0.2)]
    table = {r["tolerance"]: r for r in proof(rows)}
    assert table[1.0]["fixed_triangles"] == 400 and table[1.0]["ratio"] == pytest.approx(1.125)
    assert table[1.0]["front_ok"] and table[1.0]["bound_ok"]
    assert table[0.5]["fixed_triangles"] == 1000 and table[0.5]["front_ok"]
    assert not table[0.5]["bound_ok"]                      # 0.7 px deviation at a 0.5 px tolerance
    assert table[4.0]["fixed_triangles"] == 100 and table[4.0]["ratio"] == 0.5
    assert table[0.25]["fixed_triangles"] is None and table[0.25]["front_ok"]   # no fixed grid is as good


def test_silhouette_deviation_of_a_known_shrink():
    """A sphere of radius 0.95 against the true unit sphere: every wrongly covered
    pixel lies in the ring between the two silhouettes, whose width is known."""
    W = 81
    cam = RayCamera(eye=(0, 0, 4), width=W, height=W)
    _, truth = raycast_scene(cam, None, [RayObject("sphere")])
    _, small = raycast_scene(cam, None, [RayObject("sphere", {"radius": 0.95})])
    f = (W / 2) / math.tan(math.radians(20))
    ring = f * (1 / math.sqrt(15) - 0.95 / math.sqrt(16 - 0.95 ** 2))
    worst, count = silhouette_deviation(cam, [RayObject("sphere")], truth, small)
    assert count == int((truth != small).sum()) > 0
    assert ring - 1.0 < worst <= ring * 1.02 + 0.01
    assert silhouette_deviation(cam, [RayObject("sphere")], truth, truth) == (0.0, 0)
    # Two overlapping spheres, both shrunk: the gap opening at their waist is
    # measured against each sphere's own silhouette, not the union's.
    pair = [RayObject("sphere", translate=(-0.8, 0, 0)), RayObject("sphere", translate=(0.8, 0, -0.5))]
    shrunk = [RayObject("sphere", {"radius": 0.95}, translate=o.translate) for o in pair]
    _, truth2 = raycast_scene(cam, None, pair)
    _, small2 = raycast_scene(cam, None, shrunk)
    worst2, _ = silhouette_deviation(cam, pair, truth2, small2)
    assert 0.5 * ring < worst2 <= 1.3 * ring


def test_sweep_config_points():
    full = SweepConfig.full()
    assert full.tolerances == (4.0, 2.0, 1.0, 0.5, 0.25) and full.shadings == ("gouraud", "flat", "phong")
    assert (256, 128) in full.fixed and full.frames >= 10 and full.supersample % 2 == 1
    kinds = {p[0] for p in full.points()}
    assert kinds == {"fixed", "auto", "grid"}
    quick = SweepConfig.quick()
    assert len(quick.points()) < len(full.points()) / 10


def test_bench_quick_writes_csv_chart_and_summary(tmp_path):
    path = tmp_path / "tiny.toml"
    path.write_text('[image]\nwidth = 48\nheight = 36\n[camera]\neye = [0.0, 0.4, 4.0]\n'
                    '[[object]]\nsurface = "torus"\n')
    out = tmp_path / "bench"
    run = subprocess.run([sys.executable, "-m", "vkpipe", "bench", str(path), "--quick", "--frames", "2",
                          "-o", str(out)], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    assert "tiny" in run.stderr          # the progress bar
    rows = read_csv(out / "tiny.csv")
    quick = SweepConfig.quick(2)
    assert len(rows) == len(quick.points())
    with open(out / "tiny.csv") as handle:
        header = next(csv.reader(handle))
    for column in ("triangles", "gpu_ms", "frame_ms", "mean_abs", "max_abs", "p99_abs", "iou", "flip_mean"):
        assert column in header
    assert {r["kind"] for r in rows} == {"fixed", "auto"} and {r["samples"] for r in rows} == {1, 4}
    assert all(r["frame_ms"] > 0 and r["frames"] == 2 and 0 <= r["iou"] <= 1 for r in rows)
    assert all(r["silhouette_px"] is not None for r in rows if r["kind"] == "auto" and r["samples"] == 1)
    png = (out / "tiny.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) < 200_000
    summary = (out / "summary.md").read_text()
    assert "| tiny | phong | 0.5 |" in summary
    # Bad input is exit 2 before any work.
    bad = subprocess.run([sys.executable, "-m", "vkpipe", "bench", str(tmp_path / "none.toml"), "-o", str(out)],
                         capture_output=True, text=True)
    assert bad.returncode == 2 and "not found" in bad.stderr


def test_csv_round_trip(tmp_path):
    rows = [{"scene": "a", "kind": "auto", "shading": "flat", "samples": 4, "m": "3..9", "n": "2", "tolerance": 0.5,
             "triangles": 10, "gpu_ms": 1.5, "frame_ms": 2.0, "frames": 10, "mean_abs": 0.001, "flip_mean": None}]
    back = read_csv(write_csv(rows, tmp_path / "r.csv"))[0]
    assert back["m"] == "3..9" and back["samples"] == 4 and back["tolerance"] == 0.5 and back["flip_mean"] is None


def test_one_csv_writer_for_the_sweep_and_the_studies(tmp_path):
    """vkpipe.tools.tables.write_csv: the studies' columns are every key in order of
    first appearance; the sweep's are FIELDS. Floats to 6 digits, None empty."""
    from vkpipe.tools.tables import write_csv as write_table

    path = write_table([{"a": 1, "b": 0.1234567}, {"a": None, "c": True}], tmp_path / "t.csv")
    assert path.read_bytes() == b"a,b,c\r\n1,0.123457,\r\n,,True\r\n"
    path = write_table([{"a": 1, "b": 2.0}], tmp_path / "t.csv", fields=("b", "z"))
    assert path.read_text() == "b,z\n2,\n"
    assert [p.name for p in tmp_path.iterdir()] == ["t.csv"]


TORUS_TEXT = ('[image]\nwidth = 48\nheight = 36\n[camera]\neye = [0.0, 1.2, 4.0]\n'
              '[[light]]\nposition = [3.0, 4.0, 5.0]\n[[object]]\n{surface}'
              'rotate = {{ axis = [1, 0, 0], angle = 60 }}\n')
FORMULA_TORUS = ('surface = "formula"\nr = ["(R + r * cos(tau * v)) * cos(tau * u)", '
                 '"(R + r * cos(tau * v)) * sin(tau * u)", "r * sin(tau * v)"]\n'
                 'constants = { R = 1.0, r = 0.35 }\nclosed = true\n')


def test_the_sweep_runs_on_a_formula_surface_and_measures_what_it_does_on_the_built_in(renderer):
    from vkpipe.scene import parse_scene
    from vkpipe.tools.accuracy import sweep

    config = SweepConfig(fixed=((8, 4), (32, 16)), tolerances=(1.0,), shadings=("phong",), samples=(1,),
                         frames=1, supersample=3, flip=False)
    rows = {}
    for key, surface in (("formula", FORMULA_TORUS), ("built-in", 'surface = "torus"\nR = 1.0\nr = 0.35\n')):
        scene = parse_scene(TORUS_TEXT.format(surface=surface))
        rows[key] = sweep(scene, renderer, config, name=key, progress=False)
    mine, theirs = rows["formula"], rows["built-in"]
    assert [(r["kind"], r["m"], r["n"]) for r in mine] == [("fixed", "8", "4"), ("fixed", "32", "16"),
                                                            ("auto", mine[2]["m"], mine[2]["n"])]
    assert mine[1]["mean_abs"] < mine[0]["mean_abs"]                 # finer is nearer the truth
    assert mine[2]["silhouette_px"] is not None and math.isfinite(mine[2]["silhouette_px"])
    # The same renders (within one level) against the same truth (the formula's reference
    # equals the quartic's within one level): the same errors, within a level.
    for a, b in zip(mine[:2], theirs[:2]):
        assert a["triangles"] == b["triangles"]
        assert abs(a["mean_abs"] - b["mean_abs"]) <= 1 / 255 and abs(a["iou"] - b["iou"]) <= 0.02


def test_the_sweep_runs_on_a_scene_with_a_mesh(renderer):
    """A mesh keeps its own triangles at every row of the sweep; the torus beside it is swept,
    and the mesh's error against its exact reference (its own triangles, ray cast) stays small."""
    from vkpipe.scene import scene_from_dict
    from vkpipe.shapes import SHAPES
    from vkpipe.shapes.mesh import MeshShape
    from vkpipe.surfaces import tessellate
    from vkpipe.tools.accuracy import sweep

    grid = tessellate(SHAPES["sphere"](), 24, 12)
    mesh = MeshShape(grid.positions, grid.indices.reshape(-1, 3), normals=grid.normals, uvs=grid.uvs)
    scene = scene_from_dict({"image": {"width": 48, "height": 36}, "camera": {"eye": [0.0, 1.2, 4.0]},
                             "light": [{"position": [3.0, 4.0, 5.0]}],
                             "object": [{"surface": mesh, "translate": [-1.2, 0.0, 0.0]},
                                        {"surface": "torus", "r": 0.35, "scale": 0.5, "translate": [1.2, 0, 0]}]})
    config = SweepConfig(fixed=((8, 4), (32, 16)), tolerances=(1.0,), shadings=("phong",), samples=(1,),
                         frames=1, supersample=3, flip=False)
    rows = sweep(scene, renderer, config, name="mesh", progress=False)
    assert [(r["kind"], r["m"], r["n"]) for r in rows][:2] == [("fixed", "8", "4"), ("fixed", "32", "16")]
    mesh_triangles = mesh.triangle_count
    assert [r["triangles"] for r in rows[:2]] == [mesh_triangles + 2 * 8 * 4, mesh_triangles + 2 * 32 * 16]
    assert all(r["mean_abs"] < 0.02 for r in rows)
