"""Weighted least-squares objective in one task frame: ``||W (J_f dq - target)||`` (eq. 16)."""

from __future__ import annotations

import math

import cvxpy as cp
import numpy as np

from ccmc.errors import InputError
from ccmc.kinematics.transforms import Array
from ccmc.limits import MAX_WEIGHT
from ccmc.revision import Watched
from ccmc.terms.base import ObjectiveTerm, _safe
from ccmc.terms.frame import FrameRows
from ccmc.terms.state import StepState
from ccmc.values import frozen, real_vector


class FrameObjective(ObjectiveTerm):
    """``||diag(w) (J_f dq - target)||^2`` over all DOF of a frame (or of joint space).

    ``W J`` and ``W target`` are computed in numpy and passed as single Parameters, which
    keeps the problem DPP and lets the weights change between steps without a rebuild.
    """

    # assigning it is checked and bumps the task's revision (the fast path lays it out again)
    weights = Watched()
    """Effective weight per DOF (importance x scale), read-only; assign a new vector to change it."""

    def __init__(self, name: str, rows: FrameRows, weights: Array, n: int, scale: Array | None = None) -> None:
        self.name = name
        self.rows = rows
        self._k = len(rows.dofs)
        self.weights = weights
        self.scale = frozen(np.ones(len(self.weights)) if scale is None else scale)
        """Dimensional scale per DOF (eq. 21); ``weights = importance * scale``."""
        k = len(rows.dofs)
        self._WJ = cp.Parameter((k, n), name=f"{_safe(name)}_WJ")
        self._Wt = cp.Parameter(k, name=f"{_safe(name)}_Wt")
        self._J = np.zeros((k, n))
        self._t = np.zeros(k)
        self.WJ_value = np.zeros((k, n))
        """This step's ``W J`` (the value of the term's Parameter), for QP backends."""
        self.Wt_value = np.zeros(k)
        """This step's ``W target``."""

    def build(self, dq: cp.Variable) -> cp.Expression:
        return cp.sum_squares(self._WJ @ dq - self._Wt)

    def update(self, state: StepState) -> None:
        self._J = self.rows.jacobian(state)
        self._t = self.rows.target(state)
        w = self.weights
        self.WJ_value = w[:, None] * self._J
        self.Wt_value = w * self._t
        # save_value: the .value setter's checks cost ~80 us a call; shapes are fixed at build
        self._WJ.save_value(self.WJ_value)
        self._Wt.save_value(self.Wt_value)

    def _check_weights(self, weights: object) -> Array:
        w = real_vector(weights, self._k, f"the weights of objective '{self.name}'", limit=MAX_WEIGHT)
        if w.min(initial=0.0) < 0.0:
            raise InputError(f"the weights of objective '{self.name}' must be >= 0, got {w.tolist()}")
        return frozen(w)

    def set_weights(self, weights: Array) -> None:
        """New weights (importance x scale, one per DOF, each in [0, ccmc.limits.MAX_WEIGHT]);
        they take effect at the next step."""
        self.weights = weights

    def residual(self, dq: Array) -> float:
        e = self._J @ dq - self._t
        e *= self.weights
        return math.sqrt(e.dot(e))  # = np.linalg.norm(e), without its Python layers

    def error(self, dq: Array) -> Array:
        """Unweighted error ``J dq - target`` (mm / rad per DOF)."""
        return self._J @ dq - self._t
