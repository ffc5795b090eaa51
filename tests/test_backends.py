"""Every backend against the reference (cvxpy ``Problem.solve()``) on the Section V runs (issue 5).

The 8 runs: the four Table II tasks x the 8-axis PLRCM and its 5-axis distal variant, from
q = 0 with the task's protocol command for its protocol steps, integrating q <- q + dq. On
every step each backend must give the reference's status and its dq to 1e-6 relative to
max(1, |dq|).
"""

from __future__ import annotations

import importlib.util
from functools import cache

import numpy as np
import pytest
import shipped
from shipped import robot

from ccmc.backends import BACKENDS, DEFAULT_BACKEND, make_backend
from ccmc.compiler import compile_task
from ccmc.controller import Controller
from ccmc.errors import CcmcError, InputError

TASKS = ("translate-gaze", "zoom-gaze", "rotate-view", "pivot-gaze")
ROBOTS = ("plrcm", "plrcm-distal")
NEEDS_DAQP = pytest.mark.skipif(
    importlib.util.find_spec("daqp") is None, reason="backend 'daqp' needs the daqp package: pip install 'ccmc[fast]'"
)
FAST = ("clarabel", pytest.param("daqp", marks=NEEDS_DAQP))
TOL = 1e-6


@cache
def reference_run(task_name: str, robot_name: str) -> tuple[list[np.ndarray], list[np.ndarray], list[str]]:
    """The reference backend's run: q before each step, dq, status."""
    task = shipped.task(task_name)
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
    task = shipped.task(task_name)
    assert task.spec.protocol is not None
    ctrl = Controller(robot(robot_name), task, backend=backend)
    cmd = np.asarray(task.spec.protocol.command, dtype=float)
    for i, (q, dq_ref, status_ref) in enumerate(zip(qs, dqs, statuses, strict=True)):
        result = ctrl.step(q, cmd)
        assert result.status == status_ref, f"step {i + 1}: {backend} {result.status} ({result.message}), reference {status_ref}"
        err = float(np.max(np.abs(result.dq - dq_ref)))
        scale = max(1.0, float(np.linalg.norm(dq_ref)))
        assert err <= TOL * scale, f"step {i + 1}: |dq - dq_ref| = {err:.3g} > {TOL * scale:.3g}"


@pytest.mark.slow
@pytest.mark.parametrize("backend", FAST)
@pytest.mark.parametrize("robot_name", ROBOTS)
@pytest.mark.parametrize("task_name", TASKS)
def test_backend_agrees_with_reference_on_section_v_runs(task_name: str, robot_name: str, backend: str) -> None:
    compare(task_name, robot_name, backend)


@pytest.mark.slow
def test_section_v_runs_cover_an_infeasible_status() -> None:
    # pivot-gaze on the 8-axis robot reaches a joint limit: statuses other than 'ok' are compared too
    assert "infeasible" in reference_run("pivot-gaze", "plrcm")[2]


@pytest.mark.slow
def test_clarabel_agrees_on_a_cone_constraint() -> None:
    compare("aim-laser", "plrcm", "clarabel")


@pytest.mark.slow
@NEEDS_DAQP
def test_daqp_agrees_on_the_polygon_variant() -> None:
    compare("aim-laser-polygon", "plrcm", "daqp")


@NEEDS_DAQP
def test_daqp_refuses_a_norm_constraint_and_says_what_to_use() -> None:
    task = shipped.task("aim-laser")
    with pytest.raises(CcmcError) as info:
        Controller(robot("plrcm"), task, backend="daqp")
    message = str(info.value)
    assert "'beam'" in message and "second-order cone" in message
    assert "polygon" in message and "clarabel" in message


def test_unknown_backend_lists_the_backends() -> None:
    task = shipped.task("translate-gaze")
    with pytest.raises(InputError, match=r"backend 'clarabl' does not exist .*did you mean 'clarabel'.*cvxpy, clarabel, daqp"):
        Controller(robot("plrcm"), task, backend="clarabl")


def test_registry_names_and_default() -> None:
    assert set(BACKENDS) == {"cvxpy", "clarabel", "daqp"}
    assert DEFAULT_BACKEND == "clarabel"


@NEEDS_DAQP
def test_unknown_solver_option_is_an_input_error() -> None:
    compiled = compile_task(robot("plrcm"), shipped.task("translate-gaze"))
    with pytest.raises(InputError, match="'tol_gapp' is not a Clarabel setting"):
        make_backend("clarabel", compiled, tol_gapp=1e-9)
    with pytest.raises(InputError, match="unknown daqp option"):
        make_backend("daqp", compiled, tolerance=1e-9)


def test_clarabel_updates_one_solver_in_place() -> None:
    qs, _, _ = reference_run("translate-gaze", "plrcm")
    task = shipped.task("translate-gaze")
    ctrl = Controller(robot("plrcm"), task, backend="clarabel", warm_kkt=False)
    for q in qs[:10]:
        ctrl.step(q, [1, 0, 0, 0, 0, 0])
    assert ctrl.backend.rebuilds <= 2  # type: ignore[attr-defined]  # the quick and the exact solver, once
    assert ctrl.backend.iterations > 0  # type: ignore[attr-defined]
    assert ctrl.backend.certified == 0  # type: ignore[attr-defined]


def test_clarabel_warm_start_answers_after_the_first_step() -> None:
    qs, _, _ = reference_run("translate-gaze", "plrcm")
    task = shipped.task("translate-gaze")
    warm = Controller(robot("plrcm"), task, backend="clarabel")
    cold = Controller(robot("plrcm"), task, backend="clarabel", warm_kkt=False)
    for q in qs[:20]:
        a, b = warm.step(q, [1, 0, 0, 0, 0, 0]), cold.step(q, [1, 0, 0, 0, 0, 0])
        assert a.ok and b.ok
        np.testing.assert_allclose(a.dq, b.dq, atol=1e-9)
    assert warm.backend.certified >= 15  # type: ignore[attr-defined]


@NEEDS_DAQP
def test_daqp_result_is_not_overwritten_by_the_next_step() -> None:
    qs, _, _ = reference_run("translate-gaze", "plrcm-distal")
    task = shipped.task("translate-gaze")
    ctrl = Controller(robot("plrcm-distal"), task, backend="daqp")
    first = ctrl.step(qs[0], [1, 0, 0, 0, 0, 0])
    kept = first.dq.copy()
    ctrl.step(qs[5], [0, 1, 0, 0, 0, 0])
    np.testing.assert_array_equal(first.dq, kept)


SECTION_VI = [
    ("translate-gaze-upright", "plrcm"), ("rotate-view-upright", "plrcm-distal"), ("pivot-gaze-upright", "plrcm"),
    ("rcm-translate-gaze", "panda-laparoscope"), ("rcm-rotate-view", "panda-laparoscope"),
    ("rcm-zoom-gaze", "passive-wrist"),
]  # fmt: skip


@pytest.mark.slow
@pytest.mark.parametrize(("task_name", "robot_name"), SECTION_VI)
def test_section_vi_tasks_agree_with_the_reference(task_name: str, robot_name: str) -> None:
    """The upright and rcm kinds (rows written each step) on the default backend, as the cvxpy reference."""
    compare(task_name, robot_name, "clarabel")


@NEEDS_DAQP
def test_daqp_takes_the_rcm_polygon_form() -> None:
    """An rcm constraint in its polygon form is QP rows: daqp solves it, as the reference does."""
    from ccmc.spec.task import TaskSpec

    task = shipped.task("rcm-translate-gaze")
    spec = task.spec.model_copy(deep=True)
    for c in spec.constraints:
        if getattr(c, "kind", "") == "rcm":
            object.__setattr__(c, "form", "polygon")
    ref = Controller(robot("panda-laparoscope"), TaskSpec.model_validate(spec.model_dump()), backend="cvxpy")
    fast = Controller(robot("panda-laparoscope"), TaskSpec.model_validate(spec.model_dump()), backend="daqp")
    q = robot("panda-laparoscope").home.copy()
    for _ in range(30):
        a, b = ref.step(q, [1, 0, 0, 0, 0, 0]), fast.step(q, [1, 0, 0, 0, 0, 0])
        assert a.status == b.status == "ok", (a.message, b.message)
        np.testing.assert_allclose(b.dq, a.dq, atol=TOL)
        q = q + a.dq
