"""Step logs of runs whose envelopes change between steps: replay sets each step's envelopes back.

A step record of a task with envelopes or scene frames carries the scene poses and each
envelope's margin, on/off and pose in effect (``Controller.envelope_state``); ``replay`` applies
them before re-running the step, so a run with run-time changes replays identical, and a log
without them does not.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from shipped import robot, task

import ccmc
from ccmc.errors import SpecError
from ccmc.steplog import StepLog, replay

MOVED = [[1.0, 0, 0, 0], [0, 1, 0, 40.0], [0, 0, 1, 0], [0, 0, 0, 1]]


def _run(path: Path, steps: int = 40) -> None:
    r = robot("panda-laparoscope")
    ctrl = ccmc.Controller(r, task("envelope-elbow"))
    name = ctrl.envelope_names[0]
    q = r.home.copy()
    protocol = ctrl.task.spec.protocol
    assert protocol is not None
    with StepLog(path, ctrl) as log:
        for k in range(steps):
            if k == 10:
                ctrl.set_envelope(name, margin=25.0)
            if k == 20:
                ctrl.set_scene_pose("patient", MOVED)
            if k == 30:
                ctrl.set_envelope(name, enabled=False)
            result = ctrl.step(q, protocol.command)
            log.record(k, q, protocol.command, result)
            q = q + result.dq


def test_a_run_with_run_time_envelope_changes_replays_identical(tmp_path: Path) -> None:
    path = tmp_path / "run.jsonl"
    _run(path)
    records = [json.loads(line) for line in path.read_text().splitlines()][1:-1]
    margins = [next(iter(r["envelopes"]["envelopes"].values()))["margin"] for r in records]
    assert margins[9] == 10.0 and margins[10] == 25.0
    assert records[20]["envelopes"]["scene"]["patient"] == MOVED
    report = replay(path)
    assert report.identical and report.steps == 40, report


def test_a_log_without_the_envelopes_does_not_replay_identical(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(ccmc.Controller, "envelope_state", lambda self: {})
    path = tmp_path / "run.jsonl"
    _run(path)
    monkeypatch.undo()
    assert not replay(path).identical


@pytest.mark.parametrize(
    ("state", "message"),
    [
        ({"envelopes": {"patient": {"margin": -1, "enabled": True, "pose": np.eye(4).tolist()}}}, "margin: must be"),
        ({"envelopes": {"patient": {"margin": 1, "enabled": 1, "pose": np.eye(4).tolist()}}}, "must be true or false"),
        ({"scene": {"patient": [[1, 0, 0]]}}, "must be a 4x4 pose"),
        ({"scene": {"nowhere": np.eye(4).tolist()}}, "scene frame 'nowhere' does not exist"),
        ({"scene": {"patient": [[1, 0.5, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}}, "envelopes"),
        ({"regions": {}}, "unknown field"),
    ],
)
def test_bad_envelope_records_are_located_errors(tmp_path: Path, state: dict, message: str) -> None:
    """Edited lines (their chain made good again, as someone who knows the format could) are
    refused with the line and field named, never applied."""
    from test_steplog import _forge, _lines

    path = tmp_path / "run.jsonl"
    _run(path, steps=3)
    records = _lines(path)
    records[2]["envelopes"] = state
    _forge(path, records)
    with pytest.raises(SpecError) as info:
        replay(path)
    assert f"{path}:3:" in str(info.value) and message in str(info.value), str(info.value)
