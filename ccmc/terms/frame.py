"""Selecting a frame's rows: which DOF, which target, which bound, at each step."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ccmc.kinematics.transforms import Array
from ccmc.terms.state import StepState


@dataclass
class FrameRows:
    """DOF ``dofs`` (indices) of ``frame``, with a target of kind command/carried/zero/constant.

    The error of these rows is ``e = J[dofs] dq - target[dofs]``.
    """

    frame: str
    dofs: np.ndarray  # integer indices
    target_kind: str  # "command" | "carried" | "zero" | "constant"
    constant: Array | None = None  # full-length target for "constant"
    size: int = 6  # DOF of the frame: 6, or n for joint space

    def __post_init__(self) -> None:
        self._zero = np.zeros(len(self.dofs))
        self._all = bool(np.array_equal(self.dofs, np.arange(self.size)))

    def jacobian(self, state: StepState) -> Array:
        J = state.jacobians[self.frame]
        return J if self._all else J[self.dofs]

    def target(self, state: StepState) -> Array:
        kind = self.target_kind
        if kind == "zero":
            return self._zero
        if kind == "command":
            full = state.command
        elif kind == "carried":
            full = state.carried(self.frame)
        else:
            assert self.constant is not None
            full = self.constant
        return full if self._all else full[self.dofs]


BoundFn = Callable[[StepState], Array]
"""Per-step value of a bound vector (one entry per DOF row)."""


def constant_bound(values: Array) -> BoundFn:
    def fn(state: StepState) -> Array:
        return values

    return fn


def relative_bound(factor: float, of: str, k: int) -> BoundFn:
    """``factor * |dx_d[of]|`` for each of ``k`` rows."""
    ones = np.ones(k)

    def fn(state: StepState) -> Array:
        if of == "translation":
            mag = state.command_translation
        elif of == "rotation":
            mag = state.command_rotation
        else:
            mag = float(np.linalg.norm(state.command))
        return factor * mag * ones

    return fn
