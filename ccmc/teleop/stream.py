"""JSON lines from a byte stream (stdin): a reader thread that keeps up with any input rate.

The reader files every complete line into the source's mailbox as soon as it has it, so
the input never queues up behind the loop. Each line is stamped with a time that is never
later than the moment its last byte was written (for a pipe, FIFO, socket or terminal):

- the *floor* is a clock reading taken just before the reader saw the input empty (a
  ``FIONREAD`` of 0, a read that returned less than asked, a wait that timed out);
- every byte read later was written after the floor, so a line gets the floor that held
  when the read that completed it began.

The reader looks at least every ``POLL_S`` while it waits, so the floor lags the truth by
at most about that much: a message may count as a few milliseconds older than it is, never
younger. Bytes already waiting when the reader starts (or read from a regular file, or a
device that cannot say how much is waiting) have no floor: their age is unknown and no cycle
executes their motion. A line is complete only with its newline: an unterminated fragment
at the end of input is reported and discarded. A stream without a file descriptor (an
``io.BytesIO``) is read with blocking reads and stamped when each read returns.
"""

from __future__ import annotations

import os
import select
import struct
import threading
import time
from typing import IO

from ccmc.limits import MAX_MESSAGE_BYTES
from ccmc.teleop.mailbox import UNKNOWN, Mailbox
from ccmc.teleop.sources import Clock, CommandSource, Received

try:
    import fcntl
    import termios

    _FIONREAD: int | None = termios.FIONREAD
except ImportError:  # not POSIX: no way to ask how much is waiting
    _FIONREAD = None

READ_SIZE = 1 << 20
"""Bytes asked for in one read: more than a pipe holds, so a short read means it was drained."""
POLL_S = 0.002
"""Longest wait before the reader looks at the input again (s): how stale the floor can get."""


def _available(fd: int) -> int | None:
    """Bytes waiting on ``fd``, or None when it cannot tell."""
    if _FIONREAD is None:
        return None
    try:
        out = fcntl.ioctl(fd, _FIONREAD, b"\0\0\0\0")
    except OSError:
        return None
    return int(struct.unpack("i", out)[0])


class LineSplitter:
    """Bytes in, complete lines out (numbered from 1), into a mailbox; bounded memory."""

    def __init__(self, mailbox: Mailbox, description: str) -> None:
        self.mailbox = mailbox
        self.description = description
        self.line = 0
        """lines completed so far"""
        self._partial = b""
        self._skipping = False  # inside a line that is too long, until its newline

    def feed(self, chunk: bytes, arrival: float) -> None:
        parts = chunk.split(b"\n")
        for i, raw in enumerate(parts[:-1]):
            if i == 0:
                raw = self._partial + raw
                self._partial = b""
            self.line += 1
            if self._skipping:  # its end; it was reported when it grew too long
                self._skipping = False
                continue
            if len(raw) > MAX_MESSAGE_BYTES:
                self.mailbox.report(self.line, self._too_long())
            elif raw.strip():
                self.mailbox.put(raw, arrival, self.line)
                if self.mailbox.closed:  # a stop: nothing after it matters
                    return
        rest = parts[-1]
        if self._skipping:
            return
        self._partial = rest if len(parts) > 1 else self._partial + rest
        if len(self._partial) > MAX_MESSAGE_BYTES:
            self._partial = b""
            self._skipping = True
            self.mailbox.report(self.line + 1, self._too_long())

    def finish(self) -> None:
        """The input ended: a fragment without its newline is reported, never executed."""
        if self._partial.strip() and not self.mailbox.closed:
            self.mailbox.report(
                self.line + 1,
                f"the input ended inside line {self.line + 1}: {len(self._partial)} bytes without a newline "
                "are discarded (a line is read only once its newline arrives)",
            )
        self._partial = b""

    def _too_long(self) -> str:
        return f"line longer than {MAX_MESSAGE_BYTES} bytes; skipped"


class StreamSource(CommandSource):
    """JSON lines from a binary stream (stdin), read by a daemon thread into the mailbox."""

    def __init__(self, stream: IO[bytes], clock: Clock = time.monotonic, description: str = "stdin") -> None:
        self.description = description
        self.mailbox = self._box = Mailbox()
        self._stream = stream
        self._clock = clock
        self._closing = threading.Event()
        self._lines = LineSplitter(self.mailbox, description)
        self.bytes_read = 0
        self.watching = threading.Event()
        """set once the reader has seen the input empty: from then on every arrival time is known"""
        self._thread = threading.Thread(target=self._run, name="ccmc-teleop-reader", daemon=True)
        self._thread.start()

    @property
    def exhausted(self) -> bool:  # type: ignore[override]
        return self._box.ended

    @property
    def lines_read(self) -> int:
        return self._lines.line

    def poll(self) -> list[Received]:
        return []

    def close(self) -> None:
        self._closing.set()
        if self._thread is not threading.current_thread():
            self._thread.join(timeout=0.5)  # it looks at the flag at least every POLL_S

    # -- the reader thread -----------------------------------------------------------------------
    def _run(self) -> None:
        try:
            try:
                fd: int | None = self._stream.fileno()
            except (OSError, ValueError, AttributeError):
                fd = None
            if fd is not None and hasattr(select, "poll"):
                self._read_fd(fd)
            else:
                self._read_stream()
            self._lines.finish()
        except (OSError, ValueError) as exc:  # the stream failed or was closed under us
            reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else type(exc).__name__
            self._box.report(self._lines.line + 1, f"cannot read {self.description}: {reason}")
        except Exception as exc:
            self._box.report(self._lines.line + 1, f"reading {self.description} failed: {type(exc).__name__}")
        finally:
            self._box.end()

    def _read_fd(self, fd: int) -> None:
        poller = select.poll()
        poller.register(fd, select.POLLIN | select.POLLPRI)
        wait_ms = max(1, round(POLL_S * 1e3))
        floor = UNKNOWN  # bytes waiting now were written at some unknown time
        while not self._closing.is_set() and not self._box.closed:
            t0 = self._clock()
            waiting = _available(fd)
            if waiting == 0:
                floor = t0  # empty after t0: whatever comes next was written after it
                self.watching.set()
                if not poller.poll(wait_ms):
                    continue
            elif waiting is None and not poller.poll(wait_ms):
                floor = t0  # nothing came during the whole wait
                self.watching.set()
                continue
            stamp = floor
            t1 = self._clock()
            try:
                chunk = os.read(fd, READ_SIZE)
            except BlockingIOError:  # a non-blocking descriptor with nothing after all
                continue
            if not chunk:
                return
            if len(chunk) < READ_SIZE:
                floor = t1  # this read took all there was
                self.watching.set()
            self.bytes_read += len(chunk)
            self._lines.feed(chunk, stamp)

    def _read_stream(self) -> None:
        read = getattr(self._stream, "read1", None) or self._stream.read
        while not self._closing.is_set() and not self._box.closed:
            chunk = read(65536)
            if not chunk:
                return
            self.bytes_read += len(chunk)
            self._lines.feed(chunk, self._clock())
