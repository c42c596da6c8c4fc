"""The command line: a thin layer over the Python API.

Exit codes (the contract): 0 success, 2 bad input, 3 no usable Vulkan device
or driver failure, 1 anything else. Errors are one line on stderr; a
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
                        help="output PNG; for several frames out_####.png, out.gif or out.mp4; for "
                             "several scenes a path with {name} (the scene file's name, e.g. out/{name}.png)")
    render.add_argument("--frames", metavar="START:STOP",
                        help="render frames START..STOP-1 of an animated scene (default: its [animation] "
                             "range when the output is a pattern, GIF or MP4)")
    render.add_argument("--width", type=int, help="override [image] width")
    render.add_argument("--height", type=int, help="override [image] height")
    render.add_argument("--samples", type=int, help="override [image] samples (1 or 4)")
    render.add_argument("-D", dest="define", action="append", default=[], metavar="KEY.PATH=VALUE",
                        help="set any scene key as if the file said it, the value in TOML syntax "
                             "(-D camera.fov=30 -D \"object[1].material.kd=[1,0,0]\"); repeatable")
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
    return parser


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

    run(args.scenes, out, quick=args.quick, frames=args.frames, width=args.width, height=args.height,
        device=args.device, versus_grid=versus)
    return 0


def _render(args: argparse.Namespace) -> int:
    from .scene import load_scene, with_overrides

    paths = args.scene
    if len(paths) > 1 and "{name}" not in args.output:
        raise SceneError(f"-o {args.output!r} must hold {{name}} for {len(paths)} scenes (e.g. out/{{name}}.png)")
    outputs = [args.output.replace("{name}", os.path.splitext(os.path.basename(path))[0]) for path in paths]
    twice = sorted({o for o in outputs if outputs.count(o) > 1})
    if twice:
        raise SceneError(f"two scenes would write {twice[0]!r}: their files have the same name")
    # Every scene is read (and refused) before any is rendered.
    scenes = [with_overrides(load_scene(path, overrides=args.define), width=args.width, height=args.height,
                             samples=args.samples) for path in paths]
    for scene, output in zip(scenes, outputs):
        code = _render_scene(argparse.Namespace(**{**vars(args), "output": output}), scene)
        if code:
            return code
    return 0


def _render_scene(args: argparse.Namespace, scene) -> int:
    from .imageio import check_output_path, write_png

    started = time.perf_counter()
    if args.frames is None and not _is_sequence_output(args.output):
        check_output_path(args.output)
    if args.supersample is not None and not args.reference:
        raise SceneError("--supersample needs --reference (for MSAA use --samples)")
    if args.supersample is not None and not 1 <= args.supersample <= 64:
        raise SceneError(f"--supersample must be between 1 and 64, got {args.supersample}")
    if args.frames is not None or _is_sequence_output(args.output):
        return _render_frames(args, scene)
    stats: dict = {}
    if args.reference:
        # Traced and written band by band: memory stays bounded at any image size.
        from .reference.render import write_reference_png

        with _output_errors(args.output):
            write_reference_png(scene, args.output, args.supersample or 1)
        if args.stats:
            stats.update({"reference": True, "supersample": args.supersample or 1,
                          "width": scene.image.width, "height": scene.image.height,
                          "total_ms": round((time.perf_counter() - started) * 1e3, 3)})
            print(json.dumps(stats))
        return 0
    from .renderer import Renderer

    with Renderer(args.device) as renderer:
        pixels = renderer.render(scene, stats=stats if args.stats else None)
    _raise_on_validation(renderer)
    write_start = time.perf_counter()
    with _output_errors(args.output):
        write_png(args.output, pixels)
    if args.stats:
        stats["write_ms"] = round((time.perf_counter() - write_start) * 1e3, 3)
        stats["process_ms"] = round((time.perf_counter() - started) * 1e3, 3)
        print(json.dumps(stats))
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
    run([args.name], args.output, quick=args.quick, size=args.size, scene=scene)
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
