"""The exact surfaces of shaders_glsl/surfaces.glsl (the deferred shading pass evaluates
them per pixel) against numpy's float64 definition of each shape (vkpipe/shapes/):
surface_check.comp runs surface_geometry and surface_on_ray for a buffer of samples,
which is read back and compared with Surface.position, derivatives and normal (poles,
apex and seams included) and with the exact reference's ray hits (Surface.reference_hits).

Tolerances are in float32 units: EPS = 2⁻²⁴ (half an ulp of 1) times the size the error
scales with (the surface's extent for a position, |r_u| for r_u, the ray's length for a
point refined along it); the measured worst cases are noted beside each bound.
"""
from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest
import vulkan as vk

from vkpipe import gpu_layout, transforms
from vkpipe.shaders import SURFACE_CHECK_KERNEL, read_spirv
from vkpipe.shapes import SHAPES
from vkpipe.shapes.cone import Cone
from vkpipe.shapes.cylinder import Cylinder
from vkpipe.shapes.flag import Flag
from vkpipe.shapes.mobius import Mobius
from vkpipe.shapes.plane import Plane
from vkpipe.shapes.sphere import Sphere
from vkpipe.shapes.torus import Torus
from vkpipe.vk.memory import Buffer
from vkpipe.vk.pipeline import ShaderModule

ROOT = Path(__file__).resolve().parent.parent
EPS = 2.0 ** -24
MAX_STEP = 0.125            # surfaces.glsl's SURFACE_RAY_MAX_STEP
SURFACE_KIND_ID = gpu_layout.SURFACE_CONSTANTS.ids["SURFACE_KIND"]

# surface_check.comp's SurfaceSample (std430: ten vec4).
SAMPLE = np.dtype([(name, "<f4", 4) for name in (
    "query", "origin", "direction", "position", "r_u", "r_v", "normal", "ray_uv",
    "world_position", "world_normal", "point", "point_uv", "hit_uv", "hit_position", "hit_normal")])

# Every built-in parametric shape, with parameters off their defaults; the phase of the
# flag is large, as an animation's grows (shading_values reduces it).
SHAPE_CASES = {
    "sphere": Sphere(radius=1.3),
    "torus": Torus(R=1.0, r=0.35),
    "spindle_torus": Torus(R=0.3, r=0.5),          # self-intersecting: ρ < 0 near the axis
    "cylinder": Cylinder(radius=0.8, height=1.7),
    "cone": Cone(radius=0.9, height=1.6),
    "flat_cone": Cone(radius=1.5, height=0.4),
    "plane": Plane(width=2.2, height=1.4),
    "mobius": Mobius(radius=1.0, width=0.5),
    "flag": Flag(W=2.0, H=1.2, D=0.15, K=10.0, phase=37.3),
}
# A model transform with rotation, non-uniform scale and translation (the Newton step
# works in model space, through the inverse of the model's linear part).
MODEL = transforms.model_matrix([1.2, 0.8, 1.1], [0.3, 1.0, 0.2], 35.0, [0.4, -0.3, -2.0])
NORMAL = transforms.normal_matrix(MODEL)
MIRRORED = transforms.model_matrix([-0.9, 1.3, 0.7], [1.0, -0.4, 0.5], -70.0, [-1.0, 0.5, 3.0])   # det < 0
IDENTITY = np.eye(4)


# -- running surface_check.comp -----------------------------------------------------------

class SurfaceCheck:
    """surface_check.comp's pipeline for one SURFACE_KIND (its own layout: binding 1 the
    ObjectData block, binding 2 the samples)."""

    def __init__(self, device, kind: int) -> None:
        self.device = device
        stage = vk.VK_SHADER_STAGE_COMPUTE_BIT
        bindings = [vk.VkDescriptorSetLayoutBinding(binding=1, descriptorCount=1, stageFlags=stage,
                                                    descriptorType=vk.VK_DESCRIPTOR_TYPE_UNIFORM_BUFFER),
                    vk.VkDescriptorSetLayoutBinding(binding=2, descriptorCount=1, stageFlags=stage,
                                                    descriptorType=vk.VK_DESCRIPTOR_TYPE_STORAGE_BUFFER)]
        handle = device.handle
        self.module = ShaderModule(device, read_spirv(SURFACE_CHECK_KERNEL))
        self.set_layout = vk.vkCreateDescriptorSetLayout(handle, vk.VkDescriptorSetLayoutCreateInfo(
            sType=vk.VK_STRUCTURE_TYPE_DESCRIPTOR_SET_LAYOUT_CREATE_INFO, bindingCount=2, pBindings=bindings), None)
        self.layout = vk.vkCreatePipelineLayout(handle, vk.VkPipelineLayoutCreateInfo(
            sType=vk.VK_STRUCTURE_TYPE_PIPELINE_LAYOUT_CREATE_INFO, setLayoutCount=1,
            pSetLayouts=[self.set_layout]), None)
        self._constants = np.array([kind], np.int32)
        specialization = vk.VkSpecializationInfo(
            mapEntryCount=1, pMapEntries=[vk.VkSpecializationMapEntry(constantID=SURFACE_KIND_ID, offset=0, size=4)],
            dataSize=4, pData=vk.ffi.from_buffer(self._constants))
        stage_info = vk.VkPipelineShaderStageCreateInfo(
            sType=vk.VK_STRUCTURE_TYPE_PIPELINE_SHADER_STAGE_CREATE_INFO, stage=stage, module=self.module.handle,
            pName="main", pSpecializationInfo=specialization)
        self.pipeline = vk.vkCreateComputePipelines(handle, vk.VK_NULL_HANDLE, 1, [vk.VkComputePipelineCreateInfo(
            sType=vk.VK_STRUCTURE_TYPE_COMPUTE_PIPELINE_CREATE_INFO, layout=self.layout, stage=stage_info,
            basePipelineIndex=-1)], None)[0]
        sizes = [vk.VkDescriptorPoolSize(type=kind_, descriptorCount=1) for kind_ in (
            vk.VK_DESCRIPTOR_TYPE_UNIFORM_BUFFER, vk.VK_DESCRIPTOR_TYPE_STORAGE_BUFFER)]
        self.pool = vk.vkCreateDescriptorPool(handle, vk.VkDescriptorPoolCreateInfo(
            sType=vk.VK_STRUCTURE_TYPE_DESCRIPTOR_POOL_CREATE_INFO, maxSets=1, poolSizeCount=2, pPoolSizes=sizes), None)

    def run(self, block: np.ndarray, samples: np.ndarray) -> np.ndarray:
        device = self.device
        with Buffer(device, block.nbytes, vk.VK_BUFFER_USAGE_UNIFORM_BUFFER_BIT) as uniform, \
                Buffer(device, samples.nbytes, vk.VK_BUFFER_USAGE_STORAGE_BUFFER_BIT, host_cached=True) as storage:
            uniform.write(block)
            storage.write(samples)
            descriptor_set = vk.vkAllocateDescriptorSets(device.handle, vk.VkDescriptorSetAllocateInfo(
                sType=vk.VK_STRUCTURE_TYPE_DESCRIPTOR_SET_ALLOCATE_INFO, descriptorPool=self.pool,
                descriptorSetCount=1, pSetLayouts=[self.set_layout]))[0]
            writes = [vk.VkWriteDescriptorSet(
                sType=vk.VK_STRUCTURE_TYPE_WRITE_DESCRIPTOR_SET, dstSet=descriptor_set, dstBinding=binding,
                descriptorCount=1, descriptorType=kind_,
                pBufferInfo=[vk.VkDescriptorBufferInfo(buffer=buffer.handle, offset=0, range=buffer.size)])
                for binding, kind_, buffer in ((1, vk.VK_DESCRIPTOR_TYPE_UNIFORM_BUFFER, uniform),
                                               (2, vk.VK_DESCRIPTOR_TYPE_STORAGE_BUFFER, storage))]
            vk.vkUpdateDescriptorSets(device.handle, 2, writes, 0, None)
            with device.one_time_commands() as cmd:
                vk.vkCmdBindPipeline(cmd, vk.VK_PIPELINE_BIND_POINT_COMPUTE, self.pipeline)
                vk.vkCmdBindDescriptorSets(cmd, vk.VK_PIPELINE_BIND_POINT_COMPUTE, self.layout, 0, 1,
                                           [descriptor_set], 0, None)
                vk.vkCmdDispatch(cmd, -(-len(samples) // 64), 1, 1)
                vk.vkCmdPipelineBarrier(
                    cmd, vk.VK_PIPELINE_STAGE_COMPUTE_SHADER_BIT, vk.VK_PIPELINE_STAGE_HOST_BIT, 0,
                    1, [vk.VkMemoryBarrier(sType=vk.VK_STRUCTURE_TYPE_MEMORY_BARRIER,
                                           srcAccessMask=vk.VK_ACCESS_SHADER_WRITE_BIT,
                                           dstAccessMask=vk.VK_ACCESS_HOST_READ_BIT)], 0, None, 0, None)
            out = storage.array(SAMPLE, len(samples)).copy()
            vk.vkResetDescriptorPool(device.handle, self.pool, 0)
        return out

    def close(self) -> None:
        handle = self.device.handle
        vk.vkDestroyDescriptorPool(handle, self.pool, None)
        vk.vkDestroyPipeline(handle, self.pipeline, None)
        vk.vkDestroyPipelineLayout(handle, self.layout, None)
        vk.vkDestroyDescriptorSetLayout(handle, self.set_layout, None)
        self.module.close()


def object_block(shape, model: np.ndarray = IDENTITY) -> np.ndarray:
    """The ObjectData block a deferred item of ``shape`` carries: its model and normal
    matrices and ``shape.shading_values()``."""
    block = gpu_layout.object_data(1)
    block["model"][0] = model.T
    normal = np.eye(4)
    normal[:3, :3] = transforms.normal_matrix(model)
    block["normal_matrix"][0] = normal.T
    surface_shape, phase = shape.shading_values()
    block["surface_shape"][0] = surface_shape
    block["params"]["phase"][0] = phase
    return block


def evaluate(renderer, shape, uv: np.ndarray, origin: np.ndarray | None = None,
             direction: np.ndarray | None = None, model: np.ndarray = IDENTITY,
             point: np.ndarray | None = None) -> np.ndarray:
    """surface_check.comp's samples for (u, v) (N, 2), the world rays (N, 3 each) and
    world points (N, 3)."""
    samples = np.zeros(len(uv), SAMPLE)
    samples["query"][:, :2] = uv
    samples["origin"][:, :3] = 0.0 if origin is None else origin
    samples["direction"][:, :3] = [0.0, 0.0, 1.0] if direction is None else direction
    samples["point"][:, :3] = 0.0 if point is None else point
    check = SurfaceCheck(renderer.device, shape.shading_kind)
    try:
        return check.run(object_block(shape, model), samples)
    finally:
        check.close()


@pytest.fixture(scope="module")
def checks(renderer):
    """run(shape, uv, origin, direction, model): surface_check.comp's samples."""
    def run(shape, uv, origin=None, direction=None, model=IDENTITY, point=None):
        return evaluate(renderer, shape, np.asarray(uv, np.float32), origin, direction, model, point)
    return run


def _f32(uv: np.ndarray) -> np.ndarray:
    """(u, v) as the kernel reads them, back in float64 for numpy."""
    return np.asarray(uv, np.float32).astype(np.float64)


# -- the kinds -----------------------------------------------------------------------------

def test_the_kinds_are_surfaces_glsl_s():
    """Each shape's shading_kind is surfaces.glsl's SURFACE_<NAME>, one shape a kind, and
    surface_geometry / surface_wrap dispatch on every one of them."""
    text = (ROOT / "shaders_glsl" / "surfaces.glsl").read_text()
    defined = {name.lower(): int(value)
               for name, value in re.findall(r"^#define SURFACE_([A-Z]+) (\d+)$", text, re.M)}
    kinds = {name: cls.shading_kind for name, cls in SHAPES.items() if cls.shading_kind}
    assert defined.pop("none") == 0
    assert kinds == defined
    assert sorted(kinds) == sorted(name for name in SHAPE_CASES if name in SHAPES)
    assert SHAPES["formula"].shading_kind == 0 and SHAPES["mesh"].shading_kind == 0
    for name in kinds:
        assert text.count(f"SURFACE_KIND == SURFACE_{name.upper()}") >= 2, name
        assert (ROOT / "shaders_glsl" / "shapes" / f"{name}.glsl").is_file(), name
    with pytest.raises(ValueError, match="no exact device surface"):
        SHAPES["formula"].shading_values(SHAPES["formula"](("u", "v", "0"), {}))


def test_the_flag_s_reduced_phase_is_the_same_surface():
    flag = SHAPE_CASES["flag"]
    shape, phase = flag.shading_values()
    assert shape == (flag.W, flag.H, flag.D, flag.K) and abs(phase) <= math.pi
    assert math.isclose(math.sin(flag.K * 0.3 + phase), math.sin(flag.K * 0.3 + flag.phase), abs_tol=1e-12)


# -- surface_geometry ----------------------------------------------------------------------

def _special_points() -> np.ndarray:
    """The corners, edges and seams of the unit square (poles, apex, u = 0 ≡ 1) and points
    just inside them."""
    edge = np.array([0.0, 1e-7, 1e-4, 0.25, 0.5, 0.75, 1.0 - 1e-4, 1.0 - 6e-8, 1.0])
    u, v = np.meshgrid(edge, edge)
    return np.stack([u.ravel(), v.ravel()], axis=1)


@pytest.mark.parametrize("case", SHAPE_CASES)
def test_surface_geometry_is_numpy_s_surface(checks, case):
    """Position, r_u, r_v and the unit normal (Surface.normal: its closed forms and limits)
    at 4,000 random (u, v) and at the poles, apex and seams, to float32 rounding."""
    shape = SHAPE_CASES[case]
    uv = np.concatenate([_special_points(), np.random.default_rng(7).random((4000, 2))])
    out = checks(shape, uv)
    u, v = _f32(uv).T
    position, (r_u, r_v), normal = shape.position(u, v), shape.derivatives(u, v), shape.normal(u, v)
    centre, radius = shape.bounding_sphere()
    size = radius + np.linalg.norm(centre)
    # Seen (in units of EPS × the size): position 3.6, r_u 4.0 (flag 7.2), r_v 4.1, normal 3.7 (flag 7.2).
    np.testing.assert_allclose(out["position"][:, :3], position, rtol=0, atol=8 * EPS * size)
    np.testing.assert_allclose(out["r_u"][:, :3], r_u, rtol=0, atol=16 * EPS * np.abs(r_u).max())
    np.testing.assert_allclose(out["r_v"][:, :3], r_v, rtol=0, atol=16 * EPS * np.abs(r_v).max())
    np.testing.assert_allclose(out["normal"][:, :3], normal, rtol=0, atol=16 * EPS)
    np.testing.assert_allclose(np.linalg.norm(out["normal"][:, :3], axis=1), 1.0, rtol=0, atol=8 * EPS)
    assert np.isfinite(out["normal"]).all()


# -- surface_on_ray ------------------------------------------------------------------------

def _domain(case: str, uv: np.ndarray) -> np.ndarray:
    """(u, v) into the unit square as a G-buffer holds them: periodic parameters wrapped
    (the band's u with its half twist), bounded ones clamped."""
    uv = uv.copy()
    if "torus" in case:
        return uv % 1.0
    if case == "mobius":
        twisted = np.floor(uv[:, 0]) % 2 == 1
        uv[twisted, 1] = 1.0 - uv[twisted, 1]
    if case in ("sphere", "cylinder", "cone", "flat_cone", "mobius"):
        uv[:, 0] %= 1.0
    return np.clip(uv, 0.0, 1.0)


def _rays(case: str, count: int, seed: int, model: np.ndarray = MODEL):
    """World rays from eyes around the object toward random points of it, and the exact
    reference's first hit of each: (origin, direction, hit point, unit normal, (u, v),
    |cos| of the angle between ray and normal, the model-space ray)."""
    shape, rng = SHAPE_CASES[case], np.random.default_rng(seed)
    centre, radius = shape.bounding_sphere()
    target = shape.position(*rng.random((count, 2)).T) @ model[:3, :3].T + model[:3, 3]
    around = rng.normal(size=(count, 3))
    origin = (model[:3, :3] @ centre + model[:3, 3]) + 3.0 * radius * around / np.linalg.norm(around, axis=1)[:, None]
    direction = target - origin
    direction /= np.linalg.norm(direction, axis=1)[:, None]
    inverse = np.linalg.inv(model[:3, :3])
    o, d = (origin - model[:3, 3]) @ inverse.T, direction @ inverse.T
    d /= np.linalg.norm(d, axis=1)[:, None]
    s, n, uv = shape.reference_hits(o, d, np.zeros(count), np.full(count, np.inf))
    assert np.isfinite(s).any(axis=1).all()      # every ray was aimed at a point of the surface
    first = np.argmax(np.isfinite(s), axis=1)
    rows = np.arange(count)
    s, n, uv = s[rows, first], n[rows, first], uv[rows, first]
    hit = (o + s[:, None] * d) @ model[:3, :3].T + model[:3, 3]
    normal = n @ transforms.normal_matrix(model).T
    normal /= np.linalg.norm(normal, axis=1)[:, None]
    return origin, direction, hit, normal, uv, np.abs(np.sum(normal * direction, axis=1)), (o, d)


def _conditioned(case: str, uv: np.ndarray, cosine: np.ndarray) -> np.ndarray:
    """Hits where (u, v) and the normal are well determined by the point: not grazing, and
    away from the parametrization's singular places (the sphere's poles, where u is free;
    the cone's apex, where the normal depends on u alone; the spindle torus's axis)."""
    keep = cosine > 0.2
    u, v = uv.T
    if case == "sphere":
        keep &= np.sin(np.pi * v) > 0.05
    elif case in ("cone", "flat_cone"):
        keep &= 1.0 - v > 0.05
    elif case == "spindle_torus":
        shape = SHAPE_CASES[case]
        keep &= np.abs(shape.R + shape.r * np.cos(2 * np.pi * v)) > 0.1 * shape.r
    return keep


def _turns(a: np.ndarray) -> np.ndarray:
    """Differences of periodic parameters, into [−½, ½]."""
    return a - np.round(a)


def _uv_difference(case: str, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    du, dv = a[:, 0] - b[:, 0], a[:, 1] - b[:, 1]
    if case in ("sphere", "cylinder", "cone", "flat_cone", "mobius") or "torus" in case:
        du = _turns(du)
    if "torus" in case:
        dv = _turns(dv)
    return np.maximum(np.abs(du), np.abs(dv))


# From a start this far off in u and v (the interpolated (u, v) of about a 32 × 16 grid's
# triangles) two Newton steps reach float32 rounding; from 0.01 they need three.
START_ERROR = 0.003


@pytest.mark.parametrize("model", ["model", "mirrored"])
@pytest.mark.parametrize("case", SHAPE_CASES)
def test_surface_on_ray_converges_to_the_exact_hit(checks, case, model):
    shape = SHAPE_CASES[case]
    model = {"model": MODEL, "mirrored": MIRRORED}[model]
    origin, direction, hit, normal, uv_hit, cosine, _ = _rays(case, 3000, seed=11, model=model)
    rng = np.random.default_rng(12)
    start = _domain(case, uv_hit + rng.uniform(-START_ERROR, START_ERROR, uv_hit.shape))
    out = checks(shape, start, origin, direction, model)
    accepted = out["ray_uv"][:, 2] == 1.0
    keep = _conditioned(case, uv_hit, cosine)
    assert keep.sum() > 1500
    assert accepted[keep].all(), start[keep & ~accepted][:4]
    assert accepted.mean() > 0.99
    distance = np.linalg.norm(hit - origin, axis=1)
    error = np.linalg.norm(out["world_position"][:, :3] - hit, axis=1) / distance
    # Seen (EPS × the distance from the eye) where conditioned: at most 20, 99 % within 7.6.
    # A grazing ray is ill-conditioned, and Newton may end on its other hit nearby.
    assert error[keep].max() <= 64 * EPS, error[keep].max() / EPS
    assert np.percentile(error[keep], 99) <= 16 * EPS
    # The normal: the surface's at the refined (u, v) (the sphere's (u, v) come from atan
    # of its exact hit, seen 54 EPS off), and so the reference's to what the point's
    # rounding turns it by (the point's error over the radius of curvature).
    refined = _f32(out["ray_uv"][:, :2])
    expected = shape.normal(*refined.T) @ transforms.normal_matrix(model).T
    expected /= np.linalg.norm(expected, axis=1)[:, None]
    np.testing.assert_allclose(out["world_normal"][:, :3], expected, rtol=0, atol=128 * EPS)
    normal_error = np.linalg.norm(out["world_normal"][:, :3] - normal, axis=1)
    assert normal_error[keep].max() <= 1024 * EPS, normal_error[keep].max() / EPS    # seen: 279 (cone)
    assert (_uv_difference(case, refined, uv_hit)[keep] <= 1e-4).all()
    # The start really was off: the refinement moved the points onto the rays.
    before = np.linalg.norm(checks(shape, start)["position"][:, :3] @ model[:3, :3].T + model[:3, 3] - hit, axis=1)
    assert np.median(before / distance) > 1000 * EPS
    assert np.median(error[accepted & ~keep]) < 0.01 * np.median(before[accepted & ~keep] / distance[accepted & ~keep])


def _newton_step(shape, o: np.ndarray, d: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """surfaces.glsl's step in float64 (model-space rays): r_u du + r_v dv − d dt = −(r − o)."""
    u, v = uv.T
    q = shape.position(u, v) - o
    r_u, r_v = shape.derivatives(u, v)
    rv_d = np.cross(r_v, d)
    det = np.sum(r_u * rv_d, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        return -np.stack([np.sum(q * rv_d, axis=1), np.sum(r_u * np.cross(q, d), axis=1)], axis=1) / det[:, None]


def _unrefined(out: np.ndarray, shape, start: np.ndarray) -> None:
    """A refused refinement: uv exactly as given, the surface's point and normal there."""
    np.testing.assert_array_equal(out["ray_uv"][:, :2], np.asarray(start, np.float32))
    u, v = _f32(start).T
    point = shape.position(u, v) @ MODEL[:3, :3].T + MODEL[:3, 3]
    centre, radius = shape.bounding_sphere()
    np.testing.assert_allclose(out["world_position"][:, :3], point, rtol=0, atol=64 * EPS * (radius + 3.0))
    normal = shape.normal(u, v) @ NORMAL.T
    normal /= np.linalg.norm(normal, axis=1)[:, None]
    np.testing.assert_allclose(out["world_normal"][:, :3], normal, rtol=0, atol=32 * EPS)


def _wild(case: str, shape, o: np.ndarray, d: np.ndarray, start: np.ndarray) -> np.ndarray:
    """Starts whose refinement goes wild by a margin of 2: the first Newton step (numpy's,
    float64) moves u or v by more than twice SURFACE_RAY_MAX_STEP or is not finite; for the
    sphere, whose refinement is its exact hit, both hits lie more than twice
    2πR · SURFACE_RAY_MAX_STEP from the start point, or the ray misses."""
    if case != "sphere":
        return ~(np.abs(_newton_step(shape, o, d, start)).max(axis=1) <= 2 * MAX_STEP)
    point = shape.position(*start.T)
    s = shape.reference_roots(o, d, np.zeros(len(o)), np.full(len(o), np.inf))
    distance = np.linalg.norm(o[:, None, :] + s[..., None] * d[:, None, :] - point[:, None, :], axis=2)
    return ~(np.fmin(distance[:, 0], distance[:, 1]) <= 2 * 2 * np.pi * shape.radius * MAX_STEP)


@pytest.mark.parametrize("case", SHAPE_CASES)
def test_surface_on_ray_refuses_a_wild_step(checks, case):
    """Starts far from the hit whose refinement would go wild (_wild): refused, the start kept."""
    shape = SHAPE_CASES[case]
    origin, direction, _, _, uv_hit, _, (o, d) = _rays(case, 3000, seed=21)
    rng = np.random.default_rng(22)
    start = _domain(case, uv_hit + rng.choice([-1.0, 1.0], uv_hit.shape) * rng.uniform(0.2, 0.45, uv_hit.shape))
    wild = _wild(case, shape, o, d, _f32(start))
    assert wild.sum() > 200
    out = checks(shape, start[wild], origin[wild], direction[wild], MODEL)
    assert (out["ray_uv"][:, 2] == 0.0).all()
    _unrefined(out, shape, start[wild])


BOUNDED = ("cylinder", "cone", "flat_cone", "plane", "mobius", "flag")


@pytest.mark.parametrize("case", BOUNDED)
def test_surface_on_ray_refuses_to_leave_the_domain(checks, case):
    """Rays at the surface's continuation beyond its edge v = 1 (u = 1 for the plane and
    the flag as well), started just inside: Newton heads out of [0, 1]² and is refused."""
    shape, rng = SHAPE_CASES[case], np.random.default_rng(31)
    count = 500
    beyond = np.stack([rng.uniform(0.1, 0.9, count), rng.uniform(1.02, 1.06, count)], axis=1)
    if case in ("plane", "flag"):
        beyond[count // 2:] = beyond[count // 2:, ::-1]
    centre, radius = shape.bounding_sphere()
    target = shape.position(*beyond.T) @ MODEL[:3, :3].T + MODEL[:3, 3]
    outward = shape.normal(*beyond.T) @ NORMAL.T
    outward /= np.linalg.norm(outward, axis=1)[:, None]
    origin = target + 3.0 * radius * outward          # in front of the continued surface
    direction = (target - origin) / np.linalg.norm(target - origin, axis=1)[:, None]
    start = np.clip(beyond - 0.04, 0.0, 0.995)
    start[:, 0] = np.where(beyond[:, 0] > 1.0, 0.995, beyond[:, 0])
    start[:, 1] = np.where(beyond[:, 1] > 1.0, 0.995, beyond[:, 1])
    out = checks(shape, start, origin, direction, MODEL)
    assert (out["ray_uv"][:, 2] == 0.0).all()
    _unrefined(out, shape, start)


def _head_on(shape, uv: np.ndarray):
    """World rays straight at r(uv) along the normal there: (origin, direction, hit)."""
    target = shape.position(*uv.T) @ MODEL[:3, :3].T + MODEL[:3, 3]
    outward = shape.normal(*uv.T) @ NORMAL.T
    outward /= np.linalg.norm(outward, axis=1)[:, None]
    return target + 3.0 * outward, -outward, target


def test_surface_on_ray_crosses_the_sphere_s_poles(checks):
    """Hits near a pole, started across it (u + ½): Newton steps over the pole (v < 0 or
    v > 1), which is the point (u + ½, −v) or (u + ½, 2 − v)."""
    shape, rng = SHAPE_CASES["sphere"], np.random.default_rng(41)
    count = 400
    v_hit = rng.uniform(0.004, 0.02, count)
    south = np.arange(count) % 2 == 1
    uv_hit = np.stack([rng.random(count), np.where(south, 1.0 - v_hit, v_hit)], axis=1)
    origin, direction, hit = _head_on(shape, uv_hit)
    across = rng.uniform(0.002, 0.01, count)
    start = np.stack([(uv_hit[:, 0] + 0.5 + rng.uniform(-0.01, 0.01, count)) % 1.0,
                      np.where(south, 1.0 - across, across)], axis=1)
    out = checks(shape, start, origin, direction, MODEL)
    assert (out["ray_uv"][:, 2] == 1.0).all()
    distance = np.linalg.norm(hit - origin, axis=1)
    error = np.linalg.norm(out["world_position"][:, :3] - hit, axis=1) / distance
    assert error.max() <= 64 * EPS, error.max() / EPS
    assert (_uv_difference("sphere", _f32(out["ray_uv"][:, :2]), uv_hit) <= 1e-4).all()


def test_surface_on_ray_crosses_the_mobius_band_s_seam(checks):
    """Hits just before the seam u = 1, started just after it, at (u − 1, 1 − v): the same
    point of the band. Newton steps back over u = 0 and turns v over with the half twist."""
    shape, rng = SHAPE_CASES["mobius"], np.random.default_rng(42)
    count = 400
    uv_hit = np.stack([rng.uniform(0.99, 0.998, count), rng.uniform(0.1, 0.9, count)], axis=1)
    origin, direction, hit = _head_on(shape, uv_hit)
    start = np.stack([uv_hit[:, 0] + rng.uniform(0.003, 0.006, count) - 1.0,
                      1.0 - uv_hit[:, 1] + rng.uniform(-0.002, 0.002, count)], axis=1)
    out = checks(shape, start, origin, direction, MODEL)
    assert (out["ray_uv"][:, 2] == 1.0).all()
    distance = np.linalg.norm(hit - origin, axis=1)
    error = np.linalg.norm(out["world_position"][:, :3] - hit, axis=1) / distance
    assert error.max() <= 64 * EPS, error.max() / EPS
    np.testing.assert_allclose(out["ray_uv"][:, :2], uv_hit, rtol=0, atol=1e-4)
    # The normal turns over across the seam, as the band's own at the hit (Surface.normal).
    expected = shape.normal(*uv_hit.T) @ NORMAL.T
    expected /= np.linalg.norm(expected, axis=1)[:, None]
    np.testing.assert_allclose(out["world_normal"][:, :3], expected, rtol=0, atol=1024 * EPS)
    assert (np.sum(checks(shape, start)["normal"][:, :3] @ NORMAL.T * expected, axis=1) < 0).all()


# Coarse grids (a deferred object's tessellation needs only its outline): the G-buffer's
# start is the mesh's interpolated (u, v).
COARSE_GRIDS = {"sphere": (32, 16), "torus": (48, 24), "spindle_torus": (48, 24), "cylinder": (32, 2),
                "cone": (32, 2), "flat_cone": (32, 2), "plane": (2, 2), "mobius": (64, 4), "flag": (40, 2)}


def _mesh_starts(case: str, rays: int = 48):
    """Rays from an eye at 3.5 bounding radii through a square about the object, the first
    hit of each on the shape's mesh on a coarse grid (vkpipe.surfaces.tessellate), and the
    (u, v) the rasterizer interpolates there: (origin, direction, start (u, v), mesh hit t,
    which rays hit the mesh)."""
    import meshcast

    from vkpipe import surfaces

    shape = SHAPE_CASES[case]
    mesh = surfaces.tessellate(shape, *COARSE_GRIDS[case])
    triangles = mesh.indices.reshape(-1, 3)
    corners = (mesh.positions.astype(np.float64) @ MODEL[:3, :3].T + MODEL[:3, 3])[triangles]
    centre, radius = shape.bounding_sphere()
    centre = MODEL[:3, :3] @ centre + MODEL[:3, 3]
    eye = centre + 3.5 * radius * np.array([0.3, 0.5, 1.0]) / np.linalg.norm([0.3, 0.5, 1.0])
    forward = (centre - eye) / np.linalg.norm(centre - eye)
    right = np.cross(forward, [0.0, 1.0, 0.0])
    right /= np.linalg.norm(right)
    a, b = (g.reshape(-1, 1) for g in np.meshgrid(*2 * [np.linspace(-0.32, 0.32, rays)]))
    direction = forward + a * right + b * np.cross(right, forward)
    direction /= np.linalg.norm(direction, axis=1)[:, None]
    origin = np.broadcast_to(eye, direction.shape)
    best = np.full(len(direction), np.inf)
    start = np.zeros((len(direction), 2))
    for first in range(0, len(triangles), 256):
        hit, t, b1, b2 = meshcast.moller_trumbore(origin, direction, corners[first:first + 256])
        t = np.where(hit, t, np.inf)
        k = np.argmin(t, axis=1)
        rows = np.arange(len(direction))
        nearer = t[rows, k] < best
        uvs = mesh.uvs.astype(np.float64)[triangles[first + k[nearer]]]
        w1, w2 = b1[rows, k][nearer, None], b2[rows, k][nearer, None]
        start[nearer] = (1.0 - w1 - w2) * uvs[:, 0] + w1 * uvs[:, 1] + w2 * uvs[:, 2]
        best[nearer] = t[rows, k][nearer]
    return origin, direction, start, best, np.isfinite(best)


@pytest.mark.parametrize("case", SHAPE_CASES)
def test_surface_on_ray_from_a_coarse_mesh_s_interpolated_uv(checks, case):
    """From the (u, v) a rasterizer interpolates on a coarse grid's triangles, silhouettes
    included, the refined point is an exact hit of the ray (Surface.reference_roots), and
    for all but a few rays the hit the mesh saw (the sphere: the first, as the reference
    shades it)."""
    shape = SHAPE_CASES[case]
    origin, direction, start, mesh_t, on_mesh = _mesh_starts(case)
    inverse = np.linalg.inv(MODEL[:3, :3])
    o, d = (origin - MODEL[:3, 3]) @ inverse.T, direction @ inverse.T
    stretch = np.linalg.norm(d, axis=1)
    d /= stretch[:, None]
    roots = shape.reference_roots(o, d, np.zeros(len(o)), np.full(len(o), np.inf))
    rays = on_mesh & np.isfinite(roots).any(axis=1)
    assert rays.sum() > 250
    out = checks(shape, start[rays], origin[rays], direction[rays], MODEL)
    accepted = out["ray_uv"][:, 2] == 1.0
    assert accepted.mean() >= 0.99, accepted.mean()      # seen: 0.999 at worst (torus)
    hits = (o[rays, None, :] + roots[rays, :, None] * d[rays, None, :]) @ MODEL[:3, :3].T + MODEL[:3, 3]
    distance = np.linalg.norm(hits - origin[rays, None, :], axis=2)
    error = np.linalg.norm(out["world_position"][:, None, :3] - hits, axis=2) / distance
    nearest = np.nanargmin(np.where(np.isfinite(error), error, np.inf), axis=1)
    error = error[np.arange(len(error)), nearest][accepted]
    # Seen (EPS × the distance): median ≤ 1.8, 99 % within 11.2; a few silhouette rays
    # far more (a grazing ray's Newton ends short of its hit).
    assert np.median(error) <= 4 * EPS and np.percentile(error, 99) <= 32 * EPS, (np.median(error) / EPS,
                                                                                  np.percentile(error, 99) / EPS)
    expected = 0 if case == "sphere" else np.nanargmin(np.abs(roots[rays] - (mesh_t * stretch)[rays, None]), axis=1)
    assert (nearest == expected)[accepted].mean() >= 0.99        # seen: all of them
    start_error = np.abs(roots[rays] - (mesh_t * stretch)[rays, None])[np.arange(rays.sum()), nearest]
    if case != "plane":         # the plane's mesh is the plane
        assert np.median(start_error / distance[np.arange(rays.sum()), nearest]) > 500 * EPS   # the mesh was off


# -- surface_uv ----------------------------------------------------------------------------

@pytest.mark.parametrize("case", SHAPE_CASES)
def test_surface_uv_is_the_inverse_of_r(checks, case):
    """surface_uv_at of world points r(u, v) (through MODEL): a (u, v) whose r is the point,
    and where r is one-to-one the (u, v) itself, to the point's rounding over |r_u|, |r_v|;
    of the exact reference's hits, the (u, v) of Surface.reference_geometry."""
    shape = SHAPE_CASES[case]
    uv = np.concatenate([_special_points(), np.random.default_rng(51).random((3000, 2))])
    point = shape.position(*uv.T) @ MODEL[:3, :3].T + MODEL[:3, 3]
    out = checks(shape, uv, model=MODEL, point=point)
    back = out["point_uv"][:, :2].astype(np.float64)
    centre, radius = shape.bounding_sphere()
    size = radius + np.linalg.norm(centre) + np.linalg.norm(MODEL[:3, 3])
    # Seen: 16 EPS × the size.
    np.testing.assert_allclose(shape.position(*back.T), shape.position(*uv.T), rtol=0, atol=64 * EPS * size)
    # The parameters back, where r is one-to-one (not at the sphere's poles, the cone's
    # apex, the band's seam u = 1 ≡ 0 with v turned over, where the spindle torus
    # crosses itself).
    r_u, r_v = (np.linalg.norm(r, axis=1) for r in shape.derivatives(*uv.T))
    one_to_one = (r_u > 1e-3) & (r_v > 1e-3)
    if case == "mobius":
        one_to_one &= uv[:, 0] < 1.0
    elif case == "spindle_torus":
        one_to_one &= np.abs(shape.R + shape.r * np.cos(2 * np.pi * uv[:, 1])) > 0.1 * shape.r
    du, dv = np.abs(_turns(back[:, 0] - uv[:, 0])), np.abs(back[:, 1] - uv[:, 1])
    if "torus" in case:
        dv = np.abs(_turns(back[:, 1] - uv[:, 1]))
    elif case in ("plane", "flag"):
        du = np.abs(back[:, 0] - uv[:, 0])
    # Seen: 20 EPS × the size over |r_u| or |r_v|.
    assert (du * r_u <= 64 * EPS * size)[one_to_one].all() and (dv * r_v <= 64 * EPS * size)[one_to_one].all()
    origin, direction, hit, _, uv_hit, cosine, _ = _rays(case, 2000, seed=52)
    out = checks(shape, uv_hit, model=MODEL, point=hit)
    keep = _conditioned(case, uv_hit, cosine)
    assert (_uv_difference(case, out["point_uv"][:, :2].astype(np.float64), uv_hit)[keep] <= 1e-5).all()


# -- surface_hit ---------------------------------------------------------------------------

@pytest.mark.parametrize("case", SHAPE_CASES)
def test_surface_hit_from_a_coarse_mesh_s_rasterized_point(checks, case):
    """From the point a depth buffer gives (the ray's hit on the coarse mesh), surface_hit
    ends on the ray's exact hit, the one the mesh saw, with the normal and (u, v) of the
    surface there (Surface.normal, reference_geometry's (u, v))."""
    shape = SHAPE_CASES[case]
    origin, direction, _, mesh_t, on_mesh = _mesh_starts(case)
    inverse = np.linalg.inv(MODEL[:3, :3])
    o, d = (origin - MODEL[:3, 3]) @ inverse.T, direction @ inverse.T
    stretch = np.linalg.norm(d, axis=1)
    d /= stretch[:, None]
    roots = shape.reference_roots(o, d, np.zeros(len(o)), np.full(len(o), np.inf))
    rays = on_mesh & np.isfinite(roots).any(axis=1)
    point = origin + mesh_t[:, None] * direction
    out = checks(shape, np.zeros((rays.sum(), 2)), origin[rays], direction[rays], MODEL, point[rays])
    accepted = out["hit_uv"][:, 2] == 1.0
    assert accepted.mean() >= 0.99, accepted.mean()      # seen: 0.996 at worst (mobius)
    seen = np.nanargmin(np.abs(roots[rays] - (mesh_t * stretch)[rays, None]), axis=1)
    rows = np.arange(rays.sum())
    s = roots[rays][rows, seen]
    hit = (o[rays] + s[:, None] * d[rays]) @ MODEL[:3, :3].T + MODEL[:3, 3]
    distance = np.linalg.norm(hit - origin[rays], axis=1)
    error = np.linalg.norm(out["hit_position"][:, :3] - hit, axis=1)[accepted] / distance[accepted]
    # Seen (EPS × the distance): median ≤ 1.5, 99 % within 10.4 (the cylinder and cones'
    # closed forms 2.0, the flag after its one step 3.2, without it 4900).
    assert np.median(error) <= 4 * EPS and np.percentile(error, 99) <= 32 * EPS, (np.median(error) / EPS,
                                                                                  np.percentile(error, 99) / EPS)
    normal, uv = shape.reference_geometry(o[rays] + s[:, None] * d[rays])
    normal = normal @ NORMAL.T
    normal /= np.linalg.norm(normal, axis=1)[:, None]
    # The normal and (u, v) where the point is well determined: on the hit, not grazing.
    good = np.zeros(rays.sum(), bool)
    good[accepted] = error <= 64 * EPS
    good &= np.abs(np.sum(normal * direction[rays], axis=1)) > 0.2
    assert good.sum() > 0.8 * accepted.sum()
    normal_error = np.linalg.norm(out["hit_normal"][:, :3] - normal, axis=1)[good]
    assert normal_error.max() <= 1024 * EPS, normal_error.max() / EPS      # seen: 109 (torus)
    if case != "spindle_torus":       # its (u, v) past the axis are another pair for the same point
        assert (_uv_difference(case, out["hit_uv"][good, :2].astype(np.float64), uv[good]) <= 1e-4).all()


def test_surface_hit_refuses_a_ray_that_misses(checks):
    """Sphere rays that miss it, from points near it: refused, the point projected onto the sphere."""
    shape, rng = SHAPE_CASES["sphere"], np.random.default_rng(61)
    count = 300
    origin = np.tile(MODEL[:3, 3] + [0.0, 0.0, 6.0], (count, 1))
    aside = rng.normal(size=(count, 3))
    aside /= np.linalg.norm(aside, axis=1)[:, None]
    point = MODEL[:3, 3] + 2.2 * aside        # outside the scaled sphere (its smallest axis: 0.8 × 1.3)
    direction = (point - origin) / np.linalg.norm(point - origin, axis=1)[:, None]
    inverse = np.linalg.inv(MODEL[:3, :3])
    o, d = (origin - MODEL[:3, 3]) @ inverse.T, direction @ inverse.T
    d /= np.linalg.norm(d, axis=1)[:, None]
    missing = ~np.isfinite(shape.reference_roots(o, d, np.full(count, -np.inf), np.full(count, np.inf))).any(axis=1)
    assert missing.sum() > 50
    out = checks(shape, np.zeros((missing.sum(), 2)), origin[missing], direction[missing], MODEL, point[missing])
    assert (out["hit_uv"][:, 2] == 0.0).all()
    p = (point[missing] - MODEL[:3, 3]) @ inverse.T
    projected = shape.radius * p / np.linalg.norm(p, axis=1)[:, None] @ MODEL[:3, :3].T + MODEL[:3, 3]
    np.testing.assert_allclose(out["hit_position"][:, :3], projected, rtol=0, atol=64 * EPS * 4)
