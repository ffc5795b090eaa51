"""The first hour with ccmc: what a new user meets first says what it checked, answers fast, and is exact.

One test (or group) per finding of a new user's first hour: validate's counts and what it could
not check, messages that say what is wrong (a constant of the wrong kind, a joint that only
seems to merge, an unused prismatic joint, a URDF tip that would be renamed, a home at a limit
or singular), help texts, staged tasks from the command line, bench rows as they come, the
numba compile notice, the plots, and outputs the README's example leaves in the checkout.
"""

from __future__ import annotations

import io
import json
import os
import re
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import ccmc
from ccmc import jit
from ccmc.cli.app import EXIT_IO, EXIT_OK, EXIT_SPEC, EXIT_USAGE
from ccmc.cli.main import app
from ccmc.errors import SpecError
from ccmc.simulate import read_run
from ccmc.urdf import import_urdf as urdf_import

ROOT = Path(__file__).resolve().parents[1]
TASKS = ROOT / "tasks"
ROBOTS = ROOT / "robots"
runner = CliRunner()


def invoke(*args: object) -> object:
    return runner.invoke(app, [str(a) for a in args])


def write(folder: Path, name: str, text: str) -> Path:
    path = folder / name
    path.write_text(textwrap.dedent(text))
    return path


def variant(folder: Path, name: str, old: str, new: str, source: str = "translate-gaze.yaml") -> Path:
    """A copy of a shipped task with one edit (``old`` must occur once)."""
    text = (TASKS / source).read_text()
    assert text.count(old) == 1, old
    return write(folder, name, text.replace(old, new))


# -- validate: what needs no robot is checked without one -------------------------------------------

ROBOT_FREE = [
    ("bound: 0.001\n    when", "bound: 5 cm\n    when", "unit 'cm' is not allowed for an angle; use rad, deg"),
    ("dofs: [x, y]", "dofs: [x, w]", "unknown DOF 'w'; choose from x, y, z, rx, ry, rz"),
    ("weights: [H, H, H, L, L, H]", "weights: [H, H, H, L, L]", "gaze has 6 DOF, got 5 weights"),
    ("weights: [H, H, H, L, L, H]", "weights: [H, H, X, L, L, H]", "objectives[0].weights"),
    ("dofs: [x, y]", "dofs: [x, x]", "DOF 'x' is listed twice"),
    ("command: gaze ", "command: joints ", "the command frame must be a Cartesian frame, not joints"),
    ("    target: command\n", "    target: [1, 2]\n", "a constant target for gaze needs 6 numbers, got 2"),
    ("weights: L\n", "weights: L\n    target: command\n", "joint-space targets are zero or a constant"),
]


@pytest.mark.parametrize(("old", "new", "message"), ROBOT_FREE)
def test_validate_without_a_robot_checks_what_needs_none(tmp_path: Path, old: str, new: str, message: str) -> None:
    task = variant(tmp_path, "t.yaml", old, new)
    result = invoke("validate", task)
    assert result.exit_code == EXIT_SPEC, result.output
    assert message in result.stdout
    assert re.match(rf"{re.escape(str(task))}:\d+:\d+: ", result.stdout)
    assert "1 file checked (1 task), 1 with errors" in result.stdout


def test_what_needs_a_robot_is_reported_as_not_checked(tmp_path: Path) -> None:
    task = variant(tmp_path, "t.yaml", "- frame: gaze  ", "- frame: gaez  ")
    result = invoke("validate", task)
    assert result.exit_code == EXIT_OK, result.output
    assert "1 file checked (1 task), 0 with errors" in result.stdout
    assert "tasks not checked on a robot (frame and joint names" in result.stdout
    assert "give robot files too (ccmc validate robots tasks) or --robot FILE" in result.stdout


def test_a_part_of_the_robot_file_is_checked_on_a_robot(tmp_path: Path) -> None:
    """envelope-elbow names the Panda's forearm (the robot file's geometry:): no error without a
    robot, one on a robot without it; a part the task declares is checked without a robot."""
    elbow = TASKS / "envelope-elbow.yaml"
    assert invoke("validate", elbow).exit_code == EXIT_OK
    plrcm = invoke("validate", elbow, "--robot", ROBOTS / "plrcm.yaml")
    assert plrcm.exit_code == EXIT_SPEC and "no part 'forearm'" in plrcm.stdout
    own = variant(tmp_path, "own.yaml", "scene:\n", "geometry:\n  forearm: {frame: elbow, point: [0, 0, 0], "
                  "radius: -1}\nscene:\n", source="envelope-elbow.yaml")  # fmt: skip
    bad = invoke("validate", own)
    assert bad.exit_code == EXIT_SPEC and "geometry.forearm.radius: must be >= 0 mm, got -1" in bad.stdout


def test_validate_robots_tasks_never_passes_a_task_that_fails_on_every_robot(tmp_path: Path) -> None:
    tasks = tmp_path / "tasks"
    tasks.mkdir()
    for name in ("translate-gaze.yaml", "rcm-zoom-gaze.yaml"):
        shutil.copy(TASKS / name, tasks / name)
    variant(tasks, "typo.yaml", "- frame: gaze  ", "- frame: gaez  ")
    result = invoke("validate", ROBOTS, tasks)
    assert result.exit_code == EXIT_SPEC, result.output
    lines = result.stdout.splitlines()
    assert lines[0] == (
        f"{tasks / 'typo.yaml'}:8:5: objectives[0].frame: frame 'gaez' does not exist on robot 'panda-laparoscope' "
        "(did you mean 'gaze'?); frames: flange, tool, camera, gaze, elbow, port, panda-base, joints"
    )
    assert lines[1] == (
        f"{tasks / 'typo.yaml'}: does not compile on any of the 6 robot files given (panda-laparoscope, "
        "passive-wrist, plrcm-0deg, plrcm-distal, plrcm-urdf, plrcm); above: its problems on robot "
        "'panda-laparoscope' (the fewest)"
    )
    assert lines[2] == "9 files checked (6 robots, 3 tasks), 1 with errors"
    assert lines[3].endswith("2 of 3 do (--verbose: on which robots each does not)")
    # translate-gaze does not compile on the robot with passive joints: not an error, but said
    verbose = invoke("validate", "--verbose", ROBOTS, tasks)
    assert verbose.stdout.splitlines()[-1].endswith("2 of 3 do; 1 task-robot pair does not compile (the notes above)")
    (note,) = [x for x in verbose.stdout.splitlines() if x.startswith("note: ")]
    assert note.startswith(f"note: {tasks / 'translate-gaze.yaml'}:") and "compile on robot 'passive-wrist'" in note


def test_every_robot_given_with_robot_must_pass(tmp_path: Path) -> None:
    task = TASKS / "translate-gaze.yaml"
    good = invoke("validate", task, "--robot", ROBOTS / "plrcm.yaml", "--robot", ROBOTS / "plrcm-distal.yaml")
    assert good.exit_code == EXIT_OK, good.output
    assert "tasks checked on 'plrcm', 'plrcm-distal' (--robot: each task must compile on each): 1 of 1 do" in (
        good.stdout
    )
    bad = invoke("validate", task, "--robot", ROBOTS / "plrcm.yaml", "--robot", ROBOTS / "passive-wrist.yaml")
    assert bad.exit_code == EXIT_SPEC
    assert "robot 'passive-wrist' has passive joints (theta6, theta7) that only a fulcrum determines" in bad.stdout
    d1 = write(tmp_path, "d1.yaml", "command: gaze\nobjectives: [{frame: gaze, weights: H}]\n"
               "constraints: [{kind: joint-limits, joints: [d1]}]\n")  # fmt: skip
    panda = invoke("validate", d1, "--robot", ROBOTS / "plrcm.yaml", "--robot", ROBOTS / "panda-laparoscope.yaml")
    assert panda.exit_code == EXIT_SPEC
    (line,) = [x for x in panda.stdout.splitlines() if "unknown joint" in x]
    assert line.startswith(f"{d1}:3:36: constraints[0].joints: unknown joint 'd1'") and line.endswith(
        "(on robot 'panda-laparoscope')"
    )


def test_the_shipped_files_and_the_counts() -> None:
    result = invoke("validate", ROBOTS, TASKS)
    assert result.exit_code == EXIT_OK, result.output
    assert result.stderr == ""  # findings and summary: one stream, stdout
    assert result.stdout.splitlines() == [
        "24 files checked (6 robots, 18 tasks), 0 with errors",
        "tasks checked on the 6 valid robot files given (each task must compile on one of them): 18 of 18 do "
        "(--verbose: on which robots each does not)",
    ]


def test_missing_paths_are_not_counted_as_checked(tmp_path: Path) -> None:
    result = invoke("validate", tmp_path / "gone.yaml", TASKS / "zoom-gaze.yaml")
    assert result.exit_code == EXIT_SPEC
    assert result.stdout.splitlines()[:2] == [
        f"{tmp_path / 'gone.yaml'}: file not found",
        "1 file checked (1 task), 0 with errors; 1 path could not be read",
    ]
    no_robot = invoke("validate", TASKS / "zoom-gaze.yaml", "--robot", tmp_path / "gone.yaml")
    assert no_robot.exit_code == EXIT_SPEC
    assert no_robot.stdout.splitlines() == [
        f"{tmp_path / 'gone.yaml'}: file not found",
        "1 file checked (1 task), 0 with errors",
        "--robot: not every file given is a valid robot (above); tasks are checked on the valid ones",
        "tasks not checked on a robot: no --robot file given is a valid robot",
    ]


def test_json_and_github_formats(tmp_path: Path) -> None:
    task = variant(tmp_path, "t, 100%.yaml", "dofs: [x, y]", "dofs: [x, w]")
    out = invoke("validate", "--format", "json", task, ROBOTS / "plrcm.yaml")
    assert out.exit_code == EXIT_SPEC
    data = json.loads(out.stdout)
    assert data["ok"] is False and data["errors"] == 1 and data["checked"] == 2 and data["robots"] == ["plrcm"]
    (issue,) = data["files"][0]["issues"]
    assert issue["line"] == 17 and issue["column"] == 5 and issue["field"] == "constraints[0].dofs"
    gh = invoke("validate", "--format", "github", task)
    first = gh.stdout.splitlines()[0]
    name = str(task).replace("%", "%25").replace(",", "%2C").replace(":", "%3A")
    assert first == (
        f"::error file={name},line=17,col=5,title=constraints[0].dofs::constraints[0].dofs: unknown DOF 'w'; "
        "choose from x, y, z, rx, ry, rz"
    )
    assert invoke("validate", "--format", "xml", task).exit_code == EXIT_USAGE


def test_checks_on_a_robot_agree_with_the_compiler() -> None:
    """validate's robot checks (no cvxpy) refuse exactly what compile_task refuses, with the same lines."""
    from ccmc.compiler import compile_task
    from ccmc.validate import check_on_robot

    robots = [ccmc.load_robot(p) for p in sorted(ROBOTS.glob("*.yaml"))]
    for path in sorted(TASKS.glob("*.yaml")):
        task = ccmc.load_task(path)
        for robot in robots:
            try:
                compile_task(robot, task)
                expected: list[str] = []
            except SpecError as exc:
                expected = [str(i) for i in exc.issues]
            assert [str(i) for i in check_on_robot(robot, task)] == expected, (path.name, robot.name)


# -- robot files --------------------------------------------------------------------------------------


def test_a_constant_of_the_wrong_kind_says_so(tmp_path: Path) -> None:
    text = (ROBOTS / "plrcm.yaml").read_text().replace("gaze_distance: 30 mm", "gaze_distance: 30 deg")
    path = write(tmp_path, "r.yaml", text)
    with pytest.raises(SpecError) as info:
        ccmc.load_robot(path)
    (issue,) = info.value.issues
    assert issue.field == "frames.gaze.offset[0].tz"
    assert issue.message == (
        "constant 'gaze_distance' is an angle ('30 deg'), used here as a length (tz translates); "
        "give it as a length such as '30 mm', or use it in rx, ry or rz"
    )


def test_extend_merges_a_joint_field_by_field(tmp_path: Path) -> None:
    shutil.copy(ROBOTS / "plrcm.yaml", tmp_path / "plrcm.yaml")
    write(tmp_path, "homed.yaml", "extend: plrcm.yaml\njoints:\n  d1: {home: 5}\n  theta8: {upper: 1 deg}\n")
    robot = ccmc.load_robot(tmp_path / "homed.yaml")
    base = ccmc.load_robot(ROBOTS / "plrcm.yaml")
    assert robot.home[0] == 5.0 and robot.lower[0] == -100.0 and robot.upper[0] == 100.0
    assert robot.upper[7] == pytest.approx(np.pi / 180) and robot.lower[7] == base.lower[7]
    write(tmp_path, "far.yaml", "extend: plrcm.yaml\njoints:\n  d1: {home: 500}\n")
    with pytest.raises(SpecError) as info:
        ccmc.load_robot(tmp_path / "far.yaml")
    (issue,) = info.value.issues  # the child's value, at its place in the child file
    assert (Path(issue.file).name, issue.line, issue.field) == ("far.yaml", 3, "joints.d1.home")
    write(tmp_path, "frame.yaml", "extend: plrcm.yaml\nframes:\n  gaze: {description: the gaze}\n")
    assert np.allclose(ccmc.load_robot(tmp_path / "frame.yaml").fk(base.home, "gaze"), base.fk(base.home, "gaze"))


@pytest.mark.parametrize(
    ("limits", "hint"),
    [
        ("{lower: -100 mm, upper: 100 mm}", "its limits are lengths: add e.g. {tz: d9} (prismatic)"),
        ("{lower: -100, upper: 100}", "its limits are lengths: add e.g. {tz: d9} (prismatic)"),
        ("{lower: -30 deg, upper: pi/4}", "its limits are angles: add e.g. {rz: d9} (revolute)"),
        ("{lower: -1, upper: 1}", "add e.g. {tz: d9} (prismatic, limits in mm) or {rz: d9} (revolute, limits in rad)"),
    ],
)
def test_an_unused_joint_is_told_the_kind_its_limits_say(tmp_path: Path, limits: str, hint: str) -> None:
    path = write(tmp_path, "r.yaml", f"joints:\n  t1: {{lower: -1, upper: 1}}\n  d9: {limits}\nchain:\n  - rz: t1\n")
    with pytest.raises(SpecError) as info:
        ccmc.load_robot(path)
    messages = [i.message for i in info.value.issues]
    assert f"joint 'd9' is not used in the chain; {hint} or remove it" in messages


# -- URDF import ----------------------------------------------------------------------------------------

UR5 = """<?xml version="1.0"?>
<robot name="ur5">
  <link name="base_link"/><link name="shoulder"/><link name="upper_arm"/><link name="forearm"/>
  <link name="wrist_1"/><link name="wrist_2"/><link name="wrist_3"/><link name="ee_link"/>
  <joint name="pan" type="revolute"><parent link="base_link"/><child link="shoulder"/>
    <origin xyz="0 0 0.089159"/><axis xyz="0 0 1"/><limit lower="-6.28" upper="6.28"/></joint>
  <joint name="lift" type="revolute"><parent link="shoulder"/><child link="upper_arm"/>
    <origin xyz="0 0.13585 0" rpy="0 1.570796 0"/><axis xyz="0 1 0"/><limit lower="-6.28" upper="6.28"/></joint>
  <joint name="elbow" type="revolute"><parent link="upper_arm"/><child link="forearm"/>
    <origin xyz="0 -0.1197 0.425"/><axis xyz="0 1 0"/><limit lower="-3.14" upper="3.14"/></joint>
  <joint name="w1" type="revolute"><parent link="forearm"/><child link="wrist_1"/>
    <origin xyz="0 0 0.39225" rpy="0 1.570796 0"/><axis xyz="0 1 0"/><limit lower="-6.28" upper="6.28"/></joint>
  <joint name="w2" type="revolute"><parent link="wrist_1"/><child link="wrist_2"/>
    <origin xyz="0 0.093 0"/><axis xyz="0 0 1"/><limit lower="-6.28" upper="6.28"/></joint>
  <joint name="w3" type="revolute"><parent link="wrist_2"/><child link="wrist_3"/>
    <origin xyz="0 0 0.09465"/><axis xyz="0 1 0"/><limit lower="-6.28" upper="6.28"/></joint>
  <joint name="ee" type="fixed"><parent link="wrist_3"/><child link="ee_link"/><origin xyz="0 0.0823 0"/></joint>
</robot>
"""
ELBOW = """<?xml version="1.0"?>
<robot name="arm">
  <link name="base"/><link name="upper"/><link name="lower"/><link name="tip"/>
  <joint name="shoulder" type="revolute"><parent link="base"/><child link="upper"/>
    <axis xyz="0 0 1"/><limit lower="-2" upper="2"/></joint>
  <joint name="elbow" type="revolute"><parent link="upper"/><child link="lower"/>
    <origin xyz="0.3 0 0"/><axis xyz="0 0 1"/><limit lower="-3.0718" upper="-0.0698"/></joint>
  <joint name="hand" type="fixed"><parent link="lower"/><child link="tip"/><origin xyz="0.3 0 0"/></joint>
</robot>
"""


def test_import_urdf_reports_the_home_and_warns_when_it_is_singular(tmp_path: Path) -> None:
    urdf = write(tmp_path, "ur5.urdf", UR5)
    result = invoke("import-urdf", urdf, "--tip", "ee_link", "--out", tmp_path / "ur5.yaml")
    assert result.exit_code == EXIT_OK, result.output
    lines = result.stderr.splitlines()
    assert lines[0] == "home: pan = 0 rad, lift = 0 rad, elbow = 0 rad, w1 = 0 rad, w2 = 0 rad, w3 = 0 rad"
    assert lines[1].startswith(
        "warning: the home is a singular configuration: the Jacobian of frame 'ee_link' has smallest singular value"
    )
    bent = invoke("import-urdf", urdf, "--tip", "ee_link", "--out", tmp_path / "ur5.yaml", "--home", "0,-1,1,-1,1,0")
    assert bent.exit_code == EXIT_OK and "warning" not in bent.stderr
    assert list(ccmc.load_robot(tmp_path / "ur5.yaml").home) == [0, -1, 1, -1, 1, 0]
    short = invoke("import-urdf", urdf, "--tip", "ee_link", "--home", "0,1")
    assert short.exit_code == EXIT_SPEC
    assert "--home: needs 6 values, one per joint (pan, lift, elbow, w1, w2, w3), got 2" in short.stderr


def test_import_urdf_warns_about_a_home_at_a_limit_and_takes_mid(tmp_path: Path) -> None:
    urdf = write(tmp_path, "arm.urdf", ELBOW)
    result = invoke("import-urdf", urdf, "--tip", "tip")
    assert result.exit_code == EXIT_OK
    assert '"elbow": {lower: -3.0718, upper: -0.0698, home: -0.0698}  # home: the limit nearest 0' in result.stdout
    assert "warning: the home of joint 'elbow' (-0.0698 rad) is at its upper limit [-3.0718, -0.0698]" in (
        result.stderr
    )
    mid = urdf_import(urdf, None, "tip", home="mid")
    assert mid.robot.home[1] == pytest.approx(-1.5708) and mid.warnings == ()
    outside = invoke("import-urdf", urdf, "--tip", "tip", "--home", "0,0")
    assert outside.exit_code == EXIT_SPEC and "--home: elbow = 0 is outside its limits [-3.0718, -0.0698]" in (
        outside.stderr
    )


def test_import_urdf_refuses_to_rename_the_tip_frame_silently(tmp_path: Path) -> None:
    urdf = write(tmp_path, "arm.urdf", ELBOW)
    clash = invoke("import-urdf", urdf, "--tip", "tip", "--frame", "tip=upper")
    assert clash.exit_code == EXIT_SPEC
    assert "'tip' is the name of the tip's frame" in clash.stderr and "--frame NAME=tip" in clash.stderr
    renamed = write(tmp_path, "odd.urdf", ELBOW.replace('"tip"', '"tip link"'))
    result = urdf_import(renamed, None, "tip link")
    assert list(result.frames) == ["tip_link"]
    assert result.notes == ("the tip link 'tip link' is frame 'tip_link' ('tip link' is not a ccmc name; "
                            "--frame NAME='tip link' names it)",)  # fmt: skip


# -- the command line ---------------------------------------------------------------------------------


def _commands() -> list[str]:
    import typer.main

    return sorted(typer.main.get_command(app).commands)  # type: ignore[attr-defined]


@pytest.mark.parametrize("command", ["", *_commands()])
def test_every_help_reads_like_a_well_kept_cli(command: str) -> None:
    result = invoke(*([command] if command else []), "--help")
    assert result.exit_code == EXIT_OK
    text = result.stdout
    usage = text.splitlines()[0]
    assert usage.startswith(f"Usage: ccmc {command + ' ' if command else ''}[OPTIONS]")
    assert "{" not in usage and "<" not in usage, usage
    for bad in ("<str>", "<bool>", "<int>", "<float>", "<path>", "list[", "<list"):
        assert bad not in text, (command, bad, text)
    options = text.split("\nOptions:\n", 1)[1].split("\n\n", 1)[0]
    for name, metavar in re.findall(r"^  (?:-\w, )?(--[\w-]+) ?(\S*)", options, re.MULTILINE):
        meaningful = metavar.isupper() or any(c in metavar for c in "|=,/")  # FILE, a|b, NAME=LINK, --x / --no-x
        assert metavar == "" or meaningful, (command, name, metavar)


@pytest.mark.parametrize(
    ("command", "line"),
    [
        ("simulate", "--mode incremental|closed-loop"),
        ("simulate", "--controller ccmc|pinv"),
        ("simulate", "--backend cvxpy|clarabel|daqp"),
        ("simulate", "--command X,Y,Z,RX,RY,RZ"),
        ("reproduce", "--backend cvxpy|clarabel|daqp"),
        ("bench", "--backend cvxpy|clarabel|daqp|all"),
        ("replay", "--backend cvxpy|clarabel|daqp"),
        ("teleop", "--backend cvxpy|clarabel|daqp"),
        ("validate", "--format text|json|github"),
        ("import-urdf", "--home zero|mid|Q1,...,QN"),
        ("fk", "--q Q1,...,QN"),
    ],
)
def test_help_lists_the_choices(command: str, line: str) -> None:
    assert re.search(rf"^\s+{re.escape(line)}\s", invoke(command, "--help").stdout, re.MULTILINE)


def test_the_help_choices_are_the_library_s() -> None:
    from ccmc.backends import BACKENDS, DEFAULT_BACKEND
    from ccmc.cli.app import BACKEND_CHOICES, CONTROLLER_CHOICES, DEFAULT_BACKEND_CHOICE, MODE_CHOICES
    from ccmc.simulate import CONTROLLERS, MODES

    assert tuple(BACKENDS) == BACKEND_CHOICES and DEFAULT_BACKEND_CHOICE == DEFAULT_BACKEND
    assert (MODE_CHOICES, CONTROLLER_CHOICES) == (MODES, CONTROLLERS)


def test_command_line_values_say_what_is_expected(tmp_path: Path) -> None:
    base = ["simulate", TASKS / "translate-gaze.yaml", "--robot", ROBOTS / "plrcm.yaml", "--out", tmp_path / "r.csv"]
    bad = invoke(*base, "--command", "1,0,0,0,0,x")
    assert bad.exit_code == EXIT_USAGE
    assert bad.stderr.strip() == (
        "error: --command: rz is 'x', not a number; give 6 comma-separated numbers x,y,z,rx,ry,rz (mm, rad), "
        "e.g. 1,0,0,0,0,0"
    )
    mode = invoke(*base, "--mode", "closedloop")
    assert mode.stderr.strip() == (
        "error: --mode 'closedloop' does not exist (did you mean 'closed-loop'?); choices: incremental, closed-loop"
    )
    assert not (tmp_path / "r.csv").exists()


@pytest.mark.parametrize(
    ("args", "code"),
    [
        (["replay", "nope.jsonl"], EXIT_SPEC),
        (["replay", "nope.jsonl", "--tol", "-1"], EXIT_USAGE),
        (["teleop", "nope.yaml", "--robot", ROBOTS / "plrcm.yaml"], EXIT_SPEC),
        (["teleop", TASKS / "translate-gaze.yaml", "--robot", ROBOTS / "plrcm.yaml", "--rate", "-1"], EXIT_USAGE),
        (["import-urdf", "nope.urdf", "--tip", "x"], EXIT_SPEC),
        (["import-urdf", ROBOTS / "urdf" / "plrcm.urdf"], EXIT_USAGE),
        (["import-urdf", ROBOTS / "urdf" / "plrcm.urdf", "--tip", "gaze", "--out", "."], EXIT_IO),
        (["validate", "--format", "yaml", TASKS], EXIT_USAGE),
    ],
)
def test_the_other_commands_use_the_exit_code_table(args: list[object], code: int, tmp_path: Path,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:  # fmt: skip
    """docs/cli.md's table for the commands tests/test_cli_errors.py does not run (one line, the code)."""
    monkeypatch.chdir(tmp_path)
    result = invoke(*args)
    assert result.exit_code == code, result.output
    assert len(result.stderr.splitlines()) == 1 and "Traceback" not in result.stderr


def test_a_staged_task_runs_from_simulate(tmp_path: Path) -> None:
    out = tmp_path / "staged.csv"
    result = invoke("simulate", TASKS / "aim-laser-staged.yaml", "--robot", ROBOTS / "plrcm.yaml", "--out", out)
    assert result.exit_code == EXIT_OK, result.output
    assert "stages: approach (steps 1-8), align (steps 9-26); finished" in result.stdout
    meta = json.loads(out.with_suffix(".json").read_text())
    assert meta["steps"] == 26 and meta["finished"] is True
    assert [s["name"] for s in meta["stages"]] == ["approach", "align"]
    run = read_run(out)
    goal = np.array([15.0, -100.0, -150.0])  # the stages' goal: the gaze centre within 0.01 mm of it at the end
    robot = ccmc.load_robot(ROBOTS / "plrcm.yaml")
    assert np.linalg.norm(robot.fk(run.q[-1], "gaze")[:3, 3] - goal) < 0.01
    for option, value, message in [
        ("--mode", "closed-loop", "its goal stages steer by the measured pose already"),
        ("--controller", "pinv", "its stages need the ccmc controller"),
        ("--log", str(tmp_path / "s.jsonl"), "a step log records one controller"),
    ]:
        refused = invoke("simulate", TASKS / "aim-laser-staged.yaml", "--robot", ROBOTS / "plrcm.yaml",
                         "--out", out, option, value)  # fmt: skip
        assert refused.exit_code == EXIT_USAGE and message in refused.stderr


def test_readme_simulate_outputs_are_ignored_by_git() -> None:
    readme = (ROOT / "README.md").read_text()
    (line,) = [x for x in readme.splitlines() if x.startswith("ccmc simulate tasks/")]
    written = re.findall(r"--(?:out|plot|log) (\S+)", line)
    assert written, line
    out = written[0]
    paths = [*written, str(Path(out).with_suffix(".json"))]
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("needs git and a git checkout to ask which paths are ignored")
    check = subprocess.run(["git", "check-ignore", *paths], cwd=ROOT, capture_output=True, text=True, check=False)
    assert sorted(check.stdout.split()) == sorted(paths), check.stdout


# -- bench: rows as they come ----------------------------------------------------------------------------


def test_bench_prints_each_row_as_it_is_measured_and_a_missing_backend_once(monkeypatch: pytest.MonkeyPatch) -> None:
    from ccmc import bench

    events: list[tuple[str, str]] = []

    def fake_cell(robot: object, task: object, backend: str, *args: object) -> bench.BenchCell:
        events.append(("start", backend))
        name, robot_name = task.name, robot.name  # type: ignore[attr-defined]
        if backend == "daqp":
            return bench.BenchCell(name, robot_name, 5, backend, error="backend 'daqp' needs the daqp package; pip")
        return bench.BenchCell(name, robot_name, 5, backend, steps=10, median=1e-3 if backend == "cvxpy" else 1e-4)

    monkeypatch.setattr(bench, "bench_cell", fake_cell)
    monkeypatch.setattr("typer.echo", lambda line="", **_: events.append(("print", str(line))))
    result = runner.invoke(app, ["bench", "--steps", "10"])
    assert result.exit_code == EXIT_OK, result.output
    starts = [k for k, (kind, _) in enumerate(events) if kind == "start"]
    assert len(starts) == 24  # 4 tasks x 2 robots x 3 backends, the reference first
    for k, nxt in zip(starts, [*starts[1:], len(events)], strict=True):
        backend = events[k][1]
        rows = [line for kind, line in events[k + 1 : nxt] if kind == "print" and "  5  " in line]
        first_daqp = backend == "daqp" and k == starts[2]
        assert len(rows) == (1 if backend != "daqp" or first_daqp else 0), (k, events[k:nxt])  # before the next cell
    printed = [line for kind, line in events if kind == "print"]
    rows = [line for line in printed if "not run" in line]
    assert len(rows) == 2  # the row, then the footer
    assert rows[0].endswith("not run: backend 'daqp' needs the daqp package; pip")
    assert printed[-1] == "daqp: not run on 7 cells more for the same reason (backend 'daqp' needs the daqp package)"
    assert sum(" 10.0x" in line for line in printed) == 8


# -- numba: compile notice ----------------------------------------------------------------------------


class _Clock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_the_compile_report_says_once_that_it_compiles_and_how_long() -> None:
    from ccmc.jit import CompileReport

    clock, out = _Clock(), _Terminal()
    report = CompileReport(out, clock)  # type: ignore[arg-type]
    report.started("load")
    clock.now = 7.0
    report.progress()
    report.finished()
    report.started("post")
    clock.now = 18.5
    report.finished()
    report.end_burst()
    report.started("active_set")  # a later burst: no second announcement
    clock.now = 21.0
    report.finished()
    report.end_burst()
    lines = out.getvalue().replace("\r\x1b[2K", "\n").split("\n")
    assert lines[0].startswith("ccmc: compiling the numba loops for this machine, once (about 20 s")
    assert lines[1] == "\rccmc: compiling...    7 s, 0 loops done"
    assert lines[2] == "ccmc: compiled 2 loops in 18.5 s (cached for the next runs)"
    assert lines[3] == "ccmc: compiled 1 loop in 2.5 s (cached for the next runs)"
    assert sum("compiling the numba loops" in line for line in lines) == 1


@pytest.mark.slow
@pytest.mark.skipif(not jit.AVAILABLE, reason="the compile notice is about numba's loops (ccmc[fast])")
def test_a_real_compile_is_announced_and_a_cache_load_is_not(tmp_path: Path) -> None:
    """Slow (~20 s): the numba loops compile from an empty cache in a real `ccmc simulate`."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    argv = [sys.executable, "-m", "ccmc.cli.main", "simulate", str(TASKS / "translate-gaze.yaml"), "--robot",
            str(ROBOTS / "plrcm.yaml"), "--out", str(tmp_path / "r.csv"), "--steps", "2", "-q"]  # fmt: skip
    first = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=600, check=False)
    assert first.returncode == 0, first.stderr
    lines = first.stderr.splitlines()
    assert len(lines) == 2, first.stderr
    assert lines[0].startswith("ccmc: compiling the numba loops for this machine, once")
    assert re.fullmatch(r"ccmc: compiled \d+ loops in \d+\.\d s \(cached for the next runs\)", lines[1])
    again = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=600, check=False)
    assert again.returncode == 0 and again.stderr == ""


# -- start-up: no heavy import for a quick command ------------------------------------------------------


HEAVY = ("cvxpy", "scipy", "numba", "trimesh", "coal")
MESH_TASKS = ("envelope-organ.yaml", "envelope-cavity.yaml")
"""The shipped tasks with a mesh region: checking them reads and checks the mesh file."""


def _heavy_imports(*args: str, command: bool = True) -> set[str]:
    """Which of cvxpy, scipy, numba, trimesh and coal a ``ccmc`` command imports (a fresh
    interpreter; ``command=False``: ``args`` is Python code to run instead)."""
    run = (
        f"import sys, runpy; sys.argv = ['ccmc', *{list(args)!r}]\n"
        "try:\n    runpy.run_module('ccmc.cli.main', run_name='__main__')\nexcept SystemExit:\n    pass\n"
        if command
        else "\n".join(args) + "\n"
    )
    probe = run + f"print(sorted(m for m in {HEAVY!r} if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", probe], cwd=ROOT, capture_output=True, text=True, check=False)
    assert out.returncode == 0, out.stderr
    return set(json.loads(out.stdout.strip().splitlines()[-1].replace("'", '"')))


def test_help_and_validate_import_no_solver_and_no_numba() -> None:
    assert _heavy_imports("import sys, ccmc", command=False) == set()
    assert _heavy_imports("--help") == set()
    assert _heavy_imports("simulate", "--help") == set()
    assert _heavy_imports("schema") == set()
    no_mesh = [str(p) for p in sorted(TASKS.glob("*.yaml")) if p.name not in MESH_TASKS]
    assert _heavy_imports("validate", "robots", *no_mesh) == set()


def test_coal_is_imported_only_when_a_controller_has_a_mesh_region() -> None:
    code = "import sys, ccmc; ccmc.load_task('tasks/envelope-organ.yaml')"
    assert _heavy_imports(code, command=False) == set()  # the spec names the file; nothing reads it
    code = "import sys, ccmc; ccmc.compile_task(ccmc.load_robot('robots/panda-laparoscope.yaml'), " \
           "ccmc.load_task('tasks/envelope-elbow.yaml'))"  # fmt: skip
    assert _heavy_imports(code, command=False) == {"cvxpy", "scipy"}  # a box region: no mesh
    # validate reads and checks a mesh region's file (ccmc's own reader): nothing heavy at all
    pytest.importorskip("coal", reason="mesh regions need ccmc[mesh] (coal)")
    assert _heavy_imports("validate", "robots", "tasks/envelope-organ.yaml") == set()
    assert _heavy_imports("validate", "robots", *(f"tasks/{name}" for name in MESH_TASKS)) == set()
    # a controller on it builds coal's hierarchy when it is compiled: coal, and no trimesh
    code = "import sys, ccmc; ccmc.compile_task(ccmc.load_robot('robots/plrcm.yaml'), " \
           "ccmc.load_task('tasks/envelope-organ.yaml'))"  # fmt: skip
    assert _heavy_imports(code, command=False) == {"cvxpy", "scipy", "coal"}


def test_the_lazy_namespace_keeps_the_public_api() -> None:
    names = set(ccmc.__all__)
    assert names <= set(dir(ccmc))
    for name in names:
        assert getattr(ccmc, name) is not None
    from ccmc.controller import Controller

    assert ccmc.Controller is Controller
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        ccmc.nope  # noqa: B018


# -- hostile numbers: never a numpy RuntimeWarning --------------------------------------------------


@pytest.mark.filterwarnings("error::RuntimeWarning")
def test_hostile_numbers_reach_the_user_as_errors_never_as_warnings(tmp_path: Path) -> None:
    """A sample of the hostile campaign with every RuntimeWarning an error: files, q, commands, setters."""
    from ccmc.simulate import simulate, simulate_stages
    from ccmc.validate import validate_paths

    plrcm = ROBOTS / "plrcm.yaml"
    far = write(tmp_path, "far.yaml", plrcm.read_text().replace("camera_offset: -165.464 mm", "camera_offset: 1e300"))
    with pytest.raises(SpecError, match=r"a translation of 1e\+300 mm is beyond ±1e\+09 mm"):
        ccmc.load_robot(far)
    for old, new in [
        ("command: [1, 0, 0, 0, 0, 0]", "command: [1e154, 0, 0, 0, 0, 1e300]"),
        ("    target: command\n", "    target: [1e300, 0, 0, 0, 0, -1e300]\n"),
        ("bound: 0.001\n    when", "bound: 1e300\n    when"),
    ]:
        validate_paths([variant(tmp_path, "t.yaml", old, new), plrcm])
    staged = (TASKS / "aim-laser-staged.yaml").read_text().replace("[15, -100, -150]", "[1e300, -100, -150]")
    with pytest.raises(SpecError, match="position entries must be within"):
        ccmc.load_task(write(tmp_path, "s.yaml", staged))
    robot, task = ccmc.load_robot(plrcm), ccmc.load_task(TASKS / "translate-gaze.yaml")
    with pytest.raises(ccmc.InputError, match="within ±1e"):
        simulate(robot, task, steps=2, command=[1e300, 0, 0, 0, 0, 1e300])
    simulate_stages(robot, ccmc.load_task(TASKS / "aim-laser-staged.yaml"), steps=2)
    for backend in ("clarabel", "cvxpy"):
        controller = ccmc.Controller(robot, task, backend=backend)
        for v in (1e308, -1e300, 1e154, 5e-324):
            for j in (0, 3, 7):
                q = robot.home.copy()
                q[j] = v
                controller.step(q, [1.0, 0, 0, 0, 0, 0])
                controller.step(robot.home, np.where(np.arange(6) == j % 6, v, 0.0))
            with pytest.raises(ccmc.InputError):
                controller.set_weights("gaze", v if v > 1 else -v)
    for v in (1e300, 1e154):
        q = robot.home.copy()
        q[0] = v
        with pytest.raises(ccmc.InputError):
            robot.fk(q, "gaze")
    simulate(robot, task, steps=2, controller="pinv")


ENVELOPE_HOSTILE = [
    ("elbow", "center: [150, 250, 50]", "center: [1e300, 250, 50]", "center: coordinates are at most 1e+09 mm"),
    ("elbow", "size: [300, 200, 300]", "size: [1e300, 200, 300]", "size[0]: must be a number in (0, 1e+09] (mm), got 1e+300"),
    ("cavity", "radius: 5 mm", "radius: 1e300", "radius: must be a number in [0, 1e+09] (mm)"),
    ("cavity", "[0, 0, -350]", "[0, 0, -1e300]", "each point of segment: coordinates are at most 1e+09 mm"),
    ("elbow", "pose: []", "pose: [{tx: 1e300}]", "pose[0].tx: a translation is at most 1e+09 mm in magnitude, got 1e+300"),
]


@pytest.mark.filterwarnings("error::RuntimeWarning")
@pytest.mark.parametrize(("task", "old", "new", "message"), ENVELOPE_HOSTILE)
def test_hostile_envelope_numbers_are_located_errors(tmp_path: Path, task: str, old: str, new: str,
                                                     message: str) -> None:  # fmt: skip
    """A region, part or scene pose beyond ccmc.limits.MAX_VALUE is a located error, in validate
    (without a robot) and when the task is compiled; never an overflow."""
    from ccmc.compiler import compile_task
    from ccmc.validate import validate_paths

    shutil.copytree(TASKS / "meshes", tmp_path / "meshes")
    path = variant(tmp_path, "e.yaml", old, new, source=f"envelope-{task}.yaml")
    found = [i for i in validate_paths([path]).issues if message in f"{i.field}: {i.message}"]
    assert found and found[0].line > 0, [str(i) for i in validate_paths([path]).issues]
    with pytest.raises(SpecError) as caught:
        compile_task(ccmc.load_robot(ROBOTS / "panda-laparoscope.yaml"), ccmc.load_task(path))
    assert any(message in f"{i.field}: {i.message}" for i in caught.value.issues), caught.value.issues
    assert not any("no scene frame" in i.message for i in caught.value.issues)


# -- plots -----------------------------------------------------------------------------------------------


def test_plots_have_whole_steps_the_desired_line_on_top_and_say_their_axes(monkeypatch: pytest.MonkeyPatch) -> None:
    pytest.importorskip("matplotlib", reason="plots need matplotlib (pip install 'ccmc[plot]')")
    from ccmc import plots
    from ccmc.simulate import simulate

    figures: list[object] = []
    monkeypatch.setattr(plots, "_save", lambda fig, path, outputs=None: figures.append(fig))
    robot = ccmc.load_robot(ROBOTS / "plrcm.yaml")
    run = simulate(robot, ccmc.load_task(TASKS / "translate-gaze.yaml"), steps=20)
    plots.plot_run(run, "run.png")
    plots.plot_fig3([("translate-gaze", run, run)], "fig3.png")
    for fig in figures:
        assert "from its start pose, in the axes of that start pose" in fig.get_suptitle()  # type: ignore[attr-defined]
        for ax in fig.axes:  # type: ignore[attr-defined]
            fig.canvas.draw()  # type: ignore[attr-defined]
            ticks = [t for t in ax.get_xticks() if 1 <= t <= 20]
            assert ticks and all(float(t).is_integer() for t in ticks), ticks
            lines = {str(line.get_label()): line for line in ax.get_lines()}
            desired = [line for label, line in lines.items() if label.startswith("desired")]
            others = [line for label, line in lines.items() if not label.startswith(("desired", "_"))]
            assert desired and others
            assert min(d.get_zorder() for d in desired) > max(o.get_zorder() for o in others)
            assert min(d.get_linewidth() for d in desired) > max(o.get_linewidth() for o in others)
