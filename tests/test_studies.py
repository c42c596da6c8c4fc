"""The stability studies (vkpipe/tools/studies.py, docs/stability.md).

Covered elsewhere: reversed-Z at 100 m, the ellipsoid's M⁻ᵀ vs M, OIT and
peel against the exact composite (tests/test_transparency_modes.py). Here:
the camera flying through objects, finite normals for every surface at every
grid, every study's quick mode, and the z-fighting study's sensitivity.
"""
from __future__ import annotations

import csv

import pytest

from vkpipe.tools import studies, study_common, study_depth, study_geometry
from vkpipe import cli
from vkpipe.errors import SceneError
from vkpipe.scene import load_scene
from vkpipe.surfaces import SURFACES

TINY = 16


@pytest.fixture(scope="module")
def quick_results(renderer, tmp_path_factory):
    """Every study in --quick mode at TINY² pixels (z-fighting at 24²), run once."""
    out = tmp_path_factory.mktemp("studies")
    results = {}
    for name, study in studies.STUDIES.items():
        results[name] = study(renderer, out, quick=True, size=24 if name == "zfight" else TINY)
    return out, results


# -- geometry behind the eye ------------------------------------------------------
@pytest.mark.parametrize("name, eye_z", [
    ("sphere", 1.5),     # outside, the whole sphere in view
    ("sphere", 1.05),    # the near plane (0.1) cuts the front of the sphere
    ("sphere", 0.3),     # inside: the far half all around, the near half behind the eye
    ("sphere", -0.85),   # leaving: only the cap beyond the near plane (z < -0.95) is left
    ("torus", 1.2),      # in front of the tube
    ("torus", 0.0),      # inside the tube
])
def test_camera_through_object_matches_the_reference(renderer, name, eye_z, record_property):
    scene = study_geometry.flythrough_scene(name, eye_z, size=64)
    result = study_common.error_vs_reference(renderer.render(scene), scene)
    record_property(f"{name}_{eye_z}_mean_255", round(result["mean_255"], 3))
    assert result["n_compared"] > 500, result
    assert result["mean_255"] <= 2.0, result
    assert result["iou"] >= 0.99, result


# -- degenerate normals -------------------------------------------------------------
DEGENERATE = study_geometry.degenerate_shapes()


def test_the_degenerate_study_checks_every_gridded_surface_and_formulas():
    # Every surface its parameters make (a formula's r and a mesh's file are not
    # parameters), and the formula forms with poles, an apex and a pinch.
    made_by_parameters = {name for name, cls in SURFACES.items() if cls.gridded and not cls.object_keys}
    assert made_by_parameters <= set(DEGENERATE) and {"sphere", "torus", "cone", "mobius"} <= made_by_parameters
    assert {"formula sphere", "formula cone", "formula horn torus"} <= set(DEGENERATE)


@pytest.mark.parametrize("surface", sorted(DEGENERATE))
def test_no_nan_normals_for_any_surface_at_any_tessellation(surface):
    for m, n in [(3, 2), (3, 3), (4, 2), (5, 3), (6, 7), (17, 9), (128, 64), (401, 3), (3, 401)]:
        defects = study_geometry.normal_defects(DEGENERATE[surface], m, n, label=surface)
        assert defects["non_finite"] == 0, defects
        assert defects["max_unit_error"] < 1e-5, defects


# -- every study in quick mode ------------------------------------------------------
@pytest.mark.parametrize("name", list(studies.STUDIES))
def test_each_study_writes_its_csv_and_png(quick_results, name):
    out, results = quick_results
    result = results[name]
    assert result["headline"] and result["rows"]
    with open(out / f"{name}.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == len(result["rows"])
    png = (out / f"{name}.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 1000


def test_zfight_study_is_sensitive(quick_results):
    rows = quick_results[1]["zfight"]["rows"]

    def wrong(depth, mode):
        return next(r["measured_wrong"] for r in rows if r["depth"] == depth and r["depth_mode"] == mode
                    and r["far_over_near"] == 1e4 and r["gap"] == 1e-3)
    assert wrong("d32f", "reversed") == 0.0
    assert wrong("d32f", "reversed_infinite") == 0.0
    assert wrong("d24", "standard") > 0.5
    # Standard d32f is no better than d24: the float's precision is spent near 0.
    assert wrong("d32f", "standard") > 0.5
    # Where the theory says the planes are resolved, they are.
    for r in rows:
        if r["predicted_wrong"] == 0.0:
            assert r["measured_wrong"] == 0.0, r


def test_zfight_theory_matches_the_textbook_formulas():
    z, near = 500.0, 0.1
    assert study_depth.zfight_theory_dz("d24", "standard", near, z) == pytest.approx(z * z / (near * 2 ** 24))
    assert study_depth.zfight_theory_dz("d32f", "reversed", near, z) == pytest.approx(z * 2 ** -23)
    scene = study_depth.zfight_scene("d24", "standard", near, 1e-3, size=8)
    _, dz = study_depth.zfight_prediction(scene, 1e-3)
    assert dz == pytest.approx(z * z / (near * 2 ** 24), rel=0.01)
    scene = study_depth.zfight_scene("d32f", "reversed_infinite", near, 1e-3, size=8)
    _, dz = study_depth.zfight_prediction(scene, 1e-3)
    assert z * 2 ** -24 <= dz <= z * 2 ** -23 * 1.001


def test_normals_and_culling_studies_show_the_failures(quick_results):
    results = quick_results[1]
    normals = {(r["stretch_x"], r["normal_transform"]): r for r in results["normals"]["rows"]}
    assert normals[(1.6, "model")]["mean_255"] > 3 * normals[(1.6, "inverse_transpose")]["mean_255"] + 1
    culling = {(r["seen_from"], r["cull"]): r["vanished_fraction"] for r in results["culling"]["rows"]}
    assert culling[("front", "none")] < 0.05 and culling[("back", "none")] < 0.05    # edge pixels at 16²
    assert culling[("back", "back")] > 0.9 and culling[("front", "front")] > 0.9


# -- the command line ----------------------------------------------------------------
def test_unknown_study_is_one_line_with_a_hint(capsys):
    assert cli.main(["study", "zfigth"]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert "unknown study 'zfigth'" in line and "did you mean 'zfight'?" in line
    with pytest.raises(SceneError, match=r"unknown study 'zfigth'"):
        studies.resolve("zfigth")
    assert studies.resolve("all") == list(studies.STUDIES)


def test_main_runs_a_quick_study(tmp_path, capsys):
    assert cli.main(["study", "culling", "-o", str(tmp_path), "--quick", "--size", "16"]) == 0
    assert (tmp_path / "culling.csv").exists() and (tmp_path / "culling.png").exists()
    err = capsys.readouterr().err
    assert "culling" in err and "vanish" in err


def test_a_study_writes_into_the_current_folder_by_default(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert cli.main(["study", "culling", "--quick", "--size", "16"]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["culling.csv", "culling.png"]


TRANSLUCENT_SCENE = """
[image]
width = 40
height = 30
[[object]]
surface = "sphere"
cull = "none"
tessellation = [32, 16]
material = { opacity = 0.5 }
[[object]]
surface = "torus"
translate = [0.0, 0.0, -1.0]
material = { opacity = 0.7, kd = [0.2, 0.4, 0.9] }
"""


def test_translucency_runs_on_the_users_scene(tmp_path):
    path = tmp_path / "glass.toml"
    path.write_text(TRANSLUCENT_SCENE)
    out = tmp_path / "out"
    assert cli.main(["study", "translucency", "--scene", str(path), "--quick", "-o", str(out)]) == 0
    with open(out / "translucency.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert [r["transparency"] for r in rows] == ["unsorted", "sorted", "oit", "peel"]
    assert study_geometry.translucency_modes() == ("unsorted", "sorted", "oit", "peel")
    assert {(r["scene"], r["width"], r["height"]) for r in rows} == {("glass", "40", "30")}
    errors = {r["transparency"]: float(r["mean_255"]) for r in rows}
    assert errors["peel"] < errors["unsorted"]          # the exact mode beats drawing in file order
    assert (out / "translucency.png").exists()


def test_a_study_that_builds_its_own_scenes_refuses_one(tmp_path, renderer):
    path = tmp_path / "glass.toml"
    path.write_text(TRANSLUCENT_SCENE)
    scene = load_scene(path)
    with pytest.raises(SceneError, match=r"study 'zfight' builds its own scenes.*--scene works with translucency"):
        studies.run(["zfight"], tmp_path / "out", scene=scene, renderer=renderer)
    assert not (tmp_path / "out").exists()


FORMULA_TRANSLUCENT_SCENE = TRANSLUCENT_SCENE.replace(
    'surface = "torus"\n',
    'surface = "formula"\nr = ["(R + r * cos(tau * v)) * cos(tau * u)", "(R + r * cos(tau * v)) * sin(tau * u)",'
    ' "r * sin(tau * v)"]\nconstants = { R = 1.0, r = 0.3 }\nclosed = true\n')


def test_translucency_runs_on_a_scene_with_a_formula_surface(tmp_path, renderer):
    # The study of the user's scene, with the built-in torus written as a formula: the
    # same rows as with the built-in (errors within a level: the renders and the exact
    # references of the two agree within one).
    assert 'surface = "formula"' in FORMULA_TRANSLUCENT_SCENE
    rows = {}
    for key, text in (("formula", FORMULA_TRANSLUCENT_SCENE), ("built-in", TRANSLUCENT_SCENE)):
        path = tmp_path / f"{key}.toml"
        path.write_text(text)
        result = studies.run(["translucency"], tmp_path / key, quick=True, renderer=renderer, scene=load_scene(path))
        rows[key] = {r["transparency"]: r for r in result["translucency"]["rows"]}
    assert list(rows["formula"]) == ["unsorted", "sorted", "oit", "peel"]
    for mode, mine in rows["formula"].items():
        theirs = rows["built-in"][mode]
        assert abs(mine["mean_255"] - theirs["mean_255"]) <= 1.0 and abs(mine["iou"] - theirs["iou"]) <= 0.02
    assert rows["formula"]["peel"]["mean_255"] < rows["formula"]["unsorted"]["mean_255"]
