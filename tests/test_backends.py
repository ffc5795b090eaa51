"""Every backend against the reference (cvxpy ``Problem.solve()``) on the Section V runs (issue 5).

The 8 runs: the four Table II tasks x the 8-axis PLRCM and its 5-axis distal variant, from
q = 0 with the task's protocol command for its protocol steps, integrating q <- q + dq. On
every step each backend must give the reference's status and its dq to 1e-6 relative to
max(1, |dq|).
"""

from __future__ import annotations

import importlib.util
from functools import cache
from pathlib import Path

import cvxpy as cp
import numpy as np
import pytest
import scipy.sparse as sp

from ccmc.backends import BACKENDS, DEFAULT_BACKEND, make_backend
from ccmc.backends.canonical import CanonicalMap
from ccmc.compiler import compile_task
from ccmc.controller import Controller
from ccmc.errors import CcmcError, InputError
from ccmc.robot import Robot
from ccmc.robot_file import load_robot
from ccmc.task import load_task

ROOT = Path(__file__).resolve().parent.parent
TASKS = ("translate-gaze", "zoom-gaze", "rotate-view", "pivot-gaze")
ROBOTS = ("plrcm", "plrcm-distal")
NEEDS_DAQP = pytest.mark.skipif(
    importlib.util.find_spec("daqp") is None, reason="backend 'daqp' needs the daqp package: pip install 'ccmc[fast]'"
)
FAST = ("clarabel", pytest.param("daqp", marks=NEEDS_DAQP))
TOL = 1e-6


@cache
def robot(name: str) -> Robot:
    return load_robot(ROOT / "robots" / f"{name}.yaml")


@cache
def reference_run(task_name: str, robot_name: str) -> tuple[list[np.ndarray], list[np.ndarray], list[str]]:
    """The reference backend's run: q before each step, dq, status."""
    task = load_task(ROOT / "tasks" / f"{task_name}.yaml")
    assert task.spec.protocol is not None
    ctrl = Controller(robot(robot_name), task, backend="cvxpy")
    cmd = np.asarray(task.spec.protocol.command, dtype=float)
    q = np.zeros(ctrl.robot.n)
    qs, dqs, statuses = [], [], []
    for _ in range(task.spec.protocol.steps):
        result = ctrl.step(q, cmd)
        qs.append(q)
        dqs.append(result.dq)
        statuses.append(result.status)
        q = q + result.dq
    return qs, dqs, statuses


def compare(task_name: str, robot_name: str, backend: str) -> None:
    qs, dqs, statuses = reference_run(task_name, robot_name)
    task = load_task(ROOT / "tasks" / f"{task_name}.yaml")
    assert task.spec.protocol is not None
    ctrl = Controller(robot(robot_name), task, backend=backend)
    cmd = np.asarray(task.spec.protocol.command, dtype=float)
    for i, (q, dq_ref, status_ref) in enumerate(zip(qs, dqs, statuses, strict=True)):
        result = ctrl.step(q, cmd)
        assert result.status == status_ref, f"step {i + 1}: {backend} {result.status} ({result.message}), reference {status_ref}"
        err = float(np.max(np.abs(result.dq - dq_ref)))
        scale = max(1.0, float(np.linalg.norm(dq_ref)))
        assert err <= TOL * scale, f"step {i + 1}: |dq - dq_ref| = {err:.3g} > {TOL * scale:.3g}"


@pytest.mark.parametrize("backend", FAST)
@pytest.mark.parametrize("robot_name", ROBOTS)
@pytest.mark.parametrize("task_name", TASKS)
def test_backend_agrees_with_reference_on_section_v_runs(task_name: str, robot_name: str, backend: str) -> None:
    compare(task_name, robot_name, backend)


def test_section_v_runs_cover_an_infeasible_status() -> None:
    # pivot-gaze on the 8-axis robot reaches a joint limit: statuses other than 'ok' are compared too
    assert "infeasible" in reference_run("pivot-gaze", "plrcm")[2]


def test_clarabel_agrees_on_a_cone_constraint() -> None:
    compare("aim-laser", "plrcm", "clarabel")


@NEEDS_DAQP
def test_daqp_agrees_on_the_polygon_variant() -> None:
    compare("aim-laser-polygon", "plrcm", "daqp")


@NEEDS_DAQP
def test_daqp_refuses_a_norm_constraint_and_says_what_to_use() -> None:
    task = load_task(ROOT / "tasks" / "aim-laser.yaml")
    with pytest.raises(CcmcError) as info:
        Controller(robot("plrcm"), task, backend="daqp")
    message = str(info.value)
    assert "'beam'" in message and "kind: norm" in message
    assert "polygon" in message and "clarabel" in message


def test_unknown_backend_lists_the_backends() -> None:
    task = load_task(ROOT / "tasks" / "translate-gaze.yaml")
    with pytest.raises(InputError, match=r"backend 'clarabl' does not exist .*did you mean 'clarabel'.*cvxpy, clarabel, daqp"):
        Controller(robot("plrcm"), task, backend="clarabl")


def test_registry_names_and_default() -> None:
    assert set(BACKENDS) == {"cvxpy", "clarabel", "daqp"}
    assert DEFAULT_BACKEND == "clarabel"


@NEEDS_DAQP
def test_unknown_solver_option_is_an_input_error() -> None:
    compiled = compile_task(robot("plrcm"), load_task(ROOT / "tasks" / "translate-gaze.yaml"))
    with pytest.raises(InputError, match="'tol_gapp' is not a Clarabel setting"):
        make_backend("clarabel", compiled, tol_gapp=1e-9)
    with pytest.raises(InputError, match="unknown daqp option"):
        make_backend("daqp", compiled, tolerance=1e-9)


@pytest.mark.parametrize("task_name", ["translate-gaze", "zoom-gaze", "aim-laser", "aim-laser-polygon"])
def test_canonical_map_reproduces_cvxpy_problem_data(task_name: str) -> None:
    compiled = compile_task(robot("plrcm"), load_task(ROOT / "tasks" / f"{task_name}.yaml"))
    mapping = CanonicalMap(compiled)
    rng = np.random.default_rng(5)
    for _ in range(3):
        for p in compiled.problem.parameters():
            p.value = rng.uniform(0.1, 2.0, p.shape) if p.shape else rng.uniform(0.1, 2.0)
        data, _, _ = compiled.problem.get_problem_data(cp.CLARABEL)
        P, q, A, b = mapping.matrices()
        np.testing.assert_array_equal(P.toarray(), sp.triu(data["P"]).toarray())
        np.testing.assert_array_equal(q, data["c"])
        np.testing.assert_array_equal(A.toarray(), data["A"].toarray())
        np.testing.assert_array_equal(b, data["b"])
        assert A.nnz == mapping.A_pattern.nnz  # explicit zeros kept: a fixed pattern


def test_clarabel_updates_one_solver_in_place() -> None:
    qs, _, _ = reference_run("translate-gaze", "plrcm")
    task = load_task(ROOT / "tasks" / "translate-gaze.yaml")
    ctrl = Controller(robot("plrcm"), task, backend="clarabel")
    for q in qs[:10]:
        ctrl.step(q, [1, 0, 0, 0, 0, 0])
    assert ctrl.backend.rebuilds == 1  # type: ignore[attr-defined]
    assert ctrl.backend.iterations > 0  # type: ignore[attr-defined]


@NEEDS_DAQP
def test_daqp_result_is_not_overwritten_by_the_next_step() -> None:
    qs, _, _ = reference_run("translate-gaze", "plrcm-distal")
    task = load_task(ROOT / "tasks" / "translate-gaze.yaml")
    ctrl = Controller(robot("plrcm-distal"), task, backend="daqp")
    first = ctrl.step(qs[0], [1, 0, 0, 0, 0, 0])
    kept = first.dq.copy()
    ctrl.step(qs[5], [0, 1, 0, 0, 0, 0])
    np.testing.assert_array_equal(first.dq, kept)


def test_clarabel_per_term_path_solves_exactly_as_the_reference() -> None:
    # same canonical data, same settings: the same dq to the last bit on a Section V run
    qs, dqs, _ = reference_run("zoom-gaze", "plrcm")
    task = load_task(ROOT / "tasks" / "zoom-gaze.yaml")
    ctrl = Controller(robot("plrcm"), task, backend="clarabel", fused=False)
    for q, dq_ref in list(zip(qs, dqs, strict=True))[:30]:
        np.testing.assert_array_equal(ctrl.step(q, [0, 0, 1, 0, 0, 0]).dq, dq_ref)


def test_clarabel_fast_settings_still_agree() -> None:
    from ccmc.backends.clarabel_backend import FAST_SETTINGS

    qs, dqs, statuses = reference_run("rotate-view", "plrcm")
    task = load_task(ROOT / "tasks" / "rotate-view.yaml")
    ctrl = Controller(robot("plrcm"), task, backend="clarabel", **FAST_SETTINGS)
    for q, dq_ref, status in zip(qs, dqs, statuses, strict=True):
        result = ctrl.step(q, [0, 0, 0, 0, 0, 0.01])
        assert result.status == status
        assert float(np.max(np.abs(result.dq - dq_ref))) <= TOL * max(1.0, float(np.linalg.norm(dq_ref)))
