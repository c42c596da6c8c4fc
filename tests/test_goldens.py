"""The project's own image regression tests: every scene in tests/scenes/ and
every example (at 128x96) against its golden in tests/golden/.

Adding a case is adding a TOML file to tests/scenes/ (at most 256x256) and
running ``pytest tests/test_goldens.py --vkpipe-update-goldens`` once; look
at the new tests/golden/NAME.png before committing it.
"""
from __future__ import annotations

from pathlib import Path

import pytest

from vkpipe.scene import load_scene, with_overrides

HERE = Path(__file__).resolve().parent
SCENES = sorted((HERE / "scenes").glob("*.toml"))
EXAMPLES = sorted((HERE.parent / "examples").glob("*.toml"))
MAX_SIDE = 256
EXAMPLE_SIZE = (128, 96)


@pytest.mark.parametrize("path", SCENES, ids=lambda p: p.stem)
def test_scene_matches_golden(assert_render, path):
    scene = load_scene(path)
    assert max(scene.image.width, scene.image.height) <= MAX_SIDE, \
        f"{path.name}: golden scenes are at most {MAX_SIDE}x{MAX_SIDE} (keeps the suite fast)"
    assert_render(scene, path.stem)


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.stem)
def test_example_matches_golden(assert_render, path):
    scene = with_overrides(load_scene(path), width=EXAMPLE_SIZE[0], height=EXAMPLE_SIZE[1])
    assert_render(scene, f"example-{path.stem}")


def test_there_are_scenes_and_examples():
    assert len(SCENES) >= 20 and len(EXAMPLES) >= 4


def test_no_golden_is_left_without_its_scene():
    """A renamed or deleted scene must take its golden with it."""
    expected = {p.stem for p in SCENES} | {f"example-{p.stem}" for p in EXAMPLES}
    stale = sorted(p.name for p in (HERE / "golden").glob("*.png") if p.stem not in expected)
    assert not stale, f"goldens without a scene in tests/scenes/ or examples/: {stale}"
