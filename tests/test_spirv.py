"""The committed SPIR-V must be exactly what the GLSL sources compile to."""
from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SOURCES = sorted(p for p in (ROOT / "shaders_glsl").iterdir() if p.suffix in (".vert", ".frag", ".comp"))
# The Makefile's rule: a source that mentions TEXTURED or includes texture.glsl
# also compiles with -DTEXTURED into spirv/textured/.
TEXTURED = [p for p in SOURCES if re.search(r"TEXTURED|texture\.glsl", p.read_text())]
BUILDS = [(p, (), ROOT / "spirv" / f"{p.name}.spv") for p in SOURCES] + \
         [(p, ("-DTEXTURED",), ROOT / "spirv" / "textured" / f"{p.name}.spv") for p in TEXTURED]


def test_every_shader_has_committed_spirv():
    assert SOURCES and TEXTURED, "no shader sources found"
    missing = [str(out.relative_to(ROOT)) for _, _, out in BUILDS if not out.is_file()]
    assert not missing, f"run `make spirv` and commit: {missing}"


@pytest.mark.parametrize("source, flags, committed", BUILDS,
                         ids=[str(out.relative_to(ROOT / "spirv")) for _, _, out in BUILDS])
def test_committed_spirv_is_not_stale(tmp_path, source, flags, committed):
    compiler = shutil.which("glslangValidator")
    assert compiler, "glslangValidator not found (apt-get install glslang-tools; `make test` does it)"
    out = tmp_path / committed.name
    # Same flags as the Makefile's spirv targets.
    subprocess.run([compiler, "-V", "--target-env", "vulkan1.3", *flags, "-o", str(out), str(source)],
                   check=True, capture_output=True)
    assert out.read_bytes() == committed.read_bytes(), f"{committed.relative_to(ROOT)} is stale: run `make spirv`"
