"""Where operator messages come from: the source interface, the in-process queue, ``--input``.

A source files each message into its :class:`~ccmc.teleop.mailbox.Mailbox` the moment it
arrives, stamped with its arrival time on the loop's clock; the loop takes what is there
once a cycle. The built-in sources are :class:`QueueSource` (from Python),
:class:`~ccmc.teleop.stream.StreamSource` (stdin) and :class:`~ccmc.teleop.udp.UdpSource`.
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any
from urllib.parse import urlsplit

from ccmc.errors import InputError
from ccmc.teleop.mailbox import Mailbox

Clock = Callable[[], float]
"""The loop's clock (s); ``time.monotonic`` by default, which is the same clock in every process."""


@dataclass(frozen=True)
class Received:
    """One message as a custom source got it: JSON text (or a dict), when, which one."""

    text: str | bytes | Mapping[str, Any]
    arrival: float
    """clock time of arrival (s), on the loop's clock; ``-inf`` if unknown (then never executed)"""
    line: int
    """1-based number of the message from its source (the line number for stdin)"""
    error: str | None = None
    """set when the source could not read the message (for example a line too long)"""


class CommandSource:
    """Where operator messages come from.

    A custom source returns the messages that arrived since the last call from :meth:`poll`
    (which must not block), each stamped with its arrival time, and sets ``exhausted`` when
    no more will come. The built-in sources instead file messages into their ``mailbox``
    from their own reader the moment they arrive, and ``poll`` returns nothing.
    """

    description = "custom"
    exhausted = False
    """True once every message has been delivered and no more will come (end of input)."""
    mailbox: Mailbox | None = None
    """where a built-in source files its messages; None for a source that returns them from poll"""

    def poll(self) -> list[Received]:
        raise NotImplementedError

    def reply(self, text: str) -> None:
        """Send one output line back to the sender, for sources that have one (UDP)."""

    def close(self) -> None:
        """Release the source's resources."""


class QueueSource(CommandSource):
    """Messages put from Python (any thread): dicts or JSON text; :meth:`end` ends the input.

    A message is read and filed in :meth:`put`, stamped with ``clock()`` (use the loop's clock).
    """

    description = "queue"

    def __init__(self, clock: Clock = time.monotonic) -> None:
        self.mailbox = self._box = Mailbox()
        self._clock = clock
        self._count = 0
        self._lock = threading.Lock()

    @property
    def exhausted(self) -> bool:  # type: ignore[override]
        return self._box.ended

    def poll(self) -> list[Received]:
        return []

    def put(self, message: str | bytes | Mapping[str, Any]) -> None:
        with self._lock:  # one at a time: the mailbox sees them in the order of their stamps
            self._count += 1
            self._box.put(message, self._clock(), self._count)

    def end(self) -> None:
        """No more messages: the loop stops once it has used the ones already put."""
        self._box.end()


def open_source(spec: str, clock: Clock = time.monotonic) -> CommandSource:
    """``"stdin"`` (or ``"-"``) or ``"udp://127.0.0.1:PORT"`` (port 0: any free port)."""
    from ccmc.teleop.stream import StreamSource
    from ccmc.teleop.udp import UdpSource

    if spec in ("stdin", "-"):
        stdin = sys.stdin
        if stdin is None or not hasattr(stdin, "buffer"):
            raise InputError("stdin is closed: give the commands on stdin, or use --input udp://127.0.0.1:PORT")
        return StreamSource(stdin.buffer, clock)
    if spec.startswith("udp://"):
        try:
            parts = urlsplit(spec)
            host, port = parts.hostname, parts.port
        except ValueError:
            host, port = None, None
        if not host or port is None or parts.path not in ("", "/") or parts.query or parts.fragment:
            raise InputError(f"--input {spec[:80]!r}: write udp://127.0.0.1:PORT, e.g. udp://127.0.0.1:9870")
        return UdpSource(host, port, clock)
    raise InputError(f"--input must be stdin or udp://127.0.0.1:PORT, got {spec[:80]!r}")
