"""The control rate of every shipped task on every shipped robot it compiles for (default backend).

Each pair runs its task's protocol command from the robot's home, restarting from home every
``protocol.steps`` steps or at the first step that does not move, and times ``--steps``
steps (after 20 warm-up steps). Prints one row per pair: the rate (1 / median step time), the
median and p99 step time, the share of steps that moved, and the step path; then the slowest
pair. Section VI's kinds (upright, rcm) are on the one step pipeline like Table I's.

    .venv/bin/python benchmarks/every_task.py [--steps 1000] [--backend clarabel]
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

import ccmc
from ccmc.bench import machine

ROOT = Path(__file__).resolve().parent.parent


def time_pair(robot: ccmc.Robot, task: ccmc.Task, backend: str, steps: int) -> tuple[list[float], float, str] | None:
    try:
        controller = ccmc.Controller(robot, task, backend=backend)
    except ccmc.CcmcError:
        return None
    protocol = task.spec.protocol
    cmd = np.asarray(protocol.command if protocol else [1.0, 0, 0, 0, 0, 0], dtype=float)
    every = protocol.steps if protocol else 100
    q, k, moved, times = robot.home.copy(), 0, 0, []
    for i in range(20 + steps):
        t0 = time.perf_counter()
        result = controller.step(q, cmd)
        elapsed = time.perf_counter() - t0
        k += 1
        if result.moved:
            q = q + result.dq
        if not result.moved or k == every:
            q, k = robot.home.copy(), 0
        if i >= 20:
            times.append(elapsed)
            moved += result.moved
    return times, moved / steps, "compiled" if controller.problem.compiled_loops else "numpy"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--backend", default="clarabel")
    args = parser.parse_args()
    info = machine()
    print(f"machine: {info['cpu']}, {info['cores']} cores, Python {info['python']}, numpy {info['numpy']}")
    print(f"backend {args.backend}, {args.steps} timed steps per pair from home\n")
    print("| task | robot | rate Hz | median us | p99 us | moved | path |")
    print("|---|---|---|---|---|---|---|")
    robots = {p.stem: ccmc.load_robot(p) for p in sorted((ROOT / "robots").glob("*.yaml"))}
    worst: tuple[float, str] = (0.0, "")
    rates = []
    for path in sorted((ROOT / "tasks").glob("*.yaml")):
        task = ccmc.load_task(path)
        for name, robot in robots.items():
            timed = time_pair(robot, task, args.backend, args.steps)
            if timed is None:
                continue
            times, share, how = timed
            median = statistics.median(times)
            p99 = float(np.percentile(times, 99))
            rates.append(1.0 / median)
            rate, mid, tail = f"{1 / median:.0f}", f"{median * 1e6:.1f}", f"{p99 * 1e6:.1f}"
            cells = (path.stem, name, rate, mid, tail, f"{share:.0%}", how)
            print("| " + " | ".join(cells) + " |")
            if median > worst[0]:
                worst = (median, f"{path.stem} on {name}")
    print(f"\n{len(rates)} pairs; slowest: {worst[1]}, {1 / worst[0]:.0f} Hz (median {worst[0] * 1e6:.1f} us); "
          f"rates {min(rates):.0f}-{max(rates):.0f} Hz")  # fmt: skip


if __name__ == "__main__":
    main()
