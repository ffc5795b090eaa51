"""Control rate: Table II of the paper, measured on this machine (``ccmc bench``).

For each task x robot x backend, the Section V protocol runs in this process: from q = 0,
the task's protocol command every step, ``q <- q + dq``; when the protocol's steps are
done it starts again from q = 0, until ``steps`` steps are timed. Each step is timed around
the whole ``Controller.step`` call (kinematics, parameter update, solve, clip and checks,
result) with ``time.perf_counter``, after ``warmup`` untimed steps (the first builds the
solver). Figures are medians and 99th percentiles, in seconds; the rate is 1 / median.
"""

from __future__ import annotations

import platform
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ccmc.backends import BACKENDS
from ccmc.controller import Controller
from ccmc.errors import CcmcError, InputError, unknown_name
from ccmc.robot import Robot
from ccmc.robot_file import load_robot
from ccmc.task_file import Task, load_task

REPO = Path(__file__).resolve().parent.parent
TABLE_II_TASKS = ("translate-gaze", "zoom-gaze", "rotate-view", "pivot-gaze")
"""The four tasks of Table II / Section V-B, as files in tasks/."""
TABLE_II_ROBOTS = ("plrcm-distal", "plrcm")
"""The 5-axis (XYZ stage locked) and 8-axis PLRCM, as files in robots/."""
REFERENCE = "cvxpy"


@dataclass(frozen=True)
class BenchCell:
    """One task x robot x backend: times in seconds; ``error`` says why a backend did not run."""

    task: str
    robot: str
    axes: int
    backend: str
    steps: int = 0
    compile_time: float = 0.0
    """Controller construction plus its first step: where cvxpy compiles and solvers are built."""
    median: float = 0.0
    p99: float = 0.0
    solve_median: float = 0.0
    statuses: dict[str, int] = field(default_factory=dict)
    path: str = ""
    """How the step's data and checks ran: ``compiled`` (numba's loops) or ``numpy``."""
    shortcut: float = 0.0
    """Share of the timed steps answered without the backend's full solve: daqp's warm-started
    active set, clarabel's polish of its quick solve (both checked against the KKT conditions)."""
    error: str = ""

    @property
    def rate(self) -> float:
        """Control rate in Hz: 1 / median full-step time (0 when the backend did not run)."""
        return 1.0 / self.median if self.median > 0 else 0.0


def machine() -> dict[str, Any]:
    """The machine the figures come from: CPU model (from /proc/cpuinfo), cores, Python, numpy."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    import os

    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "platform": platform.platform(),
    }


def time_controller(
    controller: Controller, command: Any, protocol_steps: int, steps: int, warmup: int
) -> tuple[np.ndarray, np.ndarray, Counter[str]]:
    """Run the protocol (restarting from q = 0 every ``protocol_steps``); time ``steps`` steps."""
    n = controller.robot.n
    cmd = np.asarray(command, dtype=float)
    times = np.empty(steps)
    solves = np.empty(steps)
    statuses: Counter[str] = Counter()
    q = np.zeros(n)
    k = 0
    clock = time.perf_counter
    for i in range(warmup + steps):
        if k == protocol_steps:
            q = np.zeros(n)
            k = 0
        t0 = clock()
        result = controller.step(q, cmd)
        t1 = clock()
        q = q + result.dq
        k += 1
        if i >= warmup:
            times[i - warmup] = t1 - t0
            solves[i - warmup] = result.solve_time
            statuses[result.status] += 1
    return times, solves, statuses


LEAN: dict[str, Any] = {"singular_tol": None, "nonlinear_check": False}
"""Controller options without the optional per-step fault checks (the singular-value check of
the constrained rows and the FK check of q + dq), for ``ccmc bench --lean``."""


def bench_cell(
    robot: Robot,
    task: Task,
    backend: str,
    steps: int | None = None,
    warmup: int = 20,
    options: dict[str, Any] | None = None,
) -> BenchCell:
    """Compile ``task`` for ``robot`` with ``backend`` and time ``steps`` protocol steps.

    ``options`` go to :class:`~ccmc.controller.Controller` (e.g. :data:`LEAN`).
    """
    protocol = task.spec.protocol
    if protocol is None:
        raise InputError(f"task '{task.name}' has no protocol (steps, command) to benchmark; add one to the task file")
    t0 = time.perf_counter()
    try:
        controller = Controller(robot, task, backend=backend, **(options or {}))
    except CcmcError as exc:
        return BenchCell(task.name, robot.name, robot.n_free, backend, error=str(exc))
    controller.step(np.zeros(robot.n), protocol.command)  # cvxpy compiles, solvers are built, here
    compile_time = time.perf_counter() - t0
    count = steps if steps is not None else max(1000, protocol.steps)
    before = _shortcuts(controller)
    times, solves, statuses = time_controller(controller, protocol.command, protocol.steps, count, warmup)
    shortcut = (_shortcuts(controller) - before) / (count + warmup)
    return BenchCell(
        task.name,
        robot.name,
        robot.n_free,
        backend,
        steps=count,
        compile_time=compile_time,
        median=float(np.median(times)),
        p99=float(np.percentile(times, 99)),
        solve_median=float(np.median(solves)),
        statuses=dict(statuses),
        path=_path(controller),
        shortcut=shortcut,
    )


def _path(controller: Controller) -> str:
    return "compiled" if controller.problem.compiled_loops else "numpy"


def _shortcuts(controller: Controller) -> int:
    backend = controller.backend
    warm = getattr(backend, "warm", None)
    return (warm.taken if warm is not None else 0) + int(getattr(backend, "polished", 0))


def resolve_backends(backend: str | Sequence[str]) -> list[str]:
    """``'all'`` -> every registered backend (reference first); else the named ones, checked."""
    names = list(BACKENDS) if backend == "all" else [backend] if isinstance(backend, str) else list(backend)
    for name in names:
        if name not in BACKENDS:
            raise InputError(unknown_name("backend", name, [*BACKENDS, "all"]))
    return sorted(names, key=lambda b: b != REFERENCE)


CellCallback = Callable[["BenchCell", int, int], None]
"""``on_cell(cell, done, total)``: called after each cell is measured (``done`` from 1)."""
StartCallback = Callable[[str, str, str, int, int], None]
"""``on_start(task, robot, backend, index, total)``: called before each cell (``index`` from 0)."""


def table_ii(
    backend: str | Sequence[str] = "all",
    steps: int | None = None,
    tasks: Sequence[str | Path] = TABLE_II_TASKS,
    robots: Sequence[str | Path] = TABLE_II_ROBOTS,
    warmup: int = 20,
    options: dict[str, Any] | None = None,
    on_cell: CellCallback | None = None,
    on_start: StartCallback | None = None,
) -> list[BenchCell]:
    """Every task x robot x backend cell; names are files in the repository's tasks/ and robots/.

    Cells run task by task, robot by robot, the reference backend first; ``on_start`` and
    ``on_cell`` report each as it starts and when it is measured (``ccmc bench`` prints its row
    then, with its speedup over the reference measured just before).
    """
    names = resolve_backends(backend)
    loaded_robots = [load_robot(_file(r, "robots")) for r in robots]
    loaded_tasks = [load_task(_file(t, "tasks")) for t in tasks]
    total = len(loaded_tasks) * len(loaded_robots) * len(names)
    cells: list[BenchCell] = []
    for task in loaded_tasks:
        for robot in loaded_robots:
            for name in names:
                if on_start is not None:
                    on_start(task.name, robot.name, name, len(cells), total)
                cells.append(bench_cell(robot, task, name, steps, warmup, options))
                if on_cell is not None:
                    on_cell(cells[-1], len(cells), total)
    return cells


def _file(name: str | Path, folder: str) -> Path:
    path = Path(name)
    if path.suffix in (".yaml", ".yml") or path.exists():
        return path
    return REPO / folder / f"{name}.yaml"


def speedups(cells: Sequence[BenchCell]) -> dict[tuple[str, str, str], float]:
    """(task, robot, backend) -> reference median / backend median, from the same run."""
    ref = {(c.task, c.robot): c.median for c in cells if c.backend == REFERENCE and c.median > 0}
    out = {}
    for c in cells:
        r = ref.get((c.task, c.robot))
        if r and c.median > 0:
            out[(c.task, c.robot, c.backend)] = r / c.median
    return out


def to_json(cells: Sequence[BenchCell], options: dict[str, Any] | None = None) -> dict[str, Any]:
    """The run as plain data: machine, one entry per cell (times in seconds, rate in Hz)."""
    ratio = speedups(cells)
    rows = []
    for c in cells:
        row = asdict(c)
        row["rate_hz"] = c.rate
        row["speedup_vs_reference"] = ratio.get((c.task, c.robot, c.backend))
        rows.append(row)
    return {"machine": machine(), "reference": REFERENCE, "controller_options": options or {}, "cells": rows}


def table_header() -> list[str]:
    """The column titles of :func:`format_table` and the rule under them."""
    head = f"{'task':<16}{'robot':<14}{'axes':>4}  {'backend':<9}{'rate Hz':>9}{'median us':>11}{'p99 us':>9}"
    head += f"{'solve us':>10}{'compile ms':>12}{'speedup':>9}  {'path':<9}{'exact':>6}"
    return [head, "-" * len(head)]


def format_row(c: BenchCell, speedup: float | None = None) -> str:
    """One row of :func:`format_table` (``speedup``: the reference's median over this one's)."""
    lead = f"{c.task:<16}{c.robot:<14}{c.axes:>4}  {c.backend:<9}"
    if c.error:
        return lead + f"  not run: {c.error}"
    return (
        lead
        + f"{c.rate:>9.0f}{c.median * 1e6:>11.1f}{c.p99 * 1e6:>9.1f}{c.solve_median * 1e6:>10.1f}"
        + f"{c.compile_time * 1e3:>12.1f}{'' if speedup is None else f'{speedup:>8.1f}x':>9}"
        + f"  {c.path:<9}{f'{100 * c.shortcut:.0f}%' if c.shortcut else '':>6}"
    )


class TableWriter:
    """Rows as the cells are measured: a "not run" reason shown once per backend, the repeats
    counted and summed up at the end (``daqp`` without its package would say so on every cell)."""

    def __init__(self) -> None:
        self.cells: list[BenchCell] = []
        self.shown_errors: set[tuple[str, str]] = set()
        self.repeats: Counter[tuple[str, str]] = Counter()

    def row(self, cell: BenchCell) -> str | None:
        """The row for ``cell`` (None for a repeat of a reason shown already)."""
        self.cells.append(cell)
        if cell.error:
            key = (cell.backend, cell.error)
            if key in self.shown_errors:
                self.repeats[key] += 1
                return None
            self.shown_errors.add(key)
            return format_row(cell)
        ratio = speedups([c for c in self.cells if (c.task, c.robot) == (cell.task, cell.robot)])
        return format_row(cell, ratio.get((cell.task, cell.robot, cell.backend)))

    def footer(self) -> list[str]:
        """One line per reason that was repeated: on how many more cells."""
        return [
            f"{backend}: not run on {_cells(count)} more for the same reason ({error.split(';')[0]})"
            for (backend, error), count in self.repeats.items()
        ]


def _cells(count: int) -> str:
    return f"{count} cell{'s' if count != 1 else ''}"


def format_table(cells: Sequence[BenchCell]) -> str:
    """A Table II-style text table: one row per task x robot x backend (a repeated "not run"
    reason once, then counted)."""
    writer = TableWriter()
    rows = [row for row in (writer.row(c) for c in cells) if row is not None]
    return "\n".join([*table_header(), *rows, *writer.footer()])
