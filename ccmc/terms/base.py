"""Terms: the objectives and hard constraints of a compiled task, each declared as one block.

A term says once how its rows are made (:meth:`Term.block`, a :class:`~ccmc.terms.rows.Block`
of coefficients on a source of rows); the compiler, the fast path, the checker and the
infeasibility diagnosis all read that block, none of them the term's class. What a term adds
beyond its block is words: the text of a row that a step violates or needs slack on
(:meth:`Term.describe`).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any

from ccmc.errors import InputError
from ccmc.kinematics.transforms import Array
from ccmc.limits import MAX_WEIGHT
from ccmc.revision import Revision, Sealed, Watched
from ccmc.terms.rows import Block, Source
from ccmc.values import frozen, real_vector


@dataclass(frozen=True)
class Violation:
    """A hard-constraint row a dq does not satisfy: by how much, in the row's units."""

    row: str
    amount: float
    detail: str = ""

    def __str__(self) -> str:
        return f"{self.row}: {self.detail or f'off by {self.amount:.3g}'}"


class Term(Sealed, ABC):
    """A piece of the per-step problem; ``name`` identifies it in results and messages.

    A compiled task seals its terms: what their rows are made of is then fixed, and what may
    change at run time (weights, bounds) is a validated attribute or setter that bumps the
    task's ``revision`` (see :mod:`ccmc.revision`); the fast path then asks for the block again.
    """

    FIXED = frozenset(
        {"name", "rows", "n", "units", "unit", "scale", "margin", "index", "bands", "sides", "factor", "H", "h",
         "row_names", "revision"}
    )  # fmt: skip
    REBUILD = "compile the task anew (ccmc.Controller)"
    name: str
    revision: Revision | None = None
    constraint = True
    """False for objectives."""
    exact = False
    """True for a constraint whose actual motion (FK after q + dq) must hold: a step that breaks
    it by more than the check's tolerance does not move (a safety envelope)."""

    def tighten(self, amount: float) -> None:
        """An exact constraint's rows for this step only: keep ``amount`` (its unit) more
        clearance, because the actual motion missed it by that much (the controller solves the
        step again). :meth:`relax` undoes it at the next step."""

    def relax(self) -> None:
        """Undo :meth:`tighten` (at the start of each step)."""

    @abstractmethod
    def block(self, limits: tuple[Array, Array]) -> Block:
        """This term's rows (with the robot's current ``(lower, upper)`` joint limits)."""

    def describe(self, row: int, value: float, beta: float, q: Array, dq: Array) -> str:
        """Text for ``row`` of this term at ``dq``, where the row's value ``(C e)[row]`` is
        ``value`` against its bound ``beta`` (a cone: ``||C e||`` against eps); ``q`` is the
        step's joint vector."""
        return f"needs {value - beta:.4g} more"

    def actual_violation(self, error: Array) -> float | None:
        """How far the actual motion violates the term, from its source's actual error (FK);
        None: the block's rows decide (``C e <= check`` or ``||C e|| <= check``)."""
        return None

    rows: Source
    """Where the term's rows come from (a frame's DOF, or rows written each step)."""

    @property
    def frame(self) -> str:
        """The task frame of the term's rows (``joints`` for joint space)."""
        return self.rows.frame


class Objective(Term):
    """A cost ``||C (J_S dq - t)||^2``: weighted rows of one source, minimized.

    Every objective has ``weights``, one per row (importance x dimensional scale, eq. 21), and
    a dimensional ``scale``; the weights may change between steps, without a rebuild.
    """

    constraint = False
    # assigning it is checked and bumps the task's revision (the fast path lays it out again)
    weights = Watched()
    """Effective weight per row (importance x scale), read-only; assign a new vector to change it."""
    scale: Array

    def _check_weights(self, weights: object) -> Array:
        w = real_vector(weights, self.rows.size, f"the weights of objective '{self.name}'", limit=MAX_WEIGHT)
        if w.min(initial=0.0) < 0.0:
            raise InputError(f"the weights of objective '{self.name}' must be >= 0, got {w.tolist()}")
        return frozen(w)

    def set_weights(self, weights: Array) -> None:
        """New weights (importance x scale, one per row, each in [0, ccmc.limits.MAX_WEIGHT]);
        they take effect at the next step."""
        self.weights = weights


@dataclass(frozen=True)
class BoundSlot:
    """What a stage's ``bounds:`` entry may set on a constraint (:meth:`Constraint.bound_slot`)."""

    rows: int
    units: tuple[str, ...]
    relative: bool
    """A bound relative to the command's magnitude is allowed."""
    strict: bool = False
    """The bound must be > 0 (an rcm's eps), not only >= 0."""


class Constraint(Term):
    """A hard constraint, linearized at the step: it holds or the robot does not move."""

    def bound_slot(self) -> BoundSlot | None:
        """The bound a stage may set (rows, units), or None when the constraint has none."""
        return None

    def apply_bound(self, bound: Any) -> None:
        """Set the bound a stage gives (a :class:`~ccmc.terms.bound.Bound` of :meth:`bound_slot`'s rows)."""
        raise InputError(f"constraint '{self.name}' has no bound a stage can set")

    def saved_bounds(self) -> Any:
        """The bounds now, for :meth:`restore_bounds` (a stage's end puts the task's back)."""
        return None

    def restore_bounds(self, saved: Any) -> None:
        """Put back what :meth:`saved_bounds` returned."""
