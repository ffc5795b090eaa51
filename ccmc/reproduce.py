"""Reproduce Section V of the paper: four view tasks on the 8-axis and the 5-axis PLRCM.

:func:`reproduce` runs each task of :data:`TASKS` on each robot of :data:`ROBOTS` from
q = 0 with the task file's protocol (100 uniform steps), plus, on the same runs:

* the pseudoinverse baseline of eq. (1) (:mod:`ccmc.baseline`), audited for joint-limit
  and Table I violations, which it never checks;
* the closed-loop mode on the 8-axis robot (its target: 0.1 mm and 2 mrad of the desired
  gaze pose);
* the rotate-view tuning experiment of Section VI on the 5-axis robot: joint-motion
  weights 100x lower;

and writes ``fig3.png``, a CSV (+ JSON sidecar) per run and ``report.md`` into a directory.
This module knows the paper's file names; the engine below it does not.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ccmc.controller import VERIFY_TOL, Controller
from ccmc.errors import InputError
from ccmc.output import Outputs, prepare_directory
from ccmc.plots import PlottedLine
from ccmc.robot import Robot
from ccmc.robot_file import load_robot
from ccmc.simulate import Trajectory, make_controller, simulate
from ccmc.task_file import Task, load_task

TASKS = ("translate-gaze", "zoom-gaze", "rotate-view", "pivot-gaze")
REDUNDANT_ROBOT, DEFICIENT_ROBOT = "plrcm", "plrcm-distal"
ROBOTS = (REDUNDANT_ROBOT, DEFICIENT_ROBOT)
GAZE = "gaze"
TUNED_TASK, TUNED_WEIGHT = "rotate-view", 0.001
"""Section VI's tuning: rotate-view on the 5-axis robot with joint weights L/100 (0.1 -> 0.001)."""
CLOSED_LOOP_TARGET = (0.1, 0.002)
"""Closed-loop target on the 8-axis robot: gaze pose within 0.1 mm and 2 mrad of desired."""

PAPER_TABLE_II = {
    "translate-gaze": (18.4, 17.2, 23.9, 22.3),
    "zoom-gaze": (12.0, 11.1, 15.7, 14.4),
    "rotate-view": (19.7, 17.2, 25.1, 22.4),
    "pivot-gaze": (18.4, 15.1, 24.0, 19.5),
}
"""The paper's Table II (Hz): 33 MHz 486 5/8 axes, 66 MHz 486 5/8 axes."""

Progress = Callable[[str], None]


@dataclass(frozen=True)
class Audit:
    """What a run did beyond its constraints, checked after the fact (linearized, per step).

    ``joint_limit_steps``: steps after which some joint is outside its limits (from q).
    ``constraint_steps``: moving steps whose dq violates a task hard constraint other than the
    joint limits (Table I's rows, and the locks of a locked robot) by more than the
    controller's own tolerance, evaluated at the step's linearization.
    """

    joint_limit_steps: int
    constraint_steps: int
    worst_joint: str
    worst_constraint: str


@dataclass
class Reproduction:
    """Every run of :func:`reproduce`, keyed by (task, robot), and the files written."""

    out: Path
    runs: dict[tuple[str, str], Trajectory]
    baseline: dict[tuple[str, str], Trajectory]
    closed_loop: dict[str, Trajectory]
    tuned: Trajectory
    audits: dict[tuple[str, str, str], Audit] = field(default_factory=dict)
    files: list[Path] = field(default_factory=list)
    steps: int | None = None
    """The steps override, if any (None: each task's protocol)."""
    fig3: list[PlottedLine] = field(default_factory=list)
    """The lines drawn in fig3.png, read back from the figure."""


def find_root(root: str | Path | None = None) -> Path:
    """The directory holding ``tasks/`` and ``robots/``: ``root``, else the cwd, else the checkout."""
    candidates = [Path(root)] if root is not None else [Path.cwd(), Path(__file__).resolve().parent.parent]
    for c in candidates:
        if (c / "tasks").is_dir() and (c / "robots").is_dir():
            return c
    where = ", ".join(str(c) for c in candidates)
    raise InputError(f"no tasks/ and robots/ directories in {where}; run from a ccmc checkout or pass --root DIR")


def audit(run: Trajectory) -> Audit:
    """Count the steps of ``run`` that break joint limits or the task's other hard constraints."""
    robot = run.robot
    tol = VERIFY_TOL
    below = run.q < robot.lower - tol
    above = run.q > robot.upper + tol
    outside = below | above
    worst_joint = ""
    if outside.any():
        excess = np.maximum(robot.lower - run.q, run.q - robot.upper)
        kw, jw = (int(i) for i in np.unravel_index(int(np.argmax(excess)), excess.shape))
        side, limit = ("lower", robot.lower[jw]) if below[kw, jw] else ("upper", robot.upper[jw])
        worst_joint = f"{robot.joint_names[jw]} reaches {run.q[kw, jw]:.4g} at step {kw + 1} ({side} limit {limit:g})"
    checker = Controller(robot, run.task)
    bad_steps = 0
    worst_amount, worst_constraint = 0.0, ""
    for k, res in enumerate(run.results):
        if not res.moved:
            continue
        found = checker.violations(run.q_before(k), run.commands[k], res.dq, joints=False)
        if found:
            bad_steps += 1
            top = max(found, key=lambda v: v.amount)
            if top.amount > worst_amount:
                worst_amount, worst_constraint = top.amount, f"step {k + 1}: {top}"
    return Audit(int(outside.any(axis=1).sum()), bad_steps, worst_joint, worst_constraint)


def reproduce(
    out: str | Path,
    *,
    root: str | Path | None = None,
    backend: str | None = None,
    steps: int | None = None,
    plot: bool = True,
    progress: Progress | None = None,
    view: bool = True,
) -> Reproduction:
    """Run Section V and write ``fig3.png``, the run CSVs and ``report.md`` into ``out``.

    ``steps`` overrides the protocols' 100 steps (for a quick look; the report's claims are
    about the full runs). ``progress`` receives a line of text before each run. ``view``: also
    a 3-D view beside each CSV (``.html``, :mod:`ccmc.view`) and ``index.html`` linking them.
    """
    if plot:
        from ccmc.plots import require_matplotlib

        require_matplotlib()
    base = find_root(root)
    out_dir = prepare_directory(out, "the output folder")  # fails now, not after the runs
    say = progress or (lambda _text: None)
    robots: dict[str, Robot] = {r: load_robot(base / "robots" / f"{r}.yaml") for r in ROBOTS}
    tasks: dict[str, Task] = {t: load_task(base / "tasks" / f"{t}.yaml") for t in TASKS}

    runs: dict[tuple[str, str], Trajectory] = {}
    baseline: dict[tuple[str, str], Trajectory] = {}
    closed: dict[str, Trajectory] = {}
    files: list[Path] = []
    with Outputs() as outs:  # every file is renamed into place at the end, or none
        for t in TASKS:
            for r in ROBOTS:
                say(f"running {t} on {r}")
                runs[t, r] = simulate(robots[r], tasks[t], steps=steps, backend=backend)
                files += runs[t, r].write(out_dir / f"{t}_{r}.csv", outputs=outs)
                baseline[t, r] = simulate(robots[r], tasks[t], steps=steps, controller="pinv")
                files += baseline[t, r].write(out_dir / "pinv" / f"{t}_{r}.csv", outputs=outs)
            say(f"running {t} on {REDUNDANT_ROBOT}, closed loop")
            closed[t] = simulate(robots[REDUNDANT_ROBOT], tasks[t], steps=steps, mode="closed-loop", backend=backend)
            files += closed[t].write(out_dir / "closed-loop" / f"{t}_{REDUNDANT_ROBOT}.csv", outputs=outs)

        say(f"running {TUNED_TASK} on {DEFICIENT_ROBOT}, joint weights {TUNED_WEIGHT}")
        tuned_ctrl = make_controller("ccmc", robots[DEFICIENT_ROBOT], tasks[TUNED_TASK], backend)
        assert isinstance(tuned_ctrl, Controller)
        tuned_ctrl.set_weights("joints", TUNED_WEIGHT)
        tuned = simulate(robots[DEFICIENT_ROBOT], tasks[TUNED_TASK], steps=steps, controller=tuned_ctrl)
        tuned_csv = out_dir / "tuning" / f"{TUNED_TASK}_{DEFICIENT_ROBOT}_joints-{TUNED_WEIGHT:g}.csv"
        files += tuned.write(tuned_csv, outputs=outs)

        say("auditing constraints")
        audits = {}
        for (t, r), run in runs.items():
            audits[t, r, "ccmc"] = audit(run)
            audits[t, r, "pinv"] = audit(baseline[t, r])

        result = Reproduction(out_dir, runs, baseline, closed, tuned, audits, files, steps=steps)
        if plot:
            from ccmc.plots import plot_fig3

            say("drawing fig3.png")
            pairs = [(t, runs[t, REDUNDANT_ROBOT], runs[t, DEFICIENT_ROBOT]) for t in TASKS]
            fig3 = out_dir / "fig3.png"
            result.fig3 = plot_fig3(pairs, fig3, frame=GAZE, outputs=outs)
            files.append(fig3)
        report = out_dir / "report.md"
        outs.add(report, "report.md")
        from ccmc.report import render_report

        outs.write_text(report, render_report(result, plot=plot))
        files.append(report)
        if view:
            say("writing a view per run and index.html")
            files += _views(result, outs)
        outs.commit()
    return result


def _views(rep: Reproduction, outs: Outputs) -> list[Path]:
    """A view beside each run's CSV (same name, ``.html``) and ``index.html`` linking them and the report."""
    from ccmc.view import write_html
    from ccmc.view.index import IndexEntry, render_index

    out = rep.out
    groups = [
        ("Constrained controller (ccmc)", ".", rep.runs),
        ("Pseudoinverse baseline, eq. (1)", "pinv", rep.baseline),
    ]
    entries: list[IndexEntry] = []
    for title, sub, runs in groups:
        entries += [IndexEntry(title, out / sub / f"{t}_{r}.html", run) for (t, r), run in runs.items()]
    entries += [
        IndexEntry("Closed loop", out / "closed-loop" / f"{t}_{REDUNDANT_ROBOT}.html", run)
        for t, run in rep.closed_loop.items()
    ]
    tuned = f"{TUNED_TASK}_{DEFICIENT_ROBOT}_joints-{TUNED_WEIGHT:g}.html"
    entries.append(IndexEntry(f"Tuning: joint weights {TUNED_WEIGHT:g}", out / "tuning" / tuned, rep.tuned))
    written = [write_html(e.run, e.view, outputs=outs) for e in entries]
    extras = [("report.md", out / "report.md")] + ([("fig3.png", out / "fig3.png")] if rep.fig3 else [])
    index = out / "index.html"
    outs.add(index, "index.html")
    outs.write_text(index, render_index(out, "Section V of Funda et al. (1996), reproduced by ccmc", entries, extras))
    return [*written, index]
