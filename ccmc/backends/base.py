"""What a backend does: solve one step's stacked problem, and what it answers."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, Literal

from ccmc.kinematics.transforms import Array

SolveStatus = Literal["optimal", "infeasible", "error"]

CLARABEL_SETTINGS: dict[str, float] = {
    "tol_gap_abs": 1e-10,
    "tol_gap_rel": 1e-10,
    "tol_feas": 1e-10,
    "tol_ktratio": 1e-8,
}
"""Clarabel tolerances of every Clarabel-based backend: 100x tighter than Clarabel's defaults.
With the compiler's OBJECTIVE_SCALE they give dq within ~1e-8 of an exact active-set solve on
every step of the Section V runs (tests/test_controller.py, tests/test_backends.py); tighter
gaps (1e-14 and below) only made Clarabel stop with InsufficientProgress on tuned-down
weights."""


@dataclass(frozen=True)
class SolveOutcome:
    """A backend's answer: ``dq`` is None unless ``status == 'optimal'``."""

    status: SolveStatus
    dq: Array | None
    detail: str = ""

    @classmethod
    def optimal(cls, dq: Array, detail: str) -> SolveOutcome:
        """``SolveOutcome("optimal", dq, detail)`` in a fraction of the constructor's time (the
        control loop's hot path; a frozen dataclass sets its fields one by one)."""
        out = object.__new__(cls)
        out.__dict__.update(status="optimal", dq=dq, detail=detail)
        return out


class Backend(ABC):
    """Solves one step's stacked problem (:class:`~ccmc.problem.StepProblem`, loaded).

    A backend holds only what is specific to its solver: how the stacked problem becomes the
    solver's data, and what the solver's answer means. ``cones``: it takes second-order cones.
    """

    name: str
    cones: bool = True

    @abstractmethod
    def solve(self, problem: Any) -> SolveOutcome:
        """Solve the loaded problem; never raises for solver trouble (an ``error`` outcome)."""
