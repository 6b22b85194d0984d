"""User-facing failures (bad input, unwritable output), so the CLI prints one line instead of a traceback."""

from __future__ import annotations

import errno
import os
from pathlib import Path


class EinexusError(Exception):
    """A problem with the user's input: a bad file, key or config value."""


class DataError(EinexusError):
    """A data file is missing, unreadable, truncated, or lacks a key."""

    def __init__(self, path: str | Path, problem: str):
        self.path = str(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


class OutputError(DataError):
    """An output cannot be written: the disk is full, or its folder is read-only or not permitted."""


class ConfigError(EinexusError):
    """A config value is missing, of the wrong type, or out of range."""

    def __init__(self, key: str, problem: str, source: str | Path = "config"):
        self.key = key
        super().__init__(f"{source}: config key '{key}' {problem}")


UNWRITABLE = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EROFS, errno.EACCES, errno.EPERM})


def os_error_line(err: OSError) -> str:
    """One line for an OSError: the file it names, if any, and the system's word for the problem."""
    problem = os.strerror(err.errno) if err.errno else (str(err).splitlines() or [type(err).__name__])[0]
    return f"{err.filename}: {problem}" if err.filename else problem
