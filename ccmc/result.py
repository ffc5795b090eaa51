"""What a control step returns: :class:`StepResult`, and the closed set of statuses."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from ccmc.kinematics.transforms import Array

Status = Literal[
    "ok", "outside-limits", "infeasible", "invalid-input", "solver-error", "unverified", "deadline", "singular"
]

STATUSES: dict[str, str] = {
    "ok": "the commanded motion within all hard constraints; dq is executed",
    "outside-limits": "the start was outside joint limits; dq moves no joint further out and meets every "
    "other constraint",
    "infeasible": "the hard constraints cannot all be met; dq is zero and `blocking` names the conflicting rows",
    "invalid-input": "q or the command is not real numbers of the right shape, finite and within 1e9, or the "
    "step's problem data are not finite; dq is zero",
    "solver-error": "the solver failed or returned no finite solution; dq is zero",
    "unverified": "the solver's dq failed ccmc's own check of the hard constraints; dq is zero",
    "deadline": "the step took longer than the controller's time budget; dq is zero (hold position)",
    "singular": "the kinematics are not finite, or a constrained frame is singular and the actual motion "
    "breaks its hard constraints, so they cannot be verified; dq is zero",
}
"""Every status a step can return, with what it means. Only ``MOVING`` statuses move the robot."""

MOVING = frozenset({"ok", "outside-limits"})


@dataclass(frozen=True)
class StepResult:
    """The outcome of one ``Controller.step`` (mm, rad, seconds).

    ``dq`` is all zeros unless ``status`` is in ``MOVING``. ``achieved`` is the linearized
    displacement of the command frame, J_c dq. ``residuals`` maps each objective to its
    weighted residual norm; ``active`` lists hard-constraint rows at their bound;
    ``blocking`` the rows that make an infeasible step infeasible, each with the amount.
    """

    dq: Array
    status: Status
    message: str = ""
    blocking: tuple[str, ...] = ()
    achieved: Array = field(default_factory=lambda: np.zeros(6))
    residuals: dict[str, float] = field(default_factory=dict)
    active: tuple[str, ...] = ()
    nonlinear: dict[str, float] = field(default_factory=dict)
    """Per hard constraint, its violation by the actual motion (FK after q + dq): the
    linearization error of the step (mm / rad; 0 where it holds)."""
    solve_time: float = 0.0
    step_time: float = 0.0

    @classmethod
    def of_step(
        cls,
        *,
        dq: Array,
        status: Status,
        message: str,
        achieved: Array,
        residuals: dict[str, float],
        active: tuple[str, ...],
        nonlinear: dict[str, float],
        solve_time: float,
        step_time: float,
    ) -> StepResult:
        """The same as the constructor with these fields (and no ``blocking``), in a fraction
        of its time: the control loop's hot path (a frozen dataclass sets fields one by one)."""
        out = object.__new__(cls)
        out.__dict__.update(
            dq=dq,
            status=status,
            message=message,
            blocking=(),
            achieved=achieved,
            residuals=residuals,
            active=active,
            nonlinear=nonlinear,
            solve_time=solve_time,
            step_time=step_time,
        )
        return out

    @property
    def ok(self) -> bool:
        """True when the step executed the commanded motion (status ``ok``)."""
        return self.status == "ok"

    @property
    def moved(self) -> bool:
        """True when dq is to be executed (``ok`` or ``outside-limits``)."""
        return self.status in MOVING
