"""One exception type for user-facing failures, so the CLI prints one line instead of a traceback."""

from __future__ import annotations

from pathlib import Path


class EinexusError(Exception):
    """A problem with the user's input: a bad file, key or config value."""


class DataError(EinexusError):
    """A data file is missing, unreadable, truncated, or lacks a key."""

    def __init__(self, path: str | Path, problem: str):
        self.path = str(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


class ConfigError(EinexusError):
    """A config value is missing, of the wrong type, or out of range."""

    def __init__(self, key: str, problem: str, source: str | Path = "config"):
        self.key = key
        super().__init__(f"{source}: config key '{key}' {problem}")
