"""Value parsers of the scene loader: (reader, key path, raw value) -> typed value.

Each refuses a bad value with a one-line SceneError naming the key path; a
string where a number goes is an expression of ``frame`` and ``t``. Part of the
scene loader (``vkpipe.scene``); names with a leading underscore are shared
only among the ``vkpipe.scene_*`` modules.
"""
from __future__ import annotations

import functools
import math
import numbers
import os
import stat
from collections.abc import Callable
from typing import Any

from .limits import MAX_MAGNITUDE, MAX_SIZE, MIN_SIZE
from .scene_text import _did_you_mean, _file_kind, _got, _Reader, _short_path, _show
from .scene_types import MAX_CHECKER, MAX_IMAGE_SIZE, MAX_PEEL_LAYERS, Vec3
from .shapes import Parameter

Parser = Callable[[_Reader, str, Any], Any]


def _is_real(value: Any) -> bool:
    kind = type(value)
    if kind is float or kind is int:        # what TOML gives: skip the ABC check
        return True
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def _finite(value: Any) -> float | None:
    try:
        x = float(value)
    except OverflowError:   # an int beyond float's range
        return None
    return x if math.isfinite(x) else None


def _real(r: _Reader, path: str, value: Any) -> float:
    if type(value) is float and -MAX_MAGNITUDE <= value <= MAX_MAGNITUDE:
        return value
    if isinstance(value, str):
        x = r.expression(path, value)
    elif not _is_real(value):
        raise r.error(path, f"must be a number, got {_show(value)}")
    else:
        x = _finite(value)
        if x is None:
            raise r.error(path, f"must be a finite number, got {_show(value)}")
    if not -MAX_MAGNITUDE <= x <= MAX_MAGNITUDE:
        raise r.error(path, f"must be at most {MAX_MAGNITUDE:g} in magnitude, got {_got(value, x)}")
    return x


def _positive(r: _Reader, path: str, value: Any) -> float:
    x = _real(r, path, value)
    if x <= 0:
        raise r.error(path, f"must be > 0, got {_got(value, x)}")
    return x


# The parser factories return functools.partial objects of module functions, not
# closures: a scene's bindings keep their parsers, and an animated scene must pickle
# (sent to a Dask worker).

def _at_least(low: float, unit: str = "") -> Parser:
    return functools.partial(_parse_at_least, low, unit)


def _parse_at_least(low: float, unit: str, r: _Reader, path: str, value: Any) -> float:
    x = _positive(r, path, value)
    if x < low:
        raise r.error(path, f"must be at least {low:g}{unit}, got {_got(value, x)}")
    return x


def _size(r: _Reader, path: str, value: Any) -> float:
    x = _positive(r, path, value)
    if not MIN_SIZE <= x <= MAX_SIZE:
        raise r.error(path, f"must be in [{MIN_SIZE:g}, {MAX_SIZE:g}], got {_got(value, x)}")
    return x


@functools.lru_cache(maxsize=None)
def _at_most(magnitude: float) -> Parser:
    """A real number at most ``magnitude`` in absolute value (a flag's wave number, its
    amplitude: a shape parameter declared with a magnitude)."""
    return functools.partial(_parse_at_most, magnitude)


def _parse_at_most(magnitude: float, r: _Reader, path: str, value: Any) -> float:
    x = _real(r, path, value)
    if abs(x) > magnitude:
        raise r.error(path, f"must be at most {magnitude:g} in magnitude, got {_got(value, x)}")
    return x


def _parameter(spec: Parameter) -> Parser:
    """The parser of a shape parameter, by its schema: a length (``positive``) is a size,
    else a real number, bounded when the schema gives a magnitude."""
    if spec.positive:
        return _size
    if spec.magnitude is not None:
        return _at_most(spec.magnitude)
    return _real


def _non_negative(r: _Reader, path: str, value: Any) -> float:
    x = _real(r, path, value)
    if x < 0:
        raise r.error(path, f"must be >= 0, got {_got(value, x)}")
    return x


def _unit_interval(r: _Reader, path: str, value: Any) -> float:
    x = _real(r, path, value)
    if not 0.0 <= x <= 1.0:
        raise r.error(path, f"must be in [0, 1], got {_got(value, x)}")
    return x


def _integer(r: _Reader, path: str, value: Any) -> int:
    # 2.0 is refused too: a count written as a float is more likely a mistake than a wish.
    if type(value) is int:
        return value
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise r.error(path, f"must be an integer, got {_show(value)}")
    return int(value)


def _boolean(r: _Reader, path: str, value: Any) -> bool:
    if not isinstance(value, bool):
        raise r.error(path, f"must be true or false, got {_show(value)}")
    return value


def _choices(options: tuple[str, ...]) -> Callable[[_Reader, str, Any], str]:
    return functools.partial(_parse_choice, tuple(options), frozenset(options))


def _parse_choice(options: tuple[str, ...], allowed: frozenset, r: _Reader, path: str, value: Any) -> str:
    if isinstance(value, str) and value in allowed:
        return value
    hint = _did_you_mean(value, options) if isinstance(value, str) else None
    listed = ", ".join(f'"{o}"' for o in options)
    raise r.error(path, f"must be one of {listed}, got {_show(value)}", hint=hint)


def _vector(r: _Reader, path: str, value: Any) -> Vec3:
    if not (isinstance(value, (list, tuple)) and len(value) == 3):
        raise r.error(path, f"must be a 3-vector of numbers [x, y, z], got {_show(value)}")
    x, y, z = value
    if (type(x) is float and type(y) is float and type(z) is float
            and -MAX_MAGNITUDE <= x <= MAX_MAGNITUDE and -MAX_MAGNITUDE <= y <= MAX_MAGNITUDE
            and -MAX_MAGNITUDE <= z <= MAX_MAGNITUDE):
        return (x, y, z)
    components = [r.expression(path, v) if isinstance(v, str) else v for v in value]
    if not all(map(_is_real, components)):
        raise r.error(path, f"must be a 3-vector of numbers [x, y, z], got {_show(value)}")
    finite = [_finite(v) for v in components]
    if None in finite:
        raise r.error(path, f"components must be finite numbers, got {_show(value)}")
    if max(map(abs, finite)) > MAX_MAGNITUDE:
        shown = _show(value) if not any(isinstance(v, str) for v in value) \
            else f"{_show(value)} = {_show(finite)}"
        raise r.error(path, f"components must be at most {MAX_MAGNITUDE:g} in magnitude, got {shown}")
    return (finite[0], finite[1], finite[2])


def _non_zero_vector(r: _Reader, path: str, value: Any) -> Vec3:
    v = _vector(r, path, value)
    if v == (0.0, 0.0, 0.0):
        raise r.error(path, f"must be non-zero, got {_show(value)}")
    return v


def _direction(r: _Reader, path: str, value: Any) -> Vec3:
    v = _non_zero_vector(r, path, value)
    return _normalize(v)


def _colour(r: _Reader, path: str, value: Any) -> Vec3:
    # Reflectances and radiances are only bounded below: Le = [3, 3, 3] is a bright light.
    c = _vector(r, path, value)
    if min(c) < 0.0:
        raise r.error(path, f"components must be >= 0, got {_show(value)}")
    return c


def _display_colour(r: _Reader, path: str, value: Any) -> Vec3:
    c = _vector(r, path, value)
    if min(c) < 0.0 or max(c) > 1.0:
        raise r.error(path, f"components must be in [0, 1], got {_show(value)}")
    return c


def _image_size(r: _Reader, path: str, value: Any) -> int:
    n = _integer(r, path, value)
    if not 1 <= n <= MAX_IMAGE_SIZE:
        raise r.error(path, f"must be in [1, {MAX_IMAGE_SIZE}], got {_show(n)}")
    return n


def _samples(r: _Reader, path: str, value: Any) -> int:
    n = _integer(r, path, value)
    if n not in (1, 4):
        raise r.error(path, f"must be 1 or 4, got {_show(n)}")
    return n


def _bits(r: _Reader, path: str, value: Any) -> int:
    n = _integer(r, path, value)
    if n not in (8, 16):
        raise r.error(path, f"must be 8 or 16 (bits per PNG sample), got {_show(n)}")
    return n


def _peel_layers(r: _Reader, path: str, value: Any) -> int:
    n = _integer(r, path, value)
    if not 1 <= n <= MAX_PEEL_LAYERS:
        raise r.error(path, f"must be in [1, {MAX_PEEL_LAYERS}], got {_show(n)}")
    return n


def _checker(r: _Reader, path: str, value: Any) -> tuple[int, int]:
    if not (isinstance(value, (list, tuple)) and len(value) == 2):
        raise r.error(path, f"must be two integers [squares along u, along v], got {_show(value)}")
    nu, nv = (_integer(r, path, v) for v in value)
    if nu < 1 or nv < 1:
        raise r.error(path, f"counts must be >= 1, got {_show(value)}")
    if max(nu, nv) > MAX_CHECKER:
        raise r.error(path, f"counts must be at most {MAX_CHECKER}, got {_show(value)}")
    return (nu, nv)


def _texture(r: _Reader, path: str, value: Any) -> str:
    if not isinstance(value, str) or not value:
        raise r.error(path, f'must be "checker" or an image file path, got {_show(value)}')
    if value == "checker":
        return value
    base = r.base_dir if r.base_dir is not None else os.getcwd()
    hint = "relative paths are resolved from the scene file's folder"
    try:
        full = os.path.abspath(os.path.join(base, os.path.expanduser(value)))
        info = os.stat(full)
    except FileNotFoundError:
        raise r.error(path, f"file not found: {_short_path(full)}", hint=hint) from None
    except (OSError, ValueError) as e:    # a name too long, a loop of links, a NUL character
        raise r.error(path, f"cannot be read: {_short_path(value)} ({getattr(e, 'strerror', None) or e})") from None
    if stat.S_ISDIR(info.st_mode):
        raise r.error(path, f"is a directory, not an image file: {_short_path(full)}")
    if not stat.S_ISREG(info.st_mode):
        # open() of a FIFO waits for a writer; a device never ends.
        raise r.error(path, f"is not a regular file (a {_file_kind(info.st_mode)}): {_short_path(full)}")
    try:
        with open(full, "rb"):
            pass
    except OSError as e:
        raise r.error(path, f"cannot be read: {_short_path(full)} ({e.strerror})") from None
    return full


def _normalize(v: Vec3) -> Vec3:
    n = math.hypot(*v)
    return (v[0] / n, v[1] / n, v[2] / n)


def _cross(a: Vec3, b: Vec3) -> Vec3:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])



def _scale(r: _Reader, path: str, value: Any) -> Vec3:
    if _is_real(value):
        s = _real(r, path, value)
        vector = (s, s, s)
    elif isinstance(value, (list, tuple)):
        vector = _vector(r, path, value)
    else:
        raise r.error(path, f"must be a number or a 3-vector [x, y, z], got {_show(value)}")
    if 0.0 in vector:   # a zero scale flattens the object and leaves no inverse for normals
        raise r.error(path, f"must be non-zero, got {_show(value)}")
    if not all(MIN_SIZE <= abs(s) <= MAX_SIZE for s in vector):
        raise r.error(path, f"components must be in [{MIN_SIZE:g}, {MAX_SIZE:g}] in magnitude, "
                      f"got {_show(value)}")
    return vector
