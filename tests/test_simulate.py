"""The simulation loop (ccmc.simulate) and ``ccmc simulate``: integration, modes, files, CLI."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from shipped import ROBOTS, TASKS
from typer.testing import CliRunner

import ccmc
from ccmc import InputError, Robot, load_robot, load_task
from ccmc.cli.main import app
from ccmc.kinematics.transforms import pose_displacement, rotation_from_vector
from ccmc.simulate import (
    Trajectory,
    command_profile,
    displaced,
    pose_matrix,
    pose_vector,
    read_run,
    sidecar_path,
    simulate,
)

runner = CliRunner()


def random_pose(rng: np.random.Generator) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = rotation_from_vector(rng.normal(size=3))
    T[:3, 3] = rng.normal(scale=50, size=3)
    return T


def test_displaced_inverts_pose_displacement() -> None:
    rng = np.random.default_rng(4)
    for _ in range(20):
        T = random_pose(rng)
        dx = np.concatenate([rng.normal(scale=2, size=3), rng.normal(scale=0.3, size=3)])
        assert np.allclose(pose_displacement(T, displaced(T, dx)), dx, atol=1e-10)
        assert np.allclose(pose_matrix(pose_vector(T)), T, atol=1e-12)


def test_displaced_translation_is_in_the_moving_frame() -> None:
    T = np.eye(4)
    T[:3, :3] = rotation_from_vector(np.array([0.0, 0.0, np.pi / 2]))  # x of the frame = base y
    moved = displaced(T, np.array([1.0, 0, 0, 0, 0, 0]))
    assert np.allclose(moved[:3, 3], [0.0, 1.0, 0.0])


def test_command_profile_defaults_from_the_task_protocol() -> None:
    task = load_task(TASKS / "translate-gaze.yaml")
    profile = command_profile(task)
    assert profile.shape == (100, 6)
    assert np.array_equal(profile[0], [1, 0, 0, 0, 0, 0])
    assert command_profile(task, steps=3, command=[0, 1, 0, 0, 0, 0]).tolist() == [[0, 1, 0, 0, 0, 0]] * 3
    with pytest.raises(InputError, match="6 finite numbers"):
        command_profile(task, steps=3, command=[1, 2])
    with pytest.raises(InputError, match="steps must be >= 1"):
        command_profile(task, steps=0)


def test_command_profile_without_protocol_says_what_to_give() -> None:
    task = ccmc.Task.from_spec(ccmc.new_task("gaze", name="bare").add_objective("gaze", "H"))
    with pytest.raises(InputError, match=r"no protocol section; give the number of steps \(--steps\)"):
        command_profile(task)
    with pytest.raises(InputError, match=r"give the command \(--command"):
        command_profile(task, steps=2)


@pytest.fixture(scope="module")
def short_run(plrcm: Robot) -> tuple[Trajectory, list[tuple[int, np.ndarray, np.ndarray, str]]]:
    calls: list[tuple[int, np.ndarray, np.ndarray, str]] = []
    run = simulate(
        plrcm,
        load_task(TASKS / "translate-gaze.yaml"),
        steps=8,
        on_step=lambda k, q, cmd, res: calls.append((k, q.copy(), cmd.copy(), res.status)),
    )
    return run, calls


def test_loop_integrates_dq_and_calls_on_step(short_run) -> None:
    run, calls = short_run
    assert run.steps == 8 and run.statuses == ["ok"] * 8
    assert np.allclose(run.q, np.cumsum(run.dq, axis=0))  # from q0 = 0
    assert [c[0] for c in calls] == list(range(1, 9))
    for k, (_, q_before, cmd, status) in enumerate(calls):
        assert np.array_equal(q_before, run.q_before(k))
        assert np.array_equal(cmd, run.commands[k])
        assert status == run.results[k].status
    assert np.array_equal(run.commands, run.profile)  # incremental: the profile itself


def test_recorded_poses_are_forward_kinematics(short_run, plrcm: Robot) -> None:
    run, _ = short_run
    for k in (0, 7):
        assert np.allclose(run.achieved[k], plrcm.fk(run.q[k], "gaze"))
    T0 = plrcm.fk(np.zeros(8), "gaze")
    assert np.allclose(pose_displacement(T0, run.desired[-1]), [8, 0, 0, 0, 0, 0], atol=1e-12)


def test_closed_loop_commands_the_remaining_pose_error(plrcm: Robot) -> None:
    task = load_task(TASKS / "translate-gaze.yaml")
    run = simulate(plrcm, task, steps=5, mode="closed-loop")
    assert np.allclose(run.commands[0], run.profile[0], atol=1e-12)  # starts on the desired pose
    for k in range(1, 5):
        expected = pose_displacement(run.achieved[k - 1], run.desired[k])
        assert np.allclose(run.commands[k], expected, atol=1e-12)


def test_unknown_mode_and_controller_list_the_choices(plrcm: Robot) -> None:
    task = load_task(TASKS / "translate-gaze.yaml")
    with pytest.raises(InputError, match="modes: incremental, closed-loop"):
        simulate(plrcm, task, steps=1, mode="open")
    with pytest.raises(InputError, match="controllers: ccmc, pinv"):
        simulate(plrcm, task, steps=1, controller="jacobian")


def test_csv_and_sidecar_round_trip(short_run, tmp_path: Path) -> None:
    run, _ = short_run
    csv_path, json_path = run.write(tmp_path / "run.csv")
    assert json_path == sidecar_path(csv_path) == tmp_path / "run.json"
    header = csv_path.read_text().splitlines()[0].split(",")
    assert header[:10] == ["step", "status", "d1", "d2", "d3", "theta4", "theta5", "d6", "theta7", "theta8"]
    assert header[10:13] == ["commanded_x_mm", "commanded_y_mm", "commanded_z_mm"]
    assert header[16:19] == ["achieved_x_mm", "achieved_y_mm", "achieved_z_mm"]
    assert header[-1] == "solve_time_s"
    rec = read_run(csv_path)
    assert rec.step.tolist() == list(range(1, 9))
    assert rec.status == run.statuses
    assert np.array_equal(rec.q, run.q)
    for k in range(run.steps):
        assert np.allclose(pose_matrix(rec.commanded[k]), run.desired[k], atol=1e-12)
        assert np.allclose(pose_matrix(rec.achieved[k]), run.achieved[k], atol=1e-12)
    meta = json.loads(json_path.read_text())
    assert meta["task"] == "translate-gaze" and meta["robot"] == "plrcm"
    assert meta["command"] == [1.0, 0, 0, 0, 0, 0] and meta["mode"] == "incremental"
    assert meta["controller"] == "ccmc" and meta["backend"] == ccmc.backends.DEFAULT_BACKEND
    assert meta["ccmc_version"] == ccmc.__version__
    assert meta["joint_units"] == ["mm", "mm", "mm", "rad", "rad", "mm", "rad", "rad"]


def test_read_run_rejects_other_csv(tmp_path: Path) -> None:
    bad = tmp_path / "other.csv"
    bad.write_text("a,b\n1,2\n")
    with pytest.raises(InputError, match="not a ccmc run"):
        read_run(bad)


def test_desired_pose_needs_a_rigidly_attached_frame(plrcm: Robot) -> None:
    run = simulate(plrcm, load_task(TASKS / "rotate-view.yaml"), steps=3)
    gaze_to_camera = np.linalg.inv(plrcm.fk(run.q[-1], "gaze")) @ plrcm.fk(run.q[-1], "camera")
    assert np.allclose(run.desired_poses("camera"), run.desired @ gaze_to_camera, atol=1e-9)
    with pytest.raises(InputError, match="frame 'tool' moves relative to the command frame 'gaze'"):
        run.desired_poses("tool")


@pytest.fixture(scope="module")
def short_d3(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """plrcm with d3 >= -3 mm and d2 <= 8 mm, so pivot-gaze stops within a few steps (step 5)."""
    d = tmp_path_factory.mktemp("robot")
    path = d / "plrcm-short-d3.yaml"
    shutil.copy(ROBOTS / "plrcm.yaml", d)  # extend names a file in the same folder or below it
    path.write_text(
        "extend: plrcm.yaml\nname: plrcm-short-d3\njoints:\n"
        "  d2: {lower: -100, upper: 8}\n  d3: {lower: -3, upper: 100}\n"
    )
    return path


def test_stop_names_the_step_and_the_joints_at_limits(short_d3: Path) -> None:
    robot = load_robot(short_d3)
    run = simulate(robot, load_task(TASKS / "pivot-gaze.yaml"), steps=12)
    stop = run.stop()
    assert stop is not None and stop.status == "infeasible"
    assert run.statuses[: stop.step - 1] == ["ok"] * (stop.step - 1)
    assert ("d3", "lower", -3.0) in stop.at_limits
    assert run.q_before(stop.step - 1)[2] == pytest.approx(-3.0, abs=1e-6)
    assert stop.blocking and stop.message
    assert stop.describe().startswith(f"step {stop.step}: infeasible; joints at limits: d3 (lower -3)")
    assert np.all(run.dq[stop.step - 1 :] == 0)
    # the first infeasible step of the stretch is diagnosed; the identical ones after it are not
    later = run.results[stop.step :]
    assert later and all(r.status == "infeasible" and r.blocking == () for r in later)


def test_diagnose_every_infeasible_step_on_request(short_d3: Path) -> None:
    robot = load_robot(short_d3)
    task = load_task(TASKS / "pivot-gaze.yaml")
    controller = ccmc.Controller(robot, task)
    run = simulate(robot, task, steps=7, controller=controller, diagnose_every=True)
    infeasible = [r for r in run.results if r.status == "infeasible"]
    assert len(infeasible) >= 2 and all(r.blocking for r in infeasible)
    assert infeasible[0].blocking == infeasible[-1].blocking  # same q, same command
    simulate(robot, task, steps=7, controller=controller)
    assert controller.diagnose_infeasible  # the loop leaves the controller as it found it


# -- the CLI ------------------------------------------------------------------------------------


def test_cli_defaults_from_the_task_just_work(tmp_path: Path) -> None:
    out = tmp_path / "run.csv"
    result = runner.invoke(
        app, ["simulate", str(TASKS / "translate-gaze.yaml"), "--robot", str(ROBOTS / "plrcm.yaml"), "--out", str(out)]
    )
    assert result.exit_code == 0, result.output
    assert "translate-gaze on plrcm: 100 steps (ok 100), incremental, controller ccmc" in result.output
    assert f"wrote {out}, {tmp_path / 'run.json'}" in result.output
    assert read_run(out).step.tolist() == list(range(1, 101))


def test_cli_options_pinv_closed_loop_plot(tmp_path: Path) -> None:
    out, png = tmp_path / "p.csv", tmp_path / "p.png"
    args = [
        "simulate",
        str(TASKS / "zoom-gaze.yaml"),
        "--robot",
        str(ROBOTS / "plrcm-distal.yaml"),
        "--out",
        str(out),
        "--steps",
        "4",
        "--command",
        "0,0,2,0,0,0",
        "--mode",
        "closed-loop",
        "--controller",
        "pinv",
        "--plot",
        str(png),
        "--plot-frame",
        "gaze",
    ]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    meta = json.loads((tmp_path / "p.json").read_text())
    assert meta["controller"] == "pinv" and meta["mode"] == "closed-loop" and meta["steps"] == 4
    assert meta["command"] == [0, 0, 2.0, 0, 0, 0]
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_reports_where_a_run_stops(tmp_path: Path, short_d3: Path) -> None:
    args = [
        "simulate",
        str(TASKS / "pivot-gaze.yaml"),
        "--robot",
        str(short_d3),
        "--out",
        str(tmp_path / "r.csv"),
        "--steps",
        "12",
    ]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    stop = read_run(tmp_path / "r.csv").status.index("infeasible") + 1
    lines = result.output.splitlines()
    assert any(line.startswith(f"step {stop}: infeasible") for line in lines), result.output
    assert any(line.startswith("  blocking: ") for line in lines), result.output
    assert sum(line.startswith("step ") for line in lines) == 1  # reported once, where it stops


def test_cli_quiet_prints_nothing_and_bad_input_says_how_to_fix(tmp_path: Path) -> None:
    base = [
        "simulate",
        str(TASKS / "rotate-view.yaml"),
        "--robot",
        str(ROBOTS / "plrcm.yaml"),
        "--out",
        str(tmp_path / "q.csv"),
        "--steps",
        "2",
    ]
    quiet = runner.invoke(app, [*base, "--quiet"])
    assert quiet.exit_code == 0 and quiet.output == ""
    bad_mode = runner.invoke(app, [*base, "--mode", "open"])
    assert bad_mode.exit_code == 1
    assert "--mode 'open' does not exist; choices: incremental, closed-loop" in bad_mode.output
    bad_cmd = runner.invoke(app, [*base, "--command", "1,2,3"])
    assert bad_cmd.exit_code == 1 and "--command needs 6 numbers" in bad_cmd.output
    bad_backend = runner.invoke(app, [*base, "--backend", "nosuch"])
    assert bad_backend.exit_code == 1 and "backend 'nosuch' does not exist" in bad_backend.output


@pytest.mark.parametrize("terminal", [True, False])
def test_cli_long_run_with_progress_bar(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, terminal: bool) -> None:
    # the bar is drawn on a terminal only: a log file or pipe gets no bar and no blank line
    monkeypatch.setenv("TTY_COMPATIBLE", "1" if terminal else "0")
    args = [
        "simulate",
        str(TASKS / "rotate-view.yaml"),
        "--robot",
        str(ROBOTS / "plrcm.yaml"),
        "--out",
        str(tmp_path / "long.csv"),
        "--steps",
        "250",
        "--controller",
        "pinv",
    ]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    assert len(read_run(tmp_path / "long.csv").step) == 250
    if not terminal:
        assert result.stderr == ""


def test_run_plot_shows_what_the_csv_says(short_run, tmp_path: Path, plrcm: Robot) -> None:
    from ccmc.plots import plot_run

    run, _ = short_run
    run.write(tmp_path / "run.csv")
    lines = plot_run(run, tmp_path / "run.png")
    assert (tmp_path / "run.png").stat().st_size > 10_000
    rec = read_run(tmp_path / "run.csv")
    T0 = plrcm.fk(np.array(rec.meta["q0"]), "gaze")
    desired = np.array([pose_displacement(T0, pose_matrix(v)) for v in rec.commanded])
    achieved = np.array([pose_displacement(T0, pose_matrix(v)) for v in rec.achieved])
    drawn = {(line.axes, line.label): line for line in lines}
    assert len(drawn) == 12
    for i, comp in enumerate(("x", "y", "z", "rx", "ry", "rz")):
        panel = "translation" if i < 3 else "rotation"
        for label, data in (("desired", desired), ("achieved", achieved)):
            line = drawn[panel, f"{label} {comp}"]
            assert np.array_equal(line.x, rec.step)
            assert np.allclose(line.y, data[:, i], atol=1e-9)
