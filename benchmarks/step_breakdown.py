"""Where a control step's time goes: each stage of ``Controller.step`` timed on its own.

At the 10th step of a task's Section V protocol, each stage is called repeatedly on that
step's data (best of 7 repeats of 2000 calls, so the figures are lower bounds on a noisy
machine); the full step is timed the same way. In a run of steps each stage takes longer
than alone (the caches are shared by all of them), so the stages add up to less than a step.

The stages of the one step pipeline: input checks; ``StepProblem.load`` (FK, Jacobians and all
the step's stacked data); the data-finite test; the backend's solve (with its warm start);
``checker.check`` (clip, every row and cone, residuals, the FK check of q + dq and the
singular-value test); active row names; the result object. ``--numpy`` runs the step's data
and checks without the compiled loops; ``--cold`` turns the backend's warm start off.

    .venv/bin/python benchmarks/step_breakdown.py [--task translate-gaze] [--robot plrcm] [--backend daqp]
        [--lean] [--numpy] [--cold]
"""

from __future__ import annotations

import argparse
import sys
import timeit
from pathlib import Path
from typing import Any

import numpy as np

from ccmc.bench import LEAN
from ccmc.checker import active_names, check
from ccmc.controller import VERIFY_TOL, Controller
from ccmc.result import StepResult
from ccmc.robot_file import load_robot
from ccmc.task_file import load_task

ROOT = Path(__file__).resolve().parent.parent


def best(fn: Any, number: int = 2000, repeat: int = 7) -> float:
    """Best time of one call (s)."""
    return min(timeit.repeat(fn, number=number, repeat=repeat)) / number


def breakdown(task_name: str, robot_name: str, backend: str, lean: bool, numpy: bool, cold: bool) -> dict[str, float]:
    robot = load_robot(ROOT / "robots" / f"{robot_name}.yaml")
    task = load_task(ROOT / "tasks" / f"{task_name}.yaml")
    assert task.spec.protocol is not None
    options: dict[str, Any] = {**(LEAN if lean else {}), "compiled_loops": not numpy}
    if cold and backend != "cvxpy":
        options["warm_kkt"] = False
    ctrl = Controller(robot, task, backend=backend, **options)
    cmd = np.asarray(task.spec.protocol.command, dtype=float)
    q = np.zeros(robot.n)
    for _ in range(9):
        q = q + ctrl.step(q, cmd).dq
    p = ctrl.problem
    assert p.load(q, cmd)
    outcome = ctrl.backend.solve(p)
    assert outcome.dq is not None, outcome.detail
    dq = outcome.dq
    checked = check(p, q, dq, VERIFY_TOL, ctrl.nonlinear_check, ctrl.singular_tol)
    assert checked is not None
    path = "compiled loops" if p.compiled_loops else "numpy"
    fields = {"achieved": checked.achieved, "residuals": checked.residuals, "nonlinear": checked.nonlinear}

    def after() -> object:
        return check(p, q, dq, VERIFY_TOL, ctrl.nonlinear_check, ctrl.singular_tol)

    stages: dict[str, Any] = {
        "full step": lambda: ctrl.step(q, cmd),
        "input checks": lambda: (robot.check_q(q), np.asarray(cmd, dtype=float)),
        f"load: FK, Jacobians, data ({path})": lambda: p.load(q, cmd),
        "data-finite test": p.data_finite,
        "solve (backend)": lambda: ctrl.backend.solve(p),
        f"checks after the solve ({path})": after,
        "active row names": lambda: active_names(p, checked, VERIFY_TOL),
        "result object": lambda: StepResult.of_step(
            dq=checked.dq, status="ok", message="", active=(), solve_time=0.0, step_time=0.0, **fields
        ),
    }
    return {name: best(fn) for name, fn in stages.items()}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="translate-gaze")
    parser.add_argument("--robot", default="plrcm")
    parser.add_argument("--backend", default="daqp")
    parser.add_argument("--lean", action="store_true", help="controller without the optional per-step checks")
    parser.add_argument("--numpy", action="store_true", help="the step's data and checks without the compiled loops")
    parser.add_argument("--cold", action="store_true", help="the backend without its warm start (warm_kkt=False)")
    args = parser.parse_args(argv)
    times = breakdown(args.task, args.robot, args.backend, args.lean, args.numpy, args.cold)
    extra = "".join(f" ({flag})" for flag in ("lean", "numpy", "cold") if getattr(args, flag))
    print(f"{args.task} on {args.robot}, backend {args.backend}{extra}: best of 7 x 2000 calls")
    for name, t in times.items():
        print(f"  {name:<44}{t * 1e6:>8.1f} us")
    parts = sum(t for name, t in times.items() if name != "full step")
    print(f"  {'sum of the stages':<44}{parts * 1e6:>8.1f} us")
    return 0


if __name__ == "__main__":
    sys.exit(main())
