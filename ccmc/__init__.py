"""ccmc: constrained Cartesian motion control (Funda, Taylor et al., IEEE T-RA 1996)."""

from ccmc.errors import CcmcError, CompileError, InputError, SolverError, SpecError, SpecIssue
from ccmc.robot import Robot, load_robot

__version__ = "0.1.0"

__all__ = [
    "CcmcError",
    "CompileError",
    "InputError",
    "Robot",
    "SolverError",
    "SpecError",
    "SpecIssue",
    "__version__",
    "load_robot",
]
