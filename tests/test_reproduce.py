"""``ccmc reproduce``: the files it writes, that fig3 shows what the CSVs say, and report.md.

One full reproduction (about 10 s) is shared by the module. Claims about the runs
themselves are in tests/test_claims.py; here the report is checked against the CSVs.
"""

from __future__ import annotations

import json
import re
import struct
import sys
from pathlib import Path

import numpy as np
import pytest
import shipped
from shipped import ROOT
from typer.testing import CliRunner

from ccmc import InputError
from ccmc.cli.app import EXIT_ERROR
from ccmc.cli.main import app
from ccmc.kinematics.transforms import inverse, pose_displacement
from ccmc.plots import PlotError
from ccmc.reproduce import ROBOTS, TASKS, Reproduction, find_root, reproduce
from ccmc.simulate import pose_matrix, read_run

runner = CliRunner()


@pytest.fixture(scope="module")
def rep(tmp_path_factory: pytest.TempPathFactory) -> Reproduction:
    return reproduce(tmp_path_factory.mktemp("section5"), root=ROOT)


def png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", "not a PNG"
    width, height = struct.unpack(">II", data[16:24])
    return width, height


@pytest.mark.slow
def test_writes_fig3_report_and_a_csv_per_run(rep: Reproduction) -> None:
    out = rep.out
    width, height = png_size(out / "fig3.png")
    assert width >= 1200 and height >= 500
    assert (out / "fig3.png").stat().st_size > 50_000
    for t in TASKS:
        for r in ROBOTS:
            for sub in (".", "pinv"):
                rec = read_run(out / sub / f"{t}_{r}.csv")
                assert len(rec.step) == 100
                assert rec.meta["task"] == t and rec.meta["robot"] == r
        assert read_run(out / "closed-loop" / f"{t}_plrcm.csv").meta["mode"] == "closed-loop"
    tuned = json.loads((out / "tuning" / "rotate-view_plrcm-distal_joints-0.001.json").read_text())
    assert tuned["controller"] == "ccmc" and tuned["backend"]
    assert (out / "report.md") in rep.files and (out / "fig3.png") in rep.files


def gaze_motion_from_csv(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Steps, desired and achieved gaze motion from the start, recomputed from the CSV alone."""
    rec = read_run(path)
    robot = shipped.robot(rec.meta['robot'])
    frame = rec.meta["command_frame"]
    q0 = np.array(rec.meta["q0"])
    T0 = robot.fk(q0, "gaze")
    offset = inverse(robot.fk(q0, frame)) @ T0
    desired = np.array([pose_displacement(T0, pose_matrix(v) @ offset) for v in rec.commanded])
    achieved = np.array([pose_displacement(T0, robot.fk(q, "gaze")) for q in rec.q])
    for k in (0, len(rec.q) - 1):  # the CSV's achieved pose is the command frame's FK at its q
        assert np.allclose(pose_matrix(rec.achieved[k]), robot.fk(rec.q[k], frame), atol=1e-9)
    return rec.step.astype(float), desired, achieved


@pytest.mark.slow
def test_fig3_shows_what_the_csvs_say(rep: Reproduction) -> None:
    lines = {(line.axes, line.label): line for line in rep.fig3}
    assert len(lines) == len(rep.fig3) == 4 * 2 * 3 * 3  # tasks x panels x components x (desired + 2 robots)
    for t in TASKS:
        steps, desired, red = gaze_motion_from_csv(rep.out / f"{t}_plrcm.csv")
        _, _, dfc = gaze_motion_from_csv(rep.out / f"{t}_plrcm-distal.csv")
        for offset, panel in ((0, "translation"), (3, "rotation")):
            for i, c in enumerate("xyz"):
                comp = c if offset == 0 else f"r{c}"
                for label, data in (("desired", desired), ("plrcm", red), ("plrcm-distal", dfc)):
                    line = lines[f"{t} {panel}", f"{label} {comp}"]
                    assert np.array_equal(line.x, steps)
                    assert np.allclose(line.y, data[:, offset + i], atol=1e-9), (t, panel, label, comp)


def report_rows(text: str, header_start: str) -> list[list[str]]:
    """Cells of the first table after the heading ``header_start`` (header row dropped)."""
    after = text.split(header_start, 1)[1].splitlines()
    start = next(i for i, line in enumerate(after) if line.startswith("| "))
    rows = []
    for line in after[start + 2 :]:  # skip the header and the |---| rule
        if not line.startswith("| "):
            break
        rows.append([cell.strip() for cell in line.strip().strip("|").split("|")])
    return rows


@pytest.mark.slow
def test_report_counts_and_errors_match_the_csvs(rep: Reproduction) -> None:
    text = (rep.out / "report.md").read_text()
    rows = report_rows(text, "## Tracking")
    assert len(rows) == 8
    for task, robot, ok, infeasible, other, pos, _rot, violations, stopped in rows:
        rec = read_run(rep.out / f"{task}_{robot}.csv")
        assert int(ok) == rec.status.count("ok") and int(infeasible) == rec.status.count("infeasible")
        assert int(other) == 100 - int(ok) - int(infeasible)
        assert violations == "0"
        n = rec.status.index("infeasible") if "infeasible" in rec.status else 100
        assert stopped == ("no" if n == 100 else f"step {n + 1}")
        _, desired, achieved = gaze_motion_from_csv(rep.out / f"{task}_{robot}.csv")
        # desired and achieved motion share the start frame, so these are the gaze errors
        err = np.linalg.norm(achieved[:n, :3] - desired[:n, :3], axis=1)
        assert float(pos) == pytest.approx(err.max(), abs=1e-4)


@pytest.mark.slow
def test_report_says_where_pivot_gaze_stops_and_which_joints_are_at_limits(rep: Reproduction) -> None:
    text = (rep.out / "report.md").read_text()
    rec = read_run(rep.out / "pivot-gaze_plrcm.csv")
    stop = rec.status.index("infeasible")  # 0-based index of the stopping step
    robot = shipped.robot("plrcm")
    q = rec.q[stop - 1]
    at = [
        f"{name} ({side} {limit:g})"
        for name, v, lo, hi in zip(robot.joint_names, q, robot.lower, robot.upper, strict=True)
        for side, limit in (("lower", lo), ("upper", hi))
        if abs(v - limit) <= 1e-6
    ]
    assert at, "pivot-gaze stopped with no joint at a limit"
    expected = f"- **pivot-gaze on plrcm**: ok for steps 1-{stop}; step {stop + 1}: infeasible; joints at limits: "
    assert expected + ", ".join(at) + ";" in text
    assert "blocking:" in text.split(expected, 1)[1].splitlines()[0]
    assert f"Steps {stop + 1}-100: infeasible {100 - stop}; largest joint motion on those steps: 0." in text


@pytest.mark.slow
def test_report_has_the_baseline_closed_loop_tuning_and_rate_tables(rep: Reproduction) -> None:
    text = (rep.out / "report.md").read_text()
    baseline = report_rows(text, "## The pseudoinverse baseline")
    assert {(r[0], r[1], r[2]) for r in baseline} == {
        (t, r, k) for t in TASKS for r in ROBOTS for k in ("ccmc", "pinv")
    }
    pivot_pinv = next(r for r in baseline if r[:3] == ["pivot-gaze", "plrcm", "pinv"])
    rec = read_run(rep.out / "pinv" / "pivot-gaze_plrcm.csv")
    robot = shipped.robot("plrcm")
    outside = np.any((rec.q < robot.lower - 1e-6) | (rec.q > robot.upper + 1e-6), axis=1)
    assert int(pivot_pinv[5]) == int(outside.sum()) > 0
    closed = report_rows(text, "## Closed-loop mode")
    assert [r[0] for r in closed] == list(TASKS) and all(r[4] == "yes" for r in closed)
    tuning = report_rows(text, "## rotate-view on plrcm-distal")
    assert len(tuning) == 2 and tuning[1][0].startswith("0.001")
    rates = report_rows(text, "## Control rate")
    assert [r[0] for r in rates] == list(TASKS)
    for row in rates:
        assert float(row[1]) > 0 and float(row[2]) > 0
    assert re.search(r"backend `\w+`", text)


def test_cli_quick_look_without_plot(tmp_path: Path) -> None:
    result = runner.invoke(app, ["reproduce", "--out", str(tmp_path), "--steps", "2", "--no-plot", "--root", str(ROOT)])
    assert result.exit_code == 0, result.output
    assert "running translate-gaze on plrcm" in result.output
    assert "closed loop on the 8-axis robot: max gaze error" in result.output
    text = (tmp_path / "report.md").read_text()
    assert "A quick look: 2 steps per run" in text and "--steps 2" in text
    assert not (tmp_path / "fig3.png").exists()
    assert len(read_run(tmp_path / "zoom-gaze_plrcm.csv").step) == 2
    quiet = runner.invoke(app, ["reproduce", "--out", str(tmp_path), "--steps", "1", "--no-plot", "-q"])
    assert quiet.exit_code == 0 and quiet.output == ""


def test_missing_matplotlib_says_how_to_install(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib -> ImportError
    with pytest.raises(PlotError, match=r"pip install 'ccmc\[plot\]'"):
        reproduce(tmp_path, root=ROOT, steps=1)
    result = runner.invoke(app, ["reproduce", "--out", str(tmp_path), "--steps", "1"])
    assert result.exit_code == EXIT_ERROR and "plots need matplotlib" in result.output
    assert not (tmp_path / "report.md").exists()


def test_root_without_tasks_says_where_it_looked(tmp_path: Path) -> None:
    with pytest.raises(InputError, match=r"no tasks/ and robots/ directories in .*; run from a ccmc checkout"):
        find_root(tmp_path)
