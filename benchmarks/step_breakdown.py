"""Where a control step's time goes: each stage of ``Controller.step`` timed on its own.

At the 10th step of a task's Section V protocol, each stage is called repeatedly on that
step's data (best of 7 repeats of 2000 calls, so the figures are lower bounds on a noisy
machine); the full step is timed the same way. In a run of steps each stage takes longer
than alone (the caches are shared by all of them), so the stages add up to less than a step.

Fast path (the default): input checks; ``FusedTask.load`` (FK, Jacobians and all the
step's data); the backend's solve; ``FusedTask.after`` (clip, every row, residuals, the FK
check of q + dq and the singular-value test); active row names; the result object.
Per-term path (``--per-term``): input checks, kinematics, finite check, the terms' parameter
update, the solve, clip, verification, result fields, the FK check and the singular check.

    .venv/bin/python benchmarks/step_breakdown.py [--task translate-gaze] [--robot plrcm] [--backend daqp]
        [--lean] [--per-term]
"""

from __future__ import annotations

import argparse
import sys
import timeit
from pathlib import Path
from typing import Any

import numpy as np

from ccmc.bench import LEAN
from ccmc.controller import VERIFY_TOL, Controller
from ccmc.robot_file import load_robot
from ccmc.task_file import load_task

NUMPY = "--numpy" in sys.argv
ROOT = Path(__file__).resolve().parent.parent


def best(fn: Any, number: int = 2000, repeat: int = 7) -> float:
    """Best time of one call (s)."""
    return min(timeit.repeat(fn, number=number, repeat=repeat)) / number


def breakdown(task_name: str, robot_name: str, backend: str, lean: bool, per_term: bool = False) -> dict[str, float]:
    robot = load_robot(ROOT / "robots" / f"{robot_name}.yaml")
    task = load_task(ROOT / "tasks" / f"{task_name}.yaml")
    assert task.spec.protocol is not None
    options = {**(LEAN if lean else {}), **({"fused": False} if per_term else {})}
    ctrl = Controller(robot, task, backend=backend, **options, **({"compiled_loops": False} if NUMPY else {}))
    cmd = np.asarray(task.spec.protocol.command, dtype=float)
    q = np.zeros(robot.n)
    for _ in range(9):
        q = q + ctrl.step(q, cmd).dq
    if ctrl.fused is not None:
        return fused_breakdown(ctrl, q, cmd)
    comp = ctrl.compiled
    state = ctrl.state(q, cmd)
    comp.update(state)
    outcome = ctrl.backend.solve()
    assert outcome.dq is not None, outcome.detail
    dq = outcome.dq
    stages: dict[str, Any] = {
        "full step": lambda: ctrl.step(q, cmd),
        "input checks": lambda: (robot.check_q(q), ctrl._check_command(cmd)),
        "kinematics (FK + Jacobians)": lambda: ctrl.state(q, cmd),
        "finite-kinematics check": lambda: ctrl._non_finite(state),
        "term updates": lambda: comp.update(state),
        "outside-limits check": lambda: [j for jl in comp.joint_limits for j in jl.outside(state)],
        "solve (backend)": ctrl.backend.solve,
        "clip": lambda: [jl.clip(dq) for jl in comp.joint_limits],
        "verification": lambda: [v for con in comp.constraints for v in con.violations(dq, VERIFY_TOL)],
        "residuals + active + achieved": lambda: (
            {o.name: o.residual(dq) for o in comp.objectives},
            tuple(r for con in comp.constraints for r in con.active(dq, VERIFY_TOL)),
            state.jacobians[state.command_frame] @ dq,
        ),
    }
    if ctrl.nonlinear_check:
        nonlinear = ctrl.nonlinear_residual(state, dq)
        stages["FK check of q + dq"] = lambda: ctrl.nonlinear_residual(state, dq)
        stages["singularity check"] = lambda: ctrl._singular(state.jacobians.__getitem__, nonlinear)
    return {name: best(fn) for name, fn in stages.items()}


def fused_breakdown(ctrl: Controller, q: np.ndarray, cmd: np.ndarray) -> dict[str, float]:
    """The fast path's stages (see the module doc)."""
    from ccmc.result import StepResult

    fz = ctrl.fused
    assert fz is not None
    fz.load(q, cmd)
    outcome = ctrl.backend.solve_fused(fz)
    assert outcome.dq is not None, outcome.detail
    dq = outcome.dq
    checked = fz.after(dq, VERIFY_TOL, ctrl.nonlinear_check, ctrl.singular_tol)
    assert checked is not None
    path = "compiled loops" if fz.compiled_loops else "numpy"
    stages: dict[str, Any] = {
        "full step": lambda: ctrl.step(q, cmd),
        "input checks": lambda: (ctrl.robot.check_q(q), ctrl._check_command(cmd)),
        f"load: FK, Jacobians, data ({path})": lambda: fz.load(q, cmd),
        "solve (backend)": lambda: ctrl.backend.solve_fused(fz),
        f"checks after the solve ({path})": lambda: fz.after(dq, VERIFY_TOL, ctrl.nonlinear_check, ctrl.singular_tol),
        "active row names": lambda: fz.active(checked.slack, checked.dq, VERIFY_TOL, checked.active_rows),
        "result object": lambda: StepResult.of_step(
            dq, "ok", "", checked.achieved, checked.residuals, (), checked.nonlinear, 0.0, 0.0
        ),
    }
    return {name: best(fn) for name, fn in stages.items()}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="translate-gaze")
    parser.add_argument("--robot", default="plrcm")
    parser.add_argument("--backend", default="daqp")
    parser.add_argument("--lean", action="store_true", help="controller without the optional per-step checks")
    parser.add_argument("--per-term", action="store_true", help="the per-term path (Controller(..., fused=False))")
    parser.add_argument("--numpy", action="store_true", help="the fast path without the compiled loops")
    args = parser.parse_args(argv)
    times = breakdown(args.task, args.robot, args.backend, args.lean, args.per_term)
    lean = (" (lean)" if args.lean else "") + (" (per-term)" if args.per_term else "")
    print(f"{args.task} on {args.robot}, backend {args.backend}{lean}: best of 7 x 2000 calls")
    for name, t in times.items():
        print(f"  {name:<32}{t * 1e6:>8.1f} us")
    parts = sum(t for name, t in times.items() if name != "full step")
    print(f"  {'sum of the stages':<32}{parts * 1e6:>8.1f} us")
    return 0


if __name__ == "__main__":
    sys.exit(main())
