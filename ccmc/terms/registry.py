"""Which term a spec kind compiles to: a table from spec model to builder, filled by the terms.

A builder checks one spec entry against the robot (errors go to the
:class:`~ccmc.resolve.Resolver`, located in the task file) and returns a :class:`Build`: the
term's default name and a factory that makes the term once its unique name is known; or None
when the spec is invalid. Term modules register theirs with :func:`builds`; a kind defined
outside ccmc registers the same way (docs/extending.md). Task checks (:func:`task_check`) run
on the compiled list of terms (e.g. passive joints need a fulcrum).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from ccmc.errors import InputError

if TYPE_CHECKING:
    from ccmc.resolve import Resolver
    from ccmc.terms.base import Term

PathKey = tuple[str | int, ...]


@dataclass(frozen=True)
class Build:
    """What a builder makes of a valid spec entry."""

    name: str
    """The term's default name (a ``name:`` in the spec replaces it; duplicates get ``#2``...)."""
    make: Callable[[str], Term]
    """The term, given its unique name."""


Builder = Callable[["Resolver", Any, PathKey], Build | None]

BUILDERS: dict[type, Builder] = {}
"""Spec model -> builder, for objectives and constraints alike."""

TASK_CHECKS: list[Callable[[Resolver, list[Term]], None]] = []


def builds(spec_type: type) -> Callable[[Builder], Builder]:
    """Register the decorated function as the builder of ``spec_type`` entries."""

    def register(builder: Builder) -> Builder:
        if spec_type in BUILDERS and BUILDERS[spec_type] is not builder:
            raise InputError(f"spec kind {spec_type.__name__} already has a builder")
        BUILDERS[spec_type] = builder
        return builder

    return register


def task_check(check: Callable[[Resolver, list[Term]], None]) -> Callable[[Resolver, list[Term]], None]:
    """Register a check of a task's compiled terms (it reports through the resolver)."""
    if check not in TASK_CHECKS:
        TASK_CHECKS.append(check)
    return check


def register_kind(model: type, builder: Builder, *, objective: bool = False) -> None:
    """A new term kind, in one call: task files and specs accept entries of the spec ``model``
    (a :class:`~ccmc.spec.task.TermSpec` with ``kind: Literal['...']``), and ``builder``
    compiles them into terms. docs/extending.md shows a whole kind."""
    from ccmc.spec.task import register_kind as accept

    accept(model, objective=objective)
    builds(model)(builder)


def unregister_kind(model: type, *, objective: bool = False) -> None:
    """Undo :func:`register_kind`: entries of ``model`` are no longer accepted or built."""
    from ccmc.spec.task import unregister_kind as refuse

    refuse(model, objective=objective)
    BUILDERS.pop(model, None)
