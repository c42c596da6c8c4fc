"""Hypothesis strategies for fuzzing the command line: scene tables drawn from the
schema of docs/scene-format.md (mostly valid values, some wild ones), TOML text
mutated from the test scenes and examples, command-line options, and files that
are not scene files at all.

Values are biased toward the edges where things break: 0, ±1e-308, 5e-324,
±1e308, nan, inf, integers past 64 bits, the documented limits and just past
them, expressions that overflow, keys and strings with control characters and
Unicode line separators.
"""
from __future__ import annotations

import json
import math
import re
from pathlib import Path

from hypothesis import strategies as st

from .harness import ROOT, Case

SIZE = ["--width", "16", "--height", "12"]
SURFACES = {
    "sphere": ("radius",), "torus": ("R", "r"), "flag": ("W", "H", "D", "K", "phase"),
    "plane": ("width", "height"), "cylinder": ("radius", "height"), "mobius": ("radius", "width"),
    "cone": ("radius", "height"),
}
EDGE_NUMBERS = [
    0, -0.0, 1, -1, 0.5, 2, 3, 10, 100, 180, 179.999, 1e-3, 9e-4, 1e-6, 9e-7, 1e6, 1.1e6, 1e9, 1.1e9,
    1e-300, 1e-308, 5e-324, 1e300, 1e308, -1e308, 1.7976931348623157e308, math.nan, math.inf, -math.inf,
    2 ** 31, 2 ** 53 + 1, 2 ** 63 - 1, -(2 ** 63), 2 ** 64, 10 ** 30, 1000, 1001, 16384, 16385, 65536, 65537,
    1_000_000, 1_000_001, 0.01, 0.009,
]
EXPRESSIONS = [
    "0.1 * frame", "sin(t)", "2 ** 10", "9 ** 999", "((9**999)**999)**999", "1 / 0", "1 // 0", "5 % 0",
    "sqrt(-1)", "log(0)", "exp(1000)", "1e308 * 10", "-1e308 * 10", "min(1e308 * 10, 1)", "(-8) ** 0.5",
    "0 ** -1", "sin", "pi", "tau * frame", "frame", "t", "floor(1e308)", "ceil(-0.5)", "atan2(1)",
    "max()", "min(1)", "abs(-3)", "1" + "+1" * 200, "-" * 150 + "1", "(" * 120 + "1" + ")" * 120,
    "99999999999999999999", "1e999", "frame.real", "__import__('os')", "x", "", " ", "1 +", "True",
    "1 if t else 2", "[1, 2]", "'a'", "2 ** 1001", "1e-320 / 1e-320", "degrees(1e307)", "radians(1e308)",
    "\x00", "1\n+1", "frame\u2028", "1_000", "0x10", "1j", "1e9 + 1", "-1e9 - 1",
]
NAMES = ["image", "camera", "light", "material", "object", "animation", "width", "radius", "kd", "Le",
         "surface", "tessellation", "frames", "fps", "position", "direction", "texture", "memory_budget"]
STRANGE_TEXT = ["a\nb", "a\rb", "a\u2028b", "a\u2029b", "\x1b[31mred", "tab\there", "nul\x00", "\x85",
                "\x7f", "\ufeff", "é", "日本", "\U0001f600", "a" * 300, "\\", '"', "'", "#", "[", "]", "{",
                "=", ".", " ", ""]


def numbers_() -> st.SearchStrategy:
    return st.one_of(st.sampled_from(EDGE_NUMBERS), st.floats(-1e3, 1e3), st.integers(-100, 100),
                     st.floats(allow_nan=True, allow_infinity=True), st.integers())


def text_() -> st.SearchStrategy:
    return st.one_of(st.sampled_from(STRANGE_TEXT + NAMES), st.text(st.characters(blacklist_categories=("Cs",)), max_size=12))


def number_or_expression() -> st.SearchStrategy:
    return st.one_of(numbers_(), numbers_(), st.sampled_from(EXPRESSIONS))


def wild(depth: int = 2) -> st.SearchStrategy:
    """Any TOML value at all."""
    base = st.one_of(numbers_(), text_(), st.booleans(), st.sampled_from(EXPRESSIONS))
    if depth <= 0:
        return base
    return st.one_of(base, st.lists(wild(depth - 1), max_size=4),
                     st.dictionaries(st.one_of(st.sampled_from(NAMES), text_()), wild(depth - 1), max_size=3))


def small_positive() -> st.SearchStrategy:
    return st.one_of(st.floats(0.05, 5.0), st.sampled_from([1, 2, 1e-6, 1e6, 0.3]))


def vector(component: st.SearchStrategy | None = None) -> st.SearchStrategy:
    if component is None:
        component = st.one_of(st.floats(-10, 10), st.integers(-5, 5))
    return st.lists(component, min_size=3, max_size=3)


def odd_vector() -> st.SearchStrategy:
    return st.one_of(st.lists(number_or_expression(), min_size=3, max_size=3),
                     st.lists(number_or_expression(), min_size=0, max_size=5))


def colour() -> st.SearchStrategy:
    return vector(st.floats(0.0, 1.0))


# Per table: key -> (valid values, values just outside or beside the rules). A clean
# scene draws only the first; a dirty one sometimes the second, or anything at all.
IMAGE = {
    "width": (st.integers(1, 64), st.sampled_from([0, -1, 16385, 2 ** 64, 1.5, "64"])),
    "height": (st.integers(1, 64), st.sampled_from([0, 16385, True])),
    "background": (colour(), odd_vector()),
    "samples": (st.sampled_from([1, 4]), st.sampled_from([2, 0, 4.0])),
    "tolerance": (st.floats(0.1, 4.0), st.sampled_from([0, 1e-4, 1e-300, -1, 1e308])),
    "depth": (st.sampled_from(["d16", "d24", "d32f"]), st.sampled_from(["d8", "D32F", ""])),
    "depth_mode": (st.sampled_from(["standard", "reversed", "reversed_infinite"]), st.just("inverted")),
    "alpha": (st.booleans(), st.just(1)), "srgb": (st.booleans(), st.just("yes")),
    "transparency": (st.sampled_from(["sorted", "unsorted", "oit", "peel"]), st.just("magic")),
    "peel_layers": (st.integers(1, 8), st.sampled_from([0, 65, 70])),
    "normal_transform": (st.sampled_from(["inverse_transpose", "model"]), st.just("normal")),
    # Budgets that let a grid of a gigabyte through would make a fuzz case that runs for
    # a minute in gigabytes of memory (the runner's default budget is 64 MiB).
    "memory_budget": (st.sampled_from([1 << 20, "64MiB", "32 MiB", "1 MB", "100kB", "152", 152]),
                      st.sampled_from([0, -1, "0", "abc", "5 parsecs", "1e9", "100B", 1 << 60, True, 1.5])),
}
CAMERA = {
    "eye": (st.sampled_from([[0.0, 0.0, 5.0], [0.0, 1.0, 4.0], [3.0, 2.0, 3.0], [0, 0, 1e9], [0, 0, 1e-6]]),
            odd_vector()),
    "lookat": (st.sampled_from([[0.0, 0.0, 0.0], [0.5, 0.0, 0.0], [0, 0, -1e9]]), odd_vector()),
    "vup": (st.sampled_from([[0.0, 1.0, 0.0], [0.0, 1e-300, 0.0], [1, 1, 0], [0, 5e-324, 0]]), odd_vector()),
    "fov": (st.one_of(st.floats(1.0, 170.0), st.sampled_from([1e-3, 1e-7, 1e-30, 179.999])),
            st.sampled_from([0, 180, 1e-31, 1e-300, -40])),
    "near": (st.sampled_from([0.1, 1.0, 1e-6, 0.5]), st.sampled_from([0, 1e-7, 1e-300, 1e9, 25])),
    "far": (st.sampled_from([20.0, 100.0, 1e9, 50]), st.sampled_from([1e10, 0.5, 1e308])),
}
LIGHT = {
    "position": (vector(), odd_vector()), "direction": (vector(), odd_vector()),
    "Le": (colour(), st.sampled_from([[1e9, 1e9, 1e9], [-1, 0, 0], [1e10, 0, 0]])),
    "La": (colour(), odd_vector()),
}
MATERIAL = {
    "kd": (colour(), odd_vector()), "ks": (colour(), odd_vector()), "ka": (colour(), odd_vector()),
    "shininess": (st.floats(0.0, 200.0), st.sampled_from([-1, 1e9, 1e10, "frame"])),
    "shading": (st.sampled_from(["phong", "gouraud", "npr", "flat"]), st.just("pong")),
    "texture": (st.sampled_from(["checker", "textures/uv-grid.png"]),
                st.sampled_from(["missing.png", "textures", "fifo.png", "/dev/zero", "not-an-image.png", "",
                                 "a\nb.png", "\x00", "x" * 5000])),
    "checker": (st.lists(st.integers(1, 16), min_size=2, max_size=2),
                st.sampled_from([[0, 4], [65537, 1], [2 ** 64, 1], [1], [1.0, 2.0]])),
    "interpolation": (st.sampled_from(["perspective", "affine"]), st.just("linear")),
    "opacity": (st.floats(0.0, 1.0), st.sampled_from([1.5, -0.1, math.nan])),
}
OBJECT = {
    "tessellation": (st.one_of(st.just("auto"), st.lists(st.integers(3, 40), min_size=2, max_size=2)),
                     st.sampled_from([[8191, 4095], [100000, 100000], [1, 0], "Auto", [2 ** 64, 3], [3.0, 3.0],
                                      [4096, 4096], [0, 0]])),
    "material": (st.sampled_from(["m0", "m1"]), st.just("missing")),
    "cull": (st.sampled_from(["back", "front", "none"]), st.just("both")),
    "scale": (st.one_of(st.floats(0.2, 3.0), vector(st.floats(0.2, 3.0)), st.sampled_from([1e-6, 1e6])),
              st.sampled_from([0, 1e-7, 1e7, [1, 0, 1], -1e300])),
    "rotate": (st.fixed_dictionaries({"axis": vector(), "angle": st.floats(-360, 360)}),
               st.sampled_from([{"axis": [0, 0, 0], "angle": 1}, {"axis": [1e-300, 0, 0], "angle": 30},
                                {"angle": "sin"}, {"axis": [0, 1, 0], "angle": 1e10}, []])),
    "translate": (vector(), st.sampled_from([[1e9, 0, 0], [1e10, 0, 0], [0, math.inf, 0]])),
}
PARAMETER = (small_positive(), st.sampled_from([0, -1, 1e-7, 1e7, 1e-308, 1e308, "1e308 * 10", "sin", 1001]))
ANIMATION = {
    "frames": (st.lists(st.integers(0, 3), min_size=2, max_size=2).map(sorted).map(lambda f: [f[0], f[1] + 1]),
               st.sampled_from([[-1, 2], [3, 1], [0, 2 ** 64], [0, 1000001], [0], [0.0, 2.0]])),
    "fps": (st.floats(0.5, 60), st.sampled_from([0, 0.001, 1e9, -1, "30"])),
}


def tables(keys: dict, clean: bool, required: dict | None = None) -> st.SearchStrategy:
    """A table with a subset of ``keys``; in a dirty scene, some values are drawn from
    the near misses or anything at all, and an unknown key may appear."""
    @st.composite
    def build(draw):
        table = {name: draw(value) for name, value in (required or {}).items()}
        for name in draw(st.lists(st.sampled_from(sorted(keys)), unique=True, max_size=len(keys))):
            valid, near = keys[name]
            which = 0 if clean else draw(st.integers(0, 9))
            table[name] = draw(valid if which < 7 else near if which < 9 else wild())
        if not clean and draw(st.integers(0, 9)) == 0:
            table[draw(text_())] = draw(wild(1))
        return table
    return build()


def object_table(clean: bool) -> st.SearchStrategy:
    def for_surface(surface: str) -> st.SearchStrategy:
        keys = dict(OBJECT)
        keys.update({name: PARAMETER for name in SURFACES.get(surface, ())})
        return tables(keys, clean, required={"surface": st.just(surface)})
    names = [*SURFACES] if clean else [*SURFACES, "sphear", "mesh"]
    return st.sampled_from(names).flatmap(for_surface)


@st.composite
def scene_dicts(draw, clean: bool) -> dict:
    scene: dict = {}
    if draw(st.booleans()):
        scene["image"] = draw(tables(IMAGE, clean))
    if draw(st.booleans()):
        scene["camera"] = draw(tables(CAMERA, clean))
    if draw(st.booleans()):
        where = draw(st.sampled_from(["position", "direction"]))
        keys = LIGHT if not clean else {"Le": LIGHT["Le"], "La": LIGHT["La"]}
        required = None if not clean else {where: LIGHT[where][0]}
        scene["light"] = draw(st.lists(tables(keys, clean, required), max_size=3))
    scene["material"] = {name: draw(tables(MATERIAL, clean)) for name in ("m0", "m1")}
    scene["object"] = draw(st.lists(object_table(clean), max_size=4))
    if draw(st.integers(0, 4)) == 0:
        scene["animation"] = draw(tables(ANIMATION, clean))
    if not clean and draw(st.integers(0, 9)) == 0:
        scene[draw(st.sampled_from(NAMES + STRANGE_TEXT))] = draw(wild())
    return scene


# --------------------------------------------------------------------------
# TOML text

def toml_text(scene: dict) -> str:
    """TOML for a scene table: scalars and inline values first, then [tables] and
    [[arrays of tables]] (the layout tomllib's inverse would need)."""
    lines: list[str] = []
    for key, value in scene.items():
        if not isinstance(value, (dict, list)) or (isinstance(value, list) and not _all_tables(value)):
            lines.append(f"{_key(key)} = {_value(value)}")
    for key, value in scene.items():
        if isinstance(value, dict):
            lines.append(f"[{_key(key)}]")
            lines.extend(f"{_key(k)} = {_value(v)}" for k, v in value.items())
        elif isinstance(value, list) and value and _all_tables(value):
            for item in value:
                lines.append(f"[[{_key(key)}]]")
                lines.extend(f"{_key(k)} = {_value(v)}" for k, v in item.items())
    return "\n".join(lines) + "\n"


def _all_tables(items: list) -> bool:
    return all(isinstance(item, dict) for item in items)


def _key(key: str) -> str:
    return key if re.fullmatch(r"[A-Za-z0-9_-]+", key) else _string(key)


def _string(text: str) -> str:
    # A JSON string is a TOML basic string, except that TOML also wants DEL escaped and
    # spells a character beyond U+FFFF \UXXXXXXXX, not as a pair of surrogates.
    return json.dumps(text, ensure_ascii=False).replace("\x7f", "\\u007f")


def _value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return _string(value)
    if isinstance(value, list):
        return "[" + ", ".join(_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{_key(k)} = {_value(v)}" for k, v in value.items()) + " }"
    raise TypeError(type(value))


# --------------------------------------------------------------------------
# Mutations of the scenes in the repository

def seed_scenes() -> dict[str, str]:
    files = sorted((ROOT / "tests" / "scenes").glob("*.toml")) + sorted((ROOT / "examples").glob("*.toml"))
    return {f.name: f.read_text() for f in files}


_NUMBER_RE = re.compile(r"(?<![\w.])-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?(?![\w.])")
_STRING_RE = re.compile(r'"[^"\n]*"')


@st.composite
def mutated_text(draw) -> bytes:
    scenes = seed_scenes()
    text = scenes[draw(st.sampled_from(sorted(scenes)))]
    for _ in range(draw(st.integers(1, 3))):
        text = draw(st.sampled_from(_MUTATIONS))(draw, text)
    if draw(st.integers(0, 14)) == 0:    # a byte-level change: maybe no longer UTF-8
        data = bytearray(text.encode())
        if data:
            data[draw(st.integers(0, len(data) - 1))] = draw(st.integers(0, 255))
        return bytes(data)
    return text.encode("utf-8", "surrogatepass")


def _replace_number(draw, text: str) -> str:
    spots = list(_NUMBER_RE.finditer(text))
    if not spots:
        return text
    spot = spots[draw(st.integers(0, len(spots) - 1))]
    new = draw(st.one_of(st.sampled_from(EDGE_NUMBERS), numbers_(), st.sampled_from(EXPRESSIONS)))
    return text[:spot.start()] + _value(new) + text[spot.end():]


def _replace_string(draw, text: str) -> str:
    spots = list(_STRING_RE.finditer(text))
    if not spots:
        return text
    spot = spots[draw(st.integers(0, len(spots) - 1))]
    new = draw(st.one_of(text_(), st.sampled_from(EXPRESSIONS), st.sampled_from(
        ["auto", "sphere", "torus", "checker", "phong", "oit", "peel", "reversed_infinite", "2GiB"])))
    return text[:spot.start()] + _string(new) + text[spot.end():]


def _edit_lines(draw, text: str) -> str:
    lines = text.split("\n")
    at = draw(st.integers(0, len(lines)))
    what = draw(st.integers(0, 3))
    if what == 0 and at < len(lines):
        del lines[at]
    elif what == 1 and at < len(lines):
        lines.insert(at, lines[at])
    elif what == 2:
        lines.insert(at, f"{_key(draw(st.one_of(st.sampled_from(NAMES), text_())))} = {_value(draw(wild()))}")
    else:
        lines.insert(at, draw(st.sampled_from(["[image]", "[camera]", "[[light]]", "[[object]]", "[material.x]",
                                               "[animation]", "[object]", "[light]", "[[image]]", "[a.b.c]"])))
    return "\n".join(lines)


def _insert_characters(draw, text: str) -> str:
    at = draw(st.integers(0, len(text)))
    return text[:at] + draw(st.one_of(st.sampled_from(STRANGE_TEXT), st.text(st.characters(blacklist_categories=("Cs",)), max_size=4))) + text[at:]


def _truncate(draw, text: str) -> str:
    return text[:draw(st.integers(0, len(text)))]


def _nest(draw, text: str) -> str:
    spots = list(_NUMBER_RE.finditer(text))
    if not spots:
        return text
    spot = spots[draw(st.integers(0, len(spots) - 1))]
    depth = draw(st.sampled_from([2, 10, 50, 300, 600, 2000]))
    opener, closer = draw(st.sampled_from([("[", "]"), ("{ a = ", " }")]))
    return text[:spot.start()] + opener * depth + spot.group() + closer * depth + text[spot.end():]


def _repeat_tables(draw, text: str) -> str:
    block = draw(st.sampled_from(['\n[[light]]\nposition = [1.0, 2.0, 3.0]\n',
                                  '\n[[object]]\nsurface = "sphere"\nradius = 0.1\ntessellation = [8, 4]\n',
                                  '\n[[object]]\nsurface = "torus"\ntessellation = [8191, 4095]\n',
                                  '\n[material."m\\u2028"]\nkd = [1, 0, 0]\n']))
    return text + block * draw(st.sampled_from([1, 2, 15, 16, 17, 40]))


def _dotted_key(draw, text: str) -> str:
    parts = draw(st.sampled_from([2, 50, 100, 101, 3000, 200_000]))
    key = ".".join(draw(st.sampled_from(["a", '"q"', "image", "object"])) for _ in range(min(parts, 3))) \
        + ".a" * (parts - min(parts, 3))
    line = draw(st.sampled_from([f"{key} = 1", f"[{key}]", f"x = {{ {key} = 1 }}", f"[[{key}]]"]))
    lines = text.split("\n")
    lines.insert(draw(st.integers(0, len(lines))), line)
    return "\n".join(lines)


_MUTATIONS = [_replace_number, _replace_number, _replace_string, _edit_lines, _edit_lines,
              _insert_characters, _truncate, _nest, _repeat_tables, _dotted_key]


# --------------------------------------------------------------------------
# Whole cases

def _support_files() -> dict[str, bytes]:
    texture = (ROOT / "tests" / "scenes" / "textures" / "uv-grid.png").read_bytes()
    return {"textures/uv-grid.png": texture, "not-an-image.png": b"not a PNG\n"}


@st.composite
def render_options(draw, clean: bool) -> tuple[list[str], str | None]:
    """(options after the scene, the PNG a success must leave); always a tiny image
    unless the size options themselves are being fuzzed (then still small)."""
    if clean:
        options = ["-o", "out.png", *SIZE] + (["--stats"] if draw(st.booleans()) else [])
        return options, "out.png"
    output = draw(st.sampled_from(["out.png"] * 16 + ["/proc/out.png", "out_####.png", "out.gif", "out", "missing/out.png",
                                                     ".", "out.PNG", "o\nut.png", "out.mp4"]))
    options = ["-o", output]
    if draw(st.integers(0, 9)) == 0:
        options += ["--width", draw(st.sampled_from(["0", "-1", "abc", "1", "24", "16385", "99999999999999999999",
                                                     "1e3", " 8", "٣"])),
                    "--height", draw(st.sampled_from(["12", "0", "1", "2.5"]))]
    else:
        options += SIZE
    if draw(st.integers(0, 9)) == 0:
        options += ["--samples", draw(st.sampled_from(["1", "4", "2", "x", "-4"]))]
    if draw(st.integers(0, 3)) == 0:
        options.append("--stats")
    if draw(st.integers(0, 9)) == 0:
        options += ["--frames", draw(st.sampled_from(
            ["0:2", "1", "0:99999999999999999999999", "5:3", "-1:2", "a:b", "", "0:1:2", "0:1000001",
             "999999:1000000", "1_0", " 2 ", "0:\u0663"]))]
    if draw(st.integers(0, 9)) == 0:
        options.append("--reference")
        if draw(st.booleans()):
            options += ["--supersample", draw(st.sampled_from(["1", "2", "0", "65", "x"]))]
    if draw(st.integers(0, 14)) == 0:
        options += ["--device", draw(st.sampled_from(["llvmpipe", "no such device", "\n", "a\u2028b"]))]
    expect = "out.png" if output == "out.png" and "--frames" not in options else None
    return options, expect


@st.composite
def schema_cases(draw) -> Case:
    clean = draw(st.booleans())
    scene = draw(scene_dicts(clean))
    options, expect = draw(render_options(clean))
    return Case(["render", "scene.toml", *options], {"scene.toml": toml_text(scene).encode(), **_support_files()},
                fifos=("fifo.png",), expect_png=expect, label="schema " + ("clean" if clean else "dirty"))


@st.composite
def mutation_cases(draw) -> Case:
    text = draw(mutated_text())
    options, expect = draw(render_options(draw(st.booleans())))
    return Case(["render", "scene.toml", *options], {"scene.toml": text, **_support_files()},
                fifos=("fifo.png",), expect_png=expect, label="mutation")


@st.composite
def file_cases(draw) -> Case:
    """The scene argument is not a scene file: a FIFO, a device, a folder, nothing,
    a file of other bytes."""
    kind = draw(st.sampled_from(["fifo", "/dev/zero", "/dev/null", "folder", "missing", "binary", "empty",
                                 "bom", "long name", "nul"]))
    files: dict[str, bytes] = {}
    fifos: tuple[str, ...] = ()
    scene = "scene.toml"
    if kind == "fifo":
        fifos = (scene,)
    elif kind.startswith("/dev/"):
        scene = kind
    elif kind == "folder":
        files = {"scene.toml/inside": b""}
    elif kind == "binary":
        files = {scene: draw(st.binary(max_size=200))}
    elif kind == "empty":
        files = {scene: b""}
    elif kind == "bom":
        files = {scene: b"\xef\xbb\xbf" + b'[[object]]\nsurface = "sphere"\n'}
    elif kind == "long name":
        scene = "x" * 5000 + ".toml"
    elif kind == "nul":
        scene = "\udcff.toml"
    expect = "out.png" if kind in ("empty", "bom") else None
    return Case(["render", scene, "-o", "out.png", *SIZE], files, fifos=fifos, expect_png=expect, label=f"file {kind}")


def cases() -> st.SearchStrategy:
    return st.one_of(schema_cases(), schema_cases(), mutation_cases(), mutation_cases(), file_cases())
