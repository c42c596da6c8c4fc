"""Image reading (capped, non-blocking), PNG encoding, and the one atomic-write path."""
from __future__ import annotations

import os
import re
import stat
import struct
import warnings
import zlib
from pathlib import Path
from typing import BinaryIO, Callable

import numpy as np

from .errors import SceneError

# Renders are written often and read rarely: zlib level 1 with run-length
# matching on "Up"-filtered rows is several times faster than Pillow's encoder
# for a file somewhat larger than level 6 (docs/performance.md, "PNG output").
PNG_COMPRESS_LEVEL = 1
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def encode_png(pixels: np.ndarray, level: int = PNG_COMPRESS_LEVEL) -> bytes:
    """uint8 or uint16 (H, W, 3|4) -> PNG bytes (8- or 16-bit RGB or RGBA, every row
    filtered "Up")."""
    height, width, channels = pixels.shape
    if pixels.dtype == np.uint16:
        # 16-bit samples are stored big-endian; PNG filters work on bytes, and "Up"
        # subtracts the byte at the same place in the row above, so the 16-bit rows
        # as bytes are filtered exactly as 8-bit ones.
        depth, row_bytes = 16, width * channels * 2
        rows = np.ascontiguousarray(pixels, dtype=">u2").view(np.uint8).reshape(height, row_bytes)
    elif pixels.dtype == np.uint8:
        depth, row_bytes = 8, width * channels
        rows = np.ascontiguousarray(pixels).reshape(height, row_bytes)
    else:
        raise ValueError(f"expected uint8 or uint16 pixels, got {pixels.dtype}")
    filtered = np.empty((height, row_bytes + 1), np.uint8)
    filtered[:, 0] = 2                       # filter type Up: byte minus the byte above
    filtered[0, 1:] = rows[0]
    np.subtract(rows[1:], rows[:-1], out=filtered[1:, 1:])   # wraps modulo 256, as PNG wants
    data = _zlib_stream(filtered.reshape(-1), level)
    colour_type = 6 if channels == 4 else 2
    header = struct.pack(">IIBBBBB", width, height, depth, colour_type, 0, 0, 0)
    return _PNG_SIGNATURE + _chunk(b"IHDR", header) + _chunk(b"IDAT", data) + _chunk(b"IEND", b"")


# Below this many bytes one thread compresses; above, the rows are cut into one
# slice per core, each deflated on its own thread (zlib releases the GIL) and
# the raw deflate streams joined (docs/performance.md, "PNG output").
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
    import threading      # not concurrent.futures: its import lengthens a cold start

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
    """Write uint8 or uint16 (H, W, 3|4) pixels to ``path`` via a temporary file and a
    rename, so a crash or a full disk never leaves a half-written PNG behind."""
    out = check_output_path(path)
    if pixels.dtype not in (np.uint8, np.uint16) or pixels.ndim != 3 or pixels.shape[2] not in (3, 4):
        raise ValueError(f"expected uint8 or uint16 (H, W, 3|4) pixels, got {pixels.dtype} {pixels.shape}")
    encoded = encode_png(pixels)
    return write_atomically(out, lambda handle: handle.write(encoded))


def write_atomically(out: str | os.PathLike, write: Callable[[BinaryIO], object], *,
                     to_name: bool = False, suffix: str = ".tmp") -> Path:
    """Call ``write(handle)`` on a temporary file beside ``out``, then rename it onto
    ``out``: a failure at any point (a full disk, an exception in ``write``)
    removes the temporary and leaves no half-written file. An OSError becomes a
    SceneError naming ``out`` (the output is the user's input).

    With ``to_name``, ``write`` gets the temporary's path (an empty file, closed)
    instead of a handle, for a writer that opens the file itself (ffmpeg);
    ``suffix`` ends the temporary's name (ffmpeg picks the container from it).
    Every file vkpipe writes (PNG, GIF, MP4, CSV, chart) goes through here."""
    out = Path(out)
    # The name is known before the file exists, so that a Ctrl-C landing between the
    # open and the assignment of its result still removes the temporary.
    names: list[str] = []
    try:
        fd = create_temporary(out.parent, out.name, suffix, names)
        temporary = names[0]
        if to_name:
            os.close(fd)
            write(temporary)
        else:
            with os.fdopen(fd, "wb") as handle:
                write(handle)
        os.replace(temporary, out)
    except OSError as error:
        for name in names:
            _remove_quietly(name)
        raise SceneError(f"cannot write {str(out)!r}: {error.strerror or error}") from None
    except BaseException:
        for name in names:
            _remove_quietly(name)
        raise
    return out


# Caps on the image files vkpipe reads (textures, `vkpipe diff` inputs), checked
# before decoding so that a mistaken or hostile file costs neither memory nor
# time: the file size from its inode, the pixel count from its header.
MAX_IMAGE_FILE_BYTES = 512 << 20
MAX_IMAGE_PIXELS = 1 << 26            # 8192 x 8192: 256 MiB as RGBA8, 341 MiB with mipmaps
_FILE_KINDS = ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a character device"),
               (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket"))


class ImageFileError(SceneError):
    """An image file that cannot be read: ``path`` and ``reason`` kept apart so a
    caller can name the file under its own key path."""

    def __init__(self, path: str | os.PathLike, reason: str) -> None:
        self.path = os.fspath(path)
        self.reason = reason
        super().__init__(f"cannot read image {self.path}: {reason}")


def open_image_file(path: str | os.PathLike, *, max_bytes: int = MAX_IMAGE_FILE_BYTES) -> BinaryIO:
    """``path`` opened for binary reading, if it is a regular file of at most
    ``max_bytes``; otherwise ImageFileError, without blocking: a FIFO is never
    opened for reading (that waits for a writer), and the open itself is
    non-blocking, so a FIFO swapped in after the check is refused as well."""
    try:
        info = os.stat(path)
    except FileNotFoundError:
        raise ImageFileError(path, "not found") from None
    except OSError as error:
        raise ImageFileError(path, error.strerror or str(error)) from None
    except ValueError as error:             # a NUL character in the path
        raise ImageFileError(path, str(error)) from None
    _check_regular(path, info, max_bytes)
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0) | getattr(os, "O_BINARY", 0)
    try:
        fd = os.open(path, flags)
    except OSError as error:
        raise ImageFileError(path, error.strerror or str(error)) from None
    try:
        _check_regular(path, os.fstat(fd), max_bytes)
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def _check_regular(path: str | os.PathLike, info: os.stat_result, max_bytes: int) -> None:
    if not stat.S_ISREG(info.st_mode):
        kind = next((name for test, name in _FILE_KINDS if test(info.st_mode)), "a special file")
        raise ImageFileError(path, f"{kind}, not a regular file")
    if info.st_size > max_bytes:
        raise ImageFileError(path, f"the file is {_mib(info.st_size)}, over the cap of {_mib(max_bytes)} "
                                   "on image files")


def _mib(size: int) -> str:
    return f"{size / (1 << 20):.1f} MiB" if size % (1 << 20) else f"{size >> 20} MiB"


def read_image(path: str | os.PathLike, *, max_dimension: int | None = None,
               max_pixels: int = MAX_IMAGE_PIXELS, max_bytes: int = MAX_IMAGE_FILE_BYTES) -> np.ndarray:
    """Any image Pillow reads, as uint8 (H, W, 3) or (H, W, 4) (the first frame).

    Refused with ImageFileError (exit 2), before any pixel is decoded: a file
    that is not a regular file or is over ``max_bytes``; an image over
    ``max_pixels`` pixels or with a side over ``max_dimension`` (a device's
    maxImageDimension2D); a decompression bomb. Pillow's warnings are handled
    here, never printed."""
    from PIL import Image

    with open_image_file(path, max_bytes=max_bytes) as handle:
        # Pillow warns (DecompressionBombWarning) before it raises, and other
        # warnings (odd EXIF, palette transparency) say nothing about a file
        # that decoded: the first is made an error, the rest are dropped, so
        # no stderr line appears on a successful render or diff.
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            warnings.simplefilter("error", Image.DecompressionBombWarning)
            try:
                image = Image.open(handle)
            except (Image.DecompressionBombError, Image.DecompressionBombWarning) as error:
                raise ImageFileError(path, _bomb_reason(error, max_pixels)) from None
            except Exception as error:      # Pillow reports a malformed header many ways
                raise ImageFileError(path, _decoder_reason(error)) from None
            with image:
                _check_size(path, image.size, max_dimension, max_pixels)
                try:
                    return _pixels(image)
                except (Image.DecompressionBombError, Image.DecompressionBombWarning) as error:
                    raise ImageFileError(path, _bomb_reason(error, max_pixels)) from None
                except MemoryError:
                    raise ImageFileError(path, "out of memory while decoding it") from None
                except Exception as error:
                    raise ImageFileError(path, _decoder_reason(error)) from None


def _check_size(path: str | os.PathLike, size: tuple[int, int], max_dimension: int | None,
                max_pixels: int) -> None:
    width, height = size
    if width < 1 or height < 1:
        raise ImageFileError(path, f"the image is {width}x{height} pixels")
    if max_dimension is not None and max(width, height) > max_dimension:
        raise ImageFileError(path, f"the image is {width}x{height} pixels, over the device's "
                                   f"maxImageDimension2D of {max_dimension}")
    if width * height > max_pixels:
        raise ImageFileError(path, f"the image is {width}x{height} = {width * height} pixels, over the cap "
                                   f"of {max_pixels} pixels; a possible decompression bomb")


def _pixels(image) -> np.ndarray:
    image.load()
    if image.mode.startswith("I;16"):
        # 16-bit grey: the top byte (convert("RGB") would clip every value over 255).
        grey = (np.asarray(image).astype(np.uint16) >> 8).astype(np.uint8)
        return np.repeat(grey[:, :, None], 3, axis=2)
    if image.mode not in ("RGB", "RGBA"):
        alpha = "A" in image.getbands() or "transparency" in image.info
        image = image.convert("RGBA" if alpha else "RGB")
    return np.asarray(image, dtype=np.uint8).copy()


def _bomb_reason(error: Exception, max_pixels: int) -> str:
    # Pillow checks its own limit (Image.MAX_IMAGE_PIXELS, by default above
    # MAX_IMAGE_PIXELS) while opening, before _check_size sees the header:
    # the same refusal, worded as the cap vkpipe documents where it applies.
    found = re.search(r"\((\d+) pixels\)", str(error))
    if found and int(found.group(1)) > max_pixels:
        return (f"the image has {int(found.group(1))} pixels, over the cap of {max_pixels} pixels; "
                "a possible decompression bomb")
    return "a possible decompression bomb: " + str(error).split(", could be")[0]


def _decoder_reason(error: Exception) -> str:
    from PIL import UnidentifiedImageError

    if isinstance(error, UnidentifiedImageError):
        return "not in an image format Pillow reads"
    text = " ".join(str(error).split())
    return text or type(error).__name__


def create_temporary(directory: str | os.PathLike, name: str, suffix: str = ".tmp",
                     names: list[str] | None = None) -> int:
    """The fd of a new file ``.NAME.RANDOM.tmp`` (``suffix`` in place of ``.tmp``) in
    ``directory``, opened for writing, for an atomic write (write, then os.replace
    onto the real name); its path is appended to ``names`` *before* it is created,
    so that an interrupt at any instant leaves the caller knowing what to remove
    (the 48 random bits make removing another writer's file there out of reach).
    Created with mode 0o666 so the user's umask gives it the usual mode (unlike
    tempfile.mkstemp's 0600, and without changing the process umask, which another
    thread might be relying on); not via tempfile, whose import would lengthen
    every cold start (docs/performance.md)."""
    names = [] if names is None else names
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0) | getattr(os, "O_BINARY", 0)
    for _ in range(100):
        names[:] = [os.path.join(os.fspath(directory), f".{name}.{os.urandom(6).hex()}{suffix}")]
        try:
            return os.open(names[0], flags, 0o666)
        except FileExistsError:
            continue
    names.clear()
    raise FileExistsError(f"cannot create a temporary file in {directory}")


def _remove_quietly(path: str) -> None:
    try:
        os.unlink(path)
    except OSError:
        pass
