"""The linear constraint (ccmc/terms/linear.py): ``H e[dofs] >= h`` (eq. 5, 7, 17).

``e = d^f x - target``; the rows a solver gets are ``-H J_S dq <= -H t - h``. The envelope
below is eq. (8)'s ``H_e = [I; -I]``, ``h_e = [lower; -upper]`` on the tool's translation. J_S
and t come from finite differences of FK here; the FK check of the actual motion from the
frame's pose after q + dq.
"""

from __future__ import annotations

import fd
import numpy as np
import pytest
from shipped import KIND_ROBOTS, robot
from steps import FrameTerm, actual_error, actual_violations, compile_text, random_dq, source, states, term_rows

TASK = """
command: gaze
objectives:
  - {frame: joints, weights: L}
constraints:
  - {kind: linear, name: wedge, frame: gaze, dofs: [x, y], H: [[1, 1], [1, -1], [-1, 0]], h: [-0.5, -0.5, -0.3]}
  - kind: linear
    name: envelope
    frame: tool
    target: carried
    dofs: [x, y, z]
    H: [[1, 0, 0], [0, 1, 0], [0, 0, 1], [-1, 0, 0], [0, -1, 0], [0, 0, -1]]
    h: [-0.4, -0.3, -0.2, -0.4, -0.3, -0.2]
  - {kind: linear, name: spin, frame: camera, target: [0, 0, 0, 0, 0, 0.002], dofs: [rz], H: [[2]], h: [0.001]}
"""
TERMS = {  # the term as the text defines it, with its H and h
    "wedge": (FrameTerm("wedge", "gaze", (0, 1), "command"), [[1, 1], [1, -1], [-1, 0]], [-0.5, -0.5, -0.3]),
    "envelope": (
        FrameTerm("envelope", "tool", (0, 1, 2), "carried"),
        np.vstack((np.eye(3), -np.eye(3))),  # eq. (8)
        np.concatenate(([-0.4, -0.3, -0.2], -np.array([0.4, 0.3, 0.2]))),  # [lower; -upper]
    ),
    "spin": (FrameTerm("spin", "camera", (5,), [0, 0, 0, 0, 0, 0.002]), [[2.0]], [0.001]),
}


@pytest.mark.parametrize("robot_name", KIND_ROBOTS)
def test_rows_are_minus_h_on_the_finite_differences_of_the_frame_error(robot_name: str) -> None:
    r = robot(robot_name)
    ctrl = compile_text(r, TASK)
    for k, (q, cmd) in enumerate(states(r, seed=41 + len(robot_name))):
        for name, (term, H, h) in TERMS.items():
            J, t = source(r, q, cmd, "gaze", term)
            H, h = np.asarray(H, dtype=float), np.asarray(h, dtype=float)
            got = term_rows(ctrl, name, q, cmd)
            where = f"{robot_name} state {k}: {name}"
            fd.assert_rows(got.B, -H @ J, f"{where} rows")
            fd.assert_rows(got.V[:, None], (-H @ t - h)[:, None], f"{where} right-hand side")


@pytest.mark.parametrize("compiled_loops", [True, False])
@pytest.mark.parametrize("robot_name", KIND_ROBOTS)
def test_actual_violation_is_the_largest_shortfall_of_h_e_after_the_motion_by_fk(
    robot_name: str, compiled_loops: bool
) -> None:
    r = robot(robot_name)
    ctrl = compile_text(r, TASK, compiled_loops=compiled_loops)
    rng = np.random.default_rng(47 + len(robot_name))
    largest = dict.fromkeys(TERMS, 0.0)
    for q, cmd in states(r, seed=43 + len(robot_name)):
        for scale in (0.0, 0.3, 1.0):
            found, dq = actual_violations(ctrl, q, cmd, random_dq(r, rng, scale))
            for name, (term, H, h) in TERMS.items():
                e = actual_error(r, q, dq, cmd, "gaze", term)
                excess = max(0.0, float((np.asarray(h) - np.asarray(H) @ e).max()))
                assert found[name] == pytest.approx(excess, rel=fd.RTOL, abs=fd.RTOL), (name, q, dq)
                largest[name] = max(largest[name], excess)
    assert all(v > 1e-3 for v in largest.values()), largest
