"""Frame output that streams: a GIF written frame by frame (the same frames a
viewer sees as from Pillow's whole-list writer), a frame cap refused before
rendering, and nothing per frame kept by the GIF or numbered-PNG writers."""
from __future__ import annotations

import gc
import subprocess
import sys
import weakref
from pathlib import Path

import numpy as np
import pytest
from PIL import Image, ImageSequence

from vkpipe import animation
from vkpipe.animation import GIF_MAX_FRAMES, check_animation_output, render_animation, write_gif
from vkpipe.errors import SceneError
from vkpipe.scene import parse_scene, scene_at

ROOT = Path(__file__).resolve().parent.parent

ANIMATED = """
[image]
width = 40
height = 30
[camera]
eye = [0.0, 0.0, 4.0]
[[object]]
surface = "sphere"
tessellation = [16, 8]
translate = ["0.2 * frame - 0.5", 0.0, 0.0]
"""


def _frames(count: int, height: int = 24, width: int = 36) -> list[np.ndarray]:
    """A gradient (more colours than a palette holds, in the large size) under a
    moving square; frames 2, 3 of every 5 repeat the one before (a viewer
    shows one longer frame), the last differs from the one before in one pixel."""
    rng = np.random.default_rng(7)
    base = np.zeros((height, width, 3), np.uint8)
    base[..., 0] = np.linspace(0, 255, width)[None, :]
    base[..., 1] = np.linspace(0, 255, height)[:, None]
    out: list[np.ndarray] = []
    for k in range(count):
        if k % 5 in (2, 3):
            out.append(out[-1])
            continue
        frame = base.copy()
        x = (3 * k) % (width - 6)
        frame[4:10, x:x + 6] = rng.integers(0, 256, 3, dtype=np.uint8)
        out.append(frame)
    if count > 2:
        out[-1] = out[-2].copy()
        out[-1][0, 0] = 255 - out[-1][0, 0]
    return out


def _decoded(path: Path) -> tuple[list[np.ndarray], list[int]]:
    with Image.open(path) as gif:
        frames, durations = [], []
        for frame in ImageSequence.Iterator(gif):
            frames.append(np.asarray(frame.convert("RGB")))
            durations.append(frame.info.get("duration"))
        return frames, durations


@pytest.mark.parametrize("size", [(24, 36), (30, 40), (600, 520)])
def test_streamed_gif_shows_the_frames_pillow_would(tmp_path, size):
    frames = _frames(12, *size)
    streamed = write_gif(tmp_path / "streamed.gif", iter(frames), fps=20.0)
    pictures = [Image.fromarray(f) for f in frames]
    pictures[0].save(tmp_path / "pillow.gif", save_all=True, append_images=pictures[1:], duration=50, loop=0)
    ours, our_durations = _decoded(streamed)
    theirs, their_durations = _decoded(tmp_path / "pillow.gif")
    assert len(ours) == len(theirs) <= 12 - 2 * 2        # two runs of three identical frames merged
    for k, (a, b) in enumerate(zip(ours, theirs)):
        assert np.array_equal(a, b), k
    assert our_durations == their_durations and sum(our_durations) == 12 * 50
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pillow.gif", "streamed.gif"]
    with Image.open(streamed) as gif:
        assert gif.info.get("loop") == 0


def test_a_still_gif_longer_than_one_gif_delay_is_kept_whole(tmp_path):
    # 12 identical frames of 60 s: one frame would need a delay over the format's 655.35 s.
    frame = _frames(1)[0]
    out = write_gif(tmp_path / "still.gif", [frame] * 12, fps=1 / 60)
    frames, durations = _decoded(out)
    assert sum(durations) == 12 * 60_000 and max(durations) <= 655_350
    assert all(np.array_equal(f, frames[0]) for f in frames)


def test_gif_writer_holds_one_frame_not_the_animation(tmp_path):
    alive = []

    def produce():
        for k, frame in enumerate(_frames(40)):
            frame = frame.copy()             # a new array per frame, as renders are
            alive.append(weakref.ref(frame))
            gc.collect()
            # When frame k is made, frames before k - 1 must be gone.
            assert sum(ref() is not None for ref in alive[:-2]) == 0, k
            yield frame
            del frame

    write_gif(tmp_path / "a.gif", produce(), fps=30.0)
    assert len(alive) == 40


def test_a_failed_gif_leaves_no_file(tmp_path):
    def produce():
        yield from _frames(3)
        raise RuntimeError("render failed")

    with pytest.raises(RuntimeError, match="render failed"):
        write_gif(tmp_path / "a.gif", produce(), fps=30.0)
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(SceneError, match="no frames"):
        write_gif(tmp_path / "b.gif", iter(()), fps=30.0)
    assert list(tmp_path.iterdir()) == []


def test_gif_frame_cap_is_checked_before_rendering(tmp_path):
    check_animation_output(str(tmp_path / "a.gif"), GIF_MAX_FRAMES)
    with pytest.raises(SceneError, match="at most 100,000 frames, got 100,001"):
        check_animation_output(str(tmp_path / "a.gif"), GIF_MAX_FRAMES + 1)
    check_animation_output(str(tmp_path / "f_#######.png"), GIF_MAX_FRAMES + 1)


def test_cli_refuses_an_over_long_gif_with_one_line(tmp_path):
    scene = tmp_path / "anim.toml"
    scene.write_text(ANIMATED)
    result = subprocess.run([sys.executable, "-m", "vkpipe", "render", str(scene), "-o", str(tmp_path / "a.gif"),
                             "--frames", f"0:{GIF_MAX_FRAMES + 1}"], capture_output=True, text=True, timeout=120)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "at most 100,000 frames" in lines[0], result.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["anim.toml"]


def test_rendered_gif_frames_are_the_renders(renderer, tmp_path):
    scene = parse_scene(ANIMATED)
    out = render_animation(renderer, scene, str(tmp_path / "a.gif"), range(0, 5), progress=False)
    frames, _ = _decoded(out[0])
    assert len(frames) == 5
    for k in (0, 4):
        render = renderer.render(scene_at(scene, k))
        expected = np.asarray(Image.fromarray(render[..., :3]).convert("P", palette=Image.Palette.ADAPTIVE)
                              .convert("RGB"))
        assert np.array_equal(frames[k], expected), k
    assert not np.array_equal(frames[0], frames[4])


def test_numbered_pngs_keep_no_path_per_frame(renderer, tmp_path):
    written = render_animation(renderer, parse_scene(ANIMATED), str(tmp_path / "f_####.png"), range(2, 9),
                               progress=False)
    assert isinstance(written, animation.FramePaths)      # made on demand, not a list of every path
    assert len(written) == 7 and written[0].name == "f_0002.png" and written[-1].name == "f_0008.png"
    assert [p.name for p in written[1:3]] == ["f_0003.png", "f_0004.png"]
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"f_{k:04d}.png" for k in range(2, 9)]
