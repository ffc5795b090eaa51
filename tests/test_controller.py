"""Controller.step against an independent solution of the same problem (issue 3).

The constrained weighted least-squares problems of Table I are assembled here by hand from
the robot's Jacobians (not through ccmc's compiler or terms) and solved with DAQP, a dual
active-set QP solver; ccmc's dq (cvxpy + Clarabel) must agree to 1e-6.
"""

from __future__ import annotations

import math
import zlib
from pathlib import Path

import numpy as np
import pytest
import shipped
from shipped import ROOT

import ccmc
from ccmc.kinematics.transforms import inverse

daqp = pytest.importorskip("daqp", reason="daqp is the independent QP solver of this test (pip install daqp)")

H, M, L = 1.0, 0.5, 0.1
S = math.pi / 180.0
CART_SCALE = np.array([S, S, S, 1, 1, 1])

# Table I written out independently of tasks/*.yaml:
# (command frame, objectives [(frame, target, importance)], redundant-only constraints
#  [(frame, target, dofs, bound kind, value)]); target "carried" = the command mapped by eq. (14)-(15).
TABLE_I = {
    "translate-gaze": (
        "gaze",
        [("gaze", "command", [H, H, H, L, L, H])],
        [("gaze", "command", [0, 1], "rel-translation", 0.001), ("gaze", "command", [3, 4, 5], "abs", 0.001)],
    ),
    "zoom-gaze": (
        "camera",
        [("camera", "command", [L, L, H, L, L, H]), ("gaze", "carried", [L, L, H, L, L, H])],
        [("gaze", "carried", [0, 1, 2], "rel-translation", 0.001), ("gaze", "carried", [3, 4, 5], "abs", 0.001)],
    ),
    "rotate-view": (
        "gaze",
        [("gaze", "command", [L, L, L, H, H, H])],
        [("gaze", "command", [0, 1, 2], "abs", 0.01), ("gaze", "command", [3, 4, 5], "rel-rotation", 0.001)],
    ),
    "pivot-gaze": (
        "gaze",
        [("gaze", "command", [L, L, L, H, H, H])],
        [("gaze", "command", [0, 1, 2], "abs", 0.01), ("gaze", "command", [3, 4, 5], "rel-rotation", 0.001)],
    ),
}
TASKS = list(TABLE_I)
ROBOTS = ["plrcm", "plrcm-distal"]


def carried(robot: ccmc.Robot, q: np.ndarray, src: str, dst: str, cmd: np.ndarray) -> np.ndarray:
    """Rigid-body map of a body displacement of {src} into {dst} coordinates."""
    if src == dst:
        return cmd
    T = inverse(robot.fk(q, src)) @ robot.fk(q, dst)
    R, p = T[:3, :3], T[:3, 3]
    v, w = cmd[:3], cmd[3:]
    return np.concatenate((R.T @ (v + np.cross(w, p)), R.T @ w))


def reference_dq(robot: ccmc.Robot, task: str, q: np.ndarray, cmd: np.ndarray) -> tuple[bool, np.ndarray]:
    """Assemble eq. (18)-(19) for Table I's ``task`` and solve it with DAQP."""
    frame_c, objectives, constraints = TABLE_I[task]
    n = robot.n
    Hm = np.zeros((n, n))
    f = np.zeros(n)
    for frame, target, imp in objectives:
        J = robot.jacobian(q, frame)
        t = cmd if target == "command" else carried(robot, q, frame_c, frame, cmd)
        w = np.array(imp) * CART_SCALE
        WJ = w[:, None] * J
        Hm += 2 * WJ.T @ WJ
        f -= 2 * WJ.T @ (w * t)
    wj = 0.1 * np.where(robot.prismatic, S, 1.0)
    Hm += 2 * np.diag(wj**2)
    lo = robot.lower - q
    hi = robot.upper - q
    for name, band in robot.lock.items():
        i = robot.joint_names.index(name)
        lo[i], hi[i] = max(lo[i], -band), min(hi[i], band)
    rows, blo, bup = [], [], []
    if robot.redundant:
        for frame, target, dofs, kind, value in constraints:
            J = robot.jacobian(q, frame)
            t = cmd if target == "command" else carried(robot, q, frame_c, frame, cmd)
            if kind == "abs":
                eps = value
            elif kind == "rel-translation":
                eps = value * np.linalg.norm(cmd[:3])
            else:
                eps = value * np.linalg.norm(cmd[3:])
            for d in dofs:
                rows.append(J[d])
                blo.append(t[d] - eps)
                bup.append(t[d] + eps)
    A = np.array(rows) if rows else np.zeros((0, n))
    bupper = np.concatenate((hi, bup))
    blower = np.concatenate((lo, blo))
    x, _, exitflag, _ = daqp.solve(Hm, f, A, bupper, blower, np.zeros(len(bupper), dtype=np.int32), primal_tol=1e-10)
    return exitflag == 1, np.asarray(x)


def states(robot: ccmc.Robot, count: int, seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    out = [np.zeros(robot.n)]
    for _ in range(count):
        q = rng.uniform(0.4 * robot.lower, 0.4 * robot.upper)
        q[list(robot.locked)] = 0.0
        out.append(q)
    return out


@pytest.fixture(scope="module")
def controllers() -> dict[tuple[str, str], ccmc.Controller]:
    out = {}
    for r in ROBOTS:
        robot = shipped.robot(r)
        for t in TASKS:
            out[r, t] = ccmc.Controller(robot, shipped.task(t))
    return out


@pytest.mark.parametrize("robot_name", ROBOTS)
@pytest.mark.parametrize("task_name", TASKS)
def test_dq_matches_hand_assembled_qp(controllers, robot_name: str, task_name: str) -> None:
    c = controllers[robot_name, task_name]
    robot = c.robot
    cmd = np.array(c.task.spec.protocol.command)
    rng = np.random.default_rng(7)
    compared = 0
    for q in states(robot, 10, seed=zlib.crc32(f'{robot_name}/{task_name}'.encode())):
        for command in (cmd, rng.normal(size=6) * np.array([1, 1, 1, 0.01, 0.01, 0.01])):
            res = c.step(q, command)
            feasible, ref = reference_dq(robot, task_name, q, command)
            assert res.moved == feasible, (q, command, res.status, res.message)
            if feasible:
                scale = max(1.0, float(np.linalg.norm(ref)))
                assert np.max(np.abs(res.dq - ref)) <= 1e-6 * scale, (q, command)
                compared += 1
            else:
                assert not np.any(res.dq)
    assert compared >= 11


def test_compiled_once_over_100_steps(controllers) -> None:
    robot = shipped.robot("plrcm")
    task = shipped.task("translate-gaze")
    import ccmc.compiler as compiler

    calls = []
    original = compiler.compile_task

    def counting(*args, **kwargs):
        calls.append(1)
        return original(*args, **kwargs)

    compiler.compile_task, saved = counting, compiler.compile_task
    import ccmc.controller as controller_module

    controller_module.compile_task, saved_c = counting, controller_module.compile_task
    try:
        c = ccmc.Controller(robot, task)
        problem = c.compiled.problem
        q = np.zeros(robot.n)
        for _ in range(100):
            res = c.step(q, [1, 0, 0, 0, 0, 0])
            q = q + res.dq
            assert c.compiled.problem is problem
        assert len(calls) == 1
        assert c.compile_count == 1
    finally:
        compiler.compile_task = saved
        controller_module.compile_task = saved_c


@pytest.mark.parametrize("task_name", ["translate-gaze", "zoom-gaze", "rotate-view"])
def test_table_i_bounds_hold_on_every_step(task_name: str) -> None:
    robot = shipped.robot("plrcm")
    c = ccmc.Controller(robot, shipped.task(task_name))
    cmd = np.array(c.task.spec.protocol.command)
    frame_c, _, constraints = TABLE_I[task_name]
    q = np.zeros(robot.n)
    for _ in range(c.task.spec.protocol.steps):
        res = c.step(q, cmd)
        assert res.status == "ok", res.message
        for frame, target, dofs, kind, value in constraints:
            achieved = robot.jacobian(q, frame) @ res.dq
            t = cmd if target == "command" else carried(robot, q, frame_c, frame, cmd)
            eps = {"abs": value, "rel-translation": value * np.linalg.norm(cmd[:3]),
                   "rel-rotation": value * np.linalg.norm(cmd[3:])}[kind]
            assert np.all(np.abs(achieved[dofs] - t[dofs]) <= eps + 1e-6)
        q = q + res.dq
        assert np.all(q <= robot.upper) and np.all(q >= robot.lower)


def test_weights_change_without_rebuild() -> None:
    robot = shipped.robot("plrcm-distal")
    c = ccmc.Controller(robot, shipped.task("rotate-view"))
    problem = c.compiled.problem
    cmd = [0, 0, 0, 0, 0, 0.01]
    before = c.step(np.zeros(8), cmd)
    c.set_weights("joints", 0.001)
    after = c.step(np.zeros(8), cmd)
    assert c.compiled.problem is problem
    # lower joint weights -> closer to the exact view rotation (theta8 alone)
    assert abs(after.achieved[5] - 0.01) < abs(before.achieved[5] - 0.01)
    with pytest.raises(ccmc.InputError, match="objective 'gaez' does not exist"):
        c.set_weights("gaez", "H")
    with pytest.raises(ccmc.InputError, match="has 6 DOF, got 2 weights"):
        c.set_weights("gaze", [1, 2])


def test_result_fields() -> None:
    robot = shipped.robot("plrcm")
    c = ccmc.Controller(robot, shipped.task("translate-gaze"))
    res = c.step(np.zeros(8), [1, 0, 0, 0, 0, 0])
    assert res.ok and res.moved
    assert res.dq.shape == (8,)
    np.testing.assert_allclose(res.achieved, robot.jacobian(np.zeros(8), "gaze") @ res.dq)
    assert set(res.residuals) == {"gaze", "joints"}
    assert res.solve_time > 0 and res.step_time >= res.solve_time
    assert all(isinstance(a, str) for a in res.active)
    bad = c.step(np.zeros(7), [1, 0, 0, 0, 0, 0])
    assert bad.status == "invalid-input" and "8 entries" in bad.message and not np.any(bad.dq)


def test_tuned_down_weights_solve_and_agree_with_an_active_set_solver(tmp_path: Path) -> None:
    """Joint weights 100x lower make the cost nearly flat in prismatic directions; the
    interior-point backends must still solve every step, to the exact answer (OBJECTIVE_SCALE)."""
    text = (ROOT / "tasks" / "rotate-view.yaml").read_text()
    text = text.replace("    bound: 0.01\n    when: redundant\n", "    bound: 0.005 mm\n", 1)
    task_file = tmp_path / "steady-view.yaml"
    task_file.write_text(text)
    robot = shipped.robot("plrcm")
    task = ccmc.load_task(task_file)
    interior = ccmc.Controller(robot, task, backend="cvxpy")
    exact = ccmc.Controller(robot, task, backend="daqp")
    for c in (interior, exact):
        c.set_weights("joints", 0.001)
    q = np.zeros(robot.n)
    for _ in range(100):
        a, b = interior.step(q, [0, 0, 0, 0, 0, 0.01]), exact.step(q, [0, 0, 0, 0, 0, 0.01])
        assert a.status == b.status == "ok", (a.message, b.message)
        assert np.max(np.abs(a.dq - b.dq)) <= 1e-6 * max(1.0, float(np.linalg.norm(b.dq)))
        q = q + b.dq
