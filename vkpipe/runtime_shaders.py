"""Shaders compiled while vkpipe runs: the kernels generated for formula surfaces.

``device_kernel(surface)`` names the compute kernel that writes a surface's vertices:
a built-in one (``Surface.device_kernel``, shipped in ``spirv/``), or the kernel
vkpipe/formula_glsl.py generates for a formula, compiled here to SPIR-V by
``glslangValidator`` (with the flags of ``make spirv``) and registered under
``generated/<sha256>.comp``, the name vkpipe/pipelines.py loads it by. None means no
kernel: numpy evaluates the surface. That happens when the formula cannot be compiled:
no ``glslangValidator`` on PATH and no compiled module in the cache, so an installed
wheel never needs a compiler (it only draws animated formulas on the host).

The compiled modules are cached on disk by the SHA-256 of (flags, stage, source), in
``shaders/`` of vkpipe's per-user cache folder (``$VKPIPE_CACHE_DIR``, else
``$XDG_CACHE_HOME/vkpipe``, else ``~/.cache/vkpipe``: where the pipeline cache lives),
written atomically (vkpipe.imageio.write_atomically), so a second process (or a user
without the compiler, given a filled cache) compiles nothing. A cache that cannot be
read or written is skipped; a file that is not SPIR-V is compiled again. A source the
compiler refuses (a fault of the generator) is a RuntimeWarning, once, and not retried.
"""
from __future__ import annotations

from pathlib import Path

from . import evaluation
from .errors import SceneError
from .shaders import GLSLANG_FLAGS, user_cache_dir
from .shapes.base import Surface

COMPILER = "glslangValidator"
PREFIX = "generated/"
CACHE_FOLDER = "shaders"
COMPILE_TIMEOUT_S = 60
SPIRV_MAGIC = b"\x03\x02\x23\x07"          # 0x07230203, little-endian

# Caches: the modules compiled or read in this process (name -> SPIR-V), and the sources
# that could not be compiled, with the compiler they were tried with (no retry per frame).
_modules: dict[str, bytes] = {}
_names: dict[str, str] = {}                 # source -> its module's name
_failed: dict[tuple[str, str | None], str] = {}


def is_generated(name: str) -> bool:
    """Whether ``name`` is one of this module's (a compiled generated shader)."""
    return name.startswith(PREFIX)


def generated_spirv(name: str) -> bytes | None:
    """The SPIR-V registered under ``name`` by ``compile_kernel`` (None if none)."""
    return _modules.get(name)


def cache_dir() -> Path:
    """Where compiled modules are kept between processes."""
    return user_cache_dir() / CACHE_FOLDER


def device_kernel(surface: Surface) -> str | None:
    """The name of the compute kernel that writes ``surface``'s vertices, or None when
    there is none or it cannot be compiled (numpy evaluates the surface then)."""
    if surface.device_kernel is not None:
        return surface.device_kernel
    source = evaluation.formula_kernel_source(surface)
    return None if source is None else compile_kernel(source)


def compile_kernel(source: str) -> str | None:
    """Compile a compute shader's GLSL ``source`` (or find it compiled) and register it:
    its name for vkpipe/pipelines.py, or None when it cannot be compiled."""
    name = _names.get(source)
    if name is None:
        code = compile_glsl(source, "comp")
        if code is None:
            return None
        name = _names[source] = f"{PREFIX}{_digest(source, 'comp')}.comp"
        _modules[name] = code
    return name


def failure(source: str) -> str | None:
    """Why ``source`` could not be compiled with the compiler on PATH now (None: it was not tried or it compiled)."""
    return _failed.get((source, _compiler()))


def compile_glsl(source: str, stage: str) -> bytes | None:
    """The SPIR-V of GLSL ``source`` for ``stage`` ("comp", "vert", "frag"): from the disk
    cache, else compiled by glslangValidator (and cached), else None (no compiler, or it
    refused the source: ``failure`` says why)."""
    path = cache_dir() / f"{_digest(source, stage)}.spv"
    try:
        code = path.read_bytes()
        if _is_spirv(code):
            return code
    except OSError:
        pass
    compiler = _compiler()
    if compiler is None or (source, compiler) in _failed:
        return None
    code = _run(compiler, source, stage)
    if code is None:
        return None
    try:
        from .imageio import write_atomically

        path.parent.mkdir(parents=True, exist_ok=True)
        write_atomically(path, lambda handle: handle.write(code))
    except (OSError, SceneError):
        pass                                   # an unwritable cache: compiled again next time
    return code


def _digest(source: str, stage: str) -> str:
    import hashlib

    return hashlib.sha256("\0".join((*GLSLANG_FLAGS, stage, source)).encode()).hexdigest()


def _is_spirv(code: bytes) -> bool:
    return len(code) >= 20 and len(code) % 4 == 0 and code[:4] == SPIRV_MAGIC


def _compiler() -> str | None:
    import shutil

    return shutil.which(COMPILER)


def _run(compiler: str, source: str, stage: str) -> bytes | None:
    import subprocess
    import tempfile

    with tempfile.TemporaryDirectory(prefix="vkpipe-glsl-") as folder:
        output = Path(folder) / f"shader.{stage}.spv"
        try:
            done = subprocess.run([compiler, *GLSLANG_FLAGS, "--stdin", "-S", stage, "-o", str(output)],
                                  input=source.encode(), capture_output=True, timeout=COMPILE_TIMEOUT_S)
        except (OSError, subprocess.TimeoutExpired) as error:
            _failed[(source, compiler)] = f"{COMPILER} did not run: {error}"
            return None
        code = output.read_bytes() if done.returncode == 0 and output.is_file() else b""
        if not _is_spirv(code):
            message = (done.stdout + done.stderr).decode(errors="replace").strip()
            _failed[(source, compiler)] = f"{COMPILER} exit {done.returncode}: {message[-2000:]}"
            # Generated code the compiler refuses is vkpipe's fault: said once, then numpy draws.
            import warnings

            last = message.splitlines()[-1] if message else ""
            warnings.warn(f"vkpipe: a generated shader did not compile ({COMPILER} exit {done.returncode}: "
                          f"{last}); it is evaluated on the host", RuntimeWarning, stacklevel=2)
            return None
        return code
