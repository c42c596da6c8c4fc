"""A wheel built from the checkout's files works once installed.

The wheel is built from a copy of the files git would commit (so no build
output or stray file of the checkout gets in), installed into a new virtual
environment that cannot see the checkout, and the installed ``vkpipe``
command renders every example from an unrelated working directory; each PNG
must be byte-identical to the checkout's render of the same scene.

It runs offline and reuses what is installed: the wheel is built without
build isolation (the venv's setuptools, ``.[test]``), and the new
environment gets the very distributions of the checkout's venv that the
wheel's own ``Requires-Dist`` names (followed through their requirements),
linked in file by file from their RECORD. So a dependency the wheel forgets
to declare is missing there, and the versions are those the checkout
renders with. pip then installs the wheel with ``--no-index``: it fails if a
declared requirement is not satisfied.
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from importlib import metadata
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = sorted((ROOT / "examples").glob("*.toml"))
SPIRV = sorted(p.relative_to(ROOT / "spirv").as_posix() for p in (ROOT / "spirv").rglob("*.spv"))

pytestmark = pytest.mark.skipif(not (ROOT / ".git").exists(), reason="needs a git checkout")


def _clean_env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items()
           if k not in ("PYTHONPATH", "PYTHONHOME", "PYTHONSTARTUP", "VKPIPE_SPIRV_DIR",
                        "VKPIPE_DEBUG", "VIRTUAL_ENV", "PYTHONSAFEPATH")}
    env["PYTHONNOUSERSITE"] = "1"
    env.update(extra)
    return env


def _pip_env() -> dict[str, str]:
    """No pip configuration of this machine (extra indexes, find-links, constraints)."""
    env = {k: v for k, v in _clean_env().items() if not k.startswith("PIP_")}
    env.update(PIP_CONFIG_FILE=os.devnull, PIP_DISABLE_PIP_VERSION_CHECK="1", PIP_NO_INPUT="1")
    return env


def _run(args: list, *, cwd: Path, env: dict | None = None, timeout: float = 300) -> str:
    result = subprocess.run([str(a) for a in args], cwd=cwd, env=env or _clean_env(),
                            capture_output=True, text=True, timeout=timeout)
    assert result.returncode == 0, (args, result.returncode, result.stdout[-2000:], result.stderr[-4000:])
    return result.stdout


def _source_tree(target: Path) -> Path:
    """The files of a clean clone after committing: tracked and untracked-but-not-ignored
    files as they are in the working tree (a tracked file deleted there is left out)."""
    listed = subprocess.run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
                            cwd=ROOT, capture_output=True, check=True).stdout.split(b"\0")
    for name in filter(None, (n.decode() for n in listed)):
        source = ROOT / name
        if source.is_file():
            (target / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(source, target / name)
    return target


def _requirements(dist: metadata.Distribution, extras: frozenset[str]) -> list:
    from packaging.requirements import Requirement

    found = []
    for line in dist.requires or ():
        requirement = Requirement(line)
        if requirement.marker is None or any(
                requirement.marker.evaluate({"extra": extra}) for extra in (extras or {""})):
            found.append(requirement)
    return found


def _dependency_closure(wheel_metadata: metadata.Distribution,
                        extras: frozenset[str] = frozenset()) -> list[metadata.Distribution]:
    """The installed distributions that the wheel's core requirements (and those of
    ``extras``) need, transitively."""
    from packaging.utils import canonicalize_name

    wanted = list(_requirements(wheel_metadata, extras))
    seen: dict[str, metadata.Distribution] = {}
    while wanted:
        requirement = wanted.pop()
        name = canonicalize_name(requirement.name)
        if name in seen:
            continue
        try:
            dist = metadata.distribution(requirement.name)
        except metadata.PackageNotFoundError:
            pytest.fail(f"the wheel requires {requirement}, which the checkout's venv lacks")
        assert requirement.specifier.contains(dist.version, prereleases=True), (requirement, dist.version)
        seen[name] = dist
        wanted += _requirements(dist, frozenset(requirement.extras))
    return list(seen.values())


def _link_distribution(dist: metadata.Distribution, site_packages: Path) -> None:
    base = Path(dist.locate_file(""))
    for entry in dist.files or ():
        if entry.parts[0] == "..":          # console scripts in bin/: not needed to import
            continue
        source, target = base / entry, site_packages / entry
        if not source.is_file():
            continue
        target.parent.mkdir(parents=True, exist_ok=True)
        if target.exists():                 # (a distribution two extras share)
            continue
        try:
            os.link(source, target)
        except OSError:
            shutil.copy2(source, target)


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    source = _source_tree(tmp_path_factory.mktemp("source"))
    out = tmp_path_factory.mktemp("dist")
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--no-index",
          "-q", "-w", out, source], cwd=out, env=_pip_env())
    (built,) = out.glob("vkpipe-*.whl")
    return built


@pytest.fixture(scope="module")
def installed(wheel, tmp_path_factory) -> Path:
    """A new venv with the wheel and its dependencies; returns its bin/ folder."""
    venv = tmp_path_factory.mktemp("venv")
    _run([sys.executable, "-m", "venv", "--without-pip", "--clear", venv], cwd=venv)
    python = venv / "bin" / "python"
    site_packages = Path(_run([python, "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
                              cwd=venv).strip())
    for dist in _dependency_closure(metadata.PathDistribution(_wheel_metadata(wheel, venv))):
        _link_distribution(dist, site_packages)
    _run([sys.executable, "-m", "pip", "--python", python, "install", "--no-index", "-q", wheel],
         cwd=venv, env=_pip_env())
    return venv / "bin"


def _wheel_metadata(wheel: Path, scratch: Path) -> Path:
    folder = scratch / "wheel-metadata" / "vkpipe.dist-info"
    folder.mkdir(parents=True)
    with zipfile.ZipFile(wheel) as archive:
        (name,) = [n for n in archive.namelist() if n.endswith(".dist-info/METADATA")]
        (folder / "METADATA").write_bytes(archive.read(name))
    return folder


def test_the_wheel_holds_every_spirv_file_byte_for_byte(wheel):
    assert len(SPIRV) >= 10 and any(name.startswith("textured/") for name in SPIRV)
    with zipfile.ZipFile(wheel) as archive:
        shipped = {n[len("vkpipe/spirv/"):]: archive.read(n) for n in archive.namelist()
                   if n.startswith("vkpipe/spirv/")}
        assert not [n for n in archive.namelist() if n.startswith(("spirv/", "shaders_glsl/", "tests/"))]
    assert sorted(shipped) == SPIRV
    for name in SPIRV:
        assert shipped[name] == (ROOT / "spirv" / name).read_bytes(), name


def test_the_installed_package_cannot_see_the_checkout(installed, tmp_path):
    report = json.loads(_run([installed / "python", "-c", (
        "import json, sys, vkpipe, vkpipe.shaders as s; "
        "print(json.dumps({'file': vkpipe.__file__, 'path': sys.path, 'spirv': str(s.spirv_dir())}))")],
        cwd=tmp_path))
    venv = installed.parent.resolve()
    assert Path(report["file"]).resolve().is_relative_to(venv)
    assert Path(report["spirv"]).resolve().is_relative_to(venv)
    assert Path(report["spirv"]).name == "spirv" and Path(report["spirv"]).parent.name == "vkpipe"
    leaks = [p for p in report["path"] if p and Path(p).resolve().is_relative_to(ROOT)]
    assert not leaks, leaks
    # The tools' extra is not installed with the core wheel.
    _run([installed / "python", "-c", "import importlib.util as u; "
          "assert u.find_spec('matplotlib') is None and u.find_spec('flip_evaluator') is None"],
         cwd=tmp_path)


def _add_extra(installed: Path, wheel: Path, extra: str, scratch: Path) -> None:
    """Install an extra's requirements into the wheel's venv, as pip would, from the
    checkout's own distributions."""
    scratch.mkdir(parents=True, exist_ok=True)
    site_packages = Path(_run([installed / "python", "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
                              cwd=scratch).strip())
    for dist in _dependency_closure(metadata.PathDistribution(_wheel_metadata(wheel, scratch)), frozenset({extra})):
        _link_distribution(dist, site_packages)


def test_the_installed_command_renders_every_example_like_the_checkout(wheel, installed, tmp_path):
    assert len(EXAMPLES) >= 4
    ours, theirs = tmp_path / "checkout", tmp_path / "installed"
    ours.mkdir()
    theirs.mkdir()
    # A mesh file needs the mesh extra: without it, one line saying how to get it, exit 2.
    meshes = [scene for scene in EXAMPLES if 'surface = "mesh"' in scene.read_text()]
    assert meshes
    missing = subprocess.run([installed / "vkpipe", "render", meshes[0], "-o", theirs / "no.png"], cwd=theirs,
                             env=_clean_env(), capture_output=True, text=True)
    assert missing.returncode == 2 and "pip install 'vkpipe[mesh]'" in missing.stderr, missing.stderr
    assert len(missing.stderr.strip().splitlines()) == 1 and not (theirs / "no.png").exists()
    _add_extra(installed, wheel, "mesh", tmp_path / "extra")
    for scene in EXAMPLES:
        _run([sys.executable, "-m", "vkpipe", "render", scene, "-o", ours / f"{scene.stem}.png"],
             cwd=ours, env=_clean_env(VKPIPE_VALIDATION="1"))
        _run([installed / "vkpipe", "render", scene, "-o", theirs / f"{scene.stem}.png"],
             cwd=theirs, env=_clean_env(VKPIPE_VALIDATION="1"))
    for scene in EXAMPLES:
        expected = (ours / f"{scene.stem}.png").read_bytes()
        assert expected[:8] == b"\x89PNG\r\n\x1a\n"
        assert (theirs / f"{scene.stem}.png").read_bytes() == expected, scene.name


def test_the_wheel_ships_the_tools_and_they_name_their_extra(wheel, installed, tmp_path):
    tools = sorted(p.name for p in (ROOT / "vkpipe" / "tools").glob("*.py"))
    with zipfile.ZipFile(wheel) as archive:
        shipped = sorted(n[len("vkpipe/tools/"):] for n in archive.namelist()
                         if n.startswith("vkpipe/tools/") and n.endswith(".py"))
    assert "accuracy.py" in tools and "studies.py" in tools and shipped == tools
    # Without the tools extra: one line naming it, exit 2, nothing written.
    for command in (["study", "zfight", "--quick"], ["bench", str(EXAMPLES[0]), "--quick"]):
        result = subprocess.run([str(installed / "vkpipe"), *command, "-o", str(tmp_path / "out")],
                                cwd=tmp_path, env=_clean_env(), capture_output=True, text=True, timeout=120)
        assert result.returncode == 2, (command, result.stderr)
        assert "needs the matplotlib package" in result.stderr and "vkpipe[tools]" in result.stderr
        assert len(result.stderr.strip().splitlines()) == 1, result.stderr
    assert not (tmp_path / "out").exists()
