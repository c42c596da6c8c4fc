"""Error types that map to the command line's exit codes.

Every error a user can cause is a ``SceneError`` (exit 2); every failure of
the Vulkan driver or a missing device is a ``DeviceError`` (exit 3). The CLI
prints ``str(error)`` as one line and never a traceback for these.
"""
from __future__ import annotations

# Every character that some reader treats as a line break or a terminal control:
# the C0 and C1 controls (\n, \r, \v, \f, \x1c-\x1e, \x85 ...), DEL, and the Unicode
# line and paragraph separators. str.splitlines() splits on several of them, so a
# key or a path holding one would otherwise turn one error into two lines.
_ESCAPES = {c: f"\\x{c:02x}" for c in (*range(0x20), *range(0x7f, 0xa0))}
_ESCAPES.update({0x09: "\\t", 0x0a: "\\n", 0x0d: "\\r", 0x2028: "\\u2028", 0x2029: "\\u2029"})
# Longer messages are cut: a 16 MiB key would still be one line, but not a readable one.
MAX_MESSAGE_LENGTH = 2000


def one_line(text: str, limit: int = MAX_MESSAGE_LENGTH) -> str:
    """``text`` with every line-breaking or control character escaped (``\\n``,
    ``\\x1b``, ``\\u2028``), shortened to ``limit`` characters: what the CLI prints."""
    text = str(text).translate(_ESCAPES)
    return text if len(text) <= limit else text[:limit - 3] + "..."


class VkpipeError(Exception):
    """Base class for errors vkpipe reports to the user as one line."""

    exit_code = 1


class SceneError(VkpipeError):
    """Bad input: scene file, option, texture or output path (exit code 2).

    ``file``, ``line`` and ``key_path`` are kept separately so the message can
    be composed as ``file:line: key.path message`` and tests can inspect them.
    """

    exit_code = 2

    def __init__(self, message: str, *, file: str | None = None, line: int | None = None,
                 key_path: str | None = None, hint: str | None = None) -> None:
        self.message = message
        self.file = file
        self.line = line
        self.key_path = key_path
        self.hint = hint
        super().__init__(self.format())

    def format(self) -> str:
        where = ""
        if self.file:
            where = f"{self.file}:{self.line}: " if self.line else f"{self.file}: "
        text = f"{self.key_path} {self.message}" if self.key_path else self.message
        if self.hint:
            text += f" ({self.hint})"
        return one_line(where + text)


class DeviceError(VkpipeError):
    """No usable Vulkan device, or the driver failed (exit code 3)."""

    exit_code = 3


class ClusterError(VkpipeError):
    """The Dask cluster of a batch could not be reached, or lost every worker (exit code 3).
    The message names the scheduler's address."""

    exit_code = 3
