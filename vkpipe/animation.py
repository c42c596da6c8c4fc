"""Rendering a scene's frames: numbered PNGs, a GIF or an MP4.

A scene is animated when any number in it is an expression of ``frame`` or
``t`` (``t = frame / fps``, see ``[animation]``). Each frame re-evaluates the
scene (``scene_at``) and renders it on one warm Renderer, so meshes whose
parameters change are re-tessellated and the rest stay cached.
"""
from __future__ import annotations

import os
import re
import sys
from pathlib import Path
from typing import Iterator

import numpy as np

from .errors import SceneError
from .imageio import check_output_path, create_temporary, write_png
from .scene import Scene, scene_at

VIDEO_SUFFIXES = (".gif", ".mp4")
_HASHES = re.compile(r"#+")


def frame_path(pattern: str, frame: int) -> Path:
    """``out_####.png`` with frame 7 -> ``out_0007.png``."""
    match = list(_HASHES.finditer(pattern))[-1]
    return Path(pattern[:match.start()] + f"{frame:0{len(match.group())}d}" + pattern[match.end():])


def check_animation_output(output: str, frame_count: int) -> None:
    """Fail before rendering on an output that cannot hold these frames."""
    suffix = Path(output).suffix.lower()
    if suffix in VIDEO_SUFFIXES:
        check_output_path(output, VIDEO_SUFFIXES)
        if suffix == ".mp4":
            _imageio_ffmpeg()
        return
    if frame_count > 1 and not _HASHES.search(Path(output).name):
        raise SceneError(f"output {output!r} holds one frame; for {frame_count} frames use a "
                         "pattern such as out_####.png, or a .gif / .mp4")
    check_output_path(frame_path(output, 0) if _HASHES.search(output) else output)


def frames(renderer, scene: Scene, frame_range: range, *, progress: bool = True) -> Iterator[tuple[int, np.ndarray]]:
    """(frame, pixels) for each frame of ``frame_range``, with a progress bar on stderr."""
    bar = _progress(len(frame_range)) if progress else None
    try:
        for frame in frame_range:
            yield frame, renderer.render(scene_at(scene, frame))
            if bar is not None:
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()


def render_animation(renderer, scene: Scene, output: str, frame_range: range, *,
                     progress: bool = True) -> list[Path]:
    """Render ``frame_range`` of ``scene`` to ``output``; returns the files written."""
    check_animation_output(output, len(frame_range))
    suffix = Path(output).suffix.lower()
    fps = scene.animation.fps if scene.animation else 30.0
    rendered = frames(renderer, scene, frame_range, progress=progress)
    if suffix == ".gif":
        return [_write_gif(output, [pixels for _, pixels in rendered], fps)]
    if suffix == ".mp4":
        return [_write_mp4(output, rendered, fps)]
    return _write_pngs(output, rendered)


def _write_pngs(output: str, rendered) -> list[Path]:
    """Numbered PNGs, each encoded and written on a second thread while the next
    frame renders (zlib and numpy release the GIL): encoding a 1024² frame costs
    ~10 ms, twice a W1 render. At most one frame waits, so memory stays flat."""
    from concurrent.futures import ThreadPoolExecutor, wait

    pattern = bool(_HASHES.search(Path(output).name))
    written: list[Path] = []
    pending = None
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="vkpipe-png") as writer:
        try:
            for frame, pixels in rendered:
                path = frame_path(output, frame) if pattern else Path(output)
                if pending is not None:
                    done, pending = pending, None
                    written.append(done.result())
                pending = writer.submit(write_png, path, pixels)
            if pending is not None:
                done, pending = pending, None
                written.append(done.result())
        finally:
            if pending is not None:      # stopped by a render error or ^C: let the frame in hand finish
                wait([pending])
    return written


def _write_gif(output: str, images: list[np.ndarray], fps: float) -> Path:
    from PIL import Image

    pictures = [Image.fromarray(np.ascontiguousarray(p[..., :3])) for p in images]
    return _atomic(output, lambda handle: pictures[0].save(
        handle, format="GIF", save_all=True, append_images=pictures[1:], duration=round(1000 / fps), loop=0))


def _write_mp4(output: str, rendered, fps: float) -> Path:
    ffmpeg = _imageio_ffmpeg()
    out = Path(output)
    import tempfile     # here: a cold single-frame render does not need it

    # ffmpeg picks the container from the suffix, so the temporary file ends in .mp4.
    fd, temporary = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".mp4", dir=out.parent or ".")
    os.close(fd)
    writer = None
    try:
        for _, pixels in rendered:
            pixels = np.ascontiguousarray(pixels[..., :3])
            if writer is None:
                height, width = pixels.shape[:2]
                writer = ffmpeg.write_frames(temporary, (width, height), fps=fps, codec="libx264",
                                             pix_fmt_out="yuv420p", macro_block_size=2, quality=8)
                writer.send(None)
            writer.send(pixels)
        if writer is not None:
            writer.close()
            writer = None
        os.chmod(temporary, 0o644)
        os.replace(temporary, out)
    finally:
        if writer is not None:
            writer.close()
        if os.path.exists(temporary):
            os.unlink(temporary)
    return out


def _atomic(output: str, save) -> Path:
    out = Path(output)
    fd, temporary = create_temporary(out.parent or Path("."), out.name)
    try:
        with os.fdopen(fd, "wb") as handle:
            save(handle)
        os.replace(temporary, out)
    except BaseException:
        if os.path.exists(temporary):
            os.unlink(temporary)
        raise
    return out


def _imageio_ffmpeg():
    try:
        import imageio_ffmpeg
    except ImportError:
        raise SceneError("writing .mp4 needs the imageio-ffmpeg package "
                         "(hint: pip install 'vkpipe[video]', or write a .gif or out_####.png)") from None
    return imageio_ffmpeg


class _StderrProgress:
    def __init__(self, total: int) -> None:
        self.total, self.done = total, 0

    def update(self, count: int) -> None:
        self.done += count
        sys.stderr.write(f"\rvkpipe: frame {self.done}/{self.total}")
        sys.stderr.flush()

    def close(self) -> None:
        sys.stderr.write("\n")


def _progress(total: int):
    if total <= 1:
        return None
    try:
        from tqdm import tqdm
    except ImportError:
        return _StderrProgress(total)
    return tqdm(total=total, unit="frame", desc="vkpipe", file=sys.stderr, leave=False)
