"""The pseudoinverse baseline of eq. (1): exact linearized tracking, null-space centring, no checks."""

from __future__ import annotations

import numpy as np
import pytest
from shipped import task

from ccmc import InputError, Robot
from ccmc.baseline import PinvController


@pytest.fixture(scope="module")
def translate():
    return task("translate-gaze")


def test_redundant_robot_tracks_the_linearized_command_exactly(plrcm: Robot, translate) -> None:
    c = PinvController(plrcm, translate)
    rng = np.random.default_rng(1)
    q = rng.uniform(0.3 * plrcm.lower, 0.3 * plrcm.upper)
    cmd = np.array([1.0, -0.5, 0.2, 0.01, 0.0, -0.02])
    res = c.step(q, cmd)
    assert res.status == "ok"
    J = plrcm.jacobian(q, "gaze")
    assert np.allclose(J @ res.dq, cmd, atol=1e-9)
    assert np.allclose(res.achieved, J @ res.dq)


def test_null_space_term_is_the_joint_centring_gradient(plrcm: Robot, translate) -> None:
    rng = np.random.default_rng(2)
    q = rng.uniform(0.5 * plrcm.lower, 0.5 * plrcm.upper)
    cmd = np.array([0.5, 0, 0, 0, 0, 0])
    J = plrcm.jacobian(q, "gaze")
    Jp = np.linalg.pinv(J)
    gain = 0.05
    dq = PinvController(plrcm, translate, gain=gain).step(q, cmd).dq
    z = -gain * (q - 0.5 * (plrcm.lower + plrcm.upper))
    assert np.allclose(dq, Jp @ cmd + (np.eye(8) - Jp @ J) @ z, atol=1e-10)
    # the null-space part moves the joints towards mid-range without moving the gaze frame
    plain = PinvController(plrcm, translate, gain=0.0).step(q, cmd).dq
    extra = dq - plain
    assert np.allclose(J @ extra, 0, atol=1e-9)
    assert float(extra @ z) > 0


def test_locked_joints_are_not_used_and_deficient_is_least_squares(distal: Robot) -> None:
    pivot = task("pivot-gaze")
    q = np.zeros(8)
    cmd = np.array([0, 0, 0, 0.01, 0, 0])
    res = PinvController(distal, pivot, gain=0.0).step(q, cmd)
    assert np.all(res.dq[:3] == 0)  # d1-d3 are locked
    J = distal.jacobian(q, "gaze")[:, 3:]
    expected = np.linalg.lstsq(J, cmd, rcond=None)[0]
    assert np.allclose(res.dq[3:], expected, atol=1e-10)


def test_it_checks_no_constraint(plrcm: Robot, translate) -> None:
    """At d3's lower limit, a command needing -d3 motion moves d3 past it: status still ok."""
    c = PinvController(plrcm, translate, gain=0.0)
    q = np.zeros(8)
    q[2] = plrcm.lower[2]
    T = plrcm.fk(q, "gaze")
    down = T[:3, :3].T @ np.array([0.0, 0.0, -1.0])  # base -z in gaze axes
    res = c.step(q, np.concatenate([down, np.zeros(3)]))
    assert res.ok
    assert q[2] + res.dq[2] < plrcm.lower[2] - 0.1
    assert not plrcm.within_limits(q + res.dq)


def test_bad_input_does_not_move(plrcm: Robot, translate) -> None:
    c = PinvController(plrcm, translate)
    for q, cmd in ((np.zeros(7), np.zeros(6)), (np.zeros(8), [1, 2]), (np.zeros(8), [np.nan] * 6)):
        res = c.step(q, cmd)
        assert res.status == "invalid-input" and not res.moved
        assert np.all(res.dq == 0)
    with pytest.raises(InputError, match="gain must be a finite number >= 0"):
        PinvController(plrcm, translate, gain=-1.0)
