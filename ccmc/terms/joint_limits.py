"""Joint limits (eq. 10-12) and per-step locks: bounds on dq joint by joint."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ccmc.errors import did_you_mean
from ccmc.kinematics.transforms import Array
from ccmc.limits import UNBOUNDED
from ccmc.spec.task import JointLimitsSpec
from ccmc.terms.base import Constraint
from ccmc.terms.registry import Build, PathKey, builds
from ccmc.terms.rows import Block, FrameRows, block
from ccmc.values import frozen

if TYPE_CHECKING:
    from ccmc.resolve import Resolver


class JointBox(Constraint):
    """Rows ``dq_i <= beta_i`` and ``-dq_i <= beta'_i`` for the joints ``index``, named
    ``<name> <joint> upper|lower``: the solvers' simple bounds on dq."""

    def __init__(self, name: str, index: np.ndarray, joint_names: list[str], units: list[str], n: int) -> None:
        self.name = name
        self.n = n
        self.index = frozen(index, dtype=np.intp)
        self.rows = FrameRows("joints", self.index, "zero", None, n)
        self.row_names = [f"{name} {joint_names[i]} {s}" for s in ("upper", "lower") for i in self.index]
        self.units = [units[i] for _ in range(2) for i in self.index]

    def _rows(self) -> Array:
        k = len(self.index)
        return np.concatenate((np.eye(k), -np.eye(k)))


class JointLimits(JointBox):
    """``q_lo - q <= dq <= q_hi - q`` for the joints ``index``.

    A joint that starts outside its limits may not move further out: its margin on that side
    is clamped to 0 (every step from there moves it back in or holds it). A margin beyond
    ``ccmc.limits.UNBOUNDED`` acts as that far (a limit of 1e20 keeps the solvers' data sane).
    """

    def block(self, limits: tuple[Array, Array]) -> Block:
        lo, hi = limits
        idx, k = self.index, len(self.index)
        self._limits = (lo[idx], hi[idx])
        return block(
            "inequality", self.rows, self._rows(), self.row_names, self.units, np.concatenate((hi[idx], -lo[idx])),
            Q=-self._rows(), floor=np.zeros(2 * k), cap=np.full(2 * k, UNBOUNDED), box=True,
        )  # fmt: skip

    def describe(self, row: int, value: float, beta: float, q: Array, dq: Array) -> str:
        k = len(self.index)
        j = int(self.index[row % k])
        upper = row < k
        needs = q[j] + value if upper else q[j] - value
        limit = self._limits[1][row] if upper else self._limits[0][row - k]
        u = self.units[row]
        return f"needs {needs:.6g} {u}, limit {limit:.6g} {u}"


class JointLock(JointBox):
    """``|dq_i| <= band_i`` for locked joints: held to a small band of motion per step."""

    def __init__(
        self, name: str, index: np.ndarray, bands: Array, joint_names: list[str], units: list[str], n: int
    ) -> None:
        super().__init__(name, index, joint_names, units, n)
        self.bands = frozen(np.concatenate((bands, bands)))

    def block(self, limits: tuple[Array, Array]) -> Block:
        return block("inequality", self.rows, self._rows(), self.row_names, self.units, self.bands, box=True)

    def describe(self, row: int, value: float, beta: float, q: Array, dq: Array) -> str:
        u = self.units[row]
        return f"needs {abs(value):.4g} {u} of motion, locked to {self.bands[row]:.4g} {u}"


@builds(JointLimitsSpec)
def build_joint_limits(res: Resolver, spec: JointLimitsSpec, path: PathKey) -> Build | None:
    """``{kind: joint-limits, joints: all | [names]}`` (eq. 10-12)."""
    robot = res.robot
    if spec.joints == "all":
        index = np.arange(robot.n)
    else:
        bad = [j for j in spec.joints if j not in robot.joint_names]
        if bad:
            hint = did_you_mean(bad[0], robot.joint_names)
            res.error((*path, "joints"), f"unknown joint '{bad[0]}'{hint}; joints: {', '.join(robot.joint_names)}")
            return None
        index = np.array([robot.joint_names.index(j) for j in spec.joints], dtype=np.intp)
    names, units, n = list(robot.joint_names), res.units("joints"), robot.n
    return Build("joint-limits", lambda name: JointLimits(name, index, names, units, n))
