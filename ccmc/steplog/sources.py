"""The robot and task files a log names: recorded with their SHA-256, checked before replay.

A log's header is data from anywhere, and its paths could name any file on the machine. So
replay uses a file the header names only when it is a ccmc file (``.yaml`` / ``.yml``), a
regular file of at most MAX_SPEC_BYTES, and has the SHA-256 the header gives: a file whose
content was not already known to whoever wrote the log is never parsed, and no error shows
a byte of it. For a robot, every file of its ``extend`` chain is checked the same way, and
the chain must be the one the header lists. ``--robot`` / ``--task`` replace a logged file.
"""

from __future__ import annotations

import os
import shlex
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

from ccmc.errors import InputError, SpecError, SpecIssue
from ccmc.limits import MAX_SPEC_BYTES
from ccmc.steplog.files import UnusableFileError, read_regular, sha256
from ccmc.steplog.records import MAX_ROBOT_FILES, LoggedFiles, LogHeader, Where

if TYPE_CHECKING:
    from ccmc.robot import Robot
    from ccmc.task_file import Task

CCMC_SUFFIXES = (".yaml", ".yml")


def shown_path(path: str) -> str:
    """A logged path for a message: as a shell would take it when it is printable ASCII, else escaped."""
    return shlex.quote(path) if path.isascii() and path.isprintable() else ascii(path)


def _extends(data: bytes, file: Path) -> Path | None:
    """The file that the robot file ``file`` (content ``data``) extends, resolved; None if none."""
    from ccmc.spec.loader import parse_source

    try:
        base = parse_source(data.decode("utf-8"), str(file)).data.get("extend")
    except (SpecError, UnicodeDecodeError):
        return None
    if not isinstance(base, str) or not base.strip():
        return None
    try:
        # as load_robot finds it: relative to the extending file
        return Path(os.path.normpath(file.parent / base)).resolve()
    except (OSError, RuntimeError, ValueError):
        return None


def describe(path: Path, kind: str) -> dict[str, Any]:
    """The header entry of the robot or task file ``path``: it and (a robot) the files it extends,
    as :func:`~ccmc.robot_file.load_robot` reads them (confined, bounded)."""
    from ccmc.robot_file import robot_files

    chain = robot_files(path)[:MAX_ROBOT_FILES] if kind == "robot" else [path]
    files: list[dict[str, str]] = []
    for i, current in enumerate(chain):
        try:
            data = read_regular(current, MAX_SPEC_BYTES)
        except UnusableFileError as exc:
            raise InputError(f"cannot record the {kind} file {current} in the step log: {exc}") from None
        files.append({"path": str(path if i == 0 else current), "sha256": sha256(data)})
    return {"path": str(path), "files": files}


def _resolve(log: str, logged: str) -> Path:
    path = Path(logged)
    if not path.is_absolute():
        path = Path(log).parent / path
    return path.resolve()


def logged_file(header: LogHeader, kind: str, log: str) -> Path:
    """The robot or task file the header names, checked (see the module's docstring).

    SpecError (located at the header) when a file cannot be used; InputError when the files
    changed since the run.
    """
    entry: LoggedFiles | None = getattr(header, kind)
    if entry is None:
        raise InputError(f"the log names no {kind} file (built in Python?); give one with --{kind}")
    where = Where(log, 1)
    first = Path()
    expected: Path | None = None
    for i, logged in enumerate(entry.files):
        fld = f"{kind}.files[{i}].path"
        fix = f"give the {kind} file with --{kind}"
        try:
            path = _resolve(log, logged.path)
        except (OSError, RuntimeError, ValueError):
            raise where.error(fld, f"{shown_path(logged.path)} cannot be used as a file name; {fix}") from None
        if i == 0:
            first = path
        elif path != expected:
            before = shown_path(entry.files[i - 1].path)
            chain = f"{before} does not extend {shown_path(logged.path)}; the log's robot files are not one chain"
            raise where.error(fld, chain)
        if path.suffix.lower() not in CCMC_SUFFIXES:
            leads = "" if str(path) == logged.path else f" (it leads to {shown_path(str(path))})"
            not_ccmc = f"{shown_path(logged.path)}{leads} is not a ccmc robot or task file (.yaml, .yml)"
            raise where.error(fld, f"{not_ccmc}: a log names no other; {fix}")
        try:
            data = read_regular(path, MAX_SPEC_BYTES)
        except UnusableFileError as exc:
            raise where.error(fld, f"{shown_path(logged.path)}: {exc}; {fix}") from None
        if sha256(data) != logged.sha256:
            raise InputError(
                f"the {kind} file {shown_path(logged.path)} changed since the run (its SHA-256 is not the log's, "
                f"{fld[:-5]}.sha256); to replay with it as it is now, give --{kind} {shown_path(logged.path)}"
            )
        expected = _extends(data, path) if kind == "robot" else None
    if expected is not None:
        last = shown_path(entry.files[-1].path)
        raise where.error(f"{kind}.files", f"{last} extends {shown_path(str(expected))}, which the log does not list")
    return first


def given_file(header: LogHeader, kind: str, path: str | Path, notes: list[str]) -> Path:
    """A robot or task file given instead of the logged one: readable, and noted (same file or not)."""
    file = Path(path)
    try:
        digest = sha256(read_regular(file, MAX_SPEC_BYTES))
    except UnusableFileError as exc:
        raise SpecError([SpecIssue(str(file), 0, 0, "", f"cannot read the {kind} file: {exc}")]) from None
    entry: LoggedFiles | None = getattr(header, kind)
    note = f"{kind} file given on the command line: {file}"
    if entry is not None and digest != entry.files[0].sha256:
        note += " (not the logged file: its SHA-256 differs; changed since the run, or another file)"
    notes.append(note)
    return file


class LoggedRun(NamedTuple):
    """The robot and task of a logged run, loaded from the files :func:`load_sources` found."""

    robot: Robot
    task: Task
    robot_file: Path
    task_file: Path


def load_sources(
    header: LogHeader, log: str, robot_path: str | Path | None, task_path: str | Path | None, notes: list[str]
) -> LoggedRun:
    """The robot and task of the run a log records: the files its header names (checked:
    :func:`logged_file`), or ``robot_path`` / ``task_path`` instead (noted: :func:`given_file`).

    InputError when the robot's joints are not the log's.
    """
    from ccmc.robot_file import load_robot
    from ccmc.task_file import load_task

    files = []
    for kind, given in (("robot", robot_path), ("task", task_path)):
        files.append(given_file(header, kind, given, notes) if given is not None else logged_file(header, kind, log))
    robot_file, task_file = files
    robot = load_robot(robot_file)
    task = load_task(task_file)
    if tuple(robot.joint_names) != header.joints:
        raise InputError(
            f"the robot's joints ({', '.join(robot.joint_names)}) are not the log's ({', '.join(header.joints)}); "
            "give the robot of the run with --robot"
        )
    return LoggedRun(robot, task, robot_file, task_file)
