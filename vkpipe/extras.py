"""The optional packages of vkpipe's extras, imported only by the tools that use them.

A render needs none of them (``tests/test_wheel.py`` checks ``sys.modules``).
A tool whose extra is missing stops with one line naming the extra to install,
before it has done any work.
"""
from __future__ import annotations

import importlib
import importlib.util
from types import ModuleType

# module -> (distribution, extra)
PACKAGES = {
    "matplotlib": ("matplotlib", "tools"),
    "flip_evaluator": ("flip-evaluator", "tools"),
}


def _missing(module: str, purpose: str) -> Exception:
    from .errors import SceneError

    distribution, extra = PACKAGES[module]
    return SceneError(f"{purpose} needs the {distribution} package "
                      f"(hint: pip install 'vkpipe[{extra}]')")


def check(*modules: str, purpose: str) -> None:
    """Raise SceneError (exit 2) unless every module is installed; imports none of them."""
    for module in modules:
        if importlib.util.find_spec(module) is None:
            raise _missing(module, purpose)


def require(module: str, *, purpose: str) -> ModuleType:
    """Import ``module`` (a key of PACKAGES), or raise SceneError naming its extra."""
    try:
        return importlib.import_module(module)
    except ImportError:
        raise _missing(module, purpose) from None


def pyplot(*, purpose: str) -> ModuleType:
    """matplotlib.pyplot on the Agg backend (files only, no display)."""
    matplotlib = require("matplotlib", purpose=purpose)
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt
