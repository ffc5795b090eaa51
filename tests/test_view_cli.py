"""``ccmc view RUN.csv``, ``simulate --view`` and ``reproduce``'s views: the files, and hostile runs.

A run's CSV and sidecar come from anywhere: truncated, edited, huge, naming files it should
not, holding NaN. Each is one located error line (or one ``error:`` line) with the exit code of
docs/cli.md, never a traceback, and no output file.
"""

from __future__ import annotations

import json
import os
import re
import shutil
from dataclasses import dataclass
from pathlib import Path

import pytest
from shipped import ROOT, task
from typer.testing import CliRunner

from ccmc.cli.app import EXIT_IO, EXIT_OK, EXIT_SPEC, EXIT_USAGE
from ccmc.cli.main import app
from ccmc.limits import MAX_RUN_CSV_BYTES, MAX_RUN_SIDECAR_BYTES, MAX_VIEW_STEPS
from ccmc.simulate import simulate

STEPS = 75  # pivot-gaze on plrcm: ok to step 70, infeasible from 71


@dataclass
class Run:
    code: int
    stdout: str
    stderr: str


def ccmc(*args: str | Path) -> Run:
    result = CliRunner().invoke(app, [str(a) for a in args])
    if result.exception is not None and not isinstance(result.exception, SystemExit):
        raise AssertionError(f"exception escaped the app: {result.exception!r}") from result.exception
    assert "Traceback" not in result.stderr, result.stderr
    return Run(result.exit_code, result.stdout, result.stderr)


def page_data(path: Path) -> dict:
    text = path.read_text(encoding="utf-8")
    found = re.search(r'<script id="ccmc-scene" type="application/json">(.*?)</script>', text, re.S)
    assert found is not None
    return json.loads(found.group(1))


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A pivot-gaze run on plrcm written by ``ccmc simulate`` from the checkout (relative file names)."""
    folder = tmp_path_factory.mktemp("run")
    with pytest.MonkeyPatch.context() as mp:
        mp.chdir(ROOT)
        run = ccmc("simulate", "tasks/pivot-gaze.yaml", "--robot", "robots/plrcm.yaml", "--out", folder / "run.csv",
                   "--steps", STEPS, "-q")  # fmt: skip
    assert run.code == EXIT_OK, run.stderr
    return folder


@pytest.fixture
def run_dir(recorded: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A copy of the recorded run to tamper with; the current folder is the checkout (as when it was run)."""
    for name in ("run.csv", "run.json"):
        shutil.copy(recorded / name, tmp_path / name)
    monkeypatch.chdir(ROOT)
    return tmp_path


def located(run: Run, code: int, pattern: str) -> None:
    """One error line matching ``pattern`` (a located spec line or ``error: ...``), exit ``code``."""
    lines = run.stderr.splitlines()
    assert run.code == code and len(lines) == 1 and re.fullmatch(pattern, lines[0]), (run.code, run.stderr)


def no_view(folder: Path) -> None:
    assert not [p for p in folder.iterdir() if p.suffix == ".html" or ".tmp" in p.name]


# -- the view of a run ------------------------------------------------------------------------------


def test_view_writes_the_page_beside_the_csv(run_dir: Path, plrcm) -> None:
    run = ccmc("view", run_dir / "run.csv")
    assert run.code == EXIT_OK and run.stderr == ""
    page = run_dir / "run.html"
    assert run.stdout == f"pivot-gaze on plrcm: {STEPS} steps (ok 70, infeasible 5); wrote {page} " \
        f"({page.stat().st_size / 1e6:.2f} MB)\n"  # fmt: skip
    data = page_data(page)
    # the blocking rows, found again from the CSV, are those of the run itself
    trajectory = simulate(plrcm, task("pivot-gaze"), steps=STEPS)
    assert data["status"] == trajectory.statuses
    assert data["blocking"][70] == list(trajectory.results[70].blocking) and data["blocking"][70]
    assert data["blocking_step"][70:] == [71] * 5
    info = dict(data["info"])
    assert info["mode"] == "incremental" and info["task file"].endswith("tasks/pivot-gaze.yaml")
    other = ccmc("view", run_dir / "run.csv", "--out", run_dir / "sub" / "other.html", "-q")
    assert other.code == EXIT_OK and other.stdout == "" and (run_dir / "sub" / "other.html").is_file()


def test_simulate_view_is_the_page_of_its_run(run_dir: Path) -> None:
    made = ccmc("simulate", "tasks/pivot-gaze.yaml", "--robot", "robots/plrcm.yaml", "--out", run_dir / "s.csv",
                "--steps", STEPS, "--view", run_dir / "s.html", "-q")  # fmt: skip
    assert made.code == EXIT_OK, made.stderr
    assert ccmc("view", run_dir / "s.csv", "--out", run_dir / "again.html").code == EXIT_OK
    direct, again = page_data(run_dir / "s.html"), page_data(run_dir / "again.html")
    for key in ("status", "blocking", "blocking_step", "q", "poses", "joints", "frames", "title"):
        assert direct[key] == again[key], key
    refused = ccmc("simulate", "tasks/pivot-gaze.yaml", "--robot", "robots/plrcm.yaml", "--out", run_dir / "t.csv",
                   "--view", run_dir / "t.csv")  # fmt: skip
    assert refused.code == EXIT_USAGE and "is also --out; give each output its own file" in refused.stderr


def test_outputs_that_cannot_be_written(run_dir: Path) -> None:
    located(ccmc("view", run_dir / "run.csv", "--out", run_dir / "run.csv"), EXIT_USAGE,
            r"error: --out .*run\.csv would replace the input file .*run\.csv; give another output path")  # fmt: skip
    located(ccmc("view", run_dir / "run.csv", "--out", run_dir / "run.json"), EXIT_USAGE, r"error: .*would replace.*")
    located(ccmc("view", run_dir / "run.csv", "--out", run_dir / "run.csv" / "x.html"), EXIT_IO,
            r"error: cannot write --out .*: .*run\.csv is not a directory")  # fmt: skip
    located(
        ccmc("view", run_dir / "run.csv", "--out", run_dir),
        EXIT_IO,
        r"error: cannot write --out .*: it is a directory.*",
    )
    no_view(run_dir)


def test_robot_and_task_given_instead(run_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> None:
    (run_dir / "run.json").unlink()
    located(ccmc("view", run_dir / "run.csv"), EXIT_USAGE,
            r"error: .*run\.csv: no sidecar .*run\.json names the run's robot and task files; give --robot and --task")  # fmt: skip
    run = ccmc("view", run_dir / "run.csv", "--robot", "robots/plrcm.yaml", "--task", "tasks/pivot-gaze.yaml")
    assert run.code == EXIT_OK
    assert run.stderr.startswith("warning: no sidecar (run.json): the run is taken to start at the robot's home pose")
    assert "the blocking constraints are not shown" in run.stderr
    located(ccmc("view", run_dir / "run.csv", "--robot", "robots/panda-laparoscope.yaml", "--task", "tasks/pivot-gaze.yaml"),
            EXIT_USAGE, r"error: .*run\.csv has joints \(d1, d2, .*\), the robot file .* has \(q1, .*\): not this run's robot; give it with --robot")  # fmt: skip


def test_a_robot_file_changed_since_the_run_is_warned_of(run_dir: Path) -> None:
    text = (ROOT / "robots" / "plrcm.yaml").read_text().replace("-165.464 mm", "-150 mm")
    other = ROOT / "robots" / ".test-view-plrcm-changed.yaml"  # in the checkout: a sidecar may name it
    other.write_text(text)
    try:
        run = ccmc("view", run_dir / "run.csv", "--robot", other, "--out", run_dir / "v.html")
    finally:
        other.unlink()
    assert run.code == EXIT_OK
    assert re.search(r"warning: the robot file's kinematics put the command frame up to [\d.]+ mm from the recorded "
                     r"achieved pose \(step \d+\): the robot file may have changed since the run, or not be its robot\n", run.stderr)  # fmt: skip
    assert any("may have changed" in n for n in page_data(run_dir / "v.html")["notes"])


# -- hostile CSVs --------------------------------------------------------------------------------


def edit_csv(folder: Path, line: int, edit) -> None:
    lines = (folder / "run.csv").read_text().splitlines(keepends=True)
    lines[line - 1] = edit(lines[line - 1])
    (folder / "run.csv").write_text("".join(lines))


def field_edit(index: int, value: str):
    def edit(row: str) -> str:
        parts = row.rstrip("\r\n").split(",")
        parts[index] = value
        return ",".join(parts) + "\r\n"

    return edit


@pytest.mark.parametrize(
    ("line", "edit", "pattern"),
    [
        (
            5,
            field_edit(1, "exploded"),
            r"run\.csv:5:\d+: status: 'exploded' is not a ccmc status; one of ok, outside-limits, .*",
        ),
        (5, field_edit(4, "nan"), r"run\.csv:5:\d+: d3: 'nan' is not a finite number within 1e\+09"),
        (5, field_edit(3, "1e400"), r"run\.csv:5:\d+: d2: '1e400' is not a finite number within 1e\+09"),
        (5, field_edit(3, "0x10"), r"run\.csv:5:\d+: d2: '0x10' is not a finite number within 1e\+09"),
        (5, field_edit(3, "9" * 500), r"run\.csv:5:\d+: d2: '9999.*\.\.\.' is not a finite number within 1e\+09"),
        (5, field_edit(0, "3"), r"run\.csv:5:1: step: is '3', expected 4 \(steps are 1, 2, \.\.\. in order\)"),
        (
            5,
            lambda row: row[: len(row) // 2] + "\r\n",
            r"run\.csv:5:1: the row has \d+ fields, the header 23 \(a truncated or edited file\?\)",
        ),
        (
            1,
            lambda row: "time,x,y\r\n",
            r"run\.csv:1:1: not a ccmc run: the header starts 'time,x,y'; expected step,status,.*",
        ),
        (
            1,
            lambda row: row.replace(",d1,", "," + "j," * 300),
            r"run\.csv:1:1: the header names 307 joints, more than a ccmc robot has \(256, ccmc\.limits\)",
        ),
        (5, lambda row: row.replace(",", "\x00", 1), r"run\.csv:5:1: .*"),
        (5, lambda row: '"' + "x" * 200_000 + '"\r\n', r"run\.csv:5:1: not valid CSV: field larger than field limit.*"),
    ],
)
def test_a_tampered_csv_is_a_located_error(run_dir: Path, line: int, edit, pattern: str) -> None:
    edit_csv(run_dir, line, edit)
    run = ccmc("view", run_dir / "run.csv")
    assert run.code == EXIT_SPEC
    assert re.fullmatch(pattern, run.stderr.splitlines()[0].replace(str(run_dir) + os.sep, "")), run.stderr
    no_view(run_dir)


def test_a_truncated_csv(run_dir: Path) -> None:
    text = (run_dir / "run.csv").read_text()
    (run_dir / "run.csv").write_text(text[: len(text) // 2])  # cut in the middle of a row
    located(ccmc("view", run_dir / "run.csv"), EXIT_SPEC, r".*run\.csv:\d+:1: the row has \d+ fields, the header 23 .*")
    (run_dir / "run.csv").write_text("".join(text.splitlines(keepends=True)[:41]))  # 40 whole rows
    located(ccmc("view", run_dir / "run.csv"), EXIT_SPEC,
            rf".*run\.json: steps: is {STEPS}, but the CSV has 40 steps: one is truncated or from another run")  # fmt: skip
    (run_dir / "run.csv").write_text(text.splitlines(keepends=True)[0])
    located(ccmc("view", run_dir / "run.csv"), EXIT_SPEC, r".*run\.csv:2:1: the run has no steps \(only a header\)")
    (run_dir / "run.csv").write_text("")
    located(ccmc("view", run_dir / "run.csv"), EXIT_SPEC, r".*run\.csv:1:1: the file is empty; .*")
    (run_dir / "run.csv").write_bytes(text.encode()[:300] + b"\xff\xfe" + text.encode()[300:])
    located(
        ccmc("view", run_dir / "run.csv"),
        EXIT_SPEC,
        r".*run\.csv:\d+:\d+: byte 0xff is not UTF-8 text: not a file ccmc wrote",
    )
    no_view(run_dir)


def test_huge_runs_are_refused_before_they_are_read(run_dir: Path) -> None:
    with open(run_dir / "run.csv", "r+b") as fh:
        fh.truncate(MAX_RUN_CSV_BYTES + 1)  # sparse: no disk used
    located(ccmc("view", run_dir / "run.csv"), EXIT_SPEC,
            rf".*run\.csv: is {MAX_RUN_CSV_BYTES + 1} bytes, more than ccmc reads from such a file .*")  # fmt: skip
    no_view(run_dir)


def test_more_steps_than_a_view_draws(run_dir: Path) -> None:
    lines = (run_dir / "run.csv").read_text().splitlines(keepends=True)
    header, row = lines[0], lines[1].split(",", 1)[1]
    body = "".join(f"{k},{row}" for k in range(1, MAX_VIEW_STEPS + 2))
    (run_dir / "run.csv").write_text(header + body)
    located(ccmc("view", run_dir / "run.csv"), EXIT_SPEC,
            rf".*run\.csv:{MAX_VIEW_STEPS + 2}:1: the run has more than {MAX_VIEW_STEPS} steps .*; simulate fewer")  # fmt: skip


def test_special_files_are_refused_unopened(run_dir: Path) -> None:
    fifo = run_dir / "fifo.csv"
    os.mkfifo(fifo)
    located(ccmc("view", fifo), EXIT_SPEC, r".*fifo\.csv: is a FIFO, not a regular file; give a file")
    located(ccmc("view", "/dev/zero"), EXIT_SPEC, r"/dev/zero: is a device, not a regular file; give a file")
    located(ccmc("view", run_dir), EXIT_SPEC, r".*: is a directory; give a file")
    located(ccmc("view", run_dir / "gone.csv"), EXIT_SPEC, r".*gone\.csv: file not found")
    (run_dir / "run.json").unlink()
    os.mkfifo(run_dir / "run.json")  # a sidecar that is a FIFO is not opened either
    located(ccmc("view", run_dir / "run.csv"), EXIT_SPEC, r".*run\.json: is a FIFO \(named pipe\), not a regular file")


# -- hostile sidecars ------------------------------------------------------------------------------


def edit_sidecar(folder: Path, **changes) -> None:
    data = json.loads((folder / "run.json").read_text())
    data.update(changes)
    (folder / "run.json").write_text(json.dumps(data))


@pytest.mark.parametrize(
    ("changes", "pattern"),
    [
        (
            {"robot_file": "/etc/passwd"},
            r"run\.json: robot_file: '/etc/passwd' is outside the current folder and the run's folder, .*; give the robot file with --robot",
        ),
        (
            {"robot_file": "../outside.yaml"},
            r"run\.json: robot_file: '\.\./outside\.yaml' is outside the current folder and the run's folder, .*",
        ),
        (
            {"task_file": "README.md"},
            r"run\.json: task_file: 'README\.md' is not a ccmc task file \(\.yaml, \.yml\); give the task file with --task",
        ),
        (
            {"task_file": "tasks/gone.yaml"},
            r"run\.json: task_file: 'tasks/gone\.yaml' not found \(looked in the current folder and the run's folder\); .*",
        ),
        (
            {"robot_file": None},
            r"run\.json: robot_file: the run names no robot file \(built in Python\?\); give the robot file with --robot",
        ),
        ({"robot_file": "x\x00y.yaml"}, r"run\.json: robot_file: 'x\\x00y\.yaml' cannot be used as a file name; .*"),
        ({"robot_file": 7}, r"run\.json: robot_file: Input should be a valid string"),
        ({"q0": [0, "x", 0, 0, 0, 0, 0, 0]}, r"run\.json: q0: must hold numbers \(finite, within 1e\+09\), got 'x'"),
        ({"q0": [0.0] * 3}, r"run\.json: q0: has 3 values, the robot 8 joints"),
        ({"mode": "sideways"}, r"run\.json: mode: Input should be 'incremental' or 'closed-loop'"),
        ({"joint_names": ["a"]}, r"run\.json: joint_names: are not the CSV's joints: not this run's sidecar"),
        ({"steps": -1}, r"run\.json: steps: Input should be greater than or equal to 0"),
    ],
)
def test_a_tampered_sidecar_is_a_located_error(run_dir: Path, changes: dict, pattern: str) -> None:
    (run_dir.parent / "outside.yaml").write_text("name: x\n")
    edit_sidecar(run_dir, **changes)
    run = ccmc("view", run_dir / "run.csv")
    line = run.stderr.splitlines()[0].replace(str(run_dir) + os.sep, "")
    assert run.code == EXIT_SPEC and re.fullmatch(pattern, line), run.stderr
    no_view(run_dir)


@pytest.mark.parametrize(
    ("text", "pattern"),
    [
        ('{"q0": [NaN]}', r"run\.json: not strict JSON: NaN is not a JSON number"),
        ('{"steps": 1e400}', r"run\.json: steps: .*"),
        ('{"q0": [1e400, 0, 0, 0, 0, 0, 0, 0]}', r"run\.json: q0: must hold numbers .*got inf"),
        ('{"task": "a", "task": "b"}', r"run\.json: not strict JSON: the key 'task' appears twice"),
        ('{"task": ', r"run\.json:1:10: not valid JSON: Expecting value"),
        ("[1, 2]", r"run\.json:1:1: the top level must be an object \(a run's sidecar\)"),
        ("[" * 100_000 + "]" * 100_000, r"run\.json: the JSON is nested too deeply to be a run's sidecar"),
    ],
)
def test_a_sidecar_that_is_not_strict_json(run_dir: Path, text: str, pattern: str) -> None:
    (run_dir / "run.json").write_text(text)
    run = ccmc("view", run_dir / "run.csv")
    line = run.stderr.splitlines()[0].replace(str(run_dir) + os.sep, "")
    assert run.code == EXIT_SPEC and re.fullmatch(pattern, line), run.stderr


def test_a_huge_or_binary_sidecar(run_dir: Path) -> None:
    with open(run_dir / "run.json", "r+b") as fh:
        fh.truncate(MAX_RUN_SIDECAR_BYTES + 1)
    located(ccmc("view", run_dir / "run.csv"), EXIT_SPEC,
            rf".*run\.json: the sidecar is larger than {MAX_RUN_SIDECAR_BYTES} bytes \(ccmc\.limits\), .*")  # fmt: skip
    (run_dir / "run.json").write_bytes(b'{"task": "\xff"}')
    located(ccmc("view", run_dir / "run.csv"), EXIT_SPEC, r".*run\.json:1:11: byte 0xff is not UTF-8 text: .*")
    no_view(run_dir)


def test_a_symlink_out_of_the_folders_is_refused(run_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> None:
    outside = tmp_path_factory.mktemp("elsewhere") / "robot.yaml"
    shutil.copy(ROOT / "robots" / "plrcm.yaml", outside)
    (run_dir / "robot.yaml").symlink_to(outside)
    edit_sidecar(run_dir, robot_file=str(run_dir / "robot.yaml"))
    run = ccmc("view", run_dir / "run.csv")
    assert run.code == EXIT_SPEC and "is outside the current folder and the run's folder" in run.stderr
    shutil.copy(ROOT / "robots" / "plrcm.yaml", run_dir / "inside.yaml")  # in the run's folder: used
    edit_sidecar(run_dir, robot_file="inside.yaml")
    assert ccmc("view", run_dir / "run.csv").code == EXIT_OK


# -- reproduce ------------------------------------------------------------------------------------


def test_reproduce_writes_a_view_per_run_and_an_index(tmp_path: Path) -> None:
    from ccmc.reproduce import reproduce

    rep = reproduce(tmp_path / "out", root=ROOT, steps=2, plot=False)
    csvs = sorted(p.relative_to(rep.out) for p in rep.out.rglob("*.csv"))
    views = sorted(p.relative_to(rep.out) for p in rep.out.rglob("*.html") if p.name != "index.html")
    assert len(csvs) == 21 and views == [p.with_suffix(".html") for p in csvs]
    index = (rep.out / "index.html").read_text()
    links = re.findall(r'href="([^"]+)"', index)
    assert sorted(links) == sorted([str(v) for v in views] + ["report.md"])
    assert all((rep.out / link).is_file() for link in links)
    assert (rep.out / "index.html") in rep.files and len(rep.files) == 21 * 3 + 2
    data = page_data(rep.out / "pinv" / "pivot-gaze_plrcm.html")
    assert dict(data["info"])["controller"] == "pinv"
    bare = reproduce(tmp_path / "bare", root=ROOT, steps=1, plot=False, view=False)
    assert not list(bare.out.rglob("*.html"))
    cli = CliRunner().invoke(app, ["reproduce", "--out", str(tmp_path / "cli"), "--steps", "1", "--no-plot", "--no-view",
                                   "--root", str(ROOT), "-q"])  # fmt: skip
    assert cli.exit_code == 0 and not list((tmp_path / "cli").rglob("*.html"))
