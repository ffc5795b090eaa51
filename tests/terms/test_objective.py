"""Frame and joint objectives (ccmc/terms/objective.py): ``||W (d^f x - target)||`` (eq. 6, 9, 13, 16, 18).

In the stacked problem an objective is ``||M dq + r||`` with ``M = W J_S`` and ``r = -W t``:
here J_S and t come from finite differences of FK (the carried target from its meaning, the
frame moving rigidly with the command frame), and W from the task text by eq. (21):
importance (H, M, L = 1, 0.5, 0.1, or numbers) times the dimensional scale (pi/180 on mm DOF
and prismatic joints, 1 on rad DOF, unless the entry gives ``scale``).
"""

from __future__ import annotations

import math

import fd
import numpy as np
import pytest
from shipped import KIND_ROBOTS, robot, task
from steps import FrameTerm, compile_text, random_dq, source, states, term_rows

from ccmc import compile_task
from ccmc.checker import residuals

S = math.pi / 180
CART = np.array([S, S, S, 1, 1, 1])
TASK = """
command: gaze
objectives:
  - {frame: gaze, weights: [H, H, H, L, L, H]}
  - {name: cam, frame: camera, target: carried, weights: [L, L, H, L, L, H]}
  - {name: steady, frame: tool, target: zero, weights: [0.3, 0.3, 0.3, 0.2, 0.2, 0.2], scale: 2.0}
  - {name: aim, frame: tool, target: [1, 2, 3, 0.1, 0.2, 0.3], weights: M, scale: [1, 2, 3, 4, 5, 6]}
  - {frame: joints, weights: L}
constraints:
  - {kind: joint-limits}
"""
TERMS = [
    FrameTerm("gaze", "gaze", None, "command"),  # the command frame's default target: the command
    FrameTerm("cam", "camera", None, "carried"),
    FrameTerm("steady", "tool", None, "zero"),
    FrameTerm("aim", "tool", None, [1, 2, 3, 0.1, 0.2, 0.3]),
    FrameTerm("joints", "joints", None, "zero"),
]


def weights(name: str, prismatic: np.ndarray) -> np.ndarray:
    """W's diagonal as the task text gives it (eq. 21: importance x scale)."""
    return {
        "gaze": np.array([1, 1, 1, 0.1, 0.1, 1]) * CART,
        "cam": np.array([0.1, 0.1, 1, 0.1, 0.1, 1]) * CART,
        "steady": np.array([0.3, 0.3, 0.3, 0.2, 0.2, 0.2]) * 2.0,
        "aim": 0.5 * np.arange(1.0, 7.0),
        "joints": 0.1 * np.where(prismatic, S, 1.0),
    }[name]


@pytest.mark.parametrize("robot_name", KIND_ROBOTS)
def test_rows_are_the_weighted_finite_differences_of_the_frame_error(robot_name: str) -> None:
    r = robot(robot_name)
    ctrl = compile_text(r, TASK)
    rng = np.random.default_rng(len(robot_name))
    for k, (q, cmd) in enumerate(states(r, seed=11 + len(robot_name))):
        dq = random_dq(r, rng)
        for term in TERMS:
            J, t = source(r, q, cmd, "gaze", term)
            w = weights(term.name, r.prismatic)
            got = term_rows(ctrl, term.name, q, cmd)
            where = f"{robot_name} state {k}: {term.name}"
            fd.assert_rows(got.B, w[:, None] * J, f"{where} M")
            fd.assert_rows(got.V[:, None], (-w * t)[:, None], f"{where} r")
            # the residual a step reports is eq. (16)'s norm at its dq
            expected = float(np.linalg.norm(w * (J @ dq - t)))
            assert residuals(got.problem, dq)[term.name] == pytest.approx(expected, rel=fd.RTOL, abs=fd.RTOL)


def test_default_weight_scales_follow_eq_21(plrcm) -> None:  # type: ignore[no-untyped-def]
    compiled = compile_task(plrcm, task("translate-gaze"))
    gaze, joints = compiled.objectives
    np.testing.assert_allclose(gaze.weights, [S, S, S, 0.1, 0.1, 1.0])
    np.testing.assert_allclose(joints.weights, 0.1 * np.array([S, S, S, 1, 1, S, 1, 1]))
