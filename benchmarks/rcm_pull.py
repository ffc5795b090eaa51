"""Measurement: the shaft's distance from the port with and without the rcm objective (docs/section6.md).

Run from the repository root::

    python benchmarks/rcm_pull.py               # markdown table on stdout, ~10 s

The four tasks/rcm-*.yaml run their Section V protocol (100 steps from home) on every shipped
robot they compile on, as shipped (with the ``kind: rcm`` objective that pulls the shaft back
to the port) and without it (the rcm constraint alone, as the tasks were before). After every
step the shaft's distance from the port is measured with the nonlinear FK at q + dq (on
robots/passive-wrist.yaml: the controller's predicted passive motion). Reported per run:
steps moved, the largest and the mean distance (eps = 0.5 mm), and the mean tracking error of
the command frame per step (the norm of its motion in its own axes minus the command: the
tasks are task-deficient through a port, so it is not 0). A script, not a timed test.
"""

from __future__ import annotations

import statistics
from pathlib import Path

import numpy as np

import ccmc
from ccmc.kinematics.transforms import pose_displacement
from ccmc.terms.rcm import port_distance

ROOT = Path(__file__).resolve().parent.parent


def run(robot: ccmc.Robot, task: ccmc.Task) -> tuple[int, list[float], list[float]]:
    """(steps that moved, distances from the port after each, tracking errors)."""
    assert task.spec.protocol is not None
    command = np.array(task.spec.protocol.command)
    frame = task.spec.command
    controller = ccmc.Controller(robot, task)
    q = robot.home.copy()
    moved, distances, errors = 0, [], []
    for _ in range(task.spec.protocol.steps):
        result = controller.step(q, command)
        if not result.moved:
            break
        moved += 1
        before = robot.fk(q, frame)
        q = q + result.dq
        distances.append(port_distance(robot.fk(q, "tool"), np.zeros(3)))
        errors.append(float(np.linalg.norm(pose_displacement(before, robot.fk(q, frame)) - command)))
    return moved, distances, errors


def without_pull(task: ccmc.Task) -> ccmc.Task:
    """``task`` without its rcm objectives (the constraint alone)."""
    spec = task.spec.model_copy(deep=True)
    spec.objectives = [o for o in spec.objectives if getattr(o, "kind", None) != "rcm"]
    return ccmc.Task.from_spec(spec)


def main() -> None:
    robots = [ccmc.load_robot(p) for p in sorted((ROOT / "robots").glob("*.yaml"))]
    tasks = sorted((ROOT / "tasks").glob("rcm-*.yaml"))
    print("| robot | task | steps moved | max distance (mm) without → with | mean distance (mm) without → with "
          "| mean tracking error (mm/step) without → with |")
    print("|---|---|---|---|---|---|")
    every: dict[str, list[float]] = {"without": [], "with": []}
    for robot in robots:
        for path in tasks:
            task = ccmc.load_task(path)
            try:
                ccmc.compile_task(robot, task)
            except ccmc.SpecError:
                continue  # not a task for this robot
            m0, d0, e0 = run(robot, without_pull(task))
            m1, d1, e1 = run(robot, task)
            every["without"] += d0
            every["with"] += d1
            print(f"| {robot.name} | {path.stem} | {m0} → {m1} | {max(d0):.4f} → {max(d1):.4f} "
                  f"| {statistics.mean(d0):.4f} → {statistics.mean(d1):.4f} "
                  f"| {statistics.mean(e0):.4f} → {statistics.mean(e1):.4f} |")
    print()
    for label, d in every.items():
        print(f"{label} the objective: {len(d)} steps, max distance {max(d):.4f} mm, mean {statistics.mean(d):.4f} mm")


if __name__ == "__main__":
    main()
