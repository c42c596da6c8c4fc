"""Formula surfaces evaluated on the device by a generated compute kernel
(vkpipe/formula_glsl.py, compiled by vkpipe/runtime_shaders.py) against numpy's float64
evaluation of the same surface: the kernel's buffer read back, pictures of both paths,
the fallback without a compiler and the disk cache of compiled modules."""
from __future__ import annotations

import dataclasses
import os
import shutil

import numpy as np
import pytest
import vulkan as vk

from vkpipe import evaluation, formula_glsl, runtime_shaders, surfaces
from vkpipe.scene import parse_scene, scene_at
from vkpipe.shapes.formula import FormulaSurface
from vkpipe.vk.memory import Buffer

SCENE = """
[image]
width = 96
height = 72
[camera]
eye = [0.3, -0.2, 3.2]
lookat = [0.0, 0.0, 0.0]
[[light]]
position = [5.0, 5.0, 5.0]
[[object]]
surface = "plane"
tessellation = [8, 6]
cull = "none"
"""
FLAG = ("W * u", "H * v", "D * sin(K * u + phase)")
FLAG_CONSTANTS = {"W": 2.0, "H": 1.2, "D": 0.1, "K": 10.0, "phase": 0.0}

PATH = os.environ.get("PATH", "")
needs_compiler = pytest.mark.skipif(shutil.which(runtime_shaders.COMPILER) is None,
                                    reason="glslangValidator is not on PATH")


def _scene(shape, m: int, n: int, *, translate=(0.0, 0.0, 0.0), text: str = SCENE):
    base = parse_scene(text)
    obj = dataclasses.replace(base.objects[0], surface=shape.name, params=dict(shape.params),
                              tessellation=(m, n), translate=translate)
    obj.__dict__["_shape"] = shape
    return dataclasses.replace(base, objects=(obj,))


def _kernel_vertices(device, shape, m: int, n: int) -> np.ndarray:
    """The vertex buffer the generated kernel writes for ``shape`` on an m × n grid: the
    kernel run on its own (as the mesh cache runs it), the buffer copied to the host."""
    from vkpipe.vk.compute import ComputeKernel
    from vkpipe.vk.pipeline import ShaderModule

    name = runtime_shaders.device_kernel(shape)
    assert name is not None and runtime_shaders.is_generated(name), runtime_shaders.failure(
        evaluation.formula_kernel_source(shape))
    count = (m + 1) * (n + 1)
    module = ShaderModule(device, runtime_shaders.generated_spirv(name))
    kernel = ComputeKernel(device, module, evaluation.LOCAL_SIZE)
    try:
        with Buffer(device, count * 32, vk.VK_BUFFER_USAGE_STORAGE_BUFFER_BIT | vk.VK_BUFFER_USAGE_TRANSFER_SRC_BIT,
                    host_visible=False) as vertices, \
                Buffer(device, evaluation.parameter_bytes(shape), vk.VK_BUFFER_USAGE_UNIFORM_BUFFER_BIT) as block, \
                Buffer(device, count * 32, vk.VK_BUFFER_USAGE_TRANSFER_DST_BIT, host_cached=True) as host:
            block.write(evaluation.parameters(shape, m, n))
            descriptor_set = kernel.descriptor_set(vertices.handle, vertices.size, block.handle, block.size)
            with device.one_time_commands() as cmd:
                kernel.dispatch(cmd, descriptor_set, count)
                vk.vkCmdPipelineBarrier(
                    cmd, vk.VK_PIPELINE_STAGE_COMPUTE_SHADER_BIT, vk.VK_PIPELINE_STAGE_TRANSFER_BIT, 0,
                    1, [vk.VkMemoryBarrier(sType=vk.VK_STRUCTURE_TYPE_MEMORY_BARRIER,
                                           srcAccessMask=vk.VK_ACCESS_SHADER_WRITE_BIT,
                                           dstAccessMask=vk.VK_ACCESS_TRANSFER_READ_BIT)], 0, None, 0, None)
                vk.vkCmdCopyBuffer(cmd, vertices.handle, host.handle, 1, [vk.VkBufferCopy(0, 0, count * 32)])
            kernel.free_set(descriptor_set)
            return host.array(np.float32).reshape(-1, 8)[:count].copy()
    finally:
        kernel.close()
        module.close()


ANIMATED = """
[animation]
frames = [0, 10]
[image]
width = 160
height = 120
[camera]
eye = [1.0, 0.6, 3.0]
lookat = [1.0, 0.6, 0.0]
vup = [0.0, 1.0, 0.0]
[[light]]
position = [5.0, 5.0, 5.0]
[[object]]
surface = "flag"
tessellation = [60, 30]
cull = "none"
"""
# The flag as a formula, animated as W3 is: its phase an expression of the frame.
ANIMATED_FORMULA = ANIMATED.replace('surface = "flag"', 'surface = "formula"\n'
                                    'r = ["W * u", "H * v", "D * sin(K * u + phase)"]\n'
                                    'constants = { W = 2.0, H = 1.2, D = 0.1, K = 10.0, phase = "0.37 * frame" }')
ANIMATED_FLAG = ANIMATED.replace('cull = "none"', 'cull = "none"\nphase = "0.37 * frame"')


def _hooked() -> bool:
    """Whether the renderer runs formula kernels: the planner gives an animated formula the
    "compute" mode and the mesh cache asks runtime_shaders for its kernel."""
    from vkpipe import meshes
    from vkpipe.plan import Planner

    animated, still = Planner().plan(parse_scene(ANIMATED_FORMULA)), Planner().plan(_scene(
        FormulaSurface(FLAG, FLAG_CONSTANTS), 4, 4))
    return ([p.items[0].mesh.evaluation for p in (animated, still)] == ["compute", "host"]
            and hasattr(meshes, "runtime_shaders"))


def test_the_renderer_runs_formula_kernels():
    assert _hooked()


@pytest.fixture(scope="module")
def device(renderer):
    """The shared renderer's device (the validation layer on: conftest checks it said nothing)."""
    return renderer.device


# (expressions, constants, closed, grid, position tolerance, normal tolerance)
SURFACES = {
    "flag": (FLAG, {**FLAG_CONSTANTS, "phase": 1.3}, False, (40, 20), 5e-7, 2e-6),
    "sphere": (("cos(tau * u) * sin(pi * v)", "sin(tau * u) * sin(pi * v)", "cos(pi * v)"), {}, True,
               (24, 12), 5e-7, 1e-5),
    "sphere, v reversed": (("cos(tau * u) * sin(pi * (1 - v))", "sin(tau * u) * sin(pi * (1 - v))",
                            "cos(pi * (1 - v))"), {}, True, (24, 12), 5e-7, 1e-5),
    "torus": (("(R + a * cos(tau * v)) * cos(tau * u)", "(R + a * cos(tau * v)) * sin(tau * u)",
               "a * sin(tau * v)"), {"R": 1.0, "a": 0.35}, True, (32, 16), 1e-6, 2e-6),
    "cone (apex)": (("v * cos(tau * u)", "v * sin(tau * u)", "1 - v"), {}, False, (24, 8), 5e-7, 1e-5),
    "pinch": (("u - 0.5", "(v - 0.5) * (u - 0.5) ** 2", "0.3 * sin(pi * v) * u"), {}, False, (16, 16),
              5e-7, 1e-5),
}


@needs_compiler
@pytest.mark.parametrize("name", SURFACES)
def test_generated_kernel_equals_numpy(device, name):
    texts, constants, closed, (m, n), position_tol, normal_tol = SURFACES[name]
    shape = FormulaSurface(texts, constants, closed)
    device = _kernel_vertices(device, shape, m, n)
    expected = surfaces.tessellate(shape, m, n).interleaved()
    assert device.shape == expected.shape == ((m + 1) * (n + 1), 8)
    # float32 evaluation against float64: a few ulps of the coordinates' size, more for normals
    # at degenerate points (the device extrapolates from steps of 1e-3 into the square, numpy takes the exact limit).
    np.testing.assert_allclose(device[:, 0:3], expected[:, 0:3], rtol=0, atol=position_tol)
    np.testing.assert_allclose(device[:, 3:6], expected[:, 3:6], rtol=0, atol=normal_tol)
    np.testing.assert_allclose(np.linalg.norm(device[:, 3:6], axis=1), 1.0, atol=1e-6)
    np.testing.assert_array_equal(device[:, 6:8], expected[:, 6:8])


@needs_compiler
def test_the_flag_kernel_against_the_closed_form(device):
    """An independent reference: the flag's normal in closed form, [-K D cos(K u + phase), 0, W]."""
    W, H, D, K, phase = 2.0, 1.2, 0.1, 10.0, 2.1
    shape = FormulaSurface(FLAG, {"W": W, "H": H, "D": D, "K": K, "phase": phase})
    device = _kernel_vertices(device, shape, 50, 10)
    u, v = device[:, 6].astype(float), device[:, 7].astype(float)
    np.testing.assert_allclose(u.reshape(11, 51)[0], np.arange(51) / 50, atol=1e-7)
    normal = np.stack([-K * D * np.cos(K * u + phase), 0 * u, W + 0 * u], axis=1)
    normal /= np.linalg.norm(normal, axis=1)[:, None]
    np.testing.assert_allclose(device[:, 0:3], np.stack([W * u, H * v, D * np.sin(K * u + phase)], axis=1),
                               atol=5e-7)
    np.testing.assert_allclose(device[:, 3:6], normal, atol=2e-6)


# z = f(u, v) over the unit square: the normal is normalize([-f_u, -f_v, 1]), so the
# derivatives of every function and operator show in it. The kinks and jumps of min, max,
# abs, floor, ceil, // and % lie between grid points (at a grid point float32 and float64
# rounding could pick different sides).
HEIGHTS = [
    "sin(2 * u) * cos(3 * v)", "tan(0.5 + u - v)", "asin(0.8 * u - 0.4) + acos(0.3 + 0.5 * v)",
    "atan(3 * u - 1) + atan2(v + 0.2, u - 0.5)", "sqrt(1 + u * v) + exp(u - v) + log(1 + u + v)",
    "log(2 + u, 3) + abs(u - 0.37) + min(u, 0.7 * v + 0.013, 0.61) + max(u * u, v + 0.011)",
    "floor(3 * u + 0.02) * 0.1 + ceil(2 * v + 0.03) * 0.1 + (u + v + 0.011) // 0.3 * 0.05"
    " + (u + 2 * v + 0.013) % 0.7",
    "radians(20 * u) + degrees(0.01 * v) + (u - 0.5) ** 3 + (v + 0.5) ** -2 + (u + 0.5) ** 0.5",
    "(u + 0.5) ** (v + 0.5) + 2 ** u + (0.1 + v) ** k + -(-u) * -v / (1 + u)",
]


@needs_compiler
@pytest.mark.parametrize("height", HEIGHTS)
def test_every_function_and_its_derivative(device, height):
    shape = FormulaSurface(("u", "v", height), {"k": 1.5})
    m, n = 24, 20
    device = _kernel_vertices(device, shape, m, n)
    expected = surfaces.tessellate(shape, m, n).interleaved()
    z = expected[:, 2]
    np.testing.assert_allclose(device[:, 2], z, rtol=0, atol=2e-6 * (1 + np.abs(z).max()))
    np.testing.assert_allclose(device[:, 3:6], expected[:, 3:6], rtol=0, atol=2e-5)


def test_generated_source_reads_its_values_from_the_uniform_block():
    """The values are not in the source: an animated constant compiles nothing new."""
    variables = ("u", "v", "W", "H", "D", "K", "phase", "frame", "t")
    source = formula_glsl.kernel_source(FLAG, variables)
    assert formula_glsl.value_names(variables) == ("W", "H", "D", "K", "phase", "frame", "t")
    assert "formula.values[1][0]" in source        # phase: the fifth value
    a = FormulaSurface(FLAG, FLAG_CONSTANTS)
    b = FormulaSurface(FLAG, {**FLAG_CONSTANTS, "phase": 4.0, "K": 3.0})
    assert evaluation.formula_kernel_source(a) == evaluation.formula_kernel_source(b) == source
    words = evaluation.parameters(b, 200, 100)
    assert words.nbytes == evaluation.parameter_bytes(b) == 16 + 2 * 16
    assert words.view(np.uint32)[:4].tolist() == [200, 100, 201 * 101, 0]
    assert words[4:11].tolist() == pytest.approx([2.0, 1.2, 0.1, 3.0, 4.0, 0.0, 0.0])


def test_where_each_surface_is_evaluated():
    assert formula_glsl.LOCAL_SIZE == evaluation.LOCAL_SIZE
    flag, sphere = surfaces.make_surface("flag", {}), surfaces.make_surface("sphere", {})
    formula = FormulaSurface(FLAG, FLAG_CONSTANTS)
    assert [evaluation.evaluation_mode(flag, mode) for mode in evaluation.MODES] == list(evaluation.MODES)
    # A formula is evaluated by its kernel when its object is animated, else once by numpy.
    assert [evaluation.evaluation_mode(formula, mode, True) for mode in evaluation.MODES] == [
        "compute", "compute", "host"]
    assert [evaluation.evaluation_mode(formula, mode) for mode in evaluation.MODES] == ["host"] * 3
    assert [evaluation.evaluation_mode(sphere, mode) for mode in evaluation.MODES] == ["host"] * 3
    assert evaluation.formula_kernel_source(sphere) is None
    with pytest.raises(ValueError, match="no device evaluation"):
        evaluation.parameters(sphere, 4, 4)
    assert runtime_shaders.device_kernel(flag) == "flag.comp"


def test_numbers_float32_cannot_hold_stay_on_the_host():
    with pytest.raises(formula_glsl.Unsupported):
        formula_glsl.kernel_source(("u", "v", "1e39 * u * 1e-39"), ("u", "v"))
    assert evaluation.formula_kernel_source(FormulaSurface(("u", "v", "1e39 * u * 1e-39"))) is None


def _isolated_compiler(monkeypatch, tmp_path, *, compiler: bool):
    """A fresh disk cache and empty in-process caches; PATH without glslangValidator
    unless ``compiler``."""
    monkeypatch.setenv("VKPIPE_CACHE_DIR", str(tmp_path / "cache"))
    for cache in ("_modules", "_names", "_failed"):
        monkeypatch.setattr(runtime_shaders, cache, {})
    if compiler:
        monkeypatch.setenv("PATH", PATH)
    else:
        empty = tmp_path / "bin"
        empty.mkdir(parents=True)
        monkeypatch.setenv("PATH", str(empty))
        assert shutil.which(runtime_shaders.COMPILER) is None


def test_without_a_compiler_numpy_evaluates_the_animation(monkeypatch, tmp_path):
    from vkpipe.renderer import Renderer

    _isolated_compiler(monkeypatch, tmp_path, compiler=False)
    shape = FormulaSurface(FLAG, FLAG_CONSTANTS)
    assert runtime_shaders.device_kernel(shape) is None
    assert runtime_shaders.compile_glsl(evaluation.formula_kernel_source(shape), "comp") is None
    animation = parse_scene(ANIMATED_FORMULA)
    frames = [scene_at(animation, frame) for frame in range(3)]
    with Renderer(validation=True) as renderer, Renderer(validation=True, surface_evaluation="host") as host:
        for scene in frames:
            image = renderer.render(scene)
            assert np.array_equal(image, host.render(scene))
        assert all(mesh.evaluation is None for mesh in renderer.mesh_cache.meshes.values())
        assert not renderer.mesh_cache.kernels
    assert renderer.validation_messages == [] and host.validation_messages == []


@needs_compiler
def test_compiled_modules_are_cached_on_disk(monkeypatch, tmp_path):
    _isolated_compiler(monkeypatch, tmp_path, compiler=True)
    source = evaluation.formula_kernel_source(FormulaSurface(FLAG, FLAG_CONSTANTS))
    first = runtime_shaders.compile_glsl(source, "comp")
    assert first is not None and first[:4] == runtime_shaders.SPIRV_MAGIC
    cached = list(runtime_shaders.cache_dir().iterdir())
    assert len(cached) == 1 and cached[0].suffix == ".spv" and cached[0].read_bytes() == first
    assert not [p for p in cached[0].parent.iterdir() if p.name.endswith(".tmp")]
    # The second compile is a hit: it needs no compiler.
    _isolated_compiler(monkeypatch, tmp_path / "second", compiler=False)
    monkeypatch.setenv("VKPIPE_CACHE_DIR", str(tmp_path / "cache"))
    assert runtime_shaders.compile_glsl(source, "comp") == first
    name = runtime_shaders.compile_kernel(source)
    assert runtime_shaders.is_generated(name) and runtime_shaders.generated_spirv(name) == first
    # A damaged cache file is compiled again (with a compiler) and rewritten.
    cached[0].write_bytes(b"not SPIR-V")
    assert runtime_shaders.compile_glsl(source, "comp") is None          # no compiler now
    _isolated_compiler(monkeypatch, tmp_path / "third", compiler=True)
    monkeypatch.setenv("VKPIPE_CACHE_DIR", str(tmp_path / "cache"))
    assert runtime_shaders.compile_glsl(source, "comp") == first
    assert cached[0].read_bytes() == first


@needs_compiler
def test_a_source_the_compiler_refuses_is_not_retried(monkeypatch, tmp_path):
    _isolated_compiler(monkeypatch, tmp_path, compiler=True)
    with pytest.warns(RuntimeWarning, match="did not compile"):
        assert runtime_shaders.compile_glsl("#version 450\nvoid main() { undefined(); }\n", "comp") is None
    assert runtime_shaders.compile_glsl("#version 450\nvoid main() { undefined(); }\n", "comp") is None
    reason = runtime_shaders.failure("#version 450\nvoid main() { undefined(); }\n")
    assert reason is not None and "undefined" in reason
    assert not runtime_shaders.cache_dir().exists() or not list(runtime_shaders.cache_dir().iterdir())




@needs_compiler
@pytest.mark.parametrize("shading", ["phong", "gouraud"])
def test_device_and_host_draw_the_same_animation(shading):
    """The formula flag, frame by frame: generated kernel, numpy, and the built-in flag."""
    from vkpipe.renderer import Renderer

    material = f'cull = "none"\nmaterial = {{ shading = "{shading}" }}'
    formula = parse_scene(ANIMATED_FORMULA.replace('cull = "none"', material))
    builtin = parse_scene(ANIMATED_FLAG.replace('cull = "none"', material))
    renderers = [Renderer(validation=True), Renderer(validation=True, surface_evaluation="host")]
    try:
        for frame in range(4):
            scene = scene_at(formula, frame)
            stats: dict = {}
            device = renderers[0].render(scene, stats=stats)
            host = renderers[1].render(scene)
            reference = renderers[1].render(scene_at(builtin, frame))
            assert stats["objects"][0]["evaluated_on"] == "compute"
            for other in (host, reference):
                delta = np.abs(device.astype(int) - other.astype(int)).max(axis=-1)
                # float32 against float64 vertices: within one level everywhere.
                assert delta.max() <= 1, (frame, delta.max())
            assert device.std() > 10
        cache = renderers[0].mesh_cache
        assert sum(m.evaluation is not None for m in cache.meshes.values()) == 1   # one mesh, rewritten
        assert all(runtime_shaders.is_generated(name) for name in cache.kernels)
        assert renderers[0].recordings <= 3
        assert all(r.validation_messages == [] for r in renderers)
    finally:
        for r in renderers:
            r.close()


def test_a_still_formula_is_tessellated_by_numpy():
    """A formula its scene does not animate compiles nothing and draws numpy's vertices, also
    when the renderer drew an animated one at that object's place before: where a frame's
    vertices come from depends on its scene alone."""
    from vkpipe.renderer import Renderer

    shape = FormulaSurface(FLAG, FLAG_CONSTANTS)
    with Renderer(validation=True) as renderer, Renderer(validation=True) as after_animation:
        renderer.render(_scene(shape, 30, 10, translate=(-1.0, -0.6, 0.0)))
        (mesh,) = renderer.mesh_cache.meshes.values()
        assert mesh.evaluation is None and not renderer.mesh_cache.kernels
        after_animation.render(scene_at(parse_scene(ANIMATED_FORMULA), 1))
        stats: dict = {}
        image = after_animation.render(_scene(shape, 30, 10, translate=(-1.0, -0.6, 0.0)), stats=stats)
        assert stats["objects"][0]["evaluated_on"] == "host"
        assert np.array_equal(image, renderer.render(_scene(shape, 30, 10, translate=(-1.0, -0.6, 0.0))))
        vertices = mesh.vertices.array(np.float32, mesh.vertices.size // 4).reshape(-1, 8)
        np.testing.assert_array_equal(vertices, surfaces.tessellate(shape, 30, 10).interleaved())
    assert renderer.validation_messages == []
