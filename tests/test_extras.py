"""The `tools` extra: a render imports none of its packages nor vkpipe.tools, and a
tool that needs one and finds it missing stops at once with one line naming the extra."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from vkpipe.errors import SceneError

ROOT = Path(__file__).resolve().parent.parent
SCENE = ROOT / "examples" / "sphere.toml"
HINT = "pip install 'vkpipe[tools]'"
# Packages of the optional extras (tools, video, bench): none belongs in a render.
OPTIONAL = ("matplotlib", "flip_evaluator", "imageio_ffmpeg", "moderngl", "wgpu")

RENDER_TWICE = """
import json, sys
import vkpipe
from vkpipe.cli import main
from vkpipe.scene import with_overrides

with vkpipe.Renderer() as renderer:
    renderer.render(with_overrides(vkpipe.load_scene(sys.argv[1]), width=64, height=48))
assert main(["render", sys.argv[1], "-o", sys.argv[2], "--width", "64", "--height", "48"]) == 0
print(json.dumps(sorted(sys.modules)))
"""


def _python(code: str, *args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code, *args], cwd=cwd, capture_output=True,
                          text=True, timeout=120)


def test_a_render_imports_no_optional_package(tmp_path):
    for module in ("matplotlib", "flip_evaluator"):      # installed here, so an import would work
        __import__(module)
    result = _python(RENDER_TWICE, str(SCENE), str(tmp_path / "out.png"), cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    loaded = json.loads(result.stdout)
    assert "vkpipe.renderer" in loaded and (tmp_path / "out.png").is_file()
    assert [m for m in loaded if m.split(".")[0] in OPTIONAL] == []
    # The tools (accuracy sweep, studies) are loaded by `vkpipe bench` / `vkpipe study` only.
    assert [m for m in loaded if m == "vkpipe.tools" or m.startswith("vkpipe.tools.")] == []
    # Finding the shaders costs no importlib.resources (it imports tempfile; docs/performance.md).
    assert "importlib.resources" not in loaded


BLOCKED_CLI = ("import sys; sys.modules.update(dict.fromkeys(sys.argv[1].split(','))); "
               "from vkpipe.cli import main; sys.exit(main(sys.argv[2:]))")


@pytest.mark.parametrize("blocked, package, command", [
    ("matplotlib", "matplotlib", ["bench", str(SCENE), "--quick"]),
    ("flip_evaluator", "flip-evaluator", ["bench", str(SCENE), "--quick"]),
    ("matplotlib", "matplotlib", ["study", "zfight", "--quick"]),
], ids=["bench-matplotlib", "bench-flip", "study-matplotlib"])
def test_a_tool_without_its_extra_stops_before_any_work(tmp_path, blocked, package, command):
    out = tmp_path / "out"
    result = _python(BLOCKED_CLI, blocked, *command, "-o", str(out), cwd=tmp_path)
    assert result.returncode == 2, (result.returncode, result.stderr)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in result.stderr, result.stderr
    assert f"needs the {package} package" in lines[0] and HINT in lines[0], lines[0]
    assert not out.exists()


def test_the_tools_import_no_optional_package_until_a_chart_is_drawn(tmp_path):
    code = ("import json, sys; import vkpipe.tools.accuracy, vkpipe.tools.studies; "
            "print(json.dumps(sorted(sys.modules)))")
    result = _python(code, cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    loaded = json.loads(result.stdout)
    assert [m for m in loaded if m.split(".")[0] in OPTIONAL] == []


def test_charts_without_matplotlib_name_the_extra(monkeypatch, tmp_path):
    from vkpipe.tools import accuracy, study_common

    monkeypatch.setitem(sys.modules, "matplotlib", None)       # import now raises ImportError
    with pytest.raises(SceneError, match=r"vkpipe bench \(charts\) needs the matplotlib package") as error:
        accuracy.write_chart([], tmp_path / "chart.png")
    assert HINT in str(error.value)
    with pytest.raises(SceneError, match=r"vkpipe study \(charts\) needs the matplotlib package"):
        study_common.pyplot()
    assert not (tmp_path / "chart.png").exists()


def test_the_tool_packages_are_in_the_tools_extra_only():
    import tomllib

    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    core = " ".join(project["dependencies"]).lower()
    extras = project["optional-dependencies"]
    for package in ("matplotlib", "flip-evaluator"):
        assert package not in core
        assert any(r.lower().startswith(package) for r in extras["tools"]), package
    # `make test` installs .[test]: the suite charts, computes FLIP and reads mesh files.
    assert any(r.startswith("vkpipe[") and {"tools", "mesh"} <= set(r[7:-1].split(","))
               for r in extras["test"]), extras["test"]
    assert "trimesh" not in core and any(r.startswith("trimesh") for r in extras["mesh"])
    # An ordinary render shows progress with tqdm: it stays a core dependency.
    assert "tqdm" in core
