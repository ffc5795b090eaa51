"""A task's terms on a robot, built from its spec: what ``compile_task`` and ``ccmc validate``
both do before a cvxpy problem exists (no solver is imported here).

Each objective and constraint entry goes to the builder its kind registered
(:mod:`ccmc.terms.registry`); every problem is collected in the :class:`~ccmc.resolve.Resolver`
with its location. Then the task-level checks run, and a task none of whose objectives applies
to the robot (``when:``) is an error.
"""

from __future__ import annotations

from typing import Any

from ccmc import terms as _terms  # noqa: F401  (registers the shipped kinds' builders)
from ccmc.errors import InputError
from ccmc.resolve import PathKey, Resolver
from ccmc.robot import Robot
from ccmc.terms.base import Constraint, Objective, Term
from ccmc.terms.registry import BUILDERS, TASK_CHECKS


def applies(when: str, robot: Robot) -> bool:
    """Whether an entry with ``when`` is part of the problem on ``robot``."""
    return when == "always" or (when == "redundant") == robot.redundant


def unique(name: str, taken: set[str]) -> str:
    """``name``, or ``name #2``, ``#3``, ... when it is taken; added to ``taken``."""
    out, i = name, 2
    while out in taken:
        out, i = f"{name} #{i}", i + 1
    taken.add(out)
    return out


def build_terms(res: Resolver, spec: Any, robot: Robot, *, make_all: bool = False) -> tuple[
    list[Objective], list[Constraint]
]:  # fmt: skip
    """The objectives and constraints of ``spec`` that apply to ``robot``; problems go to
    ``res``. ``make_all``: also make the terms that do not apply (``validate`` checks them)."""
    if spec.command == "joints":
        res.error(("command",), "the command frame must be a Cartesian frame, not joints")
    else:
        res.frame(spec.command, ("command",))
    if not spec.objectives:
        res.error(("objectives",), "a task needs at least one objective, e.g. {frame: joints, weights: L}")
    names: set[str] = set()
    built: dict[str, list[Term]] = {"objectives": [], "constraints": []}
    for section in ("objectives", "constraints"):
        for i, entry in enumerate(getattr(spec, section)):
            path: PathKey = (section, i)
            builder = BUILDERS.get(type(entry))
            if builder is None:
                res.error(path, f"no builder is registered for {type(entry).__name__} (ccmc.terms.registry.builds)")
                continue
            made = builder(res, entry, path)
            used = applies(entry.when, robot)
            if made is None or not (used or make_all):
                continue
            try:  # a value the term itself refuses (beyond a builder's checks) is located too
                term = made.make(unique(entry.name or made.name, names))
            except InputError as exc:
                res.error(path, str(exc))
                continue
            if used:
                built[section].append(term)
    objectives = [t for t in built["objectives"] if isinstance(t, Objective)]
    constraints = [t for t in built["constraints"] if isinstance(t, Constraint)]
    for check in TASK_CHECKS:
        check(res, [*objectives, *constraints])
    if spec.objectives and not objectives and not res.issues:
        kind = "redundant" if robot.redundant else "deficient"
        res.error(
            ("objectives",),
            f"no objective applies to robot '{robot.name}' ({kind}: {robot.n_free} free axes); "
            "give at least one objective `when: always` or `when: " + kind + "`",
        )
    return objectives, constraints
