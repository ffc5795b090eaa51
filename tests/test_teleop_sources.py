"""Where teleoperation messages come from: the readers' arrival stamps, partial lines, the mailbox's bounds."""

from __future__ import annotations

import io
import math
import os
import socket
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from ccmc.teleop import UNKNOWN, Batch, Mailbox, Protocol, QueueSource, Report, StreamSource, UdpSource
from ccmc.teleop.mailbox import MAX_PENDING_REPORTS, MAX_PENDING_STATE

DX = b'{"dx": [1, 0, 0, 0, 0, 0]}'
PLRCM = Protocol(8, {"gaze": 6, "joints": 8})


def drain(source: StreamSource | UdpSource, until: float = 30.0) -> list[Batch]:
    """Take batches until the input ended (or ``until`` s passed)."""
    out: list[Batch] = []
    deadline = time.monotonic() + until
    while not source.exhausted and time.monotonic() < deadline:
        out.append(source.mailbox.take())
        time.sleep(0.005)
    out.append(source.mailbox.take())
    return out


@pytest.fixture
def pipe() -> Iterator[tuple[io.BufferedReader, io.FileIO]]:
    r, w = os.pipe()
    with open(r, "rb") as reader, open(w, "wb", buffering=0) as writer:
        yield reader, writer  # type: ignore[misc]


# -- stdin: arrival stamps ---------------------------------------------------------------------------


def test_a_line_is_stamped_no_later_than_its_last_byte_was_written(pipe: tuple[io.BufferedReader, io.FileIO]) -> None:
    reader, writer = pipe
    source = StreamSource(reader)
    assert source.watching.wait(30)
    stamps = []
    for i in range(5):
        writer.write(DX[:10])  # the first bytes of a line: nothing to execute yet
        time.sleep(0.02)
        assert source.mailbox.take().motion is None
        writer.write(DX[10:] + b"\n")
        after = time.monotonic()
        deadline = time.monotonic() + 30
        while (motion := source.mailbox.take().motion) is None and time.monotonic() < deadline:
            time.sleep(0.002)
        assert motion is not None and motion.line == i + 1
        assert motion.arrival <= after  # never younger than it is
        stamps.append(motion.arrival)
    assert stamps == sorted(stamps)
    writer.close()
    source.close()


def test_bytes_waiting_before_the_reader_starts_have_an_unknown_age(
    pipe: tuple[io.BufferedReader, io.FileIO], tmp_path: Path
) -> None:
    reader, writer = pipe
    writer.write(DX + b"\n")
    writer.close()
    batches = drain(StreamSource(reader))
    motions = [b.motion for b in batches if b.motion is not None]
    assert len(motions) == 1 and motions[0].arrival == UNKNOWN == -math.inf

    # a regular file: all of it was there before it was read
    path = tmp_path / "commands.jsonl"
    path.write_bytes((DX + b"\n") * 3)
    with path.open("rb") as f:
        batches = drain(StreamSource(f))
    motions = [b.motion for b in batches if b.motion is not None]
    assert [m.arrival for m in motions] == [UNKNOWN] and motions[0].line == 3


@pytest.mark.parametrize("tail", [DX, b'{"stop": true}', b'{"dx": [1, 0, 0', b"  x"])
def test_a_partial_line_at_the_end_of_input_is_reported_and_never_executed(
    pipe: tuple[io.BufferedReader, io.FileIO], tail: bytes
) -> None:
    reader, writer = pipe
    source = StreamSource(reader)
    assert source.watching.wait(30)
    writer.write(b'{"v": [0, 0, 0, 0, 0, 0]}\n' + tail)
    writer.close()
    batches = drain(source)
    assert [b.motion.line for b in batches if b.motion is not None] == [1]  # the complete line only
    assert all(b.stop is None for b in batches)
    assert [r for b in batches for r in b.reports] == [
        Report(
            2,
            f"the input ended inside line 2: {len(tail)} bytes without a newline are discarded (a line is read "
            "only once its newline arrives)",
        )
    ]


def test_an_over_long_line_is_skipped_to_its_newline_with_bounded_memory(
    pipe: tuple[io.BufferedReader, io.FileIO],
) -> None:
    reader, writer = pipe
    source = StreamSource(reader)
    for _ in range(40):  # 40 MiB without a newline, then a message
        writer.write(b"[" * (1 << 20))
    writer.write(b"\n" + DX + b"\n")
    writer.close()
    batches = drain(source)
    assert [r for b in batches for r in b.reports] == [Report(1, "line longer than 65536 bytes; skipped")]
    assert [b.motion.line for b in batches if b.motion is not None] == [2]
    assert len(source._lines._partial) <= 65536


def test_unreadable_inputs_end_with_a_report(tmp_path: Path) -> None:
    class Descriptor:  # a directory as stdin (Python's open refuses one; a shell's < does not)
        def __init__(self, fd: int) -> None:
            self.fd = fd

        def fileno(self) -> int:
            return self.fd

    fd = os.open(tmp_path, os.O_RDONLY)
    try:
        batches = drain(StreamSource(Descriptor(fd)))  # type: ignore[arg-type]
    finally:
        os.close(fd)
    assert [r for b in batches for r in b.reports] == [Report(1, "cannot read stdin: Is a directory")]

    with open("/dev/zero", "rb") as zero:  # endless bytes, no newline: skipped, the reader stops on close
        source = StreamSource(zero)
        time.sleep(0.05)
        t0 = time.monotonic()
        source.close()
        assert time.monotonic() - t0 < 5.0
        batch = source.mailbox.take()
        assert batch.motion is None and batch.reports[:1] == (Report(1, "line longer than 65536 bytes; skipped"),)

    # a stream without a file descriptor: read with blocking reads, stamped when each read returns
    batches = drain(StreamSource(io.BytesIO(DX + b"\n" + b'{"stop": true}\n')))
    assert next(b for b in batches if b.motion is not None).motion.arrival > 0  # type: ignore[union-attr]
    assert any(b.stop == 2 for b in batches)


# -- UDP -------------------------------------------------------------------------------------------


def test_udp_datagrams_are_stamped_when_they_arrive_and_end_their_last_line() -> None:
    source = UdpSource("127.0.0.1", 0)
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            time.sleep(0.01)
            sock.sendto(b'{"weights": {"gaze": "H"}}\n' + DX, (source.host, source.port))  # no final newline
            after = time.monotonic()
            batches = []
            deadline = time.monotonic() + 30
            while not any(b.motion for b in batches) and time.monotonic() < deadline:
                batches.append(source.mailbox.take())
                time.sleep(0.005)
        motion = next(b.motion for b in batches if b.motion is not None)
        assert motion.line == 2 and motion.arrival <= after
        assert [e.line for b in batches for e in b.state] == [1]
    finally:
        source.close()


# -- the mailbox -----------------------------------------------------------------------------------


def test_the_mailbox_keeps_the_newest_motion_and_stays_bounded() -> None:
    box = Mailbox(PLRCM)
    for i in range(1, 1001):
        box.put(DX, float(i), i)
    batch = box.take()
    assert batch.motion is not None and batch.motion.line == 1000 and batch.motion.arrival == 1000.0
    assert batch.replaced == (999, 1, 999)
    # state changes: kept in order up to a bound; the dropped ones are reported
    for i in range(1, MAX_PENDING_STATE + 45):
        box.put(b'{"q": [0, 0, 0, 0, 0, 0, 0, 0]}', 0.0, i)
    batch = box.take()
    assert len(batch.state) == MAX_PENDING_STATE and batch.state[-1].line == MAX_PENDING_STATE + 44
    assert len(batch.reports) == MAX_PENDING_REPORTS and batch.reports[0].error.startswith("dropped: more than")
    assert batch.unreported == (44 - MAX_PENDING_REPORTS, MAX_PENDING_REPORTS + 1, 44)
    assert box.take() == Batch()


def test_a_stop_closes_the_mailbox_whatever_came_with_it() -> None:
    box = Mailbox(PLRCM)
    box.put(b'{"stop": true, "t": 1e308, "dx": [1e999, 0, 0, 0, 0, 0]}', 0.0, 1)
    box.put(DX, 0.0, 2)  # after a stop: ignored
    batch = box.take()
    assert batch.stop == 1 and batch.motion is None and box.closed
    assert batch.reports == (Report(1, "t is out of range; send finite numbers of magnitude at most 1e12"),)


def test_a_bogus_time_stamp_makes_later_messages_stale_for_one_timeout_at_most() -> None:
    box = Mailbox(PLRCM, window=0.25)
    box.put(b'{"v": [0, 0, 0, 0, 0, 0], "t": 1e11}', 10.0, 1)  # a valid but wild t
    box.put(b'{"v": [1, 0, 0, 0, 0, 0], "t": 5}', 10.1, 2)  # within the timeout: reordered
    box.put(b'{"v": [2, 0, 0, 0, 0, 0], "t": 6}', 10.4, 3)  # later than the timeout: accepted
    batch = box.take()
    assert batch.motion is not None and batch.motion.line == 3
    assert [r.line for r in batch.reports] == [2] and batch.reports[0].error.startswith("stale: time stamp 5 s")
    box.put(b'{"stop": true, "t": 0}', 10.5, 4)  # a stale stop is still a stop
    assert box.take().stop == 4


def test_binding_the_robot_rechecks_what_is_waiting() -> None:
    source = QueueSource()
    source.put({"q": [0, 0], "dx": [1, 0, 0, 0, 0, 0]})  # read before any robot is known
    source.put({"weights": {"nope": 1}})
    source.mailbox.bind(PLRCM, 0.25)
    batch = source.mailbox.take()
    assert batch.motion is None and batch.state == ()
    assert [r.line for r in batch.reports] == [1, 2]
    assert batch.reports[0].error.startswith("q must be a list of 8 numbers")
    source.end()
    assert source.exhausted and source.mailbox.take().ended
