"""PNG reading and atomic writing."""
from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

from .errors import SceneError

# zlib level 1 encodes a 1024² frame several times faster than Pillow's
# default (6) for a file ~20-40 % larger; renders are written often and read rarely.
PNG_COMPRESS_LEVEL = 1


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
    from PIL import Image

    out = check_output_path(path)
    if pixels.dtype != np.uint8 or pixels.ndim != 3 or pixels.shape[2] not in (3, 4):
        raise ValueError(f"expected uint8 (H, W, 3|4) pixels, got {pixels.dtype} {pixels.shape}")
    mode = "RGBA" if pixels.shape[2] == 4 else "RGB"
    fd, temporary = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent or ".")
    try:
        with os.fdopen(fd, "wb") as handle:
            Image.fromarray(pixels, mode).save(handle, format="PNG", compress_level=PNG_COMPRESS_LEVEL)
        # mkstemp makes the file private (0600); a PNG should get the user's usual mode.
        os.chmod(temporary, 0o666 & ~_current_umask())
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


def _current_umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _remove_quietly(path: str) -> None:
    try:
        os.unlink(path)
    except OSError:
        pass
