"""What the controller's lock costs: a step with it against the same step without it, one run.

``Controller.step`` runs under the controller's lock (steps and setters from several threads
take turns). This times the same step of a Table I task both ways, interleaved (round robin,
so that machine load hits both alike), and prints the medians and their difference.

    .venv/bin/python benchmarks/lock_cost.py [--task translate-gaze] [--robot plrcm] [--backend clarabel]
"""

from __future__ import annotations

import argparse
import contextlib
import statistics
import time
from pathlib import Path

import numpy as np

from ccmc.controller import Controller
from ccmc.robot_file import load_robot
from ccmc.task_file import load_task

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--task", default="translate-gaze")
    parser.add_argument("--robot", default="plrcm")
    parser.add_argument("--backend", default="clarabel")
    parser.add_argument("--rounds", type=int, default=200, help="rounds of 50 steps each way (default 200)")
    args = parser.parse_args()
    robot = load_robot(ROOT / "robots" / f"{args.robot}.yaml")
    task = load_task(ROOT / "tasks" / f"{args.task}.yaml")
    assert task.spec.protocol is not None
    cmd = np.asarray(task.spec.protocol.command, dtype=float)
    locked = Controller(robot, task, backend=args.backend)
    unlocked = Controller(robot, task, backend=args.backend)
    object.__setattr__(unlocked, "_lock", contextlib.nullcontext())  # the same step, no lock
    q = np.zeros(robot.n)
    for c in (locked, unlocked):
        for _ in range(50):
            c.step(q, cmd)
    times: dict[str, list[float]] = {"with lock": [], "without": []}
    for _ in range(args.rounds):
        for name, c in (("with lock", locked), ("without", unlocked)):
            t0 = time.perf_counter()
            for _ in range(50):
                c.step(q, cmd)
            times[name].append((time.perf_counter() - t0) / 50)
    med = {k: statistics.median(v) * 1e6 for k, v in times.items()}
    lock = locked._lock
    n = 100_000
    t0 = time.perf_counter()
    for _ in range(n):
        with lock:
            pass
    alone = (time.perf_counter() - t0) / n * 1e6
    print(
        f"{args.task} on {args.robot} ({args.backend}), median of {args.rounds} x 50 steps: "
        f"with lock {med['with lock']:.1f} us, without {med['without']:.1f} us, "
        f"difference {med['with lock'] - med['without']:+.2f} us; the lock alone: {alone:.3f} us an acquire-release"
    )


if __name__ == "__main__":
    main()
