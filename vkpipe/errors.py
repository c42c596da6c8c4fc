"""Error types that map to the command line's exit codes.

Every error a user can cause is a ``SceneError`` (exit 2); every failure of
the Vulkan driver or a missing device is a ``DeviceError`` (exit 3). The CLI
prints ``str(error)`` as one line and never a traceback for these.
"""
from __future__ import annotations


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
        return where + text


class DeviceError(VkpipeError):
    """No usable Vulkan device, or the driver failed (exit code 3)."""

    exit_code = 3
