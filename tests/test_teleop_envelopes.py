"""Envelopes from the teleop stream: scene poses, margins and enable/disable, all or none.

The task is the shipped envelope-elbow on the Panda laparoscope (its box in scene frame
``patient``, the envelope named ``patient``), run on the simulated clock of tests/test_teleop.py.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from shipped import robot, task
from test_teleop import cycles, errors, run

import ccmc
from ccmc.teleop import parse_message, read_message
from ccmc.teleop.protocol import Protocol

DX = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0]
MOVED = [[1, 0, 0, 25.0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]


@pytest.fixture
def controller() -> ccmc.Controller:
    return ccmc.Controller(robot("panda-laparoscope"), task("envelope-elbow"))


def test_the_protocol_checks_names_and_values_before_anything_acts(controller: ccmc.Controller) -> None:
    p = Protocol.for_controller(controller)
    assert p.scene == frozenset({"patient"}) and p.envelopes == frozenset(controller.envelope_names)
    name = controller.envelope_names[0]
    ok = read_message({"scene": {"patient": MOVED}, "envelopes": {name: {"margin": 3, "enabled": False}}}, p)
    assert ok.message is not None and ok.message.state and not ok.message.motion
    np.testing.assert_array_equal(ok.message.scene["patient"], np.array(MOVED))  # type: ignore[index]
    bad = [
        ({"scene": {"table": MOVED}}, "scene frame 'table' does not exist"),
        ({"scene": {"patient": [[1, 0, 0]]}}, "must be a 4x4 pose"),
        ({"scene": {"patient": [[1, 0, 0, 1e400], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}}, "scene.patient[0][3]"),
        ({"scene": {}}, "names no scene frame"),
        ({"envelopes": {name: {"margin": -1}}}, "margin must be >= 0"),
        ({"envelopes": {name: {"margin": True}}}, "must be a number"),
        ({"envelopes": {name: {"enabled": 1}}}, "enabled must be true or false"),
        ({"envelopes": {name: {"margn": 1}}}, "did you mean 'margin'"),
        ({"envelopes": {name: {}}}, "must be an object of margin"),
        ({"envelopes": {"nope": {"margin": 1}}}, "envelope 'nope' does not exist"),
    ]
    for data, message in bad:
        parsed = read_message(json.dumps(data).replace("Infinity", "1e400"), p)
        assert parsed.message is None and message in (parsed.error or ""), (data, parsed.error)
    text = '{"scene": {"patient": ' + json.dumps(MOVED) + '}, "scene": {}}'
    assert "duplicate key 'scene'" in (read_message(text, p).error or "")
    with pytest.raises(ccmc.InputError):
        parse_message('{"envelopes": {"a": {"margin": 1, "margin": 2}}}')


def test_a_scene_pose_and_a_margin_change_from_the_stream(controller: ccmc.Controller) -> None:
    name = controller.envelope_names[0]
    term: object = controller.compiled.constraint(name)
    script = [(0.0, {"scene": {"patient": MOVED}, "envelopes": {name: {"margin": 4.0}}, "dx": DX})]
    records, _, _ = run(controller, script, end=0.0)
    assert errors(records) == []
    applied = [r for r in records if r["type"] == "envelopes"]
    assert applied and applied[0]["scene"] == ["patient"] and applied[0]["envelopes"] == [name]
    np.testing.assert_array_equal(controller.compiled.scene["patient"].pose, np.array(MOVED, dtype=float))
    assert term.margin == 4.0  # type: ignore[attr-defined]
    assert cycles(records)[0]["status"] in ("ok", "infeasible", "outside-limits")


def test_a_message_with_one_bad_change_changes_nothing_and_does_not_move(controller: ccmc.Controller) -> None:
    name = controller.envelope_names[0]
    term: object = controller.compiled.constraint(name)
    before_pose = controller.compiled.scene["patient"].pose.copy()
    before_margin = term.margin  # type: ignore[attr-defined]
    skew = [[1, 0.5, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]  # not a rotation
    script = [(0.0, {"scene": {"patient": MOVED}, "envelopes": {name: {"margin": 7.0, "pose": skew}}, "dx": DX})]
    records, _, _ = run(controller, script, end=0.0)
    assert len(errors(records)) == 1 and "not executed" in errors(records)[0], errors(records)
    np.testing.assert_array_equal(controller.compiled.scene["patient"].pose, before_pose)
    assert term.margin == before_margin  # type: ignore[attr-defined]
    assert all(not np.any(c["dq"]) for c in cycles(records))


def test_change_envelopes_is_all_or_nothing_from_python(controller: ccmc.Controller) -> None:
    name = controller.envelope_names[0]
    term: object = controller.compiled.constraint(name)
    with pytest.raises(ccmc.InputError):
        controller.change_envelopes({"patient": MOVED}, {name: {"margin": float("nan")}})
    assert not np.array_equal(controller.compiled.scene["patient"].pose, np.array(MOVED, dtype=float))
    with pytest.raises(ccmc.InputError, match="unknown change"):
        controller.change_envelopes(envelopes={name: {"radius": 1}})
    controller.change_envelopes(envelopes={name: {"enabled": False}})
    assert term.enabled is False  # type: ignore[attr-defined]
