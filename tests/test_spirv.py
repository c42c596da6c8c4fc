"""The committed SPIR-V must be exactly what the GLSL sources compile to."""
from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

from vkpipe.errors import DeviceError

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


# -- where the shaders are read from (vkpipe.shaders) ---------------------------------------------

def test_the_checkout_reads_its_own_spirv(monkeypatch):
    import vkpipe
    from vkpipe import shaders

    monkeypatch.delenv("VKPIPE_SPIRV_DIR", raising=False)
    if Path(vkpipe.__file__).resolve().parent.parent == ROOT:       # the compat editable install
        assert Path(shaders.spirv_dir()).resolve() == ROOT / "spirv"
    else:                                                           # an installed wheel
        assert Path(shaders.spirv_dir()).resolve() == Path(vkpipe.__file__).resolve().parent / "spirv"
    for _, _, committed in BUILDS:
        name = committed.relative_to(ROOT / "spirv").as_posix()[:-len(".spv")]
        assert shaders.read_spirv(name) == committed.read_bytes(), name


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
