"""The accuracy sweep by shading path (vkpipe.tools.accuracy): which points each path
gets, and the summary's per-path tables, on rows whose answers are worked out by hand."""
from __future__ import annotations

import pytest

pytest.importorskip("matplotlib")

from vkpipe.errors import SceneError  # noqa: E402
from vkpipe.scene import parse_scene  # noqa: E402
from vkpipe.tools.accuracy import (SweepConfig, proof, reach_markdown, same_tessellation,  # noqa: E402
                                   triangles_to_reach, with_path)


def row(path, kind, m, n, err, *, scene="s", shading="phong", tol=None, samples=1):
    return {"scene": scene, "kind": kind, "shading": shading, "path": path, "samples": samples,
            "m": str(m), "n": str(n), "tolerance": tol, "triangles": 2 * m * n, "mean_abs": err / 255.0,
            "silhouette_px": None if tol is None else tol / 2, "estimated_error_px": tol}


def test_deferred_points_only_for_models_with_a_deferred_pass_and_one_sample():
    points = SweepConfig.full().points()
    deferred = [p for p in points if p[2] == "deferred"]
    assert deferred and {p[1] for p in deferred} == {"phong"} and {p[3] for p in deferred} == {1}
    forward_phong_1 = [p for p in points if p[1:4] == ("phong", "forward", 1)]
    assert len(deferred) == len(forward_phong_1)        # the same points, by the other path
    assert {p[2] for p in points if p[1] in ("gouraud", "flat")} == {"forward"}
    # A config without paths is the forward sweep it was.
    assert {p[2] for p in SweepConfig(fixed=((8, 4),)).points()} == {"forward"}


def test_triangles_to_reach_takes_the_cheapest_point_at_or_below_the_level():
    rows = [row("forward", "fixed", 8, 4, 2.0), row("forward", "grid", 16, 4, 0.5),
            row("forward", "fixed", 32, 16, 0.1), row("forward", "auto", 6, 3, 0.2, tol=1.0),
            row("deferred", "fixed", 8, 4, 0.45), row("deferred", "grid", 4, 4, 0.6),
            row("deferred", "fixed", 32, 16, 0.01),
            row("forward", "fixed", 4, 2, 0.0, samples=4), row("forward", "fixed", 2, 1, 0.0, shading="flat")]
    (entry,) = triangles_to_reach(rows)
    # auto, 4 samples and other shadings do not count; 0.5 levels is reached (≤).
    assert entry["forward"]["triangles"] == 128 and entry["forward"]["grid"] == "16x4"
    assert entry["deferred"]["triangles"] == 64 and entry["deferred"]["grid"] == "8x4"
    assert entry["ratio"] == pytest.approx(2.0)
    assert "| s | 128 | 16x4 | 64 | 8x4 | 2.0 | ✓ |" in reach_markdown([entry])


def test_triangles_to_reach_when_forward_never_does():
    rows = [row("forward", "fixed", 8, 4, 2.0), row("forward", "fixed", 32, 16, 0.9),
            row("deferred", "fixed", 8, 4, 0.4)]
    (entry,) = triangles_to_reach(rows)
    assert entry["forward"]["triangles"] is None and entry["ratio"] is None
    # At least the finest forward grid's triangles over deferred's: 1024 / 64.
    assert "> 16.0 | ✓ |" in reach_markdown([entry])


def test_same_tessellation_pairs_grids_and_finds_the_worst():
    rows = [row("forward", "fixed", 8, 4, 2.0), row("deferred", "fixed", 8, 4, 1.0),
            row("forward", "grid", 16, 4, 0.5), row("deferred", "grid", 16, 4, 0.6),
            row("deferred", "fixed", 64, 32, 0.01)]                  # no forward partner
    (entry,) = same_tessellation(rows)
    assert entry["pairs"] == 2 and entry["deferred_not_worse"] == 1
    assert entry["worst_grid"] == "16x4" and entry["worst_ratio"] == pytest.approx(1.2)


def test_the_proof_compares_auto_with_fixed_points_of_its_own_path():
    rows = [row("forward", "fixed", 8, 4, 1.0), row("forward", "fixed", 32, 16, 0.1),
            row("deferred", "fixed", 8, 4, 0.05),
            row("forward", "auto", 16, 8, 0.2, tol=1.0), row("deferred", "auto", 16, 8, 0.04, tol=1.0)]
    table = {r["path"]: r for r in proof(rows)}
    assert table["forward"]["fixed_triangles"] == 1024          # forward's 8x4 is not good enough
    assert table["deferred"]["fixed_triangles"] is None         # deferred 8x4 (0.05) is worse than 0.04
    rows.append(row("deferred", "grid", 12, 6, 0.03))
    table = {r["path"]: r for r in proof(rows)}
    assert table["deferred"]["fixed_triangles"] == 144 and table["deferred"]["ratio"] == pytest.approx(256 / 144)


def test_with_path_sets_the_image_key_and_refuses_others():
    scene = parse_scene('[[object]]\nsurface = "sphere"\n')
    assert with_path(scene, "deferred").image.path == "deferred"
    assert with_path(scene, scene.image.path) is scene
    with pytest.raises(SceneError, match="image.path"):
        with_path(scene, "sideways")


def test_scenes_the_deferred_path_did_not_shade_are_left_out():
    """A mesh or a formula stays forward under path = "deferred" (deferred_objects 0): its
    rows by both paths are the same renders, so neither table lists it."""
    rows = [row("forward", "fixed", 8, 4, 0.4, scene="mesh"), row("deferred", "fixed", 8, 4, 0.4, scene="mesh"),
            row("forward", "fixed", 8, 4, 0.9), row("deferred", "fixed", 8, 4, 0.3)]
    rows[1]["deferred_objects"], rows[3]["deferred_objects"] = 0, 1
    assert [e["scene"] for e in triangles_to_reach(rows)] == ["s"]
    assert [e["scene"] for e in same_tessellation(rows)] == ["s"]
