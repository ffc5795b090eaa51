"""Writing a step log: a header, one sealed line per step, a closing record when closed."""

from __future__ import annotations

import contextlib
import errno
import math
import operator
import os
import stat
from pathlib import Path
from types import TracebackType
from typing import Any, NamedTuple

from ccmc.controller import Controller
from ccmc.errors import InputError
from ccmc.kinematics.transforms import Array
from ccmc.limits import MAX_LOG_LINE_BYTES
from ccmc.output import OutputError, ensure_directory
from ccmc.result import StepResult
from ccmc.steplog.chain import GENESIS, Chain
from ccmc.steplog.encoding import encode, encode_input, log_message
from ccmc.steplog.fingerprint import fingerprint
from ccmc.steplog.records import FORMAT, FORMAT_VERSION, MAX_STEP
from ccmc.steplog.sources import describe


class StepLine(NamedTuple):
    """A step's line, sealed by :meth:`StepLog.seal` and not yet written."""

    step: int
    data: bytes
    """the line as written, with its newline (UTF-8)"""
    prev: str
    """the chain of the line it follows"""
    chain: str


def _version() -> str:
    from ccmc import __version__

    return __version__


def _reason(exc: OSError) -> str:
    return exc.strerror or errno.errorcode.get(exc.errno or 0, "") or type(exc).__name__


def _setting(name: str, value: float | None) -> float | None:
    """A controller setting as the header holds it: a number >= 0, or null (an infinite deadline: none)."""
    if value is None or (name == "deadline" and value == math.inf):
        return None
    number = float(value)
    if not math.isfinite(number) or number < 0:
        raise InputError(f"cannot log the controller setting {name}={value!r}: not a finite number >= 0")
    return number


class StepLog:
    """Writes a step log for ``controller``: a header now, a line per :meth:`record`, and the
    closing record (the step count) at :meth:`close`.

    ``robot_path`` / ``task_path`` default to the files the robot and task were loaded from
    (a log of a robot or task built in Python cannot be replayed without ``--robot`` /
    ``--task``). ``key`` (16 bytes or more): chain the lines with HMAC-SHA256 instead of
    SHA-256, so that only a holder of the key can rewrite the log undetected. Use as a context
    manager, or call :meth:`close`. :meth:`on_step` is a ``simulate`` callback.

    Every line goes to the file with one ``write`` as it is recorded (no buffer in this
    process), so a crash of the run loses at most the line being written, and the log then
    lacks its closing record: replay reports it as incomplete. Every problem with the file
    (a directory, a FIFO or device, a full disk) is an :class:`~ccmc.errors.InputError` that
    names it.
    """

    def _cannot(self, why: str) -> OutputError:
        return OutputError(f"cannot write the step log {self.path}: {why}", why)

    def __init__(
        self,
        path: str | Path,
        controller: Controller,
        *,
        robot_path: str | Path | None = None,
        task_path: str | Path | None = None,
        key: bytes | None = None,
    ) -> None:
        if not isinstance(controller, Controller):
            raise InputError(f"a step log needs a ccmc Controller (not the baseline), got {type(controller).__name__}")
        try:
            self._chain = Chain(key)
        except ValueError as exc:
            raise InputError(str(exc)) from None
        self.path = Path(path)
        self.controller = controller
        robot_file = robot_path if robot_path is not None else controller.robot.source
        task_source = controller.task.source
        task_file = task_path if task_path is not None else (task_source.file if task_source else None)
        self.steps = 0
        self._last_step: int | None = None
        self._prev = GENESIS
        self._fd: int | None = None
        self.header: dict[str, Any] = {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            "hash": self._chain.name,
            "ccmc": _version(),
            "backend": controller.backend.name,
            "robot": describe(Path(robot_file).resolve(), "robot") if robot_file else None,
            "task": describe(Path(task_file).resolve(), "task") if task_file else None,
            "controller": {
                "deadline": _setting("deadline", controller.deadline),
                "singular_tol": _setting("singular_tol", controller.singular_tol),
                "nonlinear_check": bool(controller.nonlinear_check),
                "diagnose_infeasible": bool(controller.diagnose_infeasible),
            },
            "objectives": controller.objective_names,
            "joints": list(controller.robot.joint_names),
        }
        named = [Path(f["path"]) for kind in ("robot", "task") if self.header[kind] for f in self.header[kind]["files"]]
        if self._resolved() in named:
            raise self._cannot("it is the run's robot or task file")
        self._fd = self._open()
        self._write(self.header)

    def _resolved(self) -> Path | None:
        try:
            return self.path.resolve()
        except (OSError, RuntimeError, ValueError):
            return None

    def _open(self) -> int:
        try:
            ensure_directory(self.path.parent, "the step log", self.path)  # names the part of the path that is a file
            try:
                mode = os.stat(self.path).st_mode
            except FileNotFoundError:
                mode = stat.S_IFREG
            if not stat.S_ISREG(mode):  # a FIFO would block, a device is no log
                raise self._cannot("it exists and is not a regular file")
            flags = os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0)
            fd = os.open(self.path, flags, 0o644)
        except OSError as exc:
            raise self._cannot(_reason(exc)) from None
        except ValueError as exc:  # a NUL byte in the path
            raise OutputError(f"cannot write the step log {self.path!r}: {exc}") from None
        if not stat.S_ISREG(os.fstat(fd).st_mode):  # replaced since the stat above
            os.close(fd)
            raise self._cannot("it is not a regular file")
        os.set_blocking(fd, True)
        return fd

    def _write(self, record: dict[str, Any]) -> None:
        self._put(*self._line(record))

    def _line(self, record: dict[str, Any]) -> tuple[bytes, str]:
        """``record`` sealed after the last line written: its bytes and its chain."""
        if self._fd is None:
            raise InputError(f"the step log {self.path} is closed")
        line, chain = self._chain.seal(record, self._prev)
        data = line.encode()
        if len(data) > MAX_LOG_LINE_BYTES + 1:
            raise InputError(
                f"a line of the step log {self.path} would have {len(data)} bytes, over MAX_LOG_LINE_BYTES "
                f"({MAX_LOG_LINE_BYTES}); the task has too many objectives to log"
            )
        return data, chain

    def _put(self, data: bytes, chain: str) -> None:
        """One sealed line to the file, whole (one ``write`` unless the system writes less)."""
        if self._fd is None:
            raise InputError(f"the step log {self.path} is closed")
        view = memoryview(data)
        try:
            while view:
                written = os.write(self._fd, view)
                view = view[written:]
        except OSError as exc:
            self._abandon()
            raise self._cannot(_reason(exc)) from None
        self._prev = chain

    def _abandon(self) -> None:
        """After a failed write: close the file without a closing record (the log is incomplete)."""
        fd = getattr(self, "_fd", None)  # (None too when __init__ failed before the file was opened)
        if fd is not None:
            self._fd = None
            with contextlib.suppress(OSError):
                os.close(fd)

    def record(self, step: int, q: Any, command: Any, result: StepResult) -> None:
        """Log one step: its inputs, the weights in effect, and the controller's answer.

        ``step`` numbers go up by one from the first (any number >= 0).
        """
        self.write(self.seal(step, q, command, result))

    def seal(self, step: int, q: Any, command: Any, result: StepResult) -> StepLine:
        """The line :meth:`record` writes for this step, made but not yet written (:meth:`write`).

        All of a line's work but its write: the problem's fingerprint, the encoding, the chain.
        A loop with a time budget makes the line, then decides whether the step is in time,
        and writes the line of what it does (``ccmc.teleop.TeleopLoop``). Nothing changes
        until :meth:`write`: a line sealed and not written is just dropped.
        """
        try:
            number = -1 if isinstance(step, bool) else operator.index(step)
        except TypeError:
            number = -1
        if not 0 <= number <= MAX_STEP:
            raise InputError(f"a step number must be a whole number from 0 to 2**53, got {step!r}")
        step = number
        if self._last_step is not None and step != self._last_step + 1:
            raise InputError(f"step numbers in a log go up by one: step {self._last_step} is followed by {step}")
        compiled = self.controller.compiled
        record: dict[str, Any] = {
            "step": step,
            "q": encode_input(q),
            "command": encode_input(command),
            "weights": {o.name: encode(o.weights) for o in compiled.objectives},
            "status": result.status,
            "message": log_message(result.message),
            "dq": encode(result.dq),
            "fingerprint": fingerprint(self.controller),
        }
        state = self.controller.envelope_state()
        if state:  # the envelopes in effect (scene poses, margins, on/off): replay sets them
            record["envelopes"] = state
        data, chain = self._line(record)
        return StepLine(step, data, self._prev, chain)

    def write(self, line: StepLine) -> None:
        """Write a line made by :meth:`seal` (it must follow the last line written)."""
        if line.prev != self._prev:
            raise InputError(f"a line sealed after another line of the step log {self.path} cannot be written now")
        self._put(line.data, line.chain)
        self._last_step = line.step
        self.steps += 1

    def on_step(self, step: int, q_before: Array, command: Array, result: StepResult) -> None:
        """``simulate``'s ``on_step`` callback: :meth:`record` the step."""
        self.record(step, q_before, command, result)

    def close(self) -> None:
        """Write the closing record (the number of steps) and close the file; again: nothing."""
        if self._fd is None:
            return
        self._write({"closed": True, "steps": self.steps})
        fd, self._fd = self._fd, None
        try:
            os.close(fd)
        except OSError as exc:
            raise self._cannot(_reason(exc)) from None

    def __del__(self) -> None:
        self._abandon()  # never closed: no closing record, the log is incomplete

    def __enter__(self) -> StepLog:
        return self

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        self.close()
