"""ccmc: constrained Cartesian motion control (Funda, Taylor et al., IEEE T-RA 1996).

Robots and tasks are YAML data; a task compiled with a robot is one parametrized cvxpy
problem, solved once per control step by :class:`Controller`, which either executes the
commanded motion within every hard constraint or does not move.
"""

from ccmc.compiler import CompiledTask, compile_task
from ccmc.controller import Controller
from ccmc.errors import CcmcError, CompileError, InputError, SolverError, SpecError, SpecIssue
from ccmc.result import MOVING, STATUSES, StepResult
from ccmc.robot import Robot
from ccmc.robot_file import load_robot
from ccmc.spec.task import TaskSpec
from ccmc.task_file import Task, load_task, new_task
from ccmc.teleop import TeleopLoop
from ccmc.terms.registry import register_kind

__version__ = "0.1.0"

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
