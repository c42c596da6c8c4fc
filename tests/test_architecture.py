"""The package's shape, read from its source: import layers, no cycles, module sizes.

These are the rules of docs/architecture.md, checked statically (ast), so a
change that breaks a layer fails here with the offending import named.
"""
from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "vkpipe"
MAX_MODULE_LINES = 500
MAX_RENDERER_LINES = 300
# What vkpipe.vk, the thin Vulkan layer, may import from the rest of the package.
VK_MAY_IMPORT = {"vkpipe.errors"}
# Imported only by the tools (charts, clusters, meshes from files), never by a plain render.
HEAVY = ("matplotlib", "dask", "distributed", "trimesh", "OpenEXR", "vkpipe.tools")


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def modules() -> dict[str, Path]:
    return {module_name(path): path for path in sorted(PACKAGE.rglob("*.py"))}


def imports(name: str, path: Path, known: set[str]) -> set[str]:
    """The vkpipe modules `name` imports, at any depth of its code: a lazy import
    inside a function, or one under `if TYPE_CHECKING:` for annotations only, is
    still a dependency (a cycle through a type is a cycle of the design)."""
    tree = ast.parse(path.read_text(), str(path))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()

    def resolve(target: str) -> None:
        # The longest known module prefix: `from .vk.memory import Buffer` -> vkpipe.vk.memory.
        while target and target not in known:
            target = target.rpartition(".")[0]
        if target and target != "vkpipe":
            found.add(target)

    def visit(node: ast.AST) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.Import):
                for alias in child.names:
                    if alias.name.startswith("vkpipe"):
                        resolve(alias.name)
            elif isinstance(child, ast.ImportFrom):
                if child.level:
                    base = package.split(".")
                    base = base[:len(base) - child.level + 1]
                    stem = ".".join(base + ([child.module] if child.module else []))
                else:
                    stem = child.module or ""
                if not stem.startswith("vkpipe"):
                    continue
                for alias in child.names:
                    # `from . import clusters` names a module; `from .scene import Scene` does not.
                    candidate = f"{stem}.{alias.name}"
                    resolve(candidate if candidate in known else stem)
            visit(child)

    visit(tree)
    found.discard(name)
    return found


def import_graph() -> dict[str, set[str]]:
    found = modules()
    known = set(found)
    return {name: imports(name, path, known) for name, path in found.items()}


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    components: list[list[str]] = []

    def connect(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for target in sorted(graph.get(node, ())):
            if target not in index:
                connect(target)
                low[node] = min(low[node], low[target])
            elif target in on_stack:
                low[node] = min(low[node], index[target])
        if low[node] == index[node]:
            component = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.append(member)
                if member == node:
                    break
            if len(component) > 1:
                components.append(sorted(component))

    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10_000))
    for node in sorted(graph):
        if node not in index:
            connect(node)
    return components


def test_the_graph_reader_sees_known_edges():
    # A check of the checker: edges that must exist today, of each import form.
    graph = import_graph()
    assert "vkpipe.errors" in graph["vkpipe.scene"]          # from .errors import SceneError
    assert "vkpipe.vk.memory" in graph["vkpipe.vk"]           # from .memory import ...
    assert "vkpipe.scene" in graph["vkpipe.cli"]


def test_the_cycle_finder_finds_a_cycle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_cycle_inside_the_package():
    found = cycles(import_graph())
    assert not found, "import cycles: " + "; ".join(" <-> ".join(c) for c in found)


def test_the_vulkan_layer_imports_nothing_above_it():
    graph = import_graph()
    upward = {(name, target) for name, targets in graph.items() if name.startswith("vkpipe.vk")
              for target in targets if not target.startswith("vkpipe.vk") and target not in VK_MAY_IMPORT}
    assert not upward, f"vkpipe.vk imports upward: {sorted(upward)}"


@pytest.mark.parametrize("name", sorted(modules()))
def test_module_size(name):
    path = modules()[name]
    lines = len(path.read_text().splitlines())
    limit = MAX_RENDERER_LINES if name == "vkpipe.renderer" else MAX_MODULE_LINES
    assert lines <= limit, f"{path.relative_to(PACKAGE.parent)} has {lines} lines (at most {limit})"


def test_a_plain_render_imports_no_heavy_library(tmp_path):
    scene = Path(__file__).resolve().parent.parent / "examples" / "sphere.toml"
    code = (
        "import sys, vkpipe\n"
        f"scene = vkpipe.load_scene({str(scene)!r})\n"
        "with vkpipe.Renderer() as renderer:\n"
        "    renderer.render(scene)\n"
        f"heavy = sorted(m for m in sys.modules if m.split('.')[0] in {HEAVY!r} or m.startswith('vkpipe.tools'))\n"
        "print(','.join(heavy))\n")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "", f"a plain render imported {result.stdout.strip()}"


# -- docs/architecture.md: its layers table and its examples are true ----------

DOC = PACKAGE.parent / "docs" / "architecture.md"


def documented_layers() -> list[tuple[str, list[str]]]:
    """(layer, module patterns) from the table between <!-- layers --> markers, bottom up."""
    text = DOC.read_text()
    table = text.split("<!-- layers -->", 1)[1].split("<!-- /layers -->", 1)[0]
    layers = []
    for line in table.strip().splitlines()[2:]:
        layer, modules_cell = (cell.strip() for cell in line.strip().strip("|").split("|"))
        patterns = [p.strip().replace("\\", "") for p in modules_cell.split(",")]
        layers.append((layer, ["vkpipe" if p == "vkpipe" else f"vkpipe.{p}" for p in patterns]))
    return layers


def layer_of(graph: dict[str, set[str]]) -> dict[str, int]:
    placed: dict[str, int] = {}
    for level, (_, patterns) in enumerate(documented_layers()):
        for name in graph:
            for pattern in patterns:
                if name == pattern or (pattern.endswith(".*") and name.startswith(pattern[:-1])):
                    assert name not in placed, f"{name} is in two layers of docs/architecture.md"
                    placed[name] = level
    return placed


def test_every_module_has_a_documented_layer():
    graph = import_graph()
    placed = layer_of(graph)
    missing = sorted(set(graph) - set(placed))
    assert not missing, f"modules not in the layers table of docs/architecture.md: {missing}"


def test_no_import_points_to_a_higher_layer():
    graph = import_graph()
    placed = layer_of(graph)
    names = [layer for layer, _ in documented_layers()]
    upward = [f"{name} ({names[placed[name]]}) -> {target} ({names[placed[target]]})"
              for name, targets in sorted(graph.items()) for target in sorted(targets)
              if placed.get(target, -1) > placed.get(name, len(names))]
    assert not upward, "imports against docs/architecture.md's layers: " + "; ".join(upward)


def test_the_layer_check_catches_an_upward_import(monkeypatch):
    # A check of the check: the reference reading the tessellation would break its independence.
    graph = import_graph()
    graph["vkpipe.reference.raycast"] = graph["vkpipe.reference.raycast"] | {"vkpipe.tessellation"}
    placed = layer_of(graph)
    assert placed["vkpipe.tessellation"] > placed["vkpipe.reference.raycast"]


def documented_example(name: str) -> str:
    text = DOC.read_text()
    block = text.split(f"<!-- example: {name} -->", 1)[1]
    return block.split("```python\n", 1)[1].split("```", 1)[0]


@pytest.fixture
def ellipsoid(tmp_path):
    """The surface of docs/architecture.md, as a user would add it: its one file, imported."""
    import importlib.util

    from vkpipe import shapes

    path = tmp_path / "ellipsoid.py"
    path.write_text(documented_example("ellipsoid"))
    spec = importlib.util.spec_from_file_location("docs_ellipsoid", path)
    module = importlib.util.module_from_spec(spec)
    try:
        spec.loader.exec_module(module)
        yield module.Ellipsoid
    finally:
        shapes.unregister("ellipsoid")


def _ellipsoid_scene(tessellation, size=160, **params):
    from vkpipe.scene import scene_from_dict

    return scene_from_dict({
        "image": {"width": size, "height": size},
        "camera": {"eye": [0.0, 0.0, 4.0], "lookat": [0.0, 0.0, 0.0], "fov": 40.0},
        "light": [{"position": [3.0, 4.0, 5.0]}],
        "object": [{"surface": "ellipsoid", "tessellation": tessellation, **params,
                    "rotate": {"axis": [1.0, 1.0, 0.0], "angle": 35.0},
                    "material": {"kd": [0.8, 0.3, 0.2], "ks": [0.5, 0.5, 0.5], "shininess": 50.0}}]})


def test_the_documented_surface_renders_as_its_exact_reference(ellipsoid, renderer):
    from vkpipe.compare import compare_with_reference
    from vkpipe.reference.render import trace_scene
    from vkpipe.scene import SceneError, scene_from_dict

    scene = _ellipsoid_scene([192, 96], a=1.2, c=0.5)
    assert scene.objects[0].shape == ellipsoid(a=1.2, b=0.7, c=0.5) and scene.objects[0].cull == "back"
    reference = trace_scene(scene)
    mask = reference.coverage > 0.5
    result = compare_with_reference(renderer.render(scene), reference.image, mask, background=(0, 0, 0))
    assert result["n_compared"] > 5_000, result
    # The tolerances of tests/test_render_reference.py.
    assert result["mean_abs_error"] <= 1 / 255 and result["iou"] >= 0.995, result
    # The same measure must fail a visibly faceted ellipsoid, or it proves nothing.
    coarse = compare_with_reference(renderer.render(_ellipsoid_scene([8, 4], a=1.2, c=0.5)),
                                    reference.image, mask, background=(0, 0, 0))
    assert coarse["iou"] < 0.995 and coarse["mean_abs_error"] > 1 / 255, coarse
    # The documented error for a bad parameter.
    with pytest.raises(SceneError, match=r"object\[0\]\.b must be > 0, got -1"):
        scene_from_dict({"object": [{"surface": "ellipsoid", "b": -1}]})
    with pytest.raises(SceneError, match="ellipsoid"):
        _ellipsoid_scene([4, 4], radius=1.0)


def test_the_documented_pass_draws_its_mode(renderer):
    from vkpipe import transparency
    from vkpipe.scene import SceneError, scene_from_dict

    def scene(mode, objects):
        return scene_from_dict({
            "image": {"width": 96, "height": 96, "transparency": mode},
            "camera": {"eye": [0.0, 0.0, 5.0], "lookat": [0.0, 0.0, 0.0]},
            "object": objects})

    backdrop = {"surface": "plane", "width": 8.0, "height": 8.0, "tessellation": [1, 1],
                "rotate": {"axis": [1.0, 0.0, 0.0], "angle": 90.0}, "translate": [0.0, 0.0, -2.0]}
    glass = {"surface": "sphere", "tessellation": [32, 16], "translate": [0.0, 0.0, 1.0],
             "material": {"kd": [0.2, 0.4, 0.9], "opacity": 0.5}}
    exec(compile(documented_example("additive"), "docs/architecture.md", "exec"), {})
    try:
        opaque = renderer.render(scene("additive", [backdrop])).astype(int)
        image = renderer.render(scene("additive", [backdrop, glass])).astype(int)
        sorted_image = renderer.render(scene("sorted", [backdrop, glass])).astype(int)
    finally:
        transparency.unregister("additive")
    # Adding can only brighten; blending over ("sorted") darkens somewhere.
    assert (opaque > 0).all(axis=2).mean() > 0.9
    assert (image >= opaque).all() and (image > opaque).any(axis=2).mean() > 0.1
    assert (sorted_image < opaque).any()
    with pytest.raises(SceneError, match="transparency"):
        scene("additive", [backdrop])
