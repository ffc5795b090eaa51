"""Property tests: random robots, tasks, start states and commands; every step is exact or nothing.

hypothesis draws a serial robot (3-12 elementary joints between random constant offsets,
random limits, sometimes a locked joint), a valid task on it (objectives; interval, norm,
polygon, linear and joint-limit constraints in random frames, with random ``when``), a start
state (inside the limits, on them, or outside) and a short run of commands (small, large,
zero, and a few that are not finite). Each step must either

- move, with every check passing, re-checked here independently of ccmc's terms: from
  ``robot.jacobian`` / ``robot.fk`` at the step's q, each applicable hard constraint's
  linearized rows hold to 1e-6, joints inside their limits end inside them exactly in floating
  point (``q + dq`` in ``[lower, upper]``), joints outside move no further out, locked joints
  stay within their band; and the status is ``outside-limits`` exactly when a limited joint
  started outside, ``ok`` otherwise;
- or not move at all: ``dq`` exactly zero, with a status from ``ccmc.STATUSES``.

No exception may escape ``Controller.step``. Joint limits are checked over at least 10^4
steps in total (``STEPS_PER_RUN * RUNS``); ``benchmarks/soak.py`` runs the same checks longer.

The runs are also hostile to the controller's state and input:

- between steps, runtime edits through the public API: new joint limits (tighter, looser,
  1e20, and refused ones: NaN, crossed, 10**400, the wrong length), in-place writes into the
  limit arrays (which must raise), new interval / norm / polygon bounds (finite, huge, NaN),
  and weights (H/M/L, numbers, and refused ones: 1e300, NaN, -1, 10**400, 'X'). A refused edit
  must raise ``InputError`` (or ``ValueError`` for a write into a read-only array) and change
  nothing; an accepted one holds from the next step, and the independent check uses it;
- commands and joint vectors as Python ints of any size, lists, and numpy arrays of every
  dtype (integers, float16 to longdouble, object, and complex, bool, text, bytes, dates, which
  must be ``invalid-input``), the check converting them on its own;
- several threads stepping one controller, or separate controllers of one robot, at once
  (a short thread switch interval, so that steps interleave), each thread checking its own
  steps.
"""

from __future__ import annotations

import copy
import math
import sys
import threading
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import ccmc
from ccmc.robot import Robot
from ccmc.robot_file import build_robot
from ccmc.spec.robot import RobotSpec
from ccmc.spec.task import TaskSpec

RUNS = 420
STEPS_PER_RUN = 25
assert RUNS * STEPS_PER_RUN >= 10_000

SLOW_AND_LARGE = [HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.filter_too_much]
"""A run builds a controller and takes 25 steps: slow and large by hypothesis' measures."""

TOL = 1e-6
"""Hard constraints hold on the linearized rows to this (mm / rad), as the issue asks."""

AXES = ("tx", "ty", "tz", "rx", "ry", "rz")
CARTESIAN = ("x", "y", "z", "rx", "ry", "rz")
TRANSLATION, ROTATION = CARTESIAN[:3], CARTESIAN[3:]

finite = {"allow_nan": False, "allow_infinity": False}


# -- random robots --------------------------------------------------------------------------


@st.composite
def robots(draw: st.DrawFn) -> dict[str, Any]:
    """Robot spec data: a chain of 3-12 joints, each after 0-2 constant offsets."""
    n = draw(st.integers(3, 12))
    chain: list[dict[str, Any]] = []
    joints: dict[str, Any] = {}
    names = [f"j{i + 1}" for i in range(n)]
    for name in names:
        for _ in range(draw(st.integers(0, 2))):
            axis = draw(st.sampled_from(AXES))
            value = draw(st.floats(-200, 200, **finite)) if axis[0] == "t" else draw(st.floats(-4, 4, **finite))
            chain.append({axis: value})
        axis = draw(st.sampled_from(AXES))
        chain.append({axis: name})
        if axis[0] == "t":
            lo, hi = draw(st.floats(-150, 50, **finite)), draw(st.floats(-50, 150, **finite))
        else:
            lo, hi = draw(st.floats(-math.pi, 1, **finite)), draw(st.floats(-1, math.pi, **finite))
        kind = draw(st.sampled_from(["range", "range", "range", "fixed", "tiny"]))
        if kind == "fixed":  # lower == upper: the joint cannot move at all
            hi = lo
        elif kind == "tiny":
            hi = lo + draw(st.floats(1e-9, 1e-3))
        lo, hi = min(lo, hi), max(lo, hi)
        joints[name] = {"lower": lo, "upper": hi, "home": (lo + hi) / 2}
    frames: dict[str, Any] = {"tool": {"after": "end", "offset": _offsets(draw)}}
    frames["mid"] = {"after": draw(st.sampled_from(names)), "offset": _offsets(draw)}
    if draw(st.booleans()):
        frames["fixed"] = {"after": "base", "offset": _offsets(draw)}  # never moves: J = 0
    lock = {}
    if draw(st.integers(0, 4)) == 0:
        lock[draw(st.sampled_from(names))] = draw(st.sampled_from([0.0, 1e-4, 0.01]))
    return {"name": "random", "joints": joints, "chain": chain, "frames": frames, "lock": lock}


def _offsets(draw: st.DrawFn) -> list[dict[str, float]]:
    out = []
    for _ in range(draw(st.integers(0, 2))):
        axis = draw(st.sampled_from(AXES))
        out.append({axis: draw(st.floats(-100, 100, **finite)) if axis[0] == "t" else draw(st.floats(-4, 4, **finite))})
    return out


# -- random tasks ---------------------------------------------------------------------------


def _weights(draw: st.DrawFn, k: int) -> Any:
    return draw(
        st.one_of(
            st.sampled_from(["H", "M", "L"]),
            st.floats(0, 10, **finite),
            st.lists(st.sampled_from(["H", "M", "L", 0.0, 2.0]), min_size=k, max_size=k),
        )
    )


def _dofs(draw: st.DrawFn, names: tuple[str, ...] | list[str], min_size: int = 1, max_size: int = 6) -> list[str]:
    return draw(st.lists(st.sampled_from(list(names)), min_size=min_size, max_size=max_size, unique=True))


def _bound(draw: st.DrawFn, kind: str, relative_ok: bool) -> Any:
    """A bound for DOF of one kind ('mm' or 'rad'): number, text with unit, or relative."""
    value = draw(st.one_of(st.just(0.0), st.floats(1e-6, 5, **finite)))
    form = draw(st.sampled_from(["number", "number", "text", "relative"] if relative_ok else ["number", "text"]))
    if form == "text":
        return f"{value} mm" if kind == "mm" else f"{value * 180 / math.pi} deg"
    if form == "relative":
        return {"relative": draw(st.floats(0, 2, **finite)), "of": draw(st.sampled_from([None, "all"]))}
    return value


@st.composite
def tasks(draw: st.DrawFn, robot: Robot) -> dict[str, Any]:
    cartesian = list(robot.frames)
    command = draw(st.sampled_from(cartesian))
    # mostly the tool: constraints on frames the joints cannot move in full rank make steps
    # 'singular' (held), which is right but says less about moving steps
    frames = ["tool"] * 4 + ["mid"] * 2 + (["fixed"] if "fixed" in cartesian else []) + ["joints"]
    when = st.sampled_from(["always", "always", "always", "redundant", "deficient"])
    objectives: list[dict[str, Any]] = [
        {"frame": command, "target": "command", "weights": _weights(draw, 6), "when": "always"}
    ]
    for _ in range(draw(st.integers(0, 2))):
        frame = draw(st.sampled_from(frames))
        k = robot.n if frame == "joints" else 6
        targets = ["zero"] if frame == "joints" else ["zero", "carried", "command"]
        objectives.append(
            {"frame": frame, "target": draw(st.sampled_from(targets)), "weights": _weights(draw, k), "when": draw(when)}
        )
    if draw(st.booleans()):
        objectives.append({"frame": "joints", "weights": draw(st.floats(1e-3, 0.1)), "when": "always"})
    constraints: list[dict[str, Any]] = []
    for _ in range(draw(st.integers(0, 4))):
        constraints.append(_constraint(draw, robot, frames, command, draw(when)))
    if draw(st.integers(0, 9)) > 0:  # usually: joint limits, on all joints or some
        joints: Any = "all" if draw(st.booleans()) else _dofs(draw, robot.joint_names, 1, robot.n)
        constraints.append({"kind": "joint-limits", "joints": joints, "when": draw(when)})
    return {"command": command, "objectives": objectives, "constraints": constraints}


def _constraint(draw: st.DrawFn, robot: Robot, frames: list[str], command: str, when: str) -> dict[str, Any]:
    kind = draw(st.sampled_from(["interval", "norm", "polygon", "linear"]))
    frame = draw(st.sampled_from(frames if kind in ("interval", "linear") else frames[:-1]))  # joints last
    joint_space = frame == "joints"
    names = robot.joint_names if joint_space else CARTESIAN
    targets: list[Any] = ["zero"] if joint_space else ["zero", "zero", "carried", "command"]
    if draw(st.integers(0, 5)) == 0:
        size = robot.n if joint_space else 6
        targets.append(draw(st.lists(st.floats(-1, 1, **finite), min_size=size, max_size=size)))
    out: dict[str, Any] = {"kind": kind, "frame": frame, "when": when, "target": draw(st.sampled_from(targets))}
    if kind in ("norm", "polygon"):
        group = draw(st.sampled_from([TRANSLATION, ROTATION]))
        out["dofs"] = _dofs(draw, group, 2, 2) if kind == "polygon" else _dofs(draw, group, 1, 3)
        out["bound"] = _bound(draw, "mm" if group == TRANSLATION else "rad", relative_ok=True)
        if kind == "polygon":
            out["sides"] = draw(st.integers(3, 16))
            out["fit"] = draw(st.sampled_from(["outer", "inner"]))
        return out
    dofs = _dofs(draw, names, 1, min(4, len(names)))
    out["dofs"] = dofs
    if kind == "linear":
        rows = draw(st.integers(1, 3))
        out["H"] = [
            draw(st.lists(st.floats(-1, 1, **finite), min_size=len(dofs), max_size=len(dofs))) for _ in range(rows)
        ]
        out["h"] = draw(st.lists(st.floats(-2, 0.5, **finite), min_size=rows, max_size=rows))
        return out
    units = {_unit(robot, frame, d) for d in dofs}
    one_kind = len(units) == 1
    unit = units.pop() if one_kind else "mm"
    relative_ok = one_kind and not joint_space
    form = draw(st.sampled_from(["bound", "lower-upper", "lower", "upper"]))
    if form == "bound" and one_kind:
        out["bound"] = _bound(draw, unit, relative_ok)
        return out
    for side in ("lower", "upper") if form in ("bound", "lower-upper") else (form,):
        sign = -1.0 if side == "lower" else 1.0
        out[side] = [sign * draw(st.floats(0, 3, **finite)) for _ in dofs]
    return out


def _unit(robot: Robot, frame: str, dof: str) -> str:
    if frame == "joints":
        return "mm" if robot.prismatic[robot.joint_index(dof)] else "rad"
    return "mm" if dof in TRANSLATION else "rad"


# -- random start states and commands -------------------------------------------------------


@st.composite
def start_states(draw: st.DrawFn, robot: Robot) -> np.ndarray:
    lo, hi = robot.lower, robot.upper
    where = draw(st.sampled_from(["inside", "inside", "on-limits", "outside"]))
    q = np.array([draw(st.floats(0, 1)) for _ in range(robot.n)]) * (hi - lo) + lo
    q = np.clip(q, lo, hi)
    if where == "on-limits":
        for j in draw(st.lists(st.integers(0, robot.n - 1), max_size=robot.n)):
            q[j] = draw(st.sampled_from([lo[j], hi[j]]))
    elif where == "outside":
        for j in draw(st.lists(st.integers(0, robot.n - 1), min_size=1, max_size=3)):
            out = draw(st.floats(1e-9, 0.5))
            q[j] = lo[j] - out if draw(st.booleans()) else hi[j] + out
    return q


def _command(draw: st.DrawFn) -> Any:
    size = draw(st.sampled_from(["small", "small", "small", "zero", "large", "not-finite"]))
    if size == "zero":
        v = np.zeros(6)
    elif size == "not-finite":
        return np.array([math.nan, 0, 0, 0, 0, 0]) if draw(st.booleans()) else [math.inf] * 6
    else:
        v = np.array(draw(st.lists(st.floats(-1, 1, **finite), min_size=6, max_size=6)))
        scale = (5.0, 0.05) if size == "small" else (500.0, 3.0)
        v = np.concatenate((v[:3] * scale[0], v[3:] * scale[1]))
    return _dressed(draw, v)


FORMS = (
    ["float64"] * 50
    + ["list", "ints", "huge-int", "beyond", "int8", "uint16", "int64", "float16", "float32", "longdouble", "object"]
    + ["complex", "bool", "bool-in-list", "text", "bytes", "datetime", "2-d", "short", "none"]
)
"""How a command or joint vector is handed to ``step``: mostly float64, else every other form."""


def _dressed(draw: st.DrawFn, v: np.ndarray) -> Any:
    """``v`` in a random form a caller might use."""
    form = draw(st.sampled_from(FORMS))
    if form == "float64":
        return v
    if form == "list":
        return v.tolist()
    if form == "ints":
        return [round(x) for x in v]
    if form == "huge-int":
        out: list[Any] = v.tolist()
        out[draw(st.integers(0, len(v) - 1))] = draw(st.sampled_from([10**400, -(10**400), 2**1024, 10**20]))
        return out
    if form == "beyond":
        w = v.copy()
        w[draw(st.integers(0, len(v) - 1))] = draw(st.sampled_from([1e10, -1e300, 1.7e308]))
        return w
    if form in ("int8", "uint16", "int64"):
        return np.clip(np.round(v), -100, 100).astype(form) if form != "uint16" else np.abs(np.round(v)).astype(form)
    if form in ("float16", "float32", "longdouble"):
        return v.astype(form)
    if form == "object":
        return np.array(v.tolist(), dtype=object)
    if form == "complex":
        return v.astype(complex) + 1j * draw(st.sampled_from([0.0, 1.0]))
    if form == "bool":
        return v != 0
    if form == "bool-in-list":
        out = v.tolist()
        out[0] = True
        return out
    if form == "text":
        return [str(x) for x in v]
    if form == "bytes":
        return [str(x).encode() for x in v]
    if form == "datetime":
        return np.zeros(len(v), dtype="datetime64[s]")
    if form == "2-d":
        return v[None, :]
    if form == "short":
        return v[:-1]
    return None


def as_real(value: Any, n: int) -> np.ndarray | None:
    """The float64 vector the controller must read from ``value``, or None if it must refuse it
    (``invalid-input``): this test's own reading of the rules in ccmc/values.py."""
    if isinstance(value, np.ndarray):
        if value.shape != (n,) or value.dtype.kind not in "iufO":
            return None
        if value.dtype.kind == "O":
            if not all(isinstance(x, int | float) and not isinstance(x, bool) for x in value.tolist()):
                return None
            value = value.tolist()
        else:
            with np.errstate(over="ignore"):
                out = value.astype(float)
            return out if np.all(np.isfinite(out)) and np.all(np.abs(out) <= 1e9) else None
    if not isinstance(value, list | tuple) or len(value) != n:
        return None
    if not all(isinstance(x, int | float) and not isinstance(x, bool) for x in value):
        return None
    try:
        out = np.array([float(x) for x in value])
    except OverflowError:
        return None
    return out if np.all(np.isfinite(out)) and np.all(np.abs(out) <= 1e9) else None


@dataclass
class Edit:
    """A runtime change before a step: ``kind`` is limits, in-place, bound or weights."""

    kind: str
    target: int
    """The objective or constraint index (bound, weights), or the joint (in-place)."""
    value: Any


@dataclass
class Scenario:
    robot: dict[str, Any]
    task: dict[str, Any]
    q0: np.ndarray
    commands: list[Any]
    diagnose: bool
    """Diagnose infeasible steps (slow re-solves); it changes the message, never dq."""
    reweigh: dict[int, tuple[int, Any]]
    """Before step k: set the weights of objective i (of those that apply) to w."""
    edits: dict[int, Edit] = field(default_factory=dict)
    """Before step k: a runtime edit (limits, an in-place write, a bound, hostile weights)."""
    q_forms: list[Any] = field(default_factory=list)
    """Per step, a draw for the form q is handed over in (see :func:`_dressed`)."""
    threads: int = 1
    """Threads stepping at once (no edits then), each running the commands from q0."""
    shared: bool = True
    """With threads: one controller for all of them, or one each (of one robot)."""


@st.composite
def scenarios(draw: st.DrawFn, steps: int = STEPS_PER_RUN, cones: bool = True) -> Scenario:
    robot_data = draw(robots())
    robot = build_robot(RobotSpec.model_validate(robot_data))
    task_data = draw(tasks(robot))
    if not cones:  # for QP-only backends: a polygon instead of each norm
        for c in task_data["constraints"]:
            if c["kind"] == "norm":
                group = TRANSLATION if c["dofs"][0] in TRANSLATION else ROTATION
                dofs = [*c["dofs"], *(d for d in group if d not in c["dofs"])][:2]
                c.update(kind="polygon", dofs=dofs, sides=8, fit="inner")
    for i, c in enumerate(task_data["constraints"]):
        c["name"] = f"c{i}"  # runtime edits find their terms by name
    q0 = draw(start_states(robot))
    commands = [_command(draw) for _ in range(steps)]
    reweigh = {}
    for _ in range(draw(st.integers(0, 2))):
        k, i = draw(st.integers(1, steps - 1)), draw(st.integers(0, len(task_data["objectives"]) - 1))
        reweigh[k] = (i, draw(st.one_of(st.sampled_from(["H", "M", "L"]), st.floats(0, 5, **finite))))
    threads = draw(st.sampled_from([1, 1, 1, 1, 2, 3]))
    edits = {} if threads > 1 else {draw(st.integers(1, steps - 1)): _edit(draw, robot, task_data) for _ in range(3)}
    q_forms = [draw(st.integers(0, 2**31)) for _ in range(steps)]
    return Scenario(
        robot_data, task_data, q0, commands, draw(st.integers(0, 9)) == 0, reweigh, edits, q_forms, threads,
        draw(st.booleans()),
    )  # fmt: skip


def _edit(draw: st.DrawFn, robot: Robot, task: dict[str, Any]) -> Edit:
    n = robot.n
    kind = draw(st.sampled_from(["limits", "limits", "in-place", "bound", "bound", "weights"]))
    if kind == "in-place":
        return Edit(kind, draw(st.integers(0, n - 1)), draw(st.floats(-1, 1, **finite)))
    if kind == "weights":
        hostile = draw(st.sampled_from([1e300, math.nan, -1.0, 10**400, "X", [1.0], "HHX", True]))
        return Edit(kind, draw(st.integers(0, len(task["objectives"]) - 1)), hostile)
    if kind == "bound":
        value = draw(st.sampled_from(["scale", "scale", "scale", "huge", "nan", "negative"]))
        return Edit(kind, draw(st.integers(0, 9)), (value, draw(st.floats(0.0, 2.0, **finite))))
    lo, hi = robot.lower.copy(), robot.upper.copy()
    form = draw(st.sampled_from(["tighten", "loosen", "huge", "nan", "crossed", "huge-int", "short"]))
    j = draw(st.integers(0, n - 1))
    if form == "tighten":
        mid = (lo[j] + hi[j]) / 2
        lo[j], hi[j] = mid - (mid - lo[j]) * draw(st.floats(0, 1)), mid + (hi[j] - mid) * draw(st.floats(0, 1))
    elif form == "loosen":
        lo[j], hi[j] = lo[j] - draw(st.floats(0, 10)), hi[j] + draw(st.floats(0, 10))
    elif form == "huge":
        lo[j], hi[j] = -1e20, draw(st.sampled_from([hi[j], 1e20]))
    elif form == "nan":
        hi[j] = math.nan
    elif form == "crossed":
        lo[j], hi[j] = hi[j] + 1.0, lo[j]
    elif form == "huge-int":
        return Edit(kind, j, (lo.tolist(), [*hi.tolist()[:-1], 10**400]))
    else:
        return Edit(kind, j, (lo[:-1], hi))
    return Edit(kind, j, (lo, hi))


# -- the independent check of one step ------------------------------------------------------


@dataclass
class Tally:
    steps: int = 0
    moved: int = 0
    statuses: Counter[str] = field(default_factory=Counter)
    edits: Counter[str] = field(default_factory=Counter)
    """Runtime edits made, by kind."""
    threaded: int = 0
    """Steps taken in runs with several threads."""
    refused: int = 0
    """Steps whose q or command had to be refused (a form or value that is not real input)."""


TALLY = Tally()


def _applies(when: str, robot: Robot) -> bool:
    n_free = int(np.sum(~robot.locked & ~robot.passive))
    redundant = n_free >= 6
    return when == "always" or (when == "redundant") == redundant


def _twist_map(T_c_f: np.ndarray) -> np.ndarray:
    """The body twist of {f} when {f} moves rigidly with {c} by body twist [v; w] of {c}."""
    R, p = T_c_f[:3, :3], T_c_f[:3, 3]
    skew = np.array([[0, -p[2], p[1]], [p[2], 0, -p[0]], [-p[1], p[0], 0]])
    out = np.zeros((6, 6))
    out[:3, :3] = R.T
    out[:3, 3:] = -R.T @ skew  # v_f = R^T (v_c + w_c x p)
    out[3:, 3:] = R.T
    return out


def _quantity(value: Any, unit: str, command: np.ndarray) -> float:
    if isinstance(value, dict):
        of = value.get("of") or ("translation" if unit == "mm" else "rotation")
        part = {"translation": command[:3], "rotation": command[3:], "all": command}[of]
        return float(value["relative"]) * float(np.linalg.norm(part))
    if isinstance(value, str):
        number, text_unit = value.split()
        return float(number) * (math.pi / 180 if text_unit == "deg" else 1.0)
    return float(value)


def _errors(
    robot: Robot, task: dict[str, Any], spec: dict[str, Any], q: np.ndarray, command: np.ndarray, dq: np.ndarray
) -> tuple[np.ndarray, list[str]]:
    """The constraint's error e = J[dofs] dq - target[dofs] at q, from robot.jacobian / robot.fk."""
    frame = spec["frame"]
    names = list(robot.joint_names) if frame == "joints" else list(CARTESIAN)
    dofs = spec.get("dofs") or names
    index = [names.index(d) for d in dofs]
    J = np.eye(robot.n) if frame == "joints" else robot.jacobian(q, frame)
    target = spec.get("target")
    command_frame = task["command"]
    if isinstance(target, list):
        full = np.array(target, dtype=float)
    elif (
        target == "command"
        or (target is None and frame == command_frame)
        or (target == "carried" and frame == command_frame)
    ):
        full = command
    elif target == "carried":
        T_c_f = np.linalg.inv(robot.fk(q, command_frame)) @ robot.fk(q, frame)
        full = _twist_map(T_c_f) @ command
    else:
        full = np.zeros(len(names))
    return J[index] @ dq - full[index], [_unit(robot, frame, d) for d in dofs]


def _violations(robot: Robot, task: dict[str, Any], q: np.ndarray, command: np.ndarray, dq: np.ndarray) -> list[str]:
    """Every applicable hard-constraint row that dq violates (beyond TOL), and joint-limit breaks."""
    bad: list[str] = []

    def slack(h: float) -> float:  # TOL, plus rounding of the two independent computations
        return TOL + 1e-12 * max(1.0, abs(h))

    for i, spec in enumerate(task["constraints"]):
        if not _applies(spec.get("when", "always"), robot):
            continue
        kind = spec["kind"]
        label = f"constraints[{i}] {kind}"
        if kind == "joint-limits":
            chosen = range(robot.n) if spec["joints"] == "all" else [robot.joint_index(j) for j in spec["joints"]]
            for j in chosen:
                bad += _joint_limit_breaks(robot, j, q, dq, label)
            continue
        e, units = _errors(robot, task, spec, q, command, dq)
        if kind == "interval":
            if "bound" in spec:
                b = _quantity(spec["bound"], units[0], command)
                bad += [f"{label} dof {k}: |e| {abs(v)} > {b}" for k, v in enumerate(e) if abs(v) > b + slack(b)]
            for side, sign in (("lower", -1.0), ("upper", 1.0)):
                if side in spec:
                    for k, (v, b) in enumerate(zip(e, spec[side], strict=True)):
                        if sign * v > sign * b + slack(b):
                            bad.append(f"{label} dof {k}: e {v} beyond {side} {b}")
        elif kind == "norm":
            b = _quantity(spec["bound"], units[0], command)
            if np.linalg.norm(e) > b + slack(b):
                bad.append(f"{label}: |e| {np.linalg.norm(e)} > {b}")
        elif kind == "polygon":
            b = _quantity(spec["bound"], units[0], command)
            sides = spec["sides"]
            eps = b if spec["fit"] == "outer" else b * math.cos(math.pi / sides)
            for k in range(1, sides + 1):
                t = 2 * math.pi * k / sides
                v = math.cos(t) * e[0] + math.sin(t) * e[1]
                if v > eps + slack(eps):
                    bad.append(f"{label} side {k}: {v} > {eps}")
        elif kind == "linear":
            H, h = np.array(spec["H"]), np.array(spec["h"])
            for k, (v, hk) in enumerate(zip(H @ e, h, strict=True)):
                if v < hk - slack(hk):
                    bad.append(f"{label} row {k}: {v} < {hk}")
    for name, band in robot.lock.items():
        j = robot.joint_index(name)
        if abs(dq[j]) > band + slack(band):
            bad.append(f"lock {name}: |dq| {abs(dq[j])} > {band}")
    return bad


def _joint_limit_breaks(robot: Robot, j: int, q: np.ndarray, dq: np.ndarray, label: str) -> list[str]:
    """q + dq inside [lower, upper] exactly (floating point); from outside, no further out."""
    lo, hi, after = robot.lower[j], robot.upper[j], q[j] + dq[j]
    name = robot.joint_names[j]
    if q[j] < lo:
        return [] if q[j] <= after <= hi else [f"{label} {name}: from {q[j]} below {lo} to {after}"]
    if q[j] > hi:
        return [] if lo <= after <= q[j] else [f"{label} {name}: from {q[j]} above {hi} to {after}"]
    return [] if lo <= after <= hi else [f"{label} {name}: {q[j]} + {dq[j]} = {after} outside [{lo}, {hi}]"]


def _limited_outside(robot: Robot, task: dict[str, Any], q: np.ndarray) -> bool:
    for spec in task["constraints"]:
        if spec["kind"] == "joint-limits" and _applies(spec.get("when", "always"), robot):
            chosen = range(robot.n) if spec["joints"] == "all" else [robot.joint_index(j) for j in spec["joints"]]
            if any(q[j] < robot.lower[j] or q[j] > robot.upper[j] for j in chosen):
                return True
    return False


def run_and_check(scenario: Scenario, backend: str | None = None, tally: Tally = TALLY) -> None:
    """Build the controller and run the commands from q0; assert the property at every step."""
    robot = build_robot(RobotSpec.model_validate(scenario.robot))
    task_data = copy.deepcopy(scenario.task)  # the check's own record of the bounds in force
    options: dict[str, Any] = {"diagnose_infeasible": scenario.diagnose}
    if backend is not None:
        options["backend"] = backend
    controller = ccmc.Controller(robot, TaskSpec.model_validate(task_data), **options)
    if scenario.threads == 1:
        _run(scenario, robot, task_data, controller, scenario.commands, tally)
        return
    controllers = [controller] + [
        controller if scenario.shared else ccmc.Controller(robot, TaskSpec.model_validate(task_data), **options)
        for _ in range(scenario.threads - 1)
    ]
    failures: list[BaseException] = []
    lock = threading.Lock()

    def one(i: int) -> None:
        mine = Tally()
        try:
            shifted = scenario.commands[i:] + scenario.commands[:i]  # each thread its own order
            _run(scenario, robot, task_data, controllers[i], shifted, mine)
        except BaseException as exc:  # an assertion in a thread fails the test after the join
            failures.append(exc)
        with lock:
            tally.steps += mine.steps
            tally.moved += mine.moved
            tally.statuses.update(mine.statuses)
            tally.threaded += mine.steps
            tally.refused += mine.refused

    switch = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)  # interleave the threads' steps as finely as the interpreter can
    try:
        workers = [threading.Thread(target=one, args=(i,)) for i in range(scenario.threads)]
        for w in workers:
            w.start()
        for w in workers:
            w.join()
    finally:
        sys.setswitchinterval(switch)
    if failures:
        raise failures[0]


def _run(
    scenario: Scenario,
    robot: Robot,
    task_data: dict[str, Any],
    controller: ccmc.Controller,
    commands: list[Any],
    tally: Tally,
) -> None:
    q = scenario.q0.copy()
    for k, command in enumerate(commands):
        if k in scenario.reweigh:
            i, weights = scenario.reweigh[k]
            names = controller.objective_names
            controller.set_weights(names[i % len(names)], weights)
        if k in scenario.edits:
            _apply(scenario.edits[k], robot, task_data, controller)
            tally.edits[scenario.edits[k].kind] += 1
        given_q = _dressed_q(q, scenario.q_forms[k] if k < len(scenario.q_forms) else 0)
        result = controller.step(given_q, command)  # an exception escaping here fails the test
        where = f"step {k + 1}: status {result.status} ({result.message})"
        assert result.status in ccmc.STATUSES, where
        tally.steps += 1
        tally.statuses[result.status] += 1
        cmd = as_real(command, 6)
        if cmd is None or as_real(given_q, robot.n) is None:
            tally.refused += 1
            assert result.status == "invalid-input", f"{where}: q {given_q!r:.60}, command {command!r:.60}"
        if result.status not in ccmc.MOVING:
            assert result.dq.shape == (robot.n,) and np.all(result.dq == 0.0), f"{where}: held, but dq = {result.dq}"
            continue
        assert cmd is not None
        dq = result.dq
        assert dq.shape == (robot.n,) and np.all(np.isfinite(dq)), where
        broken = _violations(robot, task_data, q, cmd, dq)
        assert not broken, f"{where}: moved while violating:\n  " + "\n  ".join(broken)
        expected = "outside-limits" if _limited_outside(robot, task_data, q) else "ok"
        assert result.status == expected, f"{where}: expected status {expected}"
        tally.moved += 1
        q = q + dq


def _dressed_q(q: np.ndarray, draw: int) -> Any:
    """q mostly as it is, sometimes in another lossless form, rarely in a form to refuse."""
    form = draw % 100
    if form < 90:
        return q
    return [q.tolist(), np.array(q.tolist(), dtype=object), q.astype(np.longdouble), tuple(q.tolist()),
            q.astype(complex), q.astype(str), [*q.tolist()[:-1], 10**400], q[:-1], None, q > 0][form - 90]  # fmt: skip


def _apply(edit: Edit, robot: Robot, task: dict[str, Any], controller: ccmc.Controller) -> None:
    """Make the edit through the public API; a refused one must change nothing."""
    before = (robot.lower.copy(), robot.upper.copy())
    if edit.kind == "in-place":
        with pytest.raises(ValueError, match="read-only"):
            robot.upper[edit.target] = edit.value
        with pytest.raises(ValueError, match="read-only"):
            robot.lower[edit.target] = edit.value
    elif edit.kind == "limits":
        lo, hi = edit.value
        ok = as_real(lo, robot.n) is not None or (isinstance(lo, np.ndarray) and lo.shape == (robot.n,))
        valid = (
            ok
            and isinstance(hi, np.ndarray | list)
            and len(hi) == robot.n
            and all(isinstance(x, float) and math.isfinite(x) for x in np.asarray(hi, dtype=object).tolist())
            and np.all(np.asarray(lo, dtype=float) <= np.asarray(hi, dtype=float))
        )
        if valid:
            robot.set_limits(lo, hi)
            assert np.array_equal(robot.lower, lo) and np.array_equal(robot.upper, hi)
        else:
            with pytest.raises(ccmc.InputError):
                robot.set_limits(lo, hi)
    elif edit.kind == "weights":
        names = controller.objective_names
        with pytest.raises(ccmc.InputError):
            controller.set_weights(names[edit.target % len(names)], edit.value)
    elif edit.kind == "bound":
        _apply_bound(edit, task, controller)
    assert np.array_equal(robot.lower, before[0]) or edit.kind == "limits"
    assert np.array_equal(robot.upper, before[1]) or edit.kind == "limits"


def _apply_bound(edit: Edit, task: dict[str, Any], controller: ccmc.Controller) -> None:
    """A new constant bound on an interval (both sides), norm or polygon constraint."""
    from ccmc.terms.bound import constant_bound

    specs = [c for c in task["constraints"] if c["kind"] in ("interval", "norm", "polygon")]
    if not specs:
        return
    spec = specs[edit.target % len(specs)]
    try:
        term = controller.compiled.constraint(spec["name"])
    except ccmc.InputError:  # its 'when' does not apply to this robot: not compiled
        return
    form, x = edit.value
    value = {"scale": x, "huge": 1e20, "nan": math.nan, "negative": -1.0 - x}[form]
    k = len(term.rows.dofs)
    if form == "nan":
        with pytest.raises(ccmc.InputError):
            constant_bound(np.full(k, value))
        return
    if spec["kind"] == "interval":
        sides = {"upper": term.upper is not None, "lower": term.lower is not None}
        hi = np.full(k, abs(value))
        if form == "negative" and sides["upper"] and sides["lower"]:  # crossed: infeasible, never wrong
            hi = np.full(k, -abs(value))
        term.upper = constant_bound(hi) if sides["upper"] else None
        term.lower = constant_bound(-hi) if sides["lower"] else None
        shown = np.minimum(hi, 1e6)  # a bound beyond ccmc.limits.UNBOUNDED acts as that far
        for side, on in sides.items():
            spec.pop("bound", None)
            if on:
                spec[side] = (shown if side == "upper" else -shown).tolist()
        return
    if form == "negative" and spec["kind"] == "norm":  # a norm's bound must be >= 0
        with pytest.raises(ccmc.InputError):
            term.bound = constant_bound(np.array([value]))
        return
    term.bound = constant_bound(np.array([value]))
    spec["bound"] = min(value, 1e6)


@settings(
    max_examples=RUNS,
    deadline=None,
    suppress_health_check=SLOW_AND_LARGE,
)
@given(scenario=scenarios())
def _property(scenario: Scenario) -> None:
    run_and_check(scenario)


@pytest.mark.slow
def test_every_step_is_exact_or_nothing() -> None:
    """The property over RUNS random runs of STEPS_PER_RUN steps: >= 10^4 checked steps."""
    before = TALLY.steps
    _property()
    steps = TALLY.steps - before
    assert steps >= RUNS * STEPS_PER_RUN
    # the corpus must exercise both outcomes, or the property says little
    assert TALLY.moved > steps // 10, TALLY
    held = steps - TALLY.moved
    assert held > steps // 20, TALLY


OTHER_BACKEND_RUNS = 40


@pytest.mark.slow
@settings(max_examples=OTHER_BACKEND_RUNS, deadline=None, suppress_health_check=SLOW_AND_LARGE)
@given(scenario=scenarios(steps=10))
def test_the_cvxpy_backend_is_exact_or_nothing(scenario: Scenario) -> None:
    """The reference backend (cvxpy's Problem.solve, ~ms a step): fewer, shorter runs."""
    run_and_check(scenario, backend="cvxpy", tally=Tally())


@pytest.mark.slow
@settings(max_examples=OTHER_BACKEND_RUNS * 2, deadline=None, suppress_health_check=SLOW_AND_LARGE)
@given(scenario=scenarios(cones=False))
def test_the_daqp_backend_is_exact_or_nothing(scenario: Scenario) -> None:
    """The QP backend (DAQP, no cones: norms become inner polygons)."""
    run_and_check(scenario, backend="daqp", tally=Tally())


# -- the check itself, and what the random runs found ---------------------------------------


def test_the_independent_check_finds_violations() -> None:
    """The re-check is not vacuous: it passes ccmc's dq and flags a slightly wrong one."""
    robot_data = {
        "joints": {f"j{i}": {"lower": -1.0, "upper": 1.0} for i in range(1, 5)},
        "chain": [{"rz": "j1"}, {"tx": 100.0}, {"ry": "j2"}, {"tx": 50.0}, {"rx": "j3"}, {"tz": "j4"}],
        "frames": {"tool": {"after": "end"}, "mid": {"after": "j2"}},
    }
    task_data = {
        "command": "tool",
        "objectives": [{"frame": "tool", "target": "command", "weights": "H"}],
        "constraints": [
            {"kind": "norm", "frame": "tool", "dofs": ["x", "y"], "bound": 0.5, "target": "command"},
            {"kind": "polygon", "frame": "mid", "dofs": ["rx", "ry"], "bound": 0.05, "sides": 6, "fit": "inner"},
            {"kind": "linear", "frame": "joints", "dofs": ["j1"], "H": [[-1.0]], "h": [-0.05]},
            {"kind": "interval", "frame": "tool", "dofs": ["z"], "lower": [-0.2], "upper": [0.2]},
            {"kind": "joint-limits", "joints": "all"},
        ],
    }
    robot = build_robot(RobotSpec.model_validate(robot_data))
    controller = ccmc.Controller(robot, TaskSpec.model_validate(task_data))
    q = np.array([0.2, -0.3, 0.1, 1.0 - 1e-4])
    command = np.array([0.5, 0.2, 0.1, 0.0, 0.0, 0.005])
    result = controller.step(q, command)
    assert result.moved, result.message
    assert _violations(robot, task_data, q, command, result.dq) == []
    J_tool = robot.jacobian(q, "tool")
    for kind, dq in {
        "norm": result.dq + np.linalg.pinv(J_tool[:2]) @ np.array([1.0, 1.0]),  # 1 mm off in x and y
        "linear": np.array([0.06, 0, 0, 0]),  # j1 may move at most 0.05
        "joint-limits": np.array([0, 0, 0, 1e-4 + 1e-15]),  # j4 past 1.0 by an ulp or so
    }.items():
        broken = _violations(robot, task_data, q, command, dq)
        assert any(kind in b for b in broken), (kind, broken)
    # exact to the last bit: the largest step that lands on the limit passes, the next double fails
    d = 1.0 - q[3]
    while q[3] + np.nextafter(d, 1) <= 1.0:
        d = np.nextafter(d, 1)
    assert not _joint_limit_breaks(robot, 3, q, np.array([0, 0, 0, d]), "x")
    assert _joint_limit_breaks(robot, 3, q, np.array([0, 0, 0, np.nextafter(d, 1)]), "x")


def test_a_task_whose_objectives_all_drop_out_is_a_spec_error() -> None:
    """Regression (found while writing the generator; it raised TypeError from cvxpy's hstack)."""
    robot = build_robot(
        RobotSpec.model_validate(
            {
                "joints": {"a": {"lower": -1, "upper": 1}, "b": {"lower": -1, "upper": 1}},
                "chain": [{"tx": "a"}, {"rz": "b"}],
                "frames": {"tool": {"after": "end"}},
            }
        )
    )
    task = TaskSpec.model_validate(
        {"command": "tool", "objectives": [{"frame": "tool", "weights": "H", "when": "redundant"}]}
    )
    with pytest.raises(ccmc.SpecError, match="no objective applies"):
        ccmc.Controller(robot, task)
