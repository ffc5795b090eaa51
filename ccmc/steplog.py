"""Step logs and their replay: what a controller saw and did, one JSON line per step.

A log starts with a header line (format, ccmc version, backend, controller settings, the
robot and task files with their SHA-256) and then has one line per control step:

``{"step": 1, "q": [...], "command": [...], "weights": {objective: [...]}, "status": "ok",
"message": "", "dq": [...], "fingerprint": "<sha256>", "backend": "clarabel", "ccmc": "0.1.0"}``

Floats are written as JSON numbers by ``repr`` (the shortest text that reads back to the
same double), and as the strings ``"nan"``, ``"inf"``, ``"-inf"`` when not finite, so every
value reads back bit for bit. ``weights`` are the objectives' effective weights
(importance x dimensional scale, eq. 21) in effect for the step. ``fingerprint`` is the
SHA-256 of the values of every cvxpy Parameter of the compiled problem after the step, in
``problem.parameters()`` order: the problem data the solver saw. (A step that holds before
the data are updated, ``invalid-input`` or ``singular``, leaves the previous step's values.)

:func:`replay` rebuilds the controller from the header and re-runs every step from its
logged inputs: with the same backend and ccmc version, dq must come out bit-identical.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import IO, Any

import numpy as np

from ccmc.controller import Controller
from ccmc.errors import InputError, SpecError, SpecIssue
from ccmc.kinematics.transforms import Array
from ccmc.result import StepResult

FORMAT = "ccmc-steplog"
FORMAT_VERSION = 1

_NON_FINITE = {"nan": math.nan, "inf": math.inf, "-inf": -math.inf}


def _version() -> str:
    from ccmc import __version__

    return __version__


# -- lossless floats ----------------------------------------------------------------------


def encode(values: Any) -> Any:
    """``values`` as (nested) lists of JSON numbers, exact; non-finite as 'nan' / 'inf' / '-inf'.

    Something that is not numbers at all (a wrong input the controller refused) is kept as
    ``{"repr": "..."}``.
    """
    try:
        arr = np.asarray(values, dtype=float)
    except (TypeError, ValueError):
        return {"repr": repr(values)}
    return _encode_list(arr.tolist())


def _encode_list(x: Any) -> Any:
    if isinstance(x, list):
        return [_encode_list(v) for v in x]
    if math.isfinite(x):
        return x
    return "nan" if math.isnan(x) else ("inf" if x > 0 else "-inf")


def decode(data: Any) -> Any:
    """The inverse of :func:`encode`: a float array (or the logged repr text of a wrong input)."""
    if isinstance(data, dict) and "repr" in data:
        return str(data["repr"])
    return np.array(_decode_list(data), dtype=float)


def _decode_list(x: Any) -> Any:
    if isinstance(x, list):
        return [_decode_list(v) for v in x]
    if isinstance(x, str):
        if x not in _NON_FINITE:
            raise ValueError(f"'{x}' is not a number")
        return _NON_FINITE[x]
    if isinstance(x, bool) or not isinstance(x, int | float):
        raise ValueError(f"{x!r} is not a number")
    return float(x)


# -- fingerprints and file hashes ---------------------------------------------------------


def fingerprint(controller: Controller) -> str:
    """SHA-256 of every Parameter value of the compiled problem, in ``problem.parameters()`` order
    (after :meth:`Controller.sync_terms`: the same on the fast and the per-term path)."""
    controller.sync_terms()
    h = hashlib.sha256()
    for param in controller.compiled.problem.parameters():
        h.update(param.name().encode())
        value = param.value
        if value is None:
            h.update(b"\0unset")
            continue
        arr = np.ascontiguousarray(value, dtype="<f8")
        h.update(repr(arr.shape).encode())
        h.update(arr.tobytes())
    return h.hexdigest()


def file_hash(path: str | Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _robot_files(path: Path) -> list[Path]:
    """The robot file and the files it ``extend``s, in order (stops at anything unreadable)."""
    from ccmc.spec.loader import load_source

    files = [path]
    while len(files) < 32:
        try:
            base = load_source(files[-1]).data.get("extend")
        except SpecError:
            break
        if not isinstance(base, str):
            break
        nxt = (files[-1].parent / base).resolve()
        if nxt in files or not nxt.is_file():
            break
        files.append(nxt)
    return files


def _describe_file(path: Path, robot: bool) -> dict[str, Any]:
    files = _robot_files(path) if robot else [path]
    return {
        "path": str(path),
        "files": [{"path": str(f), "sha256": file_hash(f)} for f in files],
    }


# -- writing ------------------------------------------------------------------------------


class StepLog:
    """Writes a step log for ``controller``: a header now, then one line per :meth:`record`.

    ``robot_path`` / ``task_path`` default to the files the robot and task were loaded from
    (a log of a robot or task built in Python cannot be replayed). Use as a context manager,
    or call :meth:`close`. :meth:`on_step` is a ``simulate`` callback. Lines are flushed as
    they are written, so a log survives a crash of the run up to its last step.
    """

    def __init__(
        self,
        path: str | Path,
        controller: Controller,
        *,
        robot_path: str | Path | None = None,
        task_path: str | Path | None = None,
    ) -> None:
        if not isinstance(controller, Controller):
            raise InputError(f"a step log needs a ccmc Controller (not the baseline), got {type(controller).__name__}")
        self.path = Path(path)
        self.controller = controller
        robot_file = robot_path if robot_path is not None else controller.robot.source
        task_source = controller.task.source
        task_file = task_path if task_path is not None else (task_source.file if task_source else None)
        self.steps = 0
        self.header: dict[str, Any] = {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            "ccmc": _version(),
            "backend": controller.backend.name,
            "robot": _describe_file(Path(robot_file).resolve(), robot=True) if robot_file else None,
            "task": _describe_file(Path(task_file).resolve(), robot=False) if task_file else None,
            "controller": {
                "deadline": controller.deadline,
                "singular_tol": controller.singular_tol,
                "nonlinear_check": controller.nonlinear_check,
                "diagnose_infeasible": controller.diagnose_infeasible,
            },
            "objectives": controller.objective_names,
            "joints": list(controller.robot.joint_names),
        }
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file: IO[str] | None = self.path.open("w", encoding="utf-8", buffering=1)
        except OSError as exc:
            raise InputError(f"cannot write the step log {self.path}: {exc.strerror or exc}") from None
        self._write(self.header)

    def _write(self, record: dict[str, Any]) -> None:
        if self._file is None:
            raise InputError(f"the step log {self.path} is closed")
        self._file.write(json.dumps(record, allow_nan=False, separators=(",", ":")) + "\n")

    def record(self, step: int, q: Any, command: Any, result: StepResult) -> None:
        """Log one step: its inputs, the weights in effect, and the controller's answer."""
        compiled = self.controller.compiled
        self._write(
            {
                "step": int(step),
                "q": encode(q),
                "command": encode(command),
                "weights": {o.name: encode(o.weights) for o in compiled.objectives},
                "status": result.status,
                "message": result.message,
                "dq": encode(result.dq),
                "fingerprint": fingerprint(self.controller),
                "backend": self.controller.backend.name,
                "ccmc": self.header["ccmc"],
            }
        )
        self.steps += 1

    def on_step(self, step: int, q_before: Array, command: Array, result: StepResult) -> None:
        """``simulate``'s ``on_step`` callback: :meth:`record` the step."""
        self.record(step, q_before, command, result)

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None

    def __enter__(self) -> StepLog:
        return self

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        self.close()


# -- reading and replaying ----------------------------------------------------------------


@dataclass(frozen=True)
class LoggedStep:
    """One step line of a log, decoded (``line``: its line number in the file)."""

    line: int
    step: int
    q: Array | str
    command: Array | str
    weights: dict[str, Array]
    status: str
    dq: Array
    fingerprint: str
    backend: str
    version: str


@dataclass(frozen=True)
class StepDifference:
    """A step whose replay differs from the log."""

    step: int
    logged_status: str
    replayed_status: str
    max_ddq: float
    """max |dq_replayed - dq_logged| (mm, rad); inf when the shapes differ."""
    fingerprint_differs: bool

    def __str__(self) -> str:
        parts = []
        if self.logged_status != self.replayed_status:
            parts.append(f"status {self.logged_status} -> {self.replayed_status}")
        if self.max_ddq != 0 or self.logged_status == self.replayed_status:
            parts.append(f"max |ddq| {self.max_ddq:.3g}")
        if self.fingerprint_differs:
            parts.append("problem data differ")
        return f"step {self.step}: " + ", ".join(parts)


@dataclass
class ReplayReport:
    """What :func:`replay` found. ``identical`` when every dq and status came out the same."""

    path: str
    backend: str
    logged_backend: str
    logged_version: str
    steps: int = 0
    differences: list[StepDifference] = field(default_factory=list)
    max_ddq: float = 0.0
    """The largest |dq_replayed - dq_logged| over all steps (mm, rad)."""
    bit_exact_steps: int = 0
    timing_steps: list[int] = field(default_factory=list)
    """Steps logged as ``deadline``: their outcome depended on time, so they are not compared."""
    notes: list[str] = field(default_factory=list)
    """Why bit-exactness may not be expected (another backend or version, changed files)."""
    tolerance: float = 0.0

    @property
    def status_mismatches(self) -> list[StepDifference]:
        return [d for d in self.differences if d.logged_status != d.replayed_status]

    @property
    def fingerprint_mismatches(self) -> list[StepDifference]:
        return [d for d in self.differences if d.fingerprint_differs]

    @property
    def failures(self) -> list[StepDifference]:
        """Differences beyond ``tolerance``: a status, problem data, or dq further apart than it."""
        return [
            d
            for d in self.differences
            if d.logged_status != d.replayed_status or d.fingerprint_differs or d.max_ddq > self.tolerance
        ]

    @property
    def identical(self) -> bool:
        return not self.failures

    def summary(self, max_lines: int = 10) -> str:
        same = self.backend == self.logged_backend and self.logged_version == _version()
        how = "bit-exact expected" if same else "bit-exactness not expected"
        lines = [
            f"replayed {self.steps} steps of {self.path} with backend {self.backend} "
            f"(logged: {self.logged_backend}, ccmc {self.logged_version}; {how})",
            f"dq bit-identical on {self.bit_exact_steps} of {self.steps - len(self.timing_steps)} compared steps, "
            f"max |ddq| {self.max_ddq:.3g}; status mismatches {len(self.status_mismatches)}; "
            f"problem-data mismatches {len(self.fingerprint_mismatches)}",
        ]
        if self.timing_steps:
            lines.append(f"not compared (logged 'deadline', timing-dependent): {len(self.timing_steps)} steps")
        lines += [f"note: {n}" for n in self.notes]
        failures = self.failures
        lines += [f"  {d}" for d in failures[:max_lines]]
        if len(failures) > max_lines:
            lines.append(f"  ... and {len(failures) - max_lines} more")
        if failures:
            lines.append(
                f"DIFFERENT: {len(failures)} steps differ" + (f" (beyond {self.tolerance:g})" if self.tolerance else "")
            )
        else:
            lines.append("IDENTICAL" if self.max_ddq == 0 else f"SAME within {self.tolerance:g}")
        return "\n".join(lines)


def _issue(path: Path, line: int, message: str, fld: str = "") -> SpecError:
    return SpecError([SpecIssue(str(path), line, 1, fld, message)])


def read_log(path: str | Path) -> tuple[dict[str, Any], Iterator[LoggedStep]]:
    """The header of a step log and an iterator over its decoded steps (SpecError if malformed)."""
    file = Path(path)
    try:
        handle = file.open(encoding="utf-8")
    except OSError as exc:
        raise SpecError([SpecIssue(str(file), 0, 0, "", f"cannot read the step log: {exc.strerror or exc}")]) from None
    try:
        first = handle.readline()
        header = json.loads(first) if first.strip() else None
    except (json.JSONDecodeError, UnicodeDecodeError):
        header = None
    if not isinstance(header, dict) or header.get("format") != FORMAT:
        handle.close()
        raise _issue(file, 1, f"not a ccmc step log (the first line must be its {FORMAT} header)")
    if header.get("format_version") != FORMAT_VERSION:
        handle.close()
        raise _issue(file, 1, f"step log format {header.get('format_version')!r}; this ccmc reads {FORMAT_VERSION}")

    def steps() -> Iterator[LoggedStep]:
        with handle:
            for number, text in enumerate(handle, start=2):
                if not text.strip():
                    continue
                try:
                    rec = json.loads(text)
                    yield LoggedStep(
                        line=number,
                        step=int(rec["step"]),
                        q=decode(rec["q"]),
                        command=decode(rec["command"]),
                        weights={str(k): decode(v) for k, v in rec["weights"].items()},
                        status=str(rec["status"]),
                        dq=decode(rec["dq"]),
                        fingerprint=str(rec["fingerprint"]),
                        backend=str(rec.get("backend", header.get("backend"))),
                        version=str(rec.get("ccmc", header.get("ccmc"))),
                    )
                except (json.JSONDecodeError, UnicodeDecodeError) as exc:
                    raise _issue(file, number, f"not a JSON line: {exc}") from None
                except KeyError as exc:
                    raise _issue(file, number, "missing in this step line", str(exc.args[0])) from None
                except (TypeError, ValueError, AttributeError) as exc:
                    raise _issue(file, number, f"malformed step line: {exc}") from None

    return header, steps()


def _logged_file(header: dict[str, Any], kind: str, override: str | Path | None, notes: list[str]) -> Path:
    if override is not None:
        notes.append(f"{kind} file given on the command line: {override}")
        return Path(override)
    entry = header.get(kind)
    if not isinstance(entry, dict) or not entry.get("path"):
        raise InputError(f"the log names no {kind} file (built in Python?); give one with --{kind}")
    path = Path(str(entry["path"]))
    for f in entry.get("files", []):
        try:
            now = file_hash(f["path"])
        except OSError:
            notes.append(f"{kind} file {f['path']} is gone")
            continue
        if now != f.get("sha256"):
            notes.append(f"{kind} file {f['path']} changed since the run (sha256 differs)")
    return path


def replay(
    path: str | Path,
    *,
    backend: str | None = None,
    robot_path: str | Path | None = None,
    task_path: str | Path | None = None,
    tolerance: float = 0.0,
) -> ReplayReport:
    """Re-run every logged step from its logged inputs and compare with what was logged.

    The controller is rebuilt from the header's robot and task files and settings (without a
    deadline: time is not replayable), with the logged backend unless ``backend`` is given.
    Before each step the logged weights are set. A step differs when its status, its problem
    data (fingerprint) or its dq (bit for bit) differ; ``tolerance`` (mm, rad) relaxes the dq
    comparison for ``identical``, e.g. when replaying with another backend.
    """
    from ccmc.robot_file import load_robot
    from ccmc.task import load_task

    header, steps = read_log(path)
    notes: list[str] = []
    robot = load_robot(_logged_file(header, "robot", robot_path, notes))
    task = load_task(_logged_file(header, "task", task_path, notes))
    logged_backend = str(header.get("backend"))
    name = backend or logged_backend
    settings = dict(header.get("controller") or {})
    settings.pop("deadline", None)
    allowed = {"singular_tol", "nonlinear_check", "diagnose_infeasible"}
    controller = Controller(robot, task, backend=name, **{k: v for k, v in settings.items() if k in allowed})
    version = str(header.get("ccmc"))
    if version != _version():
        notes.append(f"the log was written by ccmc {version}; this is ccmc {_version()}")
    if name != logged_backend:
        notes.append(f"replaying with backend {name}; the log used {logged_backend}")
    report = ReplayReport(
        path=str(path), backend=name, logged_backend=logged_backend, logged_version=version, tolerance=tolerance
    )
    objectives = {o.name: o for o in controller.compiled.objectives}
    for logged in steps:
        for obj_name, weights in logged.weights.items():
            term = objectives.get(obj_name)
            if term is None or np.shape(weights) != term.weights.shape:
                raise _issue(Path(path), logged.line, f"objective '{obj_name}' is not in this task (or has other DOF)")
            term.set_weights(weights)
        result = controller.step(logged.q, logged.command)
        report.steps += 1
        if logged.status == "deadline":
            report.timing_steps.append(logged.step)
            continue
        ddq = _max_abs_difference(result.dq, logged.dq)
        report.max_ddq = max(report.max_ddq, ddq)
        same_bits = result.dq.shape == logged.dq.shape and result.dq.tobytes() == logged.dq.astype(float).tobytes()
        report.bit_exact_steps += same_bits
        data_differs = fingerprint(controller) != logged.fingerprint
        if not same_bits or result.status != logged.status or data_differs:
            report.differences.append(StepDifference(logged.step, logged.status, result.status, ddq, data_differs))
    report.notes = notes
    return report


def _max_abs_difference(a: Array, b: Array) -> float:
    if a.shape != b.shape:
        return math.inf
    with np.errstate(invalid="ignore"):
        d = np.abs(a - b)
    return float(np.max(d, initial=0.0)) if not np.isnan(d).any() else math.inf
