"""Backends that solve a compiled task. ``make_backend(name, compiled)`` picks one by name."""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from ccmc.backends.base import Backend, SolveOutcome
from ccmc.errors import InputError, unknown_name

if TYPE_CHECKING:  # a type only: listing the backends does not import cvxpy
    from ccmc.compiler import CompiledTask


def _cvxpy(compiled: CompiledTask, **options: Any) -> Backend:
    from ccmc.backends.cvxpy_backend import CvxpyBackend

    return CvxpyBackend(compiled, **options)


def _clarabel(compiled: CompiledTask, **options: Any) -> Backend:
    from ccmc.backends.clarabel_backend import ClarabelBackend

    return ClarabelBackend(compiled, **options)


def _daqp(compiled: CompiledTask, **options: Any) -> Backend:
    from ccmc.backends.daqp_backend import DaqpBackend

    return DaqpBackend(compiled, **options)


BACKENDS: dict[str, Callable[..., Backend]] = {"cvxpy": _cvxpy, "clarabel": _clarabel, "daqp": _daqp}
"""Registered backends by name; ``DEFAULT_BACKEND`` is used when none is given.

``cvxpy``: the reference, ``Problem.solve()`` with Clarabel every step. ``clarabel``: on the
fast path the direct n-variable form of the stacked data with an exact polish
(``clarabel_direct.py``), on the per-term path the same canonical data and solver as the
reference, updated in place (no cvxpy call per step). ``daqp``: a dense active-set QP solver
for tasks without cone constraints (``pip install 'ccmc[fast]'``), on the fast path after a
KKT-checked try of the last step's active rows.
"""

DEFAULT_BACKEND = "clarabel"


def make_backend(name: str, compiled: CompiledTask, **options: Any) -> Backend:
    if name not in BACKENDS:
        raise InputError(unknown_name("backend", name, BACKENDS))
    return BACKENDS[name](compiled, **options)


__all__ = ["BACKENDS", "DEFAULT_BACKEND", "Backend", "SolveOutcome", "make_backend"]
