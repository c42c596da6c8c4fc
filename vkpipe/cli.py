"""The command line: a thin layer over the Python API.

Exit codes (the contract): 0 success, 2 bad input, 3 no usable Vulkan device
or driver failure, or a Dask cluster that cannot be reached or has lost every
worker, 130 interrupted, 1 anything else. Errors are one line on stderr; a
traceback only with VKPIPE_DEBUG=1.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import time
import warnings
from typing import Iterator, Sequence

from .errors import SceneError, VkpipeError, one_line

# numpy starts one OpenBLAS thread per core when it is imported, a large part of
# a cold start (docs/performance.md); vkpipe does no BLAS work. A user's own
# setting wins.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2, as for every bad input
        self.exit(2, one_line(f"vkpipe: {message} (see: {self.prog} --help)") + "\n")


def _parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="vkpipe", description="Render scene files with the classic 3D pipeline on Vulkan.")
    commands = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    render = commands.add_parser("render", help="render a scene file to a PNG")
    render.add_argument("scene", nargs="+", help="scene file(s) (TOML)")
    render.add_argument("-o", "--output", required=True,
                        help="output .png or .exr; for several frames out_####.png (or out.gif, out.mp4); "
                             "for several scenes a path with {name} (the scene file's name, e.g. "
                             "out/{name}.png); for a --sweep a path with {sweep} (the value's index)")
    render.add_argument("--frames", metavar="START:STOP",
                        help="render frames START..STOP-1 of an animated scene (default: its [animation] "
                             "range when the output is a pattern, GIF or MP4)")
    render.add_argument("--width", type=int, help="override [image] width")
    render.add_argument("--height", type=int, help="override [image] height")
    render.add_argument("--samples", type=int, help="override [image] samples (1 or 4)")
    render.add_argument("-D", dest="define", action="append", default=[], metavar="KEY.PATH=VALUE",
                        help="set any scene key as if the file said it, the value in TOML syntax "
                             "(-D camera.fov=30 -D \"object[1].material.kd=[1,0,0]\"); repeatable")
    render.add_argument("--sweep", metavar="KEY.PATH=START:STOP:COUNT",
                        help="render COUNT variants of each scene, KEY.PATH set to each of COUNT values from "
                             "START to STOP (both included), as -D would; {sweep} in -o is the value's index")
    render.add_argument("--aov", metavar="depth,normal,id,uv",
                        help="also write these layers: in the EXR, or beside a PNG as OUT.NAME.exr")
    _add_cluster_options(render)
    render.add_argument("--chunk-frames", type=int, metavar="N",
                        help="frames per task of a batch (default: vkpipe.batch.CHUNK_FRAMES)")
    render.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    render.add_argument("--stats", action="store_true", help="print timings and tessellation as JSON")
    render.add_argument("--device", help="substring of the Vulkan device name")
    render.add_argument("--reference", action="store_true",
                        help="render with the exact ray-cast reference (vkpipe.reference), not Vulkan")
    render.add_argument("--supersample", type=int, metavar="K",
                        help="with --reference: K x K rays per pixel, box filtered (default 1)")

    info = commands.add_parser("info", help="the Vulkan device in use, driver, limits")
    info.add_argument("--device", help="substring of the Vulkan device name")

    diff = commands.add_parser(
        "diff", help="compare two images (exit 0 pass, 1 fail, 2 bad input)",
        description="Compare image B against reference A: max per-channel difference, pixels over "
                    "the tolerance, mean absolute difference, FLIP mean. Passes when the fraction "
                    "of pixels over the tolerance is at most --max-fraction.")
    diff.add_argument("a", help="reference image (e.g. the golden)")
    diff.add_argument("b", help="image to check")
    # Defaults (None) come from vkpipe.compare, imported only when `diff` runs.
    diff.add_argument("--tolerance", type=float, metavar="LEVELS",
                      help="per-channel difference in 0-255 levels a pixel may have (default 3)")
    diff.add_argument("--max-fraction", type=float, metavar="F",
                      help="fraction of pixels allowed over the tolerance (default 0.001 = 0.1%%)")
    diff.add_argument("--window", type=int, default=0, choices=(0, 1),
                      help="1: VK-GL-CTS edge rule, a pixel passes if one within +-1 px of the "
                           "other image matches within the tolerance (default 0)")
    diff.add_argument("-o", "--output", metavar="DIFF.png",
                      help="write a picture: A | B | magnified difference map")
    study = commands.add_parser(
        "study", help="a stability study: measure where a method fails (docs/stability.md)",
        description="zfight, gouraud, faceting, affine, behind, degenerate, normals, translucency, "
                    "culling, or all: each writes NAME.csv and NAME.png")
    study.add_argument("name", help="the study, or all")
    study.add_argument("-o", "--output", default=".", metavar="DIR",
                       help="output folder (default: the current folder)")
    study.add_argument("--quick", action="store_true", help="a small sweep at a small size")
    study.add_argument("--size", type=int, help="image width and height (default per study)")
    study.add_argument("--scene", metavar="SCENE",
                       help="translucency: your scene file instead of the built-in scenes")
    _add_cluster_options(study)
    bench = commands.add_parser(
        "bench", help="accuracy against speed: sweep tessellation, shading and MSAA, chart the error",
        description="For each scene: fixed [M, N] tessellations and auto at tolerances 4..0.25 px, "
                    "shading gouraud, flat, phong, samples 1 and 4; triangles, frame time and the error "
                    "against the exact reference. Writes NAME.csv, NAME.png per scene and summary.md "
                    "(the Pareto proof). See docs/accuracy.md.")
    bench.add_argument("scenes", nargs="+", metavar="SCENE", help="scene file(s) (TOML)")
    bench.add_argument("-o", "--output", default="bench-accuracy", metavar="DIR",
                       help="output folder (default: bench-accuracy)")
    bench.add_argument("--quick", action="store_true", help="fewer points (a smoke run)")
    bench.add_argument("--frames", type=int, default=10, metavar="N",
                       help="timed renders per point, the median is reported (default 10)")
    bench.add_argument("--width", type=int, help="override [image] width")
    bench.add_argument("--height", type=int, help="override [image] height")
    bench.add_argument("--versus", metavar="M,N",
                       help="also time auto at 0.5 px against fixed [M, N] per object, frames interleaved")
    bench.add_argument("--device", help="substring of the Vulkan device name")
    _add_cluster_options(bench)
    return parser


def _add_cluster_options(parser: argparse.ArgumentParser) -> None:
    where = parser.add_mutually_exclusive_group()
    where.add_argument("-j", "--jobs", type=int, metavar="N",
                       help="render on N local worker processes (a Dask LocalCluster)")
    where.add_argument("--scheduler", metavar="ADDRESS",
                       help="render on the Dask cluster of this scheduler (tcp://HOST:8786)")


def _check_jobs(args: argparse.Namespace) -> None:
    if args.jobs is not None and args.jobs < 1:
        raise SceneError(f"--jobs must be >= 1, got {args.jobs}")


@contextlib.contextmanager
def _client(args: argparse.Namespace) -> Iterator[object]:
    """The Dask client of --jobs / --scheduler (None without either)."""
    _check_jobs(args)
    if args.jobs is None and args.scheduler is None:
        yield None
        return
    from .batch_dask import open_client, silence_logs

    silence_logs()
    with open_client(args.jobs, args.scheduler) as client:
        yield client


def _on_client(client) -> dict:
    return {} if client is None else {"client": client}


def _bench(args: argparse.Namespace) -> int:
    from .scene import load_scene

    if args.frames < 1:
        raise SceneError(f"--frames must be >= 1, got {args.frames}")
    versus = None
    if args.versus:
        try:
            versus = tuple(int(x) for x in args.versus.split(","))
            if len(versus) != 2 or min(versus) < 1:
                raise ValueError
        except ValueError:
            raise SceneError(f"--versus must be M,N with positive integers, got {args.versus!r}") from None
    for path in args.scenes:
        load_scene(path)            # bad input fails before any rendering
    out = os.path.abspath(args.output)
    if os.path.exists(out) and not os.path.isdir(out):
        raise SceneError(f"output {args.output!r} is not a folder")
    from .tools.accuracy import run

    with _client(args) as client:
        run(args.scenes, out, quick=args.quick, frames=args.frames, width=args.width, height=args.height,
            device=args.device, versus_grid=versus, **_on_client(client))
    return 0


def _render(args: argparse.Namespace) -> int:
    if args.chunk_frames is not None and args.chunk_frames < 1:
        raise SceneError(f"--chunk-frames must be >= 1, got {args.chunk_frames}")
    if args.reference or args.output.lower().endswith((".gif", ".mp4")):
        return _render_serial(args)
    from .batch import ValidationFailure, close_process_renderer, file_jobs, run_jobs
    from .outputs import parse_aovs

    if args.supersample is not None:
        raise SceneError("--supersample needs --reference (for MSAA use --samples)")
    _check_jobs(args)
    started = time.perf_counter()
    aovs = parse_aovs(args.aov)
    # Every scene, variant and frame is read and checked (and refused) before any renders.
    jobs = file_jobs(args.scene, args.output, frames=args.frames, defines=args.define, sweep=args.sweep,
                     width=args.width, height=args.height, samples=args.samples, aovs=aovs)
    single = len(jobs) == 1 and len(jobs[0].frame_list()) == 1
    written: list = []
    progress = None if args.quiet else ("bar" if sys.stderr.isatty() else "log")
    if args.jobs is not None or args.scheduler is not None:
        from .batch_dask import silence_logs

        silence_logs()
    try:
        measured = run_jobs(jobs, aovs=aovs, workers=args.jobs, scheduler=args.scheduler,
                            chunk_frames=args.chunk_frames, progress=progress, stats=args.stats and single,
                            device=args.device, written=written)
    except ValidationFailure as failure:
        for text in failure.messages:
            print(one_line(f"vkpipe: validation: {text}"), file=sys.stderr)
        raise VkpipeError(f"{len(failure.messages)} Vulkan validation message(s){failure.where}") from None
    finally:
        close_process_renderer()
    if args.stats:
        total_ms = round((time.perf_counter() - started) * 1e3, 3)
        if single:
            print(json.dumps({**measured[0][1], "process_ms": total_ms}))
        else:
            print(json.dumps({"frames": sum(len(job.frame_list()) for job in jobs),
                              "files": [str(p) for p in written], "total_ms": total_ms}))
    return 0


def _render_serial(args: argparse.Namespace) -> int:
    """--reference, a GIF or an MP4: one process, scene after scene."""
    from .scene import load_scene, with_overrides

    for option, given in (("--jobs", args.jobs), ("--scheduler", args.scheduler), ("--sweep", args.sweep),
                          ("--aov", None if args.reference else args.aov)):
        if given is not None:
            what = "--reference" if args.reference else "a .gif or .mp4 output"
            raise SceneError(f"{option} does not apply to {what} (write .png or .exr files)")
    from .batch_jobs import named_outputs

    paths = args.scene
    outputs = named_outputs(paths, args.output)
    scenes = [with_overrides(load_scene(path, overrides=args.define), width=args.width, height=args.height,
                             samples=args.samples) for path in paths]
    for scene, output in zip(scenes, outputs):
        code = _render_scene(argparse.Namespace(**{**vars(args), "output": output}), scene)
        if code:
            return code
    return 0


def _render_scene(args: argparse.Namespace, scene) -> int:
    from .imageio import check_output_path

    started = time.perf_counter()
    if args.supersample is not None and not args.reference:
        raise SceneError("--supersample needs --reference (for MSAA use --samples)")
    if args.supersample is not None and not 1 <= args.supersample <= 64:
        raise SceneError(f"--supersample must be between 1 and 64, got {args.supersample}")
    if args.frames is not None or _is_sequence_output(args.output):
        return _render_frames(args, scene)
    if args.aov or not args.output.lower().endswith(".png") or scene.image.bits != 8:
        # AOVs, an EXR, a 16-bit PNG: the reference's float layers, encoded by vkpipe.outputs.
        from .outputs import check_output, parse_aovs, reference_outputs, write_outputs

        aovs = parse_aovs(args.aov)
        check_output(args.output, aovs)
        with _output_errors(args.output):
            write_outputs(reference_outputs(scene, args.output, aovs, args.supersample or 1))
    else:
        check_output_path(args.output)
        # Traced and written band by band: memory stays bounded at any image size.
        from .reference.render import write_reference_png

        with _output_errors(args.output):
            write_reference_png(scene, args.output, args.supersample or 1)
    if args.stats:
        print(json.dumps({"reference": True, "supersample": args.supersample or 1,
                          "width": scene.image.width, "height": scene.image.height,
                          "total_ms": round((time.perf_counter() - started) * 1e3, 3)}))
    return 0


def _is_sequence_output(output: str) -> bool:
    return "#" in os.path.basename(output) or output.lower().endswith((".gif", ".mp4"))


def _render_frames(args: argparse.Namespace, scene) -> int:
    """Several frames of an animated scene: numbered PNGs, a GIF or an MP4."""
    from .animation import check_animation_output, render_animation
    from .scene import parse_frame_range

    if args.reference:
        raise SceneError("--reference renders one frame; drop --frames or the frame pattern")
    if args.frames is not None:
        start, stop = parse_frame_range(args.frames)
    elif scene.animation is not None:
        start, stop = scene.animation.start, scene.animation.stop
    else:
        start, stop = 0, 1
    check_animation_output(args.output, stop - start)
    from .renderer import Renderer

    started = time.perf_counter()
    with Renderer(args.device) as renderer, _output_errors(args.output):
        written = render_animation(renderer, scene, args.output, range(start, stop),
                                   progress=sys.stderr.isatty())
    _raise_on_validation(renderer)
    if args.stats:
        print(json.dumps({"frames": stop - start, "files": [str(p) for p in written],
                          "total_ms": round((time.perf_counter() - started) * 1e3, 3)}))
    return 0


@contextlib.contextmanager
def _output_errors(output: str) -> Iterator[None]:
    """An output that passed check_output_path can still fail to be written (a folder
    of /proc, a full or read-only disk): that is the output's fault, exit 2."""
    try:
        yield
    except OSError as error:
        raise SceneError(f"cannot write output {output!r}: {error.strerror or error}") from None


def _study(args: argparse.Namespace) -> int:
    from .tools.studies import check_scene_studies, resolve, run

    resolve(args.name)           # an unknown name fails before any work
    if args.size is not None and not 8 <= args.size <= 4096:
        raise SceneError(f"--size must be in [8, 4096], got {args.size}")
    scene = None
    if args.scene is not None:
        from .scene import load_scene

        check_scene_studies([args.name])
        scene = load_scene(args.scene)        # bad input fails before any work
    if os.path.exists(args.output) and not os.path.isdir(args.output):
        raise SceneError(f"output {args.output!r} is not a folder")
    with _client(args) as client:
        run([args.name], args.output, quick=args.quick, size=args.size, scene=scene, **_on_client(client))
    return 0


def _info(args: argparse.Namespace) -> int:
    from .vk import Device, Instance

    with Instance() as instance:
        chosen = instance.choose_device(args.device)
        print(f"device: {chosen.name}")
        print(f"type: {chosen.device_type}")
        print(f"driver: {chosen.driver or 'unknown'}")
        print(f"vulkan: {chosen.api_version}")
        with Device(instance, chosen) as device:
            limits = device.limits
            print(f"max image size: {limits.maxImageDimension2D}")
            print(f"max push constants: {limits.maxPushConstantsSize} bytes")
            print(f"max uniform buffer range: {limits.maxUniformBufferRange} bytes")
            print(f"timestamp period: {limits.timestampPeriod} ns, "
                  f"valid bits: {device.timestamp_valid_bits}")
        others = [d.name for d in instance.physical_devices() if d.index != chosen.index]
        if others:
            print("other devices: " + ", ".join(others))
    return 0


def _diff(args: argparse.Namespace) -> int:
    from .compare import DEFAULT_MAX_FRACTION, DEFAULT_TOLERANCE, compare_images, diff_picture
    from .imageio import check_output_path, read_image, write_png

    if args.output:
        check_output_path(args.output)
    a, b = read_image(args.a), read_image(args.b)
    if a.shape[:2] != b.shape[:2]:
        raise SceneError(f"sizes differ: {args.a} is {a.shape[1]}x{a.shape[0]}, "
                         f"{args.b} is {b.shape[1]}x{b.shape[0]}")
    result = compare_images(
        a, b, tolerance=DEFAULT_TOLERANCE if args.tolerance is None else args.tolerance,
        max_fraction=DEFAULT_MAX_FRACTION if args.max_fraction is None else args.max_fraction,
        window=args.window)
    print(result.summary())
    if args.output:
        write_png(args.output, diff_picture(a, b, result, labels=(args.a, args.b)))
    return 0 if result.passed else 1


def _raise_on_validation(renderer) -> None:
    messages = renderer.validation_messages
    if messages:
        for text in messages:
            print(one_line(f"vkpipe: validation: {text}"), file=sys.stderr)
        raise VkpipeError(f"{len(messages)} Vulkan validation message(s)")


def _one_line_warning(message, category, filename, lineno, file=None, line=None) -> None:
    # A successful command leaves stderr empty (CI reads any stderr as trouble); what a
    # warning says (e.g. a pipeline cache that cannot be saved) changes no image.
    if os.environ.get("VKPIPE_DEBUG"):
        print(one_line(f"vkpipe: warning: {message}"), file=sys.stderr)


def main(argv: Sequence[str] | None = None) -> int:
    warnings.showwarning = _one_line_warning
    args = _parser().parse_args(argv)
    handlers = {"render": _render, "info": _info, "diff": _diff, "bench": _bench, "study": _study}
    try:
        code = handlers[args.command](args)
        # Flushed here, not at interpreter exit, so that a reader that went away
        # (`vkpipe info | head -1`) is seen below rather than after main returns.
        sys.stdout.flush()
        return code
    except VkpipeError as error:
        print(one_line(f"vkpipe: {error}"), file=sys.stderr)
        return error.exit_code
    except KeyboardInterrupt:
        print("vkpipe: interrupted", file=sys.stderr)
        return 130
    except Exception as error:  # a bug, not a user error: one line, traceback on request
        if isinstance(error, BrokenPipeError) and _stdout_gone():
            # The reader of stdout went away (`| head -1`): what it did not read
            # is not wanted, and that is no failure of the command.
            _drop_stdout()
            return 0
        if os.environ.get("VKPIPE_DEBUG"):
            raise
        print(one_line(f"vkpipe: internal error: {type(error).__name__}: {error} "
                       "(set VKPIPE_DEBUG=1 for a traceback)"), file=sys.stderr)
        return 1


def _stdout_gone() -> bool:
    """Whether stdout is a pipe whose reading end is closed (a broken pipe of
    ffmpeg's, say, is a different matter)."""
    try:
        import select

        poll = select.poll()
        poll.register(sys.stdout.fileno(), select.POLLOUT)
        return any(events & select.POLLERR for _, events in poll.poll(0))
    except (OSError, ValueError):   # no file descriptor (stdout replaced in-process)
        return False


def _drop_stdout() -> None:
    """Point stdout at /dev/null so that the flush at interpreter exit does not
    fail again (the recipe of the Python documentation's note on SIGPIPE)."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError):
        pass


if __name__ == "__main__":
    sys.exit(main())
