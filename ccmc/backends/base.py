"""What a backend does: solve the compiled problem at the current Parameter values."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Literal

from ccmc.kinematics.transforms import Array

SolveStatus = Literal["optimal", "infeasible", "error"]

CLARABEL_SETTINGS: dict[str, float] = {
    "tol_gap_abs": 1e-16,
    "tol_gap_rel": 1e-16,
    "tol_feas": 1e-12,
    "tol_ktratio": 1e-12,
}
"""Clarabel tolerances of every Clarabel-based backend. The objectives of Table I are tiny
(weights ~ pi/180 and 0.1 pi/180 give costs ~1e-6), so Clarabel's default 1e-8 gap leaves
dq errors ~1e-5 on poorly weighted joints; these give ~1e-9 against an independent active-set
solve (tests/test_controller.py) in about the same number of iterations (<= 14 on Table I); the gap
tolerances are 1e-16 because at 1e-14 flat directions (weight-L prismatic joints, eigenvalue
~3e-6 of the Hessian) were still off by up to 1.5e-6 mm on zoom-gaze (tests/test_backends.py
compares the backends on every step of the 8 Section V runs); it costs about one iteration."""


@dataclass(frozen=True)
class SolveOutcome:
    """A backend's answer: ``dq`` is None unless ``status == 'optimal'``."""

    status: SolveStatus
    dq: Array | None
    detail: str = ""


class Backend(ABC):
    """Solves a :class:`~ccmc.compiler.CompiledTask` whose Parameters are already set."""

    name: str

    @abstractmethod
    def solve(self) -> SolveOutcome:
        """Solve at the current Parameter values; never raises for solver trouble."""
