"""A batch as jobs and chunks: which scenes, variants and frames a render means, and
their output files. Nothing here renders or imports Dask.

A *job* is one scene (a file, or a variant of it in a ``--sweep``) and its frames;
a *chunk* is a run of consecutive frames of one job, the unit of work a task renders
on one warm Renderer. Every job is loaded, and every frame of it evaluated
(``scene_at``), here on the client before anything renders, so a bad scene or frame
stops the batch with one SceneError naming both and nothing written.

A job carries its scene pickled (``payload``): a worker needs no scene file, only the
files the scene reads itself (textures, meshes) at the same paths.
"""
from __future__ import annotations

import dataclasses
import hashlib
import os
import pickle
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from .errors import SceneError
from .scene import Scene, as_scene, load_scene, parse_frame_range, scene_at, with_overrides

MAX_SWEEP = 100_000        # values of one --sweep (each a scene to load and check)
_HASHES = re.compile(r"#+")


class Sweep(NamedTuple):
    """``--sweep key.path=START:STOP:COUNT``: the key, the values (numpy.linspace, STOP
    included) and each value as the TOML text of its override."""
    text: str
    key: str
    values: tuple[float | int, ...]
    texts: tuple[str, ...]

    @property
    def digits(self) -> int:
        """The width of ``{sweep}``: the digits of COUNT - 1."""
        return len(str(len(self.values) - 1))


def parse_sweep(text: str) -> Sweep:
    """``"camera.fov=20:60:5"`` -> Sweep; a SceneError naming ``--sweep`` if it is not one.
    The values are ints when START, STOP and the step are integers, else floats."""
    where = f"--sweep {text}"
    key, equals, spec = text.partition("=")
    key = key.strip()
    parts = spec.split(":")
    if not equals or not key or len(parts) != 3:
        raise SceneError(f"{where}: must be KEY.PATH=START:STOP:COUNT", hint="e.g. --sweep camera.fov=20:60:5")
    try:
        count = int(parts[2])
    except ValueError:
        raise SceneError(f"{where}: COUNT must be an integer, got {parts[2]!r}") from None
    if not 1 <= count <= MAX_SWEEP:
        raise SceneError(f"{where}: COUNT must be in [1, {MAX_SWEEP}], got {count}")
    ends = [_number(where, name, part) for name, part in (("START", parts[0]), ("STOP", parts[1]))]
    start, stop = ends
    integer = all(isinstance(e, int) for e in ends) and (count == 1 or (stop - start) % (count - 1) == 0)
    if integer:
        step = 0 if count == 1 else (stop - start) // (count - 1)
        values: tuple = tuple(int(start + i * step) for i in range(count))
        texts = tuple(str(v) for v in values)
    else:
        values = tuple(float(v) for v in np.linspace(float(start), float(stop), count))
        texts = tuple(repr(v) for v in values)
    from .overrides import parse_override

    probe = f"{key}={texts[0]}"
    try:
        parse_override(probe)            # the key path is checked before any scene loads
    except SceneError as error:
        raise SceneError(error.message.replace(f"-D {probe}", where, 1), hint=error.hint) from None
    return Sweep(text, key, values, texts)


def _number(where: str, name: str, text: str) -> int | float:
    text = text.strip()
    try:
        return int(text)
    except ValueError:
        pass
    try:
        value = float(text)
    except ValueError:
        raise SceneError(f"{where}: {name} must be a number, got {text!r}") from None
    if not np.isfinite(value):
        raise SceneError(f"{where}: {name} must be finite, got {text!r}")
    return value


@dataclasses.dataclass(eq=False)
class SceneJob:
    """One scene of a batch and its frames. ``frames`` None: the scene as loaded, one
    image (a plain render). ``output``: the job's output path with {name} and {sweep}
    filled in (``####`` left for the frame), None when the batch returns images."""
    name: str                       # {name}: the scene file's stem, or the API's name
    label: str                      # the scene in messages: its file, and the sweep value
    frames: range | None
    output: str | None
    payload: bytes                  # the scene, pickled
    token: str                      # a digest of payload: a worker's cache key
    sweep: int | None = None
    scene: Scene | None = dataclasses.field(default=None, repr=False)   # in this process only

    def __getstate__(self) -> dict:
        return {**self.__dict__, "scene": None}     # a worker gets the payload, not this object

    def frame_list(self) -> list[int | None]:
        return [None] if self.frames is None else list(self.frames)

    def output_path(self, frame: int | None) -> str:
        """The file of ``frame`` (the output itself without a frame pattern)."""
        assert self.output is not None
        if frame is None or not _HASHES.search(os.path.basename(self.output)):
            return self.output
        from .animation import frame_path

        return str(frame_path(self.output, frame))


def make_job(name: str, scene: Scene, *, label: str | None = None, frames: range | None = None,
             output: str | None = None, sweep: int | None = None) -> SceneJob:
    """A job of ``scene``, every frame checked first (SceneError naming scene and frame)."""
    label = label or scene.source or name
    check_frames(scene, frames, label)
    payload = pickle.dumps(scene, protocol=pickle.HIGHEST_PROTOCOL)
    token = hashlib.blake2b(payload, digest_size=16).hexdigest()
    return SceneJob(name=name, label=label, frames=frames, output=output, payload=payload, token=token,
                    sweep=sweep, scene=scene)


def check_frames(scene: Scene, frames: range | None, label: str) -> None:
    """Evaluate ``scene`` at every frame: a frame whose values are out of their limits is
    a SceneError naming the scene and the frame."""
    if frames is None:
        return
    for frame in frames:
        try:
            scene_at(scene, frame)
        except SceneError as error:
            raise at_frame(error, label, frame) from None


def at_frame(error: SceneError, label: str, frame: int | None) -> SceneError:
    """``error`` naming the frame (and the scene, if it does not name it already)."""
    where = "" if frame is None else f" at frame {frame}"
    scene = f" in {label}" if not error.file else "" if label == error.file else f" ({label})"
    return SceneError(f"{error.message}{where}{scene}", file=error.file, line=error.line,
                      key_path=error.key_path, hint=error.hint)


def chunks(jobs: Sequence[SceneJob], chunk_frames: int) -> list[tuple[int, list[int | None]]]:
    """(job index, consecutive frames) of at most ``chunk_frames`` frames, in key order."""
    if chunk_frames < 1:
        raise SceneError(f"chunk_frames must be >= 1, got {chunk_frames}")
    out = []
    for index, job in enumerate(jobs):
        frames = job.frame_list()
        out.extend((index, frames[i:i + chunk_frames]) for i in range(0, len(frames), chunk_frames))
    return out


def file_jobs(paths: Sequence[str], output: str, *, frames: str | None = None, defines: Sequence[str] = (),
              sweep: str | None = None, width: int | None = None, height: int | None = None,
              samples: int | None = None, aovs: Sequence[str] = ()) -> list[SceneJob]:
    """The jobs of ``vkpipe render PATHS -o OUTPUT ...``: each scene file (each sweep value
    of it) loaded with the overrides, its output checked, every frame evaluated."""
    from .outputs import check_output

    swept = parse_sweep(sweep) if sweep else None
    named = named_outputs(paths, output)
    if swept is not None and len(swept.values) > 1 and "{sweep}" not in output:
        raise SceneError(f"-o {output!r} must hold {{sweep}} for a sweep of {len(swept.values)} values "
                         "(e.g. out/{name}_{sweep}.png)")
    frame_range = range(*parse_frame_range(frames)) if frames is not None else None
    pattern = bool(_HASHES.search(os.path.basename(output)))
    variants: list[tuple[int | None, str | None]] = [(None, None)]
    if swept is not None:
        variants = [(i, f"{swept.key}={text}") for i, text in enumerate(swept.texts)]
    jobs = []
    for path, named_output in zip(paths, named):
        stem = os.path.splitext(os.path.basename(path))[0]
        for index, override in variants:
            label = path if index is None else f"{path}, --sweep value {index} ({override})"
            scene = _load_variant(path, defines, override, swept)
            scene = with_overrides(scene, width=width, height=height, samples=samples)
            out = named_output
            if index is not None:
                out = out.replace("{sweep}", f"{index:0{swept.digits}d}")
            job_frames = frames_of_job(scene, frame_range, pattern, out)
            first = out if job_frames is None or not pattern else _first_file(out, job_frames)
            check_output(first, aovs)
            jobs.append(make_job(stem, scene, label=label, frames=job_frames, output=out, sweep=index))
    check_distinct_files(jobs, aovs)
    return jobs


def named_outputs(paths: Sequence[str], output: str) -> list[str]:
    """``output`` with ``{name}`` replaced by each scene file's stem; a SceneError when
    several scenes would share it (no ``{name}``, or two files of one stem)."""
    if len(paths) > 1 and "{name}" not in output:
        raise SceneError(f"-o {output!r} must hold {{name}} for {len(paths)} scenes (e.g. out/{{name}}.png)")
    seen: dict[str, str] = {}
    outputs = []
    for path in paths:
        out = output.replace("{name}", os.path.splitext(os.path.basename(path))[0])
        if out in seen:
            raise SceneError(f"{seen[out]} and {path} would both write {out!r}: their files have the same name")
        seen[out] = path
        outputs.append(out)
    return outputs


def frames_of_job(scene: Scene, frame_range: range | None, pattern: bool, output: str | None) -> range | None:
    """The frames a job renders: ``frame_range``; with none and a frame pattern in the
    output, the scene's [animation] range (one frame for a still scene). Several frames
    to an output without a pattern are refused."""
    frames = frame_range
    if frames is None and pattern:
        frames = scene.animation.frames if scene.animation is not None else range(0, 1)
    if output is not None and frames is not None and len(frames) > 1 and not pattern:
        raise SceneError(f"output {output!r} holds one frame; for {len(frames)} frames use a "
                         "pattern such as out_####.png")
    return frames


def _first_file(pattern: str, frames: range) -> str:
    from .animation import frame_path

    return str(frame_path(pattern, frames[0]))


def _load_variant(path: str, defines: Sequence[str], override: str | None, swept: Sweep | None) -> Scene:
    overrides = [*defines, override] if override else list(defines)
    try:
        return load_scene(path, overrides=overrides)
    except SceneError as error:
        if override is None or f"-D {override}" not in error.message:
            raise
        message = error.message.replace(f"(set by -D {override})", f"(set by --sweep {swept.text}: {override})")
        message = message.replace(f"-D {override}", f"--sweep {swept.text} ({override})")
        raise SceneError(message, file=error.file, line=error.line, key_path=error.key_path,
                         hint=error.hint) from None


def api_jobs(scenes: Any, *, frames: Any = None, output: str | None = None,
             aovs: Sequence[str] = ()) -> list[SceneJob]:
    """The jobs of ``render_many(scenes, frames=..., output=...)``: ``scenes`` a Scene, a path,
    a sequence of them, or a mapping name -> Scene or path. ``frames``: None (each scene as
    given, one image; with a frame pattern in ``output``, its [animation] range), a range,
    (start, stop), "START:STOP" or an int."""
    named = _named_scenes(scenes)
    frame_range = _frame_range(frames)
    pattern = output is not None and bool(_HASHES.search(os.path.basename(output)))
    if output is not None and len(named) > 1 and "{name}" not in output:
        raise SceneError(f"output {output!r} must hold {{name}} for {len(named)} scenes")
    jobs = []
    for name, scene in named:
        out = output.replace("{name}", name) if output is not None else None
        job_frames = frames_of_job(scene, frame_range, pattern, out)
        if out is not None:
            from .outputs import check_output

            check_output(_first_file(out, job_frames) if pattern else out, aovs)
        jobs.append(make_job(name, scene, label=scene.source or name, frames=job_frames, output=out))
    if output is not None:
        check_distinct_files(jobs, aovs)
    return jobs


def check_distinct_files(jobs: Sequence[SceneJob], aovs: Sequence[str] = ()) -> None:
    """A SceneError when two frames of the batch (of two scenes, or AOV files and images)
    would write the same file: out/f##.png gives f's frame 100 and f1's frame 0 one name."""
    from .outputs import output_files, parse_aovs

    aovs = parse_aovs(aovs)
    writers: dict[str, tuple[SceneJob, int | None]] = {}
    for job in jobs:
        for frame in job.frame_list():
            for path in output_files(job.output_path(frame), aovs):
                where = os.path.abspath(path)
                other = writers.setdefault(where, (job, frame))
                if other != (job, frame):
                    raise SceneError(f"{_frame_label(*other)} and {_frame_label(job, frame)} would both write "
                                     f"{str(path)!r}", hint="give -o a pattern that keeps them apart "
                                     "(e.g. out/{name}_####.png)")


def _frame_label(job: SceneJob, frame: int | None) -> str:
    return job.label if frame is None else f"{job.label} frame {frame}"


def _named_scenes(scenes: Any) -> list[tuple[str, Scene]]:
    if isinstance(scenes, Mapping):
        items = [(str(name), value) for name, value in scenes.items()]
    elif isinstance(scenes, (Scene, str, os.PathLike)):
        items = [(None, scenes)]
    else:
        items = [(None, value) for value in scenes]
    named = []
    for position, (name, value) in enumerate(items):
        scene = as_scene(value)
        if name is None:
            name = Path(os.fsdecode(value)).stem if isinstance(value, (str, os.PathLike)) else (
                Path(scene.source).stem if scene.source else f"scene{position}")
        named.append((name, scene))
    names = [name for name, _ in named]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise SceneError(f"two scenes are named {twice[0]!r}: give a mapping name -> scene")
    return named


def _frame_range(frames: Any) -> range | None:
    if frames is None or isinstance(frames, range):
        return frames
    if isinstance(frames, str):
        return range(*parse_frame_range(frames, key_path="frames"))
    if isinstance(frames, int):
        return range(frames, frames + 1)
    start, stop = frames
    return range(*parse_frame_range(f"{int(start)}:{int(stop)}", key_path="frames"))
