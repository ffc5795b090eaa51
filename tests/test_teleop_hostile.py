"""Teleoperation against hostile input and failures: the loop goes on, never moves on junk, always honours stop.

End to end over stdin and UDP (a `ccmc teleop` subprocess), and on a simulated clock for the
loop's handling of internal errors, controller faults and sink failures.
"""

from __future__ import annotations

import contextlib
import json
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from shipped import ROOT, robot, task
from test_teleop import DX, ROBOT, TASK, FakeClock, Process, Scripted, cycles, errors, run
from typer.testing import CliRunner

import ccmc
from ccmc.cli.app import EXIT_IO
from ccmc.cli.main import app
from ccmc.errors import InputError
from ccmc.teleop import CommandSource, Received, TeleopLoop

# each field of a message with a placeholder for one number, as sent on the wire
FIELDS = [
    '{{"dx": [{}, 0, 0, 0, 0, 0]}}',
    '{{"v": [{}, 0, 0, 0, 0, 0]}}',
    '{{"v": [0, 0, 0, 0, 0, 0], "t": {}}}',
    '{{"q": [{}, 0, 0, 0, 0, 0, 0, 0]}}',
    '{{"weights": {{"gaze": {}}}}}',
    '{{"weights": {{"gaze": [{}, 1, 1, 1, 1, 1]}}}}',
]
NAMES = ["dx[0]", "v[0]", "t", "q[0]", "weights.gaze", "weights.gaze[0]"]


@pytest.fixture
def process() -> Iterator[list[Process]]:
    started: list[Process] = []
    yield started
    for p in started:
        p.close()


def ready(record: dict[str, Any]) -> bool:
    return bool(record["type"] == "ready")


def moving(records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [c for c in cycles(records) if c["status"] in ccmc.MOVING]


# -- end to end: hostile numbers in every field ------------------------------------------------------


@pytest.mark.slow
def test_cli_401_and_100000_digit_numbers_in_every_field_over_stdin(process: list[Process]) -> None:
    p = Process("--timeout", "2000")
    process.append(p)
    p.until(ready)
    p.send(*(f.format("9" * 401) for f in FIELDS), *(f.format("9" * 10**5) for f in FIELDS))
    p.send({"dx": DX})  # the loop goes on: a valid command after them moves
    ok = p.until(lambda r: r.get("status") == "ok")
    assert ok["command"] == DX
    p.send({"stop": True})
    end = p.until(lambda r: r["type"] == "end")
    assert p.finish() == 0 and end["reason"] == "stop" and end["errors"] == 12
    bad = [r for r in p.records if r["type"] == "error"]
    assert [r["line"] for r in bad] == list(range(1, 13))
    assert [r["error"] for r in bad[:6]] == [
        f"{name} is a 401-digit integer; send finite numbers of magnitude at most {bound}"
        for name, bound in zip(NAMES, ["1e12"] * 4 + ["1e6"] * 2, strict=True)
    ]
    assert {r["error"] for r in bad[6:]} == {"line longer than 65536 bytes; skipped"}
    assert moving(p.records) == [ok]  # nothing else ever moved
    assert "Traceback" not in p.stderr()


@pytest.mark.slow
def test_cli_401_and_60000_digit_numbers_in_every_field_over_udp(process: list[Process]) -> None:
    p = Process("--timeout", "2000", "--input", "udp://127.0.0.1:0", stdin=subprocess.DEVNULL)
    process.append(p)
    port = int(p.until(ready)["input"].rsplit(":", 1)[1])
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        line = 0
        for f in FIELDS:
            for digits in (401, 60000):  # 60000: about as large as one datagram allows
                sock.sendto(f.format("9" * digits).encode(), ("127.0.0.1", port))
                line += 1  # one at a time: UDP drops what overflows the socket's buffer
                p.until(lambda r, n=line: r["type"] == "error" and r["line"] == n)  # type: ignore[misc]
        with pytest.raises(OSError):  # a 10**5-digit number cannot even be sent in one datagram
            sock.sendto(FIELDS[0].format("9" * 10**5).encode(), ("127.0.0.1", port))
        sock.sendto(json.dumps({"dx": DX}).encode(), ("127.0.0.1", port))
        ok = p.until(lambda r: r.get("status") == "ok")
        sock.sendto(b'{"stop": true}', ("127.0.0.1", port))
    end = p.until(lambda r: r["type"] == "end")
    assert p.finish() == 0 and end["reason"] == "stop" and end["errors"] == 12
    bad = [r["error"] for r in p.records if r["type"] == "error"]
    assert all("-digit integer; send finite numbers" in e for e in bad)
    assert sum("60000-digit" in e for e in bad) == 6
    assert ok["command"] == DX and moving(p.records) == [ok]


@pytest.mark.slow
def test_cli_a_partial_line_at_the_end_of_input_is_never_executed(process: list[Process]) -> None:
    p = Process("--timeout", "5000")
    process.append(p)
    p.until(ready)
    p.send({"v": [0, 0, 0, 0, 0, 0]})
    p.until(lambda r: r.get("source") == "v")
    p.send_bytes(b'{"dx": [5, 0, 0, 0, 0, 0]}')  # no newline: not a line yet
    assert p.proc.stdin is not None
    p.proc.stdin.close()  # the input ends inside it
    end = p.until(lambda r: r["type"] == "end")
    assert p.finish() == 0 and end["reason"] == "eof"
    assert all(c["source"] != "dx" for c in cycles(p.records))
    assert errors(p.records) == [
        "the input ended inside line 2: 26 bytes without a newline are discarded (a line is read only once its "
        "newline arrives)"
    ]


@pytest.mark.slow
def test_cli_stop_is_honoured_after_hostile_lines(process: list[Process]) -> None:
    p = Process("--timeout", "2000")
    process.append(p)
    p.until(ready)
    p.send_bytes(
        b"[" * 30000
        + b"\n\xff\xfe\xfd\n"
        + b"\x00" * 100
        + b"\n"
        + b"x" * 200000
        + b'\n{"dx": [1, 0, 0, 0, 0, 0], "dx": [2, 0, 0, 0, 0, 0]}\n'
        + b'{"v": [0, 0, 0, 0, 0, 0], "t": 1e308}\n'
        + b'{"v": [1, 0, 0, 0, 0, 0], "t": 1e11}\n'  # a valid, wild time stamp
        + b'{"q": ['
        + b"9" * 100000
        + b"]}\n"
        + b'{"stop": true, "t": 1}\n'  # older than 1e11: stale, but a stop is a stop
        + b'{"dx": [1, 0, 0, 0, 0, 0]}\n'  # after the stop: never read
    )
    end = p.until(lambda r: r["type"] == "end")
    assert p.finish() == 0 and end["reason"] == "stop"
    assert cycles(p.records)[-1]["message"] == "stop message"
    assert all(c["command"] != DX for c in moving(p.records))


# -- on a simulated clock: time stamps, stops, faults ------------------------------------------------


@pytest.fixture
def controller() -> ccmc.Controller:
    return ccmc.Controller(robot("plrcm"), task("translate-gaze"))


@pytest.mark.parametrize("bad", ["1e308", "-1e308", "NaN", "Infinity", "-Infinity", "1e999", '"nan"', "true"])
def test_a_bad_time_stamp_is_refused_and_poisons_nothing(controller: ccmc.Controller, bad: str) -> None:
    script = [
        (0.0, '{"v": [100, 0, 0, 0, 0, 0], "t": ' + bad + "}"),
        (0.01, '{"v": [1, 0, 0, 0, 0, 0], "t": 5}'),
        (0.02, '{"v": [2, 0, 0, 0, 0, 0], "t": 6}'),
        (0.03, '{"stop": true, "t": 0}'),
    ]
    records, summary, _ = run(controller, script)
    assert len(errors(records)) == 2 and errors(records)[0].startswith("t ")
    assert errors(records)[1].startswith("stale: time stamp 0 s")  # a reordered stop, honoured all the same
    assert [(c["status"], c["command"][0]) for c in cycles(records)] == [
        ("dead-man", 0.0),
        ("ok", 0.01),
        ("ok", 0.02),
        ("stopped", 0.0),
    ]
    assert summary.reason == "stop"


@pytest.mark.parametrize(
    "line",
    [
        '{"stop": true, "dx": [NaN, 0, 0, 0, 0, 0]}',
        '{"stop": true, "weights": {"nope": 1}, "v": [1, 0, 0, 0, 0, 0]}',
        '{"stop": true, "q": [1]}',
        '{"stop": true, "stop": false, "v": [1, 0, 0, 0, 0, 0]}',
        '{"stop": true, "junk": [[[1]]]}',
        b'{"stop": true, "x": "\xff"}',
    ],
)
def test_a_stop_is_honoured_at_once_whatever_else_is_on_the_line_or_queued(
    controller: ccmc.Controller, line: str | bytes
) -> None:
    script = [(0.0, {"v": [1, 0, 0, 0, 0, 0]})] + [(0.02, {"dx": DX})] * 50 + [(0.02, line), (0.02, {"dx": DX})]
    records, summary, _ = run(controller, script)
    assert summary.reason == "stop"
    assert [c["status"] for c in cycles(records)] == ["ok", "ok", "stopped"]  # the queued dx never ran
    assert len(errors(records)) == 2  # the 49 replaced dx, and what was wrong with the stop's line


class Failing(CommandSource):
    """A custom source that breaks: its third poll raises."""

    def __init__(self) -> None:
        self.polls = 0

    def poll(self) -> list[Received]:
        self.polls += 1
        if self.polls == 3:
            raise RuntimeError("the device driver broke")
        return [Received({"v": [1, 0, 0, 0, 0, 0]}, 100.0 + 0.01 * (self.polls - 1), self.polls)]


def test_an_internal_error_ends_the_loop_with_a_zero_motion_record(controller: ccmc.Controller) -> None:
    clock = FakeClock()
    records: list[dict[str, Any]] = []
    loop = TeleopLoop(controller, Failing(), records.append, clock=clock, sleep=clock.sleep, warm_up=False)
    summary = loop.run()
    assert summary.reason == "error" and summary.message == "RuntimeError: the device driver broke"
    last = cycles(records)[-1]
    assert [c["status"] for c in cycles(records)] == ["ok", "ok", "stopped"]
    assert last["dq"] == [0.0] * 8 and last["source"] == "none"
    assert last["message"] == "internal error (RuntimeError: the device driver broke); the loop stopped"
    assert records[-1] == {**records[-1], "type": "end", "reason": "error", "message": summary.message}


def test_a_controller_that_raises_or_returns_junk_holds_that_cycle(
    controller: ccmc.Controller, monkeypatch: pytest.MonkeyPatch
) -> None:
    original = controller.step
    calls: list[int] = []

    def step(q: Any, command: Any) -> ccmc.StepResult:
        calls.append(1)
        if len(calls) == 2:
            raise ZeroDivisionError("inside the solver")
        result = original(q, command)
        if len(calls) == 3:  # an 'ok' result whose dq is not finite
            return ccmc.StepResult(np.full(8, np.nan), "ok")
        return result

    monkeypatch.setattr(controller, "step", step)
    script = [(0.01 * i, {"dx": [0.1, 0, 0, 0, 0, 0]}) for i in range(4)]
    records, summary, _ = run(controller, script, end=0.03, warm_up=False)
    cyc = cycles(records)
    assert [c["status"] for c in cyc] == ["ok", "solver-error", "solver-error", "ok", "stopped"]
    assert cyc[1]["message"] == "the controller raised ZeroDivisionError: inside the solver; holding"
    assert cyc[2]["message"] == "the controller's dq is not 8 finite numbers; holding"
    assert cyc[1]["dq"] == cyc[2]["dq"] == [0.0] * 8
    np.testing.assert_allclose(summary.q, np.add(cyc[0]["dq"], cyc[3]["dq"]), atol=1e-15)
    assert summary.reason == "eof"


def test_a_command_that_goes_stale_during_its_step_does_not_move(
    controller: ccmc.Controller, monkeypatch: pytest.MonkeyPatch
) -> None:
    clock = FakeClock()
    original = controller.step

    def slow(q: Any, command: Any) -> ccmc.StepResult:
        clock.now += 0.06  # the step takes longer than the command has left
        return original(q, command)

    monkeypatch.setattr(controller, "step", slow)
    records: list[dict[str, Any]] = []
    source = Scripted(clock, [(0.0, {"dx": DX})], end=0.0)
    loop = TeleopLoop(controller, source, records.append, timeout_s=0.05, clock=clock, sleep=clock.sleep, warm_up=False)
    summary = loop.run()
    first = cycles(records)[0]
    assert first["status"] == "dead-man" and first["dq"] == [0.0] * 8
    assert first["message"] == "the command went stale during its step (60 ms after it arrived, timeout 50 ms); holding"
    np.testing.assert_array_equal(summary.q, controller.robot.home)


@pytest.mark.parametrize(
    "fault", [InputError("objective 'gaze' weights must be at most 1e6"), ZeroDivisionError("division by zero")]
)
def test_set_weights_that_raises_refuses_the_message_and_holds_that_cycle(
    controller: ccmc.Controller, monkeypatch: pytest.MonkeyPatch, fault: Exception
) -> None:
    gaze = controller.compiled.objective("gaze")
    joints = controller.compiled.objective("joints")
    before = gaze.weights.copy(), joints.weights.copy()
    original = controller.set_weights

    def set_weights(name: str, value: Any) -> None:
        if name == "joints":
            raise fault
        original(name, value)

    monkeypatch.setattr(controller, "set_weights", set_weights)
    script = [
        (0.0, {"v": [1, 0, 0, 0, 0, 0]}),
        (0.01, {"weights": {"gaze": "L", "joints": 1e5}}),
        (0.02, {"dx": DX}),
    ]
    records, summary, _ = run(controller, script, end=0.02)
    assert [c["status"] for c in cycles(records)] == ["ok", "refused", "ok", "stopped"]
    assert cycles(records)[1]["dq"] == [0.0] * 8
    what = str(fault) if isinstance(fault, InputError) else f"ZeroDivisionError: {fault}"
    assert errors(records) == [f"weights: {what}; the message is not executed"]
    np.testing.assert_array_equal(gaze.weights, before[0])  # all of the message's changes undone
    np.testing.assert_array_equal(joints.weights, before[1])
    assert summary.reason == "eof"


def test_a_sink_that_raises_ends_the_loop_without_an_exception(controller: ccmc.Controller) -> None:
    seen: list[dict[str, Any]] = []

    def sink(record: dict[str, Any]) -> None:
        if record["type"] == "cycle" and record["cycle"] == 2:
            raise TypeError("the servo bridge has a bug")
        seen.append(record)

    clock = FakeClock()
    source = Scripted(clock, [(0.0, {"v": [1, 0, 0, 0, 0, 0]})])
    summary = TeleopLoop(controller, source, sink, clock=clock, sleep=clock.sleep).run()
    assert summary.reason == "error" and "TypeError: the servo bridge has a bug" in summary.message
    assert [r["type"] for r in seen][-1] == "end"


# -- the command line ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--rate", "nan"], "--rate / --timeout: rate must be in (0, 10000] Hz, got nan"),
        (["--rate", "inf"], "rate must be in (0, 10000] Hz, got inf"),
        (["--rate", "-1"], "rate must be in (0, 10000] Hz, got -1.0"),
        (["--rate", "0"], "rate must be in (0, 10000] Hz, got 0.0"),
        (["--rate", "1e9"], "rate must be in (0, 10000] Hz"),
        (["--timeout", "nan"], "timeout (nan ms) must be at least one cycle (10 ms at 100 Hz)"),
        (["--timeout", "-1"], "timeout (-1 ms) must be at least one cycle"),
        (["--timeout", "5"], "timeout (5 ms) must be at least one cycle (10 ms at 100 Hz)"),
        (["--timeout", "inf"], "timeout (inf ms) must be at least one cycle"),
        (["--timeout", "1e9"], "timeout (1e+09 ms) must be at most 10000 ms"),
        (["--deadline", "-1"], "--deadline must be a step time budget in (0, 10000] ms, got -1.0"),
        (["--deadline", "nan"], "--deadline must be a step time budget in (0, 10000] ms, got nan"),
        (["--deadline", "0"], "--deadline must be a step time budget in (0, 10000] ms"),
        (["--deadline", "inf"], "--deadline must be a step time budget in (0, 10000] ms"),
        (["--deadline", "1e12"], "--deadline must be a step time budget in (0, 10000] ms"),
        (["--max-cycles", "0"], "--max-cycles must be >= 1, got 0"),
        (["--max-cycles", "-5"], "--max-cycles must be >= 1, got -5"),
        (["--q0", "nan,0,0,0,0,0,0,0"], "--q0 must be finite numbers of magnitude at most 1e12 (mm, rad)"),
        (["--q0", "1e999,0,0,0,0,0,0,0"], "--q0 must be finite numbers"),
        (["--q0", "1e300,0,0,0,0,0,0,0"], "--q0 must be finite numbers"),
        (["--q0", "x"], "--q0: value 1 is 'x', not a number"),
        (["--input", "udp://127.0.0.1:99999"], "write udp://127.0.0.1:PORT"),
        (["--input", "udp://127.0.0.1:5?x=1"], "write udp://127.0.0.1:PORT"),
        (["--input", "file:///etc/passwd"], "--input must be stdin or udp://127.0.0.1:PORT"),
    ],
)
def test_cli_options_are_checked_before_anything_is_loaded(args: list[str], message: str) -> None:
    # the robot file does not exist: each option's error comes first, at once
    result = CliRunner().invoke(app, ["teleop", str(TASK), "--robot", "no-such-robot.yaml", *args])
    assert result.exit_code == 1, result.output
    assert message in result.output
    assert "Traceback" not in result.output


@pytest.mark.slow
def test_cli_a_closed_output_ends_cleanly() -> None:
    cmd = [sys.executable, "-m", "ccmc.cli.main", "teleop", str(TASK), "--robot", str(ROBOT), "--timeout", "1000"]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert proc.stdin is not None and proc.stdout is not None and proc.stderr is not None
    try:
        assert json.loads(proc.stdout.readline())["type"] == "ready"
        proc.stdout.close()  # the servo process went away
        with contextlib.suppress(BrokenPipeError):
            for _ in range(100):  # commands keep coming for a moment
                proc.stdin.write(b'{"v": [1, 0, 0, 0, 0, 0]}\n')
                proc.stdin.flush()
                if proc.poll() is not None:
                    break
                time.sleep(0.02)
        assert proc.wait(60) == EXIT_IO
        err = proc.stderr.read().decode()
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait()
        for stream in (proc.stdin, proc.stderr):
            with contextlib.suppress(OSError):
                stream.close()
    assert "teleop: the output was closed (Broken pipe); stopped" in err
    assert "Traceback" not in err and "Exception ignored" not in err


@pytest.mark.slow
def test_cli_a_full_disk_as_output_ends_cleanly() -> None:
    cmd = [sys.executable, "-m", "ccmc.cli.main", "teleop", str(TASK), "--robot", str(ROBOT)]
    with open("/dev/full", "w") as full:
        done = subprocess.run(cmd, cwd=ROOT, stdin=subprocess.DEVNULL, stdout=full, stderr=subprocess.PIPE, timeout=120)
    err = done.stderr.decode()
    assert done.returncode == EXIT_IO
    assert "teleop: the output was closed (No space left on device); stopped" in err
    assert "Traceback" not in err and "Exception ignored" not in err


@pytest.mark.slow
def test_cli_sigterm_stops_like_a_stop_message(process: list[Process]) -> None:
    p = Process("--timeout", "1000")
    process.append(p)
    p.until(ready)
    p.proc.send_signal(signal.SIGTERM)
    end = p.until(lambda r: r["type"] == "end")
    assert p.finish() == 0 and end["reason"] == "requested"
    assert cycles(p.records)[-1]["status"] == "stopped"
