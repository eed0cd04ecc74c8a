"""User-facing error types. The CLI turns each into one line on stderr and exit code 2."""

from __future__ import annotations

from pathlib import Path


class SkelpipeError(Exception):
    """A user mistake: bad input file, bad config, bad option. Carries the offending file."""

    def __init__(self, path: str | Path | None, problem: str):
        self.path = None if path is None else str(path)
        self.problem = problem
        super().__init__(self.one_line())

    def __reduce__(self):  # picklable across the process pool
        return (self.__class__, (self.path, self.problem))

    def one_line(self) -> str:
        text = " ".join(str(self.problem).split())
        return f"{self.path}: {text}" if self.path else text


class BadInput(SkelpipeError):
    """An input file is missing, unreadable, of the wrong kind, or holds unusable data."""


class BadConfig(SkelpipeError):
    """A configuration file or option value is invalid (names the key)."""


class BadDataset(SkelpipeError):
    """An output/input folder is not a skelpipe dataset, or has another schema version."""


class MissingDependency(SkelpipeError):
    """An optional extra is not installed; the message names the extra."""
