"""The committed SPIR-V must be exactly what the GLSL sources compile to."""
from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SOURCES = sorted(p for p in (ROOT / "shaders_glsl").iterdir() if p.suffix in (".vert", ".frag", ".comp"))


def test_every_shader_has_committed_spirv():
    assert SOURCES, "no shader sources found"
    missing = [s.name for s in SOURCES if not (ROOT / "spirv" / f"{s.name}.spv").is_file()]
    assert not missing, f"run `make spirv` and commit: {missing}"


@pytest.mark.parametrize("source", SOURCES, ids=lambda p: p.name)
def test_committed_spirv_is_not_stale(tmp_path, source):
    compiler = shutil.which("glslangValidator")
    assert compiler, "glslangValidator not found (apt-get install glslang-tools; `make test` does it)"
    out = tmp_path / f"{source.name}.spv"
    # Same flags as the Makefile's spirv target.
    subprocess.run([compiler, "-V", "--target-env", "vulkan1.3", "-o", str(out), str(source)],
                   check=True, capture_output=True)
    committed = (ROOT / "spirv" / f"{source.name}.spv").read_bytes()
    assert out.read_bytes() == committed, f"spirv/{source.name}.spv is stale: run `make spirv`"
