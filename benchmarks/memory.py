"""Memory: the controller allocates nothing per step that outlives the step (tracemalloc).

Runs the Section V protocol (restarting from q = 0 when it ends) under tracemalloc: a warm-up
for the solvers' buffers and caches, then ``--steps`` steps (default 10^4). Prints the growth
of traced memory over them per task x robot x backend, each end measured after a full
``gc.collect()`` (which also empties CPython's free lists, up to 2000 small tuples, that
tracemalloc otherwise counts as held); a leak of one small object a step shows as >= 160 KB.

    .venv/bin/python benchmarks/memory.py [--steps 10000] [--backend all | NAME,NAME]
"""

from __future__ import annotations

import argparse
import gc
import sys
import tracemalloc

import numpy as np

from ccmc.bench import TABLE_II_ROBOTS, TABLE_II_TASKS, resolve_backends
from ccmc.controller import Controller
from ccmc.errors import CcmcError
from ccmc.robot_file import load_robot
from ccmc.task_file import load_task

WARMUP = 3000


def growth(controller: Controller, command: np.ndarray, protocol_steps: int, steps: int, warmup: int = WARMUP) -> int:
    """Bytes of traced memory gained over ``steps`` steps after ``warmup`` steps (tracemalloc on)."""
    n = controller.robot.n
    started = not tracemalloc.is_tracing()
    if started:
        tracemalloc.start()
    try:
        q = np.zeros(n)
        before = 0
        for i in range(warmup + steps):
            if i == warmup:
                gc.collect()  # a full collection also empties CPython's free lists
                before = tracemalloc.get_traced_memory()[0]
            if i % protocol_steps == 0:
                q = np.zeros(n)
            q = q + controller.step(q, command).dq
        gc.collect()
        return tracemalloc.get_traced_memory()[0] - before
    finally:
        if started:
            tracemalloc.stop()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=10_000)
    parser.add_argument("--backend", default="all")
    args = parser.parse_args(argv)
    from ccmc.bench import _file

    print(f"traced-memory growth over {args.steps} steps after {WARMUP} warm-up steps")
    print(f"{'task':<16}{'robot':<14}{'backend':<10}{'growth B':>10}{'B/step':>8}")
    worst = 0
    for tname in TABLE_II_TASKS:
        task = load_task(_file(tname, "tasks"))
        assert task.spec.protocol is not None
        cmd = np.asarray(task.spec.protocol.command, dtype=float)
        for rname in TABLE_II_ROBOTS:
            robot = load_robot(_file(rname, "robots"))
            for backend in resolve_backends("all" if args.backend == "all" else args.backend.split(",")):
                try:
                    ctrl = Controller(robot, task, backend=backend)
                except CcmcError as exc:
                    print(f"{tname:<16}{rname:<14}{backend:<10}  not run: {exc}")
                    continue
                g = growth(ctrl, cmd, task.spec.protocol.steps, args.steps)
                worst = max(worst, g)
                print(f"{tname:<16}{rname:<14}{backend:<10}{g:>10}{g / args.steps:>8.2f}")
    return 0 if worst < 16 * args.steps else 1


if __name__ == "__main__":
    sys.exit(main())
