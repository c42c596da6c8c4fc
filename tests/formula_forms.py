"""The built-in surfaces written as formula surfaces, with the built-ins' own
parametrizations (docs/surfaces.md): what the equivalence tests hold a formula to."""
from __future__ import annotations

SPHERE = ["R * cos(tau * u) * sin(pi * v)", "R * sin(tau * u) * sin(pi * v)", "R * cos(pi * v)"]

# name: (r, closed, the formula constant each built-in parameter becomes)
FORMS = {
    "sphere": (SPHERE, True, {"radius": "R"}),
    "torus": (["(R + r * cos(tau * v)) * cos(tau * u)", "(R + r * cos(tau * v)) * sin(tau * u)",
               "r * sin(tau * v)"], True, {"R": "R", "r": "r"}),
    "flag": (["W * u", "H * v", "D * sin(K * u + phase)"], False,
             {name: name for name in ("W", "H", "D", "K", "phase")}),
    "plane": (["(u - 0.5) * width", "0", "(0.5 - v) * height"], False, {"width": "width", "height": "height"}),
    "cylinder": (["R * cos(tau * u)", "R * sin(tau * u)", "(v - 0.5) * h"], False, {"radius": "R", "height": "h"}),
}


def equivalent(name: str, params: dict[str, float]) -> tuple[dict, list[str], dict[str, float], bool]:
    """(the built-in's params, r, constants, closed) of the built-in ``name`` with ``params``
    (every one of its parameters) and its formula form."""
    r, closed, constant = FORMS[name]
    return params, r, {constant[key]: value for key, value in params.items()}, closed
