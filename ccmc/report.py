"""``report.md`` of a Section V reproduction (:func:`ccmc.reproduce.reproduce`): the runs'
figures set against the paper's claims, in Markdown."""

from __future__ import annotations

import platform
import statistics

import numpy as np

from ccmc.controller import VERIFY_TOL
from ccmc.reproduce import (
    CLOSED_LOOP_TARGET,
    DEFICIENT_ROBOT,
    GAZE,
    PAPER_TABLE_II,
    REDUNDANT_ROBOT,
    ROBOTS,
    TASKS,
    TUNED_TASK,
    TUNED_WEIGHT,
    Reproduction,
)
from ccmc.robot import Robot
from ccmc.simulate import Trajectory


def _mrad(x: float) -> str:
    return f"{1000 * x:.3f}"


def _mm(x: float) -> str:
    return f"{x:.4f}"


def tracked_steps(run: Trajectory) -> int:
    """Steps before the first step that is not ok (all of them if none)."""
    stop = run.stop()
    return run.steps if stop is None else stop.step - 1


def max_errors(run: Trajectory, frame: str = GAZE) -> tuple[float, float]:
    """Largest gaze position (mm) and orientation (rad) error while the run was ok."""
    return run.tracking_error(frame).max_until(tracked_steps(run))


def near_limits(robot: Robot, q: np.ndarray, fraction: float = 0.05) -> list[str]:
    """Joints within ``fraction`` of their range of a limit (but not at it), with the margin."""
    out = []
    for j, name in enumerate(robot.joint_names):
        span = robot.upper[j] - robot.lower[j]
        lo, hi = q[j] - robot.lower[j], robot.upper[j] - q[j]
        unit = "mm" if robot.prismatic[j] else "rad"
        if 1e-6 < lo <= fraction * span:
            out.append(f"{name} {lo:.3g} {unit} above its lower limit")
        elif 1e-6 < hi <= fraction * span:
            out.append(f"{name} {hi:.3g} {unit} below its upper limit")
    return out


def rotate_view_figures(run: Trajectory) -> dict[str, float]:
    """Rotate-view on a deficient robot: rotation shortfall, gaze-centre shift, joint motion."""
    achieved = np.array([r.achieved for r in run.results])
    cmd = run.profile[:, 5]
    moved = np.abs(run.q - run.q0).max(axis=0)
    main = int(np.argmax(np.where(run.robot.prismatic, 0.0, moved)))
    rotary = ~run.robot.prismatic & (np.arange(run.robot.n) != main)
    des, ach = run.motion(GAZE)
    return {
        "shortfall_percent": float(100 * (1 - achieved[:, 5].sum() / cmd.sum())),
        "shift_per_step_mm": float(np.mean(np.linalg.norm(achieved[:, :3], axis=1))),
        "centre_shift_mm": float(np.max(np.linalg.norm(ach[:, :3], axis=1))),
        "final_rotation_rad": float(ach[-1, 5]),
        "desired_rotation_rad": float(des[-1, 5]),
        "main_joint": float(main),
        "main_motion": float(moved[main]),
        "other_rotary_rad": float(moved[rotary].max()) if rotary.any() else 0.0,
    }


def joint_motion_text(run: Trajectory, top: int = 3) -> str:
    """The joints that moved most over the run (largest |q - q0|, 1 mm weighed like 1 deg)."""
    moved = np.abs(run.q - run.q0).max(axis=0)
    weighed = np.where(run.robot.prismatic, moved * np.pi / 180, moved)
    order = np.argsort(-weighed)[:top]
    parts = []
    for j in order:
        unit = "mm" if run.robot.prismatic[j] else "rad"
        parts.append(f"{run.robot.joint_names[j]} {moved[j]:.3g} {unit}")
    return ", ".join(parts)


def control_rates(runs: dict[tuple[str, str], Trajectory]) -> dict[tuple[str, str], tuple[float, float]]:
    """(median step time s, median solve time s) per run, from the runs' own timings."""
    return {
        key: (statistics.median(run.step_times.tolist()), statistics.median(run.solve_times.tolist()))
        for key, run in runs.items()
    }


def baseline_findings(rep: Reproduction) -> list[str]:
    """What the baseline table shows, as sentences built from the audits (one bullet each)."""
    out = ["ccmc's errors are over its ok steps; the baseline never stops, it has no way to say no.", ""]
    broke = [(t, r, a) for (t, r, kind), a in rep.audits.items() if kind == "pinv" and a.joint_limit_steps]
    if broke:
        text = "; ".join(f"{t} on {r}: {a.joint_limit_steps} steps, {a.worst_joint}" for t, r, a in broke)
        out.append(
            f"- Joint limits: the baseline leaves the joint ranges in {len(broke)} of {len(rep.runs)} runs "
            f"({text}): motion the robot cannot make. ccmc's runs: "
            f"{sum(a.joint_limit_steps for (_, _, k), a in rep.audits.items() if k == 'ccmc')} such steps."
        )
    else:
        out.append("- Joint limits: the baseline stays within the joint ranges in every run.")
    table = [(t, r, a) for (t, r, kind), a in rep.audits.items() if kind == "pinv" and a.constraint_steps]
    if table:
        text = "; ".join(f"{t} on {r}: {a.constraint_steps} steps ({a.worst_constraint})" for t, r, a in table)
        out.append(f"- Table I / locks: the baseline violates them in {text}.")
    else:
        out.append(
            "- Table I / locks: the baseline meets them at every step's linearization: on the 8-axis robot it "
            "executes each linearized command exactly (J dq = dx), and on the 5-axis robot Table I has no "
            "accuracy constraints and the baseline does not use the locked axes."
        )
    better = [
        t
        for t in TASKS
        if max_errors(rep.baseline[t, REDUNDANT_ROBOT])[0] < max_errors(rep.runs[t, REDUNDANT_ROBOT])[0]
    ]
    if better:
        out.append(
            "- Drift: on the 8-axis robot the baseline drifts less than ccmc in incremental mode "
            f"({', '.join(better)}): "
            "ccmc's optimum uses the slack Table I allows each step in the low-weight DOF, and the slack adds up. "
            "Closed-loop mode removes that drift (above)."
        )
    worst = max(TASKS, key=lambda t: max_errors(rep.baseline[t, DEFICIENT_ROBOT])[1])
    b_pos, b_rot = max_errors(rep.baseline[worst, DEFICIENT_ROBOT])
    c_pos, c_rot = max_errors(rep.runs[worst, DEFICIENT_ROBOT])
    out.append(
        f"- Priorities: on the 5-axis robot the baseline's least squares weighs 1 mm like 1 rad, with no say in "
        f"which DOF give way. In {worst} its orientation error reaches {_mrad(b_rot)} mrad with a position error "
        f"of {_mm(b_pos)} mm; ccmc, with Table I's weights, {_mrad(c_rot)} mrad and {_mm(c_pos)} mm."
    )
    return out


def render_report(rep: Reproduction, *, plot: bool = True) -> str:
    """report.md for a :class:`Reproduction`."""
    from ccmc import __version__

    red, dfc = REDUNDANT_ROBOT, DEFICIENT_ROBOT
    first = rep.runs[TASKS[0], red]
    option = "" if rep.steps is None else f" --steps {rep.steps}"
    lines = [
        "# Section V reproduced",
        "",
        f"Written by `ccmc reproduce --out {rep.out}{option}` (ccmc {__version__}, backend "
        f"`{first.backend}`, Python {platform.python_version()}, {platform.machine()}). Every figure below "
        "was measured in that one run. Runs start at q = 0 and follow each task file's `protocol` "
        "(100 uniform steps, incremental mode as in the paper). Errors are those of the gaze frame "
        "against its desired pose (the integrated commands), taken with forward kinematics.",
        "",
    ]
    if rep.steps is not None:
        lines += [
            f"**A quick look: {rep.steps} steps per run instead of the protocols'.** The paper's claims are "
            "about the full runs; run without --steps for them.",
            "",
        ]
    if plot:
        lines += ["![Fig. 3](fig3.png)", ""]
    lines += [
        "## Tracking (constrained controller, incremental mode)",
        "",
        "| task | robot | ok | infeasible | other | max position error (mm) | max orientation error (mrad) "
        "| Table I / lock violations | stopped |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for t in TASKS:
        for r in ROBOTS:
            run = rep.runs[t, r]
            counts = run.status_counts
            ok, inf = counts.get("ok", 0), counts.get("infeasible", 0)
            pos, rot = max_errors(run)
            stop = run.stop()
            aud = rep.audits.get((t, r, "ccmc"))
            viol = "" if aud is None else str(aud.constraint_steps + aud.joint_limit_steps)
            lines.append(
                f"| {t} | {r} | {ok} | {inf} | {run.steps - ok - inf} | {_mm(pos)} | {_mrad(rot)} | {viol} "
                f"| {'no' if stop is None else f'step {stop.step}'} |"
            )
    lines += [
        "",
        "Errors are the largest over the steps before a run stopped. On the 8-axis robot they are the "
        "drift of incremental mode: each step may use its Table I slack (in translate-gaze, 0.001 rad of "
        "rotation) in the same direction, and the linearization error adds up. See the closed-loop section for the "
        "same runs without drift.",
        "",
        "### Where and why runs stopped",
        "",
    ]
    stopped = False
    for t in TASKS:
        for r in ROBOTS:
            run = rep.runs[t, r]
            stop = run.stop()
            if stop is None:
                continue
            stopped = True
            after = run.dq[stop.step - 1 :]
            moved_after = float(np.max(np.abs(after))) if len(after) else 0.0
            later = run.statuses[stop.step - 1 :]
            lines.append(f"- **{t} on {r}**: ok for steps 1-{stop.step - 1}; {stop.describe()}.")
            near = near_limits(run.robot, stop.q)
            if near:
                lines.append(f"  Close to a limit at that step: {', '.join(near)}.")
            summary = ", ".join(f"{s} {later.count(s)}" for s in sorted(set(later)))
            lines.append(
                f"  Steps {stop.step}-{run.steps}: {summary}; largest joint motion on those steps: {moved_after:g}."
            )
    if not stopped:
        lines.append("- every run was ok at every step.")

    lines += [
        "",
        "## Closed-loop mode on the 8-axis robot",
        "",
        "The desired gaze pose is integrated from the commands and each step commands the remaining error "
        f"(`ccmc simulate ... --mode closed-loop`). Target: within {CLOSED_LOOP_TARGET[0]} mm and "
        f"{1000 * CLOSED_LOOP_TARGET[1]:g} mrad of the desired gaze pose while the run is ok.",
        "",
        "| task | ok | max position error (mm) | max orientation error (mrad) | within target | stopped |",
        "|---|---|---|---|---|---|",
    ]
    for t in TASKS:
        run = rep.closed_loop[t]
        pos, rot = max_errors(run)
        within = pos <= CLOSED_LOOP_TARGET[0] and rot <= CLOSED_LOOP_TARGET[1]
        stop = run.stop()
        lines.append(
            f"| {t} | {run.ok_steps} | {_mm(pos)} | {_mrad(rot)} | {'yes' if within else 'NO'} "
            f"| {'no' if stop is None else stop.describe()} |"
        )

    lines += [
        "",
        "## The pseudoinverse baseline (eq. 1)",
        "",
        "`dq = J+ dx + (I - J+ J) z` for the command frame, `z` the gradient of a joint-centring criterion "
        "(`ccmc simulate ... --controller pinv`), on the same runs. It checks no constraint, so every step "
        "moves; the audit re-evaluates each step against the task's hard constraints at that step's "
        f"linearization (tolerance {VERIFY_TOL:g}) and the joint limits from q.",
        "",
        "| task | robot | controller | max position error (mm) | max orientation error (mrad) "
        "| steps outside joint limits | steps violating Table I / locks | worst |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for t in TASKS:
        for r in ROBOTS:
            for kind, run in (("ccmc", rep.runs[t, r]), ("pinv", rep.baseline[t, r])):
                aud = rep.audits.get((t, r, kind))
                pos, rot = max_errors(run)
                if aud is None:
                    continue
                worst = "; ".join(w for w in (aud.worst_joint, aud.worst_constraint) if w) or "-"
                lines.append(
                    f"| {t} | {r} | {kind} | {_mm(pos)} | {_mrad(rot)} | {aud.joint_limit_steps} "
                    f"| {aud.constraint_steps} | {worst} |"
                )
    lines += ["", *baseline_findings(rep), ""]

    base_run = rep.runs[TUNED_TASK, dfc]
    d, tu = rotate_view_figures(base_run), rotate_view_figures(rep.tuned)
    names = base_run.robot.joint_names
    lines += [
        f"## {TUNED_TASK} on {dfc}: how close Table I's weights come, and tuning",
        "",
        "The paper says the 5-axis robot tracks rotate-view exactly (camera rotation alone). With Table I's "
        "weights it does not quite: the joint-motion objective (L) competes with the low gaze-translation "
        "weight (L x pi/180), so the optimum spreads the motion over several joints.",
        "",
        "| joint weights | rotation shortfall per step | gaze-centre shift per step (linearized) "
        "| gaze-centre shift over the run | gaze rotation at the end (rad) | joints that moved most |",
        "|---|---|---|---|---|---|",
    ]
    for label, f, run in (("Table I (L = 0.1)", d, base_run), (f"{TUNED_WEIGHT:g} (100x lower)", tu, rep.tuned)):
        lines.append(
            f"| {label} | {f['shortfall_percent']:.3f}% | {f['shift_per_step_mm']:.4f} mm "
            f"| {f['centre_shift_mm']:.4f} mm | {f['final_rotation_rad']:.5f} of {f['desired_rotation_rad']:.5f} "
            f"| {joint_motion_text(run)} |"
        )
    lines += [
        "",
        "Lowering the joint weights 100x (`Controller.set_weights('joints', 0.001)`) makes the exact motion the "
        f"optimum, predictably, as Section VI says: {names[int(tu['main_joint'])]} does the rotating "
        f"({tu['main_motion']:.5f} rad), no other rotary joint moves more than {tu['other_rotary_rad']:.4g} rad "
        f"over the run, and the gaze centre stays within {tu['centre_shift_mm']:.4f} mm of where it started. "
        "(The locked base axes may still use their band of 0.0001 mm per step.)",
        "",
        "## Control rate (Table II style)",
        "",
        "Median time of one control step (`StepResult.step_time`: FK, Jacobians, parameter update, solve, "
        "check) over each run's steps above, in this process; rate = 1 / median. The paper's figures are a "
        "33 MHz and a 66 MHz 486.",
        "",
        "| task | 5 axes (Hz) | 8 axes (Hz) | 5 axes median solve (ms) | 8 axes median solve (ms) "
        "| paper 33 MHz 5 / 8 axes (Hz) | paper 66 MHz 5 / 8 axes (Hz) |",
        "|---|---|---|---|---|---|---|",
    ]
    rates = control_rates(rep.runs)
    for t in TASKS:
        s5, v5 = rates[t, dfc]
        s8, v8 = rates[t, red]
        p = PAPER_TABLE_II.get(t, (float("nan"),) * 4)
        lines.append(
            f"| {t} | {1 / s5:.0f} | {1 / s8:.0f} | {1000 * v5:.2f} | {1000 * v8:.2f} "
            f"| {p[0]} / {p[1]} | {p[2]} / {p[3]} |"
        )
    lines += [
        "",
        "## Files",
        "",
        "- `fig3.png`: gaze-frame motion from the start, per task; desired dotted, task-deficient dashed, "
        "task-redundant solid."
        if plot
        else "- (fig3.png not drawn: --no-plot)",
        "- `<task>_<robot>.csv` (+ `.json`): the constrained controller's runs; `pinv/`: the baseline; "
        "`closed-loop/`: the closed-loop runs; `tuning/`: the rotate-view tuning run.",
        "",
    ]
    return "\n".join(lines)
