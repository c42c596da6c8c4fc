"""Scenes of many objects: the `auto` rule chosen for all objects at once gives
each the grid it gets alone, folded material words are made once per material,
and a texture whose descriptor set cannot be allocated is not leaked.

The expected grids and maxima here are computed independently of
vkpipe.tessellation: every sample of the rule's 129 × 65 grid evaluated with
the formulas of docs/accuracy.md (numpy, one object at a time), and the
cheapest grid found by trying every (M, N)."""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import vulkan as vk

from vkpipe import screen_error, tessellation
from vkpipe.errors import DeviceError
from vkpipe.folding import FOLD_MATERIAL, ConstantFolding, float_bits
from vkpipe.scene import load_scene, scene_from_dict, with_overrides
from vkpipe.surfaces import make_surface
from vkpipe.transforms import look_at, model_matrix

SCENES_DIR = Path(__file__).resolve().parent / "scenes"
FOV, WIDTH, HEIGHT, NEAR, FAR = 40.0, 320, 240, 1.0, 20.0
EYE = np.array([0.3, -0.2, 4.0])
VIEW = look_at(EYE, [0.0, 0.0, 0.0], [0.0, 1.0, 0.0])


def _choose_all(surface, models, tolerance=0.5, max_vertices=1 << 20):
    return tessellation.choose_tessellations(surface, models, VIEW, FOV, HEIGHT, NEAR, FAR, tolerance,
                                             max_vertices=max_vertices, aspect=WIDTH / HEIGHT)


def _choose_one(surface, model, tolerance=0.5, max_vertices=1 << 20):
    return tessellation.choose_tessellation(surface, model, VIEW, FOV, HEIGHT, NEAR, FAR, tolerance,
                                            max_vertices=max_vertices, aspect=WIDTH / HEIGHT)


def _in_view(rng, count, depth=(-3.0, 2.5), spread=1.15):
    """Translations spread over the view from EYE and a little beyond its edges."""
    z = rng.uniform(*depth, count)
    half = math.tan(math.radians(FOV / 2)) * (EYE[2] - z) * spread
    x = EYE[0] + rng.uniform(-1.0, 1.0, count) * half * WIDTH / HEIGHT
    y = EYE[1] + rng.uniform(-1.0, 1.0, count) * half
    return np.stack([x, y, z], axis=1)


def _copies(rng, count, scale=1.0, **spread):
    return np.array([model_matrix(scale, [0.0, 1.0, 0.0], 0.0, t) for t in _in_view(rng, count, **spread)])


SURFACES = [("sphere", {"radius": 0.04}), ("torus", {"R": 0.08, "r": 0.03}), ("flag", {"W": 0.2, "H": 0.1}),
            ("cylinder", {"radius": 0.05, "height": 0.1}), ("mobius", {}), ("cone", {}), ("plane", {})]


@pytest.mark.parametrize("name,params", SURFACES, ids=[name for name, _ in SURFACES])
def test_choosing_many_objects_together_gives_each_its_own_choice(name, params):
    """Translated copies (they share samples) at random places, some partly
    outside the view or through the near plane, plus copies rotated and scaled
    (each its own linear part): all at once, exactly what each gets alone."""
    rng = np.random.default_rng(7)
    surface = make_surface(name, params)
    scale = 0.1 if name in ("mobius", "cone", "plane") else 1.0
    models = np.concatenate([
        _copies(rng, 240, scale),
        _copies(rng, 30, scale, depth=(2.9, 3.1)),          # about the near plane (the eye is at z = 4)
        [model_matrix(rng.uniform(0.5, 2.0, 3) * scale, rng.normal(size=3), rng.uniform(0, 360), t)
         for t in _in_view(rng, 30)]])
    together = _choose_all(surface, models)
    alone = [_choose_one(surface, model) for model in models]
    assert [together.choice(i) for i in range(len(models))] == alone
    reasons = {choice.reason for choice in alone}
    assert {"auto", "outside frustum"} <= reasons, reasons
    # Under a tight vertex cap many are clamped (not the plane: it never bends): the same again.
    capped = _choose_all(surface, models, tolerance=0.01, max_vertices=60)
    assert [capped.choice(i) for i in range(len(models))] == [
        _choose_one(surface, model, tolerance=0.01, max_vertices=60) for model in models]
    assert ("clamped" in capped.reason) == (name != "plane")


def _brute_force(surface, model):
    """(A, B, C, G_max) over every drawn sample, or None if none is drawn: the rule
    of docs/accuracy.md written out directly."""
    su, sv = surface.sample_counts(129, 65)
    u, v = (g.ravel() for g in np.meshgrid(np.linspace(0.0, 1.0, su), np.linspace(0.0, 1.0, sv)))
    linear, shift = model[:3, :3], model[:3, 3]
    world = surface.position(u, v) @ linear.T + shift
    normal = surface.normal(u, v) @ np.linalg.inv(linear)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    k = [np.abs(np.sum((d2 @ linear.T) * normal, axis=1)) for d2 in surface.second_derivatives(u, v)]
    q = world @ VIEW[:3, :3].T + VIEW[:3, 3]
    m = normal @ VIEW[:3, :3].T
    z = -q[:, 2]
    drawn = (z >= NEAR) & (z <= FAR)
    if not drawn.any():
        return None
    half = math.tan(math.radians(FOV / 2))
    tx = np.clip(q[:, 0] / z, -half * WIDTH / HEIGHT, half * WIDTH / HEIGHT)
    ty = np.clip(q[:, 1] / z, -half, half)
    g = (HEIGHT / 2) / half / z * np.hypot(m[:, 0] + tx * m[:, 2], m[:, 1] + ty * m[:, 2])
    return tuple(float(np.max((kj * g)[drawn])) for kj in k) + (float(g[drawn].max()),)


def _cheapest_grid(a, b, c, tolerance, minimum, limit=600):
    """The (M, N) of fewest vertices with ⅛(A/M² + 2B/(MN) + C/N²) ≤ tolerance, the
    smallest M among equals, trying every M, N up to ``limit``."""
    m = np.arange(minimum[0], limit)[:, None].astype(float)
    n = np.arange(minimum[1], limit)[None, :].astype(float)
    feasible = 0.125 * (a / (m * m) + 2.0 * b / (m * n) + c / (n * n)) <= tolerance
    cost = np.where(feasible, (m + 1) * (n + 1), np.inf)
    i, j = np.unravel_index(np.argmin(cost), cost.shape)    # row-major: the smallest M first
    assert np.isfinite(cost[i, j])
    return int(m[i, 0]), int(n[0, j])


@pytest.mark.parametrize("name,params", [("sphere", {"radius": 0.05}), ("torus", {"R": 0.1, "r": 0.04})],
                         ids=["sphere", "torus"])
def test_each_maximum_is_that_of_every_sample(name, params):
    """The batch evaluates only the samples that can be a maximum: its maxima are
    those of every sample, and its grids the cheapest for them."""
    rng = np.random.default_rng(11)
    surface = make_surface(name, params)
    models = np.concatenate([_copies(rng, 200, spread=1.05), _copies(rng, 20, depth=(2.95, 3.05))])
    together = _choose_all(surface, models)
    checked = 0
    for i, model in enumerate(models):
        choice = together.choice(i)
        expected = _brute_force(surface, model)
        if choice.reason == "outside frustum" or expected is None:
            continue
        a, b, c, g = expected
        assert choice.reason == "auto"
        assert choice.pixels_per_unit == pytest.approx(g, rel=1e-12)
        assert (choice.m, choice.n) == _cheapest_grid(a, b, c, 0.5, surface.min_grid)
        bound = 0.125 * (a / choice.m ** 2 + 2.0 * b / (choice.m * choice.n) + c / choice.n ** 2)
        assert choice.estimated_error_px == pytest.approx(bound, rel=1e-12)
        checked += 1
    assert checked > 150


def test_most_samples_of_many_copies_are_never_evaluated(monkeypatch):
    """What makes 10,000 objects cheap: per object, a small fraction of the
    8,385 samples is evaluated (counted, not timed)."""
    rng = np.random.default_rng(3)
    surface = make_surface("sphere", {"radius": 0.03})
    models = _copies(rng, 2000, spread=0.9)
    evaluated = []
    maxima = screen_error.sample_maxima

    def counting(samples, index, ex, *rest):
        evaluated.append(len(ex) * (samples.x.size if index is None else len(index)))
        return maxima(samples, index, ex, *rest)

    monkeypatch.setattr(screen_error, "sample_maxima", counting)
    tessellation._choose(surface, models, VIEW, FOV, HEIGHT, NEAR, FAR, 0.5, 1 << 20, WIDTH / HEIGHT)
    every_sample = len(models) * 129 * 65
    assert 0 < sum(evaluated) < 0.25 * every_sample, sum(evaluated) / len(models)


def test_the_renderer_chooses_every_auto_object_as_alone(renderer):
    """Two surfaces, translated, rotated and scaled copies, in one scene: the
    stats of each object are its choice alone (the renderer's cap is the pixel cap)."""
    rng = np.random.default_rng(5)
    objects = []
    for i, t in enumerate(_in_view(rng, 300, spread=1.1)):
        shape = {"surface": "sphere", "radius": 0.05} if i % 3 else {"surface": "torus", "R": 0.08, "r": 0.03}
        objects.append({**shape, "tessellation": "auto", "translate": [float(x) for x in t],
                        "scale": [1.0, 1.0, 1.0] if i % 5 else [1.0, 2.0, 0.5],
                        "rotate": {"axis": [0.0, 1.0, 0.0], "angle": 0.0 if i % 7 else 30.0}})
    # Forward: the deferred path's own grids are held to its outline rule (test_path_choice.py).
    scene = scene_from_dict({"image": {"width": WIDTH, "height": HEIGHT, "path": "forward"},
                             "camera": {"eye": EYE.tolist(), "lookat": [0.0, 0.0, 0.0]}, "object": objects})
    stats: dict = {}
    renderer.render(scene, stats=stats)
    cap = 16 * WIDTH * HEIGHT
    for obj, seen in zip(scene.objects, stats["objects"]):
        model = model_matrix(obj.scale, obj.rotate.axis, obj.rotate.angle, obj.translate)
        alone = _choose_one(make_surface(obj.surface, obj.params), model, max_vertices=cap)
        assert (seen["m"], seen["n"], seen["reason"]) == (alone.m, alone.n, alone.reason)
        if alone.reason == "auto":
            assert seen["estimated_error_px"] == round(alone.estimated_error_px, 4)


def test_materials_equal_but_for_the_sign_of_zero_fold_their_own_words():
    """Folded words are made once per material of a frame, by identity: 0.0 and
    -0.0 are equal materials but different words."""
    scene = scene_from_dict({"image": {"width": 48, "height": 32},
                             "object": [{"surface": "sphere", "tessellation": [8, 4],
                                         "material": {"kd": [0.0, 0.5, 0.5]}} for _ in range(2)]})
    first, second = scene.objects
    second = dataclasses.replace(second, index=1,
                                 material=dataclasses.replace(second.material, kd=(-0.0, 0.5, 0.5)))
    assert first.material == second.material
    scene = dataclasses.replace(scene, objects=(first, second))
    folding = ConstantFolding()
    for _ in range(2):       # two materials of one pipeline family fold from their second frame
        folding.frame_constants(scene, np.eye(4))
        constants = [folding.material_constants(obj) for obj in scene.objects]
    for obj, (flag, words) in zip(scene.objects, constants):
        m = obj.material
        assert (flag, words) == (FOLD_MATERIAL, float_bits([*m.kd, *m.ks, *m.ka, m.shininess, m.opacity]))
    assert constants[0][1] != constants[1][1]


def test_a_texture_whose_descriptor_set_cannot_be_allocated_is_closed(monkeypatch):
    import vkpipe.textures as module
    from vkpipe.renderer import Renderer

    made = []

    class Tracked(module.Texture):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            made.append(self)

    scene = with_overrides(load_scene(SCENES_DIR / "texture-image.toml"), width=64, height=48)
    with Renderer(validation=True) as renderer:
        monkeypatch.setattr(module, "Texture", Tracked)

        def exhausted(view, sampler):
            raise vk.VkErrorOutOfPoolMemory()

        with monkeypatch.context() as patch:
            patch.setattr(renderer.layout, "texture_set", exhausted)
            with pytest.raises(DeviceError):
                renderer.render(scene)
        assert len(made) == 1
        assert made[0].image is None and made[0].sampler is None
        # The next render uploads it again and draws it.
        image = renderer.render(scene)
        assert len(made) == 2 and made[1].image is not None
        assert image.std() > 0
        messages = list(renderer.validation_messages)
    assert not messages, messages
