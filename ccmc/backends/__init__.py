"""Backends that solve a compiled task. ``make_backend(name, compiled)`` picks one by name."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from ccmc.backends.base import Backend, SolveOutcome
from ccmc.compiler import CompiledTask
from ccmc.errors import InputError, unknown_name


def _cvxpy(compiled: CompiledTask, **options: Any) -> Backend:
    from ccmc.backends.cvxpy_backend import CvxpyBackend

    return CvxpyBackend(compiled, **options)


BACKENDS: dict[str, Callable[..., Backend]] = {"cvxpy": _cvxpy}
"""Registered backends by name; ``DEFAULT_BACKEND`` is used when none is given."""

DEFAULT_BACKEND = "cvxpy"


def make_backend(name: str, compiled: CompiledTask, **options: Any) -> Backend:
    if name not in BACKENDS:
        raise InputError(unknown_name("backend", name, BACKENDS))
    return BACKENDS[name](compiled, **options)


__all__ = ["BACKENDS", "DEFAULT_BACKEND", "Backend", "SolveOutcome", "make_backend"]
