"""Joint limits (eq. 10-12) and per-step locks: box constraints on dq."""

from __future__ import annotations

import numpy as np

from ccmc.kinematics.transforms import Array
from ccmc.terms.base import RowsConstraint
from ccmc.terms.state import StepState


class JointLimits(RowsConstraint):
    """``q_lo - q <= dq <= q_hi - q`` for the joints ``index``.

    A joint that starts outside its limits may not move further out: its margin on that
    side is clamped to 0 (so every step from there moves it back in or holds it).
    """

    def __init__(self, name: str, index: np.ndarray, joint_names: list[str], units: list[str], n: int) -> None:
        self.index = np.asarray(index, dtype=np.intp)
        k = len(self.index)
        E = np.zeros((k, n))
        E[np.arange(k), self.index] = 1.0
        super().__init__(name, n, 2 * k, constant_G=np.concatenate((E, -E)))
        self.row_names = [f"{name} {joint_names[i]} {s}" for s in ("upper", "lower") for i in self.index]
        self.units = [units[i] for _ in range(2) for i in self.index]
        self.q = np.zeros(n)
        self.lower_margin = np.zeros(k)
        self.upper_margin = np.zeros(k)
        self.limits = np.zeros(2 * k)

    def update(self, state: StepState) -> None:
        q = state.q[self.index]
        lo = state.lower[self.index]
        hi = state.upper[self.index]
        self.q = state.q
        self.upper_margin = np.maximum(hi - q, 0.0)
        self.lower_margin = np.minimum(lo - q, 0.0)
        self.limits = np.concatenate((hi, lo))
        self.set_rows(None, np.concatenate((self.upper_margin, -self.lower_margin)))

    def outside(self, state: StepState) -> list[str]:
        """Joints of this term that are outside their limits at ``state.q``."""
        q = state.q[self.index]
        out = (q < state.lower[self.index]) | (q > state.upper[self.index])
        return [self.row_names[i].split(" ")[-2] for i in np.flatnonzero(out)]

    def describe_slack(self, index: int, slack: float, dq: Array) -> str:
        k = len(self.index)
        j = self.index[index % k]
        u = self.units[index]
        needs = self.q[j] + dq[j]
        return f"needs {needs:.6g} {u}, limit {self.limits[index]:.6g} {u}"

    def clip(self, dq: Array) -> Array:
        """dq clipped into the joint box (exactly, in floating point): q + dq within limits."""
        out = dq.copy()
        idx = self.index
        d = np.clip(out[idx], self.lower_margin, self.upper_margin)
        # q + (hi - q) can round above hi: step such dq towards zero by one ulp until exact
        q = self.q[idx]
        hi = np.maximum(self.limits[: len(idx)], q)
        lo = np.minimum(self.limits[len(idx) :], q)
        for _ in range(4):
            over = q + d > hi
            under = q + d < lo
            if not (over.any() or under.any()):
                break
            d = np.where(over, np.nextafter(d, -np.inf), d)
            d = np.where(under, np.nextafter(d, np.inf), d)
        out[idx] = d
        return out


class JointLock(RowsConstraint):
    """``|dq_i| <= band_i`` for locked joints: held to a small band of motion per step."""

    def __init__(self, name: str, index: np.ndarray, bands: Array, joint_names: list[str], units: list[str], n: int) -> None:
        self.index = np.asarray(index, dtype=np.intp)
        k = len(self.index)
        E = np.zeros((k, n))
        E[np.arange(k), self.index] = 1.0
        super().__init__(name, n, 2 * k, constant_G=np.concatenate((E, -E)))
        self.row_names = [f"{name} {joint_names[i]} {s}" for s in ("upper", "lower") for i in self.index]
        self.units = [units[i] for _ in range(2) for i in self.index]
        self.bands = np.concatenate((bands, bands))

    def update(self, state: StepState) -> None:
        self.set_rows(None, self.bands)

    def describe_slack(self, index: int, slack: float, dq: Array) -> str:
        u = self.units[index]
        return f"needs {abs(self.bands[index]) + slack:.4g} {u} of motion, locked to {self.bands[index]:.4g} {u}"
