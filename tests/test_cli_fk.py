"""``ccmc fk``: pose table, --json with poses and Jacobians, clear errors (ccmc/cli/fk.py)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from ccmc import Robot
from ccmc.cli.app import EXIT_SPEC, EXIT_USAGE
from ccmc.cli.main import app

runner = CliRunner()
HOME = "0,0,0,0,0,0,0,0"


def run(*args: str) -> tuple[int, str, str]:
    result = runner.invoke(app, list(args))
    return result.exit_code, result.stdout, result.stderr


def test_table_of_all_frames_at_home(robots_dir: Path) -> None:
    code, out, err = run("fk", str(robots_dir / "plrcm.yaml"), "--q", HOME)
    assert code == 0, err
    lines = out.splitlines()
    assert [line for line in lines if line.endswith("(pose in base coordinates, mm)")] == [
        "tool:  (pose in base coordinates, mm)",
        "camera:  (pose in base coordinates, mm)",
        "gaze:  (pose in base coordinates, mm)",
    ]
    gaze = lines[lines.index("gaze:  (pose in base coordinates, mm)") + 1 :][:4]
    assert gaze == [
        "     -1.000000      0.000000      0.000000      0.000000",
        "      0.000000     -0.484810      0.874620   -111.458851",
        "      0.000000      0.874620      0.484810   -156.374619",
        "      0.000000      0.000000      0.000000      1.000000",
    ]
    assert "-0.000000" not in out


def test_one_frame(robots_dir: Path, plrcm: Robot) -> None:
    q = "10,-20,5,0.3,-0.2,15,1.0,-2.0"
    code, out, _ = run("fk", str(robots_dir / "plrcm.yaml"), "--q", q, "--frame", "camera")
    assert code == 0
    lines = out.splitlines()
    assert lines[0] == "camera:  (pose in base coordinates, mm)" and len(lines) == 5
    table = np.array([[float(v) for v in line.split()] for line in lines[1:]])
    np.testing.assert_allclose(table, plrcm.fk([float(v) for v in q.split(",")], "camera"), atol=5e-7)


def test_json_has_poses_and_jacobians(robots_dir: Path, plrcm: Robot) -> None:
    q = [10.0, -20.0, 5.0, 0.3, -0.2, 15.0, 1.0, -2.0]
    code, out, _ = run("fk", str(robots_dir / "plrcm.yaml"), "--q", ",".join(map(str, q)), "--json")
    assert code == 0
    data = json.loads(out)
    assert data["robot"] == "plrcm"
    assert data["joints"] == dict(zip(plrcm.joint_names, q, strict=True))
    assert list(data["frames"]) == ["tool", "camera", "gaze"]
    for frame, entry in data["frames"].items():
        T, J = plrcm.fk_jacobian(q, frame)
        assert np.array_equal(np.array(entry["pose"]), T)
        assert np.array_equal(np.array(entry["jacobian"]), J)
        assert np.array(entry["jacobian"]).shape == (6, 8)


def test_json_for_one_frame_of_the_distal_robot(robots_dir: Path) -> None:
    code, out, _ = run("fk", str(robots_dir / "plrcm-distal.yaml"), "--q", HOME, "--frame", "gaze", "--json")
    assert code == 0
    data = json.loads(out)
    assert data["robot"] == "plrcm-distal" and list(data["frames"]) == ["gaze"]
    np.testing.assert_allclose(np.array(data["frames"]["gaze"]["pose"])[:3, 3], [0, -111.458851, -156.374619])


def test_bad_q_values(robots_dir: Path) -> None:
    robot = str(robots_dir / "plrcm.yaml")
    expected = "give 8 comma-separated numbers d1,d2,d3,theta4,theta5,d6,theta7,theta8 (mm, rad), e.g. 1,0,0,0,0,0,0,0"
    code, out, err = run("fk", robot, "--q", "0,0,0")
    assert code == EXIT_USAGE and out == ""
    assert err == f"error: --q needs 8 numbers, got 3; {expected}\n"
    code, _, err = run("fk", robot, "--q", "0,x,0,0,0,0,0,0")
    assert code == EXIT_USAGE
    assert err == f"error: --q: d2 is 'x', not a number; {expected}\n"
    code, _, err = run("fk", robot, "--q", "0,0,0,0,0,0,0,nan")
    assert code == EXIT_USAGE
    assert err == f"error: --q: theta8 is 'nan', not a finite number; {expected}\n"
    code, _, err = run("fk", robot, "--q", "0,0,0,0,0,0,0,1e400")
    assert code == EXIT_USAGE
    assert err == f"error: --q: theta8 is '1e400', not a finite number; {expected}\n"


def test_json_is_strict_and_never_holds_non_finite_numbers(robots_dir: Path) -> None:
    # finite joint values whose kinematics would overflow: refused, not written as NaN / Infinity
    huge = "1e308,1e308,1e308,0,0,1e308,0,0"
    for args in (["--json"], []):
        code, out, err = run("fk", str(robots_dir / "plrcm.yaml"), "--q", huge, *args)
        assert code == EXIT_USAGE and out == ""
        assert err.startswith("error: q must be within ±1e+09") and err.count("\n") == 1
    code, out, _ = run("fk", str(robots_dir / "plrcm.yaml"), "--q", HOME, "--json")
    assert code == 0
    json.loads(out, parse_constant=lambda token: pytest.fail(f"not JSON: {token}"))


def test_bad_frame_and_bad_robot_file(robots_dir: Path, tmp_path: Path) -> None:
    code, _, err = run("fk", str(robots_dir / "plrcm.yaml"), "--q", HOME, "--frame", "gaez")
    assert code == EXIT_USAGE
    assert err == "error: frame 'gaez' does not exist (did you mean 'gaze'?); frames: tool, camera, gaze\n"
    bad = tmp_path / "bad.yaml"
    bad.write_text("joints:\n  a: {lower: 1, upper: -1}\nchain: [{rz: a}]\nframes: {tip: {after: a}}\n")
    code, out, err = run("fk", str(bad), "--q", "0")
    assert code == EXIT_SPEC and out == ""
    assert err == f"{bad}:2:7: joints.a.lower: lower (1) is above upper (-1)\n"


def test_missing_q_is_a_usage_error(robots_dir: Path) -> None:
    code, _, err = run("fk", str(robots_dir / "plrcm.yaml"))
    assert code == EXIT_USAGE
    assert err == "error: Missing option '--q'. (see 'ccmc fk --help')\n"
