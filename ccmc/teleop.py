"""Streaming teleoperation: a fixed-rate loop from operator commands to joint commands.

:class:`TeleopLoop` reads JSON-lines messages from a :class:`CommandSource` (stdin, a UDP
socket on the loopback interface, or your own), steps a :class:`~ccmc.Controller` once
per cycle and hands one record per cycle to a sink. The protocol, the statuses and the
safety rules are in docs/teleop.md. In short:

- ``{"dx": [6]}``: a displacement of the command frame for one cycle (mm, rad), used once;
- ``{"v": [6], "t": s}``: a velocity (mm/s, rad/s), held until replaced or the timeout;
- ``{"weights": {objective: w}}``, ``{"q": [n]}`` (measured joints), ``{"stop": true}``;
- no motion command within the timeout: status ``dead-man``, zero motion;
- a malformed or stale message is reported (an ``error`` record) and skipped;
- each cycle starts at least one period after the previous one; a cycle that takes
  longer than a period is reported as a missed deadline.
"""

from __future__ import annotations

import contextlib
import ipaddress
import json
import math
import os
import queue
import socket
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from typing import IO, Any, TextIO
from urllib.parse import urlsplit

import numpy as np

from ccmc.controller import Controller
from ccmc.errors import InputError, did_you_mean
from ccmc.kinematics.transforms import Array

Clock = Callable[[], float]
Record = dict[str, Any]
Sink = Callable[[Record], None]

MESSAGE_KEYS = ("dx", "v", "t", "weights", "q", "stop")
LOOP_STATUSES: dict[str, str] = {
    "idle": "no motion command this cycle, the last one is within the timeout; zero motion",
    "dead-man": "no motion command within the timeout (or none yet); zero motion until a new one",
    "stopped": "the loop ends (stop message, end of input, max cycles or a stop request); zero motion",
}
"""Statuses of cycles that did not step the controller (the others are ``ccmc.STATUSES``)."""

MAX_LINE = 65536
"""Longest message line (bytes); longer lines are reported and skipped."""
MAX_DATAGRAMS_PER_POLL = 1000


# -- sources ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Received:
    """One message as it arrived: JSON text (or an already parsed dict), when, which one."""

    text: str | bytes | Mapping[str, Any]
    arrival: float
    """Clock time of arrival (s), on the loop's clock."""
    line: int
    """1-based number of the message from its source (the line number for stdin)."""
    error: str | None = None
    """Set when the source could not read the message (for example a line too long)."""


class CommandSource:
    """Where operator messages come from. ``poll`` must never block.

    Subclass it for your own input device: return the messages that arrived since the
    last call from :meth:`poll`, and set ``exhausted`` when no more will come.
    """

    description = "custom"
    exhausted = False
    """True once every message has been delivered and no more will come (end of input)."""

    def poll(self) -> list[Received]:
        raise NotImplementedError

    def reply(self, text: str) -> None:
        """Send one output line back to the sender, for sources that have one (UDP)."""

    def close(self) -> None:
        """Release the source's resources."""


class _QueuedSource(CommandSource):
    """A source whose messages arrive in a queue (from another thread); None ends the input."""

    _queue: queue.SimpleQueue[Received | None]

    def poll(self) -> list[Received]:
        out: list[Received] = []
        while True:
            try:
                item = self._queue.get_nowait()
            except queue.Empty:
                return out
            if item is None:
                self.exhausted = True
                return out
            out.append(item)


class QueueSource(_QueuedSource):
    """Messages put from Python (any thread): dicts or JSON text; :meth:`end` ends the input."""

    description = "queue"

    def __init__(self, clock: Clock = time.perf_counter) -> None:
        self._queue: queue.SimpleQueue[Received | None] = queue.SimpleQueue()
        self._clock = clock
        self._count = 0
        self._lock = threading.Lock()

    def put(self, message: str | Mapping[str, Any]) -> None:
        with self._lock:
            self._count += 1
            self._queue.put(Received(message, self._clock(), self._count))

    def end(self) -> None:
        """No more messages: the loop stops once it has used the ones already put."""
        self._queue.put(None)



class StreamSource(_QueuedSource):
    """JSON lines from a binary stream (stdin), read by a daemon thread into a queue.

    A stream with a file descriptor is read with ``os.read`` (no buffered-reader lock
    that a blocked daemon thread could hold at interpreter exit); others with ``read1``.
    """

    def __init__(self, stream: IO[bytes], clock: Clock = time.perf_counter, description: str = "stdin") -> None:
        self.description = description
        self._stream = stream
        self._clock = clock
        self._queue: queue.SimpleQueue[Received | None] = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._read, name="ccmc-teleop-reader", daemon=True)
        self._thread.start()

    def _chunks(self) -> Iterator[bytes]:
        try:
            fd: int | None = self._stream.fileno()
        except (OSError, ValueError, AttributeError):
            fd = None
        while True:
            chunk = os.read(fd, 65536) if fd is not None else self._stream.read1(65536)  # type: ignore[attr-defined]
            if not chunk:
                return
            yield chunk

    def _read(self) -> None:
        line = 0
        buffer = b""
        skipping = False  # inside a line that is too long, until its newline
        try:
            for chunk in self._chunks():
                buffer += chunk
                while True:
                    end = buffer.find(b"\n")
                    if end < 0:
                        if len(buffer) > MAX_LINE and not skipping:
                            line += 1
                            self._put(b"", line, f"line longer than {MAX_LINE} bytes")
                            skipping = True
                        if skipping:
                            buffer = b""
                        break
                    raw, buffer = buffer[: end + 1], buffer[end + 1 :]
                    if skipping:
                        skipping = False
                        continue
                    line += 1
                    if len(raw) > MAX_LINE + 1:
                        self._put(b"", line, f"line longer than {MAX_LINE} bytes")
                    elif raw.strip():
                        self._put(raw, line)
            if buffer.strip() and not skipping:  # a last line without a newline
                self._put(buffer, line + 1)
        except (OSError, ValueError) as exc:  # the stream failed or was closed under us
            self._put(b"", line + 1, f"cannot read {self.description}: {exc}")
        finally:
            self._queue.put(None)

    def _put(self, raw: bytes, line: int, error: str | None = None) -> None:
        self._queue.put(Received(raw, self._clock(), line, error))



class UdpSource(CommandSource):
    """JSON lines in UDP datagrams on a loopback address; replies go to the last sender.

    Only loopback addresses are accepted: the protocol has no authentication, so a
    remote operator's device must reach the robot's computer through a channel you
    secure yourself (an SSH tunnel, a local driver process).
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 0, clock: Clock = time.perf_counter) -> None:
        address = "127.0.0.1" if host == "localhost" else host
        try:
            ip = ipaddress.ip_address(address)
        except ValueError:
            raise InputError(f"UDP host must be a loopback address such as 127.0.0.1, got {host!r}") from None
        if not ip.is_loopback:
            raise InputError(
                f"UDP input listens on loopback only (127.0.0.1), got {host}: the protocol has no "
                "authentication; forward a remote device through an SSH tunnel or a local driver"
            )
        if not 0 <= port <= 65535:
            raise InputError(f"UDP port must be 0..65535, got {port}")
        family = socket.AF_INET6 if ip.version == 6 else socket.AF_INET
        self._socket = socket.socket(family, socket.SOCK_DGRAM)
        try:
            self._socket.bind((str(ip), port))
        except OSError as exc:
            self._socket.close()
            raise InputError(f"cannot listen on udp://{ip}:{port}: {exc}") from None
        self._socket.setblocking(False)
        self.host, self.port = str(ip), int(self._socket.getsockname()[1])
        self.description = f"udp://{self.host}:{self.port}" if ip.version == 4 else f"udp://[{self.host}]:{self.port}"
        self._clock = clock
        self._peer: Any = None
        self._count = 0

    def poll(self) -> list[Received]:
        out: list[Received] = []
        for _ in range(MAX_DATAGRAMS_PER_POLL):
            try:
                data, peer = self._socket.recvfrom(65535)
            except BlockingIOError:
                break
            except OSError:  # an ICMP error from an earlier reply to a sender that went away
                continue
            self._peer = peer
            now = self._clock()
            for raw in data.splitlines():
                if raw.strip():
                    self._count += 1
                    out.append(Received(raw, now, self._count))
        return out

    def reply(self, text: str) -> None:
        if self._peer is None:
            return
        # the sender may be gone or its buffer full: replies are best effort
        with contextlib.suppress(OSError):
            self._socket.sendto(text.encode("utf-8"), self._peer)

    def close(self) -> None:
        self._socket.close()


def open_source(spec: str, clock: Clock = time.perf_counter) -> CommandSource:
    """``"stdin"`` (or ``"-"``) or ``"udp://127.0.0.1:PORT"`` (port 0: any free port)."""
    if spec in ("stdin", "-"):
        return StreamSource(sys.stdin.buffer, clock)
    if spec.startswith("udp://"):
        try:
            parts = urlsplit(spec)
            host, port = parts.hostname, parts.port
        except ValueError:
            host, port = None, None
        if not host or port is None or parts.path not in ("", "/"):
            raise InputError(f"--input {spec!r}: write udp://127.0.0.1:PORT, e.g. udp://127.0.0.1:9870")
        return UdpSource(host, port, clock)
    raise InputError(f"--input must be stdin or udp://127.0.0.1:PORT, got {spec!r}")


# -- messages ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Message:
    """A validated operator message (every field optional; at least one action)."""

    dx: Array | None = None
    v: Array | None = None
    t: float | None = None
    weights: Mapping[str, Any] | None = None
    q: Array | None = None
    stop: bool = False


def _reject_constant(name: str) -> float:
    raise ValueError(f"{name} is not a number; send finite numbers")


def _vector(value: Any, n: int, what: str) -> Array:
    if not isinstance(value, list) or len(value) != n or not all(_is_number(v) for v in value):
        raise InputError(f"{what} must be a list of {n} numbers, got {_short(value)}")
    arr = np.array(value, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{what} must be finite numbers, got {_short(value)}")
    return arr


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _short(value: Any, limit: int = 80) -> str:
    text = json.dumps(value) if not isinstance(value, bytes) else repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def parse_message(raw: str | bytes | Mapping[str, Any], n_joints: int) -> Message:
    """Validate one message; :class:`InputError` saying what is wrong and what is expected."""
    if isinstance(raw, bytes):
        try:
            raw = raw.decode("utf-8")
        except UnicodeDecodeError:
            raise InputError("the line is not UTF-8 text") from None
    if isinstance(raw, str):
        try:
            data = json.loads(raw, parse_constant=_reject_constant)
        except RecursionError:
            raise InputError("the JSON is nested too deeply") from None
        except ValueError as exc:
            raise InputError(f'not JSON ({exc}); send one object a line, e.g. {{"dx": [1, 0, 0, 0, 0, 0]}}') from None
    else:
        data = dict(raw)
    if not isinstance(data, dict):
        raise InputError(f'a message is a JSON object such as {{"dx": [1, 0, 0, 0, 0, 0]}}, got {_short(data)}')
    for key in data:
        if key not in MESSAGE_KEYS:
            raise InputError(f"unknown key '{key}'{did_you_mean(key, MESSAGE_KEYS)}; keys: {', '.join(MESSAGE_KEYS)}")
    if "dx" in data and "v" in data:
        raise InputError("send either dx (a displacement) or v (a velocity) in one message, not both")
    if not any(k in data for k in ("dx", "v", "weights", "q", "stop")):
        raise InputError("the message has nothing to do; send dx, v, weights, q or stop")
    t = data.get("t")
    if t is not None and (not _is_number(t) or not math.isfinite(t)):
        raise InputError(f"t must be a time stamp in seconds (a finite number), got {_short(t)}")
    weights = data.get("weights")
    if weights is not None and not isinstance(weights, dict):
        raise InputError(
            f'weights must map objective names to weights, e.g. {{"gaze": "HHHLLH"}}, got {_short(weights)}'
        )
    stop = data.get("stop", False)
    if not isinstance(stop, bool):
        raise InputError(f"stop must be true or false, got {_short(stop)}")
    return Message(
        dx=_vector(data["dx"], 6, "dx") if "dx" in data else None,
        v=_vector(data["v"], 6, "v") if "v" in data else None,
        t=float(t) if t is not None else None,
        weights=weights,
        q=_vector(data["q"], n_joints, "q") if "q" in data else None,
        stop=stop,
    )


# -- the loop ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class TeleopSummary:
    """How a :meth:`TeleopLoop.run` ended."""

    reason: str
    """stop, eof, max-cycles, requested, interrupt or output-closed"""
    cycles: int
    missed: int
    """cycles that took longer than one period"""
    errors: int
    """messages reported and skipped"""
    q: Array
    """the joint vector at the end (mm, rad)"""


class _OutputClosed(Exception):  # noqa: N818 - a signal inside the loop, not an error for users
    pass


class TeleopLoop:
    """Run ``controller`` at ``rate_hz`` on messages from ``source``; one record per cycle to ``sink``.

    ``q0`` (default: the robot's home) is integrated with every executed ``dq`` unless a
    ``q`` message replaces it. ``rate_hz`` in Hz, ``timeout_s`` (the dead man) in s.
    ``warm_up`` runs one discarded zero-command step before the first cycle. ``clock`` and
    ``sleep`` default to the system's; tests pass a simulated pair. :meth:`request_stop`
    may be called from any thread.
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
        clock: Clock = time.perf_counter,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        if not (math.isfinite(rate_hz) and 0 < rate_hz <= 10_000):
            raise InputError(f"rate must be in (0, 10000] Hz, got {rate_hz}")
        self.period = 1.0 / rate_hz
        if not (math.isfinite(timeout_s) and timeout_s >= self.period):
            raise InputError(
                f"timeout ({timeout_s * 1e3:g} ms) must be at least one cycle ({self.period * 1e3:g} ms at "
                f"{rate_hz:g} Hz); a few cycles is typical"
            )
        if max_cycles is not None and max_cycles < 1:
            raise InputError(f"max cycles must be >= 1, got {max_cycles}")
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
        self._pending: deque[Received] = deque()
        self._stop_requested = threading.Event()
        self._velocity: Array | None = None
        self._last_command: float | None = None
        self._last_t: float | None = None
        self._stop_next: str | None = None
        self.cycles = self.missed = self.errors = 0

    def request_stop(self) -> None:
        """End the loop at its next cycle (thread-safe)."""
        self._stop_requested.set()

    # -- running ---------------------------------------------------------------------------------
    def run(self) -> TeleopSummary:
        """Run until a stop message, the end of input, ``max_cycles``, a stop request or Ctrl-C."""
        if self.warm_up:
            # the first solve of a problem is slow (solver set-up, caches); do it before cycle 0
            # with a zero command and discard it, so that cycle 0 is not late
            self.controller.step(self.q, np.zeros(6))
        self._start = self._clock()
        reason = "interrupt"
        try:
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
            try:
                self._emit(self._stopped_record(self._clock(), "interrupted (Ctrl-C)", None, None, 0.0))
            except _OutputClosed:
                reason = "output-closed"
        except _OutputClosed:
            reason = "output-closed"
        summary = TeleopSummary(reason, self.cycles, self.missed, self.errors, self.q.copy())
        if reason != "output-closed":
            try:
                self._emit(
                    {
                        "type": "end",
                        "reason": reason,
                        "cycles": self.cycles,
                        "missed": self.missed,
                        "errors": self.errors,
                        "q": self.q.tolist(),
                    }
                )
            except _OutputClosed:
                summary = TeleopSummary("output-closed", self.cycles, self.missed, self.errors, self.q.copy())
        return summary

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
        }

    def _emit(self, record: Record) -> None:
        try:
            self.sink(record)
        except (BrokenPipeError, ConnectionError, ValueError) as exc:  # ValueError: write to a closed file
            raise _OutputClosed(str(exc)) from None

    def _error(self, received: Received | None, message: str) -> None:
        self.errors += 1
        record: Record = {"type": "error", "cycle": self.cycles, "error": message}
        if received is not None:
            record["line"] = received.line
            if not isinstance(received.text, Mapping) and received.text:
                text = received.text.decode("utf-8", "replace") if isinstance(received.text, bytes) else received.text
                record["input"] = text.strip()[:200]
        self._emit(record)

    # -- one cycle -------------------------------------------------------------------------------
    def _cycle(self, now: float, late: float, previous: float | None) -> str | None:
        """Run one cycle starting at clock time ``now``; the reason to end, or None."""
        self._pending.extend(self.source.poll())
        dx: Array | None = None
        end: str | None = self._stop_next
        if self._stop_requested.is_set():
            end = "requested"
        while end is None and dx is None and self._pending:
            received = self._pending.popleft()
            message = self._accept(received, now)
            if message is None:
                continue
            # a message that arrived before the loop started counts from the start
            arrival = max(received.arrival, self._start)
            if message.dx is not None:
                dx = message.dx
                self._velocity = None
                self._last_command = arrival
            elif message.v is not None:
                self._velocity = message.v
                self._last_command = arrival
            if message.stop:
                if dx is None:
                    end = "stop"
                else:
                    self._stop_next = "stop"  # move first, stop at the next cycle
        if end is None and dx is None and not self._pending and self.source.exhausted:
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

        last = self._last_command if self._last_command is not None else self._start
        fresh = now - last <= self.timeout
        command: Array | None = None
        origin = "none"
        if dx is not None:
            command, origin = dx, "dx"
        elif self._velocity is not None:
            if fresh:
                command, origin = self._velocity * self.period, "v"
            else:
                self._velocity = None  # a held velocity expires: the operator must send a new one
        step_ms = 0.0
        blocking: list[str] = []
        if command is None:
            dq = self._zero
            status = "idle" if fresh and self._last_command is not None else "dead-man"
            if status == "idle":
                text = ""
            elif self._last_command is None:
                text = "no motion command yet"
            else:
                text = f"no motion command for {(now - last) * 1e3:.0f} ms (timeout {self.timeout * 1e3:g} ms)"
        else:
            result = self.controller.step(self.q, command)
            dq, status, text = result.dq, result.status, result.message
            blocking = list(result.blocking)
            step_ms = result.step_time * 1e3
            if result.moved:
                self.q = self.q + dq
        work = self._clock() - now
        record = self._cycle_record(now, status, text, dq, command, origin, previous, late, work)
        record["timing"]["step_ms"] = step_ms
        if blocking:
            record["blocking"] = blocking
        self._emit(record)
        return None

    def _accept(self, received: Received, now: float) -> Message | None:
        """Parse and apply the parts of a message that act at once; None if it was rejected."""
        if received.error is not None:
            self._error(received, received.error)
            return None
        try:
            message = parse_message(received.text, self.robot.n)
        except InputError as exc:
            self._error(received, str(exc))
            return None
        if message.t is not None:
            if self._last_t is not None and message.t < self._last_t:
                self._error(
                    received, f"stale: time stamp {message.t:g} s is older than the last one ({self._last_t:g} s)"
                )
                return None
            self._last_t = message.t
        waited = now - max(received.arrival, self._start)
        if message.dx is not None and waited > self.timeout:
            self._error(
                received,
                f"stale: this dx waited {waited * 1e3:.0f} ms, more than the timeout; "
                "it is not executed (send at most one dx per cycle)",
            )
            return None
        if message.weights and not self._set_weights(received, message.weights):
            return None
        if message.q is not None:
            self.q = message.q.copy()
        return message

    def _set_weights(self, received: Received, weights: Mapping[str, Any]) -> bool:
        """Apply every weight change of a message, or none of them (the message is rejected)."""
        compiled = self.controller.compiled
        saved: dict[str, Array] = {}
        try:
            for name, value in weights.items():
                term = compiled.objective(name)
                saved.setdefault(name, term.weights.copy())
                self.controller.set_weights(name, value)
        except InputError as exc:
            for name, old in saved.items():
                compiled.objective(name).set_weights(old)
            self._error(received, f"weights: {exc}; the message is not executed")
            return False
        self._emit({"type": "weights", "cycle": self.cycles, "line": received.line, "objectives": list(weights)})
        return True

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


# -- output ----------------------------------------------------------------------------------------


class JsonLinesSink:
    """Write each record as one JSON line (flushed); error records also as text to ``errors``.

    With a source that can reply (UDP), every line after ``ready`` is also sent back to
    the sender of the last message.
    """

    def __init__(self, stream: TextIO, source: CommandSource | None = None, errors: TextIO | None = None) -> None:
        self.stream = stream
        self.source = source
        self.errors = errors

    def __call__(self, record: Record) -> None:
        line = json.dumps(record, separators=(",", ":"), allow_nan=False)
        self.stream.write(line + "\n")
        self.stream.flush()
        if self.errors is not None and record["type"] == "error":
            where = f"line {record['line']}: " if "line" in record else ""
            self.errors.write(f"teleop: {where}{record['error']}\n")
            self.errors.flush()
        if self.source is not None and record["type"] != "ready":
            self.source.reply(line + "\n")
