"""``ccmc view LOG.jsonl`` and ``ccmc.view.scene_from_log``: the view of a step log (ccmc/view/log_file.py).

A step log holds each step's input joints, command, status, message and dq, and the scene
poses and envelopes in effect for it. Its view is checked against what made the log: the
same run's CSV view (``ccmc simulate --out --log``), a Python loop that moves the scene frame
and changes the envelope between steps, and a teleop session (TeleopLoop on the simulated
clock of tests/test_teleop.py) whose controller logs every step. A log that is not whole is
one located line and exit 3, as for ``ccmc replay``; a malformed one is exit 2.
"""

from __future__ import annotations

import base64
import json
import math
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from shipped import ROOT, robot, task
from test_steplog import _forge, _lines
from test_steplog_envelopes import MOVED, _run
from test_teleop import FakeClock, Scripted, cycles
from test_view_cli import ccmc, located, page_data

import ccmc as lib
from ccmc.cli.app import EXIT_FAILED, EXIT_OK, EXIT_SPEC, EXIT_USAGE
from ccmc.result import StepResult
from ccmc.steplog import LogIntegrityError, StepLog
from ccmc.teleop import LOOP_STATUSES, TeleopLoop
from ccmc.view import scene_from_log, write_scene
from ccmc.view.log_file import read_log_run

ELBOW = ("tasks/envelope-elbow.yaml", "robots/panda-laparoscope.yaml")
STEPS = 30


def decoded(text: str, dtype: str) -> np.ndarray:
    return np.frombuffer(base64.b64decode(text), dtype=dtype)


def region_poses(data: dict, index: int = 0) -> np.ndarray:
    """(states, 3, 4) poses of region ``index`` as the page has them."""
    poses = decoded(data["poses"], "<f4").reshape(data["states"], data["slots"], 3, 4)
    return poses[:, data["regions"][index]["slot"]]


@pytest.fixture(scope="module")
def simulated(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """envelope-elbow on the Panda (its box in scene frame 'patient'), by ``ccmc simulate --out --log``."""
    folder = tmp_path_factory.mktemp("logged")
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(ROOT)
        made = ccmc("simulate", *ELBOW[:1], "--robot", ELBOW[1], "--steps", STEPS, "--out", folder / "run.csv",
                    "--log", folder / "run.jsonl", "-q")  # fmt: skip
    assert made.code == EXIT_OK, made.stderr
    return folder


@pytest.fixture
def log_dir(simulated: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A copy of the logged run to view or tamper with; the current folder is the checkout."""
    for name in ("run.csv", "run.json", "run.jsonl"):
        shutil.copy(simulated / name, tmp_path / name)
    monkeypatch.chdir(ROOT)
    return tmp_path


def test_the_view_of_a_simulate_log_is_the_view_of_its_csv(log_dir: Path) -> None:
    run = ccmc("view", log_dir / "run.jsonl")
    page = log_dir / "run.html"
    assert run.code == EXIT_OK and run.stderr == "", run.stderr
    assert run.stdout.startswith(f"envelope-elbow on panda-laparoscope: {STEPS} steps (ok {STEPS}); wrote {page}")
    logged = page_data(page)
    assert ccmc("view", log_dir / "run.csv", "--out", log_dir / "csv.html").code == EXIT_OK
    csv = page_data(log_dir / "csv.html")
    # the same joints, frames and poses at every state (the log's q + dq are the CSV's joints, bit for bit)
    for key in ("q", "poses", "achieved", "status", "joints", "frames", "parts", "title", "states"):
        assert logged[key] == csv[key], key
    (region,) = logged["regions"]
    assert region["scene"] == "patient" and region["margins"] is None and region["enabled_states"] is None
    assert [e["clearance"] for e in logged["envelopes"]] == [e["clearance"] for e in csv["envelopes"]]
    info = dict(logged["info"])
    assert info["log"] == "run.jsonl" and info["log chain"] == "sha256: every line chained, closing record verified"
    assert info["task file"].endswith("tasks/envelope-elbow.yaml") and "log steps" not in info  # numbered from 1
    assert logged["notes"] == []


def test_content_not_the_suffix_tells_a_log(log_dir: Path) -> None:
    shutil.copy(log_dir / "run.jsonl", log_dir / "session.txt")
    assert ccmc("view", log_dir / "session.txt", "-q").code == EXIT_OK
    assert dict(page_data(log_dir / "session.html")["info"])["log"] == "session.txt"
    located(ccmc("view", log_dir / "run.csv", "--key-file", log_dir / "run.json"), EXIT_USAGE,
            r"error: --key-file is for a step log; .*run\.csv is a run's CSV")  # fmt: skip


def test_a_scene_pose_and_envelope_changes_between_steps_are_drawn_at_their_steps(tmp_path: Path) -> None:
    """The patient's box moves 40 mm in y before log step 20, the margin goes from 10 to 25 mm
    before step 10, the envelope is disabled before step 30 (tests/test_steplog_envelopes.py)."""
    path = tmp_path / "moved.jsonl"
    _run(path)  # log steps 0 to 39: the view's step k is log step k - 1
    scene = scene_from_log(path)
    assert scene.steps == 40 and scene.notes == []
    assert dict(scene.info.items())["log steps"] == "0 to 39 (the view's steps 1 to 40)"
    (region,) = scene.regions
    assert region.moves and region.scene == "patient"
    y = np.asarray(region.pose)[:, 1, 3]
    np.testing.assert_array_equal(y, [250.0] * 21 + [290.0] * 20)  # the box's centre; moved from view step 21
    assert region.margins is not None and region.enabled_states is not None
    np.testing.assert_array_equal(region.margins, [10.0] * 11 + [25.0] * 30)
    np.testing.assert_array_equal(region.enabled_states, [True] * 31 + [False] * 10)
    assert (region.margin, region.enabled) == (10.0, True)  # the start's
    # the clearances are the controller's with the scene as it was at each step (inf: disabled)
    (envelope,) = scene.envelopes
    ctrl = lib.Controller(robot("panda-laparoscope"), task("envelope-elbow"))
    expected = []
    for k, q in enumerate(scene.q):
        if k == 21:
            ctrl.set_scene_pose("patient", MOVED)
        expected.append(ctrl.clearances(q)[envelope.name] if k <= 30 else math.inf)
    np.testing.assert_array_equal(envelope.clearance, expected)
    unmoved = lib.Controller(robot("panda-laparoscope"), task("envelope-elbow")).clearances(scene.q[21])
    assert unmoved[envelope.name] != envelope.clearance[21]  # measured from the moved box
    # the page has the moved box at the right states, and the margins and on/off per state
    write_scene(scene, tmp_path / "moved.html")
    data = page_data(tmp_path / "moved.html")
    poses = region_poses(data)
    np.testing.assert_array_equal(poses[:21, 1, 3], 250.0)
    np.testing.assert_array_equal(poses[21:, 1, 3], 290.0)
    entry = data["regions"][0]
    np.testing.assert_array_equal(decoded(entry["margins"], "<f4"), region.margins)
    np.testing.assert_array_equal(decoded(entry["enabled_states"], "u1"), region.enabled_states)


TURN = [0.0, 0.0, 0.0, 0.01, 0.0, 0.0]


def log_turns(path: Path, ctrl: lib.Controller, steps: int, key: bytes | None = None) -> Path:
    """A step log of ``steps`` small turns of the view from the robot's home (incremental)."""
    q = ctrl.robot.home
    with StepLog(path, ctrl, key=key) as log:
        for k in range(1, steps + 1):
            result = ctrl.step(q, TURN)
            log.record(k, q, TURN, result)
            q = q + result.dq
    return path


class LoggedController(lib.Controller):
    """A controller that writes each of its steps to a step log: a teleop session's log."""

    log: StepLog | None = None

    def step(self, q: Any, command: Any) -> StepResult:
        result = super().step(q, command)
        if self.log is not None:
            self.log.record(self.log.steps, q, command, result)
        return result


def test_a_teleop_session_log_views_its_stepped_cycles(tmp_path: Path) -> None:
    """A session on the simulated clock: a dx, zero-velocity keep-alives (steps of no motion), a
    registration that moves the patient, a pause past the dead man (cycles that step nothing, so
    are not in the log), measured joints, a last dx. The view has one step per logged step."""
    r = robot("panda-laparoscope")
    ctrl = LoggedController(r, task("envelope-elbow"))
    measured = (r.home + 0.01).tolist()
    script = [
        (0.0, {"dx": TURN}),
        (0.01, {"v": [0.0] * 6}),
        (0.04, {"scene": {"patient": MOVED}, "v": [0.0] * 6}),
        (0.2, {"q": measured, "dx": TURN}),
    ]
    path = tmp_path / "session.jsonl"
    records: list[dict[str, Any]] = []
    clock = FakeClock()
    with StepLog(path, ctrl) as log:
        ctrl.log = log
        loop = TeleopLoop(ctrl, Scripted(clock, script, 0.25), records.append, clock=clock, sleep=clock.sleep,
                          rate_hz=100.0, timeout_s=0.055)  # fmt: skip
        loop.run()
        ctrl.log = None
    stepped = [c for c in cycles(records) if c["status"] not in LOOP_STATUSES]
    held = [c for c in cycles(records) if c["status"] in LOOP_STATUSES]
    assert held and {"dead-man", "stopped"} <= {c["status"] for c in held}
    scene = scene_from_log(path)
    assert scene.steps == len(stepped) + 1  # and the loop's discarded warm-up step, log step 0
    assert scene.status == ["ok"] * scene.steps
    # each stepped cycle's joints are the state after its step; a keep-alive (a zero command)
    # moves next to nothing (what is left of the port's error after the dx)
    np.testing.assert_allclose(scene.q[2:], [c["q"] for c in stepped], rtol=0, atol=1e-12)
    still = [k for k, c in enumerate(stepped, start=2) if c["source"] == "v"]
    assert len(still) >= 5 and all(np.abs(scene.q[k] - scene.q[k - 1]).max() < 1e-4 for k in still)
    assert any("steps start from other joints than the step before left them" in n for n in scene.notes)
    # the box moves from the first step after the registration arrived
    moved_at = next(k for k, c in enumerate(stepped, start=2) if c["t"] >= 0.04)
    y = np.asarray(scene.regions[0].pose)[:, 1, 3]
    assert set(y[:moved_at]) == {250.0} and set(y[moved_at:]) == {290.0}
    assert dict(scene.info.items())["log steps"].startswith("0 to ")


# -- logs that are not whole, or not well formed -------------------------------------------------


def no_view(folder: Path) -> None:
    assert not [p for p in folder.iterdir() if p.suffix == ".html" or ".tmp" in p.name]


def test_a_tampered_or_truncated_log_is_one_located_line_and_exit_3(log_dir: Path) -> None:
    log = log_dir / "run.jsonl"
    lines = log.read_text().splitlines(keepends=True)
    log.write_text("".join(lines).replace('"status":"ok"', '"status":"ok" ', 1))  # an edit on line 2
    located(ccmc("view", log), EXIT_FAILED,
            rf"error: {log}:2: line 2 was changed after it was written: its content does not match its chain")  # fmt: skip
    log.write_text("".join(lines[:5] + lines[6:]))  # step 5 deleted
    located(ccmc("view", log), EXIT_FAILED, rf"error: {log}:6: step 5 is missing before line 6: a line was deleted.*")
    log.write_text("".join(lines[:-1]))  # no closing record: truncated, or the run crashed
    located(ccmc("view", log), EXIT_FAILED, rf"error: {log}:{len(lines)}: incomplete log: no closing record .*")
    no_view(log_dir)
    with pytest.raises(LogIntegrityError, match="incomplete log"):
        scene_from_log(log)
    # viewed anyway when asked, and the page says so
    run = ccmc("view", log, "--allow-unproven", "-q")
    assert run.code == EXIT_OK and "warning: incomplete log: no closing record" in run.stderr
    info = dict(page_data(log_dir / "run.html")["info"])
    assert info["log chain"] == "sha256: NOT proven complete (no closing record; see the notes)"


def test_a_malformed_log_is_a_located_spec_error(log_dir: Path) -> None:
    log = log_dir / "run.jsonl"
    records = _lines(log)
    records[3]["envelopes"]["scene"] = {"table": np.eye(4).tolist()}  # its chain made good again
    located(ccmc("view", _forge(log, records)), EXIT_SPEC,
            rf"{log}:4:1: envelopes: scene frame 'table' does not exist; scene frames: patient")  # fmt: skip
    records = _lines(log_dir / "run.jsonl")
    records[0]["joints"][0] = "j1"
    located(ccmc("view", _forge(log, records)), EXIT_USAGE,
            r"error: the robot's joints \(q1, .*\) are not the log's \(j1, .*\); give the robot of the run with --robot")  # fmt: skip
    log.write_text("{not json\n")
    located(ccmc("view", log), EXIT_SPEC, rf"{log}:1:2: not a ccmc step log: .*")
    no_view(log_dir)


def test_the_files_a_log_names_are_checked_as_replay_checks_them(log_dir: Path, tmp_path: Path) -> None:
    task_copy = tmp_path / "elbow.yaml"
    shutil.copy(ROOT / ELBOW[0], task_copy)
    log = log_turns(tmp_path / "copy.jsonl", lib.Controller(robot("panda-laparoscope"), lib.load_task(task_copy)), 2)
    task_copy.write_text(task_copy.read_text().replace("margin: 10 mm", "margin: 12 mm"))
    located(ccmc("view", log), EXIT_USAGE, r"error: the task file .*elbow\.yaml changed since the run .*give --task .*")
    run = ccmc("view", log, "--task", task_copy, "-q")
    assert run.code == EXIT_OK
    assert "warning: task file given on the command line" in run.stderr and "SHA-256 differs" in run.stderr
    assert page_data(tmp_path / "copy.html")["regions"][0]["margin"] == 10.0  # as logged, not the file's 12


def test_a_keyed_log_needs_its_key(tmp_path: Path) -> None:
    key = b"k" * 32
    (tmp_path / "key").write_bytes(key + b"\n")
    ctrl = lib.Controller(robot("panda-laparoscope"), task("envelope-elbow"))
    log = log_turns(tmp_path / "keyed.jsonl", ctrl, 3, key=key)
    located(ccmc("view", log), EXIT_FAILED, r"error: .*keyed\.jsonl:1: the log's chain is keyed \(hmac-sha256\): give its key.*")  # fmt: skip
    run = ccmc("view", log, "--key-file", tmp_path / "key", "-q")
    assert run.code == EXIT_OK and run.stderr == ""
    assert dict(page_data(tmp_path / "keyed.html")["info"])["log chain"].startswith("hmac-sha256: every line")


def test_blocking_rows_come_from_the_logged_messages(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """pivot-gaze on the PLRCM is infeasible from step 71; simulate diagnoses the first step of
    the stretch, and the view shows those rows for the rest of it, as the CSV's view does."""
    monkeypatch.chdir(ROOT)
    made = ccmc("simulate", "tasks/pivot-gaze.yaml", "--robot", "robots/plrcm.yaml", "--steps", 75,
                "--out", tmp_path / "p.csv", "--log", tmp_path / "p.jsonl", "-q")  # fmt: skip
    assert made.code == EXIT_OK, made.stderr
    assert ccmc("view", tmp_path / "p.jsonl", "-q").code == EXIT_OK
    assert ccmc("view", tmp_path / "p.csv", "--out", tmp_path / "c.html", "-q").code == EXIT_OK
    logged, csv = page_data(tmp_path / "p.html"), page_data(tmp_path / "c.html")
    assert any(row.startswith("joint-limits d3 lower: needs") for row in logged["blocking"][70])
    for key in ("status", "blocking", "blocking_step", "q"):
        assert logged[key] == csv[key], key
    # every step's own message (the CSV's view has those of the steps it solves again only)
    assert logged["message"][70:] == ["no motion meets every hard constraint"] * 5 and csv["message"][71] == ""


def test_too_many_steps_is_a_located_error(log_dir: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("ccmc.view.log_file.MAX_VIEW_STEPS", 10)
    located(ccmc("view", log_dir / "run.jsonl"), EXIT_SPEC,
            r".*run\.jsonl:12:1: the log has more than 10 steps \(ccmc\.limits\.MAX_VIEW_STEPS\): too many to view")  # fmt: skip
    no_view(log_dir)


def test_read_log_run_names_what_it_read(log_dir: Path) -> None:
    run = read_log_run(log_dir / "run.jsonl")
    assert run.complete and len(run.steps) == STEPS and run.header.joints == tuple(run.robot.joint_names)
    assert run.task_file == (ROOT / ELBOW[0]).resolve() and run.robot_file == (ROOT / ELBOW[1]).resolve()
    first = json.loads((log_dir / "run.jsonl").read_text().splitlines()[1])
    np.testing.assert_array_equal(run.steps[0].q, first["q"])


def test_a_region_s_margin_and_on_off_per_state_are_checked() -> None:
    from ccmc.errors import InputError
    from ccmc.view import Region
    from ccmc.view.regions import check_regions

    region = Region("r", "sphere", "out", np.eye(4), size=(5.0,), margins=[1.0, 2.0, 2.0],
                    enabled_states=np.array([True, True, False]))  # fmt: skip
    assert (region.margin, region.enabled) == (1.0, True)  # the start's
    assert [region.margin_at(k) for k in range(3)] == [1.0, 2.0, 2.0] and region.enabled_at(2) is False
    assert check_regions([region], 3) == [region]
    with pytest.raises(InputError, match=r"region 'r' has 3 margins; a region that changes needs one per drawn state \(4"):
        check_regions([region], 4)
    with pytest.raises(InputError, match="margins must be one margin >= 0 mm per drawn state"):
        Region("r", "sphere", "out", np.eye(4), size=(5.0,), margins=[1.0, -1.0])
    with pytest.raises(InputError, match="enabled_states must be one true or false per drawn state"):
        Region("r", "sphere", "out", np.eye(4), size=(5.0,), enabled_states=[1, 0])
