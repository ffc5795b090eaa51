"""Sweep files, plans and runs, in this process: validation, run expansion, rows, error rows."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import ccmc
from ccmc.errors import SpecError
from ccmc.simulate import simulate
from ccmc.sweep.plan import plan_sweep
from ccmc.sweep.run import TIMING_COLUMNS, execute, prepare
from ccmc.sweep.worker import run_batch

ROOT = Path(__file__).resolve().parent.parent


def sweep_file(tmp_path: Path, body: str, name: str = "s.yaml") -> Path:
    head = f"tasks: [{ROOT}/tasks/pivot-gaze.yaml]\nrobots: [{ROOT}/robots/plrcm.yaml]\n"
    path = tmp_path / name
    path.write_text(head + body)
    return path


SMALL = """steps: 5
seed: 7
samples: 2
axes:
  - start: d2
    grid: {from: -40, to: 40, count: 3}
  - weight: joints
    values: [0.1, 0.01]
  - start: theta4
    uniform: {low: -0.1, high: 0.1}
"""


def same_rows(a: list[dict], b: list[dict]) -> bool:
    """Every column but the timings equal (NaN equal to NaN)."""
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        for k in x:
            if k in TIMING_COLUMNS:
                continue
            u, v = x[k], y.get(k)
            if isinstance(u, float) and isinstance(v, float) and math.isnan(u) and math.isnan(v):
                continue
            if u != v:
                return False
    return True


def issues_of(path: Path) -> list[str]:
    with pytest.raises(SpecError) as info:
        plan_sweep(path)
    return [str(i) for i in info.value.issues]


# -- files -------------------------------------------------------------------------------------


def test_unknown_joint_is_located_with_a_suggestion(tmp_path: Path) -> None:
    path = sweep_file(tmp_path, "axes:\n  - start: d22\n    values: [1, 2]\n")
    (issue,) = issues_of(path)
    assert issue == (
        f"{path}:4:5: axes[0].start: joint 'd22' does not exist on robot 'plrcm' (did you mean 'd2'?); "
        "joints: d1, d2, d3, theta4, theta5, d6, theta7, theta8"
    )


def test_axis_needs_one_target_and_one_generator(tmp_path: Path) -> None:
    path = sweep_file(
        tmp_path, "axes:\n  - start: d2\n    weight: joints\n    values: [1]\n    grid: {from: 0, to: 1, count: 2}\n"
    )
    (issue,) = issues_of(path)
    assert (
        "axes[0]: an axis varies exactly one of start, pose, command, weight, bound, margin, limit (got start, weight)"
        in issue
    )


@pytest.mark.parametrize(
    ("body", "expected"),
    [
        ("samples: 3\naxes:\n  - start: d2\n    values: [1]\n", "samples > 1 repeats identical runs"),
        (
            "axes:\n  - bound: interval gaze\n    uniform: {low: 0, high: 1}\n",
            "axes[0].uniform: a bound axis must be a grid",
        ),
        ("axes:\n  - start: d2\n    grid: {from: nan, to: 1, count: 2}\n", "axes[0].grid.from:"),
        ("axes:\n  - start: d2\n    grid: {from: 1e400, to: 1, count: 2}\n", "axes[0].grid.from"),
        ("axes:\n  - start: d2\n    grid: {from: 0, to: 1, count: 1000000000}\n", "axes[0].grid.count"),
        (
            "axes:\n  - weight: joints\n    values: [-1]\n",
            "axes[0].values[0]: weights must be finite numbers in [0, 1e+06]",
        ),
        (
            "axes:\n  - weight: joint\n    values: [1]\n",
            "objective 'joint' is not in task 'pivot-gaze' on robot 'plrcm' (did you mean 'joints'?)",
        ),
        (
            "axes:\n  - command: rw\n    values: [1]\n",
            "unknown command DOF 'rw'; use one of x, y, z, rx, ry, rz or all",
        ),
        ("axes:\n  - start: d2\n    values: [yes]\n", "axes[0].values[0]"),
        ("axs: []\n", "unknown key 'axs' (did you mean 'axes'?)"),
        ("backends: [clarabl]\n", "backend 'clarabl' does not exist (did you mean 'clarabel'?)"),
        ("axes:\n  - margin: joint-limits\n    values: [1]\n", "constraint 'joint-limits' has no margin"),
        ("axes:\n  - start: d2\n    values: [1e300]\n", "axes[0].values[0]: 1e+300 is beyond ±1e+09"),
        ("axes:\n  - start: d2\n    name: steps_ok\n    values: [1]\n", "the column name 'steps_ok' is taken"),
        ("axes:\n  - start: d2\n    values: ['1 deg']\n", "unit 'deg' is not allowed"),
    ],
)
def test_bad_sweep_files_are_one_located_line_each(tmp_path: Path, body: str, expected: str) -> None:
    issues = issues_of(sweep_file(tmp_path, body))
    assert any(expected in i for i in issues), issues
    assert all(str(tmp_path) in i for i in issues)


def test_too_many_runs_are_refused_before_anything_runs(tmp_path: Path) -> None:
    body = "".join(
        f"  - start: {j}\n    grid: {{from: 0, to: 1, count: 100}}\n" for j in ("d1", "d2", "d3", "theta4", "theta5")
    )
    issues = issues_of(sweep_file(tmp_path, "axes:\n" + body))
    assert any("1e+10 runs, more than 1e+08 (ccmc.limits.MAX_SWEEP_RUNS)" in i for i in issues), issues


def test_a_missing_task_file_is_reported_in_its_own_name(tmp_path: Path) -> None:
    path = tmp_path / "s.yaml"
    path.write_text(f"tasks: [gone.yaml]\nrobots: [{ROOT}/robots/plrcm.yaml]\n")
    (issue,) = issues_of(path)
    assert issue == f"{tmp_path}/gone.yaml: file not found"


# -- the plan -------------------------------------------------------------------------------------


def test_runs_are_every_grid_point_times_the_samples(tmp_path: Path) -> None:
    plan = plan_sweep(sweep_file(tmp_path, SMALL))
    assert plan.total == 3 * 2 * 2
    runs = [plan.run(i) for i in range(plan.total)]
    assert sorted({(dict(r.start)["d2"], dict(r.weights)["joints"]) for r in runs}) == sorted(
        (d, w) for d in (-40.0, 0.0, 40.0) for w in (0.1, 0.01)
    )
    # every grid point sees the same random samples; the samples differ from each other
    by_sample: dict[int, set[float]] = {}
    for r in runs:
        by_sample.setdefault(r.sample, set()).add(dict(r.start)["theta4"])
    assert all(len(v) == 1 for v in by_sample.values()) and len({next(iter(v)) for v in by_sample.values()}) == 2
    assert len({r.key(plan) for r in runs}) == plan.total


def test_random_draws_do_not_change_when_an_axis_is_added(tmp_path: Path) -> None:
    one = plan_sweep(sweep_file(tmp_path, SMALL, "a.yaml"))
    more = plan_sweep(sweep_file(tmp_path, SMALL + "  - start: theta5\n    normal: {mean: 0, sd: 0.01}\n", "b.yaml"))
    assert [dict(one.run(i).start)["theta4"] for i in range(4)] == [dict(more.run(i).start)["theta4"] for i in range(4)]


def test_task_variants_are_contiguous_groups(tmp_path: Path) -> None:
    body = "steps: 3\naxes:\n  - start: d2\n    values: [0, 10]\n  - bound: interval gaze\n    values: [0.01, 0.02, '0.05 mm']\n"
    plan = plan_sweep(sweep_file(tmp_path, body))
    groups = list(plan.groups())
    assert [len(g) for g in groups] == [2, 2, 2]
    for g in groups:
        assert len({str(plan.run(i).compile_key()) for i in g}) == 1
    from ccmc.sweep.worker import COMPILES

    before = COMPILES[0]
    rows = run_batch(plan, range(plan.total))
    assert COMPILES[0] - before == 3  # once per task variant, not once per run
    run_batch(plan, [5, 0])
    assert COMPILES[0] - before == 3  # a worker keeps them for its next batches
    assert [r["bound.interval gaze"] for r in rows] == ["0.01", "0.01", "0.02", "0.02", "0.05 mm", "0.05 mm"]


# -- runs -------------------------------------------------------------------------------------


def test_rows_are_what_simulate_gives_bit_for_bit_in_any_order(tmp_path: Path) -> None:
    plan = plan_sweep(sweep_file(tmp_path, SMALL))
    rows = run_batch(plan, range(plan.total))
    backwards = run_batch(plan, list(range(plan.total))[::-1])[::-1]
    assert same_rows(rows, backwards)
    robot, task = ccmc.load_robot(ROOT / "robots/plrcm.yaml"), ccmc.load_task(ROOT / "tasks/pivot-gaze.yaml")
    for row in rows[::5]:
        run = plan.run(row["index"])
        controller = ccmc.Controller(robot, task)
        for name, value in run.weights:
            controller.set_weights(name, value)
        trajectory = simulate(robot, task, steps=5, controller=controller, q0=np.array(row["q0"]))
        assert trajectory.tracking_error().position[-1] == row["track_final_mm"]
        assert trajectory.ok_steps == row["steps_ok"]


def test_the_first_step_not_ok_names_its_blocking_rows(tmp_path: Path) -> None:
    plan = plan_sweep(sweep_file(tmp_path, "steps: 40\naxes:\n  - start: d3\n    values: [-90]\n"))
    (row,) = run_batch(plan, [0])
    assert row["first_bad_status"] == "infeasible" and row["steps_infeasible"] == 40 - row["steps_ok"]
    assert any(b.startswith("joint-limits d3 lower") for b in row["first_bad_blocking"])
    assert row["margin.joint-limits"] >= -1e-9 and row["error"] is None


def test_start_poses_are_reached_and_unreachable_ones_are_error_rows(tmp_path: Path) -> None:
    body = "steps: 2\naxes:\n  - pose: {frame: gaze, dof: z}\n    values: [5, 100000]\n"
    plan = plan_sweep(sweep_file(tmp_path, body))
    reached, unreachable = run_batch(plan, [0, 1])
    robot = ccmc.load_robot(ROOT / "robots/plrcm.yaml")
    home, start = robot.fk(robot.home, "gaze"), robot.fk(np.array(reached["q0"]), "gaze")
    assert np.allclose(home[:3, :3].T @ (start[:3, 3] - home[:3, 3]), [0, 0, 5], atol=1e-8)
    assert unreachable["error_kind"] == "start" and "not reached within the joint limits" in unreachable["error"]
    assert unreachable["steps_run"] == 0 and unreachable["ok_fraction"] == 0.0


def test_a_run_over_its_timeout_is_a_row_with_the_steps_it_made(tmp_path: Path) -> None:
    plan = plan_sweep(sweep_file(tmp_path, "steps: 50\ntimeout: 0.000001\n"))
    (row,) = run_batch(plan, [0])
    assert row["error_kind"] == "timeout" and row["steps_run"] == 1
    assert "stopped after 1 of 50 steps" in row["error"]


def test_a_run_that_raises_is_a_row(tmp_path: Path) -> None:
    body = "steps: 2\naxes:\n  - limit: {joint: d2, side: upper}\n    values: [50, -500]\n"
    plan = plan_sweep(sweep_file(tmp_path, body))
    fine, crossed = run_batch(plan, [0, 1])
    assert fine["error"] is None
    assert crossed["error_kind"] == "exception" and "lower limits must not be above upper ones" in crossed["error"]
    # the next run of the same controller has the file's limits again
    again = execute(plan, plan.run(0), prepare(plan, plan.run(0)))
    assert same_rows([fine], [again])


def test_command_sequences_and_dof_axes(tmp_path: Path) -> None:
    body = (
        "command: [{steps: 2, command: [0, 0, 0, 0.01, 0, 0]}, {steps: 3, command: [0, 0, 0, 0, '0.5 deg', 0]}]\n"
        "axes:\n  - command: x\n    values: [0, 0.5]\n"
    )
    plan = plan_sweep(sweep_file(tmp_path, body))
    run = plan.run(1)
    assert run.steps == 5
    profile = run.profile()
    assert profile[:, 0].tolist() == [0.5] * 5 and profile[2, 4] == pytest.approx(math.radians(0.5))


def test_validate_checks_sweep_files(tmp_path: Path) -> None:
    from ccmc.validate import validate_paths

    assert validate_paths([ROOT / "sweeps"]).ok
    bad = sweep_file(tmp_path, "axes:\n  - start: d22\n    values: [1]\n")
    report = validate_paths([bad])
    assert [i.field for i in report.issues] == ["axes[0].start"]


@pytest.mark.parametrize(
    ("task_name", "command"), [("pivot-gaze", [0, 0, 0, 0.01, 0, 0]), ("envelope-organ", [1, 0, 0, 0, 0, 0])]
)
def test_recorded_margins_are_controller_margins(task_name: str, command: list[float]) -> None:
    """The row's margins come from the step's loaded problem: the same as Controller.margins
    (also for a keep-out, whose rows a step may have tightened and solved again)."""
    from ccmc.checker import margins

    if task_name.startswith("envelope"):
        pytest.importorskip("coal", reason="the organ is a mesh (ccmc[mesh])")
    robot, task = ccmc.load_robot(ROOT / "robots/plrcm.yaml"), ccmc.load_task(ROOT / f"tasks/{task_name}.yaml")
    controller = ccmc.Controller(robot, task)
    q = np.array(robot.home, dtype=float)
    for _ in range(12):
        result = controller.step(q, command)
        fast = margins(controller.problem, result.dq)
        assert fast == controller.margins(q, command, result.dq)
        q = q + result.dq


# -- envelope margins -----------------------------------------------------------------------------

ENVELOPE_HEAD = f"tasks: [{ROOT}/tasks/envelope-organ.yaml]\nrobots: [{ROOT}/robots/plrcm.yaml]\nsteps: 20\n"


def envelope_plan(tmp_path: Path, body: str, name: str = "e.yaml") -> Path:
    pytest.importorskip("coal", reason="the envelope-organ task's organ is a mesh (ccmc[mesh])")
    path = tmp_path / name
    path.write_text(ENVELOPE_HEAD + body)
    return path


def test_envelope_margins_are_set_per_run_as_the_task_file_would(tmp_path: Path) -> None:
    """A keep-out's margin axis changes the runs of one compiled problem (Controller.set_envelope);
    a run gives the row of the task file written with that margin, in any order, and its step
    log (with that task file and its mesh beside it) replays bit for bit."""
    from ccmc.steplog.replay import replay
    from ccmc.sweep.worst import rerun_with_log

    plan = plan_sweep(envelope_plan(tmp_path, "axes:\n  - margin: organ\n    values: [0.5, '8 mm']\n"))
    assert plan.group_size() == plan.total == 2 and not plan.axes[0].variant
    rows = run_batch(plan, [0, 1])
    assert [r["margin_mm.organ"] for r in rows] == [0.5, 8.0]
    # with 8 mm the tip starts within the margin: it may not go closer (outside-limits), the bump stops it
    assert rows[0]["steps_ok"] == 20 and rows[1]["steps_ok"] < 20 and rows[1]["first_bad_status"] == "outside-limits"
    assert same_rows(rows, run_batch(plan, [1, 0])[::-1])
    # the same run from a task file that says 8 mm
    folder = tmp_path / "task"
    (folder / "meshes").mkdir(parents=True)
    (folder / "meshes" / "organ.stl").write_bytes((ROOT / "tasks/meshes/organ.stl").read_bytes())
    text = (ROOT / "tasks/envelope-organ.yaml").read_text()
    assert "    margin: 2 mm\n" in text
    (folder / "organ8.yaml").write_text(text.replace("    margin: 2 mm\n", "    margin: 8 mm\n"))
    edited = plan_sweep(_retarget(envelope_plan(tmp_path, "", "f.yaml"), folder / "organ8.yaml"))
    (from_file,) = run_batch(edited, [0])
    skip = {"index", "key", "margin_mm.organ"}
    assert same_rows([{k: v for k, v in rows[1].items() if k not in skip}], [from_file])
    # the worst-run log names a task file with the run's margin, its mesh copied beside it
    log, note = rerun_with_log(plan, plan.run(1), rows[1], tmp_path / "worst")
    assert note == "" and log is not None
    written = tmp_path / "worst" / "task" / "envelope-organ.yaml"
    assert "margin: 8.0" in written.read_text() and (written.parent / "meshes" / "organ.stl").is_file()
    report = replay(log)
    assert report.identical and report.steps == 20, report.differences


def _retarget(sweep: Path, task: Path) -> Path:
    sweep.write_text(sweep.read_text().replace(f"{ROOT}/tasks/envelope-organ.yaml", str(task)))
    return sweep


@pytest.mark.parametrize(
    ("body", "expected"),
    [
        ("  - margin: organ\n    values: [-1]\n", "axes[0].values[0]: a margin is from 0 to 1e+09 mm"),
        ("  - margin: organ\n    values: [[1, 2]]\n", "axes[0].values[0]: a margin is a number of mm"),
        ("  - margin: organ\n    normal: {mean: 1, sd: 1}\n", "axes[0].normal: a margin is >= 0 (mm): give the normal"),
        ("  - margin: organ\n    uniform: {low: -1, high: 1}\n", "axes[0].uniform.low: a margin is from 0 to"),
        ("  - margin: orgn\n    values: [1]\n", "constraint 'orgn' is not in task 'envelope-organ' on robot 'plrcm'"),
    ],
)
def test_bad_envelope_margin_axes(tmp_path: Path, body: str, expected: str) -> None:
    issues = issues_of(envelope_plan(tmp_path, "axes:\n" + body))
    assert any(expected in i for i in issues), issues


def test_random_envelope_margins_and_the_meshes_travel_with_the_task(tmp_path: Path) -> None:
    from ccmc.sweep import files

    body = "seed: 1\nsamples: 3\naxes:\n  - margin: organ\n    uniform: {low: 1, high: 3}\n"
    plan = plan_sweep(envelope_plan(tmp_path, body))
    margins = [dict(plan.run(i).envelopes)["organ"] for i in range(3)]
    assert len(set(margins)) == 3 and all(1 <= m <= 3 for m in margins)
    # the task's meshes are part of it: its hash, and the copy a worker reads it from
    folder = tmp_path / "t"
    (folder / "meshes").mkdir(parents=True)
    mesh = (ROOT / "tasks/meshes/organ.stl").read_bytes()
    (folder / "meshes" / "organ.stl").write_bytes(mesh)
    task = folder / "organ.yaml"
    task.write_bytes((ROOT / "tasks/envelope-organ.yaml").read_bytes())
    shipped = files.TaskFile.read(task)
    assert [m.relative for m in shipped.meshes] == ["meshes/organ.stl"]
    assert shipped.location() == task  # the same bytes on disk: read where it is
    (folder / "meshes" / "organ.stl").write_bytes(mesh[:-50])
    assert files.TaskFile.read(task).sha256 != shipped.sha256
    files._FOLDERS.pop(shipped.sha256 + shipped.path)
    copy = shipped.location()  # another mesh there now (another machine): a private copy
    assert copy != task and (copy.parent / "meshes" / "organ.stl").read_bytes() == mesh
    assert shipped.source().file == str(copy)


def test_the_report_sums_up_every_value_of_every_axis(tmp_path: Path) -> None:
    pytest.importorskip("pyarrow", reason="sweeps write Parquet (ccmc[sweep])")
    from ccmc.sweep.report import write_report
    from ccmc.sweep.store import Store

    body = "steps: 3\nworst: 1\naxes:\n  - bound: interval gaze\n    values: [0.01, '0.05 mm']\n"
    body += "  - start: d2\n    values: [0, 10]\n  - start: d3\n    values: [-90]\n"
    plan = plan_sweep(sweep_file(tmp_path, body))
    store = Store(tmp_path / "out", plan)
    rows = run_batch(plan, range(plan.total))
    for row in rows[::-1]:
        store.add(row)
    store.flush()
    text = write_report(plan, tmp_path / "out").read_text()
    # a text column (a bound given as a number and as text) and a numeric one, 2 runs a value
    assert "## By bound.interval gaze" in text and "| 0.01 | 2 |" in text and "| 0.05 mm | 2 |" in text
    assert "## By start.d2" in text and "| 0 | 2 |" in text and "| 10 | 2 |" in text
    # the worst run: the fewest ok steps (d3 starts at its lower limit), then the largest error
    worst = min(rows, key=lambda r: (r["ok_fraction"], -r["track_final_mm"], r["index"]))
    assert f"| 1 | {worst['index']} |" in text
