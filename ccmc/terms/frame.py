"""Selecting a frame's rows: which DOF, which target, which bound, at each step."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ccmc.errors import InputError
from ccmc.kinematics.transforms import Array
from ccmc.limits import UNBOUNDED
from ccmc.revision import Sealed
from ccmc.terms.state import StepState
from ccmc.values import frozen, real_vector


@dataclass
class FrameRows(Sealed):
    """DOF ``dofs`` (indices) of ``frame``, with a target of kind command/carried/zero/constant.

    The error of these rows is ``e = J[dofs] dq - target[dofs]``.
    """

    frame: str
    dofs: np.ndarray  # integer indices
    target_kind: str  # "command" | "carried" | "zero" | "constant"
    constant: Array | None = None  # full-length target for "constant"
    size: int = 6  # DOF of the frame: 6, or n for joint space

    FIXED = frozenset({"frame", "dofs", "target_kind", "constant", "size"})
    REBUILD = "compile the task anew"

    def __post_init__(self) -> None:
        self.dofs = frozen(self.dofs, dtype=np.intp)
        if self.constant is not None:
            self.constant = frozen(self.constant)
        self._zero = np.zeros(len(self.dofs))
        self._all = bool(np.array_equal(self.dofs, np.arange(self.size)))
        self.seal()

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


class Bound(Sealed):
    """A bound vector ``constant + factor * |dx_d[of]|`` (one entry per row): a BoundFn whose
    coefficients the controller's fast path reads directly. ``-bound`` negates both.

    Both are checked when the bound is made (real, finite; :class:`~ccmc.errors.InputError`
    otherwise) and fixed after; a constant beyond ``ccmc.limits.UNBOUNDED`` acts as that far.
    """

    FIXED = frozenset({"constant", "factor", "of"})
    REBUILD = "make a new bound"

    def __init__(self, constant: Array, factor: Array | None = None, of: str = "translation") -> None:
        if of not in MAGNITUDES:
            raise InputError(f"a relative bound scales with one of {', '.join(MAGNITUDES)}, not {of!r}")
        size = np.size(constant) if isinstance(constant, np.ndarray | list | tuple) else 1
        c = real_vector(np.ravel(constant) if isinstance(constant, np.ndarray) else constant, size, "a bound",
                        limit=np.inf)  # fmt: skip
        self.constant = frozen(np.clip(c, -UNBOUNDED, UNBOUNDED))
        f = np.zeros(size) if factor is None else real_vector(factor, size, "a relative bound's factor", limit=np.inf)
        self.factor = frozen(np.clip(f, -UNBOUNDED, UNBOUNDED))
        self.of = of
        self._relative = bool(np.any(self.factor != 0.0))
        self.seal()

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

    def __repr__(self) -> str:
        return f"Bound(constant={self.constant.tolist()}, factor={self.factor.tolist()}, of={self.of!r})"

    def __neg__(self) -> Bound:
        return Bound(-self.constant, -self.factor, self.of)


def constant_bound(values: Array) -> Bound:
    """The same ``values`` every step."""
    return Bound(values)


def relative_bound(factor: float, of: str, k: int) -> Bound:
    """``factor * |dx_d[of]|`` for each of ``k`` rows."""
    return Bound(np.zeros(k), np.full(k, float(factor)), of)


def checked_bound(fn: object, rows: int, what: str) -> BoundFn | None:
    """``fn`` if it can bound ``rows`` rows: None (no bound), a :class:`Bound` of that size, or a
    function of the step (checked when it runs: a non-finite value holds the robot)."""
    if fn is None or (isinstance(fn, Bound) and fn.constant.shape == (rows,)):
        return fn
    if isinstance(fn, Bound):
        raise InputError(f"{what} needs a bound of {rows} entries, got {len(fn.constant)}")
    if callable(fn):
        return fn
    raise InputError(f"{what} must be a Bound (ccmc.terms.frame.constant_bound / relative_bound) or a function of "
                     f"the step, got {fn!r:.80}")  # fmt: skip


def negated(fn: BoundFn) -> BoundFn:
    """``-fn``: the lower side of a symmetric bound."""
    if isinstance(fn, Bound):
        return -fn

    def lower(state: StepState) -> Array:
        return -fn(state)

    return lower
