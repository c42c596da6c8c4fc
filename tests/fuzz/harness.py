"""Run fuzzed command lines through the real CLI and classify what happened.

A case is a command line (``["render", "scene.toml", "-o", "out.png", ...]``)
plus the files it needs, written into a fresh folder. It runs in-process in a
worker (``vkpipe.cli.main(argv)``, SystemExit caught: a thousand times faster
than a process per case), with the worker's file descriptors 1 and 2 captured,
so whatever reaches stdout or stderr counts: Python's, numpy's warnings, a C
library's own lines. The worker is a separate process so that a hang (the
per-case timeout kills it) or a crash (a signal) is seen and recorded too;
the next case gets a new worker.

The rule every case must keep (the project's contract): exit 0 with nothing
on stderr and a valid PNG, or exit 2 (bad input) or 3 (no device) with
exactly one line on stderr. Anything else is a bug.
"""
from __future__ import annotations

import io
import json
import os
import shutil
import socket
import subprocess
import struct
import sys
import tempfile
import traceback
import zlib
from dataclasses import dataclass, field
from multiprocessing.connection import Connection
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

# Outcomes, in report order. The first three keep the rule; the rest are bugs.
OK, BAD_INPUT, NO_DEVICE = "ok", "bad input (exit 2)", "no device (exit 3)"
INTERNAL, NOISY, MULTILINE, BAD_PNG = ("internal error (exit 1 or other)", "exit 0 with stderr",
                                        "error not on one line", "exit 0 without a valid PNG")
SIGNAL, HANG = "signal", "hang"
# Exit 3 is right only for a case that names a device the machine lacks; anything
# else that ends in exit 3 is a driver failure that a scene or option caused.
DRIVER = "driver failure (exit 3) without --device"
OUTCOMES = (OK, BAD_INPUT, NO_DEVICE, INTERNAL, NOISY, MULTILINE, BAD_PNG, DRIVER, SIGNAL, HANG)
GOOD = frozenset({OK, BAD_INPUT, NO_DEVICE})


@dataclass
class Case:
    """argv for vkpipe.cli.main, run in a folder holding ``files`` (name -> bytes)."""
    argv: list[str]
    files: dict[str, bytes] = field(default_factory=dict)
    fifos: tuple[str, ...] = ()
    expect_png: str | None = None      # the output a success must have written
    label: str = ""


@dataclass
class Result:
    outcome: str
    code: int | None
    stdout: str
    stderr: str
    case: Case

    def describe(self) -> str:
        return (f"{self.outcome}: code {self.code}, argv {self.case.argv!r} ({self.case.label})\n"
                f"stderr: {self.stderr[:2000]!r}\nfiles: {_files_summary(self.case.files)}")


def _files_summary(files: dict[str, bytes]) -> str:
    return "; ".join(f"{name}: {data[:3000]!r}" for name, data in files.items())


def _worker(fd: int) -> None:
    """Run cases sent over the socket ``fd`` until it closes."""
    connection = Connection(fd)
    sys.path.insert(0, str(ROOT))
    import warnings

    # A command run once shows each warning once; here every case must show its own,
    # so "always", less the categories Python hides by default.
    warnings.simplefilter("always")
    for category in (DeprecationWarning, PendingDeprecationWarning, ImportWarning, ResourceWarning):
        warnings.filterwarnings("ignore", category=category)
    from vkpipe.cli import main

    while True:
        try:
            request = connection.recv()
        except EOFError:
            return
        folder, argv = request
        connection.send(_run_in_process(main, folder, argv))


def _run_in_process(main, folder: str, argv: list[str]) -> tuple[int | None, str, str]:
    saved = {fd: os.dup(fd) for fd in (1, 2)}
    outputs = {fd: tempfile.TemporaryFile() for fd in (1, 2)}
    saved_streams = sys.stdout, sys.stderr
    cwd = os.getcwd()
    code: int | None
    try:
        for fd, handle in outputs.items():
            os.dup2(handle.fileno(), fd)
        sys.stdout = io.TextIOWrapper(os.fdopen(os.dup(1), "wb"), write_through=True)
        sys.stderr = io.TextIOWrapper(os.fdopen(os.dup(2), "wb"), write_through=True,
                                      errors="backslashreplace")
        os.chdir(folder)
        try:
            code = main(argv)
        except SystemExit as stop:      # argparse's own exits
            code = stop.code if isinstance(stop.code, int) else (0 if stop.code is None else 1)
        except BaseException:            # escaped main(): a bug whatever it is
            traceback.print_exc()
            code = -1000
        sys.stdout.flush()
        sys.stderr.flush()
    finally:
        os.chdir(cwd)
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.close()
            except OSError:
                pass
        sys.stdout, sys.stderr = saved_streams
        for fd, original in saved.items():
            os.dup2(original, fd)
            os.close(original)
    texts = []
    for fd in (1, 2):
        handle = outputs[fd]
        handle.seek(0)
        texts.append(handle.read().decode("utf-8", "backslashreplace"))
        handle.close()
    return code, texts[0], texts[1]


class Runner:
    """Runs cases in a worker process, replacing it after a hang or a crash."""

    def __init__(self, timeout: float = 60.0, environment: dict[str, str] | None = None) -> None:
        self.timeout = timeout
        # 64 MiB of meshes is plenty for a 16 x 12 image, and keeps a case that asks for a
        # [4096, 4096] grid an error rather than a minute of work in gigabytes of memory.
        self.environment = {"VKPIPE_VALIDATION": "1", "VKPIPE_MEMORY_BUDGET": "64MiB", **(environment or {})}
        self.environment.setdefault("VKPIPE_CACHE_DIR", tempfile.mkdtemp(prefix="vkpipe-fuzz-cache-"))
        self._process: subprocess.Popen | None = None
        self._connection = None
        self.scratch = Path(tempfile.mkdtemp(prefix="vkpipe-fuzz-"))

    def _start(self) -> None:
        # A plain process running this file, not multiprocessing: that would import the
        # caller's main module again, or fork a process that may hold a Vulkan device.
        ours, theirs = socket.socketpair()
        self._process = subprocess.Popen(
            [sys.executable, __file__, str(theirs.fileno())], pass_fds=(theirs.fileno(),),
            env={**os.environ, **self.environment}, stdin=subprocess.DEVNULL)
        theirs.close()
        self._connection = Connection(ours.detach())

    def _stop(self) -> None:
        if self._connection is not None:
            self._connection.close()
        if self._process is not None and self._process.poll() is None:
            self._process.kill()
            self._process.wait()
        self._process = self._connection = None

    def close(self) -> None:
        self._stop()
        shutil.rmtree(self.scratch, ignore_errors=True)

    def __enter__(self) -> "Runner":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def run(self, case: Case) -> Result:
        folder = Path(tempfile.mkdtemp(dir=self.scratch))
        try:
            for name, data in case.files.items():
                path = folder / name
                path.parent.mkdir(parents=True, exist_ok=True)
                path.write_bytes(data)
            for name in case.fifos:
                os.mkfifo(folder / name)
            if self._process is None or self._process.poll() is not None:
                self._start()
            self._connection.send((str(folder), case.argv))
            if not self._connection.poll(self.timeout):
                self._stop()
                return Result(HANG, None, "", "", case)
            try:
                code, stdout, stderr = self._connection.recv()
            except (EOFError, OSError):     # the worker died: a signal, or an exit from below main()
                exitcode = self._process.wait(10)
                self._stop()
                return Result(SIGNAL, exitcode, "", "", case)
            return Result(classify(code, stdout, stderr, folder, case), code, stdout, stderr, case)
        finally:
            shutil.rmtree(folder, ignore_errors=True)


def run_subprocess(case: Case, timeout: float = 120.0) -> Result:
    """The same case as ``python -m vkpipe ...`` in a process of its own (slower: for
    a sample that shows the in-process runs mean the same)."""
    with tempfile.TemporaryDirectory(prefix="vkpipe-fuzz-") as name:
        folder = Path(name)
        for file, data in case.files.items():
            (folder / file).parent.mkdir(parents=True, exist_ok=True)
            (folder / file).write_bytes(data)
        for file in case.fifos:
            os.mkfifo(folder / file)
        environment = {**os.environ, "VKPIPE_VALIDATION": "1", "VKPIPE_MEMORY_BUDGET": "64MiB",
                       "PYTHONPATH": str(ROOT)}
        environment.pop("VKPIPE_DEBUG", None)
        try:
            done = subprocess.run([sys.executable, "-m", "vkpipe", *case.argv], cwd=folder, env=environment,
                                  capture_output=True, timeout=timeout, stdin=subprocess.DEVNULL)
        except subprocess.TimeoutExpired:
            return Result(HANG, None, "", "", case)
        stdout = done.stdout.decode("utf-8", "backslashreplace")
        stderr = done.stderr.decode("utf-8", "backslashreplace")
        if done.returncode < 0:
            return Result(SIGNAL, done.returncode, stdout, stderr, case)
        return Result(classify(done.returncode, stdout, stderr, folder, case), done.returncode, stdout, stderr,
                      case)


def classify(code: int | None, stdout: str, stderr: str, folder: Path, case: Case) -> str:
    if code == 0:
        if stderr:
            return NOISY
        if case.expect_png is not None and not valid_png(folder / case.expect_png):
            return BAD_PNG
        return OK
    if code in (2, 3):
        lines = stderr.splitlines()
        if len(lines) != 1 or not stderr.endswith("\n") or "Traceback" in stderr \
                or not lines[0].startswith("vkpipe: "):
            return MULTILINE
        if code == 2:
            return BAD_INPUT
        return NO_DEVICE if _names_a_missing_device(case.argv, stderr) else DRIVER
    return INTERNAL


def _names_a_missing_device(argv: list[str], stderr: str) -> bool:
    """Whether the case asked with ``--device`` for a device this machine lacks, and
    the error says so."""
    asked = any(arg == "--device" or arg.startswith("--device=") for arg in argv)
    return asked and "matches no Vulkan device" in stderr


def valid_png(path: Path) -> bool:
    """A PNG whose every chunk's CRC is right and whose image data inflates: decoded
    here from the file format, not by the PNG writer under test."""
    try:
        data = path.read_bytes()
    except OSError:
        return False
    if not data.startswith(b"\x89PNG\r\n\x1a\n"):
        return False
    at, idat, header = 8, b"", None
    while at + 8 <= len(data):
        length, kind = struct.unpack(">I4s", data[at:at + 8])
        body = data[at + 8:at + 8 + length]
        crc = data[at + 8 + length:at + 12 + length]
        if len(body) != length or len(crc) != 4 or zlib.crc32(kind + body) != struct.unpack(">I", crc)[0]:
            return False
        if kind == b"IHDR":
            header = struct.unpack(">IIBBBBB", body)
        elif kind == b"IDAT":
            idat += body
        elif kind == b"IEND":
            break
        at += 12 + length
    if header is None or kind != b"IEND":
        return False
    width, height, depth, colour = header[:4]
    channels = {0: 1, 2: 3, 4: 2, 6: 4}.get(colour)
    if not (width and height and channels and depth in (8, 16)):
        return False
    try:
        raw = zlib.decompress(idat)
    except zlib.error:
        return False
    return len(raw) == height * (1 + width * channels * depth // 8)


def summary(counts: dict[str, int]) -> dict:
    total = sum(counts.values())
    return {"cases": total, "outcomes": {name: counts.get(name, 0) for name in OUTCOMES},
            "bugs": sum(n for name, n in counts.items() if name not in GOOD)}


def to_json(data: dict) -> str:
    return json.dumps(data, indent=2, ensure_ascii=False) + "\n"


if __name__ == "__main__":
    _worker(int(sys.argv[1]))
