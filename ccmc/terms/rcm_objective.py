"""The shaft pulled back to the port: an objective on the rcm constraint's port offset.

An ``rcm`` constraint (:mod:`ccmc.terms.rcm`) bounds the port's lateral offset from the shaft
after the step, ``||o(dq)|| <= eps``, but does not prefer any offset within it: with a joint
objective that favours small motions the shaft rides at the bound (0.46-0.48 mm with eps 0.5
mm over the shipped rcm runs). This objective minimizes the offset itself,

    ``w^2 ||o(dq)||^2``,  ``o(dq) = c_xy - A dq``  (mm),

on the same two rows (:class:`~ccmc.terms.rcm.PortRows`: the error ``A dq - c_xy`` is minus
the offset after the step), so that each step also moves the shaft back toward the port and
the bound stays a safety limit. ``w`` is importance x dimensional scale (eq. 21; by default
pi/180 per mm: 1 mm off the port weighs like 1 deg of a frame's rotation). An objective and a
constraint of one task on the same frame and port share their rows (the first of each, when
there are several): each step writes them once, and moving the port (``set_port``, on either)
moves it for both.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from ccmc.kinematics.transforms import Array
from ccmc.spec.task import DIMENSION_SCALE, RcmObjectiveSpec
from ccmc.terms.objective import FrameObjective
from ccmc.terms.rcm import PortRows, port_position, shared_port_rows
from ccmc.terms.registry import Build, PathKey, builds

if TYPE_CHECKING:
    from ccmc.resolve import Resolver


class RcmObjective(FrameObjective):
    """``||diag(w, w) (A dq - c_xy)||^2``: the port's offset from the shaft after the step,
    weighted (see the module doc). The port moves with :meth:`set_port`, the weight with
    :meth:`~ccmc.terms.base.Objective.set_weights` (two equal entries)."""

    rows: PortRows

    def set_port(self, port_base: Any) -> None:
        """Move the port (base coordinates, mm) from the next step on: also the port of the
        task's rcm constraint on the same frame and port, whose rows these are."""
        self.rows.set_port(port_base)

    @property
    def port(self) -> Array:
        """The port (base coordinates, mm)."""
        return self.rows.port


@builds(RcmObjectiveSpec)
def build_rcm_objective(res: Resolver, spec: RcmObjectiveSpec, path: PathKey) -> Build | None:
    """``{kind: rcm, frame, port, weights, scale}`` in objectives: the shaft pulled to the port."""
    frame_ok = res.frame(spec.frame, (*path, "frame"), cartesian="rcm")
    port = port_position(res, spec.port, (*path, "port"))
    raw: list[Any] = spec.weights if isinstance(spec.weights, list) else [spec.weights]
    if len(raw) != 1:
        res.error((*path, "weights"), f"the port offset is one distance: give one weight, got {len(raw)}")
        return None
    scale = DIMENSION_SCALE if spec.scale is None else float(spec.scale)
    w = res.weights(raw, scale, "rcm", 1, path)
    if not frame_ok or port is None or w is None:
        return None
    n, rows, weights = res.robot.n, shared_port_rows(res, spec.frame, port, "objective"), np.repeat(w, 2)
    scales = np.full(2, scale)
    return Build(f"rcm {spec.frame}", lambda name: RcmObjective(name, rows(), weights, n, scales))
