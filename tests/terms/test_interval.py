"""The interval constraint (ccmc/terms/interval.py): ``lower_i <= e_i <= upper_i`` (eq. 8, 10).

``e = d^f x - target``, the error of the frame's displacement over its DOF (Table I's
``|(d^g x - d^g x_d)[1, 2]| <= 0.001 |d^g x_d|``). Its rows are ``J_S dq <= t + upper`` then
``-J_S dq <= -t - lower``; here J_S and t come from finite differences of FK, the bounds from
the task text, and the FK check of the actual motion from the frame's pose after q + dq.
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
  - {kind: interval, name: beam, frame: gaze, dofs: [x, y], bound: 0.5}
  - {kind: interval, name: turn, frame: gaze, dofs: [rx, ry, rz], bound: {relative: 0.5}}
  - {kind: interval, name: tip, frame: tool, target: carried, dofs: [x, y, z], lower: -0.2, upper: [0.3, 0.4, 0.5]}
  - {kind: interval, name: lens, frame: camera, target: [0.1, 0.2, 0.3, 0.001, 0.002, 0.003], dofs: [z, rz], upper: [-0.25, 0.01]}
  - {kind: interval, name: zoom, frame: camera, target: command, dofs: [z], lower: {relative: 0.5}}
  - {kind: interval, name: joint-band, frame: joints, bound: 0.02}
"""
TERMS = [
    FrameTerm("beam", "gaze", (0, 1), "command"),
    FrameTerm("turn", "gaze", (3, 4, 5), "command"),
    FrameTerm("tip", "tool", (0, 1, 2), "carried"),
    FrameTerm("lens", "camera", (2, 5), [0.1, 0.2, 0.3, 0.001, 0.002, 0.003]),
    FrameTerm("zoom", "camera", (2,), "command"),
    FrameTerm("joint-band", "joints", None, "zero"),
]


def sides(name: str, cmd: np.ndarray, k: int) -> tuple[np.ndarray | None, np.ndarray | None]:
    """(lower, upper) of term ``name`` as the task text gives them (None: no such side)."""
    v, w = np.linalg.norm(cmd[:3]), np.linalg.norm(cmd[3:])
    return {
        "beam": (np.full(k, -0.5), np.full(k, 0.5)),
        "turn": (np.full(k, -0.5 * w), np.full(k, 0.5 * w)),  # relative: of rotation (rx, ry, rz)
        "tip": (np.full(k, -0.2), np.array([0.3, 0.4, 0.5])),
        "lens": (None, np.array([-0.25, 0.01])),
        "zoom": (np.full(k, 0.5 * v), None),  # relative: of translation (z)
        "joint-band": (np.full(k, -0.02), np.full(k, 0.02)),
    }[name]


def expected_rows(J: np.ndarray, t: np.ndarray, lower: np.ndarray | None, upper: np.ndarray | None):  # type: ignore[no-untyped-def]
    B, V = [], []
    if upper is not None:
        B.append(J)
        V.append(t + upper)
    if lower is not None:
        B.append(-J)
        V.append(-t - lower)
    return np.vstack(B), np.concatenate(V)


@pytest.mark.parametrize("robot_name", KIND_ROBOTS)
def test_rows_are_the_finite_differences_of_the_frame_error(robot_name: str) -> None:
    r = robot(robot_name)
    ctrl = compile_text(r, TASK)
    for k, (q, cmd) in enumerate(states(r, seed=len(robot_name))):
        for term in TERMS:
            J, t = source(r, q, cmd, "gaze", term)
            lower, upper = sides(term.name, cmd, len(t))
            B, V = expected_rows(J, t, lower, upper)
            got = term_rows(ctrl, term.name, q, cmd)
            where = f"{robot_name} state {k}: {term.name}"
            fd.assert_rows(got.B, B, f"{where} rows")
            fd.assert_rows(got.V[:, None], V[:, None], f"{where} right-hand side")
            names = got.problem.layout.blocks[got.rows.index].names
            assert all(n.startswith(f"{term.name} ") for n in names)
            named = (["upper"] * len(t) if upper is not None else []) + (
                ["lower"] * len(t) if lower is not None else []
            )
            assert [n.rsplit(" ", 1)[1] for n in names] == named


@pytest.mark.parametrize("compiled_loops", [True, False])
@pytest.mark.parametrize("robot_name", KIND_ROBOTS)
def test_actual_violation_is_the_error_after_the_motion_by_fk(robot_name: str, compiled_loops: bool) -> None:
    """The checker's FK check of each interval equals its largest excess ``e_i - upper_i`` or
    ``lower_i - e_i`` with e from the frame's pose after q + dq (0 when it holds)."""
    r = robot(robot_name)
    ctrl = compile_text(r, TASK, compiled_loops=compiled_loops)
    rng = np.random.default_rng(7 + len(robot_name))
    largest = dict.fromkeys((t.name for t in TERMS), 0.0)
    for q, cmd in states(r, seed=3 + len(robot_name)):
        for scale in (0.0, 0.3, 1.0):
            found, dq = actual_violations(ctrl, q, cmd, random_dq(r, rng, scale))
            for term in TERMS:
                if term.frame == "joints":
                    # joint-space rows are linear: the linear check decides, the FK check reports 0
                    assert found[term.name] == 0.0
                    continue
                e = actual_error(r, q, dq, cmd, "gaze", term)
                lower, upper = sides(term.name, cmd, len(e))
                over = [*(e - upper if upper is not None else []), *(lower - e if lower is not None else [])]
                excess = max(0.0, *over)
                assert found[term.name] == pytest.approx(excess, rel=fd.RTOL, abs=fd.RTOL), (term.name, q, dq)
                largest[term.name] = max(largest[term.name], excess)
    assert all(v > 1e-3 for name, v in largest.items() if name != "joint-band"), largest  # the check was tested
