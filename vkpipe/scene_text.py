"""Scene text: reading the file, TOML errors, key paths to lines, values in messages.

Part of the scene loader (``vkpipe.scene``). Names with a leading underscore
are shared only among the ``vkpipe.scene_*`` modules.
"""
from __future__ import annotations

import difflib
import json
import math
import numbers
import os
import re
import stat
import sys
from collections.abc import Callable, Iterable, Mapping
from typing import Any

from .errors import SceneError
from .expressions import Compiled, ExpressionError, compile_expression, evaluate_compiled
from .scene_types import MAX_SCENE_BYTES, Binding

try:
    # A dependency: the parser the standard library's tomllib was copied from, compiled
    # (faster on large scenes and quicker to import: docs/performance.md). Newer releases
    # also read TOML 1.1 (e.g. newlines and a trailing comma in inline tables).
    import tomli as tomllib
except ImportError:
    import tomllib

def _read_scene_file(name: str) -> bytes:
    """The bytes of a scene file, refusing what is not a regular file of at most
    MAX_SCENE_BYTES before reading it: a FIFO would block open() and read(),
    /dev/zero never ends."""
    try:
        info = os.stat(name)
        _check_regular(info, name)
        # O_NONBLOCK: if a FIFO replaced the file since the stat, open() must not wait for a writer.
        fd = os.open(name, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0))
        try:
            _check_regular(os.fstat(fd), name)
            chunks, size = [], 0
            while chunk := os.read(fd, min(1 << 20, MAX_SCENE_BYTES + 1 - size)):
                chunks.append(chunk)
                size += len(chunk)
                if size > MAX_SCENE_BYTES:
                    raise SceneError(_too_large(size), file=name)
        finally:
            os.close(fd)
    except FileNotFoundError:
        raise SceneError("scene file not found", file=name) from None
    except IsADirectoryError:
        raise SceneError("is a directory, not a scene file", file=name) from None
    except OSError as e:
        raise SceneError(f"cannot read scene file ({e.strerror or e})", file=name) from None
    except ValueError as e:     # a path with a NUL character, from Python code
        raise SceneError(f"is not a usable path ({e})", file=repr(name)) from None
    return b"".join(chunks)


def _check_regular(info: os.stat_result, name: str) -> None:
    if stat.S_ISDIR(info.st_mode):
        raise SceneError("is a directory, not a scene file", file=name)
    if not stat.S_ISREG(info.st_mode):
        raise SceneError(f"is not a regular file (a {_file_kind(info.st_mode)}); "
                         "a scene must be a file", file=name)
    if info.st_size > MAX_SCENE_BYTES:
        raise SceneError(_too_large(info.st_size), file=name)


def _too_large(size: int) -> str:
    return (f"is too large for a scene file ({format_bytes(size)}; "
            f"at most {format_bytes(MAX_SCENE_BYTES)})")


def _file_kind(mode: int) -> str:
    kinds = ((stat.S_ISFIFO, "FIFO"), (stat.S_ISCHR, "character device"), (stat.S_ISBLK, "block device"),
             (stat.S_ISSOCK, "socket"))
    return next((kind for test, kind in kinds if test(mode)), "special file")


def _parse_toml(text: str, source: str | None) -> dict[str, Any]:
    """The tables of TOML text; every way the text or the parser can fail is a SceneError."""
    if (line := _long_key_line(text)) is not None:
        # tomllib keeps every prefix of a dotted key: time and memory grow with the square
        # of the parts (docs/performance.md), so a 2 MB file could exhaust the machine.
        raise SceneError(f"invalid TOML: a dotted key of more than {MAX_KEY_PARTS} parts",
                         file=source, line=line)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise _toml_error(e, text, source) from None
    except RecursionError:
        # The parser nests arrays and inline tables recursively (and tomli limits dotted keys).
        raise SceneError("invalid TOML: nested too deeply (arrays, inline tables or dotted keys)",
                         file=source, line=_deep_nesting_line(text)) from None
    except ValueError:
        # tomllib lets int() refuse a literal of more than sys.get_int_max_str_digits() digits.
        raise SceneError(f"invalid TOML: an integer of more than {sys.get_int_max_str_digits()} digits",
                         file=source, line=_long_number_line(text)) from None


MAX_KEY_PARTS = 100
# MAX_KEY_PARTS + 1 key parts joined by dots. The lookbehind lets a match start only at
# the start of a word, and the possessive quantifiers never backtrack: linear in the text.
_LONG_LINE_RE = re.compile(rf"^[^\n]{{{2 * MAX_KEY_PARTS},}}", re.MULTILINE)
_LONG_KEY_RE = re.compile(r"""(?<![\w"'-])(?:(?:[A-Za-z0-9_-]++|"(?:[^"\\\n]|\\.)*+"|'[^'\n]*+')[ \t]*+\.[ \t]*+)"""
                          rf"{{{MAX_KEY_PARTS}}}")


def _long_key_line(text: str) -> int | None:
    # A key never spans lines, so only a line of 2 * MAX_KEY_PARTS characters and as
    # many dots can hold a long one: few lines of a scene are looked at twice.
    for line in _LONG_LINE_RE.finditer(text):
        if line.group().count(".") >= MAX_KEY_PARTS and _LONG_KEY_RE.search(line.group()):
            return text.count("\n", 0, line.start()) + 1
    return None


def _deep_nesting_line(text: str, limit: int = 100) -> int | None:
    depth = 0
    for number, line in enumerate(text.split("\n"), 1):
        code = _STRING_RE.sub("", line).split("#", 1)[0]
        if code.count(".") >= limit:
            return number
        for char in code:
            depth += (char in "[{") - (char in "]}")
            if depth >= limit:
                return number
    return None


def _long_number_line(text: str) -> int | None:
    match = re.search(r"[0-9A-Fa-f_]{1000}", text)
    return text.count("\n", 0, match.start()) + 1 if match else None


class _Reader:
    """What every parser needs to report an error, resolve a path or evaluate an
    expression; while a scene loads, it also records where its expressions are."""

    def __init__(self, source: str | None, locator: _Locator, base_dir: str | None,
                 compiled: dict[str, Compiled] | None = None) -> None:
        self.source = source
        self.locator = locator
        self.base_dir = base_dir
        self.variables: dict[str, float] = {"frame": 0.0, "t": 0.0}
        self.expressions = 0        # expressions of frame / t evaluated so far
        # Each expression's text -> the expression compiled, kept with an animation so that
        # no frame compiles one again (compile_expression's cache holds only so many).
        self.compiled: dict[str, Compiled] = {} if compiled is None else compiled
        # What sets a value (("camera",), ("object", 3), ...) -> its bindings, in file order.
        self.bindings: dict[tuple[str, Any], list[Binding]] = {}
        self.shapes: dict[type, dict[tuple, Any]] = {}   # shape instances made so far, by class and parameters

    @property
    def animated(self) -> bool:
        """An expression of frame / t was seen."""
        return self.expressions > 0

    def expression(self, path: str, text: str) -> float:
        try:
            expression = self.compiled.get(text)
            if expression is None:
                expression = self.compiled[text] = compile_expression(text)
            value = evaluate_compiled(expression, self.variables)
        except ExpressionError as error:
            raise self.error(path, f"must be a number or an expression of frame and t, got {_show(text)}",
                             hint=str(error)) from None
        self.expressions += 1
        return value

    def bind(self, owner: tuple[str, Any], binding: Binding) -> None:
        """Record that ``binding`` (a value holding an expression) sets a value of ``owner``."""
        self.bindings.setdefault(owner, []).append(binding)

    def bind_value(self, owner: tuple[str, Any], path: str, key: str, parse: Callable[..., Any], raw: Any,
                   part: str = "") -> None:
        """``bind`` for a shape's own reader (Surface.from_object), which lives below the
        scene layer and so cannot name Binding: the same record."""
        self.bind(owner, Binding(path, key, parse, raw, part))

    def error(self, path: str, message: str, hint: str | None = None) -> SceneError:
        return SceneError(message, file=self.source, line=self.locator.line(path),
                          key_path=path or None, hint=hint)


def _toml_error(e: tomllib.TOMLDecodeError, text: str, source: str | None) -> SceneError:
    message = str(e)
    line = None
    where = re.search(r"\s*\(at line (\d+), column (\d+)\)$", message)
    if where:
        line = int(where.group(1))
        message = f"{message[:where.start()]} (column {where.group(2)})"
    elif message.endswith("(at end of document)"):
        # tomllib only says "end of document"; the last line is where the user must look.
        line = max(1, text.count("\n") + (not text.endswith("\n")))
        message = message.removesuffix(" (at end of document)") + " (at end of file)"
    return SceneError(f"invalid TOML: {message}", file=source, line=line)


_KEY_PART = r'(?:[A-Za-z0-9_-]+|"(?:[^"\\]|\\.)*"|\'[^\']*\')'
_DOTTED_KEY = rf"{_KEY_PART}(?:\s*\.\s*{_KEY_PART})*"
_HEADER_RE = re.compile(rf"^\s*(\[\[?)\s*({_DOTTED_KEY})\s*\]\]?\s*(?:#.*)?$")
_KEY_LINE_RE = re.compile(rf"^\s*({_DOTTED_KEY})\s*=(.*)$")
_KEY_PART_RE = re.compile(_KEY_PART)
_STRING_RE = re.compile(r'"(?:[^"\\]|\\.)*"|\'[^\']*\'')


class _Locator:
    """Maps key paths (``object[2].radius``) to the line that defines them.

    tomllib keeps no positions, so this scans the raw text: table headers set
    the current path (counting ``[[object]]`` occurrences for the index) and
    ``key = value`` lines add keys under it. It need not be a full TOML parser:
    the text has already parsed, and a miss only costs the line number.
    The scan runs on the first lookup, i.e. only for an error message: an
    animation re-validates its scene every frame.
    """

    def __init__(self, text: str) -> None:
        self._text = text
        self._lines: dict[str, int] | None = None

    def _scan(self) -> dict[str, int]:
        lines: dict[str, int] = {}
        text = self._text
        counts: dict[str, int] = {}   # array-of-tables path -> occurrences so far
        prefix = ""
        depth = 0                     # open brackets of a value spanning lines
        open_string: str | None = None
        # TOML ends lines at \n only; splitlines() would also split at U+2028 inside a string.
        for number, line in enumerate(text.split("\n"), 1):
            if open_string:
                if open_string in line:
                    open_string = None
                continue
            if depth > 0:
                depth += _bracket_balance(line)
                continue
            if header := _HEADER_RE.match(line):
                prefix = _table_path(_key_parts(header.group(2)), header.group(1) == "[[", counts)
                lines.setdefault(prefix, number)
            elif key := _KEY_LINE_RE.match(line):
                path = prefix
                for part in _key_parts(key.group(1)):
                    path = _join(path, part)
                    lines.setdefault(path, number)
                value = key.group(2)
                open_string = next((q for q in ('"""', "'''") if value.count(q) % 2), None)
                if not open_string:
                    depth = _bracket_balance(value)
        return lines

    def line(self, path: str) -> int | None:
        """Line of the key, else of the nearest enclosing table/key found."""
        if self._lines is None:
            self._lines = self._scan()
        while path:
            if path in self._lines:
                return self._lines[path]
            path = _parent(path)
        return None


def _key_parts(dotted: str) -> list[str]:
    return [_unquote(p) if p[0] in "\"'" else p for p in _KEY_PART_RE.findall(dotted)]


def _unquote(part: str) -> str:
    if part[0] == "'" or "\\" not in part:
        return part[1:-1]
    try:    # a basic string's escapes ("a\\nb"), as TOML reads them
        return tomllib.loads(f"k = {part}")["k"]
    except (tomllib.TOMLDecodeError, ValueError):
        return part[1:-1]


def _table_path(parts: list[str], is_array: bool, counts: dict[str, int]) -> str:
    path = ""
    for i, part in enumerate(parts):
        path = _join(path, part)
        if is_array and i == len(parts) - 1:
            counts[path] = counts.get(path, 0) + 1
        if path in counts:   # inside an array of tables: address its latest element
            path = f"{path}[{counts[path] - 1}]"
    return path


def _bracket_balance(text: str) -> int:
    code = _STRING_RE.sub("", text).split("#", 1)[0]
    return code.count("[") + code.count("{") - code.count("]") - code.count("}")


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def _parent(path: str) -> str:
    if path.endswith("]"):
        return path[:path.rindex("[")]
    return path.rpartition(".")[0]


def _show(value: Any, limit: int = 60) -> str:
    """A value as the user wrote it in TOML, shortened to keep messages on one line."""
    parts: list[str] = []
    _show_into(value, parts, limit + 1, 0)
    text = "".join(parts)
    return text if len(text) <= limit else text[:limit - 3] + "..."


def _show_into(value: Any, parts: list[str], budget: int, depth: int) -> int:
    """Append the TOML text of ``value`` to ``parts``, stopping once ``budget``
    characters are written, and returns what is left of it: a huge or deeply
    nested value costs no more than its first characters."""
    if budget <= 0:
        return budget
    if isinstance(value, (list, tuple, Mapping)):
        if depth >= 8:
            parts.append("...")
            return budget - 3
        is_table = isinstance(value, Mapping)
        parts.append("{ " if is_table else "[")
        budget -= len(parts[-1])
        for i, item in enumerate(value.items() if is_table else value):
            if budget <= 0:
                return budget
            if i:
                parts.append(", ")
                budget -= 2
            if is_table:
                key = f"{item[0]} = "
                parts.append(key)
                budget = _show_into(item[1], parts, budget - len(key), depth + 1)
            else:
                budget = _show_into(item, parts, budget, depth + 1)
        parts.append(" }" if is_table else "]")
        return budget - len(parts[-1])
    if isinstance(value, bool):
        text = "true" if value else "false"
    elif isinstance(value, str):
        text = json.dumps(value[:budget], ensure_ascii=False) if len(value) > budget else \
            json.dumps(value, ensure_ascii=False)
    elif isinstance(value, numbers.Integral):
        text = _show_int(int(value))
    elif isinstance(value, numbers.Real):
        text = _show_float(float(value))
    else:
        text = str(value)[:budget]
    parts.append(text)
    return budget - len(text)


def _show_int(number: int) -> str:
    # str() of an int of more than sys.get_int_max_str_digits() digits raises.
    if number.bit_length() <= 128:
        return str(number)
    if number.bit_length() < 1024:
        return f"{float(number):.6g}"
    return f"{'-' if number < 0 else ''}(an integer of {number.bit_length()} bits)"


def _show_float(x: float) -> str:
    if math.isnan(x):
        return "nan"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return repr(x)


def _got(value: Any, x: float) -> str:
    """``got ...`` for a number that was written as it is or as an expression."""
    return f"{_show(value)} = {x:g}" if isinstance(value, str) else _show(value)


def _did_you_mean(word: str, options: Iterable[str]) -> str | None:
    if not isinstance(word, str) or len(word) > 100:   # difflib's cost grows with the word
        return None
    options = list(options)
    # difflib scores "LE" against "Le" at only 0.5, so a wrong case is checked first.
    match = [o for o in options if o.lower() == word.lower()] \
        or difflib.get_close_matches(word, options, n=1)
    return f"did you mean '{match[0]}'?" if match else None


def _check_keys(r: _Reader, path: str, table: Mapping[str, Any], valid: Iterable[str],
                hint_for: Callable[[str], str | None] | None = None) -> None:
    for key in table:
        if key not in valid:
            valid = list(valid)
            hint = (hint_for(key) if hint_for else None) or _did_you_mean(key, valid) \
                or "known keys: " + ", ".join(valid)
            raise r.error(_join(path, str(key)), "is not a known key", hint=hint)


def _short_path(path: str, limit: int = 200) -> str:
    return path if len(path) <= limit else path[:limit // 2] + "..." + path[-(limit // 2):]


def format_bytes(n: int) -> str:
    """``n`` bytes for a message: 1.5 GiB, 64 MiB, 12 bytes."""
    for unit, size in (("PiB", 1 << 50), ("TiB", 1 << 40), ("GiB", 1 << 30), ("MiB", 1 << 20), ("KiB", 1 << 10)):
        if n >= size:
            return f"{n / size:.3g} {unit}" if n < size * 1024 else f"{n / size:.3e} {unit}"
    return f"{n} bytes"
