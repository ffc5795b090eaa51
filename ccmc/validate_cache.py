"""``ccmc validate``'s cache: a report is reused while nothing it was computed from has changed.

Checking the shipped robots and tasks takes about half a second, most of it importing numpy
and building the pydantic models; a pre-commit hook or an editor runs it again on the same
files many times. So the CLI keeps each run's report (never a controller: loading a task to
run it always checks it in full), an entry of :mod:`ccmc.cache` keyed by everything the
report depends on:

- the code (:func:`ccmc.cache.code_fingerprint`): ccmc's modules, Python, pydantic,
  pydantic-core, PyYAML, numpy and coal;
- the command's inputs: the working directory, the paths as given and the files they expand
  to, the ``--robot`` files, ``--verbose`` (which pairs are checked);
- what was read while checking: each file's SHA-256 (or why it could not be read), and each
  path resolved to follow ``extend:`` or a mesh file (where its symlinks led), as
  :func:`ccmc.spec.files.recording` noted them.

A report is used only when the key matches and every file and path noted still reads and
resolves the same (each is read again and hashed: ~1 ms for the shipped files); anything else,
including an entry that is damaged, edited or unreadable, is a miss, and the files are checked
as if there were no cache. A run that checks a sweep file (which compiles its tasks with
cvxpy) is not stored. ``--no-cache`` or ``CCMC_NO_CACHE=1`` turns it off.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ccmc.cache import cache_folder, code_fingerprint, key_of, read_entry, write_entry
from ccmc.errors import SpecIssue
from ccmc.spec.files import Dependency, UnreadableFileError, read_bounded
from ccmc.validate import FileResult, ValidationReport, expand_paths

MAX_INPUTS = 100_000
"""The most inputs an entry may list (each is read again before the entry is used)."""
MAX_READ = 256 * 1024 * 1024
"""The largest read limit an entry may give for an input: the largest a check uses (a mesh
file's, :data:`ccmc.envelope.mesh.MAX_MESH_BYTES`), so an edited entry cannot make a lookup read more."""


@dataclass
class ValidateCache:
    """The cache entry of one ``ccmc validate`` run (see the module doc)."""

    folder: Path
    key: str

    @classmethod
    def for_run(
        cls, paths: Sequence[str], robots: Sequence[str] | None, every_pair: bool, folder: Path | None = None
    ) -> ValidateCache | None:
        """The entry for checking ``paths`` on ``robots`` (None: the robot files among the paths)."""
        folder = folder if folder is not None else cache_folder("validate")
        if folder is None:
            return None
        try:
            inputs = [
                code_fingerprint(),
                os.getcwd(),
                list(paths),
                [str(p) for p in expand_paths(paths)],
                None if robots is None else list(robots),
                bool(every_pair),
            ]
            return cls(folder, key_of(inputs))
        except (OSError, ValueError):  # a folder that vanished, a path that cannot be listed: no cache
            return None

    def load(self) -> ValidationReport | None:
        """The stored report when it is still true of the files, else None (a miss)."""
        data = read_entry(self.folder, self.key)
        if data is None:
            return None
        try:
            noted = data["inputs"]
            if not isinstance(noted, list) or len(noted) > MAX_INPUTS or not all(_unchanged(d) for d in noted):
                return None
            return _report_from(data["report"])
        except (TypeError, KeyError, ValueError):
            return None  # damaged or edited: check the files again

    def store(self, report: ValidationReport, noted: Sequence[Dependency]) -> None:
        """Keep ``report``, computed from the inputs ``noted``; nothing when the folder cannot be written."""
        if not any(f.kind == "sweep" for f in report.files):
            write_entry(self.folder, self.key, {"inputs": [list(d) for d in noted], "report": _report_data(report)})


def _unchanged(noted: object) -> bool:
    """Whether a file noted by :func:`ccmc.spec.files.recording` still reads (or resolves) the same."""
    if not (isinstance(noted, list) and len(noted) == 4):
        return False
    what, path, limit, seen = noted
    if not (isinstance(path, str) and isinstance(limit, int) and isinstance(seen, str)) or isinstance(limit, bool):
        return False
    if not 0 <= limit <= MAX_READ:
        return False
    if what == "read":
        try:
            now = hashlib.sha256(read_bounded(path, limit)).hexdigest()
        except UnreadableFileError as exc:
            now = "!" + exc.message
        return now == seen
    if what == "resolve":
        try:
            resolved = str(Path(path).resolve())
        except (OSError, ValueError, RuntimeError) as exc:
            resolved = "!" + type(exc).__name__
        return resolved == seen
    return False


# -- the report as JSON data, and back (exactly) ---------------------------------------------------


def _issue_data(issue: SpecIssue) -> list[Any]:
    return [issue.file, issue.line, issue.column, issue.field, issue.message]


def _report_data(report: ValidationReport) -> dict[str, Any]:
    return {
        "files": [
            {
                "path": f.path,
                "kind": f.kind,
                "issues": [_issue_data(i) for i in f.issues],
                "readable": f.readable,
                "robots_ok": list(f.robots_ok),
                "robots_failed": list(f.robots_failed),
            }
            for f in report.files
        ],
        "robots": list(report.robots),
        "every_robot": report.every_robot,
        "every_pair": report.every_pair,
        "robot_issues": [_issue_data(i) for i in report.robot_issues],
        "notes": [_issue_data(i) for i in report.notes],
    }


def _text(value: object) -> str:
    if not isinstance(value, str):
        raise TypeError("not text")
    return value


def _flag(value: object) -> bool:
    if not isinstance(value, bool):
        raise TypeError("not a boolean")
    return value


def _texts(value: object) -> tuple[str, ...]:
    if not isinstance(value, list):
        raise TypeError("not a list")
    return tuple(_text(v) for v in value)


def _issue_from(value: object) -> SpecIssue:
    if not (isinstance(value, list) and len(value) == 5):
        raise TypeError("not an issue")
    file, line, column, field, message = value
    for n in (line, column):
        if not isinstance(n, int) or isinstance(n, bool):
            raise TypeError("not a position")
    return SpecIssue(_text(file), line, column, _text(field), _text(message))


def _issues_from(value: object) -> list[SpecIssue]:
    if not isinstance(value, list):
        raise TypeError("not a list")
    return [_issue_from(v) for v in value]


def _report_from(data: object) -> ValidationReport:
    """The report :func:`_report_data` wrote; TypeError/KeyError when ``data`` is not one."""
    if not isinstance(data, dict) or not isinstance(data["files"], list):
        raise TypeError("not a report")
    files = []
    for f in data["files"]:
        if not isinstance(f, dict):
            raise TypeError("not a file")
        files.append(FileResult(
            _text(f["path"]), _text(f["kind"]), tuple(_issues_from(f["issues"])), _flag(f["readable"]),
            _texts(f["robots_ok"]), _texts(f["robots_failed"]),
        ))  # fmt: skip
    return ValidationReport(
        files=files,
        robots=list(_texts(data["robots"])),
        every_robot=_flag(data["every_robot"]),
        every_pair=_flag(data["every_pair"]),
        robot_issues=_issues_from(data["robot_issues"]),
        notes=_issues_from(data["notes"]),
    )
