"""Benchmark: the rcm constraint as an exact cone vs the polygon of eq. (4) (docs/section6.md).

Run from the repository root::

    python benchmarks/rcm_forms.py              # markdown table on stdout

For each form (cone; 8- and 16-sided polygons inside the circle; the 8-sided one around it)
and backend, the four tasks/rcm-*.yaml run their Section V protocol (100 steps from home)
on robots/panda-laparoscope.yaml (virtual RCM) and robots/passive-wrist.yaml (fulcrum), with
the rcm constraint alone (the tasks' objective that pulls the shaft to the port left out).
After every step the shaft's distance from the port is measured with the nonlinear FK at
q + dq. Reported per row, over the 8 runs (800 steps): steps that moved, the largest and mean
distance (eps = 0.5 mm), the mean translation error of the command frame per step against the
command (mm; the tasks are task-deficient through a port), and the median step time with its
ratio to the cone's (on the same backend; for daqp, which has no cone, on clarabel). Times are from one run on a shared
machine: compare ratios, not absolute values. This is a script, not a timed test.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
from pathlib import Path

import numpy as np

import ccmc
from ccmc.kinematics.transforms import pose_displacement
from ccmc.terms.rcm import port_distance

ROOT = Path(__file__).resolve().parent.parent
ROBOTS = ["panda-laparoscope", "passive-wrist"]
TASKS = ["translate-gaze", "zoom-gaze", "rotate-view", "pivot-gaze"]
FORMS = [("cone", {}), ("polygon", {"sides": 8, "fit": "inner"}), ("polygon", {"sides": 16, "fit": "inner"}),
         ("polygon", {"sides": 8, "fit": "outer"})]


def run(robot: ccmc.Robot, task: ccmc.Task, backend: str) -> tuple[int, list[float], list[float], list[float]]:
    """(steps that moved, distances from the port, translation tracking errors, step times)."""
    assert task.spec.protocol is not None
    command = np.array(task.spec.protocol.command)
    frame = task.spec.command
    controller = ccmc.Controller(robot, task, backend=backend)
    q = robot.home.copy()
    moved, distances, errors, times = 0, [], [], []
    for _ in range(task.spec.protocol.steps):
        result = controller.step(q, command)
        times.append(result.step_time)
        if not result.moved:
            break
        moved += 1
        before = robot.fk(q, frame)
        q = q + result.dq
        distances.append(port_distance(robot.fk(q, "tool"), np.zeros(3)))
        errors.append(float(np.linalg.norm(pose_displacement(before, robot.fk(q, frame))[:3] - command[:3])))
    return moved, distances, errors, times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--backends", default="clarabel,cvxpy,daqp", help="comma-separated (default: all three)")
    args = parser.parse_args()
    robots = {name: ccmc.load_robot(ROOT / "robots" / f"{name}.yaml") for name in ROBOTS}
    machine = platform.processor() or platform.machine()
    print(f"<!-- {machine}, {os.cpu_count()} cores, python {platform.python_version()} -->")
    print("| form | backend | steps moved | max distance (mm) | mean distance (mm) | mean tracking error (mm/step) "
          "| median step (ms) | vs cone |")
    print("|---|---|---|---|---|---|---|---|")
    cone_times: dict[str, float] = {}
    for backend in args.backends.split(","):
        for form, fields in FORMS:
            if backend == "daqp" and form == "cone":
                continue  # a QP solver: no cones
            moved = total = 0
            distances: list[float] = []
            errors: list[float] = []
            times: list[float] = []
            for robot in robots.values():
                for name in TASKS:
                    task = ccmc.load_task(ROOT / "tasks" / f"rcm-{name}.yaml")
                    # the constraint alone, without the objective that pulls the shaft to the port
                    # (benchmarks/rcm_pull.py): the forms differ in how they hold the bound
                    task.spec.objectives = [o for o in task.spec.objectives if getattr(o, "kind", None) != "rcm"]
                    rcm = task.spec.constraints[0]
                    rcm.form = form  # type: ignore[union-attr]
                    for key, value in fields.items():
                        setattr(rcm, key, value)
                    m, d, e, t = run(robot, task, backend)
                    moved += m
                    total += task.spec.protocol.steps if task.spec.protocol else 0
                    distances += d
                    errors += e
                    times += t
            median = statistics.median(times) * 1e3
            if form == "cone":
                cone_times[backend] = median
            cone = cone_times.get(backend, cone_times.get("clarabel"))
            label = form if form == "cone" else f"polygon {fields['sides']} {fields['fit']}"
            ratio = f"{median / cone:.2f}" if cone else "-"
            print(f"| {label} | {backend} | {moved}/{total} | {max(distances):.4f} | {statistics.mean(distances):.4f} "
                  f"| {statistics.mean(errors):.3f} | {median:.3f} | {ratio} |")


if __name__ == "__main__":
    main()
