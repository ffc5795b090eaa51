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

MAGNITUDES = ("translation", "rotation", "all")
"""What a relative bound scales with: |dx_d[x, y, z]|, |dx_d[rx, ry, rz]| or |dx_d|."""


class Bound:
    """A bound vector ``constant + factor * |dx_d[of]|`` (one entry per row): a BoundFn whose
    coefficients the controller's fast path reads directly. ``-bound`` negates both."""

    def __init__(self, constant: Array, factor: Array | None = None, of: str = "translation") -> None:
        if of not in MAGNITUDES:
            raise ValueError(f"a relative bound scales with one of {', '.join(MAGNITUDES)}, not '{of}'")
        self.constant = np.asarray(constant, dtype=float)
        self.factor = np.zeros_like(self.constant) if factor is None else np.asarray(factor, dtype=float)
        self.of = of
        self._relative = bool(np.any(self.factor != 0.0))

    def __call__(self, state: StepState) -> Array:
        if not self._relative:
            return self.constant
        of = self.of
        if of == "translation":
            mag = state.command_translation
        elif of == "rotation":
            mag = state.command_rotation
        else:
            mag = float(np.linalg.norm(state.command))
        return self.constant + self.factor * mag

    def __neg__(self) -> Bound:
        return Bound(-self.constant, -self.factor, self.of)


def constant_bound(values: Array) -> Bound:
    """The same ``values`` every step."""
    return Bound(values)


def relative_bound(factor: float, of: str, k: int) -> Bound:
    """``factor * |dx_d[of]|`` for each of ``k`` rows."""
    return Bound(np.zeros(k), np.full(k, float(factor)), of)


def negated(fn: BoundFn) -> BoundFn:
    """``-fn``: the lower side of a symmetric bound."""
    if isinstance(fn, Bound):
        return -fn

    def lower(state: StepState) -> Array:
        return -fn(state)

    return lower
