"""Weighted least-squares objective in one task frame: ``||W (J_f dq - target)||`` (eq. 16)."""

from __future__ import annotations

import math

import cvxpy as cp
import numpy as np

from ccmc.kinematics.transforms import Array
from ccmc.revision import Watched
from ccmc.terms.base import ObjectiveTerm, _safe
from ccmc.terms.frame import FrameRows
from ccmc.terms.state import StepState


class FrameObjective(ObjectiveTerm):
    """``||diag(w) (J_f dq - target)||^2`` over all DOF of a frame (or of joint space).

    ``W J`` and ``W target`` are computed in numpy and passed as single Parameters, which
    keeps the problem DPP and lets the weights change between steps without a rebuild.
    """

    # assigning these bumps ccmc.revision (the fast path lays them out again)
    weights = Watched()

    def __init__(self, name: str, rows: FrameRows, weights: Array, n: int, scale: Array | None = None) -> None:
        self.name = name
        self.rows = rows
        self.weights = np.asarray(weights, dtype=float).copy()
        self.scale = np.ones(len(self.weights)) if scale is None else np.asarray(scale, dtype=float)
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

    def set_weights(self, weights: Array) -> None:
        """New weights (importance x scale, one per DOF); take effect at the next update."""
        self.weights = np.asarray(weights, dtype=float).copy()

    def residual(self, dq: Array) -> float:
        e = self._J @ dq - self._t
        e *= self.weights
        return math.sqrt(e.dot(e))  # = np.linalg.norm(e), without its Python layers

    def error(self, dq: Array) -> Array:
        """Unweighted error ``J dq - target`` (mm / rad per DOF)."""
        return self._J @ dq - self._t
