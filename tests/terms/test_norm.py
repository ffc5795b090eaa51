"""The norm constraint (ccmc/terms/norm.py): ``||e[dofs]||_2 <= eps`` (eq. 3), an exact cone.

``e = d^f x - target`` over the chosen DOF; the cone's rows are ``||J_S dq - t|| <= eps``, with
eps a constant or ``relative * |dx_d|`` of the DOF's kind. J_S and t come from finite
differences of FK here; the FK check of the actual motion from the frame's pose after q + dq.
"""

from __future__ import annotations

import fd
import numpy as np
import pytest
from shipped import KIND_ROBOTS, robot
from steps import FrameTerm, actual_error, actual_violations, compile_text, random_dq, source, states, term_rows

from ccmc import Robot

TASK = """
command: gaze
objectives:
  - {{frame: joints, weights: L}}
constraints:
  - {{kind: norm, name: beam, frame: gaze, dofs: [x, y], bound: 0.05}}
  - {{kind: norm, name: tilt, frame: tool, target: carried, dofs: [rx, ry], bound: {{relative: 0.5}}}}
  - {{kind: norm, name: tip, frame: camera, target: [0.1, 0.2, 0.3, 0, 0, 0], dofs: [x, y, z], bound: {{relative: 0.2}}}}
  - {{kind: norm, name: wrist, frame: joints, dofs: [{revolute}], bound: 0.004}}
"""


def terms(r: Robot) -> list[FrameTerm]:
    return [
        FrameTerm("beam", "gaze", (0, 1), "command"),
        FrameTerm("tilt", "tool", (3, 4), "carried"),
        FrameTerm("tip", "camera", (0, 1, 2), [0.1, 0.2, 0.3, 0, 0, 0]),
        FrameTerm("wrist", "joints", tuple(np.flatnonzero(~r.prismatic)), "zero"),
    ]


def task_text(r: Robot) -> str:
    """The task on ``r``: the joint-space cone on its revolute joints (one unit per cone)."""
    return TASK.format(revolute=", ".join(np.array(r.joint_names)[~r.prismatic]))


def eps(name: str, cmd: np.ndarray) -> float:
    """The bound as the task text gives it."""
    return {
        "beam": 0.05,
        "tilt": 0.5 * float(np.linalg.norm(cmd[3:])),  # relative, of rotation (rx, ry)
        "tip": 0.2 * float(np.linalg.norm(cmd[:3])),  # relative, of translation (x, y, z)
        "wrist": 0.004,
    }[name]


@pytest.mark.parametrize("robot_name", KIND_ROBOTS)
def test_cone_rows_are_the_finite_differences_of_the_frame_error(robot_name: str) -> None:
    r = robot(robot_name)
    ctrl = compile_text(r, task_text(r))
    for k, (q, cmd) in enumerate(states(r, seed=21 + len(robot_name))):
        for term in terms(r):
            J, t = source(r, q, cmd, "gaze", term)
            got = term_rows(ctrl, term.name, q, cmd)
            where = f"{robot_name} state {k}: {term.name}"
            assert got.rows.stack == "cone"
            fd.assert_rows(got.B, J, f"{where} J")
            fd.assert_rows(got.V[:, None], t[:, None], f"{where} t")
            assert got.eps == pytest.approx(eps(term.name, cmd), rel=1e-12, abs=1e-15), where


@pytest.mark.parametrize("compiled_loops", [True, False])
@pytest.mark.parametrize("robot_name", KIND_ROBOTS)
def test_actual_violation_is_the_norm_of_the_error_after_the_motion_by_fk(
    robot_name: str, compiled_loops: bool
) -> None:
    """The FK check of each cone on a frame is ``max(0, ||e|| - eps)`` with e from the frame's
    pose after q + dq; a joint-space cone is linear (its rows decide: the FK check says 0)."""
    r = robot(robot_name)
    ctrl = compile_text(r, task_text(r), compiled_loops=compiled_loops)
    rng = np.random.default_rng(27 + len(robot_name))
    largest = {t.name: 0.0 for t in terms(r)}
    for q, cmd in states(r, seed=23 + len(robot_name)):
        for scale in (0.0, 0.3, 1.0):
            found, dq = actual_violations(ctrl, q, cmd, random_dq(r, rng, scale))
            for term in terms(r):
                if term.frame == "joints":  # linear rows: the linear check decides, the FK check reports 0
                    assert found[term.name] == 0.0
                    continue
                error = actual_error(r, q, dq, cmd, "gaze", term)
                excess = max(0.0, float(np.linalg.norm(error)) - eps(term.name, cmd))
                assert found[term.name] == pytest.approx(excess, rel=fd.RTOL, abs=fd.RTOL), (term.name, q, dq)
                largest[term.name] = max(largest[term.name], excess)
    assert all(v > 1e-3 for name, v in largest.items() if name != "wrist"), largest
