"""Validate robot and task files: what ``ccmc validate`` runs, usable from Python."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

from ccmc.errors import CcmcError, SpecError, SpecIssue
from ccmc.spec.loader import load_source

ROBOT_KEYS = {"chain", "joints", "extend", "lock"}
TASK_KEYS = {"command", "objectives", "constraints", "protocol"}
SWEEP_KEYS = {"tasks", "robots", "axes"}


@dataclass
class ValidationReport:
    """Files checked, and every issue found (empty when all are valid)."""

    checked: list[str] = field(default_factory=list)
    issues: list[SpecIssue] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.issues


def expand_paths(paths: Iterable[str | Path]) -> list[Path]:
    """Files as given; directories expand to the ``*.yaml`` / ``*.yml`` files under them."""
    out: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            out += sorted(f for f in p.rglob("*") if f.suffix in (".yaml", ".yml") and f.is_file())
        else:
            out.append(p)
    return out


def file_kind(path: Path) -> str:
    """'robot', 'task' or 'sweep', from the file's top-level keys; SpecError if none."""
    source = load_source(path)
    keys = set(source.data)
    if keys & SWEEP_KEYS:  # (a sweep may have a command too)
        return "sweep"
    if keys & ROBOT_KEYS:
        return "robot"
    if keys & TASK_KEYS:
        return "task"
    raise SpecError(
        [
            SpecIssue(
                str(path), 1, 1, "", "neither a robot file (chain/joints or extend) nor a task file (command)"
            )
        ]
    )


def validate_paths(paths: Iterable[str | Path], robot: str | Path | None = None) -> ValidationReport:
    """Check every file; with ``robot``, also compile each task against that robot."""
    from ccmc.compiler import compile_task
    from ccmc.robot import Robot
    from ccmc.robot_file import load_robot
    from ccmc.task_file import load_task

    report = ValidationReport()
    robot_obj: Robot | None = None
    if robot is not None:
        try:
            robot_obj = load_robot(robot)
        except SpecError as exc:
            report.issues += exc.issues
            return report
    for path in expand_paths(paths):
        report.checked.append(str(path))
        try:
            kind = file_kind(path)
            if kind == "robot":
                load_robot(path)
            elif kind == "sweep":
                from ccmc.sweep.plan import plan_sweep

                plan_sweep(path)  # its names against its own robots and tasks, every variant compiled
            else:
                task = load_task(path)
                if robot_obj is not None:
                    compile_task(robot_obj, task)
        except SpecError as exc:
            report.issues += exc.issues
        except CcmcError as exc:
            report.issues.append(SpecIssue(str(path), 0, 0, "", str(exc)))
    return report
