"""``ccmc validate`` and ``ccmc schema`` (the commands users run in CI and editors)."""

from __future__ import annotations

import json
from pathlib import Path

from shipped import ROOT
from typer.testing import CliRunner

from ccmc.cli.app import EXIT_SPEC
from ccmc.cli.main import app
from ccmc.cli.schema import SCHEMA_FILES, schema_text, schemas

runner = CliRunner()


def test_shipped_files_are_valid() -> None:
    result = runner.invoke(app, ["validate", str(ROOT / "robots"), str(ROOT / "tasks")])
    assert result.exit_code == 0, result.output
    assert "0 with errors" in result.output


def test_tasks_against_robot() -> None:
    """Each shipped task on each PLRCM with the Panda beside it: each task must compile on one of
    the robots given (envelope-elbow names the Panda's forearm: it is meant for the Panda only)."""
    tasks = [str(p) for p in sorted((ROOT / "tasks").glob("*.yaml"))]
    panda = str(ROOT / "robots" / "panda-laparoscope.yaml")
    for robot in ("plrcm.yaml", "plrcm-distal.yaml"):
        result = runner.invoke(app, ["validate", *tasks, str(ROOT / "robots" / robot), panda])
        assert result.exit_code == 0, result.output
        assert f"{len(tasks) + 2} files checked (2 robots, {len(tasks)} tasks), 0 with errors" in result.output
        assert f"{len(tasks)} of {len(tasks)} do" in result.output


def test_an_arm_only_task_is_refused_on_the_plrcm_with_its_frame_named() -> None:
    task = ROOT / "tasks" / "envelope-elbow.yaml"
    result = runner.invoke(app, ["validate", str(task), "--robot", str(ROOT / "robots" / "plrcm.yaml")])
    assert result.exit_code == EXIT_SPEC
    assert "no part 'forearm'" in result.output
    ok = runner.invoke(app, ["validate", str(task), "--robot", str(ROOT / "robots" / "panda-laparoscope.yaml")])
    assert ok.exit_code == 0, ok.output


def test_errors_one_line_each_and_nonzero_exit(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("command: gaez\nobjectives:\n  - frame: joints\n    weights: [L]\n")
    result = runner.invoke(app, ["validate", str(bad), "--robot", str(ROOT / "robots" / "plrcm.yaml"), "--quiet"])
    assert result.exit_code == EXIT_SPEC  # the exit code of a spec error in every command
    lines = result.output.strip().splitlines()
    assert lines == [
        f"{bad}:1:1: command: frame 'gaez' does not exist on robot 'plrcm' (did you mean 'gaze'?); "
        "frames: tool, camera, gaze, joints",
        f"{bad}:4:5: objectives[0].weights: joints has 8 DOF, got 1 weights",
    ]


def test_neither_robot_nor_task(tmp_path: Path) -> None:
    odd = tmp_path / "odd.yaml"
    odd.write_text("hello: world\n")
    result = runner.invoke(app, ["validate", str(odd)])
    assert result.exit_code == EXIT_SPEC
    assert "neither a robot file" in result.output


def test_missing_file() -> None:
    result = runner.invoke(app, ["validate", "no/such/file.yaml"])
    assert result.exit_code == EXIT_SPEC
    assert "no/such/file.yaml" in result.output and "not found" in result.output


def test_committed_schemas_are_current() -> None:
    generated = schemas()
    for kind, name in SCHEMA_FILES.items():
        committed = (ROOT / "schemas" / name).read_text()
        assert committed == schema_text(generated[kind]), f"schemas/{name} is stale: run `ccmc schema --out schemas`"


def test_schema_command(tmp_path: Path) -> None:
    result = runner.invoke(app, ["schema", "--out", str(tmp_path)])
    assert result.exit_code == 0
    task_schema = json.loads((tmp_path / "task.schema.json").read_text())
    assert task_schema["title"] == "ccmc task file"
    assert "objectives" in task_schema["properties"]


def test_pre_commit_hook_runs_validate() -> None:
    import yaml

    hooks = yaml.safe_load((ROOT / ".pre-commit-hooks.yaml").read_text())
    assert hooks[0]["id"] == "ccmc-validate"
    assert hooks[0]["entry"].startswith("ccmc validate")
