"""Stability studies: where the seed's methods fail, measured.

``vkpipe study NAME [-o DIR] [--quick] [--size PX] [--scene FILE]`` runs one study, ``vkpipe study all``
every one. Each renders its sweep on one warm Renderer, compares every image
with the exact ray-cast reference (vkpipe.reference) -- or, for z-fighting,
with the known answer (the nearer plane must win everywhere) -- and writes
``NAME.csv`` and ``NAME.png`` into the output folder (default: the current
folder). docs/stability.md collects the results.

Errors are in 8-bit levels (1/255): the mean absolute error per channel over
the pixels both images cover, outside a ±1 px band around the reference
silhouette (``vkpipe.compare.compare_with_reference``), unless a study says
otherwise.

Studies, in the order ``all`` runs them:

- ``zfight``: two parallel planes δ apart, tilted 30°, around view distance
  z = 500 with far = 1000, far/near 10 … 10⁶, depth d16/d24/d32f × standard /
  reversed / reversed_infinite: the fraction of pixels where the far plane
  wins, against the prediction from the format's depth step (per pixel,
  P(both depths round to the same value) = max(0, 1 − ΔD/q)).
- ``normals``: an ellipsoid with M⁻ᵀ and with M against the reference.
- ``translucency``: unsorted / sorted / oit / peel on two intersecting
  spheres and a self-overlapping torus: error and ms per frame.
- ``affine``: a checker plane at grazing angles 10°–80°, affine and
  perspective-correct texture coordinates.
- ``gouraud``: a sphere with shininess 200: peak and mean error against
  tessellation, gouraud vs phong.
- ``degenerate``: NaN/non-unit normals in every surface's vertex buffer
  (sphere poles, cone apex, Möbius seam) and the error near those points
  against elsewhere.
- ``behind``: the camera flying through a sphere and a torus (both faces
  drawn, the near plane cutting them): every frame against the reference.
- ``culling``: the flag with cull back/front/none from both sides: which
  pixels vanish.
- ``faceting``: silhouette (IoU) and shading error against triangle count.
"""
from __future__ import annotations

import difflib
import time
from pathlib import Path
from typing import Callable, Sequence

from ..errors import SceneError
from ..imageio import write_atomically
from .study_common import log
from .study_depth import study_zfight
from .study_geometry import study_behind, study_culling, study_degenerate, study_translucency
from .study_shading import study_affine, study_faceting, study_gouraud, study_normals

STUDIES: dict[str, Callable] = {
    "zfight": study_zfight,
    "normals": study_normals,
    "translucency": study_translucency,
    "affine": study_affine,
    "gouraud": study_gouraud,
    "degenerate": study_degenerate,
    "behind": study_behind,
    "culling": study_culling,
    "faceting": study_faceting,
}
# The studies that also run on a scene of the user's (``--scene FILE``); the others
# build scenes whose right answer is known, which is their point.
SCENE_STUDIES = ("translucency",)


def resolve(name: str) -> list[str]:
    """The study names ``name`` stands for (``all`` = every one); SceneError otherwise."""
    if name == "all":
        return list(STUDIES)
    if name in STUDIES:
        return [name]
    close = difflib.get_close_matches(name, list(STUDIES) + ["all"], n=1)
    raise SceneError(f"unknown study {name!r}; expected one of {', '.join(STUDIES)}, all",
                     hint=f"did you mean {close[0]!r}?" if close else None)


def check_scene_studies(names: Sequence[str]) -> None:
    """SceneError unless every study ``names`` stand for can take the user's scene."""
    for name in (s for n in names for s in resolve(n)):
        if name not in SCENE_STUDIES:
            raise SceneError(f"study {name!r} builds its own scenes (their right answer is known); "
                             f"--scene works with {', '.join(SCENE_STUDIES)}")


def run(names: Sequence[str], out_dir: str | Path = ".", *, quick: bool = False,
        size: int | None = None, renderer=None, scene=None, client=None) -> dict[str, dict]:
    """Run the named studies on one warm Renderer (made here unless given), writing
    into ``out_dir`` (default: the current folder); with ``scene`` (a loaded
    Scene), on that scene, for the studies of SCENE_STUDIES only.

    With ``client`` (a distributed.Client), each study is one task on the workers, on the
    Renderer its worker keeps; it writes into a folder of its own there and returns the
    files' bytes, which are written here: the same CSV and PNG files as without a client,
    apart from what a study times (translucency's ms per frame)."""
    selected = [s for name in names for s in resolve(name)]
    if scene is not None:
        check_scene_studies(selected)
    if renderer is not None and client is not None:
        raise ValueError("studies.run takes a renderer or a client, not both")
    from ..extras import check

    # Before the first study renders anything: each ends in a chart.
    check("matplotlib", purpose="vkpipe study")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    results: dict[str, dict] = {}
    extra = {} if scene is None else {"scene": scene}

    if client is not None:
        from .on_client import run_in_order

        for name in selected:
            log(f"{name}: sent to the workers{' (quick)' if quick else ''}")
        start = time.perf_counter()
        done = run_in_order(client, study_task, [(name, quick, size, extra) for name in selected],
                            label="study")
        for name, (result, files) in zip(selected, done):
            for file_name, data in files.items():
                write_atomically(out / file_name, lambda handle, data=data: handle.write(data))
            results[name] = result
            log(f"{name}: {result['headline']} ({time.perf_counter() - start:.1f} s since sent) -> "
                f"{out / (name + '.csv')}, {out / (name + '.png')}")
        return results

    def go(r) -> None:
        for name in selected:
            start = time.perf_counter()
            log(f"{name}: running{' (quick)' if quick else ''}")
            results[name] = STUDIES[name](r, out, quick=quick, size=size, **extra)
            log(f"{name}: {results[name]['headline']} ({time.perf_counter() - start:.1f} s) -> "
                f"{out / (name + '.csv')}, {out / (name + '.png')}")

    if renderer is not None:
        go(renderer)
    else:
        from ..renderer import Renderer

        with Renderer() as r:
            go(r)
    return results


def study_task(name: str, quick: bool, size: int | None, extra: dict) -> tuple[dict, dict[str, bytes]]:
    """One study on a Dask worker, on the Renderer that worker keeps: (its result, the
    bytes of every file it wrote, by name). Vulkan validation messages fail it."""
    import tempfile

    from ..errors import VkpipeError
    from .on_client import checked, unchecked_from, worker_renderer

    renderer = worker_renderer()
    before = unchecked_from(renderer)       # the renderer's creation counts on its first task
    try:
        with tempfile.TemporaryDirectory(prefix=f"vkpipe-study-{name}-") as folder:
            result = STUDIES[name](renderer, Path(folder), quick=quick, size=size, **extra)
            files = {path.name: path.read_bytes() for path in sorted(Path(folder).iterdir()) if path.is_file()}
        messages = renderer.validation_messages[before:]
    finally:
        checked(renderer)
    if messages:
        raise VkpipeError(f"study {name}: {len(messages)} Vulkan validation message(s): {messages[0]}")
    return result, files
