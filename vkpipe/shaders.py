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

Importing ``importlib.resources`` costs ~10 ms (it pulls in ``tempfile``), a
twentieth of a cold render, so a package that sits in a folder on disk is
read as that folder: for such a package, ``files("vkpipe")`` is that very
folder. The import is made only for a package loaded from elsewhere (a zip).
"""
from __future__ import annotations

import os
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
