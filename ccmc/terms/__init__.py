"""Objective and constraint terms: each declares its rows once, as a block (ccmc/terms/rows.py)."""

from ccmc.terms.base import Constraint, Objective, Term, Violation
from ccmc.terms.bound import Bound, constant_bound, relative_bound
from ccmc.terms.envelope import EnvelopeConstraint, EnvelopeRows
from ccmc.terms.interval import IntervalConstraint
from ccmc.terms.joint_limits import JointBox, JointLimits, JointLock
from ccmc.terms.linear import LinearConstraint
from ccmc.terms.norm import NormConstraint
from ccmc.terms.objective import FrameObjective
from ccmc.terms.polygon import PolygonConstraint
from ccmc.terms.rcm import PortRows, RcmConstraint
from ccmc.terms.rcm_objective import RcmObjective
from ccmc.terms.rows import Block, FrameRows, Source, StepRows, block
from ccmc.terms.upright import UprightRows

__all__ = [
    "Block",
    "Bound",
    "Constraint",
    "EnvelopeConstraint",
    "EnvelopeRows",
    "FrameObjective",
    "FrameRows",
    "IntervalConstraint",
    "JointBox",
    "JointLimits",
    "JointLock",
    "LinearConstraint",
    "NormConstraint",
    "Objective",
    "PolygonConstraint",
    "PortRows",
    "RcmConstraint",
    "RcmObjective",
    "Source",
    "StepRows",
    "Term",
    "UprightRows",
    "Violation",
    "block",
    "constant_bound",
    "relative_bound",
]
