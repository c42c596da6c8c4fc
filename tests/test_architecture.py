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
