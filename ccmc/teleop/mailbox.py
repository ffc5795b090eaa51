"""What the loop has not used yet: the newest motion command, a stop, state changes, reports.

A source's reader puts every message here as it arrives (any thread); the loop takes all
of it once a cycle. Whatever the input rate, the mailbox stays small: a newer motion
command replaces an older one that no cycle has taken (a ``dx`` so replaced is reported),
state changes (``q``, ``weights``) and reports are kept up to a bound and counted beyond it,
and after a stop nothing more is accepted.
"""

from __future__ import annotations

import math
import threading
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, NamedTuple

from ccmc.errors import InputError
from ccmc.teleop.protocol import Message, Parsed, Protocol, read_message, recheck

UNKNOWN = -math.inf
"""The arrival time of a message whose age is unknown (it was waiting before the reader began)."""

MAX_PENDING_STATE = 256
"""State changes (``q``, ``weights`` messages) kept between two cycles; older ones are dropped."""
MAX_PENDING_REPORTS = 20
"""Errors reported one by one between two cycles; the others are counted in one report."""


class Entry(NamedTuple):
    """A valid message, when it arrived (loop clock, s; ``UNKNOWN`` if unknown) and its line."""

    message: Message
    arrival: float
    line: int


@dataclass(frozen=True)
class Report:
    """A message (or part of the input) that was refused, and why."""

    line: int | None
    error: str


@dataclass(frozen=True)
class Batch:
    """Everything that arrived since the previous :meth:`Mailbox.take`."""

    motion: Entry | None = None
    """the newest motion command (``dx`` or ``v``)"""
    state: tuple[Entry, ...] = ()
    """messages with ``q`` or ``weights``, in arrival order"""
    stop: int | None = None
    """the line of a stop message"""
    reports: tuple[Report, ...] = ()
    unreported: tuple[int, int, int] | None = None
    """(count, first line, last line) of errors beyond ``MAX_PENDING_REPORTS``"""
    replaced: tuple[int, int, int] | None = None
    """(count, first line, last line) of ``dx`` commands replaced before a cycle took them"""
    ended: bool = False
    """the input has ended: nothing more will come"""


class _Span:
    """A count of lines and the first and last of them."""

    def __init__(self) -> None:
        self.count = 0
        self.first = self.last = 0

    def add(self, line: int) -> None:
        if self.count == 0:
            self.first = line
        self.count += 1
        self.last = line

    def take(self) -> tuple[int, int, int] | None:
        out = (self.count, self.first, self.last) if self.count else None
        self.count = 0
        return out


class Mailbox:
    """Thread-safe and bounded; ``put`` from any thread, ``take`` from the loop's."""

    def __init__(self, protocol: Protocol | None = None, window: float = 0.25) -> None:
        self._lock = threading.Lock()
        self._protocol = protocol or Protocol()
        self._window = window
        self._motion: Entry | None = None
        self._state: deque[Entry] = deque()
        self._reports: list[Report] = []
        self._unreported = _Span()
        self._replaced = _Span()
        self._stop: int | None = None
        self._ended = False
        self._last_t: float | None = None
        self._last_t_arrival = UNKNOWN
        # the last line read and what it gave: a device repeating one line is parsed once
        self._cache: tuple[Any, Protocol, Parsed] | None = None

    @property
    def ended(self) -> bool:
        """True once the input has ended (nothing more will come)."""
        return self._ended

    @property
    def closed(self) -> bool:
        """True after a stop or the end of input: nothing more is accepted (a reader may stop)."""
        return self._stop is not None or self._ended

    def bind(self, protocol: Protocol, window: float) -> None:
        """Check messages against ``protocol`` from now on (and those waiting); ``window``: the timeout (s)."""
        with self._lock:
            self._protocol = protocol
            self._window = window
            kept: deque[Entry] = deque()
            refused: set[int] = set()
            for entry in self._state:
                try:
                    recheck(entry.message, protocol)
                    kept.append(entry)
                except InputError as exc:
                    refused.add(entry.line)
                    self._report(entry.line, str(exc))
            self._state = kept
            if self._motion is not None and self._motion.line in refused:
                self._motion = None

    # -- putting ---------------------------------------------------------------------------------
    def put(self, raw: str | bytes | Mapping[str, Any], arrival: float, line: int) -> None:
        """Read one message (outside the lock) and file it."""
        if self.closed:
            return
        protocol = self._protocol
        cache = self._cache
        if cache is not None and cache[1] is protocol and isinstance(raw, bytes | str) and raw == cache[0]:
            parsed = cache[2]
        else:
            parsed = read_message(raw, protocol)
            if isinstance(raw, bytes | str):
                self._cache = (raw, protocol, parsed)
        self.put_parsed(parsed, arrival, line, protocol)

    def put_parsed(self, parsed: Parsed, arrival: float, line: int, protocol: Protocol | None = None) -> None:
        with self._lock:
            if self.closed:
                return
            message = parsed.message
            if parsed.error is not None:
                self._report(line, parsed.error)
            if message is not None and protocol is not self._protocol:  # bound while it was read
                try:
                    recheck(message, self._protocol)
                except InputError as exc:
                    self._report(line, str(exc))
                    message = None
            if message is not None and message.t is not None:
                message = self._check_time(message, arrival, line)
            if message is not None:
                if message.state:
                    self._add_state(Entry(message, arrival, line))
                if message.motion:
                    old = self._motion
                    if old is not None and old.message.dx is not None:
                        self._replaced.add(old.line)
                    self._motion = Entry(message, arrival, line)
            if parsed.stop:
                self._stop = line

    def _check_time(self, message: Message, arrival: float, line: int) -> Message | None:
        """A message whose ``t`` is older than a ``t`` seen within the timeout before it is stale."""
        t = message.t
        assert t is not None
        last = self._last_t
        if last is not None and t < last and not arrival - self._last_t_arrival > self._window:
            self._report(
                line,
                f"stale: time stamp {t:g} s is older than the last one ({last:g} s), received less than "
                "the timeout before it; a reordered message is not executed",
            )
            return None
        self._last_t, self._last_t_arrival = t, arrival
        return message

    def _add_state(self, entry: Entry) -> None:
        if len(self._state) >= MAX_PENDING_STATE:
            dropped = self._state.popleft()
            self._report(
                dropped.line,
                f"dropped: more than {MAX_PENDING_STATE} q / weights messages arrived within one cycle",
            )
            if self._motion is not None and self._motion.line == dropped.line:
                self._motion = None  # a message is executed whole or not at all
        self._state.append(entry)

    def report(self, line: int | None, error: str) -> None:
        """A source's own report (a line too long, a partial line at the end, a read error)."""
        with self._lock:
            self._report(line, error)

    def _report(self, line: int | None, error: str) -> None:
        if len(self._reports) < MAX_PENDING_REPORTS:
            self._reports.append(Report(line, error))
        else:
            self._unreported.add(line or 0)

    def end(self) -> None:
        """No more messages will come."""
        with self._lock:
            self._ended = True

    # -- taking ----------------------------------------------------------------------------------
    def take(self) -> Batch:
        """Everything since the previous call, and forget it."""
        with self._lock:
            batch = Batch(
                motion=self._motion,
                state=tuple(self._state),
                stop=self._stop,
                reports=tuple(self._reports),
                unreported=self._unreported.take(),
                replaced=self._replaced.take(),
                ended=self._ended,
            )
            self._motion = None
            self._state.clear()
            self._reports = []
            return batch
