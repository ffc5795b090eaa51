"""``ccmc validate``'s cache: a report is reused while nothing it was computed from has changed.

Checking the shipped robots and tasks takes a fraction of a second, most of it importing numpy
and building the pydantic models; a pre-commit hook or an editor runs it again on the same
files many times. So the CLI keeps each run's report (never a controller: loading a task to
run it always checks it in full), keyed by everything the report depends on:

- the command's inputs: the working directory, the paths as given and the files they expand
  to, the ``--robot`` files, ``--verbose`` (which pairs are checked);
- the code: this cache's format, ccmc's version and the size and modification time of each of
  its modules, the Python version, and the installed pydantic, pydantic-core, PyYAML, numpy
  and coal (the place, size and modification time of each one's ``__init__``; absent counts);
- what was read while checking: each file's SHA-256 (or why it could not be read), and each
  path resolved to follow ``extend:`` or a mesh file (where its symlinks led), as
  :func:`ccmc.spec.files.recording` noted them.

A report is used only when the key matches and every file and path noted still reads and
resolves the same (each is read again and hashed: ~1 ms for the shipped files); anything else,
including an entry that is damaged, edited or unreadable, is a miss, and the files are checked
as if there were no cache. A run that checks a sweep file (which compiles its tasks with
cvxpy) is not stored.

Where: ``$CCMC_CACHE_DIR/validate``, else ``$XDG_CACHE_HOME/ccmc/validate``, else
``~/.cache/ccmc/validate``; one JSON file per key, at most :data:`MAX_ENTRIES` (the oldest go
first) of at most :data:`MAX_ENTRY_BYTES` each, written atomically. ``--no-cache`` or
``CCMC_NO_CACHE=1`` turns it off; a folder that cannot be written only means no cache.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
from collections.abc import Sequence
from contextlib import suppress
from dataclasses import dataclass
from importlib.util import find_spec
from pathlib import Path
from typing import Any

from ccmc.errors import SpecIssue
from ccmc.spec.files import Dependency, UnreadableFileError, read_bounded
from ccmc.validate import FileResult, ValidationReport, expand_paths

CACHE_VERSION = 1
"""The entries' format; a change makes every earlier entry a miss."""
MAX_ENTRIES = 256
"""The most reports kept; storing one more removes the oldest quarter."""
MAX_ENTRY_BYTES = 8 * 1024 * 1024
"""The largest entry stored or read (a report of that size is checked again each time)."""
MAX_INPUTS = 100_000
"""The most inputs an entry may list (each is read again before the entry is used)."""
MAX_READ = 256 * 1024 * 1024
"""The largest read limit an entry may give for an input: the largest a check uses (a mesh
file's, :data:`ccmc.envelope.mesh.MAX_MESH_BYTES`), so an edited entry cannot make a lookup read more."""
PACKAGES = ("pydantic", "pydantic_core", "yaml", "numpy", "coal")
"""The installed packages a report may depend on (their absence too: a mesh region needs coal)."""


def cache_folder() -> Path | None:
    """Where entries are kept, or None when the cache is off (``CCMC_NO_CACHE``)."""
    if os.environ.get("CCMC_NO_CACHE", "") not in ("", "0"):
        return None
    given = os.environ.get("CCMC_CACHE_DIR", "")
    if given:
        return Path(given) / "validate"
    base = os.environ.get("XDG_CACHE_HOME", "") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "ccmc" / "validate"


def _code_fingerprint() -> list[Any]:
    """ccmc's modules (size and modification time of each), Python, and the packages a report depends on."""
    import ccmc

    root = Path(ccmc.__file__).parent
    modules = []
    for folder, dirs, files in os.walk(root):
        dirs[:] = sorted(d for d in dirs if d != "__pycache__")
        for name in sorted(files):
            if name.endswith(".py"):
                st = os.stat(os.path.join(folder, name))
                modules.append((os.path.relpath(os.path.join(folder, name), root), st.st_size, st.st_mtime_ns))
    packages: list[tuple[str, str | None, int, int]] = []
    for name in PACKAGES:
        try:
            spec = find_spec(name)
        except (ImportError, ValueError):
            spec = None
        origin = spec.origin if spec is not None else None
        if origin and os.path.isfile(origin):
            st = os.stat(origin)
            packages.append((name, origin, st.st_size, st.st_mtime_ns))
        else:
            packages.append((name, None, 0, 0))
    return [CACHE_VERSION, ccmc.__version__, str(root), modules, sys.version, packages]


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
        folder = folder if folder is not None else cache_folder()
        if folder is None:
            return None
        try:
            inputs = [
                _code_fingerprint(),
                os.getcwd(),
                list(paths),
                [str(p) for p in expand_paths(paths)],
                None if robots is None else list(robots),
                bool(every_pair),
            ]
            text = json.dumps(inputs, ensure_ascii=True, separators=(",", ":"))
        except (OSError, ValueError):  # a folder that vanished, a path that cannot be listed: no cache
            return None
        return cls(folder, hashlib.sha256(text.encode()).hexdigest())

    @property
    def file(self) -> Path:
        return self.folder / f"{self.key}.json"

    def load(self) -> ValidationReport | None:
        """The stored report when it is still true of the files, else None (a miss)."""
        try:
            data = json.loads(read_bounded(self.file, MAX_ENTRY_BYTES))
            if not isinstance(data, dict) or data.get("version") != CACHE_VERSION or data.get("key") != self.key:
                return None
            noted = data["inputs"]
            if not isinstance(noted, list) or len(noted) > MAX_INPUTS or not all(_unchanged(d) for d in noted):
                return None
            return _report_from(data["report"])
        except (UnreadableFileError, ValueError, TypeError, KeyError, RecursionError, OSError):
            return None  # missing, damaged or edited: check the files again

    def store(self, report: ValidationReport, noted: Sequence[Dependency]) -> None:
        """Keep ``report``, computed from the inputs ``noted``; nothing when the folder cannot be written."""
        if any(f.kind == "sweep" for f in report.files):
            return
        entry = {"version": CACHE_VERSION, "key": self.key, "inputs": [list(d) for d in noted],
                 "report": _report_data(report)}  # fmt: skip
        text = json.dumps(entry, ensure_ascii=True, separators=(",", ":"))
        if len(text) > MAX_ENTRY_BYTES:
            return
        import tempfile

        try:
            self.folder.mkdir(parents=True, exist_ok=True, mode=0o700)
            fd, temp = tempfile.mkstemp(prefix=".entry-", suffix=".tmp", dir=self.folder)
            try:
                with os.fdopen(fd, "w", encoding="ascii") as fh:
                    fh.write(text)
                os.replace(temp, self.file)
            except BaseException:
                with suppress(OSError):  # another run removed it first
                    os.unlink(temp)
                raise
            self._prune()
        except OSError:
            return

    def _prune(self) -> None:
        entries = []
        for item in os.scandir(self.folder):
            if item.name.endswith(".json") and item.is_file(follow_symlinks=False):
                entries.append((item.stat(follow_symlinks=False).st_mtime_ns, item.path))
        if len(entries) <= MAX_ENTRIES:
            return
        entries.sort()
        for _, path in entries[: len(entries) - (MAX_ENTRIES * 3) // 4]:
            with suppress(OSError):  # another run removed it first
                os.unlink(path)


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
