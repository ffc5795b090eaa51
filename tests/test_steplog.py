"""Step logs (ccmc.steplog) and ``ccmc replay``: lossless logging, bit-exact replay, tampering found."""

from __future__ import annotations

import json
import math
import shutil
import struct
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from typer.testing import CliRunner

import ccmc
from ccmc import MOVING, SpecError
from ccmc.backends import DEFAULT_BACKEND
from ccmc.cli.main import app
from ccmc.simulate import simulate
from ccmc.steplog import StepLog, decode, encode, fingerprint, read_log, replay

ROOT = Path(__file__).resolve().parent.parent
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
    return [json.loads(line) for line in path.read_text().splitlines()]


def _write(path: Path, records: list[dict]) -> Path:
    path.write_text("".join(json.dumps(r) + "\n" for r in records))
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
    assert "IDENTICAL" in report.summary()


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
    report = replay(_write(tmp_path / "tampered.jsonl", [header, *steps]))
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
    report = replay(_write(tmp_path / "tampered.jsonl", [header, *steps]))
    assert [(d.step, d.logged_status, d.replayed_status) for d in report.status_mismatches] == [(k + 1, "ok", held)]
    assert [d.step for d in report.fingerprint_mismatches] == [11]  # the data the solver saw differ
    assert not report.identical


def test_a_changed_task_file_is_noted_and_found(tmp_path: Path, files: tuple[Path, Path]) -> None:
    path, _ = _logged_run(tmp_path, files)
    task = files[1]
    # (a change of weights would not show: replay sets the logged weights)
    text = task.read_text()
    assert text.count("bound: 0.001\n") == 1
    task.write_text(text.replace("bound: 0.001\n", "bound: 0.002\n"))
    report = replay(path)
    assert any("changed since the run" in n and "translate-gaze.yaml" in n for n in report.notes)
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
        replay(_write(tmp_path / "no-header.jsonl", steps))
    assert info.value.issues[0].line == 1
    del steps[2]["dq"]
    with pytest.raises(SpecError) as info:
        replay(_write(tmp_path / "missing.jsonl", [header, *steps]))
    (issue,) = info.value.issues
    assert (issue.line, issue.field) == (4, "dq")
    bad = tmp_path / "garbage.jsonl"
    bad.write_text(json.dumps(header) + "\n{not json\n")
    with pytest.raises(SpecError, match="not a JSON line"):
        replay(bad)
    with pytest.raises(SpecError, match="cannot read"):
        read_log(tmp_path / "nowhere.jsonl")


def test_cli_replay_exit_codes(tmp_path: Path, files: tuple[Path, Path]) -> None:
    path, _ = _logged_run(tmp_path, files)
    result = runner.invoke(app, ["replay", str(path)])
    assert result.exit_code == 0, result.output
    assert "replayed 100 steps" in result.output and "IDENTICAL" in result.output
    header, *steps = _lines(path)
    steps[60]["dq"] = encode(decode(steps[60]["dq"]) + 1e-3)
    tampered = _write(tmp_path / "tampered.jsonl", [header, *steps])
    result = runner.invoke(app, ["replay", str(tampered)])
    assert result.exit_code == 1
    assert "step 61: " in result.output and "DIFFERENT" in result.output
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
    header, *steps = _lines(log)
    assert len(steps) == 100 and [s["step"] for s in steps] == list(range(1, 101))
    assert header["robot"]["path"] == str(robot.resolve()) and header["task"]["path"] == str(task.resolve())
    csv_rows = (tmp_path / "run.csv").read_text().splitlines()
    assert len(csv_rows) == 101  # the log and the CSV describe the same 100 steps
    result = runner.invoke(app, ["replay", str(log)])
    assert result.exit_code == 0 and "IDENTICAL" in result.output, result.output
    result = runner.invoke(app, [*args, "--controller", "pinv", "--log", str(tmp_path / "pinv.jsonl")])
    assert result.exit_code == 1 and "needs a ccmc Controller" in result.output
