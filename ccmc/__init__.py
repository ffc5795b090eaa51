"""ccmc: constrained Cartesian motion control (Funda, Taylor et al., IEEE T-RA 1996).

Robots and tasks are YAML data; a task compiled with a robot is one parametrized cvxpy
problem, solved once per control step by :class:`Controller`, which either executes the
commanded motion within every hard constraint or does not move.

The public names below are imported on first use (PEP 562): ``import ccmc`` costs no more
than the errors module, so that a command that only reads files (``ccmc validate``,
``ccmc --help``) does not load cvxpy, scipy or numba. ``from ccmc import Controller`` and
``ccmc.Controller`` work as for any module.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from ccmc.errors import CcmcError, CompileError, InputError, SolverError, SpecError, SpecIssue

__version__ = "0.1.0"

_LAZY: dict[str, str] = {
    "CompiledTask": "ccmc.compiler",
    "compile_task": "ccmc.compiler",
    "Controller": "ccmc.controller",
    "MOVING": "ccmc.result",
    "STATUSES": "ccmc.result",
    "StepResult": "ccmc.result",
    "Robot": "ccmc.robot",
    "load_robot": "ccmc.robot_file",
    "TaskSpec": "ccmc.spec.task",
    "Task": "ccmc.task_file",
    "load_task": "ccmc.task_file",
    "new_task": "ccmc.task_file",
    "TeleopLoop": "ccmc.teleop",
    "register_kind": "ccmc.terms.registry",
}
"""Public name -> the module that defines it, imported when the name is first used."""

if TYPE_CHECKING:  # what a type checker (and an IDE) sees: the names themselves
    from ccmc.compiler import CompiledTask, compile_task
    from ccmc.controller import Controller
    from ccmc.result import MOVING, STATUSES, StepResult
    from ccmc.robot import Robot
    from ccmc.robot_file import load_robot
    from ccmc.spec.task import TaskSpec
    from ccmc.task_file import Task, load_task, new_task
    from ccmc.teleop import TeleopLoop
    from ccmc.terms.registry import register_kind


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'ccmc' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # later look-ups are plain attribute reads
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_LAZY})


__all__ = [
    "MOVING",
    "STATUSES",
    "CcmcError",
    "CompileError",
    "CompiledTask",
    "Controller",
    "InputError",
    "Robot",
    "SolverError",
    "SpecError",
    "SpecIssue",
    "StepResult",
    "Task",
    "TaskSpec",
    "TeleopLoop",
    "__version__",
    "compile_task",
    "load_robot",
    "load_task",
    "new_task",
    "register_kind",
]
