"""Scaling: compile and step time of a generated n-axis chain (n = 8, 16, 32, 64).

The chain alternates revolute axes x, y, z with offsets (20 mm along z, 5 mm along x per
link); three task frames sit at half, three quarters and the end of the chain. The task:
the tip follows a command (weights HHHLLL), the middle frame moves little (weights L), the
joints move little; hard constraints: a polygon of n sides (8 to 64) on the tip's x, y error
(eq. 4), an interval on the first frame's translation, joint limits. Each step runs from a
generic start (every joint at 0.3 rad), integrating q <- q + dq, restarting every 20 steps.

    .venv/bin/python benchmarks/scaling.py [--steps 300] [--backend clarabel,daqp] [--json]

Compile time is the controller's construction plus its first step (cvxpy's compile, the
solver's setup); step time is the median full ``Controller.step`` after 20 warm-up steps.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

import numpy as np

from ccmc.controller import Controller
from ccmc.robot import Robot
from ccmc.robot_file import build_robot
from ccmc.spec.loader import parse_source, validate
from ccmc.spec.robot import RobotSpec
from ccmc.spec.task import TaskSpec
from ccmc.task_file import Task

SIZES = (8, 16, 32, 64)
START = 0.3
"""Every joint starts here (rad): away from the straight, singular, configuration."""
RESTART = 20


def chain_robot(n: int) -> Robot:
    """n revolute joints cycling x, y, z, each link T(x, 5 mm) T(z, 20 mm); frames f1, f2, tip."""
    lines = [f"name: chain-{n}", "joints:"]
    lines += [f"  q{i}: {{lower: -3, upper: 3}}" for i in range(n)]
    lines.append("chain:")
    for i in range(n):
        lines.append(f"  - r{'xyz'[i % 3]}: q{i}")
        lines.append("  - tx: 5")
        lines.append("  - tz: 20")
    lines += [
        "frames:",
        f"  f1: {{after: q{n // 2}}}",
        f"  f2: {{after: q{3 * n // 4}}}",
        "  tip: {after: end, offset: [{tz: 10}]}",
    ]
    spec = validate(RobotSpec, parse_source("\n".join(lines), f"<chain-{n}>"))
    return build_robot(spec, None, f"chain-{n}")


def chain_task(n: int) -> Task:
    text = f"""
name: chain-{n}-follow
command: tip
objectives:
  - {{frame: tip, target: command, weights: [H, H, H, L, L, L]}}
  - {{frame: f2, target: zero, weights: L}}
  - {{frame: joints, weights: L}}
constraints:
  - {{kind: polygon, name: tip-xy, frame: tip, dofs: [x, y], sides: {n}, fit: inner, bound: 0.01 mm}}
  - {{kind: interval, name: f1-box, frame: f1, target: zero, dofs: [x, y, z], bound: 2 mm}}
  - {{kind: joint-limits}}
protocol: {{steps: {RESTART}, command: [0.5, 0.2, 0.1, 0, 0, 0]}}
"""
    return Task.from_spec(validate(TaskSpec, parse_source(text, f"<chain-{n}-task>")))


def run(n: int, backend: str, steps: int) -> dict[str, Any]:
    robot, task = chain_robot(n), chain_task(n)
    assert task.spec.protocol is not None
    cmd = np.asarray(task.spec.protocol.command, dtype=float)
    start = np.full(n, START)
    t0 = time.perf_counter()
    ctrl = Controller(robot, task, backend=backend)
    ctrl.step(start, cmd)
    compile_time = time.perf_counter() - t0
    times = []
    statuses: dict[str, int] = {}
    q = start.copy()
    for i in range(20 + steps):
        if i % RESTART == 0:
            q = start.copy()
        t1 = time.perf_counter()
        result = ctrl.step(q, cmd)
        dt = time.perf_counter() - t1
        q = q + result.dq
        if i >= 20:
            times.append(dt)
            statuses[result.status] = statuses.get(result.status, 0) + 1
    return {
        "axes": n,
        "sides": n,
        "backend": backend,
        "compile_time": compile_time,
        "median": float(np.median(times)),
        "p99": float(np.percentile(times, 99)),
        "statuses": statuses,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--backend", default="clarabel,daqp", help="comma-separated backend names")
    parser.add_argument("--sizes", default=",".join(map(str, SIZES)))
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    rows = [
        run(int(n), backend, args.steps) for n in args.sizes.split(",") for backend in args.backend.split(",")
    ]
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    print(f"{'axes':>5}{'sides':>6}  {'backend':<10}{'compile ms':>11}{'median us':>11}{'p99 us':>9}  statuses")
    for r in rows:
        print(
            f"{r['axes']:>5}{r['sides']:>6}  {r['backend']:<10}{r['compile_time'] * 1e3:>11.1f}"
            f"{r['median'] * 1e6:>11.1f}{r['p99'] * 1e6:>9.1f}  {r['statuses']}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
