"""The validated scene's types and the limits the loader enforces.

The dataclasses here are what ``vkpipe.scene.load_scene`` returns; the
constants are the limits of docs/scene-format.md ("Limits"). The loader is
split over the ``vkpipe.scene_*`` modules; ``vkpipe.scene`` is its public face
and re-exports every name here.
"""
from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping, Sequence
from collections.abc import Set as AbstractSet
from dataclasses import dataclass, field
from typing import Any, NamedTuple

from .shading import MODELS
from .shapes import SHAPES, Surface
from .transparency import MODES as TRANSPARENCY

Vec3 = tuple[float, float, float]

MAX_VERTEX_BYTES = 1 << 30   # cap on one object's vertex buffer
DEFAULT_MEMORY_BUDGET = 1 << 30   # [image] memory_budget: vertex + index bytes of a whole scene
MAX_IMAGE_SIZE = 16384       # lavapipe's maxImageDimension2D

# Limits checked when a scene loads (docs/scene-format.md, "Limits"), so that a
# scene that loads also renders: each is reported with its line, not later.
MAX_SCENE_BYTES = 16 << 20   # a scene file; larger is refused before it is read
MAX_LIGHTS = 16              # the light array of shaders_glsl/common.glsl (tests/test_spirv.py)
MAX_OBJECTS = 100_000
MAX_MATERIALS = 100_000
MAX_FRAME = 1_000_000        # frame numbers: 0 <= start < stop <= MAX_FRAME
MIN_NEAR = 1e-6              # camera.near; far is bounded by MAX_MAGNITUDE
# camera.fov: the projection's 1/tan(fov/2) must stay a finite float32 (a tiny fov is
# valid: the auto rule then picks the finest grid the memory budget allows).
MIN_FOV = 1e-30              # degrees
MAX_CHECKER = 65536          # checker squares along u or v
# [animation] fps: a GIF stores a frame's duration in centiseconds in 16 bits.
MIN_FPS, MAX_FPS = 0.01, 1000.0

# The shading models when this module loaded; the loader reads vkpipe.shading.MODELS,
# so a model registered later is accepted too.
DEPTH_FORMATS = ("d16", "d24", "d32f")
DEPTH_MODES = ("standard", "reversed", "reversed_infinite")
CULL_MODES = ("back", "front", "none")
INTERPOLATIONS = ("perspective", "affine")
MAX_PEEL_LAYERS = 64
NORMAL_TRANSFORMS = ("inverse_transpose", "model")
# [image] path: how opaque objects are shaded. "forward" shades each fragment as it is
# rasterized; "deferred" rasterizes a visibility pass first and shades each covered pixel
# once, from the exact surface (the objects that allow it: vkpipe.path_choice); "auto"
# chooses per object and frame from the estimated pixels per triangle.
IMAGE_PATHS = ("auto", "forward", "deferred")


class _ParameterDefaults(Mapping[str, Mapping[str, float]]):
    """Each shape's parameters and their defaults, read from the shape registry when
    asked (a registered shape appears too)."""

    def __getitem__(self, surface: str) -> Mapping[str, float]:
        return {key: spec.default for key, spec in SHAPES[surface].parameters.items()}

    def __iter__(self) -> Iterator[str]:
        return iter(SHAPES)

    def __len__(self) -> int:
        return len(SHAPES)


class _MinimumGrids(Mapping[str, tuple[int, int]]):
    """Each shape's smallest fixed tessellation [M, N] (its ``min_grid``)."""

    def __getitem__(self, surface: str) -> tuple[int, int]:
        return tuple(SHAPES[surface].min_grid)

    def __iter__(self) -> Iterator[str]:
        return iter(SHAPES)

    def __len__(self) -> int:
        return len(SHAPES)


class _ClosedShapes(AbstractSet[str]):
    """The shapes that enclose a volume: their cull default is "back"."""

    def __contains__(self, surface: object) -> bool:
        cls = SHAPES.get(surface) if isinstance(surface, str) else None
        return cls is not None and cls.closed

    def __iter__(self) -> Iterator[str]:
        return (name for name, cls in SHAPES.items() if cls.closed)

    def __len__(self) -> int:
        return sum(1 for _ in self)


class _Names(Sequence[str]):
    """The names of a registry's definitions in listing order (a registered one appears too)."""

    def __init__(self, registry: Mapping[str, Any]) -> None:
        self._registry = registry

    def __getitem__(self, index):
        return tuple(self._registry)[index]

    def __iter__(self) -> Iterator[str]:
        return iter(tuple(self._registry))

    def __len__(self) -> int:
        return len(self._registry)

    def __contains__(self, name: object) -> bool:
        return name in self._registry

    def __eq__(self, other: object) -> bool:
        return tuple(self) == other if isinstance(other, tuple) else NotImplemented

    def __repr__(self) -> str:
        return repr(tuple(self))


class _SingleSampleModes(AbstractSet[str]):
    """The modes that composite in extra single-sample passes, so refuse MSAA."""

    def __contains__(self, mode: object) -> bool:
        policy = TRANSPARENCY.get(mode) if isinstance(mode, str) else None
        return policy is not None and policy.single_sample

    def __iter__(self) -> Iterator[str]:
        return (name for name, policy in TRANSPARENCY.items() if policy.single_sample)

    def __len__(self) -> int:
        return sum(1 for _ in self)


# How translucent objects are composited (see docs/scene-format.md, "Transparency"):
# live views of vkpipe.transparency.MODES.
TRANSPARENCY_MODES: Sequence[str] = _Names(TRANSPARENCY)
# The shading models' names: a live view of vkpipe.shading.MODELS.
SHADINGS: Sequence[str] = _Names(MODELS)
SINGLE_SAMPLE_TRANSPARENCY: AbstractSet[str] = _SingleSampleModes()

# The shape registry's definitions, by their older names (live views of vkpipe.shapes.SHAPES).
SURFACE_PARAMETERS: Mapping[str, Mapping[str, float]] = _ParameterDefaults()
MIN_TESSELLATION: Mapping[str, tuple[int, int]] = _MinimumGrids()
CLOSED_SURFACES: AbstractSet[str] = _ClosedShapes()


@dataclass(frozen=True)
class ImageSettings:
    """``[image]``: the output picture and how it is drawn."""
    width: int = 640
    height: int = 480
    background: Vec3 = (0.0, 0.0, 0.0)
    samples: int = 1            # 1 or 4
    tolerance: float = 0.5      # pixels, > 0
    depth: str = "d32f"         # "d16" | "d24" | "d32f"
    depth_mode: str = "standard"  # "standard" | "reversed" | "reversed_infinite"
    alpha: bool = False
    srgb: bool = False
    bits: int = 8               # PNG output: 8 or 16 bits per sample (EXR is always float32)
    transparency: str = "sorted"  # a name in vkpipe.transparency.MODES: "sorted", "unsorted", "oit", "peel"
    peel_layers: int = 8          # depth-peeling layers, 1 … MAX_PEEL_LAYERS
    normal_transform: str = "inverse_transpose"  # "inverse_transpose" | "model" (the known failure)
    # Bytes of vertex and index data the whole scene may use (DEFAULT_MEMORY_BUDGET unless
    # `memory_budget` or VKPIPE_MEMORY_BUDGET says otherwise); see mesh_bytes().
    memory_budget: int = DEFAULT_MEMORY_BUDGET
    path: str = "auto"          # IMAGE_PATHS: "auto" | "forward" | "deferred"


@dataclass(frozen=True)
class Camera:
    """``[camera]``: a pinhole camera (lookAt, vertical field of view in degrees, clip planes)."""
    eye: Vec3 = (0.0, 0.0, 5.0)
    lookat: Vec3 = (0.0, 0.0, 0.0)
    vup: Vec3 = (0.0, 1.0, 0.0)
    fov: float = 40.0
    near: float = 1.0
    far: float = 20.0


@dataclass(frozen=True)
class Light:
    """One ``[[light]]``: a point light or a directional one, with emitted and ambient radiance."""
    position: Vec3 | None       # exactly one of position / direction is set
    direction: Vec3 | None      # toward the light, unit length
    Le: Vec3 = (1.0, 1.0, 1.0)
    La: Vec3 = (0.1, 0.1, 0.1)


@dataclass(frozen=True)
class Material:
    """A material: Blinn-Phong coefficients, shading method, texture, opacity."""
    kd: Vec3 = (0.8, 0.3, 0.2)
    ks: Vec3 = (0.5, 0.5, 0.5)
    ka: Vec3 = (0.2, 0.2, 0.2)
    shininess: float = 50.0
    shading: str = "phong"
    texture: str | None = None  # None, "checker", or an absolute path to a readable file
    checker: tuple[int, int] = (8, 4)
    interpolation: str = "perspective"
    opacity: float = 1.0
    name: str = ""              # the [material.NAME] table name; "" for inline/default


@dataclass(frozen=True)
class Rotation:
    """A rotation by ``angle`` degrees about ``axis`` (right-handed)."""
    axis: Vec3 = (0.0, 1.0, 0.0)  # non-zero; transforms normalizes it
    angle: float = 0.0            # degrees


@dataclass(frozen=True)
class SceneObject:
    """One ``[[object]]``: a parametric surface, its tessellation, material and T·R·S transform."""
    surface: str
    params: dict[str, float]      # every parameter of the surface, defaults filled in
    tessellation: str | tuple[int, int]  # "auto" or (M, N)
    material: Material
    cull: str                     # resolved: "back" | "front" | "none"
    scale: Vec3 = (1.0, 1.0, 1.0)
    rotate: Rotation = Rotation()
    translate: Vec3 = (0.0, 0.0, 0.0)
    index: int = 0                # position in the [[object]] array

    @property
    def shape(self) -> Surface:
        """The surface as an instance of its shape: made once, when the scene loads (or,
        for an object built in code, on first use, validating ``params`` as the loader does)."""
        shape = self.__dict__.get("_shape")
        if shape is None:
            from .surfaces import make_surface

            shape = self.__dict__["_shape"] = make_surface(self.surface, self.params)
        return shape


@dataclass(frozen=True)
class Scene:
    """A validated scene: what ``load_scene`` returns and ``Renderer.render`` draws."""
    image: ImageSettings
    camera: Camera
    lights: tuple[Light, ...]     # never empty once loaded: the default light is filled in
    objects: tuple[SceneObject, ...]
    materials: dict[str, Material] = field(default_factory=dict)
    source: str | None = None
    animation: "Animation | None" = None   # set when any value is an expression of frame / t


class Binding(NamedTuple):
    """A value written as an expression of frame / t, or holding one (a vector with an
    expression component, a rotate table): what ``scene_at`` parses again at each frame."""
    path: str                       # its key path, for errors
    key: str                        # the field, surface parameter or material field it sets
    parse: Callable[..., Any] | None   # the value parser that validated it: (reader, path, raw) -> value
    raw: Any                        # the value as written
    # Of an object: "" sets a field, "params" a surface parameter, "material" a field of its
    # inline material; "named" says it uses the animated named material ``raw`` (parse is None).
    part: str = ""


@dataclass(frozen=True)
class SceneBindings:
    """Every binding of a scene, by what it sets, each in file order (so that the first
    error at a frame is the one first in the file, as when the file loads)."""
    image: tuple[Binding, ...] = ()
    camera: tuple[Binding, ...] = ()
    camera_table: Mapping[str, Any] = field(default_factory=dict)   # [camera] as written, for messages
    materials: Mapping[str, tuple[Binding, ...]] = field(default_factory=dict)   # by material name
    lights: Mapping[int, tuple[Binding, ...]] = field(default_factory=dict)      # by light index
    objects: Mapping[int, tuple[Binding, ...]] = field(default_factory=dict)     # by object index
    default_light: bool = False     # the scene has no [[light]]: its light sits at camera.eye
    base_dir: str | None = None
    text: str = ""                  # the TOML source, for the line of an error
    compiled: dict[str, Any] = field(default_factory=dict)   # expression text -> compiled expression

    def __getstate__(self) -> dict[str, Any]:
        # The compiled expressions are closures, which do not pickle, and only a cache:
        # a copy in another process (a Dask worker) compiles them again on first use.
        return {**self.__dict__, "compiled": {}}


@dataclass(frozen=True)
class Animation:
    """``[animation]``: the frame range and rate, and the scene's expressions, to
    evaluate them at another frame (see ``scene_at``)."""
    start: int = 0                # first frame (inclusive)
    stop: int = 1                 # last frame + 1
    fps: float = 30.0             # t = frame / fps
    bindings: SceneBindings = field(default_factory=SceneBindings, repr=False, compare=False)

    @property
    def frames(self) -> range:
        return range(self.start, self.stop)
