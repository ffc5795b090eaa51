"""Joint limits (eq. 10-12) and per-step locks: box constraints on dq."""

from __future__ import annotations

import numpy as np

from ccmc.kinematics.transforms import Array
from ccmc.limits import UNBOUNDED
from ccmc.terms.base import RowsConstraint
from ccmc.terms.state import StepState
from ccmc.values import frozen


class JointBox(RowsConstraint):
    """Rows ``dq_i <= upper_i`` and ``-dq_i <= -lower_i`` for the joints ``index``, named
    ``<name> <joint> upper|lower``; subclasses set the bounds each step."""

    def __init__(self, name: str, index: np.ndarray, joint_names: list[str], units: list[str], n: int) -> None:
        self.index = frozen(index, dtype=np.intp)
        k = len(self.index)
        E = np.zeros((k, n))
        E[np.arange(k), self.index] = 1.0
        super().__init__(name, n, 2 * k, constant_G=np.concatenate((E, -E)))
        self.row_names = [f"{name} {joint_names[i]} {s}" for s in ("upper", "lower") for i in self.index]
        self.units = [units[i] for _ in range(2) for i in self.index]


class JointLimits(JointBox):
    """``q_lo - q <= dq <= q_hi - q`` for the joints ``index``.

    A joint that starts outside its limits may not move further out: its margin on that
    side is clamped to 0 (so every step from there moves it back in or holds it).
    """

    def __init__(self, name: str, index: np.ndarray, joint_names: list[str], units: list[str], n: int) -> None:
        super().__init__(name, index, joint_names, units, n)
        k = len(self.index)
        self.q = np.zeros(n)
        self.lower_margin = np.zeros(k)
        self.upper_margin = np.zeros(k)
        self.limits = np.zeros(2 * k)
        self._all = bool(np.array_equal(self.index, np.arange(n)))  # every joint, in order: no gathers
        self._limits_of: tuple[Array, Array] | None = None
        self._hi_q = self._lo_q = np.zeros(k)

    def _select(self, state: StepState) -> tuple[Array, Array, Array]:
        if self._all:
            return state.q, state.lower, state.upper
        idx = self.index
        return state.q[idx], state.lower[idx], state.upper[idx]

    def update(self, state: StepState) -> None:
        q, lo, hi = self._select(state)
        self.q = state.q
        # clamped at 0 (a start outside stays or moves back in) and at UNBOUNDED (a huge limit
        # acts as one no step reaches, so that the solvers' data stay well scaled)
        upper_margin = hi - q
        np.clip(upper_margin, 0.0, UNBOUNDED, out=upper_margin)
        lower_margin = lo - q
        np.clip(lower_margin, -UNBOUNDED, 0.0, out=lower_margin)
        self.upper_margin, self.lower_margin = upper_margin, lower_margin
        if self._limits_of is None or self._limits_of[0] is not hi or self._limits_of[1] is not lo:
            self.limits = np.concatenate((hi, lo))
            self._limits_of = (hi, lo) if self._all else None
        # the box clip() keeps q + dq in (a start outside the limits may stay where it is)
        self._hi_q = np.maximum(hi, q)
        self._lo_q = np.minimum(lo, q)
        self.set_rows(None, np.concatenate((upper_margin, -lower_margin)))

    def outside(self, state: StepState) -> list[str]:
        """Joints of this term that are outside their limits at ``state.q``."""
        q, lo, hi = self._select(state)
        out = np.logical_or(q < lo, q > hi)
        if not out.any():
            return []
        return [self.row_names[i].split(" ")[-2] for i in np.flatnonzero(out)]

    def describe_slack(self, index: int, slack: float, dq: Array) -> str:
        k = len(self.index)
        j = self.index[index % k]
        u = self.units[index]
        needs = self.q[j] + dq[j]
        return f"needs {needs:.6g} {u}, limit {self.limits[index]:.6g} {u}"

    def clip(self, dq: Array) -> Array:
        """dq clipped into the joint box (exactly, in floating point): q + dq within limits."""
        idx = self.index
        # = np.clip (lower_margin <= 0 <= upper_margin), without its Python layers
        d = np.minimum(np.maximum(dq if self._all else dq[idx], self.lower_margin), self.upper_margin)
        # q + (hi - q) can round above hi: step such dq towards zero by one ulp until exact
        q = self.q if self._all else self.q[idx]
        hi, lo = self._hi_q, self._lo_q
        for _ in range(4):
            qd = q + d
            over = qd > hi
            under = qd < lo
            if not (over.any() or under.any()):
                break
            d = np.where(over, np.nextafter(d, -np.inf), d)
            d = np.where(under, np.nextafter(d, np.inf), d)
        if self._all:
            return d  # a new array: dq itself is never changed
        out = dq.copy()
        out[idx] = d
        return out


class JointLock(JointBox):
    """``|dq_i| <= band_i`` for locked joints: held to a small band of motion per step."""

    def __init__(
        self, name: str, index: np.ndarray, bands: Array, joint_names: list[str], units: list[str], n: int
    ) -> None:
        super().__init__(name, index, joint_names, units, n)
        self.bands = frozen(np.concatenate((bands, bands)))

    def update(self, state: StepState) -> None:
        self.set_rows(None, self.bands)

    def describe_slack(self, index: int, slack: float, dq: Array) -> str:
        u = self.units[index]
        return f"needs {abs(self.bands[index]) + slack:.4g} {u} of motion, locked to {self.bands[index]:.4g} {u}"
