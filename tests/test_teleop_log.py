"""The step log of a teleoperation session (`ccmc teleop --log`, ``TeleopLoop(log=...)``).

A session on the simulated clock of tests/test_teleop.py, with every kind of cycle, is logged
and replayed bit for bit; a log that cannot be opened stops the command before anything
moves; a log that fails mid-session stops the loop with a zero-motion record and never lets
a step move unlogged; every way a session ends writes the closing record.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from shipped import ROOT, robot, task
from test_steplog import _forge, _lines
from test_teleop import DX, ROBOT, TASK, FakeClock, Process, Scripted, cycles, errors
from typer.testing import CliRunner

import ccmc
from ccmc.cli.app import EXIT_FAILED, EXIT_INTERRUPTED, EXIT_IO, EXIT_USAGE
from ccmc.cli.main import app
from ccmc.steplog import LogIntegrityError, StepLog, replay
from ccmc.teleop import TeleopLoop
from ccmc.teleop.loop import WARM_UP_NOTE

ROT = [0.0, 0.0, 0.0, 0.01, 0.0, 0.0]
MOVED = [[1, 0, 0, 25.0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]
SKEW = [[1, 0.5, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]  # not a rotation: refused
# the Panda far from envelope-elbow's port at a joint limit: no motion meets every hard constraint
STUCK = [-2.8973, -1.4606544459210096, -0.0415965975274012, -2.346294458997127, -0.4276046882610563,
         1.6706404107363106, 0.5900138596644301]  # fmt: skip
KEY = b"a session key of 32 bytes, ok!!\n"


def session(
    controller: ccmc.Controller,
    path: Path,
    script: list[tuple[float, Any]],
    end: float | None = None,
    *,
    clock: FakeClock | None = None,
    sink: Any = None,
    log: StepLog | None = None,
    **options: Any,
) -> tuple[list[dict[str, Any]], ccmc.teleop.TeleopSummary, StepLog]:
    """Run a logged session on a simulated clock: its records, its summary and its log."""
    clock = clock or FakeClock()
    records: list[dict[str, Any]] = []
    log = log or StepLog(path, controller)
    options.setdefault("rate_hz", 100.0)
    options.setdefault("timeout_s", 0.055)
    source = Scripted(clock, script, end)
    loop = TeleopLoop(controller, source, sink or records.append, clock=clock, sleep=clock.sleep, log=log, **options)
    summary = loop.run()
    return records, summary, log


def steps_of(path: Path) -> list[dict[str, Any]]:
    return [r for r in map(json.loads, path.read_text().splitlines()) if "step" in r]


def logged_moves_only(records: list[dict[str, Any]], path: Path) -> None:
    """Every cycle that moved the robot is in the log, with the same dq: nothing moved unlogged."""
    logged = {s["step"]: s for s in steps_of(path)}
    for c in cycles(records):
        if any(c["dq"]):
            assert c["log_step"] in logged, c
            assert logged[c["log_step"]]["dq"] == c["dq"]


@pytest.fixture
def elbow() -> ccmc.Controller:
    return ccmc.Controller(robot("panda-laparoscope"), task("envelope-elbow"))


@pytest.fixture
def gaze() -> ccmc.Controller:
    return ccmc.Controller(robot("plrcm"), task("translate-gaze"))


# -- a whole session, replayed ---------------------------------------------------------------------


def test_a_session_with_every_kind_of_cycle_replays_bit_exactly(elbow: ccmc.Controller, tmp_path: Path) -> None:
    name = elbow.envelope_names[0]
    home = elbow.robot.home.tolist()
    script = [
        (0.00, {"dx": [1e10, 0, 0, 0, 0, 0]}),  # the first step: invalid-input (its data: the warm-up's)
        (0.01, {"dx": ROT}),
        (0.02, {"v": [0, 0, 0, 0.5, 0, 0]}),  # held for the timeout, then dead-man
        (0.05, {"scene": {"patient": MOVED}, "envelopes": {name: {"margin": 4.0}}}),
        (0.06, {"weights": {"gaze": "HHHLLH"}}),
        (0.15, {"dx": ROT}),
        (0.20, {"envelopes": {name: {"pose": SKEW}}, "dx": ROT}),  # refused whole
        (0.21, {"q": STUCK, "dx": ROT}),  # infeasible
        (0.22, {"q": home, "envelopes": {name: {"enabled": False}}, "dx": ROT}),
        (0.23, {"dx": ROT}),
    ]
    path = tmp_path / "session.jsonl"
    records, summary, log = session(elbow, path, script, end=0.3)
    statuses = Counter(c["status"] for c in cycles(records))
    assert summary.reason == "eof" and not summary.log_error
    assert set(statuses) == {"invalid-input", "ok", "idle", "dead-man", "refused", "infeasible", "stopped"}, statuses
    assert len(errors(records)) == 1 and "envelopes" in errors(records)[0]
    assert records[0]["log"] == str(path) and records[-1]["log_steps"] == log.steps

    # the log: the warm-up, then one step per cycle that stepped the controller, and nothing else
    stepped = [c for c in cycles(records) if "log_step" in c]
    assert [c["log_step"] for c in stepped] == list(range(2, log.steps + 1))
    assert all(c["status"] not in ccmc.teleop.LOOP_STATUSES for c in stepped)
    assert all(c["source"] == "none" for c in cycles(records) if "log_step" not in c)
    steps = steps_of(path)
    assert steps[0]["message"] == WARM_UP_NOTE and steps[0]["command"] == [0.0] * 6 and steps[0]["q"] == home
    for c in stepped:
        logged = steps[c["log_step"] - 1]
        assert (logged["status"], logged["dq"], logged["command"]) == (c["status"], c["dq"], c["command"])
        assert np.add(logged["q"], logged["dq"]).tolist() == c["q"]
    logged_moves_only(records, path)
    # the runtime changes, as each step had them
    margins = [s["envelopes"]["envelopes"][name]["margin"] for s in steps]
    assert margins[:4] == [10.0] * 4 and margins[-1] == 4.0
    assert steps[-1]["envelopes"]["envelopes"][name]["enabled"] is False
    assert steps[-1]["envelopes"]["scene"]["patient"] == MOVED
    assert steps[1]["weights"]["gaze"] != steps[-1]["weights"]["gaze"]

    report = replay(path)
    assert report.identical and report.complete and report.bit_exact_steps == report.steps == log.steps, (
        report.summary()
    )
    runner = CliRunner()
    done = runner.invoke(app, ["replay", str(path)])
    assert done.exit_code == 0 and "IDENTICAL" in done.output, done.output
    done = runner.invoke(app, ["view", str(path), "--out", str(tmp_path / "session.html")])
    assert done.exit_code == 0, done.output

    # a changed dq, a deleted line, and a changed dq with the chain recomputed after it, are found
    lines = path.read_text().splitlines(keepends=True)
    target = next(i for i, line in enumerate(lines) if '"status":"ok"' in line and i > 2)
    changed = re.sub(r'"dq":\[[^,]*,', '"dq":[0.125,', lines[target], count=1)
    assert changed != lines[target]
    for name_, tampered in {"changed": [*lines[:target], changed, *lines[target + 1 :]],
                            "deleted": [*lines[:target], *lines[target + 1 :]]}.items():  # fmt: skip
        bad = tmp_path / f"{name_}.jsonl"
        bad.write_text("".join(tampered))
        done = runner.invoke(app, ["replay", str(bad)])
        assert done.exit_code == EXIT_FAILED and "error: " in done.output, (name_, done.output)
    records_ = _lines(path)
    records_[target]["dq"] = [0.125, *records_[target]["dq"][1:]]
    done = runner.invoke(app, ["replay", str(_forge(tmp_path / "forged.jsonl", records_))])
    assert done.exit_code == EXIT_FAILED and "DIFFERENT: 1 steps differ" in done.output, done.output


def test_the_command_line_writes_a_keyed_session_log(tmp_path: Path) -> None:
    key = tmp_path / "key"
    key.write_bytes(KEY)
    path = tmp_path / "day" / "session.jsonl"  # its folder is made
    runner = CliRunner()
    args = ["teleop", str(TASK), "--robot", str(ROBOT), "--log", str(path), "--key-file", str(key)]
    done = runner.invoke(app, args, input=json.dumps({"dx": DX, "stop": True}) + "\n")
    assert done.exit_code == 0, done.output
    records = [json.loads(line) for line in done.stdout.splitlines()]
    assert records[0]["log"] == str(path) and records[-1]["reason"] == "stop" and records[-1]["log_steps"] == 2
    assert [c.get("log_step") for c in cycles(records)] == [2, None]
    assert json.loads(path.read_text().splitlines()[0])["hash"] == "hmac-sha256"
    done = runner.invoke(app, ["replay", str(path), "--key-file", str(key)])
    assert done.exit_code == 0 and "hmac-sha256 chain and closing record verified" in done.output, done.output
    assert runner.invoke(app, ["replay", str(path)]).exit_code != 0  # not without the key


# -- the log is opened before anything moves ---------------------------------------------------------


def _fifo(tmp_path: Path) -> Path:
    os.mkfifo(tmp_path / "fifo")
    return tmp_path / "fifo"


def _under_a_file(tmp_path: Path) -> Path:
    (tmp_path / "file").write_text("")
    return tmp_path / "file" / "session.jsonl"


@pytest.mark.parametrize(
    ("target", "why"),
    [
        (lambda p: p, "it exists and is not a regular file"),
        (_fifo, "it exists and is not a regular file"),
        (_under_a_file, "{parent} is not a directory"),
    ],
    ids=["directory", "fifo", "under-a-file"],
)
def test_a_log_that_cannot_be_written_stops_the_command_before_anything_moves(
    tmp_path: Path, target: Any, why: str
) -> None:
    log = target(tmp_path)
    args = ["teleop", str(TASK), "--robot", str(ROBOT), "--log", str(log)]
    done = CliRunner().invoke(app, args, input=json.dumps({"dx": DX, "stop": True}) + "\n")
    assert done.exit_code == EXIT_IO, done.output
    assert done.stdout == ""  # not even the ready record: no cycle ran
    why = why.format(parent=log.parent)
    assert done.stderr.splitlines() == [f"error: cannot write the step log {log}: {why}"]


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into a read-only folder")
def test_an_unwritable_log_stops_the_command(tmp_path: Path) -> None:
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o500)
    done = CliRunner().invoke(app, ["teleop", str(TASK), "--robot", str(ROBOT), "--log", str(folder / "s.jsonl")])
    assert done.exit_code == EXIT_IO and "Permission denied" in done.stderr and done.stdout == ""


def test_the_log_and_key_options_are_checked_first(tmp_path: Path) -> None:
    key = tmp_path / "key"
    key.write_bytes(KEY)
    short = tmp_path / "short"
    short.write_bytes(b"too short")
    copy = tmp_path / "translate-gaze.yaml"
    shutil.copy(TASK, copy)
    base = ["teleop", str(TASK), "--robot", str(ROBOT)]
    unloaded = ["--robot", "no-such-robot.yaml", "--log", str(tmp_path / "s.jsonl")]  # refused before it is read
    cases = {
        "--key-file keys a step log: give --log FILE too": ["--robot", "no-such-robot.yaml", "--key-file", str(key)],
        f"--key-file {short}: a log key needs at least 16 bytes, got 9": [*unloaded, "--key-file", str(short)],
        f"cannot read the key file {tmp_path / 'nokey'}: not found": [*unloaded, "--key-file", str(tmp_path / "nokey")],
        f"--log {key} is the file of --key-file": ["--log", str(key), "--key-file", str(key)],
        f"--log {copy} is the file of TASK": ["--log", str(copy)],
    }
    for message, extra in cases.items():
        args = [*base, *extra]
        if "TASK" in message:
            args[1] = str(copy)
        done = CliRunner().invoke(app, args, input="")
        assert done.exit_code == EXIT_USAGE and done.stdout == "", (message, done.output)
        assert len(done.stderr.splitlines()) == 1 and done.stderr.startswith(f"error: {message}"), done.stderr
    assert key.read_bytes() == KEY and copy.read_bytes() == TASK.read_bytes()


def test_the_loop_takes_only_a_log_of_its_own_controller(gaze: ccmc.Controller, tmp_path: Path) -> None:
    other = ccmc.Controller(robot("plrcm"), task("translate-gaze"))
    with pytest.raises(ccmc.InputError, match="the step log must be one of the loop's controller"):
        TeleopLoop(gaze, Scripted(FakeClock(), []), print, log=StepLog(tmp_path / "s.jsonl", other))


# -- a log that fails mid-session ------------------------------------------------------------------


def _fill_up(log: StepLog) -> None:
    """From now on the log's file is a full disk (its descriptor is /dev/full's)."""
    full = os.open("/dev/full", os.O_WRONLY)
    os.dup2(full, log._fd)  # type: ignore[arg-type]
    os.close(full)


needs_dev_full = pytest.mark.skipif(not os.path.exists("/dev/full"), reason="no /dev/full")


@needs_dev_full
def test_a_full_disk_mid_session_stops_the_loop_after_a_zero_motion_record(
    gaze: ccmc.Controller, tmp_path: Path
) -> None:
    path = tmp_path / "session.jsonl"
    log = StepLog(path, gaze)
    records: list[dict[str, Any]] = []

    def sink(record: dict[str, Any]) -> None:
        records.append(record)
        if record.get("log_step") == 4:
            _fill_up(log)  # the next step's line cannot be written

    _, summary, _ = session(gaze, path, [(0.0, {"v": [1, 0, 0, 0, 0, 0]})], sink=sink, log=log)
    assert summary.reason == "log-failed"
    assert summary.log_error == f"cannot write the step log {path}: No space left on device"
    last = cycles(records)[-1]
    assert last["status"] == "stopped" and last["dq"] == [0.0] * 8 and "log_step" not in last
    assert last["message"] == f"the step log cannot be written ({summary.log_error}); the loop stopped"
    assert [c["status"] for c in cycles(records)] == ["ok", "ok", "ok", "stopped"]
    np.testing.assert_array_equal(summary.q, cycles(records)[-2]["q"])  # the failed step did not move
    end = records[-1]
    assert end["type"] == "end" and end["reason"] == "log-failed" and end["log_steps"] == 4
    logged_moves_only(records, path)
    with pytest.raises(LogIntegrityError, match="no closing record"):
        replay(path)
    report = replay(path, allow_unproven=True)
    assert report.identical and not report.complete and report.steps == 4


@needs_dev_full
def test_the_command_line_stops_with_the_io_exit_code_when_the_log_fails(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    original = StepLog.write

    def write(self: StepLog, line: Any) -> None:
        if line.step == 2:  # the first cycle's step, after the warm-up
            _fill_up(self)
        original(self, line)

    monkeypatch.setattr(StepLog, "write", write)
    path = tmp_path / "session.jsonl"
    args = ["teleop", str(TASK), "--robot", str(ROBOT), "--log", str(path)]
    done = CliRunner().invoke(app, args, input=json.dumps({"dx": DX, "stop": True}) + "\n")
    assert done.exit_code == EXIT_IO, done.output
    records = [json.loads(line) for line in done.stdout.splitlines()]
    assert [c["status"] for c in cycles(records)] == ["stopped"] and cycles(records)[0]["dq"] == [0.0] * 8
    assert records[-1]["reason"] == "log-failed"
    assert done.stderr.splitlines() == [
        f"teleop: cannot write the step log {path}: No space left on device; the loop stopped after a zero-motion "
        "record, and the log has no closing record (ccmc replay --allow-unproven replays the steps it has)"
    ]
    assert len(path.read_text().splitlines()) == 2  # the header and the warm-up


@needs_dev_full
def test_a_full_disk_at_the_closing_record_is_reported(gaze: ccmc.Controller, tmp_path: Path) -> None:
    path = tmp_path / "session.jsonl"
    log = StepLog(path, gaze)
    clock = FakeClock()
    records: list[dict[str, Any]] = []

    def sink(record: dict[str, Any]) -> None:
        records.append(record)
        if record["type"] == "cycle" and record["status"] == "stopped":
            _fill_up(log)

    source = Scripted(clock, [(0.0, {"dx": DX})], end=0.0)
    summary = TeleopLoop(gaze, source, sink, clock=clock, sleep=clock.sleep, log=log).run()
    assert summary.reason == "log-failed" and "No space left on device" in summary.log_error
    assert records[-1]["reason"] == "log-failed"
    with pytest.raises(LogIntegrityError, match="no closing record"):
        replay(path)


# -- time: a step over its budget once logged, a command that goes stale during its step -----------


def test_a_step_over_its_deadline_once_its_line_is_made_holds(tmp_path: Path) -> None:
    controller = ccmc.Controller(robot("plrcm"), task("translate-gaze"), deadline=0.005)
    clock = FakeClock()
    original = StepLog.seal
    slow = {3}  # the second cycle's step: its line takes 6 ms to make

    def seal(self: StepLog, step: int, *args: Any) -> Any:
        if step in slow:
            slow.discard(step)
            clock.now += 0.006
        return original(self, step, *args)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(StepLog, "seal", seal)
        path = tmp_path / "session.jsonl"
        records, _, _ = session(controller, path, [(0.0, {"v": [1, 0, 0, 0, 0, 0]})], end=0.03, clock=clock)
    moving = cycles(records)
    assert [c["status"] for c in moving] == ["ok", "deadline", "ok", "stopped"]
    held = moving[1]
    assert held["dq"] == [0.0] * 8 and held["q"] == moving[0]["q"]
    assert held["message"] == "the step and its log line took 6.000 ms, budget 5.000 ms; hold position"
    assert steps_of(path)[2]["status"] == "deadline" and steps_of(path)[2]["dq"] == [0.0] * 8
    logged_moves_only(records, path)
    report = replay(path)
    assert report.identical and report.timing_steps == [3], report.summary()


def test_a_command_that_goes_stale_during_its_step_is_logged_as_answered(
    gaze: ccmc.Controller, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    clock = FakeClock()
    original = gaze.step
    calls = [0]

    def slow(q: Any, command: Any) -> ccmc.StepResult:
        calls[0] += 1
        if calls[0] == 3:  # the warm-up, then the first cycle; the second takes longer than its command has left
            clock.now += 0.06
        return original(q, command)

    monkeypatch.setattr(gaze, "step", slow)
    path = tmp_path / "session.jsonl"
    script = [(0.0, {"dx": DX}), (0.01, {"dx": DX}), (0.08, {"dx": DX})]
    records, _, _ = session(gaze, path, script, end=0.08, timeout_s=0.05, clock=clock)
    stale = cycles(records)[1]
    assert stale["status"] == "dead-man" and stale["dq"] == [0.0] * 8 and stale["log_step"] == 3
    logged = steps_of(path)[2]
    assert logged["status"] == "ok" and any(logged["dq"])  # what the controller answered ...
    assert logged["message"] == "not executed: " + stale["message"]  # ... and why it did not move
    assert steps_of(path)[3]["q"] == stale["q"]  # the next step starts where the robot is
    report = replay(path)
    assert report.identical and report.bit_exact_steps == report.steps == 4, report.summary()


# -- every end writes the closing record -----------------------------------------------------------


@pytest.mark.parametrize("end", ["eof", "stop", "max-cycles", "requested", "ctrl-c-asleep", "ctrl-c-writing"])
def test_every_end_of_a_session_writes_the_closing_record(gaze: ccmc.Controller, tmp_path: Path, end: str) -> None:
    clock = FakeClock()
    records: list[dict[str, Any]] = []
    loops: list[TeleopLoop] = []
    script: list[tuple[float, Any]] = [(0.0, {"v": [1, 0, 0, 0, 0, 0]})]
    if end == "stop":
        script.append((0.03, {"stop": True}))

    def sink(record: dict[str, Any]) -> None:
        records.append(record)
        if record.get("log_step") == 3:
            if end == "requested":
                loops[0].request_stop()  # what SIGTERM does
            elif end == "ctrl-c-writing":
                loops[0].interrupt()  # SIGINT's handler, between the step's log line and its record

    def sleep(dt: float) -> None:
        if end == "ctrl-c-asleep" and len(cycles(records)) == 3:
            raise KeyboardInterrupt
        clock.sleep(dt)

    path = tmp_path / "session.jsonl"
    log = StepLog(path, gaze)
    options: dict[str, Any] = {"max_cycles": 4} if end == "max-cycles" else {}
    loop = TeleopLoop(
        gaze, Scripted(clock, script, 0.03 if end == "eof" else None), sink, clock=clock, sleep=sleep, log=log,
        timeout_s=0.5, **options,
    )  # fmt: skip
    loops.append(loop)
    summary = loop.run()
    reason = {"ctrl-c-asleep": "interrupt", "ctrl-c-writing": "interrupt"}.get(end, end)
    assert summary.reason == reason and not summary.log_error
    assert cycles(records)[-1]["status"] == "stopped" and records[-1]["log_steps"] == log.steps
    if end == "ctrl-c-writing":  # the interrupted step's record went out with its line, then the loop stopped
        assert [c["status"] for c in cycles(records)] == ["ok", "ok", "stopped"]
        assert cycles(records)[-1]["message"] == "interrupted (Ctrl-C)"
    logged_moves_only(records, path)
    report = replay(path)
    assert report.complete and report.identical and report.steps == log.steps, report.summary()


@pytest.mark.slow
@pytest.mark.parametrize(("sig", "code"), [(signal.SIGINT, EXIT_INTERRUPTED), (signal.SIGTERM, 0)])
def test_cli_ctrl_c_and_sigterm_close_the_session_log(tmp_path: Path, sig: int, code: int) -> None:
    path = tmp_path / "session.jsonl"
    p = Process("--timeout", "1000", "--log", str(path))
    try:
        p.until(lambda r: r["type"] == "ready")
        p.send({"v": [1, 0, 0, 0, 0, 0]})
        p.until(lambda r: r.get("status") == "ok")
        p.proc.send_signal(sig)
        end = p.until(lambda r: r["type"] == "end")
        assert p.finish() == code, p.stderr()
    finally:
        p.close()
    assert end["reason"] == ("interrupt" if sig == signal.SIGINT else "requested")
    logged_moves_only(p.records, path)
    done = subprocess.run(
        [sys.executable, "-m", "ccmc.cli.main", "replay", str(path)], cwd=ROOT, capture_output=True, text=True,
        timeout=120,
    )  # fmt: skip
    assert done.returncode == 0 and "IDENTICAL" in done.stdout, done.stdout + done.stderr
    assert f"replayed {end['log_steps']} steps" in done.stdout
