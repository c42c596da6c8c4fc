"""Image comparison for regression tests: the core under ``vkpipe diff`` and the
pytest plugin.

Two images of the same size are compared per channel in 8-bit levels:

- ``max_diff``: the largest per-channel difference anywhere (0-255);
- ``pixels_over``: pixels whose largest channel difference exceeds ``tolerance``;
- ``mean_abs_diff``: the mean absolute difference over every channel of every pixel;
- ``flip_mean``: the mean of NVIDIA's FLIP perceptual error map (LDR-FLIP, 0 = the
  same, 1 = as different as can be), from the ``flip-evaluator`` package;
  ``None`` where that package is not installed or FLIP was not asked for.

With ``window = 1`` the edge rule of VK-GL-CTS's position-deviation compare
(``intThresholdPositionDeviationCompare``) applies: a pixel over the
tolerance still passes if the pixel of A has a match (within the tolerance,
every channel) among the pixels of B within ±1 px, *and* the pixel of B has one
among the pixels of A. An edge moved by one pixel passes; a blob that exists
in only one image does not. ``pixels_failed`` counts what is left.

The comparison passes when ``pixels_failed / pixels <= max_fraction``.

An RGB image compared with an RGBA one is taken as opaque (alpha 255).

Against the exact reference (``vkpipe.reference``), whose image is float and
whose coverage is known exactly, two more measures live here:

- :func:`compare_with_reference`: the mean and largest per-channel error over
  the pixels both cover, outside a band around the reference's silhouette,
  and the coverage IoU (the tests and ``vkpipe study``);
- :func:`image_errors`: the accuracy sweep's errors (``vkpipe bench``), over
  the whole image, with FLIP on the covered region.

Every image-error measure of vkpipe is one of these functions.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from .errors import SceneError

DEFAULT_TOLERANCE = 3.0        # levels: pygfx's ATOL for lavapipe across CPU families
DEFAULT_MAX_FRACTION = 0.001   # 0.1 % of the pixels (three.js's screenshot tests)

_FAIL_COLOUR = np.array([255, 40, 40], np.uint8)
_EDGE_COLOUR = np.array([255, 200, 0], np.uint8)


@dataclass(frozen=True)
class Comparison:
    """The result of :func:`compare_images`; ``passed`` is the verdict."""

    width: int
    height: int
    tolerance: float
    max_fraction: float
    window: int
    max_diff: int
    mean_abs_diff: float
    pixels_over: int          # over the tolerance, before the window rule
    pixels_failed: int        # over the tolerance and not rescued by the window rule
    flip_mean: float | None
    passed: bool
    # Per pixel: the largest channel difference (uint8), and the failing pixels.
    diff: np.ndarray = field(repr=False, compare=False)
    failed_mask: np.ndarray = field(repr=False, compare=False)

    @property
    def pixels(self) -> int:
        return self.width * self.height

    @property
    def fraction_failed(self) -> float:
        return self.pixels_failed / self.pixels

    @property
    def fraction_over(self) -> float:
        return self.pixels_over / self.pixels

    def summary(self) -> str:
        """One line, as ``vkpipe diff`` prints it."""
        verdict = "PASS" if self.passed else "FAIL"
        over = (f"pixels over tolerance {self.tolerance:g}: {self.pixels_over} "
                f"({self.fraction_over:.4%})")
        if self.window:
            over += (f", {self.pixels_failed} ({self.fraction_failed:.4%}) "
                     f"after the ±{self.window} px window")
        flip = "unavailable" if self.flip_mean is None else f"{self.flip_mean:.5f}"
        return (f"{verdict}: max difference {self.max_diff} levels; {over}; allowed "
                f"{self.max_fraction:.4%}; mean abs difference {self.mean_abs_diff:.4f} levels; "
                f"FLIP mean {flip}")


def flip_available() -> bool:
    try:
        import flip_evaluator  # noqa: F401
    except ImportError:
        return False
    return True


def _as_uint8_image(image: np.ndarray, what: str) -> np.ndarray:
    array = np.asarray(image)
    if array.ndim == 2:
        array = array[:, :, None].repeat(3, axis=2)
    if array.dtype != np.uint8 or array.ndim != 3 or array.shape[2] not in (3, 4):
        raise SceneError(f"{what} must be uint8 (H, W, 3|4) pixels, got {array.dtype} {array.shape}")
    if array.shape[0] == 0 or array.shape[1] == 0:
        raise SceneError(f"{what} is empty ({array.shape[1]}x{array.shape[0]})")
    return array


def _same_channels(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    if a.shape[2] == b.shape[2]:
        return a, b
    def opaque(x: np.ndarray) -> np.ndarray:
        return np.concatenate([x, np.full(x.shape[:2] + (1,), 255, np.uint8)], axis=2)
    return (opaque(a) if a.shape[2] == 3 else a), (opaque(b) if b.shape[2] == 3 else b)


def size_text(image: np.ndarray) -> str:
    return f"{image.shape[1]}x{image.shape[0]}"


def _matches_within(src: np.ndarray, other: np.ndarray, tolerance: float, window: int) -> np.ndarray:
    """For every pixel of ``src``: is there a pixel of ``other`` within ±window px
    (out-of-bounds neighbours do not count) equal within ``tolerance`` in every channel?"""
    height, width = src.shape[:2]
    s = src.astype(np.int16)
    o = other.astype(np.int16)
    found = np.zeros((height, width), bool)
    for dy in range(-window, window + 1):
        for dx in range(-window, window + 1):
            # src[y, x] against other[y + dy, x + dx], where that is inside the image.
            ys, ye = max(0, -dy), min(height, height - dy)
            xs, xe = max(0, -dx), min(width, width - dx)
            if ys >= ye or xs >= xe:
                continue
            close = (np.abs(s[ys:ye, xs:xe] - o[ys + dy:ye + dy, xs + dx:xe + dx])
                     <= tolerance).all(axis=2)
            found[ys:ye, xs:xe] |= close
    return found


def flip_mean(a: np.ndarray, b: np.ndarray) -> float | None:
    """LDR-FLIP mean error of B against reference A (RGB; alpha is ignored), or
    None where the ``flip-evaluator`` package is not installed."""
    try:
        import flip_evaluator
    except ImportError:
        return None
    reference = np.ascontiguousarray(a[:, :, :3], dtype=np.float32) / 255.0
    test = np.ascontiguousarray(b[:, :, :3], dtype=np.float32) / 255.0
    _, mean, _ = flip_evaluator.evaluate(reference, test, "LDR", inputsRGB=True, applyMagma=False,
                                         computeMeanError=True)
    return float(mean)


def compare_images(a: np.ndarray, b: np.ndarray, *, tolerance: float = DEFAULT_TOLERANCE,
                   max_fraction: float = DEFAULT_MAX_FRACTION, window: int = 0,
                   flip: bool = True) -> Comparison:
    """Compare uint8 images ``a`` (the reference) and ``b``; see the module doc.

    Raises SceneError on bad input: different sizes (both are named), not
    uint8 (H, W, 3|4), a negative tolerance or window, a fraction outside [0, 1].
    """
    if not (isinstance(tolerance, (int, float)) and math.isfinite(tolerance) and tolerance >= 0):
        raise SceneError(f"tolerance must be a number of levels >= 0, got {tolerance!r}")
    if not (isinstance(max_fraction, (int, float)) and 0.0 <= max_fraction <= 1.0):
        raise SceneError(f"max fraction must be in [0, 1], got {max_fraction!r}")
    if not (isinstance(window, int) and window >= 0):
        raise SceneError(f"window must be an integer >= 0, got {window!r}")
    a = _as_uint8_image(a, "image A")
    b = _as_uint8_image(b, "image B")
    if a.shape[:2] != b.shape[:2]:
        raise SceneError(f"sizes differ: A is {size_text(a)}, B is {size_text(b)}")
    a, b = _same_channels(a, b)
    delta = np.abs(a.astype(np.int16) - b.astype(np.int16))
    per_pixel = delta.max(axis=2).astype(np.uint8)
    over = per_pixel > tolerance
    failed = over
    if window and over.any():
        rescued = _matches_within(a, b, tolerance, window) & _matches_within(b, a, tolerance, window)
        failed = over & ~rescued
    height, width = per_pixel.shape
    pixels_failed = int(failed.sum())
    return Comparison(
        width=width, height=height, tolerance=float(tolerance), max_fraction=float(max_fraction),
        window=window, max_diff=int(per_pixel.max()), mean_abs_diff=float(delta.mean()),
        pixels_over=int(over.sum()), pixels_failed=pixels_failed,
        flip_mean=flip_mean(a, b) if flip else None,
        passed=pixels_failed <= max_fraction * width * height,
        diff=per_pixel, failed_mask=failed)


# ---------------------------------------------------------------------------
# The diff picture: A | B | magnified difference map, with a caption.

def _flatten_alpha(image: np.ndarray) -> np.ndarray:
    """RGBA over a grey checkerboard (so transparency is visible); RGB unchanged."""
    if image.shape[2] == 3:
        return image
    height, width = image.shape[:2]
    yy, xx = np.mgrid[0:height, 0:width]
    checker = np.where(((yy // 8 + xx // 8) % 2)[..., None] == 0, 153, 102).astype(np.float32)
    alpha = image[:, :, 3:4].astype(np.float32) / 255.0
    out = image[:, :, :3].astype(np.float32) * alpha + checker * (1.0 - alpha)
    return np.round(out).astype(np.uint8)


def difference_map(comparison: Comparison) -> tuple[np.ndarray, int]:
    """RGB map of the differences and the gain used: every difference is
    multiplied by ``gain`` (so the largest is near white); pixels that fail
    are red, pixels over the tolerance rescued by the window rule are amber,
    identical pixels are black."""
    gain = max(1, 255 // max(1, comparison.max_diff))
    level = np.minimum(comparison.diff.astype(np.int32) * gain, 255).astype(np.uint8)
    picture = np.repeat(level[:, :, None], 3, axis=2)
    over = comparison.diff > comparison.tolerance
    picture[over & ~comparison.failed_mask] = _EDGE_COLOUR
    picture[comparison.failed_mask] = _FAIL_COLOUR
    return picture, gain


def diff_picture(a: np.ndarray, b: np.ndarray, comparison: Comparison, *,
                 labels: tuple[str, str] = ("A", "B")) -> np.ndarray:
    """One RGB picture a person reads at a glance: A | B | difference map side by
    side, each enlarged (nearest neighbour) to at least 256 px tall for small
    images, with a caption naming the panels and the numbers."""
    from PIL import Image, ImageDraw

    a = _as_uint8_image(a, "image A")
    b = _as_uint8_image(b, "image B")
    dmap, gain = difference_map(comparison)
    panels = [_flatten_alpha(a), _flatten_alpha(b), dmap]
    height, width = dmap.shape[:2]
    zoom = max(1, min(8, 256 // height, 512 // width)) if height < 256 else 1
    if zoom > 1:
        panels = [p.repeat(zoom, axis=0).repeat(zoom, axis=1) for p in panels]
    gap, caption_h = 4, 30
    ph, pw = height * zoom, width * zoom
    total_w = 3 * pw + 2 * gap
    canvas = np.full((caption_h + ph, total_w, 3), 32, np.uint8)
    for i, panel in enumerate(panels):
        x = i * (pw + gap)
        canvas[caption_h:, x:x + pw] = panel
    image = Image.fromarray(canvas, "RGB")
    draw = ImageDraw.Draw(image)
    titles = [labels[0], labels[1],
              f"|A-B| x{gain}  red: fail  amber: rescued by window"]
    for i, title in enumerate(titles):
        draw.text((i * (pw + gap) + 3, 2), _fit(title, pw), fill=(230, 230, 230))
    verdict = "PASS" if comparison.passed else "FAIL"
    line2 = (f"{verdict} max {comparison.max_diff}  failed {comparison.pixels_failed} px "
             f"({comparison.fraction_failed:.3%}) tol {comparison.tolerance:g}  "
             f"mean {comparison.mean_abs_diff:.3f}"
             + ("" if comparison.flip_mean is None else f"  FLIP {comparison.flip_mean:.4f}"))
    draw.text((3, 15), _fit(line2, total_w), fill=(255, 120, 120) if not comparison.passed
              else (140, 230, 140))
    return np.asarray(image, dtype=np.uint8).copy()


def _fit(text: str, width_px: int) -> str:
    """Trim text to about ``width_px`` at the default bitmap font's ~6 px per character."""
    limit = max(4, width_px // 6)
    return text if len(text) <= limit else text[:limit - 3] + "..."


# ---------------------------------------------------------------------------
# Against the exact reference: float images, exact coverage.

FLIP_MARGIN_PX = 32   # the FLIP crop's margin around both coverages (beyond FLIP's filter radius)


def to_uint8(image: np.ndarray) -> np.ndarray:
    """Round [0, 1] floats to 8-bit levels as a UNORM target stores them."""
    return np.round(np.clip(image, 0.0, 1.0) * 255.0).astype(np.uint8)


def silhouette_band(mask: np.ndarray, band: int = 1) -> np.ndarray:
    """Pixels whose (2·band + 1)² neighbourhood in ``mask`` is not uniform
    (image borders padded by edge): the silhouette band comparisons leave out."""
    h, w = mask.shape
    pad = np.pad(mask, band, mode="edge")
    lo, hi = mask.copy(), mask.copy()
    for dy in range(2 * band + 1):
        for dx in range(2 * band + 1):
            window = pad[dy:dy + h, dx:dx + w]
            lo &= window
            hi |= window
    return lo != hi


def compare_with_reference(render_rgb_uint8: np.ndarray, ref_image: np.ndarray, ref_mask: np.ndarray,
                           *, band: int = 1, background: Sequence[float] | None = None,
                           render_mask: np.ndarray | None = None) -> dict:
    """Compare a rendered image with a reference (image, mask).

    The render may be uint8 (divided by 255) or float in [0, 1]; RGBA drops A.
    Render coverage: pixels differing from the background by > 1/255 in any
    channel (so a surface shaded exactly the background colour reads as
    uncovered). ``background`` defaults to the reference's colour outside its
    mask, else black. ``render_mask`` (H, W), if given, is the render's coverage
    instead (e.g. from an alpha channel). The silhouette band: pixels whose
    (2 band + 1)² neighbourhood in ref_mask is not uniform (image borders
    padded by edge).

    Returns: mean_abs_error / max_abs_error (per channel, [0, 1] units) over
    pixels covered in both and outside the band (0.0 if none), iou of render
    coverage vs ref_mask (1.0 if both empty), and the counts n_compared,
    n_ref, n_render, n_band, n_intersection, n_union.
    """
    r = np.asarray(render_rgb_uint8)[..., :3]
    r = r.astype(np.float64) / 255.0 if r.dtype == np.uint8 else r.astype(np.float64)
    ref = np.asarray(ref_image, float)[..., :3]
    m = np.asarray(ref_mask, bool)
    if r.shape != ref.shape or m.shape != ref.shape[:2]:
        raise ValueError(f"shape mismatch: render {r.shape}, ref {ref.shape}, mask {m.shape}")
    if background is None:
        background = ref[~m][0] if (~m).any() else (0.0, 0.0, 0.0)
    if render_mask is not None:
        covered = np.asarray(render_mask, bool)
        if covered.shape != m.shape:
            raise ValueError(f"shape mismatch: render_mask {covered.shape}, mask {m.shape}")
    else:
        covered = np.any(np.abs(r - np.asarray(background, float)) > 1.0 / 255.0, axis=-1)

    in_band = silhouette_band(m, band)

    sel = covered & m & ~in_band
    err = np.abs(r - ref)[sel]
    inter, union = int((covered & m).sum()), int((covered | m).sum())
    return {
        "mean_abs_error": float(err.mean()) if err.size else 0.0,
        "max_abs_error": float(err.max()) if err.size else 0.0,
        "iou": inter / union if union else 1.0,
        "n_compared": int(sel.sum()),
        "n_ref": int(m.sum()),
        "n_render": int(covered.sum()),
        "n_band": int(in_band.sum()),
        "n_intersection": inter,
        "n_union": union,
    }


def _bbox(mask: np.ndarray, margin: int) -> tuple[slice, slice] | None:
    rows, cols = np.nonzero(mask)
    if not rows.size:
        return None
    h, w = mask.shape
    return (slice(max(0, rows.min() - margin), min(h, rows.max() + margin + 1)),
            slice(max(0, cols.min() - margin), min(w, cols.max() + margin + 1)))


def image_errors(render_rgb: np.ndarray, reference_rgb: np.ndarray, render_coverage: np.ndarray,
                 reference_coverage: np.ndarray, *, flip: bool = True) -> dict:
    """The accuracy sweep's errors of a uint8 render against a float reference
    (colour in [0, 1]; docs/accuracy.md).

    Both are compared in 8-bit levels, the reference rounded as a UNORM target
    stores it: ``mean_abs`` over every channel of every pixel,
    ``mean_abs_covered`` over the pixels either image covers; ``max_abs`` and
    ``p99_abs`` of the per-pixel largest channel difference; ``iou`` of the
    coverages, (H, W) fractions in [0, 1] (booleans for one sample), as
    Σmin / Σmax; ``flip_mean`` the LDR-FLIP mean on the bounding box of both
    coverages plus FLIP_MARGIN_PX, scaled to the whole image (FLIP is 0 where
    the images agree beyond its filter radius), None without ``flip`` or the
    flip-evaluator package."""
    ref8 = to_uint8(reference_rgb[..., :3])
    img8 = np.ascontiguousarray(render_rgb[..., :3])
    cmp = compare_images(ref8, img8, flip=False)
    rc, fc = np.asarray(reference_coverage, float), np.asarray(render_coverage, float)
    union = (rc > 0) | (fc > 0)
    delta = np.abs(ref8.astype(np.int16) - img8.astype(np.int16))
    inter, uni = float(np.minimum(rc, fc).sum()), float(np.maximum(rc, fc).sum())
    out = {
        "mean_abs": cmp.mean_abs_diff / 255.0,
        "mean_abs_covered": float(delta[union].mean()) / 255.0 if union.any() else 0.0,
        "max_abs": cmp.max_diff / 255.0,
        "p99_abs": float(np.percentile(cmp.diff, 99)) / 255.0,
        "iou": inter / uni if uni else 1.0,
        "flip_mean": None,
    }
    if flip:
        box = _bbox(union | (cmp.diff > 0), FLIP_MARGIN_PX)
        if box is None:
            out["flip_mean"] = 0.0
        else:
            value = flip_mean(ref8[box], img8[box])
            if value is not None:
                area = (box[0].stop - box[0].start) * (box[1].stop - box[1].start)
                out["flip_mean"] = value * area / cmp.pixels
    return out
