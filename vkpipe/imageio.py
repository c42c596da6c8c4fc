"""PNG reading and atomic writing."""
from __future__ import annotations

import os
import struct
import zlib
from pathlib import Path

import numpy as np

from .errors import SceneError

# Renders are written often and read rarely: zlib level 1 with run-length
# matching on "Up"-filtered rows encodes a 1024² W1 frame in ~10 ms (Pillow:
# 21 ms at level 1, 59 ms at its default 6) into a file 30 % larger than level 6.
PNG_COMPRESS_LEVEL = 1
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def encode_png(pixels: np.ndarray, level: int = PNG_COMPRESS_LEVEL) -> bytes:
    """uint8 (H, W, 3|4) -> PNG bytes (8-bit RGB or RGBA, every row filtered "Up")."""
    height, width, channels = pixels.shape
    rows = np.ascontiguousarray(pixels).reshape(height, width * channels)
    filtered = np.empty((height, width * channels + 1), np.uint8)
    filtered[:, 0] = 2                       # filter type Up: byte minus the byte above
    filtered[0, 1:] = rows[0]
    np.subtract(rows[1:], rows[:-1], out=filtered[1:, 1:])   # wraps modulo 256, as PNG wants
    data = _zlib_stream(filtered.reshape(-1), level)
    colour_type = 6 if channels == 4 else 2
    header = struct.pack(">IIBBBBB", width, height, 8, colour_type, 0, 0, 0)
    return _PNG_SIGNATURE + _chunk(b"IHDR", header) + _chunk(b"IDAT", data) + _chunk(b"IEND", b"")


# Below this many bytes one thread compresses; above, the rows are cut into one
# slice per core, each deflated on its own thread (zlib releases the GIL) and
# the raw deflate streams joined: a 1024² frame 14 -> ~8 ms on 2 cores.
PARALLEL_DEFLATE_BYTES = 1 << 20


def _zlib_stream(data: np.ndarray, level: int) -> bytes:
    """A zlib stream of ``data`` (RFC 1950), deflated in parallel slices when large.

    Each slice but the last ends with a full flush (byte-aligned, no final
    block, no back-references across it), so the raw deflate streams
    concatenate into one valid stream; the header and the Adler-32 of the
    whole input are written here."""
    slices = min(os.cpu_count() or 1, 4) if data.size >= PARALLEL_DEFLATE_BYTES else 1
    if slices == 1:
        compressor = zlib.compressobj(level, zlib.DEFLATED, 15, 9, zlib.Z_RLE)
        return compressor.compress(data) + compressor.flush()
    import threading      # not concurrent.futures: its import costs a cold start ~7 ms

    bounds = np.linspace(0, data.size, slices + 1).astype(int)
    parts = [data[a:b] for a, b in zip(bounds[:-1], bounds[1:])]
    bodies: list[bytes | BaseException | None] = [None] * slices

    def deflate(index: int) -> None:
        try:
            compressor = zlib.compressobj(level, zlib.DEFLATED, -15, 9, zlib.Z_RLE)
            last = index == slices - 1
            bodies[index] = (compressor.compress(parts[index])
                             + compressor.flush(zlib.Z_FINISH if last else zlib.Z_FULL_FLUSH))
        except BaseException as error:      # handed to the calling thread
            bodies[index] = error

    workers = [threading.Thread(target=deflate, args=(index,)) for index in range(1, slices)]
    for worker in workers:
        worker.start()
    deflate(0)
    for worker in workers:
        worker.join()
    for body in bodies:
        if isinstance(body, BaseException):
            raise body
    header = bytes([0x78, 0x01])             # deflate, 32 KiB window, fastest-level flag, check bits
    return header + b"".join(bodies) + struct.pack(">I", zlib.adler32(data))


def _chunk(kind: bytes, body: bytes) -> bytes:
    return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))


def check_output_path(path: str | os.PathLike, suffixes: tuple[str, ...] = (".png",)) -> Path:
    """Fail early (before any rendering) on an output path that cannot be written."""
    out = Path(path)
    if out.suffix.lower() not in suffixes:
        raise SceneError(f"output {str(out)!r} must end in {' or '.join(suffixes)}")
    folder = out.parent if str(out.parent) else Path(".")
    if not folder.is_dir():
        raise SceneError(f"output folder {str(folder)!r} does not exist")
    if out.is_dir():
        raise SceneError(f"output {str(out)!r} is a folder")
    if not os.access(folder, os.W_OK):
        raise SceneError(f"output folder {str(folder)!r} is not writable")
    return out


def write_png(path: str | os.PathLike, pixels: np.ndarray) -> Path:
    """Write uint8 (H, W, 3|4) pixels to ``path`` via a temporary file and a rename,
    so a crash or a full disk never leaves a half-written PNG behind."""
    out = check_output_path(path)
    if pixels.dtype != np.uint8 or pixels.ndim != 3 or pixels.shape[2] not in (3, 4):
        raise ValueError(f"expected uint8 (H, W, 3|4) pixels, got {pixels.dtype} {pixels.shape}")
    encoded = encode_png(pixels)
    fd, temporary = create_temporary(out.parent or Path("."), out.name)
    try:
        with os.fdopen(fd, "wb") as handle:
            handle.write(encoded)
        os.replace(temporary, out)
    except OSError as error:
        _remove_quietly(temporary)
        raise SceneError(f"cannot write {str(out)!r}: {error.strerror or error}") from None
    except BaseException:
        _remove_quietly(temporary)
        raise
    return out


def read_image(path: str | os.PathLike) -> np.ndarray:
    """Any image Pillow reads, as uint8 (H, W, 3) or (H, W, 4)."""
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as image:
            image.load()
            if image.mode not in ("RGB", "RGBA"):
                image = image.convert("RGBA" if "A" in image.getbands() else "RGB")
            return np.asarray(image, dtype=np.uint8).copy()
    except FileNotFoundError:
        raise SceneError(f"{str(path)!r} not found") from None
    except (UnidentifiedImageError, OSError) as error:
        raise SceneError(f"cannot read image {str(path)!r}: {error}") from None


def create_temporary(directory: str | os.PathLike, name: str) -> tuple[int, str]:
    """(fd, path) of a new file ``.NAME.RANDOM.tmp`` in ``directory``, opened for
    writing, for an atomic write (write, then os.replace onto the real name).
    Created with mode 0o666 so the user's umask gives it the usual mode (unlike
    tempfile.mkstemp's 0600, and without changing the process umask, which
    another thread might be relying on); not via tempfile, whose import costs a
    cold start ~4 ms."""
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0) | getattr(os, "O_BINARY", 0)
    for _ in range(100):
        path = os.path.join(os.fspath(directory), f".{name}.{os.urandom(6).hex()}.tmp")
        try:
            return os.open(path, flags, 0o666), path
        except FileExistsError:
            continue
    raise FileExistsError(f"cannot create a temporary file in {directory}")


def _remove_quietly(path: str) -> None:
    try:
        os.unlink(path)
    except OSError:
        pass
