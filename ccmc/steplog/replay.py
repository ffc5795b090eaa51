"""Replaying a step log: rebuild the controller from the header, re-run every logged step.

With the logged backend and ccmc version every ``dq`` must come out bit-identical. The log
is read twice: once whole, to check it (its chain, its closing record, every field) before
any file it names is read or any controller is built; then step by step as it is replayed
(checked again: a log that changes in between is refused).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ccmc.controller import Controller
from ccmc.errors import InputError
from ccmc.kinematics.transforms import Array
from ccmc.limits import MAX_WEIGHT
from ccmc.steplog.fingerprint import fingerprint
from ccmc.steplog.reader import LoggedSteps, LogIntegrityError, read_log
from ccmc.steplog.records import LogHeader, Where
from ccmc.steplog.sources import load_sources


def _version() -> str:
    from ccmc import __version__

    return __version__


@dataclass(frozen=True)
class StepDifference:
    """A step whose replay differs from the log."""

    step: int
    logged_status: str
    replayed_status: str
    max_ddq: float
    """max |dq_replayed - dq_logged| (mm, rad); inf when the shapes differ."""
    fingerprint_differs: bool
    # (messages are not compared: whether an infeasible step's blocking rows are named, for
    # one, depends on more than the log holds)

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
    """Why bit-exactness may not be expected (another backend or version, other files), and why
    the log's completeness is not proven (with ``allow_unproven``)."""
    tolerance: float = 0.0
    complete: bool = True
    """The log proved it is whole: every line chained, the closing record found and matching."""
    chain: str = ""
    """The log's final chain hash (its closing record's), when ``complete``."""
    hash: str = ""
    """How the log's lines are chained: ``sha256``, ``hmac-sha256`` (checked with the key), ``""``."""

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
        if self.complete:
            whole = f"log complete and intact: {self.hash} chain and closing record verified (final {self.chain[:16]})"
        else:
            whole = "log NOT proven complete (see the notes)"
        lines = [
            f"replayed {self.steps} steps of {self.path} with backend {self.backend} "
            f"(logged: {self.logged_backend}, ccmc {self.logged_version}; {how})",
            whole,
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
            verdict = "IDENTICAL" if self.max_ddq == 0 else f"SAME within {self.tolerance:g}"
            lines.append(verdict if self.complete else f"{verdict} (on the steps the log has; completeness not proven)")
        return "\n".join(lines)


def _check_whole(path: str, key: bytes | None, allow_unproven: bool) -> tuple[LogHeader, LoggedSteps]:
    """Read the whole log once, checking every line, before anything else is done with it."""
    header, steps = read_log(path, key=key, allow_unproven=allow_unproven)
    with steps:
        for _ in steps:
            pass
    return header, steps


def _changed_meanwhile(path: str, line: int) -> LogIntegrityError:
    return LogIntegrityError(path, line, "the log changed while it was being replayed")


def replay(
    path: str | Path,
    *,
    backend: str | None = None,
    robot_path: str | Path | None = None,
    task_path: str | Path | None = None,
    tolerance: float = 0.0,
    allow_unproven: bool = False,
    key: bytes | None = None,
) -> ReplayReport:
    """Re-run every logged step from its logged inputs and compare with what was logged.

    The whole log is checked first (:func:`~ccmc.steplog.read_log`: its chain and closing
    record, every field; ``key`` for a keyed log). The controller is rebuilt from the header's
    robot and task files (checked: :mod:`ccmc.steplog.sources`; ``robot_path`` / ``task_path``
    replace them) and settings, without a deadline (time is not replayable), with the logged
    backend unless ``backend`` is given. Before each step the logged weights are set. A step
    differs when its status, its problem data (fingerprint) or its dq (bit for bit) differ;
    ``tolerance`` (mm, rad) relaxes the dq comparison for ``identical``, e.g. when replaying
    with another backend. ``allow_unproven`` replays a log that cannot prove it is complete
    (no closing record, format 1) instead of raising :class:`LogIntegrityError`.
    """
    if isinstance(tolerance, bool) or not isinstance(tolerance, int | float) or not tolerance >= 0:
        raise InputError(f"the tolerance must be a number >= 0 (mm, rad), got {tolerance!r}")
    file = str(path)
    header, checked = _check_whole(file, key, allow_unproven)
    notes = list(checked.notes)
    robot, task, _, _ = load_sources(header, file, robot_path, task_path, notes)
    name = backend or header.backend
    controller = Controller(
        robot,
        task,
        backend=name,
        singular_tol=header.singular_tol,
        nonlinear_check=header.nonlinear_check,
        diagnose_infeasible=header.diagnose_infeasible,
    )
    check_objectives(controller, header)
    if header.ccmc != _version():
        notes.append(f"the log was written by ccmc {header.ccmc}; this is ccmc {_version()}")
    if name != header.backend:
        notes.append(f"replaying with backend {name}; the log used {header.backend}")
    report = ReplayReport(
        path=file,
        backend=name,
        logged_backend=header.backend,
        logged_version=header.ccmc,
        tolerance=float(tolerance),
        notes=notes,
        complete=bool(checked.complete),
        chain=checked.final if checked.complete else "",
        hash=header.hash,
    )
    again, steps = read_log(file, key=key, allow_unproven=allow_unproven)
    if again != header:
        steps.close()
        raise _changed_meanwhile(file, 1)
    objectives = {o.name: o for o in controller.compiled.objectives}
    with steps:
        for logged in steps:
            where = Where(file, logged.line)
            for obj_name, weights in logged.weights.items():
                term = objectives[obj_name]  # the header's objectives, checked above
                if weights.shape != term.weights.shape:
                    size = f"must have {term.weights.size} entries (the objective's DOF), got {weights.size}"
                    raise where.error(f"weights.{obj_name}", size)
                if np.any(weights > MAX_WEIGHT * term.scale * (1 + 1e-9)):
                    raise where.error(f"weights.{obj_name}", f"an importance above MAX_WEIGHT ({MAX_WEIGHT:g})")
                term.set_weights(weights)
            if logged.envelopes is not None:
                try:
                    controller.change_envelopes(logged.envelopes.get("scene"), logged.envelopes.get("envelopes"))
                except InputError as exc:
                    raise where.error("envelopes", str(exc)) from None
            result = controller.step(logged.q, logged.command)
            report.steps += 1
            if logged.status == "deadline":
                report.timing_steps.append(logged.step)
                continue
            ddq = _max_abs_difference(result.dq, logged.dq)
            report.max_ddq = max(report.max_ddq, ddq)
            same_bits = result.dq.shape == logged.dq.shape and result.dq.tobytes() == logged.dq.tobytes()
            report.bit_exact_steps += same_bits
            data_differs = fingerprint(controller) != logged.fingerprint
            if not same_bits or result.status != logged.status or data_differs:
                report.differences.append(StepDifference(logged.step, logged.status, result.status, ddq, data_differs))
    if steps.steps != checked.steps or steps.final != checked.final or steps.complete != checked.complete:
        raise _changed_meanwhile(file, steps.steps + 1)
    return report


def check_objectives(controller: Controller, header: LogHeader) -> None:
    """InputError unless ``controller``'s task has the log's objectives (it is the run's task)."""
    if tuple(controller.objective_names) != header.objectives:
        raise InputError(
            f"the task's objectives ({', '.join(controller.objective_names)}) are not the log's "
            f"({', '.join(header.objectives)}); give the task of the run with --task"
        )


def _max_abs_difference(a: Array, b: Array) -> float:
    if a.shape != b.shape:
        return math.inf
    with np.errstate(invalid="ignore"):
        d = np.abs(a - b)
    return float(np.max(d, initial=0.0)) if not np.isnan(d).any() else math.inf
