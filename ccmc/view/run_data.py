"""A run's CSV and JSON sidecar as ccmc view reads them: every value checked where it is read.

The CSV (``ccmc simulate --out``) must be a regular UTF-8 file of at most ``MAX_RUN_CSV_BYTES``
with the header ``step,status,<joints>,commanded_x_mm,...,achieved_rz_rad,solve_time_s``; each
row has the header's length, the next step number, one of ccmc's statuses, and numbers that
are finite and at most ``MAX_VALUE``, for at most ``MAX_VIEW_STEPS`` steps. The sidecar must be
strict JSON (no NaN, no key twice) of at most ``MAX_RUN_SIDECAR_BYTES`` whose fields have their
types (:class:`RunSidecar`). Every problem is a :class:`~ccmc.errors.SpecError`:
``file:line:col: field: message`` (the first ``MAX_CSV_ISSUES`` of a CSV).
"""

from __future__ import annotations

import csv
import io
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from ccmc.errors import SpecError, SpecIssue
from ccmc.kinematics.transforms import Array
from ccmc.limits import (
    MAX_JOINTS,
    MAX_RUN_CSV_BYTES,
    MAX_RUN_SIDECAR_BYTES,
    MAX_SPEC_NUMBER_CHARS,
    MAX_VALUE,
    MAX_VIEW_STEPS,
)
from ccmc.result import STATUSES
from ccmc.spec.files import UnreadableFileError, read_bounded
from ccmc.spec.loader import format_path
from ccmc.spec.text import cut

POSE_COLUMNS = ("x_mm", "y_mm", "z_mm", "rx_rad", "ry_rad", "rz_rad")
TRAILER = (*(f"commanded_{c}" for c in POSE_COLUMNS), *(f"achieved_{c}" for c in POSE_COLUMNS), "solve_time_s")
MAX_CSV_ISSUES = 10
"""Most problems of a CSV listed in one error (the first ones, in file order)."""


# -- the CSV ---------------------------------------------------------------------------------


@dataclass
class RunTable:
    """The rows of a run's CSV: per step the status, the joints after it, commanded and achieved poses."""

    file: str
    joint_names: tuple[str, ...]
    status: list[str]
    q: Array
    """(steps, n) joints after each step (mm, rad)."""
    commanded: Array
    """(steps, 6) commanded pose of the command frame, [x, y, z, rx, ry, rz] (mm, rad)."""
    achieved: Array

    @property
    def steps(self) -> int:
        return len(self.status)


def issue(file: str, line: int, column: int, fld: str, message: str) -> SpecIssue:
    return SpecIssue(file, line, column, fld, message)


def _text(path: Path, limit: int, what: str) -> str:
    """The UTF-8 text of a regular file of at most ``limit`` bytes; SpecError naming it otherwise."""
    file = str(path)
    try:
        raw = read_bounded(path, limit)
    except UnreadableFileError as exc:
        message = exc.message
        if exc.too_large:
            message = f"{what} is larger than {limit} bytes (ccmc.limits), more than ccmc view reads"
        raise SpecError([issue(file, 0, 0, "", message)]) from None
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw.count(b"\n", 0, exc.start) + 1
        column = exc.start - (raw.rfind(b"\n", 0, exc.start) + 1) + 1
        message = f"byte 0x{raw[exc.start]:02x} is not UTF-8 text: not a file ccmc wrote"
        raise SpecError([issue(file, line, column, "", message)]) from None


def _number(text: str) -> float | None:
    """``text`` as a finite float within MAX_VALUE, or None."""
    if len(text) > MAX_SPEC_NUMBER_CHARS:
        return None
    try:
        value = float(text)
    except ValueError:
        return None
    return value if abs(value) <= MAX_VALUE else None  # NaN fails too


def read_table(path: str | Path) -> RunTable:
    """Read and check a run's CSV (see the module docstring); SpecError listing its first problems."""
    csv_path = Path(path)
    file = str(csv_path)
    text = _text(csv_path, MAX_RUN_CSV_BYTES, "the run CSV")
    if not text.strip():
        raise SpecError([issue(file, 1, 1, "", "the file is empty; give a run CSV written by ccmc simulate")])
    reader = csv.reader(io.StringIO(text, newline=""), strict=True)
    issues: list[SpecIssue] = []
    try:
        header = next(reader)
        fixed = len(TRAILER) + 2
        if len(header) <= fixed or header[:2] != ["step", "status"] or tuple(header[-len(TRAILER) :]) != TRAILER:
            shown = cut(",".join(header[:3]))
            expected = "step,status,<joints>,commanded_x_mm,...,achieved_rz_rad,solve_time_s (ccmc simulate --out)"
            raise SpecError(
                [issue(file, 1, 1, "", f"not a ccmc run: the header starts {shown!r}; expected {expected}")]
            )
        joints = tuple(header[2 : -len(TRAILER)])
        if len(joints) > MAX_JOINTS:
            many = f"the header names {len(joints)} joints, more than a ccmc robot has ({MAX_JOINTS}, ccmc.limits)"
            raise SpecError([issue(file, 1, 1, "", many)])
        width = len(header)
        statuses: list[str] = []
        values: list[list[float]] = []
        names = ["step", "status", *joints, *TRAILER]
        for row in reader:
            line = reader.line_num
            if not row:
                continue
            k = len(statuses) + 1
            if k > MAX_VIEW_STEPS:
                too_long = f"the run has more than {MAX_VIEW_STEPS} steps (ccmc.limits.MAX_VIEW_STEPS); simulate fewer"
                raise SpecError([issue(file, line, 1, "", too_long)])
            if len(row) != width:
                short = f"the row has {len(row)} fields, the header {width} (a truncated or edited file?)"
                issues.append(issue(file, line, 1, "", short))
            else:
                numbers = _row_numbers(row, names, file, line, k, issues)
                statuses.append(row[1])
                values.append(numbers)
            if len(issues) >= MAX_CSV_ISSUES:
                break
    except csv.Error as exc:
        issues.append(issue(file, reader.line_num, 1, "", f"not valid CSV: {cut(str(exc))}"))
    if issues:
        raise SpecError(issues[:MAX_CSV_ISSUES])
    if not statuses:
        raise SpecError([issue(file, 2, 1, "", "the run has no steps (only a header)")])
    data = np.array(values, dtype=float)
    n = len(joints)
    return RunTable(file, joints, statuses, data[:, :n], data[:, n : n + 6], data[:, n + 6 : n + 12])


def _row_numbers(
    row: list[str], names: list[str], file: str, line: int, k: int, issues: list[SpecIssue]
) -> list[float]:
    """The numbers of one data row (joints, poses; solve time dropped), each checked; problems to ``issues``."""

    def column(i: int) -> int:
        return sum(len(f) + 1 for f in row[:i]) + 1

    if row[0] != str(k):
        issues.append(issue(file, line, 1, "step", f"is {cut(row[0])!r}, expected {k} (steps are 1, 2, ... in order)"))
    if row[1] not in STATUSES:
        issues.append(
            issue(
                file, line, column(1), "status", f"{cut(row[1])!r} is not a ccmc status; one of {', '.join(STATUSES)}"
            )
        )
    out: list[float] = []
    for i in range(2, len(row) - 1):
        value = _number(row[i])
        if value is None:
            bad = f"{cut(row[i])!r} is not a finite number within {MAX_VALUE:g}"
            issues.append(issue(file, line, column(i), cut(names[i]), bad))
            value = 0.0
        out.append(value)
    return out


# -- the sidecar -----------------------------------------------------------------------------


class RunSidecar(BaseModel):
    """The fields of a run's JSON sidecar (:meth:`ccmc.simulate.Trajectory.metadata`) the view reads."""

    model_config = ConfigDict(extra="ignore")

    task: str | None = Field(default=None, max_length=1000)
    task_file: str | None = Field(default=None, max_length=4096)
    robot: str | None = Field(default=None, max_length=1000)
    robot_file: str | None = Field(default=None, max_length=4096)
    command_frame: str | None = Field(default=None, max_length=1000)
    command: list[float] | list[list[float]] | None = None
    steps: int | None = Field(default=None, ge=0)
    mode: Literal["incremental", "closed-loop"] | None = None
    controller: str | None = Field(default=None, max_length=100)
    backend: str | None = Field(default=None, max_length=100)
    ccmc_version: str | None = Field(default=None, max_length=100)
    q0: list[float] | None = None
    joint_names: list[str] | None = None

    @field_validator("q0", "command", mode="before")
    @classmethod
    def _real_numbers(cls, value: Any) -> Any:
        def check(v: Any) -> None:
            if isinstance(v, list):
                for x in v:
                    check(x)
            elif isinstance(v, bool) or not isinstance(v, int | float) or not abs(v) <= MAX_VALUE:
                raise ValueError(f"must hold numbers (finite, within {MAX_VALUE:g}), got {cut(repr(v))}")

        check(value)
        return value


def _strict_json(text: str, file: str) -> Any:
    def refuse_constant(name: str) -> Any:
        raise ValueError(f"{name} is not a JSON number")

    def pairs(items: list[tuple[str, Any]]) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for key, value in items:
            if key in out:
                raise ValueError(f"the key {cut(key)!r} appears twice")
            out[key] = value
        return out

    try:
        return json.loads(text, parse_constant=refuse_constant, object_pairs_hook=pairs)
    except json.JSONDecodeError as exc:
        raise SpecError([issue(file, exc.lineno, exc.colno, "", f"not valid JSON: {exc.msg}")]) from None
    except ValueError as exc:
        raise SpecError([issue(file, 0, 0, "", f"not strict JSON: {cut(str(exc))}")]) from None
    except RecursionError:
        raise SpecError([issue(file, 0, 0, "", "the JSON is nested too deeply to be a run's sidecar")]) from None


def read_sidecar(path: str | Path) -> RunSidecar:
    """Read and check a run's JSON sidecar; SpecError with the field of each problem."""
    file = str(path)
    data = _strict_json(_text(Path(path), MAX_RUN_SIDECAR_BYTES, "the sidecar"), file)
    if not isinstance(data, dict):
        raise SpecError([issue(file, 1, 1, "", "the top level must be an object (a run's sidecar)")])
    try:
        return RunSidecar.model_validate(data)
    except ValidationError as exc:
        issues = []
        for err in exc.errors(include_url=False)[:MAX_CSV_ISSUES]:
            loc = [p for p in err["loc"] if not (isinstance(p, str) and p.startswith(("list[", "function-")))]
            issues.append(issue(file, 0, 0, format_path(loc), cut(str(err["msg"]).removeprefix("Value error, "), 200)))
        raise SpecError(issues) from None
