"""Compiling tasks: the Python builder, eq. (18)-(19) for aim-laser, DPP, term selection."""

from __future__ import annotations

import importlib.util
import math

import cvxpy as cp
import numpy as np
import pytest
import shipped
from shipped import ROOT

import ccmc
from ccmc.compiler import compile_task

S = math.pi / 180


def problem_data(controller: ccmc.Controller, q: np.ndarray, cmd: np.ndarray) -> dict[str, np.ndarray]:
    controller.load(q, cmd)  # the step's problem, with the cvxpy Parameters set from it
    data, _, _ = controller.compiled.problem.get_problem_data(cp.CLARABEL)
    A = data["A"].toarray()
    rows = np.hstack((A, data["b"][:, None]))
    return {"P": data["P"].toarray(), "c": data["c"], "rows": rows[np.lexsort(rows.T[::-1])]}


def test_python_builder_compiles_to_the_yaml_problem(plrcm: ccmc.Robot) -> None:
    spec = importlib.util.spec_from_file_location("example", ROOT / "examples" / "translate_gaze.py")
    assert spec is not None and spec.loader is not None
    example = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(example)
    from_python = ccmc.Controller(plrcm, example.task)
    from_yaml = ccmc.Controller(plrcm, shipped.task("translate-gaze"))
    rng = np.random.default_rng(3)
    for _ in range(3):
        q = rng.uniform(0.3 * plrcm.lower, 0.3 * plrcm.upper)
        cmd = rng.normal(size=6)
        a, b = problem_data(from_python, q, cmd), problem_data(from_yaml, q, cmd)
        for key in a:
            np.testing.assert_allclose(a[key], b[key], rtol=0, atol=1e-12)
        np.testing.assert_allclose(from_python.step(q, cmd).dq, from_yaml.step(q, cmd).dq, atol=1e-9)


@pytest.mark.parametrize("variant", ["aim-laser", "aim-laser-polygon"])
def test_aim_laser_is_eq_18_19(plrcm: ccmc.Robot, variant: str) -> None:
    """Section IV-A assembled by hand: objectives in {g}, {e}, {j}; constraints in all three."""
    controller = ccmc.Controller(plrcm, shipped.task(variant))
    rng = np.random.default_rng(11)
    for _ in range(4):
        q = rng.uniform(0.3 * plrcm.lower, 0.3 * plrcm.upper)
        dx = np.array([*rng.normal(size=3), 0, 0, 0])
        Jg, Je = plrcm.jacobian(q, "gaze"), plrcm.jacobian(q, "tool")
        wg = np.array([1, 1, 0.5, 0.1, 0.1, 1]) * np.array([S, S, S, 1, 1, 1])
        we = 0.1 * np.array([S, S, S, 1, 1, 1])
        wj = 0.1 * np.where(plrcm.prismatic, S, 1.0)
        dq = cp.Variable(plrcm.n)
        A = np.vstack((wg[:, None] * Jg, we[:, None] * Je, np.diag(wj)))  # eq. (18)
        b = np.concatenate((wg * dx, np.zeros(6), np.zeros(plrcm.n)))
        e_xy = Jg[:2] @ dq - dx[:2]
        if variant == "aim-laser":
            beam = [cp.norm(e_xy, 2) <= 0.05]  # eq. (3)
        else:
            theta = 2 * np.pi * np.arange(1, 9) / 8
            C = np.stack((np.cos(theta), np.sin(theta)), axis=1)
            beam = [C @ e_xy <= 0.05 * np.cos(np.pi / 8)]  # eq. (4), inscribed
        constraints = [
            *beam,
            cp.abs(Je[:3] @ dq) <= 2.0,  # eq. (7)-(8)
            dq >= plrcm.lower - q,  # eq. (10)-(12)
            dq <= plrcm.upper - q,
        ]
        cp.Problem(cp.Minimize(cp.sum_squares(A @ dq - b)), constraints).solve(
            solver=cp.CLARABEL, tol_gap_abs=1e-14, tol_gap_rel=1e-14, tol_feas=1e-12, tol_ktratio=1e-12
        )
        res = controller.step(q, dx)
        assert res.status == "ok", res.message
        np.testing.assert_allclose(res.dq, dq.value, atol=1e-6)


def test_when_selects_terms_by_redundancy(plrcm: ccmc.Robot) -> None:
    task = shipped.task("translate-gaze")
    redundant = compile_task(plrcm, task)
    distal = compile_task(shipped.robot("plrcm-distal"), task)
    assert [c.name for c in redundant.constraints] == ["interval gaze", "interval gaze #2", "joint-limits"]
    assert [c.name for c in distal.constraints] == ["joint-limits", "lock"]
    assert plrcm.redundant and not distal.robot.redundant


def test_problem_is_dpp_and_parametrized(plrcm: ccmc.Robot) -> None:
    compiled = compile_task(plrcm, shipped.task("zoom-gaze"))
    assert compiled.problem.is_dcp(dpp=True)
    assert compiled.problem.parameters()
    assert compiled.frames == ("camera", "gaze")
