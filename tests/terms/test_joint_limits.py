"""Joint limits and locks (ccmc/terms/joint_limits.py): ``q_lo - q <= dq <= q_hi - q`` (eq. 10-12).

The quantity is q itself (its derivative: the identity), so the rows are ``+-dq_j``; what
matters is their right-hand side: ``q_hi - q`` and ``q - q_lo``, clamped to 0 when a joint
starts outside its limits (it may not move further out) and to ``ccmc.limits.UNBOUNDED``;
a locked joint (a robot file's ``lock:``) is held to ``|dq_j| <= band``. The solvers get the
tightest of them per joint as the box ``lower <= dq <= upper``; the step's check clips dq into
that box exactly, so ``q + dq`` is within the limits in floating point (the FK check of
these rows is that clip: it reports 0).
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from shipped import KIND_ROBOTS, ROOT, random_q, robot, task
from steps import actual_violations, compile_text, states, term_rows

import ccmc
from ccmc import Robot
from ccmc.limits import UNBOUNDED

TASK = """
command: gaze
objectives:
  - {{frame: joints, weights: L}}
constraints:
  - {{kind: joint-limits}}
  - {{kind: joint-limits, name: first, joints: [{first}]}}
"""


def task_text(r: Robot) -> str:
    return TASK.format(first=", ".join(r.joint_names[:2]))


def outside(r: Robot, rng: np.random.Generator) -> np.ndarray:
    """A q with its first joint above its upper limit and its second below its lower one."""
    q = random_q(r, rng)
    q[0], q[1] = r.upper[0] + 0.5, r.lower[1] - 0.1
    return q


def expected_box(r: Robot, q: np.ndarray, index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The rows [E; -E] on the joints ``index`` and their margins [q_hi - q; q - q_lo] in [0, UNBOUNDED]."""
    E = np.eye(r.n)[index]
    margins = np.concatenate((r.upper[index] - q[index], q[index] - r.lower[index]))
    return np.vstack((E, -E)), np.clip(margins, 0.0, UNBOUNDED)


@pytest.mark.parametrize("robot_name", KIND_ROBOTS)
def test_rows_are_the_joint_margins_and_the_locks(robot_name: str) -> None:
    r = robot(robot_name)
    ctrl = compile_text(r, task_text(r))
    rng = np.random.default_rng(51 + len(robot_name))
    cases = [*states(r, seed=53 + len(robot_name)), (outside(r, rng), np.zeros(6))]
    for k, (q, cmd) in enumerate(cases):
        where = f"{robot_name} state {k}"
        upper, lower = np.full(r.n, np.inf), np.full(r.n, np.inf)
        for name, index in (("joint-limits", np.arange(r.n)), ("first", np.array([0, 1]))):
            B, V = expected_box(r, q, index)
            got = term_rows(ctrl, name, q, cmd)
            np.testing.assert_array_equal(got.B, B, err_msg=f"{where}: {name} rows")
            np.testing.assert_allclose(got.V, V, rtol=1e-15, atol=1e-12, err_msg=f"{where}: {name} margins")
            names = got.problem.layout.blocks[got.rows.index].names
            assert list(names) == [f"{name} {r.joint_names[j]} {s}" for s in ("upper", "lower") for j in index]
            upper[index] = np.minimum(upper[index], V[: len(index)])
            lower[index] = np.minimum(lower[index], V[len(index) :])
        locked = np.flatnonzero(r.locked)
        if len(locked):  # the robot's locks: |dq_j| <= band
            band = np.array([r.lock[r.joint_names[j]] for j in locked])
            got = term_rows(ctrl, "lock", q, cmd)
            E = np.eye(r.n)[locked]
            np.testing.assert_array_equal(got.B, np.vstack((E, -E)))
            np.testing.assert_array_equal(got.V, np.concatenate((band, band)))
            upper[locked] = np.minimum(upper[locked], band)
            lower[locked] = np.minimum(lower[locked], band)
        else:
            assert "lock" not in [t.name for t in ctrl.compiled.constraints]
        p = got.problem  # the merged box the solvers get: the tightest row per joint and side
        np.testing.assert_allclose(p.upper, upper, rtol=1e-15, atol=1e-12, err_msg=f"{where}: box upper")
        np.testing.assert_allclose(p.lower, -lower, rtol=1e-15, atol=1e-12, err_msg=f"{where}: box lower")
        assert p.outside == (k == len(cases) - 1)  # the last state starts outside its limits


@pytest.mark.parametrize("compiled_loops", [True, False])
@pytest.mark.parametrize("robot_name", KIND_ROBOTS)
def test_the_check_clips_any_dq_into_the_limits_and_locks_exactly(robot_name: str, compiled_loops: bool) -> None:
    r = robot(robot_name)
    ctrl = compile_text(r, task_text(r), compiled_loops=compiled_loops)
    rng = np.random.default_rng(57 + len(robot_name))
    for q, cmd in [*states(r, seed=59 + len(robot_name)), (outside(r, rng), np.zeros(6))]:
        span = np.where(np.isfinite(r.upper - r.lower), r.upper - r.lower, 2.0)
        for dq in (rng.normal(0.0, 1.0, r.n) * span, np.where(rng.random(r.n) < 0.5, 1.0, -1.0) * span):
            found, d = actual_violations(ctrl, q, cmd, dq)
            assert found["joint-limits"] == 0.0 and found["first"] == 0.0
            hi, lo = np.maximum(r.upper, q), np.minimum(r.lower, q)  # outside: may stay where it is
            assert np.all(q + d <= hi) and np.all(q + d >= lo)
            assert np.all(np.abs(d[r.locked]) <= np.array([r.lock[r.joint_names[j]] for j in np.flatnonzero(r.locked)]))
            beyond = ctrl.violations(q, cmd, dq)  # the unclipped dq breaks box rows, in words
            assert any(v.row.startswith("joint-limits ") for v in beyond)


def test_joint_at_limit_pushed_through_is_infeasible_and_named() -> None:
    r = robot("plrcm")
    spec = ccmc.new_task("gaze", name="push-d3")
    spec.add_objective("joints", weights="L")
    spec.add_constraint("interval", frame="joints", dofs=["d3"], lower=0.5, upper=1.0)
    spec.add_constraint("joint-limits")
    c = ccmc.Controller(r, spec)
    q = np.zeros(r.n)
    q[2] = 100.0  # d3 at its upper limit
    res = c.step(q, np.zeros(6))
    assert res.status == "infeasible"
    assert not np.any(res.dq)
    assert any(b.startswith("joint-limits d3 upper: needs 100.5 mm, limit 100 mm") for b in res.blocking), res.blocking


def test_all_joints_locked_is_infeasible(tmp_path: Path) -> None:
    locked = tmp_path / "locked.yaml"
    joints = ["d1", "d2", "d3", "theta4", "theta5", "d6", "theta7", "theta8"]
    shutil.copy(ROOT / "robots" / "plrcm.yaml", tmp_path)  # extend names a file in the same folder
    locked.write_text(
        "extend: plrcm.yaml\nname: locked\nredundant: true\nlock:\n" + "".join(f"  {j}: 0.0\n" for j in joints)
    )
    c = ccmc.Controller(ccmc.load_robot(locked), task("translate-gaze"))
    res = c.step(np.zeros(8), [1, 0, 0, 0, 0, 0])
    assert res.status == "infeasible"
    assert not np.any(res.dq)
    assert res.blocking, res.message
    assert "blocking" in res.message
