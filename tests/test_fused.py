"""The controller's fast path (ccmc/fused.py, ccmc/kinematics/stack.py) against the per-term path.

The per-term data (each term setting its own Parameters from ``Controller.state``) and
``Chain.frame_pose`` / ``Chain.frame_jacobian`` are the reference. The fast path must build
the same problem (H, f, general rows, joint box, cones), give the same steps on the Section V
runs (status, dq, active rows, residuals, nonlinear check), pick up changes made between steps
(weights, bounds, joint limits), report the same faults (outside limits, infeasible with the
same blocking rows), verify dq the same way, and stay off for tasks it has no form for.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import cache
from pathlib import Path

import numpy as np
import pytest
from shipped import protocol, random_command, random_q, robot, task

from ccmc import CompileError, Controller, Robot, StepResult, compile_task, load_robot
from ccmc.fused import FusedTask, unfused_reason
from ccmc.kinematics.stack import FrameStack
from ccmc.spec.task import Weights
from ccmc.task import Task
from ccmc.terms import (
    IntervalConstraint,
    JointLimits,
    JointLock,
    LinearConstraint,
    NormConstraint,
    PolygonConstraint,
)
from ccmc.terms.frame import constant_bound, relative_bound

try:
    import daqp  # noqa: F401

    HAVE_DAQP = True
except ImportError:
    HAVE_DAQP = False

ROOT = Path(__file__).resolve().parent.parent
TABLE_I = ("translate-gaze", "zoom-gaze", "rotate-view", "pivot-gaze")
SECTION_V_ROBOTS = ("plrcm", "plrcm-distal")
NEEDS_DAQP = pytest.mark.skipif(
    not HAVE_DAQP, reason="backend 'daqp' needs the daqp package (import daqp failed): pip install 'ccmc[fast]'"
)
BACKENDS = (pytest.param("daqp", marks=NEEDS_DAQP), "clarabel")
TOL = 1e-6
"""dq agreement, relative to max(1, |dq|), and residual / nonlinear agreement (absolute)."""
DATA_RTOL = 1e-9
"""Problem data agreement, relative to the largest entry of the reference array."""
ROWS = (IntervalConstraint, PolygonConstraint, LinearConstraint)


def assert_close(actual: np.ndarray, expected: np.ndarray, what: str, rtol: float = DATA_RTOL) -> None:
    actual, expected = np.asarray(actual, dtype=float), np.asarray(expected, dtype=float)
    assert actual.shape == expected.shape, f"{what}: shape {actual.shape}, reference {expected.shape}"
    if expected.size == 0:
        return
    scale = max(float(np.max(np.abs(expected))), 1e-300)
    err = float(np.max(np.abs(actual - expected)))
    assert err <= rtol * scale, f"{what}: max |fused - per-term| = {err:.3g} > {rtol:.0e} x {scale:.3g}"


def assert_same_step(fast: StepResult, ref: StepResult, where: str, exact_active: bool, dq_tol: float = TOL) -> None:
    """fast (fused) and ref (per-term) agree: status, message, blocking, dq (to ``dq_tol``
    relative to max(1, |dq|)); with an exact active-set solver also active rows, residuals
    and the nonlinear check."""
    assert fast.status == ref.status, (
        f"{where}: fused {fast.status} ({fast.message}), per-term {ref.status} ({ref.message})"
    )
    assert fast.message == ref.message, f"{where}: fused message {fast.message!r}, per-term {ref.message!r}"
    assert fast.blocking == ref.blocking, f"{where}: fused blocking {fast.blocking}, per-term {ref.blocking}"
    err = float(np.max(np.abs(fast.dq - ref.dq)))
    scale = max(1.0, float(np.linalg.norm(ref.dq)))
    assert err <= dq_tol * scale, f"{where}: |dq_fused - dq_per_term| = {err:.3g} > {dq_tol * scale:.3g}"
    if not exact_active:
        return
    assert fast.active == ref.active, f"{where}: fused active {fast.active}, per-term {ref.active}"
    assert fast.residuals.keys() == ref.residuals.keys(), f"{where}: residual names differ"
    for name, value in ref.residuals.items():
        assert abs(fast.residuals[name] - value) <= TOL, f"{where}: residual {name}: {fast.residuals[name]} vs {value}"
    assert fast.nonlinear.keys() == ref.nonlinear.keys(), f"{where}: nonlinear names differ"
    for name, value in ref.nonlinear.items():
        assert abs(fast.nonlinear[name] - value) <= TOL, f"{where}: nonlinear {name}: {fast.nonlinear[name]} vs {value}"


def pair(r: Robot, t: Task, backend: str = "clarabel") -> tuple[Controller, Controller]:
    """(fused, per-term) controllers of one task and robot; the fused one must take the fast path."""
    fast = Controller(r, t, backend=backend)
    ref = Controller(r, t, backend=backend, fused=False)
    assert fast.fused is not None, f"{t.spec.name} on {r.name} with {backend}: not fused ({fast.unfused_reason})"
    assert ref.fused is None and ref.unfused_reason == "fused=False"
    return fast, ref


@cache
def paired_run(task_name: str, robot_name: str, backend: str) -> tuple[tuple[np.ndarray, StepResult, StepResult], ...]:
    """A Section V run from q = 0 with the protocol command, q += dq of the per-term controller:
    per step (q before it, fused result, per-term result)."""
    r = robot(robot_name)
    t = task(task_name)
    cmd, steps = protocol(t)
    fast, ref = pair(r, t, backend)
    q = np.zeros(r.n)
    out = []
    for _ in range(steps):
        a = fast.step(q, cmd)
        b = ref.step(q, cmd)
        out.append((q, a, b))
        q = q + b.dq
    return tuple(out)


# -- 1. FrameStack ---------------------------------------------------------------------------


ROBOT_FILES = sorted(p.stem for p in (ROOT / "robots").glob("*.yaml"))


def test_robot_files_are_found() -> None:
    assert {"plrcm", "plrcm-distal", "panda-laparoscope", "passive-wrist"} <= set(ROBOT_FILES)


@pytest.mark.parametrize("robot_name", ROBOT_FILES)
def test_frame_stack_equals_chain(robot_name: str) -> None:
    """Poses and body Jacobians of all frames at once equal Chain.frame_pose / frame_jacobian."""
    r = load_robot(ROOT / "robots" / f"{robot_name}.yaml")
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
            assert stack.poses[i].shape == (4, 4) and stack.jacobians[i].shape == (6, r.n)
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


# -- 2. Problem data -------------------------------------------------------------------------


DATA_TASKS = (*TABLE_I, "aim-laser-polygon")


@pytest.mark.parametrize("robot_name", SECTION_V_ROBOTS)
@pytest.mark.parametrize("task_name", DATA_TASKS)
def test_fused_problem_data_equals_per_term_data(task_name: str, robot_name: str) -> None:
    """After fz.load(q, cmd): H, f, the general rows (G, h) and the joint box equal the terms'
    values after compiled.update(controller.state(q, cmd))."""
    r = robot(robot_name)
    t = task(task_name)
    ctrl = Controller(r, t)
    fz = ctrl.fused
    assert fz is not None, ctrl.unfused_reason
    compiled = ctrl.compiled
    n = r.n
    rng = np.random.default_rng(7 + len(task_name) + 31 * len(robot_name))
    cmd0, _ = protocol(t)
    states = [(np.zeros(n), cmd0)] + [(random_q(r, rng), random_command(rng)) for _ in range(3)]
    for k, (q, cmd) in enumerate(states):
        where = f"{task_name} on {robot_name}, state #{k}"
        assert fz.load(q, cmd) is True
        compiled.update(ctrl.state(q, cmd))
        # objective 1/2 dq'H dq + f'dq of sum ||WJ dq - Wt||^2
        H = np.zeros((n, n))
        f = np.zeros(n)
        for o in compiled.objectives:
            H += o.WJ_value.T @ o.WJ_value
            f -= o.WJ_value.T @ o.Wt_value
        assert_close(fz.H, H, f"{where}: H")
        assert_close(fz.f, f, f"{where}: f")
        # general rows in constraint order
        rows = [c for c in compiled.constraints if isinstance(c, ROWS)]
        G = np.concatenate([c.G_value for c in rows]) if rows else np.zeros((0, n))
        h = np.concatenate([c.h_value for c in rows]) if rows else np.zeros(0)
        assert fz.m == len(h)
        assert_close(fz.G, G, f"{where}: G")
        assert_close(fz.h, h, f"{where}: h")
        # joint box: one joint-limits term on every joint, maybe a lock on some
        (jl,) = compiled.joint_limits
        assert isinstance(jl, JointLimits) and np.array_equal(jl.index, np.arange(n))
        upper = jl.upper_margin.copy()
        lower = jl.lower_margin.copy()
        locked = np.zeros(n, dtype=bool)
        for c in compiled.constraints:
            if isinstance(c, JointLock):
                kk = len(c.index)
                upper[c.index] = np.minimum(upper[c.index], c.h_value[:kk])
                lower[c.index] = np.maximum(lower[c.index], -c.h_value[kk:])
                locked[c.index] = True
        assert_close(fz.upper, upper, f"{where}: box upper")
        assert_close(fz.lower, lower, f"{where}: box lower")
        # on the joints only joint limits bound, the box is exactly the joint-limit margins
        np.testing.assert_array_equal(fz.upper[~locked], jl.upper_margin[~locked], err_msg=f"{where}: upper margins")
        np.testing.assert_array_equal(fz.lower[~locked], jl.lower_margin[~locked], err_msg=f"{where}: lower margins")
        assert locked.any() == (robot_name == "plrcm-distal")


@pytest.mark.parametrize("robot_name", SECTION_V_ROBOTS)
def test_fused_cone_data_equals_norm_term(robot_name: str) -> None:
    r = robot(robot_name)
    ctrl = Controller(r, task("aim-laser"), backend="clarabel")
    fz = ctrl.fused
    assert fz is not None, ctrl.unfused_reason
    (norm,) = [c for c in ctrl.compiled.constraints if isinstance(c, NormConstraint)]
    assert len(fz.cones) == 1
    rng = np.random.default_rng(11)
    for k in range(4):
        q, cmd = random_q(r, rng), random_command(rng)
        fz.load(q, cmd)
        ctrl.compiled.update(ctrl.state(q, cmd))
        cone = fz.cones[0]
        assert_close(cone.J, norm.J_value, f"state #{k}: cone J")
        assert_close(cone.t, norm.t_value, f"state #{k}: cone target")
        assert cone.eps == pytest.approx(norm.eps_value, rel=DATA_RTOL)


# -- 3. Step agreement on the Section V runs ---------------------------------------------------


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("robot_name", SECTION_V_ROBOTS)
@pytest.mark.parametrize("task_name", TABLE_I)
def test_fused_steps_equal_per_term_steps_on_section_v_runs(task_name: str, robot_name: str, backend: str) -> None:
    run = paired_run(task_name, robot_name, backend)
    _, steps = protocol(task(task_name))
    assert len(run) == steps
    for i, (_, fast, ref) in enumerate(run):
        assert_same_step(fast, ref, f"{task_name} on {robot_name} ({backend}), step {i + 1}", backend == "daqp")
    assert run[0][2].ok, f"first step not ok: {run[0][2].status} {run[0][2].message}"


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("task_name", TABLE_I)
def test_numpy_fast_path_steps_equal_per_term_steps(task_name: str, backend: str) -> None:
    # what a plain install (no numba) runs: the same steps as the per-term path
    r, t = robot("plrcm"), task(task_name)
    cmd, steps = protocol(t)
    fast = Controller(r, t, backend=backend, compiled_loops=False)
    ref = Controller(r, t, backend=backend, fused=False)
    assert fast.fused is not None and not fast.fused.compiled_loops
    q = np.zeros(r.n)
    for i in range(steps):
        a, b = fast.step(q, cmd), ref.step(q, cmd)
        assert_same_step(a, b, f"{task_name} ({backend}, numpy path), step {i + 1}", backend == "daqp")
        q = q + b.dq


# -- 4. Norm cone ----------------------------------------------------------------------------


@pytest.mark.parametrize("robot_name", SECTION_V_ROBOTS)
def test_norm_cone_fused_equals_per_term_on_clarabel(robot_name: str) -> None:
    r = robot(robot_name)
    t = task("aim-laser")
    cmd, _ = protocol(t)
    fast, ref = pair(r, t, "clarabel")
    assert fast.fused is not None and len(fast.fused.cones) == 1
    q = np.zeros(r.n)
    ok = 0
    for i in range(30):
        a = fast.step(q, cmd)
        b = ref.step(q, cmd)
        assert_same_step(a, b, f"aim-laser on {robot_name}, step {i + 1}", exact_active=False)
        ok += b.ok
        q = q + b.dq
    assert ok >= 10


@NEEDS_DAQP
@pytest.mark.parametrize("fused", [True, False])
def test_daqp_refuses_the_norm_cone(fused: bool) -> None:
    with pytest.raises(CompileError, match="second-order"):
        Controller(robot("plrcm"), task("aim-laser"), backend="daqp", fused=fused)


# -- 5. Changes between steps ----------------------------------------------------------------


def run_with_change(
    r: Robot, t: Task, backend: str, change: Callable[[Controller], None], before: int = 2, after: int = 4
) -> tuple[list[tuple[StepResult, StepResult]], list[StepResult]]:
    """Fused and per-term controllers step together; after ``before`` steps ``change(ctrl)``
    is applied to both. Returns the pairs after the change, and an unchanged fused
    controller's results at the same q (to see that the change matters)."""
    cmd, _ = protocol(t)
    fast, ref = pair(r, t, backend)
    plain = Controller(r, t, backend=backend)
    q = np.zeros(r.n)
    for i in range(before):
        a, b = fast.step(q, cmd), ref.step(q, cmd)
        assert_same_step(a, b, f"before the change, step {i + 1}", backend == "daqp")
        q = q + b.dq
    for ctrl in (fast, ref):
        change(ctrl)
    pairs, unchanged = [], []
    for _ in range(after):
        a, b = fast.step(q, cmd), ref.step(q, cmd)
        pairs.append((a, b))
        unchanged.append(plain.step(q, cmd))
        q = q + b.dq
    return pairs, unchanged


def assert_change(pairs: list[tuple[StepResult, StepResult]], unchanged: list[StepResult], backend: str) -> None:
    for i, (a, b) in enumerate(pairs):
        assert_same_step(a, b, f"after the change, step {i + 1}", backend == "daqp")
    # the change made a difference: at the first step after it, to status or dq
    a, _ = pairs[0]
    u = unchanged[0]
    scale = max(1.0, float(np.linalg.norm(u.dq)))
    moved = a.status != u.status or float(np.max(np.abs(a.dq - u.dq))) > 100 * TOL * scale
    assert moved, "the change did not change the step: the test does not exercise it"


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize(
    ("task_name", "robot_name", "objective", "weights"),
    [
        ("rotate-view", "plrcm-distal", "joints", 0.001),
        ("translate-gaze", "plrcm", "gaze", ["H", "H", "H", "L", "L", "L"]),
        ("zoom-gaze", "plrcm", "gaze", "H"),
    ],
)
def test_set_weights_reaches_the_fast_path(
    task_name: str, robot_name: str, objective: str, weights: Weights, backend: str
) -> None:
    pairs, unchanged = run_with_change(
        robot(robot_name), task(task_name), backend, lambda c: c.set_weights(objective, weights)
    )
    assert_change(pairs, unchanged, backend)


def _tighten_interval(c: Controller) -> None:
    term = c.compiled.constraint("interval gaze #2")  # translate-gaze: |rx, ry, rz error| <= 0.001 rad
    assert isinstance(term, IntervalConstraint)
    term.upper = constant_bound(np.full(3, 1e-5))
    term.lower = -term.upper


def _relative_interval(c: Controller) -> None:
    term = c.compiled.constraint("interval gaze")  # translate-gaze: |x, y error| <= 0.001 |dx_d|
    assert isinstance(term, IntervalConstraint)
    term.upper = relative_bound(1e-5, "translation", 2)
    term.lower = -term.upper


def _polygon_bound(c: Controller) -> None:
    term = c.compiled.constraint("beam")  # aim-laser-polygon: 0.05 mm
    assert isinstance(term, PolygonConstraint)
    term.bound = constant_bound(np.array([0.001]))


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize(
    ("task_name", "robot_name", "change"),
    [
        ("translate-gaze", "plrcm", _tighten_interval),
        ("translate-gaze", "plrcm", _relative_interval),
        ("aim-laser-polygon", "plrcm", _polygon_bound),
    ],
    ids=["constant-interval", "relative-interval", "polygon"],
)
def test_replaced_bound_reaches_the_fast_path(
    task_name: str, robot_name: str, change: Callable[[Controller], None], backend: str
) -> None:
    pairs, unchanged = run_with_change(robot(robot_name), task(task_name), backend, change)
    assert_change(pairs, unchanged, backend)


@pytest.mark.parametrize("backend", BACKENDS)
def test_new_joint_limits_reach_the_fast_path(backend: str) -> None:
    """robot.upper replaced by a new array between steps: both controllers obey it."""
    r = load_robot(ROOT / "robots" / "plrcm.yaml")  # its own robot: the limits change
    t = task("translate-gaze")
    cmd, _ = protocol(t)
    fast, ref = pair(r, t, backend)
    q = np.zeros(r.n)
    a, b = fast.step(q, cmd), ref.step(q, cmd)
    assert_same_step(a, b, "before the change", backend == "daqp")
    q = q + b.dq
    probe = ref.step(q, cmd)
    assert probe.ok
    span = r.upper - r.lower
    j = int(np.argmax(probe.dq / span))  # the joint that moves up the most, relative to its range
    assert probe.dq[j] > 0
    upper = r.upper.copy()
    upper[j] = q[j] + 0.5 * probe.dq[j]
    r.upper = upper
    for i in range(3):
        a, b = fast.step(q, cmd), ref.step(q, cmd)
        assert_same_step(a, b, f"after the change, step {i + 1}", backend == "daqp")
        if i == 0:
            assert b.status != probe.status or b.dq[j] <= 0.5 * probe.dq[j] + 1e-12, "the new limit did not bind"
        if b.moved:
            assert q[j] + a.dq[j] <= upper[j] and q[j] + b.dq[j] <= upper[j]
        q = q + b.dq


# -- 6. Outside limits and infeasible steps ---------------------------------------------------


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize(
    ("task_name", "robot_name", "joint", "side"),
    [
        ("translate-gaze", "plrcm", "d3", "upper"),
        ("pivot-gaze", "plrcm", "theta5", "lower"),
        ("rotate-view", "plrcm-distal", "theta4", "upper"),
    ],
)
def test_outside_limits_start_is_reported_the_same(
    task_name: str, robot_name: str, joint: str, side: str, backend: str
) -> None:
    """Status, message and active rows the same; dq the same to 1e-6 on DAQP (exact on both
    paths). On Clarabel to 1e-5: at a zero joint margin the per-term (canonical) interior-point
    answer itself is off the exact optimum by up to 1.25e-6 (translate-gaze, d3, measured
    against DAQP), while the fast path's polished answer is exact."""
    dq_tol = TOL if backend == "daqp" else 10 * TOL
    r = robot(robot_name)
    t = task(task_name)
    cmd, _ = protocol(t)
    fast, ref = pair(r, t, backend)
    j = r.joint_index(joint)
    q = np.zeros(r.n)
    q[j] = r.upper[j] + 0.01 if side == "upper" else r.lower[j] - 0.01
    a, b = fast.step(q, cmd), ref.step(q, cmd)
    assert b.status == "outside-limits", f"{b.status}: {b.message}"
    assert joint in b.message
    assert_same_step(a, b, "outside-limits start", backend == "daqp", dq_tol)
    # no joint moves further out
    if side == "upper":
        assert q[j] + a.dq[j] <= q[j]
    else:
        assert q[j] + a.dq[j] >= q[j]
    # and the next steps agree as well
    for i in range(2):
        q = q + b.dq
        a, b = fast.step(q, cmd), ref.step(q, cmd)
        assert_same_step(a, b, f"after the outside start, step {i + 2}", backend == "daqp", dq_tol)


@pytest.mark.parametrize("backend", BACKENDS)
def test_infeasible_steps_report_the_same_blocking_rows(backend: str) -> None:
    """pivot-gaze on plrcm: ok up to about step 70, then infeasible (d3 at its lower limit)."""
    run = paired_run("pivot-gaze", "plrcm", backend)
    statuses = [b.status for _, _, b in run]
    first = statuses.index("infeasible")
    assert 60 <= first + 1 <= 80, f"first infeasible step {first + 1}"
    assert all(s == "ok" for s in statuses[:first])
    for i in range(first, len(run)):
        _, a, b = run[i]
        assert a.status == b.status == "infeasible", f"step {i + 1}: {a.status} / {b.status}"
        assert a.message == b.message
        assert a.blocking == b.blocking
        assert b.blocking, f"step {i + 1}: no blocking rows"
        assert any(row.startswith("joint-limits d3 lower") for row in b.blocking), b.blocking
        assert not np.any(a.dq) and not np.any(b.dq)


# -- 7. Tasks without a fused form -------------------------------------------------------------


UNFUSED = [
    ("translate-gaze-upright", "plrcm-distal"),
    ("translate-gaze-upright", "plrcm"),
    ("rotate-view-upright", "plrcm"),
    ("zoom-gaze-upright", "plrcm"),
    ("pivot-gaze-upright", "plrcm"),
    ("rcm-translate-gaze", "panda-laparoscope"),
    ("rcm-zoom-gaze", "panda-laparoscope"),
    ("rcm-rotate-view", "panda-laparoscope"),
    ("rcm-pivot-gaze", "panda-laparoscope"),
    ("rcm-translate-gaze", "passive-wrist"),
]


@pytest.mark.parametrize(("task_name", "robot_name"), UNFUSED)
def test_section_vi_tasks_take_the_per_term_path(task_name: str, robot_name: str) -> None:
    """upright and rcm terms have no fused form: the controller says why and still steps ok."""
    r = robot(robot_name)
    t = task(task_name)
    ctrl = Controller(r, t)
    assert ctrl.fused is None, f"{task_name} on {robot_name} took the fast path"
    assert ctrl.unfused_reason, "no reason given"
    assert ctrl.unfused_reason == unfused_reason(ctrl.compiled)
    with pytest.raises(ValueError):
        FusedTask(ctrl.compiled)
    cmd, _ = protocol(t)
    q = r.home.copy()
    for i in range(3):
        result = ctrl.step(q, cmd)
        assert result.ok, f"step {i + 1}: {result.status}: {result.message}"
        q = q + result.dq


@pytest.mark.parametrize(
    ("task_name", "robot_name"), [("rotate-view-upright", "plrcm"), ("rotate-view-upright", "plrcm-distal")]
)
def test_upright_objective_tasks_agree_with_per_term(task_name: str, robot_name: str) -> None:
    """Whatever path the default controller takes, it solves the task's problem (the
    upright objective's row is not a DOF of the gaze frame)."""
    r = robot(robot_name)
    t = task(task_name)
    cmd, _ = protocol(t)
    default = Controller(r, t)
    ref = Controller(r, t, fused=False)
    q = r.home.copy()
    for i in range(10):
        a, b = default.step(q, cmd), ref.step(q, cmd)
        assert_same_step(a, b, f"{task_name} on {robot_name}, step {i + 1}", exact_active=False)
        q = q + b.dq


def test_unfused_reasons_name_the_cause() -> None:
    r = robot("plrcm")
    t = task("translate-gaze")
    assert Controller(r, t, fused=False).unfused_reason == "fused=False"
    ctrl = Controller(r, t, backend="cvxpy")
    assert ctrl.fused is None and "cvxpy" in ctrl.unfused_reason
    assert unfused_reason(compile_task(r, t)) == ""
    rcm = compile_task(robot("panda-laparoscope"), task("rcm-pivot-gaze"))
    assert "port" in unfused_reason(rcm)


# -- 8. Verification on the stacked arrays -----------------------------------------------------


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("task_name", ["translate-gaze", "aim-laser-polygon"])
def test_fused_row_check_catches_a_broken_row(task_name: str, backend: str) -> None:
    r = robot("plrcm")
    t = task(task_name)
    cmd, _ = protocol(t)
    ctrl = Controller(r, t, backend=backend)
    fz = ctrl.fused
    assert fz is not None, ctrl.unfused_reason
    q = np.zeros(r.n)
    result = ctrl.step(q, cmd)  # leaves this step's data in fz
    assert result.ok, result.message
    dq = result.dq
    assert fz.m > 0
    assert not fz.violated(fz.slack(dq), dq, TOL), "the solver's dq fails the fused check"
    compiled = ctrl.compiled
    compiled.update(ctrl.state(q, cmd))  # per-term data of the same step
    names = [name for c in compiled.constraints if isinstance(c, ROWS) for name in c.row_names]
    assert len(names) == fz.m
    rows_slack = fz.h - fz.G @ dq
    assert rows_slack.min() >= -TOL
    for i in range(fz.m):
        g = fz.G[i]
        bad = dq + (rows_slack[i] + 1e-3) * g / g.dot(g)  # row i misses its bound by 1e-3
        sb = fz.h - fz.G @ bad
        assert sb[i] == pytest.approx(-1e-3, abs=1e-9)
        assert fz.violated(fz.slack(bad), bad, TOL), f"row {names[i]} broken by 1e-3 passes"
        in_box = bool(np.all(bad <= fz.upper) and np.all(bad >= fz.lower))
        if sb.min() >= -2e-3 and in_box:  # nothing broken by more: a looser tolerance passes it
            assert not fz.violated(fz.slack(bad), bad, 2e-3), f"row {names[i]}: 2e-3 tolerance"
        found = [v.row for c in compiled.constraints for v in c.violations(bad, TOL)]
        assert names[i] in found, f"per-term check misses {names[i]}: {found}"


def test_fused_cone_check_catches_a_broken_cone() -> None:
    r = robot("plrcm")
    t = task("aim-laser")
    cmd, _ = protocol(t)
    ctrl = Controller(r, t, backend="clarabel")
    fz = ctrl.fused
    assert fz is not None, ctrl.unfused_reason
    q = np.zeros(r.n)
    result = ctrl.step(q, cmd)
    assert result.ok, result.message
    dq = result.dq
    assert not fz.violated(fz.slack(dq), dq, TOL)
    (cone,) = fz.cones
    e = cone.J @ dq - cone.t
    u = e / np.linalg.norm(e) if np.linalg.norm(e) > 1e-12 else np.array([1.0, 0.0])
    c = cone.eps + 1e-3 - float(np.linalg.norm(e))
    # a motion that moves the cone's rows by c u and leaves every general row as it is
    A = np.vstack((cone.J, fz.G))
    rhs = np.concatenate((c * u, np.zeros(fz.m)))
    delta = np.linalg.lstsq(A, rhs, rcond=None)[0]
    bad = dq + delta  # |J bad - t| = eps + 1e-3
    assert float(np.linalg.norm(cone.J @ bad - cone.t)) == pytest.approx(cone.eps + 1e-3, abs=1e-9)
    assert float(np.max(np.abs(fz.G @ delta))) <= 1e-9
    assert np.all(bad <= fz.upper) and np.all(bad >= fz.lower)
    assert fz.violated(fz.slack(bad), bad, TOL), "cone broken by 1e-3 passes"
    assert not fz.violated(fz.slack(bad), bad, 2e-3)
    ctrl.compiled.update(ctrl.state(q, cmd))
    (norm,) = [k for k in ctrl.compiled.constraints if isinstance(k, NormConstraint)]
    assert norm.violations(bad, TOL), "per-term check misses the broken cone"
    assert not norm.violations(dq, TOL)


@pytest.mark.parametrize("robot_name", SECTION_V_ROBOTS)
def test_fused_clip_keeps_the_joint_box(robot_name: str) -> None:
    """clip() puts any dq into the joint box exactly (q + dq within the limits), as JointLimits.clip."""
    r = robot(robot_name)
    ctrl = Controller(r, task("translate-gaze"))
    fz = ctrl.fused
    assert fz is not None
    rng = np.random.default_rng(5)
    (jl,) = ctrl.compiled.joint_limits
    for _ in range(5):
        q = random_q(r, rng)
        q[0] = r.upper[0] - 1e-9  # nearly at a limit: the exact clip matters
        cmd = random_command(rng)
        fz.load(q, cmd)
        ctrl.compiled.update(ctrl.state(q, cmd))
        dq = rng.normal(0.0, 50.0, r.n)
        d = fz.clip(dq)
        assert np.all(q + d <= r.upper) and np.all(q + d >= r.lower)
        assert np.all(d <= fz.upper) and np.all(d >= fz.lower)
        for box in ctrl.compiled.constraints:  # the per-term box rows hold as well
            if isinstance(box, JointLimits | JointLock):
                assert not box.violations(d, 1e-12), box.violations(d, 1e-12)
        if robot_name == "plrcm":  # one box term: the same clip as the per-term path
            np.testing.assert_array_equal(d, jl.clip(dq))
        else:  # locked joints stay in their band as well
            locked = r.locked
            assert np.all(np.abs(d[locked]) <= 1e-4)
