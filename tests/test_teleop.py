"""TeleopLoop on a simulated clock (exact schedules), and `ccmc teleop` end to end in subprocesses."""

from __future__ import annotations

import contextlib
import json
import math
import os
import queue
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np
import pytest
from shipped import ROOT, robot_path, task, task_path
from typer.testing import CliRunner

import ccmc
from ccmc.cli.main import app
from ccmc.errors import InputError
from ccmc.teleop import (
    LOOP_STATUSES,
    Batch,
    CommandSource,
    JsonLinesSink,
    QueueSource,
    Received,
    Report,
    StreamSource,
    TeleopLoop,
    UdpSource,
    open_source,
    parse_message,
)

TASK = task_path("translate-gaze")
ROBOT = robot_path("plrcm")
DX = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0]


# -- helpers ---------------------------------------------------------------------------------------


class FakeClock:
    """A simulated clock: sleep advances it exactly; nothing else does unless told."""

    def __init__(self) -> None:
        self.now = 100.0
        self.sleeps: list[float] = []

    def __call__(self) -> float:
        return self.now

    def sleep(self, dt: float) -> None:
        self.sleeps.append(dt)
        self.now += dt


class Scripted(CommandSource):
    """A custom source: each message becomes available at its time (s after the first poll)."""

    description = "scripted"

    def __init__(self, clock: FakeClock, script: Sequence[tuple[float, Any]], end: float | None = None) -> None:
        self.clock = clock
        self.script = list(script)
        self.end = end
        self.t0: float | None = None
        self.line = 0

    def poll(self) -> list[Received]:
        if self.t0 is None:
            self.t0 = self.clock()
        out = []
        while self.script and self.t0 + self.script[0][0] <= self.clock() + 1e-12:
            at, message = self.script.pop(0)
            self.line += 1
            out.append(Received(message, self.t0 + at, self.line))
        if not self.script and self.end is not None and self.clock() + 1e-12 >= self.t0 + self.end:
            self.exhausted = True
        return out


@pytest.fixture
def controller(plrcm: ccmc.Robot) -> ccmc.Controller:
    return ccmc.Controller(plrcm, task("translate-gaze"))


def run(
    controller: ccmc.Controller, script: Sequence[tuple[float, Any]], end: float | None = None, **options: Any
) -> tuple[list[dict[str, Any]], ccmc.teleop.TeleopSummary, FakeClock]:
    clock = FakeClock()
    records: list[dict[str, Any]] = []
    options.setdefault("rate_hz", 100.0)
    options.setdefault("timeout_s", 0.055)
    loop = TeleopLoop(
        controller, Scripted(clock, script, end), records.append, clock=clock, sleep=clock.sleep, **options
    )
    summary = loop.run()
    return records, summary, clock


def cycles(records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [r for r in records if r["type"] == "cycle"]


def errors(records: list[dict[str, Any]]) -> list[str]:
    return [r["error"] for r in records if r["type"] == "error"]


# -- the loop on a simulated clock -----------------------------------------------------------------


def test_each_dx_is_one_cycle_and_q_integrates(controller: ccmc.Controller) -> None:
    script = [(0.0, {"dx": DX}), (0.01, json.dumps({"dx": DX})), (0.02, {"dx": [0, 1, 0, 0, 0, 0]})]
    records, summary, _ = run(controller, script, end=0.02)
    assert records[0]["type"] == "ready" and records[0]["joints"] == list(controller.robot.joint_names)
    cyc = cycles(records)
    assert [c["status"] for c in cyc] == ["ok", "ok", "ok", "stopped"]
    assert [c["command"] for c in cyc[:3]] == [DX, DX, [0, 1, 0, 0, 0, 0]]
    assert summary.reason == "eof" and records[-1] == {**records[-1], "type": "end", "reason": "eof", "cycles": 4}
    q = controller.robot.home.copy()
    for c in cyc[:3]:
        q = q + np.array(c["dq"])
        np.testing.assert_allclose(c["q"], q, atol=1e-12)
    np.testing.assert_allclose(summary.q, q, atol=1e-12)
    # the joint commands move the gaze frame by the commanded displacement (first step, linearized)
    J = controller.robot.jacobian(controller.robot.home, "gaze")
    # within translate-gaze's bounds (rotation error up to 0.001 rad, reached exactly by an exact solve)
    np.testing.assert_allclose(J @ np.array(cyc[0]["dq"]), DX, atol=1e-3 + 1e-12)
    # each moving cycle says how old its command was at the cycle's start, and when it started
    assert [c["age_ms"] for c in cyc[:3]] == pytest.approx([0.0, 0.0, 0.0], abs=1e-9) and "age_ms" not in cyc[3]
    assert [c["time"] for c in cyc] == pytest.approx([100.0 + 0.01 * i for i in range(4)])


def test_a_newer_motion_command_replaces_one_not_yet_run(controller: ccmc.Controller) -> None:
    # three dx in one cycle: only the newest runs, the two it replaced are reported, never run later
    script = [(0.0, {"dx": DX}), (0.0, {"dx": DX}), (0.0, {"dx": [0, 1, 0, 0, 0, 0]})]
    records, summary, _ = run(controller, script, end=0.0)
    assert [c["status"] for c in cycles(records)] == ["ok", "stopped"]
    assert cycles(records)[0]["command"] == [0, 1, 0, 0, 0, 0]
    assert errors(records) == [
        "2 dx commands (lines 1-2) replaced by a newer motion command before a cycle could run them, not "
        "executed; send at most one dx a cycle, or a velocity"
    ]
    assert summary.errors == 2
    # a dx replaces a held velocity, a velocity replaces a dx not yet run (no report: nothing was lost but a dx)
    script = [(0.0, {"v": [100, 0, 0, 0, 0, 0]}), (0.0, {"dx": DX}), (0.01, {"dx": DX}), (0.01, {"v": [0] * 6})]
    records, _, _ = run(controller, script, max_cycles=3)
    assert [(c["source"], c["command"][0]) for c in cycles(records)[:2]] == [("dx", 1.0), ("v", 0.0)]
    assert len(errors(records)) == 1 and errors(records)[0].startswith("1 dx command (lines 3-3) replaced")


def test_dead_man_after_the_timeout(controller: ccmc.Controller) -> None:
    records, summary, _ = run(controller, [(0.0, {"dx": DX})], max_cycles=12, timeout_s=0.055)
    statuses = [c["status"] for c in cycles(records)]
    # 100 Hz, 55 ms: cycle 0 moves, cycles 1..5 are within 55 ms of the command, then the dead man
    assert statuses == ["ok"] + ["idle"] * 5 + ["dead-man"] * 5 + ["stopped"]
    assert all(c["dq"] == [0.0] * 8 for c in cycles(records)[1:])
    assert "no motion command for 60 ms (timeout 55 ms)" in cycles(records)[6]["message"]
    assert summary.reason == "max-cycles"


def test_dead_man_before_any_command(controller: ccmc.Controller) -> None:
    records, _, _ = run(controller, [], max_cycles=3)
    assert [c["status"] for c in cycles(records)] == ["dead-man", "dead-man", "stopped"]
    assert cycles(records)[0]["message"] == "no motion command yet"


def test_velocity_is_held_integrated_and_expires(controller: ccmc.Controller) -> None:
    v = [50.0, 0.0, 0.0, 0.0, 0.0, 0.0]  # mm/s: 0.5 mm per 10 ms cycle
    records, _, _ = run(controller, [(0.0, {"v": v, "t": 1.0}), (0.02, {"v": v, "t": 1.02})], max_cycles=12)
    cyc = cycles(records)
    assert [c["source"] for c in cyc[:8]] == ["v"] * 8  # held: 20 ms + 55 ms of timeout
    assert all(c["command"] == [0.5, 0, 0, 0, 0, 0] for c in cyc[:8])
    assert cyc[8]["status"] == "dead-man" and cyc[8]["command"] == [0.0] * 6
    assert cyc[10]["status"] == "dead-man"  # an expired velocity does not come back by itself


def test_stale_messages_are_skipped(controller: ccmc.Controller) -> None:
    script = [(0.0, {"v": DX, "t": 5.0}), (0.0, {"v": [0] * 6, "t": 4.0})]
    records, _, _ = run(controller, script, max_cycles=2)
    assert errors(records) == [
        "stale: time stamp 4 s is older than the last one (5 s), received less than the timeout before it; "
        "a reordered message is not executed"
    ]
    assert cycles(records)[0]["command"] == [0.01, 0, 0, 0, 0, 0]

    # a motion command that arrived longer than the timeout before its cycle is never executed
    # (here it arrived 100 ms before the loop's first cycle), nor one whose arrival is unknown
    script = [(-0.1, {"dx": DX}), (0.01, {"v": [1, 0, 0, 0, 0, 0]}), (0.05, {"dx": DX})]
    records, _, _ = run(controller, script, end=0.05, timeout_s=0.035)
    assert [c["status"] for c in cycles(records)] == ["dead-man", "ok", "ok", "ok", "ok", "ok", "stopped"]
    assert errors(records) == [
        "stale: this dx arrived 100 ms before its cycle, more than the timeout (35 ms); it is not executed"
    ]


class Aged(CommandSource):
    """Returns its messages once, each with the arrival time given."""

    def __init__(self, messages: Sequence[tuple[float, Any]], end: bool = True) -> None:
        self.messages = list(messages)
        self.end = end

    def poll(self) -> list[Received]:
        out = [Received(m, at, i + 1) for i, (at, m) in enumerate(self.messages)]
        self.messages = []
        self.exhausted = self.end
        return out


@pytest.mark.parametrize("stamp", [1e9, math.inf, math.nan, "soon", True])
def test_a_custom_source_cannot_stamp_a_command_into_the_future(controller: ccmc.Controller, stamp: Any) -> None:
    clock = FakeClock()
    records: list[dict[str, Any]] = []
    source = Aged([(stamp, {"v": [10, 0, 0, 0, 0, 0]})], end=False)  # the held velocity must still expire
    loop = TeleopLoop(controller, source, records.append, timeout_s=0.05, max_cycles=20, clock=clock, sleep=clock.sleep)
    loop.run()
    moved = [c["cycle"] for c in cycles(records) if c["source"] == "v"]
    if stamp == 1e9:  # a future stamp counts from when it was filed: held for the timeout, 50 ms
        assert moved[:5] == [0, 1, 2, 3, 4] and len(moved) <= 6
    else:  # not a time: unknown, never executed
        assert moved == []


def test_a_command_of_unknown_age_never_moves(controller: ccmc.Controller) -> None:
    clock = FakeClock()
    records: list[dict[str, Any]] = []
    loop = TeleopLoop(
        controller, Aged([(-math.inf, {"v": DX})]), records.append, clock=clock, sleep=clock.sleep, warm_up=False
    )
    assert loop.run().reason == "eof"
    assert [c["status"] for c in cycles(records)] == ["stopped"]
    assert errors(records) == [
        "stale: this v was waiting before ccmc teleop began reading its input, so its age is unknown; it is not "
        "executed (send motion commands after the ready record)"
    ]


@pytest.mark.parametrize(
    ("line", "message"),
    [
        ("not json", "not JSON (Expecting value"),
        ("[1, 2]", "a message is a JSON object such as"),
        ('{"dx": [1, 2, 3]}', "dx must be a list of 6 numbers (mm, rad), got a list of 3 items"),
        ('{"dx": [1, 0, 0, 0, 0, true]}', "dx[5] must be a number, got true"),
        ('{"dx": [NaN, 0, 0, 0, 0, 0]}', "dx[0] is NaN; send finite numbers of magnitude at most 1e12"),
        ('{"dx": [1e999, 0, 0, 0, 0, 0]}', "dx[0] is not finite"),
        ('{"v": [0, 0, 0, 0, 0, 0], "t": "now"}', "t must be a number, got a string of 3 characters"),
        (
            '{"weight": {"gaze": "H"}}',
            "unknown key 'weight' (did you mean 'weights'?); keys: dx, v, t, weights, q, scene, envelopes, stop",
        ),
        ('{"dx": [0, 0, 0, 0, 0, 0], "v": [0, 0, 0, 0, 0, 0]}', "either dx (a displacement) or v"),
        ('{"t": 1}', "the message has nothing to do"),
        ('{"stop": "yes"}', "stop must be true or false"),
        ('{"q": [0, 0]}', "q must be a list of 8 numbers (mm, rad, one a joint), got a list of 2 items"),
        ('{"weights": "HHH"}', "weights must map objective names to weights"),
        ("[" * 1000 + "]" * 1000, "the message has 1000 lists and objects (at most 300)"),
        ("[" * 100000 + "]" * 100000, "the message is longer than 65536 characters"),
    ],
)
def test_malformed_messages_are_explained(line: str, message: str) -> None:
    with pytest.raises(InputError) as info:
        parse_message(line, 8)
    assert message in str(info.value)


def test_malformed_lines_are_reported_and_skipped(controller: ccmc.Controller) -> None:
    script = [(0.0, "{oops"), (0.0, b"\xff\xfe"), (0.0, {"dx": DX}), (0.01, '{"dx": [1]}'), (0.01, {"dx": DX})]
    records, summary, _ = run(controller, script, end=0.01)
    assert [c["status"] for c in cycles(records)] == ["ok", "ok", "stopped"]
    assert len(errors(records)) == 3 and summary.errors == 3
    assert "the line is not UTF-8 text (byte 1 of 2)" in errors(records)
    bad = [r for r in records if r["type"] == "error"]
    assert [r["line"] for r in bad] == [1, 2, 4]
    assert all("input" not in r for r in bad)  # the input is never echoed: its line number says which


def test_weights_change_between_steps_or_not_at_all(controller: ccmc.Controller) -> None:
    gaze = controller.compiled.objective("gaze")
    before = gaze.weights.copy()
    rejected = {"weights": {"gaze": [0, 0, 0, 0, 0, 0], "nope": 1.0}, "dx": DX}  # rejected as a whole
    records, _, _ = run(controller, [(0.0, rejected)], end=0.0)
    assert errors(records) == ["weights: objective 'nope' does not exist; objectives: gaze, joints"]
    assert [c["status"] for c in cycles(records)] == ["stopped"]
    np.testing.assert_array_equal(gaze.weights, before)

    records, _, _ = run(controller, [(0.0, {"weights": {"gaze": [1, 1, 1, 1, 1, 1]}, "dx": DX})], end=0.0)
    assert [r["objectives"] for r in records if r["type"] == "weights"] == [["gaze"]]
    np.testing.assert_allclose(gaze.weights, np.ones(6) * gaze.scale)
    assert not np.allclose(gaze.weights, before)
    assert cycles(records)[0]["status"] == "ok"


def test_q_message_replaces_the_integrated_joints(controller: ccmc.Controller) -> None:
    measured = [1.0, 2.0, 3.0, 0.01, 0.02, 4.0, 0.1, 0.2]
    records, _, _ = run(controller, [(0.0, {"q": measured, "dx": DX})], end=0.0)
    c = cycles(records)[0]
    np.testing.assert_allclose(c["q"], np.array(measured) + np.array(c["dq"]), atol=1e-12)


def test_stop_ends_the_loop_and_later_messages_are_ignored(controller: ccmc.Controller) -> None:
    script = [(0.0, {"dx": DX, "stop": True}), (0.0, {"dx": DX})]
    records, summary, _ = run(controller, script)
    assert [c["status"] for c in cycles(records)] == ["ok", "stopped"]
    assert cycles(records)[1]["message"] == "stop message" and summary.reason == "stop"


def test_never_faster_than_the_rate_and_missed_deadlines(controller: ccmc.Controller) -> None:
    clock = FakeClock()
    slow = {3, 4}
    original = controller.step

    def step(q: Any, command: Any) -> ccmc.StepResult:
        if len(calls) in slow:
            clock.now += 0.025  # this step takes 2.5 periods of simulated time
        calls.append(clock.now)
        return original(q, command)

    calls: list[float] = []
    controller.step = step  # type: ignore[method-assign]
    records: list[dict[str, Any]] = []
    source = Scripted(clock, [(i * 0.01, {"dx": [0.1, 0, 0, 0, 0, 0]}) for i in range(10)])
    loop = TeleopLoop(
        controller,
        source,
        records.append,
        rate_hz=100,
        timeout_s=0.1,
        max_cycles=10,
        clock=clock,
        sleep=clock.sleep,
        warm_up=False,
    )
    summary = loop.run()
    cyc = cycles(records)
    periods = [c["timing"]["period_ms"] for c in cyc[1:]]
    assert min(periods) >= 10.0 - 1e-9
    assert [c["timing"]["missed"] for c in cyc] == [i in (3, 4) for i in range(10)]
    assert periods[3] == pytest.approx(25.0) and periods[4] == pytest.approx(25.0)
    assert summary.missed == 2 and records[-1]["missed"] == 2


def test_request_stop_from_another_thread(controller: ccmc.Controller) -> None:
    records: list[dict[str, Any]] = []
    source = QueueSource()
    loop = TeleopLoop(controller, source, records.append, rate_hz=200, timeout_s=0.5)
    source.put({"v": [1, 0, 0, 0, 0, 0]})  # put before run: fresh only if the loop starts within 0.5 s
    threading.Timer(0.3, loop.request_stop).start()
    summary = loop.run()
    assert summary.reason == "requested"
    assert {c["status"] for c in cycles(records)} <= {"ok", "dead-man", "stopped"}
    assert cycles(records)[-1]["status"] == "stopped"


def test_a_closed_output_ends_the_loop(controller: ccmc.Controller) -> None:
    def sink(record: dict[str, Any]) -> None:
        if record["type"] == "cycle" and record["cycle"] == 2:
            raise BrokenPipeError("the servo went away")

    clock = FakeClock()
    loop = TeleopLoop(controller, Scripted(clock, []), sink, clock=clock, sleep=clock.sleep)
    assert loop.run().reason == "output-closed"


def test_stream_source_reads_lines_as_they_come() -> None:
    r, w = os.pipe()
    with open(r, "rb") as reader, open(w, "wb", buffering=0) as writer:
        source = StreamSource(reader)
        assert source.watching.wait(30)
        assert source.mailbox.take() == Batch() and not source.exhausted  # nothing yet: returns at once
        before = time.monotonic()
        writer.write(b'{"dx": [1, 0, 0, 0, 0, 0]}\n\n' + b"x" * 70000 + b'\n{"stop": true}\n')
        after = time.monotonic()
        writer.close()
        batches = []
        deadline = time.monotonic() + 30
        while not source.exhausted and time.monotonic() < deadline:
            batches.append(source.mailbox.take())
            time.sleep(0.01)
        batches.append(source.mailbox.take())
        source.close()
    motion = next(b.motion for b in batches if b.motion is not None)
    assert motion.line == 1 and motion.message.dx is not None
    # stamped when it arrived: never later than its last byte was written, not much earlier either
    assert before - 1.0 < motion.arrival <= after
    assert [r for b in batches for r in b.reports] == [Report(3, "line longer than 65536 bytes; skipped")]
    assert next(b.stop for b in batches if b.stop is not None) == 4


def test_loop_arguments_are_checked(controller: ccmc.Controller) -> None:
    sink: list[dict[str, Any]] = []
    with pytest.raises(InputError, match="rate must be in"):
        TeleopLoop(controller, QueueSource(), sink.append, rate_hz=0)
    with pytest.raises(InputError, match=r"timeout \(5 ms\) must be at least one cycle \(10 ms"):
        TeleopLoop(controller, QueueSource(), sink.append, timeout_s=0.005)
    with pytest.raises(InputError, match="q must have 8 entries"):
        TeleopLoop(controller, QueueSource(), sink.append, q0=[0, 0])
    with pytest.raises(InputError, match="loopback only"):
        UdpSource("10.1.2.3", 0)
    with pytest.raises(InputError, match="--input must be stdin or udp"):
        open_source("tcp://127.0.0.1:5")
    with pytest.raises(InputError, match=r"write udp://127\.0\.0\.1:PORT"):
        open_source("udp://127.0.0.1")


def test_loop_statuses_are_documented_and_distinct_from_the_controllers() -> None:
    doc = (ROOT / "docs" / "teleop.md").read_text()
    for status in LOOP_STATUSES:
        assert f"| `{status}` |" in doc, status
    assert not set(LOOP_STATUSES) & set(ccmc.STATUSES)


def test_json_sink_writes_lines_and_reports_errors_on_stderr() -> None:
    import io

    out, err = io.StringIO(), io.StringIO()
    sink = JsonLinesSink(out, errors=err)
    sink({"type": "error", "cycle": 0, "line": 3, "error": "bad"})
    assert json.loads(out.getvalue()) == {"type": "error", "cycle": 0, "line": 3, "error": "bad"}
    assert err.getvalue() == "teleop: line 3: bad\n"


# -- end to end: ccmc teleop in a subprocess -------------------------------------------------------


class Process:
    """`ccmc teleop` with its stdout read line by line by a thread (reads never hang a test)."""

    def __init__(self, *args: str, stdin: Any = subprocess.PIPE) -> None:
        cmd = [sys.executable, "-m", "ccmc.cli.main", "teleop", str(TASK), "--robot", str(ROBOT), *args]
        self.proc = subprocess.Popen(
            cmd, cwd=ROOT, stdin=stdin, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )
        self.lines: queue.Queue[str | None] = queue.Queue()
        self._stderr: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()
        self._err_reader = threading.Thread(target=self._read_stderr, daemon=True)
        self._err_reader.start()
        self.records: list[dict[str, Any]] = []

    def _read_stderr(self) -> None:  # drained all along: a full stderr pipe would block the process
        assert self.proc.stderr is not None
        for line in self.proc.stderr:
            self._stderr.append(line)

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.put(line)
        self.lines.put(None)

    def until(self, predicate: Any, timeout: float = 60.0) -> dict[str, Any]:
        deadline = time.monotonic() + timeout
        while True:
            line = self.lines.get(timeout=max(0.01, deadline - time.monotonic()))
            if line is None:
                raise AssertionError(f"output ended; stderr: {self.stderr()}")
            record = json.loads(line)
            self.records.append(record)
            if predicate(record):
                return record

    def send(self, *messages: Any) -> None:
        assert self.proc.stdin is not None
        for m in messages:
            self.proc.stdin.write((m if isinstance(m, str) else json.dumps(m)) + "\n")
        self.proc.stdin.flush()

    def send_bytes(self, data: bytes) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.flush()
        self.proc.stdin.buffer.write(data)  # type: ignore[attr-defined]
        self.proc.stdin.flush()

    def finish(self, timeout: float = 30.0) -> int:
        self.proc.wait(timeout)
        while (line := self.lines.get(timeout=10)) is not None:
            self.records.append(json.loads(line))
        return self.proc.returncode

    def close(self) -> None:
        """Kill it if it still runs, and close the pipes."""
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait()
        for stream in (self.proc.stdin, self.proc.stdout, self.proc.stderr):
            if stream is not None:
                with contextlib.suppress(OSError):  # stdin: the process went away with data still buffered
                    stream.close()

    def stderr(self) -> str:
        if self.proc.poll() is not None:
            self._err_reader.join(10)
        return "".join(self._stderr)


@pytest.fixture
def process() -> Iterator[list[Process]]:
    started: list[Process] = []
    yield started
    for p in started:
        p.close()


@pytest.mark.slow
def test_cli_piped_commands_dead_man_malformed_line_and_stop(process: list[Process]) -> None:
    # a generous timeout: a loaded machine must not make the second dx stale
    p = Process("--rate", "100", "--timeout", "300")
    process.append(p)
    ready = p.until(lambda r: r["type"] == "ready")
    assert ready["rate_hz"] == 100 and ready["timeout_ms"] == 300 and ready["input"] == "stdin"
    p.send({"dx": DX}, "this is not json")
    p.until(lambda r: r.get("status") == "ok")
    p.send({"dx": DX})
    second = p.until(lambda r: sum(1 for x in p.records if x.get("status") == "ok") == 2)
    assert second["command"] == DX
    assert [r["line"] for r in p.records if r["type"] == "error"] == [2]
    dead = p.until(lambda r: r["type"] == "cycle" and r["status"] == "dead-man")
    assert dead["cycle"] > second["cycle"] and dead["dq"] == [0.0] * 8 and dead["q"] == second["q"]
    p.send({"stop": True})
    end = p.until(lambda r: r["type"] == "end")
    assert p.finish() == 0
    assert end["reason"] == "stop" and end["errors"] == 1
    cyc = cycles(p.records)
    assert cyc[-1]["status"] == "stopped"
    np.testing.assert_allclose(end["q"], np.sum([c["dq"] for c in cyc], axis=0), atol=1e-12)
    periods = [c["timing"]["period_ms"] for c in cyc[1:]]
    assert min(periods) >= 10.0 - 1e-6  # the loop's own clock: never faster than the rate
    assert "teleop: line 2: not JSON" in p.stderr()


@pytest.mark.slow
def test_cli_commands_written_before_it_reads_never_move_and_eof_ends() -> None:
    # written before the process even started: their age is unknown, so they are not executed
    lines = "\n".join(json.dumps({"dx": [0.2, 0, 0, 0, 0, 0]}) for _ in range(3)) + "\n"
    cmd = [sys.executable, "-m", "ccmc.cli.main", "teleop", str(TASK), "--robot", str(ROBOT), "--timeout", "2000"]
    done = subprocess.run(cmd, cwd=ROOT, input=lines, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    records = [json.loads(line) for line in done.stdout.splitlines()]
    assert {c["status"] for c in cycles(records)} <= {"dead-man", "stopped"}
    assert cycles(records)[-1]["status"] == "stopped" and all(c["dq"] == [0.0] * 8 for c in cycles(records))
    assert errors(records)[0].startswith("2 dx commands (lines 1-2) replaced")
    assert "its age is unknown" in errors(records)[1]
    assert records[-1]["type"] == "end" and records[-1]["reason"] == "eof"


@pytest.mark.slow
def test_cli_udp_round_trip_and_ctrl_c(process: list[Process]) -> None:
    p = Process("--rate", "100", "--timeout", "200", "--input", "udp://127.0.0.1:0", stdin=subprocess.DEVNULL)
    process.append(p)
    ready = p.until(lambda r: r["type"] == "ready")
    host, port = ready["input"].removeprefix("udp://").rsplit(":", 1)
    assert host == "127.0.0.1"
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        sock.settimeout(30)
        sock.sendto(b'{"bad": 1}\n{"dx": [1, 0, 0, 0, 0, 0]}\n', ("127.0.0.1", int(port)))
        replies = []
        while not any(r["type"] == "cycle" and r["status"] == "ok" for r in replies):
            data, _ = sock.recvfrom(65535)
            replies += [json.loads(line) for line in data.splitlines()]
    ok = next(r for r in replies if r["type"] == "cycle" and r["status"] == "ok")
    assert ok["command"] == DX and any(r["type"] == "error" and "unknown key 'bad'" in r["error"] for r in replies)
    assert p.until(lambda r: r["type"] == "cycle" and r["status"] == "ok") == ok  # the same line on stdout
    p.proc.send_signal(signal.SIGINT)
    end = p.until(lambda r: r["type"] == "end")
    assert end["reason"] == "interrupt"
    assert p.finish() == 130
    assert cycles(p.records)[-1]["status"] == "stopped"


def test_cli_rejects_bad_options() -> None:
    runner = CliRunner()
    base = ["teleop", str(TASK), "--robot", str(ROBOT)]
    result = runner.invoke(app, [*base, "--input", "udp://192.168.1.5:9000"])
    assert result.exit_code == 1 and "loopback only" in result.output
    result = runner.invoke(app, [*base, "--rate", "-5"])
    assert result.exit_code == 1 and "rate must be in (0, 10000] Hz" in result.output
    result = runner.invoke(app, [*base, "--q0", "1,2"])
    assert result.exit_code == 1 and "q must have 8 entries" in result.output
