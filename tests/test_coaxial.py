"""Section VI's coaxial joints: with a 0-degree laparoscope theta7 and theta8 share one axis.

The paper: rotate-view then "divides the effort of rotating the view approximately equally
between the two joint axes. However, if either of the two axes reaches a joint limit, the
controller compensates by assigning the entire displacement to the remaining axis".
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
import shipped
from shipped import ROOT

from ccmc import Controller, Robot, load_robot
from ccmc.kinematics.transforms import pose_displacement

ROTATE = 0.01  # rad per step about gaze z (tasks/rotate-view.yaml)

SPLIT_RATIO = 0.99
"""Per step, min(|dtheta7|, |dtheta8|) / max(...) >= this (measured 1.0000 to 4 digits)."""


def robot_file(tmp_path: Path, name: str, body: str) -> Robot:
    path = tmp_path / f"{name}.yaml"
    for base in ("plrcm.yaml", "plrcm-0deg.yaml"):  # extend names a file in the same folder
        shutil.copy(ROOT / "robots" / base, tmp_path)
    path.write_text(f"extend: plrcm-0deg.yaml\nname: {name}\n{body}")
    return load_robot(path)


@pytest.fixture(params=["8-axis", "5-axis"])
def zero_deg(request: pytest.FixtureRequest, tmp_path: Path) -> Robot:
    """plrcm-0deg (task-redundant), and with its base axes locked as plrcm-distal (task-deficient)."""
    if request.param == "8-axis":
        return shipped.robot("plrcm-0deg")
    return robot_file(tmp_path, "plrcm-0deg-distal", "lock: {d1: 0.0001, d2: 0.0001, d3: 0.0001}\n")


def rotate_view(robot: Robot, steps: int = 100) -> tuple[np.ndarray, np.ndarray]:
    """(dq per step, actual gaze rotation about its z per step from FK) for rotate-view from home."""
    controller = Controller(robot, shipped.task("rotate-view"))
    q = robot.home.copy()
    dqs, turns = [], []
    for _ in range(steps):
        result = controller.step(q, [0, 0, 0, 0, 0, ROTATE])
        assert result.ok, result.message
        before = robot.fk(q, "gaze")
        q = q + result.dq
        dqs.append(result.dq)
        turns.append(pose_displacement(before, robot.fk(q, "gaze"))[5])
    return np.array(dqs), np.array(turns)


def test_axes_are_coaxial(zero_deg: Robot) -> None:
    J = zero_deg.jacobian(zero_deg.home, "gaze")
    i7, i8 = zero_deg.joint_index("theta7"), zero_deg.joint_index("theta8")
    np.testing.assert_allclose(J[:, i7], -J[:, i8], atol=1e-9)  # one axis, opposite senses


def test_rotation_split_equally(zero_deg: Robot) -> None:
    dq, turns = rotate_view(zero_deg)
    d7, d8 = dq[:, zero_deg.joint_index("theta7")], dq[:, zero_deg.joint_index("theta8")]
    ratio = np.minimum(abs(d7), abs(d8)) / np.maximum(abs(d7), abs(d8))
    assert ratio.min() >= SPLIT_RATIO
    assert np.all(np.sign(d7) == -np.sign(d8))
    assert np.all(abs(d7) > 0.4 * ROTATE)  # each takes about half of the roll
    # 8 axes: Table I's bound 0.001 |dx_d| (plus FK); 5 axes: no accuracy constraint, the weighted
    # trade-off leaves the roll 0.5% short (measured), so 1%
    rtol = 2e-3 if zero_deg.redundant else 1e-2
    np.testing.assert_allclose(turns, ROTATE, rtol=rtol)


@pytest.mark.parametrize("narrowed, other", [("theta8", "theta7"), ("theta7", "theta8")])
def test_other_axis_takes_over_at_a_limit(narrowed: str, other: str, tmp_path: Path) -> None:
    robot = robot_file(tmp_path, f"narrow-{narrowed}", f"joints:\n  {narrowed}: {{lower: -0.2, upper: 0.2}}\n")
    dq, turns = rotate_view(robot)
    i, j = robot.joint_index(narrowed), robot.joint_index(other)
    q_narrowed = np.cumsum(dq[:, i])
    at_limit = np.flatnonzero(np.isclose(abs(q_narrowed), 0.2, atol=1e-9))
    assert at_limit.size and 30 <= at_limit[0] <= 45  # half of 0.01 rad a step reaches 0.2 rad at ~step 40
    after = slice(int(at_limit[0]) + 1, None)
    assert np.abs(dq[after, i]).max() < 1e-9  # held at its limit ...
    np.testing.assert_allclose(abs(dq[after, j]), ROTATE, rtol=2e-3)  # ... the other takes the whole roll
    np.testing.assert_allclose(turns, ROTATE, rtol=2e-3)  # and the view rotation is still tracked
