"""Table II of two versions of ccmc, measured side by side: is any cell slower than before?

Two worker processes, one per version (``--old DIR``: a checkout of the other version, e.g.
``git worktree add /tmp/old <commit>``; the new one is this checkout), build every Table II
controller (the four tasks on plrcm-distal and plrcm, each backend) and wait. The parent then
asks them in turn for blocks of ``--block`` protocol steps of one cell, old and new
alternating, ``--rounds`` times: both versions see the same machine load, so their ratio is
meaningful on a noisy shared machine where absolute rates are not. Each cell's protocol runs
as in ``ccmc bench`` (from q = 0, the task's command, restarting every protocol's steps).

Prints per cell the median step time of each version, new/old (below 1: faster now) and each
version's speedup over its own cvxpy reference measured in the same rounds.

    .venv/bin/python benchmarks/compare_versions.py --old /tmp/core/pre [--rounds 15] [--block 200]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TASKS = ("translate-gaze", "zoom-gaze", "rotate-view", "pivot-gaze")
ROBOTS = ("plrcm-distal", "plrcm")
BACKENDS = ("cvxpy", "clarabel", "daqp")

WORKER = r"""
import json, sys, time
import numpy as np
import ccmc
root = sys.argv[1]
cells = {}
for t in %(tasks)r:
    task = ccmc.load_task(f"{root}/tasks/{t}.yaml")
    for r in %(robots)r:
        robot = ccmc.load_robot(f"{root}/robots/{r}.yaml")
        for b in %(backends)r:
            ctrl = ccmc.Controller(robot, task, backend=b)
            p = task.spec.protocol
            cmd = np.asarray(p.command, dtype=float)
            for _ in range(20):
                ctrl.step(np.zeros(robot.n), cmd)
            cells[f"{t}|{r}|{b}"] = [ctrl, cmd, p.steps, np.zeros(robot.n), 0]
print(json.dumps({"ready": ccmc.__file__}), flush=True)
for line in sys.stdin:
    key, steps = json.loads(line)
    cell = cells[key]
    ctrl, cmd, every, q, k = cell
    times = []
    clock = time.perf_counter
    for _ in range(steps):
        if k == every:
            q, k = np.zeros(len(q)), 0
        t0 = clock()
        result = ctrl.step(q, cmd)
        times.append(clock() - t0)
        q = q + result.dq
        k += 1
    cell[3], cell[4] = q, k
    print(json.dumps(times), flush=True)
"""


class Worker:
    def __init__(self, checkout: Path) -> None:
        code = WORKER % {"tasks": TASKS, "robots": ROBOTS, "backends": BACKENDS}
        env = {**os.environ, "PYTHONPATH": str(checkout)}
        self.proc = subprocess.Popen(
            [sys.executable, "-c", code, str(checkout)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            env=env,
            cwd=checkout,  # python -c puts the working directory first on sys.path
        )
        assert self.proc.stdout is not None
        self.module = json.loads(self.proc.stdout.readline())["ready"]
        if Path(self.module).resolve().parent.parent != checkout:
            raise SystemExit(f"the worker for {checkout} imported {self.module}")

    def run(self, key: str, steps: int) -> list[float]:
        assert self.proc.stdin is not None and self.proc.stdout is not None
        self.proc.stdin.write(json.dumps([key, steps]) + "\n")
        self.proc.stdin.flush()
        return list(json.loads(self.proc.stdout.readline()))

    def close(self) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.close()
        self.proc.wait(timeout=60)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--old", type=Path, required=True, help="checkout of the version to compare with")
    parser.add_argument("--rounds", type=int, default=15)
    parser.add_argument("--block", type=int, default=200, help="steps per cell per round")
    args = parser.parse_args()
    t0 = time.time()
    old, new = Worker(args.old.resolve()), Worker(ROOT)
    print(f"old: {old.module}\nnew: {new.module}")
    keys = [f"{t}|{r}|{b}" for t in TASKS for r in ROBOTS for b in BACKENDS]
    times: dict[tuple[str, str], list[float]] = {(v, k): [] for v in ("old", "new") for k in keys}
    for i in range(args.rounds):
        for key in keys:
            first, second = (("old", old), ("new", new)) if i % 2 == 0 else (("new", new), ("old", old))
            for name, worker in (first, second):
                times[name, key] += worker.run(key, args.block)
        print(f"round {i + 1}/{args.rounds} done ({time.time() - t0:.0f} s)", file=sys.stderr)
    old.close()
    new.close()
    med = {k: statistics.median(v) for k, v in times.items()}
    print(f"\n{args.rounds} rounds x {args.block} steps per cell, versions alternating\n")
    print("| task | robot | backend | old median us | new median us | new/old | old x ref | new x ref |")
    print("|---|---|---|---|---|---|---|---|")
    worst = (0.0, "")
    for key in keys:
        t, r, b = key.split("|")
        o, n = med["old", key], med["new", key]
        ref = f"{t}|{r}|cvxpy"
        xo, xn = med["old", ref] / o, med["new", ref] / n
        print(f"| {t} | {r} | {b} | {o * 1e6:.1f} | {n * 1e6:.1f} | {n / o:.2f} | {xo:.1f} | {xn:.1f} |")
        if b != "cvxpy" and xo / xn > worst[0]:
            worst = (xo / xn, f"{t} on {r}, {b}")
    print(f"\nlargest (old speedup / new speedup): {worst[0]:.2f} ({worst[1]}); above 1 means slower now")


if __name__ == "__main__":
    main()
