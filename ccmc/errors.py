"""The one error root of ccmc and its children.

Every error ccmc raises on purpose derives from :class:`CcmcError`, so a caller can
catch one class. Spec errors carry the place in the source file they came from.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable
from dataclasses import dataclass


class CcmcError(Exception):
    """Root of every error raised by ccmc."""


@dataclass(frozen=True)
class SpecIssue:
    """One problem found in a robot or task file.

    ``line`` and ``column`` are 1-based; 0 means "unknown" (for example a spec built
    in Python rather than read from a file).
    """

    file: str
    line: int
    column: int
    field: str
    message: str

    def __str__(self) -> str:
        where = self.file or "<spec>"
        if self.line:
            where = f"{where}:{self.line}:{self.column}"
        field = f"{self.field}: " if self.field else ""
        return f"{where}: {field}{self.message}"


class SpecError(CcmcError):
    """A robot or task file (or an equivalent Python spec) is invalid.

    ``issues`` lists every problem found, each with file, line, column and field.
    ``str(error)`` gives one ``file:line:col: field: message`` line per issue.
    """

    def __init__(self, issues: Iterable[SpecIssue]) -> None:
        self.issues: tuple[SpecIssue, ...] = tuple(issues)
        super().__init__("\n".join(str(i) for i in self.issues))


class InputError(CcmcError, ValueError):
    """A runtime argument (joint vector, command, frame name) is not what was expected."""


class CompileError(CcmcError):
    """A task cannot be compiled with a robot (for example a term that is not DPP)."""


class SolverError(CcmcError):
    """A solver failed in a way the controller could not turn into a status."""


def did_you_mean(name: str, choices: Iterable[str]) -> str:
    """Return ``" (did you mean 'x'?)"`` for the closest choice, or ``""``."""
    close = difflib.get_close_matches(name, list(choices), n=1, cutoff=0.6)
    return f" (did you mean '{close[0]}'?)" if close else ""


def unknown_name(kind: str, name: str, choices: Iterable[str]) -> str:
    """Message for an unknown name that lists the valid ones and suggests the closest."""
    valid = list(choices)
    listing = ", ".join(valid) if valid else "none"
    return f"{kind} '{name}' does not exist{did_you_mean(name, valid)}; {kind}s: {listing}"
