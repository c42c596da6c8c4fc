"""Textures of every size: Vulkan's mip chain (sizes rounded down, floor(log2)+1
levels), box-filtered odd levels, and renders of odd, prime, thin and large
textures against the exact reference, with the validation layer silent.

Tolerances: magnified (mip level 0), the rasterizer's bilinear sample is within
1 level of the reference's exact one at every pixel (measured: 1 at most on
lavapipe, from its 8-bit filter weights); we allow 2. Minified, a texel
checkerboard must come out as its mean colour within 2 levels at every interior
pixel (measured: 0.06), where level 0 sampled without mipmaps would alias by
~100 levels.
"""
from __future__ import annotations

import numpy as np
import pytest

from vkpipe.imageio import write_png
from vkpipe.reference import render_reference, to_uint8
from vkpipe.scene import scene_from_dict
from vkpipe.vk.texture import Texture, mip_chain, mip_level_count

PRIMES = (3, 5, 7, 13, 31, 127, 251, 509, 1021, 2039, 4093)


def expected_shapes(width: int, height: int) -> list[tuple[int, int]]:
    """Vulkan's rule written out: level l is max(1, size >> l) per axis, down to 1x1."""
    shapes = [(height, width)]
    while shapes[-1] != (1, 1):
        h, w = shapes[-1]
        shapes.append((max(1, h // 2), max(1, w // 2)))
    return shapes


def box_filter(level: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """The area average of ``level`` over each texel of a ``shape`` grid laid over
    it, from the integral of the piecewise-constant texels (a different method
    from mip_chain's 3-tap weights): output k of m on an axis of n texels is
    (F((k+1)·n/m) − F(k·n/m)) · m/n with F(x) = the sum of the texels below x."""
    out = level.astype(np.float64)
    for axis, m in enumerate(shape):
        values = np.moveaxis(out, axis, 0)
        n = values.shape[0]
        cumulative = np.concatenate([np.zeros_like(values[:1]), np.cumsum(values, axis=0)])
        padded = np.concatenate([values, np.zeros_like(values[:1])])   # F(n) needs no texel n

        def integral(x: np.ndarray) -> np.ndarray:
            whole = np.floor(x).astype(int)
            frac = (x - whole).reshape((-1,) + (1,) * (values.ndim - 1))
            return cumulative[whole] + frac * padded[whole]

        k = np.arange(m, dtype=np.float64)
        averaged = (integral((k + 1) * n / m) - integral(k * n / m)) * (m / n)
        out = np.moveaxis(averaged, 0, axis)
    return out


@pytest.mark.parametrize("width, height, sizes", [
    (3, 3, [(3, 3), (1, 1)]),
    (5, 5, [(5, 5), (2, 2), (1, 1)]),
    (100, 60, [(60, 100), (30, 50), (15, 25), (7, 12), (3, 6), (1, 3), (1, 1)]),
    (1000, 1000, [(1000, 1000), (500, 500), (250, 250), (125, 125), (62, 62), (31, 31), (15, 15),
                  (7, 7), (3, 3), (1, 1)]),
    (1, 17, [(17, 1), (8, 1), (4, 1), (2, 1), (1, 1)]),
    (4096, 1, [(1, 4096 >> k) for k in range(13)]),
    (1, 1, [(1, 1)]),
])
def test_mip_sizes_are_vulkans(width, height, sizes):
    levels = mip_chain(np.zeros((height, width, 4), np.uint8))
    assert [level.shape[:2] for level in levels] == sizes
    assert mip_level_count(width, height) == len(sizes)


def test_mip_sizes_and_level_count_for_every_shape_up_to_70_and_thin_primes():
    shapes = [(w, h) for w in range(1, 71) for h in range(1, 71)]
    shapes += [(p, 1) for p in PRIMES] + [(1, p) for p in PRIMES] + [(4096, 3), (2, 4095)]
    for width, height in shapes:
        levels = mip_chain(np.zeros((height, width, 4), np.uint8))
        assert [level.shape[:2] for level in levels] == expected_shapes(width, height), (width, height)
        assert all(level.dtype == np.uint8 and level.flags.c_contiguous for level in levels)


def test_odd_levels_are_exact_area_averages_not_edge_repeats():
    # Worked by hand: 5 -> 2 takes texels 0, 1, 2/2 and 2/2, 3, 4 (weights 2/5, 2/5, 1/5).
    row = np.array([10, 20, 30, 40, 50], np.uint8)
    levels = mip_chain(np.repeat(row[None, :, None], 4, axis=2))
    assert levels[1][0, :, 0].tolist() == [18, 42]
    assert levels[2][0, 0, 0] == 30
    # 3 -> 1 is the plain mean: one bright corner of a 3x3 gives 255 / 9 = 28.3
    # (repeating the last row and column, then halving twice, gave 255 / 4).
    corner = np.zeros((3, 3, 4), np.uint8)
    corner[2, 2] = 255
    assert mip_chain(corner)[1].tolist() == [[[28, 28, 28, 28]]]


@pytest.mark.parametrize("width, height", [(3, 3), (5, 5), (7, 13), (100, 60), (1, 17), (17, 1), (211, 97),
                                           (1000, 1000), (4093, 3), (255, 257)])
def test_each_level_is_the_box_filter_of_the_level_above(width, height):
    pixels = np.random.default_rng(width * 7919 + height).integers(0, 256, (height, width, 4)).astype(np.uint8)
    levels = mip_chain(pixels)
    for above, level in zip(levels, levels[1:]):
        want = box_filter(above, level.shape[:2])
        # mip_chain filters the unrounded level above: within 1 of filtering the rounded one.
        assert np.abs(level.astype(np.float64) - want).max() <= 1.0, (above.shape, level.shape)
    np.testing.assert_allclose(levels[-1][0, 0], pixels.reshape(-1, 4).mean(axis=0), atol=1.5)


def test_a_constant_texture_stays_constant_on_every_level():
    for width, height in ((3, 5), (127, 1), (1, 509), (99, 101)):
        levels = mip_chain(np.full((height, width, 4), (201, 7, 99, 255), np.uint8))
        for level in levels:
            assert np.all(level == (201, 7, 99, 255)), (width, height, level.shape)


def test_uploads_of_every_shape_leave_the_validation_layer_silent(renderer):
    """Every width x height up to 24, thin 1xN / Nx1 up to 4096 (primes and powers
    of two), odd and large squares: created, uploaded and destroyed. The conftest
    fixture fails the test on any validation message."""
    shapes = [(w, h) for w in range(1, 25) for h in range(1, 25)]
    for n in PRIMES + (64, 1000, 1024, 4095, 4096):
        shapes += [(n, 1), (1, n), (n, 2), (3, n)]
    shapes += [(1000, 1000), (4095, 4093), (4096, 4096)]
    before = len(renderer.validation_messages)
    for width, height in shapes:
        pixels = np.zeros((height, width, 4), np.uint8)
        with Texture(renderer.device, pixels) as texture:
            assert texture.image.mip_levels == mip_level_count(width, height)
    assert renderer.validation_messages[before:] == []


def plane_scene(texture: str, *, size: int, fov: float, centre=(0.0, 0.0)):
    """A 2x2 plane (u, v in [0, 1]) seen head-on from y = 5, lit so the colour is
    the texture's: directional light along the normal, no ambient or specular."""
    x, z = centre
    return scene_from_dict({
        "image": {"width": size, "height": size, "background": [0.0, 0.0, 0.0]},
        "camera": {"eye": [x, 5.0, z], "lookat": [x, 0.0, z], "vup": [0.0, 0.0, -1.0], "fov": fov},
        "light": [{"direction": [0.0, 1.0, 0.0], "La": [0.0, 0.0, 0.0]}],
        "object": [{"surface": "plane", "tessellation": [1, 1],
                    "material": {"texture": texture, "kd": [1, 1, 1], "ks": [0, 0, 0]}}]})


# (width, height, fov, centre): each view keeps at least one pixel per texel
# (level 0 only) and, for the large ones, looks at an off-centre patch.
MAGNIFIED = [
    (3, 3, 40.0, (0.0, 0.0)), (5, 5, 40.0, (0.0, 0.0)), (7, 13, 40.0, (0.0, 0.0)),
    (1, 17, 40.0, (0.0, 0.0)), (17, 1, 40.0, (0.0, 0.0)), (100, 60, 15.0, (0.2, -0.1)),
    (1000, 1000, 2.0, (0.37, -0.41)), (4093, 1, 0.5, (0.2, 0.1)), (1, 2039, 1.0, (-0.3, 0.6)),
    (4096, 4096, 0.5, (-0.61, 0.23)),
]


@pytest.mark.parametrize("width, height, fov, centre", MAGNIFIED)
def test_magnified_textures_match_the_exact_reference(renderer, tmp_path, width, height, fov, centre):
    texels = np.random.default_rng(width * 31 + height).integers(0, 256, (height, width, 3)).astype(np.uint8)
    path = write_png(tmp_path / "t.png", texels)
    scene = plane_scene(str(path), size=96, fov=fov, centre=centre)
    image = renderer.render(scene)
    reference = to_uint8(render_reference(scene))
    diff = np.abs(image.astype(int) - reference.astype(int)).max(axis=2)
    assert reference.any(axis=2).mean() > 0.2              # the plane is in view
    assert diff.max() <= 2, (diff.max(), np.argwhere(diff > 2)[:5])


CHECKER_A, CHECKER_B = np.array([230, 40, 10]), np.array([20, 200, 250])


@pytest.mark.parametrize("width, height", [(1001, 999), (4095, 4095), (4096, 1), (1, 4096), (4093, 3),
                                           (257, 255), (2047, 1)])
def test_minified_textures_average_to_the_mean_colour(renderer, tmp_path, width, height):
    yy, xx = np.mgrid[0:height, 0:width]
    texels = np.where(((xx + yy) % 2 == 0)[..., None], CHECKER_A, CHECKER_B).astype(np.uint8)
    path = write_png(tmp_path / "t.png", texels)
    image = renderer.render(plane_scene(str(path), size=64, fov=40.0)).astype(np.float64)
    # The plane spans ~35 px of 64 here: the middle 16 x 16 is well inside it.
    inner = image[24:40, 24:40].reshape(-1, 3)
    mean = texels.reshape(-1, 3).mean(axis=0)
    assert np.abs(inner - mean).max() <= 2.0, (inner.mean(axis=0), mean)
