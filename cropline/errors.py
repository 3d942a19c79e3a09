"""Errors that reach a user.

Library code raises these with a message that names the file (and line or field) and says what is
wrong and what to do. The CLI turns them into one line on stderr and a non-zero exit, no traceback.
"""

from __future__ import annotations

from pathlib import Path


class CroplineError(Exception):
    """Base class: an error with a user-facing message.

    ``exit_code`` is what the CLI exits with: 2 for bad input (a file, an option), 1 otherwise.
    """

    exit_code = 1

    def __init__(self, message: str, *, path: str | Path | None = None, line: int | None = None,
                 field: str | None = None, hint: str | None = None) -> None:
        self.path = None if path is None else str(path)
        self.line = line
        self.field = field
        self.hint = hint
        self.detail = message
        super().__init__(self._format())

    def _format(self) -> str:
        where = ""
        if self.path is not None:
            where = self.path
            if self.line is not None:
                where += f":{self.line}"
            where += ": "
        field = f"{self.field}: " if self.field else ""
        hint = f" ({self.hint})" if self.hint else ""
        return f"{where}{field}{self.detail}{hint}"


class InputError(CroplineError):
    """A user's file or option is missing, malformed or out of range."""

    exit_code = 2


class ConfigError(InputError):
    """A configuration or calibration file is malformed, has an unknown key or a bad value."""


class StorageError(CroplineError):
    """An output could not be written: the disk is full, read-only or failing (the message says what was kept)."""

    exit_code = 1


class DependencyError(CroplineError):
    """An optional dependency (pyrealsense2, tensorrt, pycolmap) is missing; the message says how to get it."""

    exit_code = 3
