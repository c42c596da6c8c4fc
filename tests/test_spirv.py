"""The committed SPIR-V must be exactly what the GLSL sources compile to."""
from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from vkpipe.errors import DeviceError
from vkpipe.shaders import spirv_targets

ROOT = Path(__file__).resolve().parent.parent
# The build list `make spirv` reads (python -m vkpipe.shaders): every shading model's stages,
# their -DTEXTURED variants, the composite pass and the compute kernels.
TARGETS = spirv_targets()
SOURCES = sorted(p for p in (ROOT / "shaders_glsl").iterdir() if p.suffix in (".vert", ".frag", ".comp"))


def test_every_target_has_committed_spirv():
    assert TARGETS and any(target.defines for target in TARGETS), "no shader targets"
    missing = [target.output for target in TARGETS if not (ROOT / target.source).is_file()]
    assert not missing, f"targets without a GLSL source: {missing}"
    missing = [target.output for target in TARGETS if not (ROOT / target.output).is_file()]
    assert not missing, f"run `make spirv` and commit: {missing}"


def test_every_shader_source_is_built_and_every_spirv_is_a_target():
    built = {ROOT / target.source for target in TARGETS}
    assert [p.name for p in SOURCES if p not in built] == []
    outputs = {ROOT / target.output for target in TARGETS}
    stray = [str(p.relative_to(ROOT)) for p in sorted((ROOT / "spirv").rglob("*.spv")) if p not in outputs]
    assert stray == [], f"committed SPIR-V that nothing builds: {stray}"


def test_the_makefile_prints_the_same_list():
    lines = subprocess.run([sys.executable, "-m", "vkpipe.shaders"], cwd=ROOT, check=True,
                           capture_output=True, text=True).stdout.splitlines()
    assert lines == [" ".join([t.source, t.output, *t.flags]) for t in TARGETS]
    assert [line.split()[2:] for line in lines[:1]] == [["-V", "--target-env", "vulkan1.3"]]
    assert "-m vkpipe.shaders" in (ROOT / "Makefile").read_text()


@pytest.mark.parametrize("target", TARGETS, ids=[target.name for target in TARGETS])
def test_committed_spirv_is_not_stale(tmp_path, target):
    compiler = shutil.which("glslangValidator")
    assert compiler, "glslangValidator not found (apt-get install glslang-tools; `make test` does it)"
    out = tmp_path / Path(target.output).name
    command = target.command(compiler)          # the Makefile's flags
    command[command.index("-o") + 1] = str(out)
    subprocess.run(command, cwd=ROOT, check=True, capture_output=True)
    committed = ROOT / target.output
    assert out.read_bytes() == committed.read_bytes(), f"{target.output} is stale: run `make spirv`"


# -- where the shaders are read from (vkpipe.shaders) ---------------------------------------------

def test_the_checkout_reads_its_own_spirv(monkeypatch):
    import vkpipe
    from vkpipe import shaders

    monkeypatch.delenv("VKPIPE_SPIRV_DIR", raising=False)
    if Path(vkpipe.__file__).resolve().parent.parent == ROOT:       # the compat editable install
        assert Path(shaders.spirv_dir()).resolve() == ROOT / "spirv"
    else:                                                           # an installed wheel
        assert Path(shaders.spirv_dir()).resolve() == Path(vkpipe.__file__).resolve().parent / "spirv"
    for target in TARGETS:
        assert shaders.read_spirv(target.name) == (ROOT / target.output).read_bytes(), target.name


def test_vkpipe_spirv_dir_overrides(monkeypatch, tmp_path):
    from vkpipe import shaders
    from vkpipe.renderer import Renderer, spirv_dir

    (tmp_path / "textured").mkdir()
    (tmp_path / "textured" / "phong.frag.spv").write_bytes(b"\x03\x02\x23\x07 override")
    monkeypatch.setenv("VKPIPE_SPIRV_DIR", str(tmp_path))
    assert Path(spirv_dir()) == tmp_path
    assert Renderer._read_spirv("textured/phong.frag") == b"\x03\x02\x23\x07 override"
    with pytest.raises(DeviceError) as error:
        shaders.read_spirv("phong.frag")
    assert str(error.value) == (f"missing SPIR-V {tmp_path / 'phong.frag.spv'} (VKPIPE_SPIRV_DIR is "
                                "set: point it at a folder of compiled shaders, or unset it)")


def test_a_missing_shader_in_the_checkout_says_make_spirv(monkeypatch):
    import vkpipe
    from vkpipe import shaders

    if Path(vkpipe.__file__).resolve().parent.parent != ROOT:
        pytest.skip("vkpipe is imported from an install, not from this checkout")
    monkeypatch.delenv("VKPIPE_SPIRV_DIR", raising=False)
    with pytest.raises(DeviceError, match=r"spirv/nothing\.frag\.spv \(in a source "
                                                  r"checkout: run `make spirv`\)$"):
        shaders.read_spirv("nothing.frag")


def test_an_install_without_its_spirv_says_reinstall(monkeypatch, tmp_path):
    """A site-packages whose vkpipe/ has no spirv/ (what a wheel without package data was)."""
    from vkpipe import shaders

    package = tmp_path / "site-packages" / "vkpipe"
    package.mkdir(parents=True)
    (tmp_path / "site-packages" / "spirv").mkdir()     # the old, wrong guess must not be used
    monkeypatch.delenv("VKPIPE_SPIRV_DIR", raising=False)
    monkeypatch.setattr(shaders, "_PACKAGE", package)
    monkeypatch.setattr(shaders, "_CHECKOUT", package.parent)
    with pytest.raises(DeviceError) as error:
        shaders.read_spirv("surface.vert")
    assert str(error.value) == (f"missing SPIR-V {package / 'spirv' / 'surface.vert.spv'} (the installed "
                                "vkpipe is incomplete: pip install --force-reinstall vkpipe)")
    assert "make" not in str(error.value)


def test_the_light_limit_is_the_shaders_light_array():
    from vkpipe.scene import MAX_LIGHTS

    declared = re.search(r"^#define MAX_LIGHTS (\d+)$", (ROOT / "shaders_glsl" / "common.glsl").read_text(), re.M)
    assert declared and int(declared.group(1)) == MAX_LIGHTS
