"""Rendering a scene's frames: numbered PNGs, a GIF or an MP4.

A scene is animated when any number in it is an expression of ``frame`` or
``t`` (``t = frame / fps``, see ``[animation]``). Each frame re-evaluates the
scene (``scene_at``) and renders it on one warm Renderer, so meshes whose
parameters change are re-tessellated and the rest stay cached.

Every output streams: a frame is written (PNG, on a second thread), appended
to the GIF or piped to ffmpeg as it comes, and nothing per frame is kept, so
memory does not grow with the frame count. A GIF holds at most
``GIF_MAX_FRAMES`` frames (refused before anything is rendered).
"""
from __future__ import annotations

import os
import re
import sys
from pathlib import Path
from typing import Iterable, Iterator, Sequence

import numpy as np

from .errors import SceneError
from .imageio import check_output_path, write_atomically, write_png
from .scene import Scene, scene_at

VIDEO_SUFFIXES = (".gif", ".mp4")
# Streaming keeps a GIF's memory flat at any length, but a GIF of more frames
# (55 minutes at 30 fps) is no use to any viewer, and its file size is
# unbounded: longer animations belong in an MP4 or numbered PNGs.
GIF_MAX_FRAMES = 100_000
_HASHES = re.compile(r"#+")


def frame_path(pattern: str, frame: int) -> Path:
    """``out_####.png`` with frame 7 -> ``out_0007.png``."""
    match = list(_HASHES.finditer(pattern))[-1]
    return Path(pattern[:match.start()] + f"{frame:0{len(match.group())}d}" + pattern[match.end():])


def check_animation_output(output: str, frame_count: int) -> None:
    """Fail before rendering on an output that cannot hold these frames."""
    suffix = Path(output).suffix.lower()
    if suffix == ".gif" and frame_count > GIF_MAX_FRAMES:
        raise SceneError(f"a GIF holds at most {GIF_MAX_FRAMES:,} frames, got {frame_count:,} "
                         "(hint: write an .mp4 or out_####.png)")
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
                     progress: bool = True) -> Sequence[Path]:
    """Render ``frame_range`` of ``scene`` to ``output``; returns the files written
    (for numbered PNGs a lazy sequence: a million paths are not held in memory)."""
    check_animation_output(output, len(frame_range))
    suffix = Path(output).suffix.lower()
    fps = scene.animation.fps if scene.animation else 30.0
    rendered = frames(renderer, scene, frame_range, progress=progress)
    if suffix == ".gif":
        return [write_gif(output, (pixels for _, pixels in rendered), fps)]
    if suffix == ".mp4":
        return [_write_mp4(output, rendered, fps)]
    return _write_pngs(output, rendered, frame_range)


class FramePaths(Sequence):
    """The numbered files of ``frame_range`` (``frame_path(pattern, frame)``), made
    on demand."""

    def __init__(self, pattern: str, frame_range: range) -> None:
        self.pattern, self.frame_range = pattern, frame_range

    def __len__(self) -> int:
        return len(self.frame_range)

    def __getitem__(self, index):
        if isinstance(index, slice):
            return [frame_path(self.pattern, frame) for frame in self.frame_range[index]]
        return frame_path(self.pattern, self.frame_range[index])


def _write_pngs(output: str, rendered, frame_range: range) -> Sequence[Path]:
    """Numbered PNGs, each encoded and written on a second thread while the next
    frame renders (zlib and numpy release the GIL): encoding a large frame costs
    more than rendering a simple one (docs/performance.md). At most one frame
    waits, so memory stays flat."""
    from concurrent.futures import ThreadPoolExecutor, wait

    pattern = bool(_HASHES.search(Path(output).name))
    pending = None
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="vkpipe-png") as writer:
        try:
            for frame, pixels in rendered:
                path = frame_path(output, frame) if pattern else Path(output)
                if pending is not None:
                    done, pending = pending, None
                    done.result()
                pending = writer.submit(write_png, path, pixels)
            if pending is not None:
                done, pending = pending, None
                done.result()
        finally:
            if pending is not None:      # stopped by a render error or ^C: let the frame in hand finish
                wait([pending])
    return FramePaths(output, frame_range) if pattern else [Path(output)]


def write_gif(output: str | os.PathLike, images: Iterable[np.ndarray], fps: float) -> Path:
    """Write uint8 (H, W, 3|4) frames (alpha dropped) to an animated GIF (looping,
    1000 / fps ms a frame), each appended as it comes: one frame is held, never
    the animation. Encoded as Pillow's GIF writer does (an adaptive palette per
    frame, trimmed to the colours used; after the first frame only the rectangle
    that changed, with its own palette; a frame identical to the one before
    lengthens it), so a viewer shows the same frames as a Pillow
    ``save(save_all=True)`` of the whole list. Atomic, as write_png."""
    duration = round(1000 / fps)

    def save(handle) -> None:
        stream = _GifStream(handle, duration)
        for pixels in images:
            stream.add(pixels)
        stream.close()

    return write_atomically(Path(output), save)


class _GifStream:
    # A frame's delay is a 16-bit count of centiseconds: a longer still frame is
    # written again (one pixel) rather than overflowing it.
    MAX_DELAY_MS = 65535 * 10

    def __init__(self, handle, duration: int) -> None:
        self.handle, self.duration = handle, int(duration)
        self.previous: np.ndarray | None = None      # the last frame as a viewer shows it (RGB)
        self.pending = None                           # (image, offset, ms, local palette) not yet written
        self.count = 0

    def add(self, pixels: np.ndarray) -> None:
        from PIL import GifImagePlugin, Image

        rgb = np.ascontiguousarray(np.asarray(pixels)[..., :3], dtype=np.uint8)
        picture = Image.fromarray(rgb).convert("P", palette=Image.Palette.ADAPTIVE)
        info = {"optimize": True, "loop": 0, "duration": self.duration}
        header, _ = GifImagePlugin.getheader(picture, None, info)   # trims the palette in place
        palette = np.frombuffer(bytes(picture.getpalette("RGB")), np.uint8).reshape(-1, 3)
        shown = palette[np.asarray(picture)]
        if self.previous is None:
            if rgb.shape[0] > 0xFFFF or rgb.shape[1] > 0xFFFF:
                raise SceneError(f"a GIF is at most 65535 px a side, got {rgb.shape[1]}x{rgb.shape[0]}")
            self.handle.write(b"".join(header))
            self.pending = (picture, (0, 0), self.duration, False)
        else:
            changed = np.any(shown != self.previous, axis=2)
            rows, cols = np.nonzero(np.any(changed, axis=1))[0], np.nonzero(np.any(changed, axis=0))[0]
            if not rows.size and self.pending[2] + self.duration <= self.MAX_DELAY_MS:
                image, offset, ms, local = self.pending
                self.pending = (image, offset, ms + self.duration, local)
                return
            if rows.size:
                box = (int(cols[0]), int(rows[0]), int(cols[-1]) + 1, int(rows[-1]) + 1)
            else:
                box = (0, 0, 1, 1)
            self._flush()
            self.pending = (picture.crop(box), box[:2], self.duration, True)
        self.previous = shown
        self.count += 1

    def _flush(self) -> None:
        from PIL import GifImagePlugin

        image, offset, ms, local = self.pending
        self.handle.write(b"".join(GifImagePlugin.getdata(image, offset, duration=ms, include_color_table=local)))
        self.pending = None

    def close(self) -> None:
        if self.pending is None:
            raise SceneError("no frames to write to the GIF")
        self._flush()
        self.handle.write(b";")


def _write_mp4(output: str, rendered, fps: float) -> Path:
    ffmpeg = _imageio_ffmpeg()

    def encode(temporary: str) -> None:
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
        finally:
            if writer is not None:
                writer.close()

    # ffmpeg opens the file itself and picks the container from the suffix.
    return write_atomically(output, encode, to_name=True, suffix=".mp4")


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
