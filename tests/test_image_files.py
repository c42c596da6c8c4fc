"""Reading image files safely (textures and `vkpipe diff` inputs): special files,
oversized files, decompression bombs and images over the device's or vkpipe's
limits are exit 2 with one line naming the file (and the key path for a
texture), decided before any pixel is decoded, with no Pillow warning on stderr."""
from __future__ import annotations

import os
import struct
import subprocess
import sys
import threading
import warnings
import zlib
from pathlib import Path

import numpy as np
import pytest

from vkpipe.errors import SceneError
from vkpipe.imageio import MAX_IMAGE_FILE_BYTES, MAX_IMAGE_PIXELS, ImageFileError, read_image, write_png
from vkpipe.scene import scene_from_dict

ROOT = Path(__file__).resolve().parent.parent


def png_header_only(path: Path, width: int, height: int, *, rows: int | None = None) -> Path:
    """A 1-bit grey PNG declaring width x height, with pixel data for ``rows`` rows
    (default all): with few rows, a few hundred bytes however large the declared
    image (a bomb's header)."""
    def chunk(kind: bytes, body: bytes) -> bytes:
        return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))

    header = struct.pack(">IIBBBBB", width, height, 1, 0, 0, 0, 0)
    data = zlib.compress(b"\0" * ((1 + (width + 7) // 8) * (height if rows is None else rows)), 9)
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", data) + chunk(b"IEND", b""))
    return path


def png_bomb(path: Path, side: int) -> Path:
    """A complete, valid side x side 1-bit PNG of zeros: ~side² / 8 bytes of
    pixels deflated to a few dozen KiB."""
    def chunk(kind: bytes, body: bytes) -> bytes:
        return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))

    deflate = zlib.compressobj(9)
    row = b"\0" * (1 + (side + 7) // 8)
    data = b"".join(deflate.compress(row) for _ in range(side)) + deflate.flush()
    header = struct.pack(">IIBBBBB", side, side, 1, 0, 0, 0, 0)
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", data) + chunk(b"IEND", b""))
    return path


def call_unblocking_fifo(fifo: Path, call, timeout: float = 10.0):
    """call() on a thread; if it is still running after ``timeout`` (blocked opening
    the FIFO for reading), open the FIFO's writing end so it can finish, and
    report that it blocked."""
    outcome: dict = {}

    def run() -> None:
        try:
            outcome["value"] = call()
        except BaseException as error:      # handed to the test's thread
            outcome["error"] = error

    worker = threading.Thread(target=run, daemon=True)
    worker.start()
    worker.join(timeout)
    blocked = worker.is_alive()
    if blocked:
        with open(fifo, "wb"):
            pass
        worker.join(timeout)
    return blocked, outcome


def no_warnings(call):
    """call()'s result, or the SceneError it raised; fails if any warning was issued."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            result = call()
        except SceneError as error:
            result = error
    assert not caught, [str(w.message) for w in caught]
    return result


# -- read_image ---------------------------------------------------------------

def test_a_fifo_is_refused_without_blocking(tmp_path):
    fifo = tmp_path / "t.png"
    os.mkfifo(fifo)
    blocked, outcome = call_unblocking_fifo(fifo, lambda: read_image(fifo))
    assert not blocked
    error = outcome["error"]
    assert isinstance(error, ImageFileError) and error.path == str(fifo)
    assert "FIFO" in error.reason and "not a regular file" in error.reason


@pytest.mark.parametrize("kind", ["a directory", "a character device"])
def test_special_files_are_refused(tmp_path, kind):
    if kind == "a directory":
        path = tmp_path / "d.png"
        path.mkdir()
    else:
        path = Path("/dev/null")
    with pytest.raises(ImageFileError) as info:
        read_image(path)
    assert info.value.reason == f"{kind}, not a regular file"
    assert str(path) in str(info.value)


def test_a_path_with_a_nul_character_is_refused():
    with pytest.raises(ImageFileError, match="null byte"):
        read_image("a\0b.png")


def test_a_file_over_the_size_cap_is_refused_before_reading(tmp_path):
    path = tmp_path / "huge.png"
    png_header_only(path, 8, 8)
    os.truncate(path, MAX_IMAGE_FILE_BYTES + 1)         # sparse: no disk used
    with pytest.raises(ImageFileError, match="over the cap of 512 MiB") as info:
        read_image(path)
    assert info.value.path == str(path)
    # At the cap exactly, the size is accepted (and the tail of zeros is ignored by Pillow).
    os.truncate(path, MAX_IMAGE_FILE_BYTES)
    assert read_image(path).shape == (8, 8, 3)


@pytest.mark.parametrize("side", [10_000, 20_000])   # Pillow warns above 89.5 M pixels, raises above 179 M
def test_decompression_bombs_are_refused_without_warnings(tmp_path, side):
    if side == 20_000:
        path = png_bomb(tmp_path / "bomb.png", side)
    else:
        path = png_header_only(tmp_path / "b.png", side, side, rows=4)
    assert path.stat().st_size < 100_000
    error = no_warnings(lambda: read_image(path))
    assert isinstance(error, ImageFileError), error
    assert error.reason == (f"the image has {side * side} pixels, over the cap of {MAX_IMAGE_PIXELS} pixels; "
                            "a possible decompression bomb")


def test_the_pixel_cap_applies_below_pillows_own_limit(tmp_path):
    assert MAX_IMAGE_PIXELS == 8192 * 8192
    path = png_header_only(tmp_path / "big.png", 9000, 8000, rows=4)     # 72 M pixels: Pillow alone says nothing
    error = no_warnings(lambda: read_image(path))
    assert isinstance(error, ImageFileError)
    assert "9000x8000 = 72000000 pixels, over the cap of 67108864" in error.reason
    # A lower cap of the caller's: the same refusal; exactly at it, the image is read.
    png_header_only(tmp_path / "ok.png", 64, 4)
    with pytest.raises(ImageFileError, match="over the cap of 255 pixels"):
        read_image(tmp_path / "ok.png", max_pixels=255)
    assert read_image(tmp_path / "ok.png", max_pixels=256).shape == (4, 64, 3)


def test_a_side_over_max_dimension_is_refused_before_decoding(tmp_path):
    path = png_header_only(tmp_path / "wide.png", 17000, 1, rows=1)
    with pytest.raises(ImageFileError, match="17000x1 pixels, over the device's maxImageDimension2D of 16384"):
        read_image(path, max_dimension=16384)
    assert read_image(path).shape == (1, 17000, 3)      # no device limit: a diff input may be that wide


def test_a_lowered_pillow_limit_is_a_refusal_not_a_printed_warning(tmp_path, monkeypatch):
    from PIL import Image

    path = write_png(tmp_path / "a.png", np.zeros((40, 40, 3), np.uint8))
    monkeypatch.setattr(Image, "MAX_IMAGE_PIXELS", 1000)    # 1600 pixels: Pillow's warning range
    error = no_warnings(lambda: read_image(path))
    assert isinstance(error, ImageFileError) and "decompression bomb" in error.reason


def test_truncated_and_non_image_files_are_refused(tmp_path):
    good = write_png(tmp_path / "a.png", np.random.default_rng(0).integers(0, 256, (64, 64, 3)).astype(np.uint8))
    (tmp_path / "cut.png").write_bytes(good.read_bytes()[:200])
    (tmp_path / "text.png").write_text("not an image")
    for name in ("cut.png", "text.png"):
        error = no_warnings(lambda: read_image(tmp_path / name))
        assert isinstance(error, ImageFileError) and error.path == str(tmp_path / name)
        assert "\n" not in str(error)
    assert "not in an image format Pillow reads" in str(no_warnings(lambda: read_image(tmp_path / "text.png")))


def test_sixteen_bit_grey_keeps_its_top_byte(tmp_path):
    from PIL import Image

    values = np.array([[0, 255, 256, 40000, 65535]], np.uint16)
    Image.fromarray(values).save(tmp_path / "g16.png")
    pixels = read_image(tmp_path / "g16.png")
    assert pixels[0, :, 0].tolist() == [0, 0, 1, 156, 255] and pixels.shape == (1, 5, 3)


# -- textures in the renderer ---------------------------------------------------

def texture_scene(path: Path):
    return scene_from_dict({"image": {"width": 16, "height": 16}, "camera": {"eye": [0.0, 5.0, 0.0], "vup": [0, 0, -1]},
                            "material": {"wood": {"texture": str(path)}},
                            "object": [{"surface": "plane", "material": "wood"}]}, source="s.toml")


def test_a_texture_wider_than_the_device_is_bad_input(renderer, tmp_path):
    limit = int(renderer.device.limits.maxImageDimension2D)
    path = png_header_only(tmp_path / "wide.png", limit + 1, 1, rows=1)
    with pytest.raises(SceneError) as info:
        renderer.render(texture_scene(path))
    error = info.value
    assert type(error) is SceneError and error.key_path == "material.wood.texture" and error.file == "s.toml"
    assert str(path) in str(error) and f"{limit + 1}x1" in str(error) and "maxImageDimension2D" in str(error)
    # At the limit it is uploaded (every level of a limit x 1 chain).
    write_png(tmp_path / "edge.png", np.full((1, limit, 3), 200, np.uint8))
    assert renderer.render(texture_scene(tmp_path / "edge.png")).any()


def test_a_texture_replaced_by_a_fifo_after_loading_is_refused_without_blocking(renderer, tmp_path):
    path = write_png(tmp_path / "t.png", np.zeros((4, 4, 3), np.uint8))
    scene = texture_scene(path)
    path.unlink()
    os.mkfifo(path)
    blocked, outcome = call_unblocking_fifo(path, lambda: renderer.render(scene))
    assert not blocked
    error = outcome["error"]
    assert isinstance(error, SceneError) and error.key_path == "material.wood.texture"
    assert "FIFO, not a regular file" in str(error) and str(path) in str(error)


def test_a_bomb_texture_is_bad_input(renderer, tmp_path):
    path = png_bomb(tmp_path / "bomb.png", 20_000)
    error = no_warnings(lambda: renderer.render(texture_scene(path)))
    assert isinstance(error, SceneError) and error.key_path == "material.wood.texture"
    assert "decompression bomb" in str(error)


def test_loading_a_scene_with_a_fifo_texture_does_not_block(tmp_path):
    fifo = tmp_path / "t.png"
    os.mkfifo(fifo)
    blocked, outcome = call_unblocking_fifo(fifo, lambda: texture_scene(fifo), timeout=5.0)
    assert not blocked
    assert isinstance(outcome.get("error"), SceneError) and "FIFO" in str(outcome["error"])


# -- the command line -----------------------------------------------------------

def run_cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, VKPIPE_VALIDATION="1")
    env.pop("VKPIPE_DEBUG", None)
    return subprocess.run([sys.executable, "-m", "vkpipe", *args], capture_output=True, text=True, env=env,
                          cwd=cwd, timeout=120)


def assert_one_line(result: subprocess.CompletedProcess, code: int, *needles: str) -> None:
    assert result.returncode == code, (result.returncode, result.stderr)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in result.stderr, result.stderr
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])


SCENE = '[material.m]\ntexture = "{name}"\n[[object]]\nsurface = "plane"\nmaterial = "m"\n'


def test_render_refuses_bad_textures_with_one_line(tmp_path):
    png_header_only(tmp_path / "wide.png", 17000, 1, rows=1)
    png_bomb(tmp_path / "bomb.png", 20_000)
    png_header_only(tmp_path / "huge.png", 8, 8)
    os.truncate(tmp_path / "huge.png", MAX_IMAGE_FILE_BYTES + (1 << 20))
    cases = {"wide.png": "maxImageDimension2D", "bomb.png": "decompression bomb", "huge.png": "513 MiB"}
    for name, needle in cases.items():
        (tmp_path / "s.toml").write_text(SCENE.format(name=name))
        result = run_cli("render", "s.toml", "-o", "o.png", "--width", "16", "--height", "16", cwd=tmp_path)
        assert_one_line(result, 2, "s.toml", "material.m.texture", name, needle)
        assert not (tmp_path / "o.png").exists()


def test_render_with_an_odd_texture_is_clean(tmp_path):
    write_png(tmp_path / "odd.png", np.random.default_rng(3).integers(0, 256, (61, 101, 3)).astype(np.uint8))
    (tmp_path / "s.toml").write_text(SCENE.format(name="odd.png"))
    result = run_cli("render", "s.toml", "-o", "o.png", "--width", "32", "--height", "32", cwd=tmp_path)
    assert result.returncode == 0 and result.stderr == "", result.stderr


def test_diff_refuses_fifos_bombs_and_oversized_files_with_one_line(tmp_path):
    write_png(tmp_path / "a.png", np.zeros((8, 8, 3), np.uint8))
    os.mkfifo(tmp_path / "fifo.png")
    png_bomb(tmp_path / "bomb.png", 20_000)
    png_header_only(tmp_path / "warn.png", 10_000, 10_000, rows=4)
    png_header_only(tmp_path / "huge.png", 8, 8)
    os.truncate(tmp_path / "huge.png", MAX_IMAGE_FILE_BYTES + 1)
    cases = {"fifo.png": "FIFO", "bomb.png": "decompression bomb", "warn.png": "decompression bomb",
             "huge.png": "cap of 512 MiB"}
    for name, needle in cases.items():
        assert_one_line(run_cli("diff", "a.png", name, cwd=tmp_path), 2, name, needle)
        assert_one_line(run_cli("diff", name, "a.png", cwd=tmp_path), 2, name, needle)
    same = run_cli("diff", "a.png", "a.png", cwd=tmp_path)
    assert same.returncode == 0 and same.stderr == "", same.stderr
