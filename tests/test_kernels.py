"""The compiled loops (ccmc/kernels.py, numba) against the numpy form of the same arithmetic.

``StepProblem(..., compiled_loops=True)`` runs :func:`ccmc.kernels.load` and
:func:`ccmc.kernels.post` (through :func:`ccmc.checker.check`); ``compiled_loops=False``
computes the same step data and checks with numpy (the reference here). Both must agree to rounding: the loaded problem data, the
checks of a solver's dq (clip, slack, active rows, residuals, nonlinear check), the
singular-value test, the polish of the direct Clarabel form, faults in the kernels' inputs,
and the relayout after changes between steps (weights, joint limits, bounds).
"""

from __future__ import annotations

import warnings
from functools import cache
from pathlib import Path

import numpy as np
import pytest
from shipped import fresh_robot, protocol, random_command, random_q, robot, task

from ccmc import Controller, Robot, StepResult, compile_task, kernels, load_robot, new_task
from ccmc.backends import kkt, make_backend
from ccmc.backends.base import Backend, SolveOutcome
from ccmc.backends.clarabel_direct import DirectForm
from ccmc.checker import Checked, active_names, check
from ccmc.compiler import CompiledTask
from ccmc.controller import VERIFY_TOL
from ccmc.layout import INFINITY
from ccmc.problem import StepProblem
from ccmc.spec.task import TaskSpec
from ccmc.terms import IntervalConstraint
from ccmc.terms.bound import constant_bound

pytest.importorskip(
    "numba",
    reason="ccmc.kernels needs numba for its compiled loops (pip install 'ccmc[fast]'); "
    "without it the step runs only its numpy form, which tests/test_problem.py covers",
)

try:
    import daqp  # noqa: F401

    HAVE_DAQP = True
except ImportError:
    HAVE_DAQP = False

NEEDS_DAQP = pytest.mark.skipif(
    not HAVE_DAQP, reason="backend 'daqp' needs the daqp package (import daqp failed): pip install 'ccmc[fast]'"
)

ROBOTS = ("plrcm", "plrcm-distal", "panda-laparoscope")
TASKS = ("translate-gaze", "zoom-gaze", "rotate-view", "pivot-gaze", "aim-laser-polygon", "aim-laser")
TABLE_I = ("translate-gaze", "zoom-gaze", "rotate-view", "pivot-gaze")
SECTION_V_ROBOTS = ("plrcm", "plrcm-distal")
DATA_RTOL = 1e-12
"""Loaded data agreement, relative to the largest finite entry of the numpy array."""
CHECK_TOL = 1e-9
"""Agreement of the checks after the solve (slack, residuals, nonlinear, achieved), absolute
on values of order 1 (relative to max(1, |value|))."""
LOADED = ("poses", "J", "T", "B", "V", "H", "f", "G", "h", "upper", "lower")
"""The arrays :meth:`StepProblem.load` fills (views into the buffers the kernels write)."""

PLANAR = (
    "name: planar\nredundant: true\njoints:\n  a: {lower: -3, upper: 3}\n  b: {lower: -3, upper: 3}\n"
    "chain:\n  - rz: a\n  - tx: 100\n  - rz: b\n  - tx: 100\nframes:\n  tip: {after: end}\n"
)
"""A planar 2-link arm (tests/test_faults.py): stretched (q = 0), its tip cannot move along x."""


# -- helpers ----------------------------------------------------------------------------------


@cache
def compiled_task(task_name: str, robot_name: str) -> CompiledTask:
    """The compiled task, shared by tests that only build problems from it (they change nothing)."""
    return compile_task(robot(robot_name), task(task_name))


def problem_of(compiled: CompiledTask, compiled_loops: bool) -> StepProblem:
    r = compiled.robot
    return StepProblem(
        compiled.terms, r.chain.copy(), compiled.frames, compiled.command_frame, r.limits, r.locked, compiled_loops
    )


def loops_pair(compiled: CompiledTask) -> tuple[StepProblem, StepProblem]:
    """(compiled loops, numpy) problems of one compiled task."""
    fast = problem_of(compiled, True)
    ref = problem_of(compiled, False)
    assert fast.compiled_loops, "numba is installed, yet the problem does not run the compiled loops"
    assert not ref.compiled_loops
    return fast, ref


def assert_rel(actual: np.ndarray, expected: np.ndarray, what: str, rtol: float = DATA_RTOL) -> None:
    """Agreement relative to the largest finite entry of ``expected``; entries at +-INFINITY
    (an absent bound) and non-finite ones must be the same exactly."""
    actual, expected = np.asarray(actual, dtype=float), np.asarray(expected, dtype=float)
    assert actual.shape == expected.shape, f"{what}: shape {actual.shape}, numpy {expected.shape}"
    special = ~np.isfinite(expected) | (np.abs(expected) >= 0.5 * INFINITY)
    np.testing.assert_array_equal(actual[special], expected[special], err_msg=f"{what}: absent bounds differ")
    if not np.any(~special):
        return
    a, e = actual[~special], expected[~special]
    scale = max(float(np.max(np.abs(e))), 1e-300)
    err = float(np.max(np.abs(a - e)))
    assert err <= rtol * scale, f"{what}: max |compiled - numpy| = {err:.3g} > {rtol:.0e} x {scale:.3g}"


def assert_close_abs(actual: float, expected: float, what: str, tol: float = CHECK_TOL) -> None:
    assert abs(actual - expected) <= tol * max(1.0, abs(expected)), f"{what}: compiled {actual!r}, numpy {expected!r}"


def assert_same_load(fast: StepProblem, ref: StepProblem, where: str) -> None:
    for name in LOADED:
        assert_rel(getattr(fast, name), getattr(ref, name), f"{where}: {name}")
    assert fast.outside == ref.outside, f"{where}: outside {fast.outside} (compiled), {ref.outside} (numpy)"
    assert len(fast.cones) == len(ref.cones)
    for i, (a, b) in enumerate(zip(fast.cones, ref.cones, strict=True)):
        assert_rel(a.J, b.J, f"{where}: cone {i} J")
        assert_rel(a.t, b.t, f"{where}: cone {i} t")
        assert_rel(np.array([a.eps]), np.array([b.eps]), f"{where}: cone {i} eps")


def assert_same_checks(a: Checked, b: Checked, where: str) -> None:
    """Compiled (``a``) and numpy (``b``) checks of the same dq agree."""
    np.testing.assert_array_equal(a.dq, b.dq, err_msg=f"{where}: clipped dq differs")
    assert a.slack.shape == b.slack.shape
    bounded = np.abs(b.slack) < 0.5 * INFINITY  # an absent bound's row has slack ~1e30 on both
    scale = max(1.0, float(np.max(np.abs(b.slack[bounded]), initial=0.0)))
    err = float(np.max(np.abs(a.slack[bounded] - b.slack[bounded]), initial=0.0))
    assert err <= CHECK_TOL * scale, f"{where}: slack differs by {err:.3g}"
    assert_rel(a.slack[~bounded], b.slack[~bounded], f"{where}: slack of unbounded rows")
    assert a.unverifiable == b.unverifiable, f"{where}: unverifiable {a.unverifiable} vs {b.unverifiable}"
    if a.unverifiable:
        return
    assert a.violated == b.violated, f"{where}: violated {a.violated} (compiled), {b.violated} (numpy)"
    assert a.residuals.keys() == b.residuals.keys(), f"{where}: residual names differ"
    for name, value in b.residuals.items():
        assert_close_abs(a.residuals[name], value, f"{where}: residual {name}")
    assert a.nonlinear.keys() == b.nonlinear.keys(), f"{where}: nonlinear names {a.nonlinear} vs {b.nonlinear}"
    for name, value in b.nonlinear.items():
        assert_close_abs(a.nonlinear[name], value, f"{where}: nonlinear {name}")
    assert a.achieved.shape == b.achieved.shape == (6,)
    for i in range(6):
        assert_close_abs(float(a.achieved[i]), float(b.achieved[i]), f"{where}: achieved[{i}]")
    assert a.active_rows is not None, f"{where}: the compiled path gave no active rows (numpy fallback?)"
    assert b.active_rows is None


# -- 1. kernels.load -------------------------------------------------------------------------


def test_numba_kernels_are_available() -> None:
    assert kernels.AVAILABLE, "numba imports, yet ccmc.kernels.AVAILABLE is False"


@pytest.mark.parametrize("robot_name", ROBOTS)
@pytest.mark.parametrize("task_name", TASKS)
def test_load_equals_numpy(task_name: str, robot_name: str) -> None:
    """kernels.load (FK, poses, body Jacobians, T, B, V, box, H, f) equals the numpy load
    at 10 random states and at a start outside the joint limits."""
    r = robot(robot_name)
    fast, ref = loops_pair(compiled_task(task_name, robot_name))
    rng = np.random.default_rng(101 + 7 * TASKS.index(task_name) + 61 * ROBOTS.index(robot_name))
    for k in range(10):
        q, cmd = random_q(r, rng), random_command(rng)
        where = f"{task_name} on {robot_name}, state #{k}"
        assert fast.load(q, cmd) is True
        assert ref.load(q, cmd) is True
        assert_same_load(fast, ref, where)
        assert fast.outside is False, f"{where}: q within the limits, yet outside"
    # a start 0.01 beyond the first joint's upper limit: the outside flag of both
    q = random_q(r, rng)
    q[0] = r.upper[0] + 0.01
    cmd, _ = protocol(task(task_name))
    assert fast.load(q, cmd) is True and ref.load(q, cmd) is True
    assert_same_load(fast, ref, f"{task_name} on {robot_name}, outside start")
    assert fast.outside is True and ref.outside is True


# -- 2. kernels.post (after) -------------------------------------------------------------------


def solver_dq(backend: Backend, fz: StepProblem) -> np.ndarray | None:
    """The backend's raw dq for the loaded step (None if it has none)."""
    outcome = backend.solve(fz)
    return outcome.dq if outcome.status == "optimal" else None


@pytest.mark.parametrize("robot_name", ROBOTS)
@pytest.mark.parametrize("task_name", TASKS)
def test_after_equals_numpy(task_name: str, robot_name: str) -> None:
    """The same dq gives the same checks on both paths: the clipped dq (exactly; q + dq
    within the limits), slack, violated, residuals, nonlinear check, J_c dq and active rows
    (from the kernel's active_rows and without them)."""
    r = robot(robot_name)
    compiled = compiled_task(task_name, robot_name)
    fast, ref = loops_pair(compiled)
    backend = make_backend("clarabel" if task_name == "aim-laser" or not HAVE_DAQP else "daqp", compiled)
    rng = np.random.default_rng(202 + 5 * TASKS.index(task_name) + 41 * ROBOTS.index(robot_name))
    named = 0
    for k in range(10):
        q, cmd = random_q(r, rng), random_command(rng)
        if k == 0:  # the protocol's start: the solver has an answer
            q, cmd = r.home.copy(), protocol(task(task_name))[0]
        assert fast.load(q, cmd) and ref.load(q, cmd)
        dqs = {"small": rng.normal(0.0, 0.05, r.n), "large": rng.normal(0.0, 50.0, r.n)}
        dq = solver_dq(backend, ref)
        if dq is not None:
            dqs["solver"] = dq
        assert k > 0 or dq is not None, f"{task_name} on {robot_name}: no solver answer at the protocol's start"
        for label, dq in dqs.items():
            where = f"{task_name} on {robot_name}, state #{k}, {label} dq"
            a = check(fast, q, dq, VERIFY_TOL, True, 1e-9)
            b = check(ref, q, dq, VERIFY_TOL, True, 1e-9)
            assert a is not None and b is not None
            assert_same_checks(a, b, where)
            if a.unverifiable:
                continue
            assert np.all(q + a.dq <= r.upper) and np.all(q + a.dq >= r.lower), f"{where}: q + dq leaves the limits"
            assert np.all(a.dq <= fast.upper) and np.all(a.dq >= fast.lower), f"{where}: dq leaves the box"
            names = active_names(fast, a, VERIFY_TOL)
            assert names == active_names(ref, b, VERIFY_TOL), f"{where}: active {names} vs numpy"
            n = r.n
            assert sorted(a.active_rows or []) == np.flatnonzero(np.abs(b.slack[2 * n :]) <= VERIFY_TOL).tolist()
            named += len(names)
        # without the nonlinear check: no FK of q + dq on either path
        a = check(fast, q, dqs["small"], VERIFY_TOL, False, 1e-9)
        b = check(ref, q, dqs["small"], VERIFY_TOL, False, 1e-9)
        assert a is not None and b is not None
        assert a.nonlinear == b.nonlinear == {}
        np.testing.assert_array_equal(a.dq, b.dq)
    assert named > 0, "no active row on any dq: the active-row comparison is vacuous"


# -- 3. Nonlinear check and singular-value test ------------------------------------------------


def _random_wide(rng: np.random.Generator, rows: int, cols: int, cond: float) -> np.ndarray:
    U, _, Vt = np.linalg.svd(rng.normal(size=(rows, cols)), full_matrices=False)
    s = np.logspace(0.0, -np.log10(cond), rows) * 10 ** rng.uniform(-3, 3)
    return (U * s) @ Vt


def test_extreme_singular_values_of_well_conditioned_matrices() -> None:
    rng = np.random.default_rng(31)
    for trial in range(200):
        rows = int(rng.integers(1, 7))
        cols = int(rng.integers(rows, 9))
        A = (
            rng.normal(size=(rows, cols)) * 10 ** rng.uniform(-3, 3)
            if trial % 2
            else _random_wide(rng, rows, cols, 1e3)
        )
        sv = np.linalg.svd(A, compute_uv=False)
        smin, smax = kernels._extreme_singular_values(A.copy())  # rotates its argument in place
        where = f"trial {trial}, {rows}x{cols}, singular values {sv}"
        assert abs(smax - sv[0]) <= 1e-10 * sv[0], f"{where}: largest {smax}"
        assert abs(smin - sv[-1]) <= 1e-10 * sv[-1], f"{where}: smallest {smin}"


def test_extreme_singular_values_of_near_singular_matrices() -> None:
    rng = np.random.default_rng(37)
    cases: list[np.ndarray] = []
    for trial in range(150):
        rows = int(rng.integers(2, 7))
        cols = int(rng.integers(rows, 9))
        kind = trial % 4
        if kind == 0:  # one row a combination of the others: rank rows - 1
            A = rng.normal(size=(rows, cols)) * 10 ** rng.uniform(-2, 2)
            A[-1] = rng.normal(size=rows - 1) @ A[:-1]
        elif kind == 1:  # a zero row (a frame that cannot move along one DOF)
            A = rng.normal(size=(rows, cols))
            A[int(rng.integers(rows))] = 0.0
        elif kind == 2:  # two equal rows
            A = rng.normal(size=(rows, cols))
            A[1] = A[0]
        else:  # condition number 1e12
            A = _random_wide(rng, rows, cols, 1e12)
        cases.append(A)
    cases += [np.zeros((2, 3)), np.array([[0.0, 0.0, 0.0], [1.0, 2.0, 3.0]]), np.array([[1.0, 2.0], [2.0, 4.0]])]
    for i, A in enumerate(cases):
        sv = np.linalg.svd(A, compute_uv=False)
        smin, smax = kernels._extreme_singular_values(A.copy())
        where = f"case {i}, {A.shape}, singular values {sv}"
        assert abs(smax - sv[0]) <= 1e-10 * sv[0], f"{where}: largest {smax}"
        assert abs(smin - sv[-1]) <= 1e-12 * sv[0], f"{where}: smallest {smin}"
        assert smin <= 1e-9 * max(1.0, smax), f"{where}: not singular to the controller's test"
    assert kernels._extreme_singular_values(np.array([[3.0, 4.0]])) == (5.0, 5.0)


def planar_robot(tmp_path: Path) -> Robot:
    path = tmp_path / "planar.yaml"
    path.write_text(PLANAR)
    return load_robot(path)


def planar_task(kind: str) -> TaskSpec:
    t = new_task("tip")
    t.add_objective("tip", weights=[1, 1, 0, 0, 0, 0])
    t.add_objective("joints", weights="L")
    t.add_constraint(kind, "tip", dofs="x y", bound=0.01)
    t.add_constraint("joint-limits")
    return t


PLANAR_STEPS = (
    (np.zeros(2), [0.0, 5.0, 0, 0, 0, 0], "singular"),  # along y: x moves by ~y^2 / L, unseen by J
    (np.zeros(2), [0.0, 0.1, 0, 0, 0, 0], "ok"),  # its x error is within the bound
    (np.array([0.3, 0.6]), [0.1, 0.0, 0, 0, 0, 0], "ok"),  # bent: not singular
)


def assert_same_status(fast: StepResult, ref: StepResult, where: str) -> None:
    assert fast.status == ref.status, (
        f"{where}: compiled {fast.status} ({fast.message}), numpy {ref.status} ({ref.message})"
    )
    assert fast.message == ref.message, f"{where}: compiled message {fast.message!r}, numpy {ref.message!r}"
    if not ref.moved:
        assert not np.any(fast.dq)


@pytest.mark.parametrize("backend", [pytest.param("daqp", marks=NEEDS_DAQP), "clarabel"])
def test_singular_frame_compiled_equals_numpy(tmp_path: Path, backend: str) -> None:
    """The stretched planar arm: the kernel's singular-value test finds the frame, and the
    fused controller holds with the same status and message as the per-term one."""
    r = planar_robot(tmp_path)
    t = planar_task("interval")
    fast = Controller(r, t, backend=backend)
    ref = Controller(r, t, backend=backend, compiled_loops=False)
    assert fast.problem.compiled_loops
    for i, (q, cmd, status) in enumerate(PLANAR_STEPS):
        a, b = fast.step(q, cmd), ref.step(q, cmd)
        assert_same_status(a, b, f"step {i}")
        assert b.status == status, f"step {i}: numpy {b.status} ({b.message})"
    assert "frame 'tip' is singular" in fast.step(*PLANAR_STEPS[0][:2]).message
    # the kernel itself: a motion along y at the stretched pose breaks the x bound by FK
    fz = fast.problem
    assert fz.load(np.zeros(2), np.array([0.0, 5.0, 0, 0, 0, 0]))
    dq = np.array([0.0, 0.05])
    checked = check(fz, np.zeros(2), dq, VERIFY_TOL, True, 1e-9)
    assert checked is not None and checked.singular is not None and "frame 'tip'" in checked.singular
    assert checked.nonlinear["interval tip"] > VERIFY_TOL
    sv = np.linalg.svd(fz.J[fz.layout.frame_rows("tip")][:2], compute_uv=False)
    smin, smax = fz._fv["sv"]
    assert abs(smax - sv[0]) <= 1e-10 * sv[0] and abs(smin - sv[-1]) <= 1e-12 * sv[0], (fz._fv["sv"], sv)
    # no singular test asked for: none reported, the nonlinear check the same as numpy's
    unchecked = check(fz, np.zeros(2), dq, VERIFY_TOL, True, None)
    assert unchecked is not None and unchecked.singular is None
    assert unchecked.nonlinear["interval tip"] == pytest.approx(checked.nonlinear["interval tip"], abs=CHECK_TOL)


def test_singular_frame_with_a_norm_constraint_compiled_equals_numpy(tmp_path: Path) -> None:
    """The same planar arm with a norm (cone) bound on the tip's x, y: the actual motion
    breaks it by FK at a singular frame, so the step cannot be verified on either path."""
    r = planar_robot(tmp_path)
    t = planar_task("norm")
    fast = Controller(r, t, backend="clarabel")
    ref = Controller(r, t, backend="clarabel", compiled_loops=False)
    assert fast.problem.compiled_loops and fast.problem.cones
    for i, (q, cmd, status) in enumerate(PLANAR_STEPS):
        a, b = fast.step(q, cmd), ref.step(q, cmd)
        assert b.status == status, f"step {i}: numpy {b.status} ({b.message})"
        assert_same_status(a, b, f"step {i}")


def test_singular_tol_none_moves_on_both_paths(tmp_path: Path) -> None:
    """With the singular test off, the broken nonlinear check does not hold the step."""
    r = planar_robot(tmp_path)
    t = planar_task("interval")
    fast = Controller(r, t, singular_tol=None)
    ref = Controller(r, t, singular_tol=None, compiled_loops=False)
    q, cmd, _ = PLANAR_STEPS[0]
    a, b = fast.step(q, cmd), ref.step(q, cmd)
    assert_same_status(a, b, "singular_tol=None")
    assert b.moved
    assert a.nonlinear["interval tip"] == pytest.approx(b.nonlinear["interval tip"], abs=1e-6)
    assert a.nonlinear["interval tip"] > VERIFY_TOL


def test_broken_nonlinear_check_at_a_regular_frame_moves_on_both_paths() -> None:
    """A 40 mm step of translate-gaze breaks the 0.001 bounds by FK, at a regular gaze frame:
    no singular frame on the compiled path, ok and the same nonlinear values on both."""
    r = robot("plrcm")
    t = task("translate-gaze")
    fast = Controller(r, t)
    ref = Controller(r, t, compiled_loops=False)
    assert fast.problem.compiled_loops
    q = np.zeros(r.n)
    cmd = np.array([40.0, 0, 0, 0, 0, 0])
    a, b = fast.step(q, cmd), ref.step(q, cmd)
    assert_same_status(a, b, "40 mm step")
    assert a.ok
    assert a.nonlinear["interval gaze"] > 1e-3
    for name, value in b.nonlinear.items():
        assert a.nonlinear[name] == pytest.approx(value, abs=1e-6), name
    fz = fast.problem
    assert fz.load(q, cmd)
    checked = check(fz, q, a.dq, VERIFY_TOL, True, 1e-9)
    assert checked is not None and checked.singular is None


@pytest.mark.parametrize("backend", [pytest.param("daqp", marks=NEEDS_DAQP), "clarabel"])
def test_singular_frame_whose_constraints_hold_moves_on_both_paths(backend: str) -> None:
    """plrcm-distal: the tool tip sits at the RCM (rank-deficient translation rows) and its
    envelope holds exactly; the compiled test must not hold these steps."""
    r = robot("plrcm-distal")
    t = task("aim-laser-polygon")
    cmd, steps = protocol(t)
    fast = Controller(r, t, backend=backend)
    ref = Controller(r, t, backend=backend, compiled_loops=False)
    assert fast.problem.compiled_loops
    q = np.zeros(r.n)
    for i in range(steps):
        a, b = fast.step(q, cmd), ref.step(q, cmd)
        assert_same_status(a, b, f"step {i + 1}")
        assert b.ok, f"step {i + 1}: {b.status} ({b.message})"
        q = q + b.dq


# -- 4. Polish of the direct Clarabel form -----------------------------------------------------


@pytest.mark.slow
@NEEDS_DAQP
@pytest.mark.parametrize("robot_name", SECTION_V_ROBOTS)
@pytest.mark.parametrize("task_name", TABLE_I)
def test_polished_clarabel_steps_equal_daqp_on_section_v_runs(task_name: str, robot_name: str) -> None:
    """Clarabel (warm start first, the default), clarabel without the warm start (quick solve +
    polish) and daqp give the same status on every step and the same dq to 1e-9 on every moving
    step; the polish answers > 90% of them, and the warm start most."""
    r = robot(robot_name)
    t = task(task_name)
    cmd, steps = protocol(t)
    warm = Controller(r, t, backend="clarabel")
    fast = Controller(r, t, backend="clarabel", warm_kkt=False)
    exact = Controller(r, t, backend="daqp", warm_kkt=False)
    for c in (warm, fast, exact):
        assert c.problem.compiled_loops
    q = np.zeros(r.n)
    moving = 0
    for i in range(steps):
        b = exact.step(q, cmd)
        for name, c in (("warm clarabel", warm), ("clarabel", fast)):
            a = c.step(q, cmd)
            where = f"{task_name} on {robot_name}, step {i + 1}, {name}"
            assert a.status == b.status, f"{where}: {a.status} ({a.message}), daqp {b.status} ({b.message})"
            if b.moved:
                err = float(np.max(np.abs(a.dq - b.dq)))
                scale = max(1.0, float(np.linalg.norm(b.dq)))
                assert err <= 1e-9 * scale, f"{where}: |dq - dq_daqp| = {err:.3g}"
                assert a.active == b.active, f"{where}: active {a.active} vs {b.active}"
        moving += b.moved
        q = q + b.dq
    assert moving >= 60
    assert warm.backend.certified > 0.5 * moving  # type: ignore[attr-defined]
    polished = fast.backend.polished  # type: ignore[attr-defined]
    assert polished > 0.9 * moving, f"polished {polished} of {moving} moving steps"


@NEEDS_DAQP
@pytest.mark.parametrize(
    ("task_name", "robot_name"),
    [("translate-gaze", "plrcm"), ("aim-laser-polygon", "plrcm-distal"), ("zoom-gaze", "panda-laparoscope")],
)
def test_direct_form_refresh_and_polish_equal_numpy(task_name: str, robot_name: str) -> None:
    """DirectForm on the compiled loops (kernels.direct_refresh, kernels.polish) and on numpy:
    the same Clarabel data; from one quick interior-point answer the same polished dq,
    which is DAQP's optimum."""
    import clarabel

    from ccmc.backends.clarabel_backend import ClarabelBackend

    r = robot(robot_name)
    compiled = compiled_task(task_name, robot_name)
    fast, ref = loops_pair(compiled)
    form_c, form_n = DirectForm(fast), DirectForm(ref)
    settings = ClarabelBackend(compiled).quick_settings
    daqp_backend = make_backend("daqp", compiled)
    rng = np.random.default_rng(404 + len(task_name))
    both = 0
    for k in range(6):
        q, cmd = random_q(r, rng), random_command(rng)
        if k == 0:
            q, cmd = np.zeros(r.n), protocol(task(task_name))[0]
        where = f"{task_name} on {robot_name}, state #{k}"
        assert fast.load(q, cmd) and ref.load(q, cmd)
        form_c.refresh()
        form_n.refresh()
        assert_rel(form_c._AT, form_n._AT, f"{where}: A")
        assert_rel(form_c.b, form_n.b, f"{where}: b")
        assert_rel(form_c.q, form_n.q, f"{where}: q")
        solution = clarabel.DefaultSolver(*form_n.matrices(), form_n.cones(), settings).solve()
        if str(solution.status) not in ("Solved", "AlmostSolved"):
            continue
        x_c = form_c.polish(solution.z, solution.s)
        x_n = form_n.polish(solution.z, solution.s)
        outcome = daqp_backend.solve(ref)
        assert outcome.status == "optimal" and outcome.dq is not None
        scale = max(1.0, float(np.linalg.norm(outcome.dq)))
        if x_n is not None:  # the numpy polish certified the guess: the kernel (which also corrects it) does too
            assert x_c is not None, f"{where}: numpy polished, the kernel did not"
            assert float(np.max(np.abs(x_c - x_n))) <= 1e-9 * scale, f"{where}: {x_c} vs {x_n}"
            both += 1
        if x_c is not None:
            assert float(np.max(np.abs(x_c - outcome.dq))) <= 1e-9 * scale, f"{where}: polish {x_c} vs daqp"
    assert both >= 3, f"both polishes certified only {both} of 6 states"


def _polish(
    G: np.ndarray, b: np.ndarray, z: list[float], s: list[float], q: np.ndarray, rows: np.ndarray | None = None
) -> tuple[bool, np.ndarray]:
    """kkt.polish on min 1/2 |x|^2 + q'x s.t. rows x <= b (rows[:m] = G)."""
    n = len(q)
    rows = np.zeros((len(G), n)) if rows is None else rows
    x = np.full(n, -7.0)
    ok = kkt.polish(np.eye(n), q, rows, G, b, np.array(z, dtype=float), np.array(s, dtype=float), 1.0, x)
    return bool(ok), x


# min 1/2 |x - (2, 2)|^2 s.t. x1 <= 1, x2 <= 1, x1 + x2 <= 3: x = (1, 1), rows 0 and 1 active
Q_CORNER = np.array([-2.0, -2.0])
G_CORNER = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])
B_CORNER = np.array([1.0, 1.0, 3.0])


@pytest.mark.parametrize(
    ("z", "s"),
    [
        ([1.0, 1.0, 0.0], [0.0, 0.0, 1.0]),  # the right guess
        ([1.0, 0.0, 0.0], [0.0, 1.0, 1.0]),  # misses row 1: x = (1, 2) breaks it, the correction adds it
        ([0.0, 0.0, 0.0], [1.0, 1.0, 1.0]),  # guesses nothing: two corrections add both rows
        (
            [1.0, 1.0, 1e-9],
            [0.0, 0.0, 0.0],
        ),  # a tiny dual on row 2: the first guess (1e-6 of the largest) leaves it out
    ],
    ids=["right", "missing-row", "empty", "tiny-dual"],
)
def test_polish_kernel_finds_the_corner(z: list[float], s: list[float]) -> None:
    ok, x = _polish(G_CORNER, B_CORNER, z, s, Q_CORNER)
    assert ok
    np.testing.assert_allclose(x, [1.0, 1.0], rtol=0, atol=1e-12)


def test_polish_kernel_drops_a_wrong_row() -> None:
    """min 1/2 |x - (2, 0)|^2 s.t. x1 <= 1, x2 <= 0.5: x = (1, 0). Guessed active, x2 <= 0.5
    has multiplier -0.5: the correction drops it."""
    G = np.array([[1.0, 0.0], [0.0, 1.0]])
    b = np.array([1.0, 0.5])
    ok, x = _polish(G, b, [1.0, 1.0], [0.0, 0.0], np.array([-2.0, 0.0]))
    assert ok
    np.testing.assert_allclose(x, [1.0, 0.0], rtol=0, atol=1e-12)


def test_polish_kernel_keeps_the_box_rows_after_g() -> None:
    """``rows`` holds the box rows after the m rows of G (DirectForm's layout): only G is
    copied in. min 1/2 |x - (2, 2)|^2 s.t. x1 + x2 <= 3 (G), x1 <= 1 (box): x = (1, 2)."""
    G = np.array([[1.0, 1.0]])
    rows = np.array([[0.0, 0.0], [1.0, 0.0]])
    b = np.array([3.0, 1.0])
    ok, x = _polish(G, b, [1.0, 1.0], [0.0, 0.0], Q_CORNER, rows=rows)
    assert ok
    np.testing.assert_allclose(x, [1.0, 2.0], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(rows, [[1.0, 1.0], [1.0, 0.0]])


@pytest.mark.parametrize(
    ("G", "b", "z", "s"),
    [
        (G_CORNER, B_CORNER, [1.0, 1.0, 1.0], [0.0, 0.0, 0.0]),  # 3 active rows on 2 variables
        (np.array([[1.0, 0.0], [1.0, 0.0]]), np.array([1.0, 1.0]), [1.0, 1.0], [0.0, 0.0]),  # singular KKT
    ],
    ids=["too-many-rows", "dependent-rows"],
)
def test_polish_kernel_refuses_what_it_cannot_certify(
    G: np.ndarray, b: np.ndarray, z: list[float], s: list[float]
) -> None:
    ok, x = _polish(G, b, z, s, Q_CORNER)
    assert not ok
    np.testing.assert_array_equal(x, [-7.0, -7.0])  # x is left alone


# -- 5. Faults in the kernels' inputs -----------------------------------------------------------


def _bad_dq(kind: str, n: int) -> np.ndarray:
    dq = np.zeros(n)
    if kind == "all-nan":
        dq[:] = np.nan
    elif kind == "one-nan":
        dq[3] = np.nan
    elif kind == "plus-inf":
        dq[0] = np.inf
    else:
        dq[-1] = -np.inf
    return dq


BAD_DQ = ("all-nan", "one-nan", "plus-inf", "minus-inf")


@pytest.mark.parametrize("kind", BAD_DQ)
def test_after_refuses_a_non_finite_dq_on_both_paths(kind: str) -> None:
    r = robot("plrcm")
    fast, ref = loops_pair(compiled_task("translate-gaze", "plrcm"))
    q = np.zeros(r.n)
    cmd = np.array([1.0, 0, 0, 0, 0, 0])
    assert fast.load(q, cmd) and ref.load(q, cmd)
    dq = _bad_dq(kind, r.n)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no numpy warning either
        a = check(fast, q, dq, VERIFY_TOL, True, 1e-9)
        b = check(ref, q, dq, VERIFY_TOL, True, 1e-9)
    # None: the controller holds (solver-error); clipping an infinite dq would make it finite
    assert a is None and b is None
    # and the kernel still works on the next dq
    dq = 0.01 * np.arange(r.n)
    a, b = check(fast, q, dq, VERIFY_TOL, True, 1e-9), check(ref, q, dq, VERIFY_TOL, True, 1e-9)
    assert a is not None and b is not None
    assert_same_checks(a, b, "next dq")


class Scripted(Backend):
    """A backend that returns what the test wants (tests/test_faults.py's Scripted)."""

    name = "scripted"

    def __init__(self, outcome: SolveOutcome) -> None:
        self.outcome = outcome

    def solve(self, problem: object = None) -> SolveOutcome:
        return self.outcome


@pytest.mark.parametrize("loops", [True, False], ids=["compiled", "numpy"])
@pytest.mark.parametrize("kind", BAD_DQ)
def test_controller_holds_on_a_non_finite_solver_dq(kind: str, loops: bool) -> None:
    """A backend returning a non-finite dq: solver-error and no motion, on both paths."""
    r = robot("plrcm")
    c = Controller(r, task("translate-gaze"), compiled_loops=loops)
    assert c.problem.compiled_loops == loops
    c.backend = Scripted(SolveOutcome("optimal", _bad_dq(kind, r.n)))
    res = c.step(np.zeros(r.n), [1.0, 0, 0, 0, 0, 0])
    assert res.status == "solver-error", f"{kind}: {res.status} ({res.message}), dq {res.dq}"
    assert "non-finite" in res.message
    assert not res.moved and not np.any(res.dq)


def test_controller_does_not_move_on_an_infinite_solver_dq() -> None:
    """Joint objective and limits only: an infinite dq clipped into the joint box meets every
    constraint, so only the finiteness check can stop it."""
    r = robot("plrcm")
    t = new_task("gaze")
    t.add_objective("joints", weights="L")
    t.add_constraint("joint-limits")
    c = Controller(r, t)
    assert c.problem.compiled_loops
    c.backend = Scripted(SolveOutcome("optimal", _bad_dq("plus-inf", r.n)))
    res = c.step(np.zeros(r.n), [1.0, 0, 0, 0, 0, 0])
    assert not res.moved, f"the robot moves by {res.dq} (status {res.status}) on a dq of [inf, 0, ...]"
    assert res.status == "solver-error"


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # numpy's FK overflows on the reference path
def test_non_finite_kinematics_on_both_paths() -> None:
    """q = 1e308 on every joint: the FK overflows; kernels.load says so and the fused
    controller holds with the per-term one's status and message."""
    r = robot("plrcm")
    fast, ref = loops_pair(compiled_task("translate-gaze", "plrcm"))
    q = np.full(r.n, 1e308)
    cmd = np.array([1.0, 0, 0, 0, 0, 0])
    assert fast.load(q, cmd) is False
    assert ref.load(q, cmd) is False
    t = task("translate-gaze")
    a = Controller(r, t).step(q, cmd)
    b = Controller(r, t, compiled_loops=False).step(q, cmd)
    assert_same_status(a, b, "q = 1e308")
    assert b.status == "invalid-input" and "within ±1e+09" in b.message  # refused before any FK


# -- 6. Relayout ------------------------------------------------------------------------------


def assert_relayout(
    fast: StepProblem, ref: StepProblem, q: np.ndarray, cmd: np.ndarray, where: str, compiled: CompiledTask
) -> None:
    """After a change (and the relayout the controller does): the compiled load still writes
    into the same buffers and equals the numpy load and a problem built anew."""
    F64, I64 = fast._F64, fast._I64
    for p in (fast, ref):
        p.relayout(compiled.robot.limits)
    assert fast.load(q, cmd) and ref.load(q, cmd)
    assert fast._F64 is F64 and fast._I64 is I64, f"{where}: the kernels' buffers were replaced"
    for name in ("R_J", "R_T", "B", "V", "H"):
        assert np.shares_memory(getattr(fast, name), F64), f"{where}: {name} is no view of the kernels' buffer"
    assert_same_load(fast, ref, where)
    fresh = problem_of(compiled, True)
    assert fresh.load(q, cmd)
    assert_same_load(fast, fresh, f"{where} (vs a new problem)")


@pytest.mark.parametrize(
    ("task_name", "objective", "weights"),
    [("translate-gaze", "gaze", ["H", "H", "H", "L", "L", "L"]), ("rotate-view", "joints", 0.001)],
)
def test_set_weights_relayout(task_name: str, objective: str, weights: object) -> None:
    r = robot("plrcm")
    t = task(task_name)
    ctrl = Controller(r, t)
    fast, ref = loops_pair(ctrl.compiled)
    rng = np.random.default_rng(606)
    q, cmd = random_q(r, rng), random_command(rng)
    assert fast.load(q, cmd) and ref.load(q, cmd)
    H0 = fast.H.copy()
    ctrl.set_weights(objective, weights)  # type: ignore[arg-type]
    assert_relayout(fast, ref, q, cmd, f"{task_name} after set_weights({objective!r}, {weights!r})", ctrl.compiled)
    assert float(np.max(np.abs(fast.H - H0))) > 1e-6 * float(np.max(np.abs(H0))), "the weights did not change H"
    # the controller steps as the cvxpy reference with the same weights
    per_term = Controller(r, t, backend="cvxpy")
    per_term.set_weights(objective, weights)  # type: ignore[arg-type]
    a, b = ctrl.step(q, cmd), per_term.step(q, cmd)
    assert_same_status(a, b, "after set_weights")
    assert float(np.max(np.abs(a.dq - b.dq))) <= 1e-6 * max(1.0, float(np.linalg.norm(b.dq)))


@pytest.mark.parametrize("side", ["upper", "lower"])
def test_new_joint_limits_relayout(side: str) -> None:
    """robot.upper / robot.lower replaced by a new array: margins, the kernel's clip limits
    (hi_q / lo_q) and the clip itself follow on both paths."""
    r = fresh_robot("plrcm")  # its own robot: the limits change
    compiled = compile_task(r, task("translate-gaze"))
    fast, ref = loops_pair(compiled)
    q = np.zeros(r.n)
    cmd = np.array([1.0, 0, 0, 0, 0, 0])
    assert fast.load(q, cmd) and ref.load(q, cmd)
    j = 2  # d3, prismatic, +-100 mm
    if side == "upper":
        limits = r.upper.copy()
        limits[j] = q[j] + 0.25
        r.upper = limits
    else:
        limits = r.lower.copy()
        limits[j] = q[j] - 0.25
        r.lower = limits
    assert_relayout(fast, ref, q, cmd, f"new {side} limit", compiled)
    margin = fast.upper[j] if side == "upper" else -fast.lower[j]
    assert margin == pytest.approx(0.25, abs=1e-12)
    buf = fast._hi_q if side == "upper" else fast._lo_q
    assert buf[j] == limits[j]
    dq = np.zeros(r.n)
    dq[j] = 10.0 if side == "upper" else -10.0
    a, b = check(fast, q, dq, VERIFY_TOL, True, 1e-9), check(ref, q, dq, VERIFY_TOL, True, 1e-9)
    assert a is not None and b is not None
    np.testing.assert_array_equal(a.dq, b.dq)
    assert r.lower[j] <= q[j] + a.dq[j] <= r.upper[j]
    assert abs(a.dq[j]) == pytest.approx(0.25, abs=1e-12)


def test_replaced_bound_relayout() -> None:
    """An interval constraint's bound replaced between steps (a stage's new bound)."""
    r = robot("plrcm")
    compiled = compile_task(r, task("translate-gaze"))
    fast, ref = loops_pair(compiled)
    q = np.zeros(r.n)
    cmd = np.array([1.0, 0, 0, 0, 0, 0])
    assert fast.load(q, cmd) and ref.load(q, cmd)
    h0 = fast.h.copy()
    term = compiled.constraint("interval gaze #2")
    assert isinstance(term, IntervalConstraint)
    term.upper = constant_bound(np.full(3, 1e-5))
    term.lower = -term.upper
    assert_relayout(fast, ref, q, cmd, "new interval bound", compiled)
    assert not np.allclose(fast.h, h0), "the bound did not change h"
    assert np.any(np.isclose(fast.h, 1e-5, rtol=0, atol=1e-15))
