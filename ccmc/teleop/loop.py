"""The fixed-rate loop from operator commands to joint commands, and its records.

Once a cycle the loop takes what its source's mailbox holds (the newest motion command, a
stop, state changes, reports), applies the state changes, decides the command of the cycle
by the freshness rule (docs/teleop.md), steps the controller and hands one record to the
sink. Nothing a message holds and nothing the controller or the sink raises can make it
move on a stale command: an invalid message is an ``error`` record, a controller that
raises holds that cycle, and any other internal error ends the loop with a zero-motion
``stopped`` record.
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ccmc.controller import Controller
from ccmc.errors import InputError
from ccmc.kinematics.transforms import Array
from ccmc.limits import MAX_TELEOP_RATE_HZ, MAX_TELEOP_SECONDS
from ccmc.result import MOVING
from ccmc.teleop.mailbox import UNKNOWN, Batch, Entry, Mailbox
from ccmc.teleop.protocol import Message, Protocol
from ccmc.teleop.sink import OutputClosedError, Record, Sink
from ccmc.teleop.sources import Clock, CommandSource

LOOP_STATUSES: dict[str, str] = {
    "idle": "no motion command this cycle, the last one is within the timeout; zero motion",
    "dead-man": "no motion command within the timeout (or none yet); zero motion until a new one",
    "refused": "a message could not be applied this cycle (an error record says why); zero motion this cycle",
    "stopped": "the loop ends (stop message, end of input, max cycles, a stop request or an internal error); "
    "zero motion",
}
"""Statuses of cycles that did not step the controller (the others are ``ccmc.STATUSES``)."""

END_REASONS = ("stop", "eof", "max-cycles", "requested", "interrupt", "output-closed", "error")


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
    """stop, eof, max-cycles, requested, interrupt, output-closed or error"""
    cycles: int
    missed: int
    """cycles that took longer than one period"""
    errors: int
    """messages reported and skipped"""
    q: Array
    """the joint vector at the end (mm, rad)"""
    message: str = ""
    """for output-closed and error: what happened"""


class _OutputLost(Exception):  # noqa: N818 - a signal inside the loop, not an error for users
    pass


class TeleopLoop:
    """Run ``controller`` at ``rate_hz`` on messages from ``source``; one record per cycle to ``sink``.

    ``q0`` (default: the robot's home) is integrated with every executed ``dq`` unless a
    ``q`` message replaces it. ``rate_hz`` in Hz, ``timeout_s`` (the dead man) in s.
    ``warm_up`` runs one discarded zero-command step before the first cycle. ``clock`` and
    ``sleep`` default to the system's (``time.monotonic``: record times compare with other
    processes' on the same machine); tests pass a simulated pair, and the source must stamp
    arrivals on the same clock. :meth:`request_stop` may be called from any thread.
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
    ) -> None:
        check_timing(rate_hz, timeout_s)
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

    def request_stop(self) -> None:
        """End the loop at its next cycle (thread-safe)."""
        self._stop_requested.set()

    # -- running ---------------------------------------------------------------------------------
    def run(self) -> TeleopSummary:
        """Run until a stop message, the end of input, ``max_cycles``, a stop request or Ctrl-C."""
        reason, detail = "interrupt", ""
        try:
            if self.warm_up:
                # the first solve of a problem is slow (solver set-up, caches); do it before cycle 0
                # with a zero command and discard it, so that cycle 0 is not late
                with contextlib.suppress(Exception):  # a controller that raises is handled at each cycle
                    self.controller.step(self.q, np.zeros(6))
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
        except _OutputLost as exc:
            reason, detail = "output-closed", str(exc)
        except Exception as exc:
            reason, detail = "error", f"{type(exc).__name__}: {exc}"
            self._final(f"internal error ({detail}); the loop stopped")
        if reason != "output-closed":
            end = {
                "type": "end",
                "reason": reason,
                "cycles": self.cycles,
                "missed": self.missed,
                "errors": self.errors,
                "q": self.q.tolist(),
            }
            if detail:
                end["message"] = detail
            try:
                self._emit(end)
            except _OutputLost as exc:
                reason, detail = "output-closed", str(exc)
            except Exception as exc:
                reason, detail = "error", f"{type(exc).__name__}: {exc}"
        return TeleopSummary(reason, self.cycles, self.missed, self.errors, self.q.copy(), detail)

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
        step_ms = 0.0
        blocking: list[str] = []
        if command is None:
            dq = self._zero
            status, text = self._hold_status(now, refused)
        else:
            dq, status, text, blocking, step_ms = self._step(command, arrival)
        work = self._clock() - now
        record = self._cycle_record(now, status, text, dq, command, origin, previous, late, work)
        record["timing"]["step_ms"] = step_ms
        if command is not None:
            record["age_ms"] = (now - arrival) * 1e3
        if blocking:
            record["blocking"] = blocking
        self._emit(record)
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

    def _step(self, command: Array, arrival: float) -> tuple[Array, str, str, list[str], float]:
        """Step the controller; anything it raises or returns that cannot be executed holds this cycle.

        The command must still be fresh when the step is done: a step that ends later than the
        timeout after the command's arrival holds too (its dq would reach the servo too late).
        """
        t0 = self._clock()
        try:
            result = self.controller.step(self.q, command)
            dq = np.asarray(result.dq, dtype=float)
            status, text = str(result.status), str(result.message)
            blocking = [str(b) for b in result.blocking]
            step_ms = float(result.step_time) * 1e3
        except Exception as exc:
            return self._zero, "solver-error", f"the controller raised {type(exc).__name__}: {exc}; holding", [], 0.0
        if not math.isfinite(step_ms):
            step_ms = (self._clock() - t0) * 1e3
        if status not in MOVING:
            return self._zero, status, text, blocking, step_ms
        q_next = self.q + dq if dq.shape == self.q.shape else None
        if q_next is None or not np.all(np.isfinite(q_next)):
            text = f"the controller's dq is not {self.robot.n} finite numbers; holding"
            return self._zero, "solver-error", text, [], step_ms
        age = self._clock() - arrival
        if age > self.timeout:
            text = (
                f"the command went stale during its step ({age * 1e3:.0f} ms after it arrived, timeout "
                f"{self.timeout * 1e3:g} ms); holding"
            )
            return self._zero, "dead-man", text, [], step_ms
        self.q = q_next
        return dq, status, text, blocking, step_ms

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
