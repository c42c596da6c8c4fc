"""PNG encoding: what vkpipe writes, Pillow (an independent decoder) reads back exactly."""
from __future__ import annotations

import os
import numpy as np
import pytest
from PIL import Image

from vkpipe.errors import SceneError
from vkpipe.imageio import read_image, write_png


# (640, 700, 4) and (1024, 1024, 3) are deflated in parallel slices (imageio.PARALLEL_DEFLATE_BYTES).
@pytest.mark.parametrize("shape", [(1, 1, 3), (7, 5, 3), (64, 33, 4), (256, 256, 3), (640, 700, 4),
                                   (1024, 1024, 3)])
def test_png_round_trip_through_pillow(tmp_path, shape, monkeypatch):
    monkeypatch.setattr("os.cpu_count", lambda: 4)    # the parallel slices also on a 1-core runner
    rng = np.random.default_rng(sum(shape))
    pixels = rng.integers(0, 256, shape, dtype=np.uint8)
    pixels[: shape[0] // 2] = 17            # runs and noise both
    path = write_png(tmp_path / "x.png", pixels)
    with Image.open(path) as image:
        assert image.mode == ("RGBA" if shape[2] == 4 else "RGB")
        assert np.array_equal(np.asarray(image), pixels)
    assert np.array_equal(read_image(path), pixels)


def test_write_png_refuses_bad_paths(tmp_path):
    pixels = np.zeros((2, 2, 3), np.uint8)
    with pytest.raises(SceneError, match="does not exist"):
        write_png(tmp_path / "missing" / "x.png", pixels)
    with pytest.raises(SceneError, match=".png"):
        write_png(tmp_path / "x.jpg", pixels)
    assert list(tmp_path.iterdir()) == []


def test_parallel_deflate_is_one_valid_zlib_stream(monkeypatch):
    import zlib

    from vkpipe.imageio import PARALLEL_DEFLATE_BYTES, _zlib_stream

    monkeypatch.setattr("os.cpu_count", lambda: 4)    # the parallel path even on a 1-core runner
    rng = np.random.default_rng(3)
    data = rng.integers(0, 4, 3 * PARALLEL_DEFLATE_BYTES + 12345, dtype=np.uint8)   # compressible noise
    stream = _zlib_stream(data, 1)
    assert zlib.decompress(stream) == data.tobytes()          # zlib checks the header and the Adler-32
    assert len(stream) < data.size // 2


def test_written_files_get_the_users_umask(tmp_path):
    """Atomic writes create their temporary file with 0o666 minus the umask
    (the mode any other new file would get), and leave no temporary behind."""
    import os

    previous = os.umask(0o027)
    try:
        path = write_png(tmp_path / "x.png", np.zeros((2, 2, 3), np.uint8))
    finally:
        os.umask(previous)
    assert path.stat().st_mode & 0o777 == 0o640
    assert [p.name for p in tmp_path.iterdir()] == ["x.png"]


def test_write_atomically_by_name_for_writers_that_open_the_file_themselves(tmp_path):
    """The MP4 path: the writer gets the temporary's name (ending in the suffix it
    asked for), and a writer that fails leaves neither the output nor a temporary."""
    from vkpipe.imageio import write_atomically

    seen = []

    def writer(name: str) -> None:
        seen.append(name)
        with open(name, "wb") as handle:
            handle.write(b"frames")

    out = write_atomically(tmp_path / "clip.mp4", writer, to_name=True, suffix=".mp4")
    assert out.read_bytes() == b"frames" and seen[0].endswith(".mp4") and seen[0] != str(out)
    assert [p.name for p in tmp_path.iterdir()] == ["clip.mp4"]

    def failing(name: str) -> None:
        with open(name, "wb") as handle:
            handle.write(b"half")
        raise RuntimeError("encoder died")

    with pytest.raises(RuntimeError, match="encoder died"):
        write_atomically(tmp_path / "other.mp4", failing, to_name=True, suffix=".mp4")
    assert [p.name for p in tmp_path.iterdir()] == ["clip.mp4"]
    with pytest.raises(SceneError, match="cannot write"):
        write_atomically(tmp_path / "missing" / "x.csv", lambda handle: handle.write(b"x"))


def test_an_interrupt_just_after_the_temporary_is_created_leaves_no_file(tmp_path, monkeypatch):
    """Ctrl-C can land between os.open creating the temporary and its result being
    stored (a batch interrupted while it writes a frame): the temporary still goes."""
    import vkpipe.imageio as imageio

    real_open = os.open

    def open_then_interrupt(path, flags, mode=0o777):
        fd = real_open(path, flags, mode)
        os.close(fd)
        raise KeyboardInterrupt

    monkeypatch.setattr(imageio.os, "open", open_then_interrupt)
    with pytest.raises(KeyboardInterrupt):
        imageio.write_png(tmp_path / "frame.png", np.zeros((2, 2, 3), np.uint8))
    assert list(tmp_path.iterdir()) == []
