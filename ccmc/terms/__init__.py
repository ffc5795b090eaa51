"""Objective and constraint terms: ``build`` once, ``update`` every step."""

from ccmc.terms.base import ConstraintTerm, ObjectiveTerm, RowsConstraint, Term, Violation
from ccmc.terms.frame import FrameRows
from ccmc.terms.interval import IntervalConstraint
from ccmc.terms.joint_limits import JointLimits, JointLock
from ccmc.terms.linear import LinearConstraint
from ccmc.terms.norm import NormConstraint
from ccmc.terms.objective import FrameObjective
from ccmc.terms.polygon import PolygonConstraint
from ccmc.terms.rcm import PortRows, RcmCone, RcmPolygon
from ccmc.terms.state import StepState
from ccmc.terms.upright import UprightConstraint, UprightRows

__all__ = [
    "ConstraintTerm",
    "FrameObjective",
    "FrameRows",
    "IntervalConstraint",
    "JointLimits",
    "JointLock",
    "LinearConstraint",
    "NormConstraint",
    "ObjectiveTerm",
    "PolygonConstraint",
    "PortRows",
    "RcmCone",
    "RcmPolygon",
    "RowsConstraint",
    "StepState",
    "Term",
    "UprightConstraint",
    "UprightRows",
    "Violation",
]
