"""The polygon constraint (ccmc/terms/polygon.py): eq. (4)'s n half-planes around a 2-D norm bound.

``[cos t_k, sin t_k] . (d^f x - target)[dofs] <= eps'``, ``t_k = 2 pi k / n`` (k = 1..n), with
``eps' = eps`` for ``fit: outer`` (eq. 4 as printed, around the circle) and
``eps cos(pi / n)`` for ``fit: inner`` (inside it). J_S and t come from finite differences of
FK here; the FK check of the actual motion from the frame's pose after q + dq.
"""

from __future__ import annotations

import math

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
  - {kind: polygon, name: beam, frame: gaze, dofs: [x, y], bound: 0.05}
  - {kind: polygon, name: tilt, frame: tool, target: carried, dofs: [rx, ry], bound: {relative: 0.5}, sides: 5, fit: inner}
  - {kind: polygon, name: plate, frame: camera, target: [0.1, 0.2, 0.3, 0, 0, 0], dofs: [x, z], bound: 0.1, sides: 16, fit: inner}
"""
TERMS = [
    FrameTerm("beam", "gaze", (0, 1), "command"),
    FrameTerm("tilt", "tool", (3, 4), "carried"),
    FrameTerm("plate", "camera", (0, 2), [0.1, 0.2, 0.3, 0, 0, 0]),
]


def sides_and_bound(name: str, cmd: np.ndarray) -> tuple[np.ndarray, float]:
    """(the n outward directions of eq. 4, eps') as the task text gives them."""
    n, eps, inner = {
        "beam": (8, 0.05, False),  # the defaults: 8 sides, outer
        "tilt": (5, 0.5 * float(np.linalg.norm(cmd[3:])), True),
        "plate": (16, 0.1, True),
    }[name]
    theta = [2 * math.pi * k / n for k in range(1, n + 1)]
    directions = np.array([[math.cos(a), math.sin(a)] for a in theta])
    return directions, eps * math.cos(math.pi / n) if inner else eps


@pytest.mark.parametrize("robot_name", KIND_ROBOTS)
def test_rows_are_eq_4_on_the_finite_differences_of_the_frame_error(robot_name: str) -> None:
    r = robot(robot_name)
    ctrl = compile_text(r, TASK)
    for k, (q, cmd) in enumerate(states(r, seed=31 + len(robot_name))):
        for term in TERMS:
            J, t = source(r, q, cmd, "gaze", term)
            P, bound = sides_and_bound(term.name, cmd)
            got = term_rows(ctrl, term.name, q, cmd)
            where = f"{robot_name} state {k}: {term.name}"
            fd.assert_rows(got.B, P @ J, f"{where} rows")
            fd.assert_rows(got.V[:, None], (P @ t + bound)[:, None], f"{where} right-hand side")


@pytest.mark.parametrize("compiled_loops", [True, False])
@pytest.mark.parametrize("robot_name", KIND_ROBOTS)
def test_actual_violation_is_the_largest_side_excess_after_the_motion_by_fk(
    robot_name: str, compiled_loops: bool
) -> None:
    r = robot(robot_name)
    ctrl = compile_text(r, TASK, compiled_loops=compiled_loops)
    rng = np.random.default_rng(37 + len(robot_name))
    largest = dict.fromkeys((t.name for t in TERMS), 0.0)
    for q, cmd in states(r, seed=33 + len(robot_name)):
        for scale in (0.0, 0.3, 1.0):
            found, dq = actual_violations(ctrl, q, cmd, random_dq(r, rng, scale))
            for term in TERMS:
                P, bound = sides_and_bound(term.name, cmd)
                excess = max(0.0, float((P @ actual_error(r, q, dq, cmd, "gaze", term) - bound).max()))
                assert found[term.name] == pytest.approx(excess, rel=fd.RTOL, abs=fd.RTOL), (term.name, q, dq)
                largest[term.name] = max(largest[term.name], excess)
    assert all(v > 1e-3 for v in largest.values()), largest


@pytest.mark.parametrize("fit", ["outer", "inner"])
def test_the_inner_polygon_lies_inside_the_circle_and_the_outer_one_around_it(fit: str) -> None:
    """The errors of largest norm a polygon admits, its corners: eps / cos(pi / n) for the
    outer one (eq. 4 as printed), eps for the inner one, so only the inner form implies eq. (3)."""
    r = robot("plrcm")
    ctrl = compile_text(r, TASK.replace("bound: 0.05}", f"bound: 0.05, fit: {fit}}}"))
    got = term_rows(ctrl, "beam", r.home, np.zeros(6))  # a zero command: target 0, V is eps'
    P = got.problem.layout.blocks[got.rows.index].C  # the sides (B = P J: checked above)
    corners = [np.linalg.solve(P[[k, (k + 1) % 8]], got.V[[k, (k + 1) % 8]]) for k in range(8)]
    radius = max(float(np.linalg.norm(c)) for c in corners)
    assert radius == pytest.approx(0.05 / math.cos(math.pi / 8) if fit == "outer" else 0.05, rel=1e-12)
