"""JSON lines in UDP datagrams on a loopback address, read by a thread; replies to the last sender.

Each datagram holds one or more complete lines (its end ends its last line). The reader
drains the socket as fast as datagrams come and stamps each with the *floor*: a clock
reading taken just before a receive found the socket empty, so a datagram never counts as
younger than it is. If datagrams came faster than the reader takes them the socket would
never be empty, the floor would stop advancing and the commands would go stale: the dead
man holds the robot rather than act on datagrams that waited in the kernel's buffer.
"""

from __future__ import annotations

import contextlib
import errno
import ipaddress
import select
import socket
import threading
import time
from typing import Any

from ccmc.errors import InputError
from ccmc.teleop.mailbox import Mailbox
from ccmc.teleop.sources import Clock, CommandSource, Received
from ccmc.teleop.stream import POLL_S

# errors a receive reports for an earlier reply whose receiver went away: keep reading
_TRANSIENT = {errno.ECONNREFUSED, errno.ECONNRESET, errno.EHOSTUNREACH, errno.ENETUNREACH, errno.EINTR}


class UdpSource(CommandSource):
    """JSON lines in UDP datagrams on a loopback address; replies go to the last sender.

    Only loopback addresses are accepted: the protocol has no authentication, so a
    remote operator's device must reach the robot's computer through a channel you
    secure yourself (an SSH tunnel, a local driver process).
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 0, clock: Clock = time.monotonic) -> None:
        address = "127.0.0.1" if host == "localhost" else host
        try:
            ip = ipaddress.ip_address(address)
        except ValueError:
            raise InputError(f"UDP host must be a loopback address such as 127.0.0.1, got {host[:80]!r}") from None
        if not ip.is_loopback:
            raise InputError(
                f"UDP input listens on loopback only (127.0.0.1), got {ip}: the protocol has no "
                "authentication; forward a remote device through an SSH tunnel or a local driver"
            )
        if not 0 <= port <= 65535:
            raise InputError(f"UDP port must be 0..65535, got {port}")
        self._clock = clock
        floor = clock()  # nothing can arrive before the socket exists
        family = socket.AF_INET6 if ip.version == 6 else socket.AF_INET
        self._socket = socket.socket(family, socket.SOCK_DGRAM)
        try:
            self._socket.bind((str(ip), port))
        except OSError as exc:
            self._socket.close()
            raise InputError(f"cannot listen on udp://{ip}:{port}: {exc.strerror or exc}") from None
        self._socket.setblocking(False)
        self.host, self.port = str(ip), int(self._socket.getsockname()[1])
        self.description = f"udp://{self.host}:{self.port}" if ip.version == 4 else f"udp://[{self.host}]:{self.port}"
        self.mailbox = self._box = Mailbox()
        self.lines_read = 0
        self.datagrams = 0
        self._peer: Any = None
        self._closing = threading.Event()
        self._thread = threading.Thread(target=self._run, args=(floor,), name="ccmc-teleop-udp", daemon=True)
        self._thread.start()

    @property
    def exhausted(self) -> bool:  # type: ignore[override]
        return self._box.ended

    def poll(self) -> list[Received]:
        return []

    def reply(self, text: str) -> None:
        peer = self._peer
        if peer is None:
            return
        # the sender may be gone or its buffer full: replies are best effort
        with contextlib.suppress(OSError):
            self._socket.sendto(text.encode("utf-8"), peer)

    def close(self) -> None:
        self._closing.set()
        if self._thread is not threading.current_thread():
            self._thread.join(timeout=0.5)
        self._socket.close()

    def _run(self, floor: float) -> None:
        poller = select.poll()
        poller.register(self._socket.fileno(), select.POLLIN)
        wait_ms = max(1, round(POLL_S * 1e3))
        try:
            while not self._closing.is_set() and not self._box.closed:
                t0 = self._clock()
                try:
                    data, peer = self._socket.recvfrom(65536)
                except BlockingIOError:
                    floor = t0  # empty after t0: the next datagram arrives after it
                    poller.poll(wait_ms)
                    continue
                except OSError as exc:
                    if exc.errno in _TRANSIENT:
                        continue
                    raise
                self._peer = peer
                self.datagrams += 1
                for raw in data.split(b"\n"):
                    if raw.strip():
                        self.lines_read += 1
                        self._box.put(raw, floor, self.lines_read)
        except OSError as exc:
            if not self._closing.is_set():
                self._box.report(None, f"cannot read {self.description}: {exc.strerror or exc}; input ended")
                self._box.end()
