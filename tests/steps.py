"""One term's rows in a loaded step, for the per-kind tests (tests/terms/).

:func:`compile_text` compiles a small task given as YAML text; :func:`term_rows` loads a step
(``Controller.load``, which also sets the cvxpy problem's Parameters) and returns the rows of
one term from the stacked problem, found through its layout as tests/test_problem.py does,
after asserting that the cvxpy problem holds the same numbers. :func:`actual_violations`
runs the checker's FK check (``ccmc.checker.check``) on a dq.
"""

from __future__ import annotations

from dataclasses import dataclass

import fd
import numpy as np
import yaml
from shipped import random_command, random_q

from ccmc import Controller, Robot
from ccmc.checker import check
from ccmc.layout import Rows
from ccmc.problem import StepProblem
from ccmc.spec.task import TaskSpec

FULCRUM = {"kind": "rcm", "name": "fulcrum", "frame": "tool", "port": [0.0, 0.0, 0.0], "bound": 0.5}
"""The rcm constraint a task needs on a robot with passive joints (robots/passive-wrist.yaml)."""


def compile_text(robot: Robot, text: str, **options: object) -> Controller:
    """A controller of the task in YAML ``text``; on a robot with passive joints the task gets
    :data:`FULCRUM` too, unless it has an rcm constraint of its own."""
    data = yaml.safe_load(text)
    constraints = data.setdefault("constraints", [])
    if robot.passive.any() and not any(c.get("kind") == "rcm" for c in constraints):
        constraints.append(dict(FULCRUM))
    return Controller(robot, TaskSpec.model_validate(data), **options)  # type: ignore[arg-type]


@dataclass
class TermRows:
    """A term's rows in the loaded step: ``B dq`` against ``V`` (objectives: ``||B dq + V||``;
    inequalities: ``B dq <= V``; a cone: ``||B dq - V|| <= eps``)."""

    B: np.ndarray
    V: np.ndarray
    eps: float | None
    rows: Rows
    problem: StepProblem


def rows_in(p: StepProblem, name: str) -> Rows:
    """The layout's rows of the term called ``name``."""
    found = [r for r in p.layout.rows if r.term.name == name]
    assert len(found) == 1, f"no term '{name}'; terms: {[r.term.name for r in p.layout.rows]}"
    return found[0]


def term_rows(ctrl: Controller, name: str, q: np.ndarray, command: np.ndarray) -> TermRows:
    """Load the step (q, command) and return term ``name``'s rows (copies), after checking that
    the cvxpy problem's Parameters of the term hold the same numbers as the stacked arrays."""
    p = ctrl.load(q, command)
    rows = rows_in(p, name)
    B, V = p.B[rows.b].copy(), p.V[rows.v].copy()
    eps = float(p.V[rows.eps]) if rows.stack == "cone" else None
    (part,) = [part for part in ctrl.compiled.parts if part.term is rows.term]
    built = part.rows if part.B is None else part.B.value
    np.testing.assert_array_equal(np.asarray(built), B, err_msg=f"{name}: cvxpy rows != stacked rows")
    np.testing.assert_array_equal(part.V.value, V, err_msg=f"{name}: cvxpy V != stacked V")
    if eps is not None:
        assert part.eps is not None and float(part.eps.value) == eps, f"{name}: cvxpy eps != stacked eps"
    return TermRows(B, V, eps, rows, p)


def actual_violations(ctrl: Controller, q: np.ndarray, command: np.ndarray, dq: np.ndarray) -> tuple[dict, np.ndarray]:
    """The checker's FK check of ``dq`` at (q, command): (violation per hard constraint, the dq
    it checked, i.e. clipped into the joint box)."""
    p = ctrl.load(q, command)
    checked = check(p, q, dq, 1e-6, True, None)
    assert checked is not None and not checked.unverifiable
    return checked.nonlinear, checked.dq


@dataclass(frozen=True)
class FrameTerm:
    """A frame term as its task text defines it (the test's own reading of the text, not the
    term's block): its frame, DOF (rows of the frame; None: all) and target."""

    name: str
    frame: str
    dofs: tuple[int, ...] | None = None
    target: object = "zero"
    """command, carried, zero, or a constant list (one entry per DOF of the frame)."""


def source(
    robot: Robot, q: np.ndarray, command: np.ndarray, command_frame: str, term: FrameTerm
) -> tuple[np.ndarray, np.ndarray]:
    """(J_S, t) of a frame term by finite differences of FK: the rows of the frame's body
    Jacobian (``joints``: the identity) and of its target, at the term's DOF."""
    J = fd.frame_jacobian(robot, q, term.frame)
    t = fd.target(robot, q, command, command_frame, term.frame, term.target)
    dofs = list(range(len(t))) if term.dofs is None else list(term.dofs)
    return J[dofs], t[dofs]


def actual_error(
    robot: Robot, q: np.ndarray, dq: np.ndarray, command: np.ndarray, command_frame: str, term: FrameTerm
) -> np.ndarray:
    """The term's error after the actual motion: the frame's displacement from FK at q + dq
    (in its axes at q; ``joints``: dq), minus the target, at the term's DOF."""
    if term.frame == "joints":
        D = np.asarray(dq, dtype=float)
    else:
        D = fd.displacement(robot.fk(q, term.frame), robot.fk(q + dq, term.frame))
    t = fd.target(robot, q, command, command_frame, term.frame, term.target)
    dofs = list(range(len(t))) if term.dofs is None else list(term.dofs)
    return (D - t)[dofs]


def states(robot: Robot, seed: int, count: int = 3) -> list[tuple[np.ndarray, np.ndarray]]:
    """(q, command) pairs: home, then random q within the limits with random commands."""
    rng = np.random.default_rng(seed)
    out = [(robot.home.copy(), random_command(rng))]
    out += [(random_q(robot, rng), random_command(rng)) for _ in range(count - 1)]
    return out


def random_dq(robot: Robot, rng: np.random.Generator, scale: float = 1.0) -> np.ndarray:
    """A small joint displacement: N(0, 0.3 scale) mm on prismatic joints, N(0, 1e-3 scale) rad
    on revolute ones (tenths of a mm at the tool)."""
    return rng.normal(0.0, 1.0, robot.n) * np.where(robot.prismatic, 0.3, 1e-3) * scale
