"""Step logs (ccmc.steplog) and ``ccmc replay``: lossless logging, bit-exact replay, differences found.

The differences here are in logs whose chain was recomputed after the change (``_forge``), as
someone who knows the format would do: the chain cannot catch them, the replay must.
Tampering that the chain catches is in test_steplog_tamper.py, hostile logs in
test_steplog_hostile.py and test_steplog_fuzz.py.
"""

from __future__ import annotations

import json
import math
import shutil
import struct
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from shipped import ROOT
from typer.testing import CliRunner

import ccmc
from ccmc import MOVING, SpecError
from ccmc.backends import DEFAULT_BACKEND
from ccmc.cli.app import EXIT_FAILED
from ccmc.cli.main import app
from ccmc.simulate import simulate
from ccmc.steplog import LogIntegrityError, StepLog, decode, encode, fingerprint, read_log, replay
from ccmc.steplog.chain import GENESIS, Chain

runner = CliRunner()


@pytest.fixture()
def files(tmp_path: Path) -> tuple[Path, Path]:
    """Copies of the PLRCM robot and translate-gaze task (tests may edit them)."""
    robot = tmp_path / "plrcm.yaml"
    task = tmp_path / "translate-gaze.yaml"
    shutil.copy(ROOT / "robots" / "plrcm.yaml", robot)
    shutil.copy(ROOT / "tasks" / "translate-gaze.yaml", task)
    return robot, task


def _profile() -> np.ndarray:
    """100 steps: 4 mm along gaze x, then along -y with a twist: runs into the joint limits."""
    profile = np.tile([4.0, 0, 0, 0, 0, 0], (100, 1))
    profile[50:] = [0, -4.0, 0, 0, 0, 0.01]
    return profile


def _logged_run(
    tmp_path: Path, files: tuple[Path, Path], change_weights: bool = True, diagnose: bool = False
) -> tuple[Path, Any]:
    """A 100-step run from outside the theta4 limit, weights changed at step 30; its log path.

    Diagnosis of infeasible steps (slow re-solves) only where asked for: it does not change dq.
    """
    robot, task = ccmc.load_robot(files[0]), ccmc.load_task(files[1])
    controller = ccmc.Controller(robot, task, diagnose_infeasible=diagnose)
    q0 = robot.home.copy()
    q0[robot.joint_index("theta4")] = 1.21  # limit 1.2
    path = tmp_path / "run.jsonl"
    with StepLog(path, controller) as log:

        def on_step(step: int, q_before: np.ndarray, command: np.ndarray, result: ccmc.StepResult) -> None:
            log.on_step(step, q_before, command, result)
            if change_weights and step == 30:  # between steps, as an operator would
                controller.set_weights("joints", [1.0] * 3 + [0.1] * 5)

        run = simulate(robot, task, command=_profile(), q0=q0, controller=controller, on_step=on_step)
    return path, run


def _lines(path: Path) -> list[dict]:
    """The header and step records of a log (without their prev / chain), not the closing record."""
    records = [json.loads(line) for line in path.read_text().splitlines()]
    end = records[-1]
    assert (end["closed"], end["steps"], end["prev"]) == (True, len(records) - 2, records[-2]["chain"])
    for r in records:
        del r["prev"], r["chain"]
    return records[:-1]


def _forge(path: Path, records: list[dict], key: bytes | None = None) -> Path:
    """Write ``records`` (a header and steps) as a log with its chain and closing record recomputed."""
    chain, prev, out = Chain(key), GENESIS, []
    for record in [*records, {"closed": True, "steps": len(records) - 1}]:
        line, prev = chain.seal(record, prev)
        out.append(line)
    path.write_text("".join(out))
    return path


def test_replay_of_a_100_step_run_reproduces_dq_exactly(tmp_path: Path, files: tuple[Path, Path]) -> None:
    path, run = _logged_run(tmp_path, files, diagnose=True)
    statuses = set(run.statuses)
    assert statuses & MOVING and statuses - MOVING, statuses  # the run exercises moving and holding
    header, *steps = _lines(path)
    assert len(steps) == 100 and header["backend"] == DEFAULT_BACKEND
    # the log holds dq exactly as the controller returned it
    logged_dq = np.array([decode(s["dq"]) for s in steps])
    assert logged_dq.tobytes() == run.dq.tobytes()
    report = replay(path)
    assert report.identical, report.summary()
    assert report.steps == 100 and report.bit_exact_steps == 100
    assert report.max_ddq == 0.0 and not report.differences and not report.notes
    assert report.complete and report.hash == "sha256" and len(report.chain) == 64
    assert "IDENTICAL" in report.summary() and "log complete and intact" in report.summary()


def test_replay_sets_the_logged_weights(tmp_path: Path, files: tuple[Path, Path]) -> None:
    """The mid-run weight change matters, and replay reproduces it from the log."""
    changed, run = _logged_run(tmp_path, files, change_weights=True)
    plain = tmp_path / "plain"
    plain.mkdir()
    _, run_plain = _logged_run(plain, files, change_weights=False)
    assert np.array_equal(run.dq[:30], run_plain.dq[:30])
    assert not np.array_equal(run.dq[30:], run_plain.dq[30:])
    steps = _lines(changed)[1:]
    assert steps[29]["weights"] != steps[30]["weights"]
    assert replay(changed).identical


def test_a_tampered_dq_is_reported(tmp_path: Path, files: tuple[Path, Path]) -> None:
    path, _ = _logged_run(tmp_path, files)
    header, *steps = _lines(path)
    k = next(i for i, s in enumerate(steps) if s["status"] == "ok" and i > 40)
    dq = decode(steps[k]["dq"])
    dq[0] = np.nextafter(dq[0], math.inf)  # one ulp
    steps[k]["dq"] = encode(dq)
    report = replay(_forge(tmp_path / "tampered.jsonl", [header, *steps]))
    assert not report.identical
    (diff,) = report.differences
    assert diff.step == k + 1 and diff.logged_status == diff.replayed_status == "ok"
    assert 0 < diff.max_ddq == report.max_ddq < 1e-12
    assert report.bit_exact_steps == 99
    assert "DIFFERENT: 1 steps differ" in report.summary()
    # one ulp is within a tolerance
    assert replay(tmp_path / "tampered.jsonl", tolerance=1e-9).identical


def test_a_tampered_status_or_input_is_reported(tmp_path: Path, files: tuple[Path, Path]) -> None:
    path, _ = _logged_run(tmp_path, files)
    header, *steps = _lines(path)
    k = next(i for i, s in enumerate(steps) if s["status"] not in MOVING)
    held = steps[k]["status"]
    steps[k]["status"] = "ok"
    steps[10]["q"][0] += 1e-3
    report = replay(_forge(tmp_path / "tampered.jsonl", [header, *steps]))
    assert [(d.step, d.logged_status, d.replayed_status) for d in report.status_mismatches] == [(k + 1, "ok", held)]
    assert [d.step for d in report.fingerprint_mismatches] == [11]  # the data the solver saw differ
    assert not report.identical


def test_a_changed_task_file_is_refused_or_noted_and_found(tmp_path: Path, files: tuple[Path, Path]) -> None:
    path, _ = _logged_run(tmp_path, files)
    task = files[1]
    # (a change of weights would not show: replay sets the logged weights)
    text = task.read_text()
    assert text.count("bound: 0.001\n") == 1
    task.write_text(text.replace("bound: 0.001\n", "bound: 0.002\n"))
    with pytest.raises(ccmc.InputError, match=r"task file .*translate-gaze.yaml changed since the run") as info:
        replay(path)
    assert f"give --task {task}" in str(info.value)
    report = replay(path, task_path=task)  # replay with the file as it is now
    assert any("given on the command line" in n and "SHA-256 differs" in n for n in report.notes)
    assert not report.identical and report.fingerprint_mismatches


def test_non_finite_and_wrong_inputs_are_logged_and_replayed(tmp_path: Path, files: tuple[Path, Path]) -> None:
    robot, task = ccmc.load_robot(files[0]), ccmc.load_task(files[1])
    controller = ccmc.Controller(robot, task)
    path = tmp_path / "faults.jsonl"
    inputs = [
        (robot.home, [1.0, 0, 0, 0, 0, 0]),
        (np.full(robot.n, np.nan), [1.0, 0, 0, 0, 0, 0]),
        (robot.home, [math.inf, 0, 0, 0, 0, 0]),
        (robot.home[:3], [1.0, 0, 0, 0, 0, 0]),
        ("not a vector", [1.0, 0, 0, 0, 0, 0]),
    ]
    with StepLog(path, controller) as log:
        for k, (q, command) in enumerate(inputs, start=1):
            log.record(k, q, command, controller.step(q, command))
    steps = _lines(path)[1:]
    assert [s["status"] for s in steps] == ["ok"] + ["invalid-input"] * 4
    assert steps[1]["q"][0] == "nan" and steps[2]["command"][0] == "inf"
    assert steps[4]["q"] == {"repr": "'not a vector'"}
    report = replay(path)
    assert report.identical and report.steps == 5


def test_encoding_is_lossless() -> None:
    values = [0.0, -0.0, 5e-324, 2.2250738585072014e-308, 1.7976931348623157e308, 0.1, 1 / 3, math.pi, -1e-300]
    values += [math.nan, math.inf, -math.inf]
    text = json.dumps(encode(values), allow_nan=False)
    back = decode(json.loads(text))
    assert struct.pack(f"<{len(values)}d", *values) == back.tobytes()
    with pytest.raises(ValueError, match="not a number"):
        decode(["1.0"])
    with pytest.raises(ValueError, match="not a number"):
        decode([True])


def test_fingerprint_follows_the_problem_data(files: tuple[Path, Path]) -> None:
    robot, task = ccmc.load_robot(files[0]), ccmc.load_task(files[1])
    a, b = ccmc.Controller(robot, task), ccmc.Controller(robot, task)
    command = [1.0, 0, 0, 0, 0, 0]
    a.step(robot.home, command)
    b.step(robot.home, command)
    assert fingerprint(a) == fingerprint(b)
    q = robot.home.copy()
    q[robot.joint_index("theta4")] = 1e-12
    b.step(q, command)
    assert fingerprint(a) != fingerprint(b)


def test_deadline_steps_are_not_compared(tmp_path: Path, files: tuple[Path, Path]) -> None:
    robot, task = ccmc.load_robot(files[0]), ccmc.load_task(files[1])
    controller = ccmc.Controller(robot, task, deadline=1e-12)  # every step is late
    path = tmp_path / "late.jsonl"
    with StepLog(path, controller) as log:
        simulate(robot, task, steps=5, controller=controller, on_step=log.on_step)
    assert {s["status"] for s in _lines(path)[1:]} == {"deadline"}
    report = replay(path)
    assert report.timing_steps == [1, 2, 3, 4, 5] and report.identical
    assert "not compared" in report.summary()


def test_malformed_logs_are_located_spec_errors(tmp_path: Path, files: tuple[Path, Path]) -> None:
    path, _ = _logged_run(tmp_path, files)
    header, *steps = _lines(path)
    with pytest.raises(SpecError, match="not a ccmc step log") as info:
        replay(_forge(tmp_path / "no-header.jsonl", steps))
    assert info.value.issues[0].line == 1
    del steps[2]["dq"]
    with pytest.raises(SpecError) as info:
        replay(_forge(tmp_path / "missing.jsonl", [header, *steps]))
    (issue,) = info.value.issues
    assert (issue.line, issue.field, issue.message) == (4, "dq", "missing")
    # a line that is not JSON, with a chain that matches it
    content = '{"step":1,,"prev":"' + _lines_chain(_forge(tmp_path / "ok.jsonl", [header]), 0) + '"}'
    bad = tmp_path / "garbage.jsonl"
    bad.write_text((tmp_path / "ok.jsonl").read_text().splitlines(keepends=True)[0] + _sealed(content))
    with pytest.raises(SpecError, match="not JSON: Expecting property name") as info:
        replay(bad)
    assert (info.value.issues[0].line, info.value.issues[0].column) == (2, 11)
    with pytest.raises(SpecError, match="cannot read the step log: not found"):
        read_log(tmp_path / "nowhere.jsonl")


def test_cli_replay_exit_codes(tmp_path: Path, files: tuple[Path, Path]) -> None:
    path, _ = _logged_run(tmp_path, files)
    result = runner.invoke(app, ["replay", str(path)])
    assert result.exit_code == 0, result.output
    assert "replayed 100 steps" in result.output and "IDENTICAL" in result.output
    header, *steps = _lines(path)
    steps[60]["dq"] = encode(decode(steps[60]["dq"]) + 1e-3)
    tampered = _forge(tmp_path / "tampered.jsonl", [header, *steps])
    result = runner.invoke(app, ["replay", str(tampered)])
    assert result.exit_code == EXIT_FAILED
    assert "step 61: " in result.output and "DIFFERENT" in result.output
    unsealed = tmp_path / "unsealed.jsonl"  # the same change without recomputing the chain
    lines = path.read_text().splitlines(keepends=True)
    lines[61] = lines[61].replace('"dq":[', '"dq":[1e-3,', 1)
    unsealed.write_text("".join(lines))
    result = runner.invoke(app, ["replay", str(unsealed)])
    assert result.exit_code == EXIT_FAILED and "unsealed.jsonl:62: line 62 was changed after it was written" in result.output
    result = runner.invoke(app, ["replay", str(tampered), "--backend", "nonsense"])
    assert result.exit_code == 1 and "backend 'nonsense' does not exist" in result.output
    result = runner.invoke(app, ["replay", str(tmp_path / "nowhere.jsonl")])
    assert result.exit_code == 2


def test_replay_with_another_backend_is_noted(tmp_path: Path, files: tuple[Path, Path]) -> None:
    path, _ = _logged_run(tmp_path, files)
    logged = _lines(path)[0]["backend"]
    other = "cvxpy" if logged != "cvxpy" else "clarabel"
    report = replay(path, backend=other, tolerance=1e-6)
    assert report.backend == other and report.steps == 100
    assert any(f"the log used {logged}" in n for n in report.notes)
    assert "bit-exactness not expected" in report.summary()
    # the problem data do not depend on the backend, only the solutions may
    assert not report.fingerprint_mismatches, report.summary()


def test_a_log_needs_a_ccmc_controller(tmp_path: Path, files: tuple[Path, Path]) -> None:
    from ccmc.baseline import PinvController

    robot, task = ccmc.load_robot(files[0]), ccmc.load_task(files[1])
    with pytest.raises(ccmc.InputError, match="needs a ccmc Controller"):
        StepLog(tmp_path / "x.jsonl", PinvController(robot, task))  # type: ignore[arg-type]


def test_cli_simulate_log_then_replay(tmp_path: Path, files: tuple[Path, Path]) -> None:
    robot, task = files
    log = tmp_path / "logs" / "run.jsonl"
    args = ["simulate", str(task), "--robot", str(robot), "--out", str(tmp_path / "run.csv"), "--steps", "100"]
    result = runner.invoke(app, [*args, "--command", "4,0,0,0,0,0", "--log", str(log), "--quiet"])
    assert result.exit_code == 0, result.output
    header, *steps = _lines(log)  # (checks the closing record)
    assert len(steps) == 100 and [s["step"] for s in steps] == list(range(1, 101))
    assert header["robot"]["path"] == str(robot.resolve()) and header["task"]["path"] == str(task.resolve())
    csv_rows = (tmp_path / "run.csv").read_text().splitlines()
    assert len(csv_rows) == 101  # the log and the CSV describe the same 100 steps
    result = runner.invoke(app, ["replay", str(log)])
    assert result.exit_code == 0 and "IDENTICAL" in result.output, result.output
    result = runner.invoke(app, [*args, "--controller", "pinv", "--log", str(tmp_path / "pinv.jsonl")])
    assert result.exit_code == 1 and "needs a ccmc Controller" in result.output


def _lines_chain(path: Path, index: int) -> str:
    """The chain hash of line ``index`` (0: the header) of a log."""
    return json.loads(path.read_text().splitlines()[index])["chain"]


def _sealed(content: str, key: bytes | None = None) -> str:
    """A line whose chain matches ``content`` (the text of a record without its chain), JSON or not."""
    return f'{content[:-1]},"chain":"{Chain(key).digest(content.encode())}"}}\n'


def test_a_format_1_log_is_refused_unless_unproven_is_allowed(tmp_path: Path, files: tuple[Path, Path]) -> None:
    path, _ = _logged_run(tmp_path, files)
    header, *steps = _lines(path)
    del header["hash"]
    header["format_version"] = 1
    old = tmp_path / "v1.jsonl"  # as format 1 wrote it: no chain, no closing record, backend per step
    records = [header] + [{**s, "backend": header["backend"], "ccmc": header["ccmc"]} for s in steps]
    old.write_text("".join(json.dumps(r) + "\n" for r in records))
    with pytest.raises(LogIntegrityError, match="format 1 has no hash chain, so its completeness and order cannot be"):
        replay(old)
    report = replay(old, allow_unproven=True)
    assert report.identical and report.steps == 100 and not report.complete
    assert "format 1: the log has no hash chain" in report.notes[0]
    assert report.summary().endswith("IDENTICAL (on the steps the log has; completeness not proven)")
    assert runner.invoke(app, ["replay", str(old)]).exit_code == EXIT_FAILED
    result = runner.invoke(app, ["replay", str(old), "--allow-unproven"])
    assert result.exit_code == 0 and "log NOT proven complete" in result.output, result.output


def test_a_keyed_log_needs_its_key(tmp_path: Path, files: tuple[Path, Path]) -> None:
    robot, task = ccmc.load_robot(files[0]), ccmc.load_task(files[1])
    controller = ccmc.Controller(robot, task)
    key = b"k" * 32
    path = tmp_path / "keyed.jsonl"
    with StepLog(path, controller, key=key) as log:
        simulate(robot, task, steps=5, controller=controller, on_step=log.on_step)
    report = replay(path, key=key)
    assert report.identical and report.complete and report.hash == "hmac-sha256"
    with pytest.raises(LogIntegrityError, match=r"keyed \(hmac-sha256\): give its key"):
        replay(path)
    with pytest.raises(LogIntegrityError, match="the key is not the log's, or the header was changed"):
        replay(path, key=b"x" * 32)
    # rewritten without the key, as plain sha256: found when the key is given
    header, *steps = _lines(path)
    steps[2]["dq"][0] = 0.5
    forged = _forge(tmp_path / "forged.jsonl", [{**header, "hash": "sha256"}, *steps])
    with pytest.raises(LogIntegrityError, match="a key was given but the log's chain is not keyed"):
        replay(forged, key=key)
    with pytest.raises(ccmc.InputError, match="at least 16 bytes"):
        StepLog(tmp_path / "short.jsonl", controller, key=b"short")
    key_file = tmp_path / "log.key"
    key_file.write_bytes(key + b"\n")
    assert runner.invoke(app, ["replay", str(path), "--key-file", str(key_file)]).exit_code == 0
    result = runner.invoke(app, ["replay", str(path)])
    assert result.exit_code == EXIT_FAILED and "give its key (--key-file)" in result.output
    result = runner.invoke(app, ["replay", str(path), "--key-file", "/dev/zero"])
    assert result.exit_code == 1 and "cannot read the key file /dev/zero: a character device" in result.output


def test_a_log_is_flushed_per_step_and_closed_with_its_count(tmp_path: Path, files: tuple[Path, Path]) -> None:
    """Each step is on disk when record returns; close() adds the closing record, once."""
    robot, task = ccmc.load_robot(files[0]), ccmc.load_task(files[1])
    controller = ccmc.Controller(robot, task)
    path = tmp_path / "open.jsonl"
    log = StepLog(path, controller)
    for k in range(1, 4):
        log.record(k, robot.home, [1.0, 0, 0, 0, 0, 0], controller.step(robot.home, [1.0, 0, 0, 0, 0, 0]))
        assert len(path.read_bytes().splitlines()) == k + 1 and path.read_bytes().endswith(b"\n")
    with pytest.raises(LogIntegrityError, match="no closing record after step 3"):
        replay(path)
    _, steps = read_log(path, allow_unproven=True)
    assert [s.step for s in steps] == [1, 2, 3] and steps.complete is False
    log.close()
    log.close()
    assert json.loads(path.read_text().splitlines()[-1])["steps"] == 3 and replay(path).identical
    with pytest.raises(ccmc.InputError, match="is closed"):
        log.record(4, robot.home, [1.0, 0, 0, 0, 0, 0], controller.step(robot.home, [1.0, 0, 0, 0, 0, 0]))


def test_step_numbers_go_up_by_one(tmp_path: Path, files: tuple[Path, Path]) -> None:
    robot, task = ccmc.load_robot(files[0]), ccmc.load_task(files[1])
    controller = ccmc.Controller(robot, task)
    result = controller.step(robot.home, [1.0, 0, 0, 0, 0, 0])
    with StepLog(tmp_path / "n.jsonl", controller) as log:
        log.record(np.int64(0), robot.home, [1.0, 0, 0, 0, 0, 0], result)
        for wrong in (2, 0, True, 1.0, -1, 2**60):
            with pytest.raises(ccmc.InputError, match="step number"):
                log.record(wrong, robot.home, [1.0, 0, 0, 0, 0, 0], result)
    header, *steps = _lines(tmp_path / "n.jsonl")
    steps.append({**steps[0], "step": 5})  # forged with the chain recomputed: still refused
    with pytest.raises(SpecError) as info:
        replay(_forge(tmp_path / "gap.jsonl", [header, *steps]))
    assert info.value.issues[0].field == "step" and "step 0 is followed by 5" in info.value.issues[0].message
