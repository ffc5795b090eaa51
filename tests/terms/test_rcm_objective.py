"""The rcm objective (ccmc/terms/rcm_objective.py): the shaft pulled back to the port.

With the port's lateral offset from the shaft ``o(q)`` (the port in the frame's axes, its x-y
part; tests/terms/test_rcm.py), the objective is ``||w (A dq - o)||`` with ``A = -do/dq``: in
the stacked problem ``M = w A`` and ``r = -w o``. Here ``o`` comes from ``robot.fk`` alone and
``A`` from its finite differences, ``w`` from the task text by eq. (21) (importance x pi/180
per mm unless the entry gives ``scale``). Then: an objective and a constraint on the same frame
and port share their rows (a port moved on one moves both), the shipped rcm runs with and
without it, and the spec's errors, with and without a robot.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import fd
import numpy as np
import pytest
from shipped import KIND_ROBOTS, TASKS, robot, task
from steps import compile_text, random_dq, states, term_rows

from ccmc import Controller, Robot, SpecError, TaskSpec, compile_task
from ccmc.checker import residuals
from ccmc.terms import RcmConstraint, RcmObjective
from ccmc.terms.rcm import port_distance
from ccmc.validate import validate_paths

S = math.pi / 180
EPS = 0.5  # mm, the bound of tasks/rcm-*.yaml
TASK = """
command: gaze
objectives:
  - {frame: joints, weights: L}
  - {kind: rcm, name: pull, frame: tool, port: [0, 0, 0]}
  - {kind: rcm, name: strong, frame: camera, port: [1, 2, 3], weights: 2.5, scale: 0.1}
constraints:
  - {kind: rcm, name: fulcrum, frame: tool, port: [0, 0, 0], bound: 0.5}
  - {kind: rcm, name: second, frame: tool, port: [0, 0, 0], bound: 0.8}
"""
TERMS = {  # name: (frame, weight w = importance x scale), as the text gives them
    "pull": ("tool", 0.5 * S),  # the defaults: M, pi/180 per mm
    "strong": ("camera", 2.5 * 0.1),
}


def offset(r: Robot, q: np.ndarray, frame: str, port: np.ndarray) -> np.ndarray:
    """o(q): the port's lateral offset from the frame's z-axis, in the frame's x, y (mm), from FK."""
    T = r.fk(q, frame)
    return (T[:3, :3].T @ (port - T[:3, 3]))[:2]


def near_the_shaft(r: Robot, q: np.ndarray, frame: str, rng: np.random.Generator) -> np.ndarray:
    """A port a fraction of a mm off the frame's z-axis, 50 to 200 mm along it (base coordinates)."""
    T = r.fk(q, frame)
    return T[:3, 3] + T[:3, :3] @ np.array([*rng.normal(0.0, 0.3, 2), rng.uniform(-200.0, -50.0)])


@pytest.mark.parametrize("robot_name", KIND_ROBOTS)
def test_rows_are_the_weighted_finite_differences_of_the_port_offset(robot_name: str) -> None:
    """M = w A and r = -w o(q), A = -do/dq by finite differences of FK, with the port moved
    (set_port) before each step; the residual a step reports is ``||w (A dq - o)||``."""
    r = robot(robot_name)
    ctrl = compile_text(r, TASK)
    rng = np.random.default_rng(83 + len(robot_name))
    for k, (q, cmd) in enumerate(states(r, seed=89 + len(robot_name))):
        dq = random_dq(r, rng)
        for name, (frame, w) in TERMS.items():
            port = near_the_shaft(r, q, frame, rng)
            ctrl.compiled.objective(name).set_port(port)  # type: ignore[attr-defined]
            o = offset(r, q, frame, port)
            A = -fd.derivative(lambda x, f=frame, c=port: offset(r, x, f, c), q)
            got = term_rows(ctrl, name, q, cmd)
            where = f"{robot_name} state {k}: {name}"
            assert got.rows.stack == "objective"
            fd.assert_rows(got.B, w * A, f"{where} M")
            fd.assert_rows(got.V[:, None], (-w * o)[:, None], f"{where} r")
            expected = float(np.linalg.norm(w * (A @ dq - o)))
            assert residuals(got.problem, dq)[name] == pytest.approx(expected, rel=fd.RTOL, abs=fd.RTOL), where


def test_an_objective_and_a_constraint_on_one_port_share_their_rows(panda: Robot) -> None:
    """'pull' and 'fulcrum' (tool, [0, 0, 0]) have one source of rows: written once a step, and a
    port moved on either is the other's too; 'strong' (another frame and port) and 'second' (a
    second constraint on that port: constraints never share) have their own."""
    ctrl = compile_text(panda, TASK)
    pull, fulcrum = ctrl.compiled.objective("pull"), ctrl.compiled.constraint("fulcrum")
    assert isinstance(pull, RcmObjective) and isinstance(fulcrum, RcmConstraint)
    assert pull.rows is fulcrum.rows and ctrl.compiled.objective("strong").rows is not pull.rows
    assert ctrl.compiled.constraint("second").rows is not fulcrum.rows
    p = ctrl.load(panda.home, np.zeros(6))
    assert sum(1 for source, _ in p.layout.step_sources if source is pull.rows) == 1
    fulcrum.set_port([1.0, 2.0, 3.0])
    np.testing.assert_array_equal(pull.port, [1.0, 2.0, 3.0])
    pull.set_port([0.0, 0.5, 0.0])
    np.testing.assert_array_equal(fulcrum.port, [0.0, 0.5, 0.0])
    np.testing.assert_array_equal(ctrl.compiled.constraint("second").port, [0.0, 0.0, 0.0])  # type: ignore[attr-defined]
    o = offset(panda, panda.home, "tool", np.array([0.0, 0.5, 0.0]))
    np.testing.assert_allclose(term_rows(ctrl, "fulcrum", panda.home, np.zeros(6)).V, o, atol=1e-12)
    np.testing.assert_allclose(term_rows(ctrl, "pull", panda.home, np.zeros(6)).V, -0.5 * S * o, atol=1e-12)


def test_the_weight_changes_at_run_time_and_in_stages(panda: Robot) -> None:
    ctrl = compile_text(panda, TASK)
    ctrl.set_weights("pull", "H")
    np.testing.assert_allclose(ctrl.compiled.objective("pull").weights, [S, S])
    ctrl.set_weights("pull", 0)
    np.testing.assert_allclose(ctrl.compiled.objective("pull").weights, [0.0, 0.0])


@pytest.mark.parametrize("robot_name", ["panda-laparoscope", "passive-wrist", "plrcm"])
def test_the_shipped_rcm_runs_stay_near_the_port_and_track_as_before(robot_name: str) -> None:
    """The four tasks/rcm-*.yaml over their protocol (100 steps from home): with the objective
    the shaft stays within a fifth of eps of the port after every step (FK), without it it rides
    above 0.9 eps; the mean tracking error (the command frame's motion in its own axes against
    the command) is within 2% of the run's without (the pull uses what the view does not need)."""
    r = robot(robot_name)
    for path in sorted(TASKS.glob("rcm-*.yaml")):
        with_pull, without = task(path.stem), task(path.stem)
        without.spec.objectives = [o for o in without.spec.objectives if getattr(o, "kind", None) != "rcm"]
        runs = {}
        for label, t in (("with", with_pull), ("without", without)):
            assert t.spec.protocol is not None
            ctrl, q = Controller(r, t), r.home.copy()
            command = np.array(t.spec.protocol.command)
            distances, errors = [], []
            for _ in range(t.spec.protocol.steps):
                result = ctrl.step(q, command)
                assert result.moved, (path.name, label, result.message)
                before = r.fk(q, t.spec.command)
                q = q + result.dq
                distances.append(port_distance(r.fk(q, "tool"), np.zeros(3)))
                errors.append(float(np.linalg.norm(fd.displacement(before, r.fk(q, t.spec.command)) - command)))
            runs[label] = (max(distances), float(np.mean(errors)))
        (near, error), (far, error_before) = runs["with"], runs["without"]
        where = f"{robot_name} {path.name}: {near:.4f} mm vs {far:.4f} mm; tracking {error:.4f} vs {error_before:.4f}"
        assert near <= 0.2 * EPS < 0.9 * EPS < far, where
        assert error <= 1.02 * error_before + 1e-4, where


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        ({"weights": ["H", "L"]}, "the port offset is one distance: give one weight, got 2"),
        ({"frame": "joints"}, "a rcm term needs a Cartesian frame, not joints"),
        ({"port": "gaze"}, "the port frame 'gaze' moves with the robot; use a frame with 'after: base' or [x, y, z]"),
        ({"frame": "tol"}, "frame 'tol' does not exist on robot 'panda-laparoscope' (did you mean 'tool'?)"),
    ],
)
def test_spec_errors(panda: Robot, fields: dict[str, object], message: str) -> None:
    spec = TaskSpec.model_validate(
        {"command": "gaze", "objectives": [{"frame": "joints", "weights": "L"},
                                           {"kind": "rcm", "frame": "tool", "port": [0, 0, 0], **fields}]}
    )  # fmt: skip
    with pytest.raises(SpecError, match=re.escape(message)):
        compile_task(panda, spec)


def test_spec_errors_in_a_file_without_a_robot(tmp_path: Path) -> None:
    """What needs no robot is found by ``ccmc validate`` without one; a port frame that moves
    needs the robot."""
    cases = {
        "weights: [H, L]": "the port offset is one distance: give one weight, got 2",
        "weights: X": "objectives[1].weights",
        "frame: joints": "a rcm term needs a Cartesian frame, not joints",
        "port: [1, 2]": "port must be a frame name or 3 numbers",
        "port: [1e300, 0, 0]": "a port's coordinates are at most 1e+09 mm in magnitude",
    }
    for i, (field, message) in enumerate(cases.items()):
        key = field.split(":")[0]
        rest = {"frame": "frame: tool", "port": "port: [0, 0, 0]", "weights": "weights: M"}
        rest[key] = field
        text = f"command: gaze\nobjectives:\n  - {{frame: joints, weights: L}}\n  - {{kind: rcm, {', '.join(rest.values())}}}\n"
        path = tmp_path / f"t{i}.yaml"
        path.write_text(text)
        report = validate_paths([path])
        assert any(message in str(issue) for issue in report.issues), (field, [str(i) for i in report.issues])
    moving = tmp_path / "moving.yaml"
    moving.write_text("command: gaze\nobjectives:\n  - {kind: rcm, frame: tool, port: gaze}\n")
    assert validate_paths([moving]).ok
    report = validate_paths([moving], robot=Path(__file__).parents[2] / "robots" / "panda-laparoscope.yaml")
    assert [i.message for i in report.issues] == [
        "the port frame 'gaze' moves with the robot; use a frame with 'after: base' or [x, y, z]"
    ]
