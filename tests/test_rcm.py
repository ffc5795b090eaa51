"""The rcm constraint: a virtual remote centre of motion on a serial arm (the Franka Panda)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from ccmc import Controller, Robot, SpecError, TaskSpec, compile_task, load_robot, load_task
from ccmc.problem import StepView
from ccmc.terms import RcmConstraint
from ccmc.terms.rcm import PortRows, port_distance, port_offset

ROOT = Path(__file__).resolve().parents[1]
VIEW_TASKS = ["translate-gaze", "zoom-gaze", "rotate-view", "pivot-gaze"]
EPS = 0.5  # mm, tasks/rcm-*.yaml
PORT = np.zeros(3)


@pytest.fixture(scope="module")
def panda() -> Robot:
    return load_robot(ROOT / "robots" / "panda-laparoscope.yaml")


def rcm_task(name: str, form: str = "cone"):  # type: ignore[no-untyped-def]
    task = load_task(ROOT / "tasks" / f"rcm-{name}.yaml")
    task.spec.constraints[0].form = form  # type: ignore[union-attr]
    return task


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
            [(port_offset(panda.fk(q + h * e, "tool"), port) - port_offset(panda.fk(q - h * e, "tool"), port)) / (2 * h)
             for e in np.eye(panda.n)]
        ).T
        np.testing.assert_allclose(-A, numeric, rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("form", ["cone", "polygon"])
@pytest.mark.parametrize("task", VIEW_TASKS)
def test_view_tasks_keep_the_shaft_in_the_port(panda: Robot, task: str, form: str) -> None:
    """Every step of the Section V protocol moves, and after it the shaft is within eps of the
    port by the nonlinear FK (the linearization is bounded by eps - margin)."""
    t = rcm_task(task, form)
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
    assert max(distances) > 0.8 * EPS  # the tasks lean on the port: the bound is what holds


def test_moving_port_is_followed(panda: Robot) -> None:
    """The port moves 0.2 mm a step for 50 steps (10 mm): with set_port the shaft stays within
    eps of the moving port; without, it does not."""
    task = rcm_task("translate-gaze")
    for follow in (True, False):
        controller = Controller(panda, task)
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
