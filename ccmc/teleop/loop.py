"""The fixed-rate loop from operator commands to joint commands, and its records.

Once a cycle the loop takes what its source's mailbox holds (the newest motion command, a
stop, state changes, reports), applies the state changes, decides the command of the cycle
by the freshness rule (docs/teleop.md), steps the controller and hands one record to the
sink. Nothing a message holds and nothing the controller or the sink raises can make it
move on a stale command: an invalid message is an ``error`` record, a controller that
raises holds that cycle, and any other internal error ends the loop with a zero-motion
``stopped`` record.

With a step log (:class:`~ccmc.steplog.StepLog`) every step of the controller is logged
before its record goes to the sink, so no motion reaches the sink unlogged; a log that
cannot be written ends the loop like an internal error, with reason ``log-failed``.
"""

from __future__ import annotations

import dataclasses
import math
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from ccmc.controller import Controller
from ccmc.errors import InputError
from ccmc.kinematics.transforms import Array
from ccmc.limits import MAX_TELEOP_RATE_HZ, MAX_TELEOP_SECONDS
from ccmc.output import OutputError
from ccmc.result import MOVING, STATUSES, StepResult
from ccmc.teleop.mailbox import UNKNOWN, Batch, Entry, Mailbox
from ccmc.teleop.protocol import Message, Protocol
from ccmc.teleop.sink import OutputClosedError, Record, Sink
from ccmc.teleop.sources import Clock, CommandSource

if TYPE_CHECKING:
    from ccmc.steplog import StepLine, StepLog

LOOP_STATUSES: dict[str, str] = {
    "idle": "no motion command this cycle, the last one is within the timeout; zero motion",
    "dead-man": "no motion command within the timeout (or none yet); zero motion until a new one",
    "refused": "a message could not be applied this cycle (an error record says why); zero motion this cycle",
    "stopped": "the loop ends (stop message, end of input, max cycles, a stop request or an internal error); "
    "zero motion",
}
"""Statuses of cycles that did not step the controller (the others are ``ccmc.STATUSES``)."""

END_REASONS = ("stop", "eof", "max-cycles", "requested", "interrupt", "output-closed", "log-failed", "error")
_NORMAL_ENDS = frozenset(("stop", "eof", "max-cycles", "requested", "interrupt"))
WARM_UP_NOTE = "the loop's warm-up step before its first cycle (a zero command at the start joints); not executed"
"""The message a step log gives the warm-up step (the controller's own message, if any, before it)."""


def check_timing(rate_hz: float, timeout_s: float) -> None:
    """:class:`InputError` unless the rate and the dead-man timeout are usable together."""
    if not (isinstance(rate_hz, int | float) and math.isfinite(rate_hz) and 0 < rate_hz <= MAX_TELEOP_RATE_HZ):
        raise InputError(f"rate must be in (0, {MAX_TELEOP_RATE_HZ:g}] Hz, got {rate_hz}")
    period = 1.0 / rate_hz
    if not (isinstance(timeout_s, int | float) and math.isfinite(timeout_s) and timeout_s >= period):
        raise InputError(
            f"timeout ({timeout_s * 1e3:g} ms) must be at least one cycle ({period * 1e3:g} ms at "
            f"{rate_hz:g} Hz); a few cycles is typical"
        )
    if timeout_s > MAX_TELEOP_SECONDS:
        raise InputError(
            f"timeout ({timeout_s * 1e3:g} ms) must be at most {MAX_TELEOP_SECONDS * 1e3:g} ms: it is how long "
            "the robot may go on moving after the operator's last command"
        )


@dataclass(frozen=True)
class TeleopSummary:
    """How a :meth:`TeleopLoop.run` ended."""

    reason: str
    """stop, eof, max-cycles, requested, interrupt, output-closed, log-failed or error"""
    cycles: int
    missed: int
    """cycles that took longer than one period"""
    errors: int
    """messages reported and skipped"""
    q: Array
    """the joint vector at the end (mm, rad)"""
    message: str = ""
    """for output-closed, log-failed and error: what happened"""
    log_error: str = ""
    """with a step log: why it could not be written to its closing record ("" if it was)"""


class _OutputLost(Exception):  # noqa: N818 - a signal inside the loop, not an error for users
    pass


class _LogLost(Exception):  # noqa: N818 - the same, for the step log
    pass


class _Outcome(NamedTuple):
    """What a cycle's step gives the cycle: the joint command, its status, and what to log."""

    dq: Array
    status: str
    message: str
    blocking: list[str]
    step_ms: float
    q_next: Array | None = None
    """the joints after the step, when it moves"""
    line: StepLine | None = None
    """the step's log line, to be written before the record"""


class TeleopLoop:
    """Run ``controller`` at ``rate_hz`` on messages from ``source``; one record per cycle to ``sink``.

    ``q0`` (default: the robot's home) is integrated with every executed ``dq`` unless a
    ``q`` message replaces it. ``rate_hz`` in Hz, ``timeout_s`` (the dead man) in s.
    ``warm_up`` runs one discarded zero-command step before the first cycle. ``clock`` and
    ``sleep`` default to the system's (``time.monotonic``: record times compare with other
    processes' on the same machine); tests pass a simulated pair, and the source must stamp
    arrivals on the same clock. :meth:`request_stop` may be called from any thread.

    ``log``: a :class:`~ccmc.steplog.StepLog` of ``controller``. Every step of the controller
    (the warm-up's too) is logged before the cycle's record goes to the sink; a step whose log
    line cannot be written is not executed and the loop stops (reason ``log-failed``). With a
    ``controller.deadline`` the line's making counts in the step's time: a step that is over it
    once its line is made holds (status ``deadline``). :meth:`run` closes the log when the loop
    ends (its closing record).
    """

    def __init__(
        self,
        controller: Controller,
        source: CommandSource,
        sink: Sink,
        *,
        rate_hz: float = 100.0,
        timeout_s: float = 0.25,
        q0: Any = None,
        max_cycles: int | None = None,
        warm_up: bool = True,
        clock: Clock = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
        log: StepLog | None = None,
    ) -> None:
        check_timing(rate_hz, timeout_s)
        if log is not None and getattr(log, "controller", None) is not controller:
            raise InputError("the step log must be one of the loop's controller: StepLog(path, controller)")
        whole = isinstance(max_cycles, int) and not isinstance(max_cycles, bool)
        if max_cycles is not None and (not whole or max_cycles < 1):
            raise InputError(f"max cycles must be a whole number >= 1, got {max_cycles}")
        self.period = 1.0 / rate_hz
        self.controller = controller
        self.robot = controller.robot
        self.source = source
        self.sink = sink
        self.rate_hz = rate_hz
        self.timeout = timeout_s
        self.max_cycles = max_cycles
        self.warm_up = warm_up
        self.q = self.robot.check_q(self.robot.home if q0 is None else q0).copy()
        self._clock = clock
        self._sleep = sleep
        self._zero = np.zeros(self.robot.n)
        self.mailbox = source.mailbox if source.mailbox is not None else Mailbox()
        self.mailbox.bind(Protocol.for_controller(controller), timeout_s)
        self._stop_requested = threading.Event()
        self._velocity: Array | None = None
        self._velocity_arrival = -math.inf
        self._last_command: float | None = None
        self._stop_next: str | None = None
        self._start = clock()
        self.cycles = self.missed = self.errors = 0
        self.log = log
        self.log_error = ""
        self._writing = False  # between a step's log line and its record
        self._interrupted = False

    def request_stop(self) -> None:
        """End the loop at its next cycle (thread-safe)."""
        self._stop_requested.set()

    def interrupt(self) -> None:
        """Ctrl-C, for a SIGINT handler in the loop's thread: raise ``KeyboardInterrupt`` now, or,
        while a step's log line and its record are being written, as soon as both are out (so
        that the log and the output agree on every step)."""
        if self._writing:
            self._interrupted = True
            return
        raise KeyboardInterrupt

    def _deferred_interrupt(self) -> None:
        if self._interrupted:
            self._interrupted = False
            raise KeyboardInterrupt

    # -- running ---------------------------------------------------------------------------------
    def run(self) -> TeleopSummary:
        """Run until a stop message, the end of input, ``max_cycles``, a stop request or Ctrl-C."""
        reason, detail = "interrupt", ""
        try:
            if self.warm_up:
                self._warm_up()
            self._start = self._clock()
            self._emit(self._ready())
            self._start = self._clock()  # cycle 0 is scheduled once the ready record is out
            next_start = self._start
            previous: float | None = None
            while True:
                now = self._clock()
                while now < next_start:
                    self._sleep(next_start - now)
                    now = self._clock()
                ended = self._cycle(now, now - next_start, previous)
                if ended:
                    reason = ended
                    break
                previous, next_start = now, now + self.period
        except KeyboardInterrupt:
            reason = "interrupt"
            if not self._final("interrupted (Ctrl-C)"):
                reason = "output-closed"
        except _LogLost as exc:
            reason, detail = "log-failed", str(exc)
            if not self._final(f"the step log cannot be written ({self.log_error}); the loop stopped"):
                reason = "output-closed"
        except _OutputLost as exc:
            reason, detail = "output-closed", str(exc)
        except Exception as exc:
            reason, detail = "error", f"{type(exc).__name__}: {exc}"
            self._final(f"internal error ({detail}); the loop stopped")
        reason, detail = self._close_log(reason, detail)
        if reason != "output-closed":
            end = {
                "type": "end",
                "reason": reason,
                "cycles": self.cycles,
                "missed": self.missed,
                "errors": self.errors,
                "q": self.q.tolist(),
            }
            if self.log is not None:
                end["log_steps"] = self.log.steps
            if detail:
                end["message"] = detail
            try:
                self._emit(end)
            except _OutputLost as exc:
                reason, detail = "output-closed", str(exc)
            except Exception as exc:
                reason, detail = "error", f"{type(exc).__name__}: {exc}"
        return TeleopSummary(reason, self.cycles, self.missed, self.errors, self.q.copy(), detail, self.log_error)

    def _warm_up(self) -> None:
        """The first solve of a problem is slow (solver set-up, caches): make it before cycle 0,
        with a zero command, and discard it, so that cycle 0 is not late.

        A log holds it as its first step: it leaves the solver's state (its warm start, the last
        problem data) as the first cycle finds it, so a replay must make it too.
        """
        command = np.zeros(6)
        try:
            result = self.controller.step(self.q, command)
        except Exception:  # a controller that raises is handled at each cycle
            return
        if self.log is not None and self._loggable(result):
            line = self._seal(self.q, command, _noted(result, WARM_UP_NOTE))
            self._writing = True
            try:
                self._write_line(line)
            finally:
                self._writing = False
            self._deferred_interrupt()

    def _close_log(self, reason: str, detail: str) -> tuple[str, str]:
        """The log's closing record, as the loop ends; a failure to write it is the loop's reason
        to end unless it already had another than a stop."""
        if self.log is None:
            return reason, detail
        self._writing = True
        try:
            self.log.close()
        except Exception as exc:  # OutputError: the disk filled up; anything else is a bug in the log
            self.log_error = self.log_error or str(exc)
            if reason in _NORMAL_ENDS:
                reason, detail = "log-failed", str(exc)
        finally:
            self._writing = False
        if self._interrupted:  # a Ctrl-C during the closing record: the session ends anyway
            self._interrupted = False
            if reason in _NORMAL_ENDS:
                reason = "interrupt"
        return reason, detail

    def _final(self, why: str) -> bool:
        """A last zero-motion record after an interruption or a failure; False if it could not be written."""
        try:
            self._emit(self._stopped_record(self._clock(), why, None, None, 0.0))
        except Exception:
            return False
        return True

    def _ready(self) -> Record:
        c = self.controller
        return {
            "type": "ready",
            "robot": self.robot.name,
            "task": c.task.name,
            "joints": list(self.robot.joint_names),
            "command_frame": c.compiled.command_frame,
            "objectives": c.objective_names,
            "rate_hz": self.rate_hz,
            "timeout_ms": self.timeout * 1e3,
            "input": self.source.description,
            "q": self.q.tolist(),
            "time": self._start,
            **({"log": str(self.log.path)} if self.log is not None else {}),
        }

    def _emit(self, record: Record) -> None:
        try:
            self.sink(record)
        except (OutputClosedError, OSError, ValueError) as exc:  # ValueError: a write to a closed file
            raise _OutputLost(str(exc)) from None

    def _error(self, line: int | None, message: str, count: int = 1) -> None:
        self.errors += count
        record: Record = {"type": "error", "cycle": self.cycles, "error": message}
        if line is not None:
            record["line"] = line
        self._emit(record)

    # -- one cycle -------------------------------------------------------------------------------
    def _collect(self) -> Batch:
        """Everything that arrived since the last cycle, with its reports written out."""
        if self.source.mailbox is None:  # a custom source: file what it returns
            for received in self.source.poll():
                if received.error is not None:
                    self.mailbox.report(received.line, received.error)
                else:
                    self.mailbox.put(received.text, self._arrival(received.arrival), received.line)
            if self.source.exhausted:
                self.mailbox.end()
        batch = self.mailbox.take()
        for report in batch.reports:
            self._error(report.line, report.error)
        if batch.unreported is not None:
            count, first, last = batch.unreported
            text = f"{count} more refused messages (lines {first}-{last}) are not reported one by one"
            self._error(last, text, count)
        if batch.replaced is not None:
            count, first, last = batch.replaced
            self._error(
                last,
                f"{count} dx command{'s' if count > 1 else ''} (lines {first}-{last}) replaced by a newer motion "
                "command before a cycle could run them, not executed; send at most one dx a cycle, or a velocity",
                count,
            )
        return batch

    def _arrival(self, stamp: Any) -> float:
        """A custom source's stamp, trusted no further than the loop's clock: not a finite number
        means unknown, and a stamp in the future counts as now (it cannot make a command last longer)."""
        if isinstance(stamp, bool) or not isinstance(stamp, int | float) or math.isnan(stamp) or stamp == math.inf:
            return UNKNOWN
        return min(float(stamp), self._clock())

    def _cycle(self, now: float, late: float, previous: float | None) -> str | None:
        """Run one cycle starting at clock time ``now``; the reason to end, or None."""
        batch = self._collect()
        refused = self._apply_state(batch.state)
        end: str | None = self._stop_next
        if self._stop_requested.is_set():
            end = "requested"
        motion = batch.motion
        if motion is not None and motion.arrival > now:  # filed after this cycle began: it counts from now
            motion = motion._replace(arrival=now)
        dx: Entry | None = None
        if end is None and batch.stop is not None:
            # a stop is honoured at once; only a dx in the stop message itself still runs, once
            own = motion is not None and motion.line == batch.stop and motion.message.dx is not None
            if own and motion is not None and motion.line not in refused and self._fresh(motion, now):
                dx = motion
                self._stop_next = "stop"
            if dx is None:
                end = "stop"
        elif end is None and motion is not None:
            self._velocity = None  # a newer motion command replaces a held velocity, run or not
            if motion.line in refused:
                pass  # refused whole: its error is out
            elif not self._fresh(motion, now):
                pass
            elif motion.message.dx is not None:
                dx = motion
                self._last_command = motion.arrival
            else:
                self._velocity = motion.message.v
                self._velocity_arrival = self._last_command = motion.arrival
        if end is None and dx is None and batch.ended:
            end = "eof"
        if end is None and self.max_cycles is not None and self.cycles >= self.max_cycles - 1:
            end = "max-cycles"
        if end is not None:
            why = {
                "stop": "stop message",
                "eof": "end of input",
                "max-cycles": "max cycles reached",
                "requested": "stop requested",
            }[end]
            self._emit(self._stopped_record(now, why, previous, late, self._clock() - now))
            return end

        command: Array | None = None
        origin, arrival = "none", -math.inf
        if refused:
            self._velocity = None  # the operator's change did not happen: hold until a new command
        elif dx is not None:
            command, origin, arrival = dx.message.dx, "dx", dx.arrival
        elif self._velocity is not None:
            if now - self._velocity_arrival <= self.timeout:
                command, origin, arrival = self._velocity * self.period, "v", self._velocity_arrival
            else:
                self._velocity = None  # a held velocity expires: the operator must send a new one
        if command is None:
            outcome = _Outcome(self._zero, *self._hold_status(now, refused), [], 0.0)
        else:
            outcome = self._step(command, arrival)
        self._writing = True  # from the step's log line to its record: a Ctrl-C waits until both are out
        try:
            if outcome.line is not None:
                self._write_line(outcome.line)
            if outcome.q_next is not None:
                self.q = outcome.q_next  # logged: now it moves
            work = self._clock() - now
            record = self._cycle_record(
                now, outcome.status, outcome.message, outcome.dq, command, origin, previous, late, work
            )
            record["timing"]["step_ms"] = outcome.step_ms
            if command is not None:
                record["age_ms"] = (now - arrival) * 1e3
            if outcome.blocking:
                record["blocking"] = outcome.blocking
            if outcome.line is not None:
                record["log_step"] = outcome.line.step
            self._emit(record)
        finally:
            self._writing = False
        self._deferred_interrupt()
        return None

    def _fresh(self, entry: Entry, now: float) -> bool:
        """True if ``entry`` arrived within the timeout; otherwise it is reported as stale."""
        age = now - entry.arrival
        if age <= self.timeout:
            return True
        kind = "dx" if entry.message.dx is not None else "v"
        if math.isinf(age):
            why = (
                f"stale: this {kind} was waiting before ccmc teleop began reading its input, so its age is "
                "unknown; it is not executed (send motion commands after the ready record)"
            )
        else:
            why = (
                f"stale: this {kind} arrived {age * 1e3:.0f} ms before its cycle, more than the timeout "
                f"({self.timeout * 1e3:g} ms); it is not executed"
            )
        self._error(entry.line, why)
        return False

    def _hold_status(self, now: float, refused: set[int]) -> tuple[str, str]:
        if refused:
            return "refused", "a message could not be applied this cycle (see its error); holding"
        last = self._last_command
        if last is not None and now - last <= self.timeout:
            return "idle", ""
        if last is None:
            return "dead-man", "no motion command yet"
        return "dead-man", f"no motion command for {(now - last) * 1e3:.0f} ms (timeout {self.timeout * 1e3:g} ms)"

    def _step(self, command: Array, arrival: float) -> _Outcome:
        """Step the controller; anything it raises or returns that cannot be executed holds this cycle.

        The command must still be fresh when the step is done: a step that ends later than the
        timeout after the command's arrival holds too (its dq would reach the servo too late).
        With a log, the step's line is made first (its time counts), and a step over the
        controller's deadline once its line is made holds as the controller's own would.
        """
        t0 = self._clock()
        try:
            result = self.controller.step(self.q, command)
            dq = np.asarray(result.dq, dtype=float)
            status, text = str(result.status), str(result.message)
            blocking = [str(b) for b in result.blocking]
            step_ms = float(result.step_time) * 1e3
        except Exception as exc:
            text = f"the controller raised {type(exc).__name__}: {exc}; holding"
            return _Outcome(self._zero, "solver-error", text, [], 0.0)
        if not math.isfinite(step_ms):
            step_ms = (self._clock() - t0) * 1e3
        moving = status in MOVING
        q_next = self.q + dq if moving and dq.shape == self.q.shape else None
        if moving and (q_next is None or not np.all(np.isfinite(q_next))):
            text = f"the controller's dq is not {self.robot.n} finite numbers; holding"
            return _Outcome(self._zero, "solver-error", text, [], step_ms)
        line = self._seal(self.q, command, result) if self.log is not None and self._loggable(result) else None
        if not moving:
            return _Outcome(self._zero, status, text, blocking, step_ms, line=line)
        age = self._clock() - arrival
        if age > self.timeout:
            text = (
                f"the command went stale during its step ({age * 1e3:.0f} ms after it arrived, timeout "
                f"{self.timeout * 1e3:g} ms); holding"
            )
            if line is not None:  # logged as the controller answered, with why the loop held
                line = self._seal(self.q, command, _noted(result, f"not executed: {text}"))
            return _Outcome(self._zero, "dead-man", text, [], step_ms, line=line)
        budget = self.controller.deadline
        if line is not None and budget is not None:
            took = self._clock() - t0
            if took > budget:
                text = (
                    f"the step and its log line took {took * 1e3:.3f} ms, budget {budget * 1e3:.3f} ms; "
                    "hold position"
                )
                held = StepResult(dq=np.zeros(self.robot.n), status="deadline", message=text, step_time=took)
                return _Outcome(self._zero, "deadline", text, [], step_ms, line=self._seal(self.q, command, held))
        return _Outcome(dq, status, text, blocking, step_ms, q_next, line)

    # -- the step log ----------------------------------------------------------------------------
    def _loggable(self, result: StepResult) -> bool:
        """True for what a Controller returns: a status, and n finite numbers that are zero unless it moves
        (a fake controller's junk is not logged: a log holds no step that replay could not read)."""
        try:
            dq = np.asarray(result.dq, dtype=float)
            return (
                result.status in STATUSES
                and dq.shape == (self.robot.n,)
                and bool(np.all(np.isfinite(dq)))
                and (result.status in MOVING or not dq.any())
            )
        except Exception:
            return False

    def _seal(self, q: Array, command: Array, result: StepResult) -> StepLine:
        assert self.log is not None
        return self.log.seal(self.log.steps + 1, q, command, result)

    def _write_line(self, line: StepLine) -> None:
        assert self.log is not None
        try:
            self.log.write(line)
        except OutputError as exc:  # the file could not take the line: the log ends here, without its closing record
            self.log_error = str(exc)
            raise _LogLost(str(exc)) from None

    def _apply_state(self, entries: Iterable[Entry]) -> set[int]:
        """Apply ``q`` and ``weights`` of each message in order; the lines of those refused."""
        refused: set[int] = set()
        for entry in entries:
            message = entry.message
            if message.weights and not self._set_weights(entry.line, message.weights):
                refused.add(entry.line)
                continue
            if (message.scene or message.envelopes) and not self._set_envelopes(entry.line, message):
                refused.add(entry.line)
                continue
            if message.q is not None:
                try:
                    self.q = self.robot.check_q(message.q).copy()
                except Exception as exc:
                    self._error(entry.line, f"q: {exc}; the message is not executed")
                    refused.add(entry.line)
        return refused

    def _set_weights(self, line: int, weights: Any) -> bool:
        """Apply every weight change of a message, or none of them (the message is refused)."""
        compiled = self.controller.compiled
        saved: dict[str, Array] = {}
        try:
            for name, value in weights.items():
                term = compiled.objective(name)
                saved.setdefault(name, term.weights.copy())
                self.controller.set_weights(name, value)
        except Exception as exc:
            try:
                for name, old in saved.items():
                    compiled.objective(name).set_weights(old)
            except Exception as undo:
                raise RuntimeError(f"cannot restore the weights after a refused change: {undo}") from exc
            what = str(exc) if isinstance(exc, InputError) else f"{type(exc).__name__}: {exc}"
            self._error(line, f"weights: {what}; the message is not executed")
            return False
        self._emit({"type": "weights", "cycle": self.cycles, "line": line, "objectives": list(weights)})
        return True

    def _set_envelopes(self, line: int, message: Message) -> bool:
        """Apply a message's scene poses and envelope changes, all or none."""
        try:
            self.controller.change_envelopes(message.scene, message.envelopes)
        except Exception as exc:
            what = str(exc) if isinstance(exc, InputError) else f"{type(exc).__name__}: {exc}"
            self._error(line, f"{'scene' if message.scene else 'envelopes'}: {what}; the message is not executed")
            return False
        self._emit({"type": "envelopes", "cycle": self.cycles, "line": line,
                    "scene": list(message.scene or ()), "envelopes": list(message.envelopes or ())})  # fmt: skip
        return True

    # -- records ---------------------------------------------------------------------------------
    def _timing(self, now: float, previous: float | None, late: float | None, work: float) -> Record:
        missed = work > self.period
        if missed:
            self.missed += 1
        return {
            "period_ms": (now - previous) * 1e3 if previous is not None else None,
            "late_ms": late * 1e3 if late is not None else None,
            "work_ms": work * 1e3,
            "step_ms": 0.0,
            "missed": missed,
        }

    def _cycle_record(
        self,
        now: float,
        status: str,
        message: str,
        dq: Array,
        command: Array | None,
        origin: str,
        previous: float | None,
        late: float | None,
        work: float,
    ) -> Record:
        record: Record = {
            "type": "cycle",
            "cycle": self.cycles,
            "t": now - self._start,
            "time": now,
            "status": status,
            "message": message,
            "q": self.q.tolist(),
            "dq": dq.tolist(),
            "command": command.tolist() if command is not None else [0.0] * 6,
            "source": origin,
            "timing": self._timing(now, previous, late, work),
        }
        self.cycles += 1
        return record

    def _stopped_record(self, now: float, why: str, previous: float | None, late: float | None, work: float) -> Record:
        return self._cycle_record(now, "stopped", why, self._zero, None, "none", previous, late, work)


def _noted(result: StepResult, note: str) -> StepResult:
    """``result`` with ``note`` after its message: what a log says of a step the loop did not execute."""
    return dataclasses.replace(result, message=f"{result.message}; {note}" if result.message else note)
