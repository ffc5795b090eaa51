"""The worst runs of a sweep, run again with a step log that ``ccmc replay`` checks.

Worst first: runs with an error, then the fewest ok steps, the largest final tracking error,
the smallest margin to any hard constraint. Each of the sweep's ``worst`` runs is run again
in the driver, exactly as in the sweep (same inputs, fresh backend), with a
:class:`~ccmc.steplog.StepLog` into ``DIR/worst/<rank>-<key>/run.jsonl``. A run whose task
differs from its file (a ``bound`` or ``margin`` axis) gets its task file written beside the
log (with copies of the meshes it names), and one with swept joint limits a robot file
(extending a copy of the robot's files), so that the log names files that give the run's very
problem. The rerun's row is compared with the sweep's (every column but the timings): the
report says if they differ.
"""

from __future__ import annotations

import copy
import math
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ccmc.output import Outputs, write_text_file
from ccmc.sweep.plan import Plan, RunSpec
from ccmc.sweep.run import TIMING_COLUMNS, execute, prepare

WORST_FOLDER = "worst"


def _score(row: dict[str, Any], constraints: list[str]) -> tuple[float, ...]:
    margins = [row.get(f"margin.{c}") for c in constraints]
    smallest = min((m for m in margins if m is not None), default=math.inf)
    final = row.get("track_final_mm")
    return (
        0.0 if row.get("error_kind") else 1.0,
        float(row.get("ok_fraction") or 0.0),
        -(final if final is not None and math.isfinite(final) else math.inf),
        smallest,
        float(row["index"]),
    )


def worst_rows(plan: Plan, table: Any, count: int) -> list[dict[str, Any]]:
    """The ``count`` worst rows, worst first (the order of :func:`_score`), picked in columns:
    only those rows become Python objects, however many runs the sweep has."""
    from ccmc.sweep.report import _column

    n = table.num_rows
    margins = np.full(n, math.inf)
    for c in plan.constraints:
        m = _column(table, f"margin.{c}")
        margins = np.fmin(margins, np.where(np.isnan(m), math.inf, m))
    final = _column(table, "track_final_mm")
    error = np.asarray(table.column("error_kind").is_valid().to_numpy(zero_copy_only=False), dtype=bool)
    keys = (  # np.lexsort sorts by the last key first
        _column(table, "index"),
        margins,
        -np.where(np.isfinite(final), final, math.inf),
        np.nan_to_num(_column(table, "ok_fraction"), nan=0.0),
        np.where(error, 0.0, 1.0),
    )
    picked = np.lexsort(keys)[:count]
    rows = table.take(picked).to_pylist()
    rows.sort(key=lambda r: _score(r, plan.constraints))
    return rows


def write_worst(plan: Plan, table: Any, folder: Path) -> list[str]:
    """Rerun the worst runs with step logs; the report's lines about them."""
    count = plan.spec.worst
    if count == 0 or table.num_rows == 0:
        return []
    lines = [
        "## Worst runs",
        "",
        "Replay a run's log with `ccmc replay DIR/<log>` (bit-exact with the same backend).",
        "",
        "| rank | run | parameters | ok steps | first step not ok | error | step log |",
        "|---|---|---|---|---|---|---|",
    ]
    axis_columns = ["task", "robot", "mode", "backend", *(a.column for a in plan.axes)]
    for rank, row in enumerate(worst_rows(plan, table, count), start=1):
        run = plan.run(int(row["index"]))
        log, note = rerun_with_log(plan, run, row, folder / WORST_FOLDER / f"{rank}-{row['key'][:12]}")
        params = ", ".join(f"{c}={_short(row[c])}" for c in axis_columns)
        first = f"{row['first_bad_step']}: {row['first_bad_status']}" if row["first_bad_step"] else "-"
        if row["first_bad_blocking"]:
            first += " (" + "; ".join(row["first_bad_blocking"][:2]) + ")"
        error = (row["error"] or "-").replace("|", "/")[:120]
        where = f"`{log.relative_to(folder)}`" if log is not None else "-"
        lines.append(
            f"| {rank} | {row['index']} | {params} | {row['steps_ok']}/{row['steps']} | {first} | {error} "
            f"| {where}{note} |"
        )
    lines.append("")
    return lines


def _short(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    text = str(value)
    return text if len(text) <= 40 else text[:37] + "..."


def rerun_with_log(plan: Plan, run: RunSpec, row: dict[str, Any], folder: Path) -> tuple[Path | None, str]:
    """Run ``run`` again with a step log in ``folder``; (the log, a note for the report)."""
    from ccmc.steplog import StepLog

    if row.get("error_kind") in ("compile", "worker-died", "start"):
        return None, f" (no log: {row['error_kind']})"
    prepared = prepare(plan, run)
    if prepared.controller is None:
        return None, " (no log: it does not compile)"
    folder.mkdir(parents=True, exist_ok=True)
    task_path = Path(plan.tasks[run.task].path)
    robot_path = Path(plan.robots[run.robot].path)
    if run.variant or run.envelopes:
        task_path = _task_file(plan, run, folder)
    if run.limits:
        robot_path = _robot_file(plan, run, prepared, folder)
    target = folder / "run.jsonl"
    with Outputs() as outs:
        outs.add(target, "the step log")
        with outs.writing(target) as where:
            log = StepLog(where, prepared.controller, robot_path=robot_path, task_path=task_path)
            again = execute(plan, run, prepared, extra_on_step=log.on_step)
            log.close()
        outs.commit()
    same = all(_same(row.get(k), again.get(k)) for k in row if k not in TIMING_COLUMNS)
    return target, "" if same else " (the rerun differs from the sweep's row)"


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return bool(a == b)


def _task_file(plan: Plan, run: RunSpec, folder: Path) -> Path:
    """The task file with the run's bounds and margins (its meshes copied beside it)."""
    _, data = plan.task_variant(run)
    if run.envelopes:
        data = copy.deepcopy(data)
        where = plan.constraint_index[(run.task, run.robot)]
        for name, margin in run.envelopes:
            data["constraints"][where[name]]["margin"] = margin
    file = plan.tasks[run.task]
    if file.meshes:
        task_folder = folder / "task"
        if task_folder.exists():
            shutil.rmtree(task_folder)
        return file.write_copy(task_folder, _yaml(data).encode())
    path = folder / "task.yaml"
    write_text_file(path, _yaml(data), "the run's task file")
    return path


def _yaml(data: Any) -> str:
    return "# written by ccmc sweep: the task file with the run's bounds and margins\n" + yaml.safe_dump(
        data, sort_keys=False, allow_unicode=True
    )


def _robot_file(plan: Plan, run: RunSpec, prepared: Any, folder: Path) -> Path:
    """A robot file with the run's joint limits, extending a copy of the robot's own files."""
    robot = prepared.robot
    base = folder / "robot"
    for shipped in plan.robots[run.robot].files:
        target = base / shipped.relative
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes(shipped.data)
    lo, hi = (np.array(x) for x in prepared.limits)
    joints: dict[str, Any] = {}
    for joint, side, value in run.limits:
        j = robot.joint_index(joint)
        (lo if side == "lower" else hi)[j] = value
        joints[joint] = {"lower": float(lo[j]), "upper": float(hi[j]), "home": float(robot.home[j]),
                         "passive": bool(robot.passive[j])}  # fmt: skip
    data = {"extend": f"robot/{plan.robots[run.robot].files[0].relative}", "joints": joints}
    path = folder / "robot.yaml"
    text = "# written by ccmc sweep: the robot with the run's joint limits\n" + yaml.safe_dump(data, sort_keys=False)
    write_text_file(path, text, "the run's robot file")
    return path
