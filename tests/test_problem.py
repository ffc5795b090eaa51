"""The step's stacked problem (ccmc/layout.py, ccmc/problem.py) against an independent assembly.

For every shipped task on every robot it compiles for, at random joint vectors and commands,
each term's rows in the stacked arrays must equal its block evaluated here directly, from
``robot.jacobian`` / ``robot.fk`` (the chain's reference kinematics) and the block's own
coefficients, with none of the layout's coefficient matrices: ``B = C J_S``,
``V = C t + beta`` (objectives ``-C t``), the cones' ``J``, ``t`` and eps; the merged joint box
is the tightest box row of each joint; ``H = M'M``, ``f = M'r``. The checker must catch a row
or cone broken by 1e-3, and the clip must keep q + dq inside the limits exactly.
"""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest
from shipped import ROBOT_NAMES, TASK_NAMES, protocol, random_command, random_q, robot, task

from ccmc import Controller, Robot, SpecError
from ccmc.checker import check, clip, violations
from ccmc.kinematics.stack import FrameStack
from ccmc.kinematics.transforms import frame_map, inverse
from ccmc.layout import INFINITY
from ccmc.problem import StepProblem, StepView
from ccmc.terms.rows import Block, FrameRows, StepRows

DATA_RTOL = 1e-9
TOL = 1e-6


def assert_close(actual: np.ndarray, expected: np.ndarray, what: str, rtol: float = DATA_RTOL) -> None:
    actual, expected = np.asarray(actual, dtype=float), np.asarray(expected, dtype=float)
    assert actual.shape == expected.shape, f"{what}: shape {actual.shape}, expected {expected.shape}"
    if expected.size == 0:
        return
    scale = max(float(np.max(np.abs(expected))), 1.0)
    err = float(np.max(np.abs(actual - expected)))
    assert err <= rtol * scale, f"{what}: max |stacked - direct| = {err:.3g} > {rtol:.0e} x {scale:.3g}"


@cache
def compiles(task_name: str, robot_name: str) -> bool:
    try:
        Controller(robot(robot_name), task(task_name))
    except SpecError:
        return False
    return True


PAIRS = [(t, r) for t in TASK_NAMES for r in ROBOT_NAMES if compiles(t, r)]


def test_every_shipped_task_compiles_on_the_robots_it_is_for() -> None:
    assert len(PAIRS) >= 60, PAIRS
    for t in TASK_NAMES:
        assert any(pt == t for pt, _ in PAIRS), f"{t} compiles on no robot"


def direct(r: Robot, q: np.ndarray, cmd: np.ndarray, blk: Block, command_frame: str) -> tuple[np.ndarray, ...]:
    """(B rows, V rows, eps) of a block at (q, cmd), from the robot's reference kinematics."""
    src = blk.source
    if isinstance(src, FrameRows):
        J = np.eye(r.n)[src.dofs] if src.frame == "joints" else r.jacobian(q, src.frame)[src.dofs]
        kind = src.target_kind
        if kind == "zero":
            t = np.zeros(src.size)
        elif kind == "command" or (kind == "carried" and src.frame == command_frame):
            t = cmd[src.dofs]
        elif kind == "carried":
            t = (frame_map(inverse(r.fk(q, command_frame)) @ r.fk(q, src.frame)) @ cmd)[src.dofs]
        else:
            assert src.constant is not None
            t = np.asarray(src.constant)[src.dofs]
    else:
        assert isinstance(src, StepRows)
        J, t = np.zeros((src.size, r.n)), np.zeros(src.size)
        src.write(StepView.at(r, q, cmd, command_frame), J, t)
    C = np.asarray(blk.C)
    B = C @ J
    mags = {"translation": np.linalg.norm(cmd[:3]), "rotation": np.linalg.norm(cmd[3:]), "all": np.linalg.norm(cmd)}
    beta = np.asarray(blk.a, dtype=float).copy()
    if blk.b is not None:
        assert blk.of is not None
        beta += np.asarray(blk.b) * np.array([mags[o] for o in blk.of])
    if blk.Q is not None:
        assert isinstance(src, FrameRows)
        beta += np.asarray(blk.Q) @ q[src.dofs]
    if blk.floor is not None:
        beta = np.maximum(beta, blk.floor)
    if blk.cap is not None:
        beta = np.minimum(beta, blk.cap)
    if blk.stack == "objective":
        return B, -C @ t, np.zeros(0)
    if blk.stack == "cone":
        return B, C @ t, beta
    return B, C @ t + beta, np.zeros(0)


@pytest.mark.parametrize(("task_name", "robot_name"), PAIRS)
def test_stacked_rows_equal_each_block_evaluated_directly(task_name: str, robot_name: str) -> None:
    r = robot(robot_name)
    ctrl = Controller(r, task(task_name))
    p = ctrl.problem
    lay = p.layout
    rng = np.random.default_rng(sum(map(ord, task_name + robot_name)))
    for k in range(4):
        q = random_q(r, rng) if k else r.home.copy()
        cmd = random_command(rng)
        ctrl.load(q, cmd)
        where = f"{task_name} on {robot_name}, state #{k}"
        for rows in lay.rows:
            blk = lay.blocks[rows.index]
            B, V, eps = direct(r, q, cmd, blk, lay.command_frame)
            assert_close(p.B[rows.b], B, f"{where}: {rows.term.name} B")
            assert_close(p.V[rows.v], V, f"{where}: {rows.term.name} V")
            if rows.stack == "cone":
                assert_close(p.V[rows.eps : rows.eps + 1], eps, f"{where}: {rows.term.name} eps")
        # the merged box: the tightest box row of each joint and side
        upper, lower = np.full(r.n, INFINITY), np.full(r.n, -INFINITY)
        for rows in lay.box:
            blk = lay.blocks[rows.index]
            src = blk.source
            assert isinstance(src, FrameRows)
            for row, value in zip(np.asarray(blk.C), p.V[rows.v], strict=True):
                d = int(np.flatnonzero(row)[0])
                j = int(src.dofs[d])
                if row[d] > 0:
                    upper[j] = min(upper[j], value)
                else:
                    lower[j] = max(lower[j], -value)
        assert_close(p.upper, upper, f"{where}: box upper")
        assert_close(p.lower, lower, f"{where}: box lower")
        assert_close(p.H, p.M.T @ p.M, f"{where}: H")
        assert_close(p.f, p.r @ p.M, f"{where}: f")


def test_stacked_problem_keeps_its_shape_and_buffers_across_loads() -> None:
    r = robot("plrcm")
    ctrl = Controller(r, task("translate-gaze"))
    p = ctrl.problem
    buffers = (p._F64, p._I64, p.B, p.V, p.H)
    rng = np.random.default_rng(1)
    for _ in range(5):
        ctrl.step(random_q(r, rng), random_command(rng))
    assert buffers == (p._F64, p._I64, p.B, p.V, p.H)


# -- FrameStack ------------------------------------------------------------------------------


@pytest.mark.parametrize("robot_name", ROBOT_NAMES)
def test_frame_stack_equals_chain(robot_name: str) -> None:
    """Poses and body Jacobians of all frames at once equal Chain.frame_pose / frame_jacobian."""
    r = robot(robot_name)
    chain = r.chain
    frames = tuple(r.frames)
    stack = FrameStack(chain, frames)
    reordered = FrameStack(chain, frames[::-1])  # any order and subset of frames
    rng = np.random.default_rng(20240 + len(robot_name))
    for k in range(10):
        q = random_q(r, rng)
        stack.update(q)
        reordered.update(q)
        chain.update(q)
        for i, f in enumerate(frames):
            T = chain.frame_pose(f)
            J = chain.frame_jacobian(f)
            where = f"{robot_name} q#{k} frame {f}"
            np.testing.assert_allclose(stack.poses[i], T, rtol=0, atol=1e-12, err_msg=f"{where}: pose")
            np.testing.assert_allclose(stack.jacobians[i], J, rtol=0, atol=1e-12, err_msg=f"{where}: Jacobian")
            j = len(frames) - 1 - i
            np.testing.assert_allclose(reordered.poses[j], T, rtol=0, atol=1e-12, err_msg=f"{where}: pose (reordered)")
            np.testing.assert_allclose(reordered.jacobians[j], J, rtol=0, atol=1e-12, err_msg=f"{where}: J (reordered)")


def test_frame_stack_writes_into_given_buffers_and_checks_shapes() -> None:
    r = robot("panda-laparoscope")
    frames = ("gaze", "port", "tool")  # port is on the base: constant pose, zero Jacobian
    poses = np.zeros((3, 4, 4))
    jac = np.zeros((3, 6, r.n))
    stack = FrameStack(r.chain, frames, poses, jac)
    q = r.home + 0.1
    stack.update(q)
    assert stack.poses is poses and stack.jacobians is jac
    for i, f in enumerate(frames):
        T, J = r.fk_jacobian(q, f)
        np.testing.assert_allclose(poses[i], T, rtol=0, atol=1e-12)
        np.testing.assert_allclose(jac[i], J, rtol=0, atol=1e-12)
    assert not np.any(jac[1])
    with pytest.raises(ValueError, match="shapes"):
        FrameStack(r.chain, frames, np.zeros((2, 4, 4)), jac)


# -- the checker -----------------------------------------------------------------------------


def loaded(task_name: str, robot_name: str = "plrcm", **options: object) -> tuple[Controller, np.ndarray, np.ndarray]:
    """A controller that has just taken the first protocol step from q = 0 (its data loaded)."""
    r = robot(robot_name)
    t = task(task_name)
    cmd, _ = protocol(t)
    ctrl = Controller(r, t, **options)  # type: ignore[arg-type]
    q = np.zeros(r.n)
    result = ctrl.step(q, cmd)
    assert result.ok, result.message
    return ctrl, q, result.dq


@pytest.mark.parametrize("compiled_loops", [True, False])
@pytest.mark.parametrize("task_name", ["translate-gaze", "aim-laser-polygon"])
def test_the_check_catches_a_broken_row(task_name: str, compiled_loops: bool) -> None:
    ctrl, q, dq = loaded(task_name, compiled_loops=compiled_loops)
    p: StepProblem = ctrl.problem
    first = check(p, q, dq, TOL, False, None)
    assert first is not None and not first.violated, "the solver's dq fails the check"
    names = [n for rows in p.layout.general for n in p.layout.blocks[rows.index].names]
    assert len(names) == p.m > 0
    slack = p.h - p.G @ dq
    for i in range(p.m):
        g = p.G[i]
        bad = dq + (slack[i] + 1e-3) * g / g.dot(g)  # row i misses its bound by 1e-3
        assert (p.h - p.G @ bad)[i] == pytest.approx(-1e-3, abs=1e-9)
        if not (np.all(bad <= p.upper) and np.all(bad >= p.lower)):
            continue  # the clip would move it: not what this test is about
        found = check(p, q, bad, TOL, False, None)
        assert found is not None and found.violated, f"row {names[i]} broken by 1e-3 passes"
        assert names[i] in [v.row for v in violations(p, q, bad, TOL)]


def test_the_check_catches_a_broken_cone() -> None:
    ctrl, q, dq = loaded("aim-laser")
    p = ctrl.problem
    (cone,) = p.cones
    e = cone.J @ dq - cone.t
    u = e / np.linalg.norm(e) if np.linalg.norm(e) > 1e-12 else np.array([1.0, 0.0])
    c = cone.eps + 1e-3 - float(np.linalg.norm(e))
    A = np.vstack((cone.J, p.G))  # a motion that moves the cone's rows by c u, no general row
    delta = np.linalg.lstsq(A, np.concatenate((c * u, np.zeros(p.m))), rcond=None)[0]
    bad = dq + delta
    assert float(np.linalg.norm(cone.J @ bad - cone.t)) == pytest.approx(cone.eps + 1e-3, abs=1e-9)
    found = check(p, q, bad, TOL, False, None)
    assert found is not None and found.violated, "cone broken by 1e-3 passes"
    relaxed = check(p, q, bad, 2e-3, False, None)
    assert relaxed is not None and not relaxed.violated
    assert any(v.row == cone.name for v in violations(p, q, bad, TOL))


@pytest.mark.parametrize("robot_name", ["plrcm", "plrcm-distal"])
def test_the_clip_keeps_the_joint_box_exactly(robot_name: str) -> None:
    r = robot(robot_name)
    ctrl = Controller(r, task("translate-gaze"))
    p = ctrl.problem
    rng = np.random.default_rng(5)
    for _ in range(20):
        q = random_q(r, rng)
        q[0] = r.upper[0] - 1e-9  # nearly at a limit: the exact clip matters
        ctrl.load(q, random_command(rng))
        d = clip(p, q, rng.normal(0.0, 50.0, r.n))
        assert np.all(q + d <= r.upper) and np.all(q + d >= r.lower)
        assert np.all(d <= p.upper) and np.all(d >= p.lower)
        boxes = {n for rows in p.layout.box for n in p.layout.blocks[rows.index].names}
        assert not [v for v in violations(p, q, d, 1e-12) if v.row in boxes]  # every box row holds
        assert np.all(np.abs(d[r.locked]) <= 1e-4)  # locked joints stay in their band
