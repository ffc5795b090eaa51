"""The rcm constraint (ccmc/terms/rcm.py): the instrument shaft keeps passing through a port.

The shaft is the z-axis of a frame {s} with pose ``[R | p]``; the port c, in {s}'s axes, is
``R^T (c - p)``, and its x-y part ``o(q)`` is the port's lateral offset from the shaft
(docs/section6.md). To first order ``o(q + dq) = o(q) - A dq``: the rows are A with target
``o(q)``, held to ``||A dq - o|| <= eps - margin`` (a cone) or to eq. (4)'s sides (a polygon);
the actual motion is checked against eps, as ``||o(q + dq)||`` by FK. Here ``o`` comes from
``robot.fk`` alone and A from its finite differences; then the virtual RCM on a serial arm
(the Franka Panda) over the Section V protocol, a moving port, and the spec's errors.
"""

from __future__ import annotations

import math
import re

import fd
import numpy as np
import pytest
from shipped import KIND_ROBOTS, VIEW_TASKS, robot, task
from steps import actual_violations, compile_text, random_dq, states, term_rows

from ccmc import Controller, Robot, SpecError, TaskSpec, compile_task
from ccmc.problem import StepView
from ccmc.terms import RcmConstraint
from ccmc.terms.rcm import PortRows, port_distance, port_offset

EPS = 0.5  # mm, tasks/rcm-*.yaml
PORT = np.zeros(3)
TASK = """
command: gaze
objectives:
  - {frame: joints, weights: L}
constraints:
  - {kind: rcm, name: cone, frame: tool, port: [0, 0, 0], bound: 0.5}
  - {kind: rcm, name: hexagon, frame: tool, port: [0, 0, 0], bound: 0.8, margin: 0.1, form: polygon, sides: 6}
  - {kind: rcm, name: outer, frame: camera, port: [1, 2, 3], bound: 1.0, form: polygon, fit: outer}
"""
FORMS = {  # name: (frame, eps, margin, sides (0: the cone), polygon factor), as the text gives them
    "cone": ("tool", 0.5, 0.05 * 0.5, 0, 1.0),  # the default margin: 5% of eps
    "hexagon": ("tool", 0.8, 0.1, 6, math.cos(math.pi / 6)),  # the default fit: inner
    "outer": ("camera", 1.0, 0.05, 8, 1.0),  # the default sides: 8
}


def offset(r: Robot, q: np.ndarray, frame: str, port: np.ndarray) -> np.ndarray:
    """o(q): the port's lateral offset from the frame's z-axis, in the frame's x, y (mm), from FK."""
    T = r.fk(q, frame)
    return (T[:3, :3].T @ (port - T[:3, 3]))[:2]


def port_near_the_shaft(r: Robot, q: np.ndarray, frame: str, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A port a fraction of a mm off the frame's z-axis, 50 to 200 mm along it: (port in base
    coordinates, its offset in the frame's x, y)."""
    T = r.fk(q, frame)
    lateral = rng.normal(0.0, 0.3, 2)
    return T[:3, 3] + T[:3, :3] @ np.array([*lateral, rng.uniform(-200.0, -50.0)]), lateral


def polygon(sides: int) -> np.ndarray:
    return np.array(
        [[math.cos(2 * math.pi * k / sides), math.sin(2 * math.pi * k / sides)] for k in range(1, sides + 1)]
    )


@pytest.mark.parametrize("robot_name", KIND_ROBOTS)
def test_rows_are_the_finite_differences_of_the_port_offset(robot_name: str) -> None:
    """With the port moved (set_port) before each step: the target is the offset o(q) and the
    rows are -do/dq, on the cone and on the polygon's sides, with eps - margin as the bound."""
    r = robot(robot_name)
    ctrl = compile_text(r, TASK)
    rng = np.random.default_rng(61 + len(robot_name))
    for k, (q, cmd) in enumerate(states(r, seed=63 + len(robot_name))):
        for name, (frame, eps, margin, sides, factor) in FORMS.items():
            port, lateral = port_near_the_shaft(r, q, frame, rng)
            ctrl.compiled.constraint(name).set_port(port)  # type: ignore[attr-defined]
            o = offset(r, q, frame, port)
            np.testing.assert_allclose(o, lateral, rtol=0, atol=1e-9)  # o is the offset by construction
            A = -fd.derivative(lambda x, f=frame, c=port: offset(r, x, f, c), q)
            got = term_rows(ctrl, name, q, cmd)
            where = f"{robot_name} state {k}: {name}"
            if sides == 0:
                assert got.rows.stack == "cone" and got.eps == pytest.approx(eps - margin, rel=1e-12)
                fd.assert_rows(got.B, A, f"{where} A")
                fd.assert_rows(got.V[:, None], o[:, None], f"{where} o(q)")
            else:
                P = polygon(sides)
                fd.assert_rows(got.B, P @ A, f"{where} sides")
                fd.assert_rows(got.V[:, None], (P @ o + factor * (eps - margin))[:, None], f"{where} right-hand side")


@pytest.mark.parametrize("compiled_loops", [True, False])
@pytest.mark.parametrize("robot_name", KIND_ROBOTS)
def test_actual_violation_is_the_port_distance_after_the_motion_by_fk(robot_name: str, compiled_loops: bool) -> None:
    """The FK check is ``max(0, ||o(q + dq)|| - eps)``: against eps, not eps - margin, on
    both forms."""
    r = robot(robot_name)
    ctrl = compile_text(r, TASK, compiled_loops=compiled_loops)
    rng = np.random.default_rng(67 + len(robot_name))
    largest = dict.fromkeys(FORMS, 0.0)
    for q, cmd in states(r, seed=69 + len(robot_name)):
        ports = {}
        for name, (frame, *_) in FORMS.items():
            ports[name] = port_near_the_shaft(r, q, frame, rng)[0]
            ctrl.compiled.constraint(name).set_port(ports[name])  # type: ignore[attr-defined]
        for scale in (0.0, 1.0, 3.0, 10.0):
            found, dq = actual_violations(ctrl, q, cmd, random_dq(r, rng, scale))
            for name, (frame, eps, *_) in FORMS.items():
                excess = max(0.0, float(np.linalg.norm(offset(r, q + dq, frame, ports[name]))) - eps)
                assert found[name] == pytest.approx(excess, rel=1e-9, abs=1e-9), (name, q, dq)
                largest[name] = max(largest[name], excess)
    assert all(v > 1e-3 for v in largest.values()), largest


def rcm_task(name: str, form: str = "cone", pull: bool = True):  # type: ignore[no-untyped-def]
    """tasks/rcm-<name>.yaml with its rcm constraint in ``form``; ``pull=False``: without the
    objective that pulls the shaft back to the port (the constraint alone)."""
    t = task(f"rcm-{name}")
    t.spec.constraints[0].form = form  # type: ignore[union-attr]
    if not pull:
        t.spec.objectives = [o for o in t.spec.objectives if getattr(o, "kind", None) != "rcm"]
    return t


def test_home_shaft_passes_through_the_port(panda: Robot) -> None:
    assert port_distance(panda.fk(panda.home, "tool"), PORT) < 1e-6
    assert panda.n_free == 7 and panda.within_limits(panda.home)


def test_linearization_matches_finite_differences(panda: Robot) -> None:
    """o(q + h e_j) - o(q) = -h A[:, j] for the port offset o, at random q with a random port."""
    rng = np.random.default_rng(3)
    h = 1e-6
    for _ in range(5):
        q = panda.home + rng.uniform(-0.3, 0.3, panda.n)
        port = rng.uniform(-50, 50, 3)
        rows = PortRows("tool", port)
        T = panda.fk(q, "tool")
        A, t = np.zeros((2, panda.n)), np.zeros(2)
        rows.write(StepView.at(panda, q, np.zeros(6), "tool"), A, t)
        np.testing.assert_allclose(t, port_offset(T, port), atol=1e-9)
        numeric = np.array(
            [
                (port_offset(panda.fk(q + h * e, "tool"), port) - port_offset(panda.fk(q - h * e, "tool"), port))
                / (2 * h)
                for e in np.eye(panda.n)
            ]
        ).T
        np.testing.assert_allclose(-A, numeric, rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("pull", [False, True])
@pytest.mark.parametrize("form", ["cone", "polygon"])
@pytest.mark.parametrize("view", VIEW_TASKS)
def test_view_tasks_keep_the_shaft_in_the_port(panda: Robot, view: str, form: str, pull: bool) -> None:
    """Every step of the Section V protocol moves, and after it the shaft is within eps of the
    port by the nonlinear FK (the linearization is bounded by eps - margin). With the constraint
    alone the tasks lean on the port (the bound is what holds); with the shipped tasks' rcm
    objective the shaft stays within a fifth of eps (tests/terms/test_rcm_objective.py)."""
    t = rcm_task(view, form, pull)
    assert t.spec.protocol is not None
    controller = Controller(panda, t)
    term = controller.compiled.constraint("port")
    assert isinstance(term, RcmConstraint) and term.form == form
    q = panda.home.copy()
    distances = []
    for _ in range(t.spec.protocol.steps):
        result = controller.step(q, t.spec.protocol.command)
        assert result.ok, result.message
        q = q + result.dq
        distances.append(port_distance(panda.fk(q, "tool"), PORT))
        assert result.nonlinear["port"] == 0.0  # the controller's own FK check agrees
    assert max(distances) <= EPS
    if pull:
        assert max(distances) <= 0.2 * EPS  # pulled back: the bound is a safety limit
    else:
        assert max(distances) > 0.8 * EPS  # the tasks lean on the port: the bound is what holds


def test_moving_port_is_followed(panda: Robot) -> None:
    """The port moves 0.2 mm a step for 50 steps (10 mm): with set_port the shaft stays within
    eps of the moving port; without, it does not."""
    t = rcm_task("translate-gaze")
    for follow in (True, False):
        controller = Controller(panda, t)
        problem = controller.compiled.problem
        q = panda.home.copy()
        worst = 0.0
        for k in range(1, 51):
            port = np.array([0.2 * k, 0.1 * k, 0.0])
            if follow:
                controller.compiled.constraint("port").set_port(port)  # type: ignore[attr-defined]
            result = controller.step(q, np.zeros(6))
            assert result.ok, result.message
            q = q + result.dq
            worst = max(worst, port_distance(panda.fk(q, "tool"), port))
        assert controller.compiled.problem is problem and controller.compile_count == 1
        if follow:
            assert worst <= EPS
        else:
            assert worst > 10.0


def test_polygon_runs_on_a_qp_backend(panda: Robot) -> None:
    pytest.importorskip("daqp", reason="the QP backend needs daqp (pip install daqp)")
    controller = Controller(panda, rcm_task("pivot-gaze", "polygon"), backend="daqp")
    q = panda.home.copy()
    for _ in range(20):
        result = controller.step(q, [0, 0, 0, 0.01, 0, 0])
        assert result.ok, result.message
        q = q + result.dq
        assert port_distance(panda.fk(q, "tool"), PORT) <= EPS


def test_infeasible_port_is_reported_in_mm(panda: Robot) -> None:
    """A port 20 mm off the shaft, with every joint held to 1e-4 rad this step: infeasible, and
    the diagnosis names the port row in mm."""
    spec = TaskSpec(command="gaze").add_objective("joints", "L")
    spec.add_constraint("rcm", frame="tool", port=[20.0, 0.0, 0.0], bound="0.5 mm")
    spec.add_constraint("interval", frame="joints", bound=1e-4)
    controller = Controller(panda, spec)
    result = controller.step(panda.home, np.zeros(6))
    assert result.status == "infeasible"
    assert any("mm from the port" in b for b in result.blocking), result.blocking


def _spec(**fields: object) -> TaskSpec:
    spec = TaskSpec(command="gaze").add_objective("joints", "L")
    return spec.add_constraint("rcm", **{"frame": "tool", "port": [0, 0, 0], "bound": 0.5, **fields})


@pytest.mark.parametrize(
    "fields, message",
    [
        ({"port": "gaze"}, "the port frame 'gaze' moves with the robot; use a frame with 'after: base' or [x, y, z]"),
        ({"port": "prot"}, "frame 'prot' does not exist on robot 'panda-laparoscope' (did you mean 'port'?)"),
        ({"frame": "joints"}, "a rcm term needs a Cartesian frame, not joints"),
        ({"margin": 0.5}, "margin must be in [0, bound) = [0, 0.5) mm, got 0.5"),
        ({"bound": "2 deg"}, "unit 'deg' is not allowed for a length"),
        ({"bound": 0}, "bound must be > 0 mm, got 0.0"),
    ],
)
def test_spec_errors(panda: Robot, fields: dict[str, object], message: str) -> None:
    with pytest.raises(SpecError, match=re.escape(message)):
        compile_task(panda, _spec(**fields))


def test_port_frame_and_margin(panda: Robot) -> None:
    compiled = compile_task(panda, _spec(port="port", margin="0.1 mm"))
    term = compiled.constraint("rcm tool")
    assert isinstance(term, RcmConstraint) and term.form == "cone"
    np.testing.assert_allclose(term.port, [0, 0, 0], atol=1e-9)
    assert term.margin == pytest.approx(0.1)
