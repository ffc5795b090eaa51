"""What a backend does: solve the compiled problem at the current Parameter values."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Literal

from ccmc.kinematics.transforms import Array

SolveStatus = Literal["optimal", "infeasible", "error"]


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
