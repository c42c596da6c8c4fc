"""Where the compiled SPIR-V shaders are, and reading them.

The GLSL sources (``shaders_glsl/``) compile into the top-level ``spirv/``
(``make spirv``, committed). A built wheel ships that folder as package data,
``vkpipe/spirv/`` (pyproject.toml maps ``vkpipe.spirv`` to ``spirv``), so the
shaders are found, in this order:

1. ``$VKPIPE_SPIRV_DIR``, when set;
2. the package data, ``importlib.resources.files("vkpipe") / "spirv"``;
3. a source checkout's ``spirv/`` beside ``vkpipe/`` (the "compat" editable
   install ``make`` uses puts the checkout itself on ``sys.path``, where the
   mapping of step 2 does not apply).

Importing ``importlib.resources`` pulls in ``tempfile``, a noticeable share of
a cold render, so a package that sits in a folder on disk is read as that
folder: for such a package, ``files("vkpipe")`` is that very
folder. The import is made only for a package loaded from elsewhere (a zip).

What is built from what is :func:`spirv_targets`: every stage of every shading
model (``vkpipe.shading.MODELS``), each model's textured variant, the
composite pass, the shapes' compute kernels, the exact surfaces' check
kernel and the deferred path's shading stages (each model's ``deferred_fragment``). ``make spirv`` reads it from ``python -m vkpipe.shaders`` (one
``SOURCE OUTPUT FLAGS...`` line per target)
and tests/test_spirv.py recompiles the same list.
"""
from __future__ import annotations

import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from .errors import DeviceError

if TYPE_CHECKING:
    from importlib.resources.abc import Traversable

_PACKAGE = Path(__file__).parent
_CHECKOUT = _PACKAGE.parent

REINSTALL_HINT = "pip install --force-reinstall vkpipe"


def _package_data() -> Traversable | None:
    if Path(__file__).is_file():
        folder = _PACKAGE / "spirv"
        return folder if folder.is_dir() else None
    from importlib.resources import files

    resource = files(__package__) / "spirv"
    return resource if resource.is_dir() else None


def _is_checkout() -> bool:
    return (_CHECKOUT / "shaders_glsl").is_dir() and (_CHECKOUT / "spirv").is_dir()


def spirv_dir() -> Traversable:
    """The folder the shaders are read from (see the module doc). In an install
    without its SPIR-V this is the package's (missing) ``spirv`` folder, so an
    error can name it."""
    override = os.environ.get("VKPIPE_SPIRV_DIR")
    if override:
        return Path(override)
    packaged = _package_data()
    if packaged is not None:
        return packaged
    if _is_checkout():
        return _CHECKOUT / "spirv"
    return _PACKAGE / "spirv"


def read_spirv(name: str) -> bytes:
    """The bytes of ``NAME.spv`` (``name`` like ``phong.frag`` or ``textured/phong.frag``).

    Raises DeviceError (exit 3) naming the missing file and how to get it back:
    reinstalling for an installed package, ``make spirv`` in a checkout."""
    folder = spirv_dir()
    resource = folder.joinpath(f"{name}.spv")
    try:
        return resource.read_bytes()
    except OSError:
        pass
    if os.environ.get("VKPIPE_SPIRV_DIR"):
        hint = "VKPIPE_SPIRV_DIR is set: point it at a folder of compiled shaders, or unset it"
    elif isinstance(folder, Path) and folder == _CHECKOUT / "spirv" and _is_checkout():
        hint = "in a source checkout: run `make spirv`"
    else:
        hint = f"the installed vkpipe is incomplete: {REINSTALL_HINT}"
    raise DeviceError(f"missing SPIR-V {resource} ({hint})")


# -- what is built from what ----------------------------------------------------------------------

GLSL_FOLDER = "shaders_glsl"
SPIRV_FOLDER = "spirv"
GLSLANG_FLAGS = ("-V", "--target-env", "vulkan1.3")
"""glslangValidator's flags for every target (the committed bytes depend on them)."""

COMPOSITE_PROGRAM = ("fullscreen.vert", "composite.frag")
"""The OIT resolve and the depth peel's composite: one full-screen triangle."""

AOV_FRAGMENT = "aov.frag"
"""The AOV pass's fragment stage (vkpipe/aov_pass.py), drawn after surface.vert's textured variant."""

MULTISAMPLED_PREFIX = "multisampled_"
MULTISAMPLED_DEFINE = "MULTISAMPLED"
"""Name prefix (in ``spirv/`` itself: the package data's folders stay as they are) and
preprocessor name of the deferred shading pass's MSAA variants."""

DEFERRED_VERTEX = "deferred.vert"
"""The deferred shading pass's vertex stage: its object's screen rectangle; the pass is DEFERRED_VERTEX
with each model's ``deferred_fragment``. (Its visibility pass, vkpipe/deferred.py, is surface.vert's
textured variant alone: no fragment stage.)"""

SURFACE_CHECK_KERNEL = "surface_check.comp"
"""surfaces.glsl evaluated for a buffer of (u, v) and rays (tests/test_surface_glsl.py)."""


@dataclass(frozen=True)
class SpirvTarget:
    """One compiled shader: ``source`` (under ``shaders_glsl/``) compiled with ``defines``
    into ``output`` (under ``spirv/``); paths relative to the checkout, ``/``-separated."""

    source: str
    output: str
    defines: tuple[str, ...] = ()

    @property
    def name(self) -> str:
        """The name ``read_spirv`` takes (``output`` without ``spirv/`` and ``.spv``)."""
        return self.output[len(SPIRV_FOLDER) + 1:-len(".spv")]

    @property
    def flags(self) -> tuple[str, ...]:
        """glslangValidator's flags for it: ``GLSLANG_FLAGS`` and a ``-DNAME`` per define."""
        return GLSLANG_FLAGS + tuple(f"-D{define}" for define in self.defines)

    def command(self, compiler: str = "glslangValidator") -> list[str]:
        """The glslangValidator command line that builds it (paths relative to the checkout)."""
        return [compiler, *self.flags, "-o", self.output, self.source]


def compute_kernels() -> tuple[str, ...]:
    """The compute shaders of the shapes' device evaluation (each shape's ``device_kernel``)."""
    from .shapes import SHAPES

    return tuple(dict.fromkeys(shape.device_kernel for shape in SHAPES.values() if shape.device_kernel))


def _target(stage: str, defines: tuple[str, ...] = ()) -> SpirvTarget:
    from .shading import TEXTURED_FOLDER

    folder = f"{SPIRV_FOLDER}/{TEXTURED_FOLDER}" if defines else SPIRV_FOLDER
    return SpirvTarget(f"{GLSL_FOLDER}/{stage}", f"{folder}/{stage}.spv", defines)


def spirv_targets() -> tuple[SpirvTarget, ...]:
    """Every SPIR-V file vkpipe reads, with what it is built from: the stages of each
    shading model, each textured model's stages again with ``-DTEXTURED`` (into
    ``spirv/textured/``), the composite pass, the AOV pass and the compute kernels. Each output once."""
    from .shading import MODELS, TEXTURED_DEFINE

    targets = [_target(stage) for model in MODELS.values() for stage in model.shaders]
    targets += [_target(stage, (TEXTURED_DEFINE,)) for model in MODELS.values() if model.textured
                for stage in model.shaders]
    targets += [_target(stage) for stage in COMPOSITE_PROGRAM + (AOV_FRAGMENT,) + compute_kernels()
                + (SURFACE_CHECK_KERNEL,)]
    targets += [_target(DEFERRED_VERTEX)]
    targets += [_target(model.deferred_fragment) for model in MODELS.values() if model.deferred_fragment]
    # The deferred shading pass with MSAA (per sample): its stages again with -DMULTISAMPLED.
    targets += [SpirvTarget(f"{GLSL_FOLDER}/{stage}", f"{SPIRV_FOLDER}/{MULTISAMPLED_PREFIX}{stage}.spv",
                            (MULTISAMPLED_DEFINE,))
                for stage in (DEFERRED_VERTEX,) + tuple(m.deferred_fragment for m in MODELS.values()
                                                        if m.deferred_fragment)]
    targets.append(_target("surface.vert", (TEXTURED_DEFINE,)))    # the AOV pass's vertex stage
    return tuple({target.output: target for target in targets}.values())


def spirv_names() -> frozenset[str]:
    """The names ``read_spirv`` may be asked for (every target's)."""
    return frozenset(target.name for target in spirv_targets())


def user_cache_dir() -> Path:
    """vkpipe's per-user cache folder (pipeline caches, compiled generated shaders):
    ``$VKPIPE_CACHE_DIR``, else ``$XDG_CACHE_HOME/vkpipe``, else ``~/.cache/vkpipe``."""
    override = os.environ.get("VKPIPE_CACHE_DIR")
    if override:
        return Path(override)
    return Path(os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache")) / "vkpipe"


def main() -> int:
    """Print the build list for the Makefile: ``SOURCE OUTPUT FLAGS...``, one target a line."""
    for target in spirv_targets():
        print(" ".join([target.source, target.output, *target.flags]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
