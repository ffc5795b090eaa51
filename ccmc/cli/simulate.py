"""``ccmc simulate``: run a task on a robot, write the run's CSV (+ JSON sidecar) and a plot."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from ccmc.cli.app import (
    BACKEND_CHOICES,
    CONTROLLER_CHOICES,
    MODE_CHOICES,
    app,
    check_choice,
    check_count,
    check_input_file,
    choices,
    cli_errors,
)
from ccmc.cli.fk import parse_vector
from ccmc.errors import InputError

if TYPE_CHECKING:
    from ccmc.kinematics.transforms import Array
    from ccmc.output import Outputs
    from ccmc.result import StepResult
    from ccmc.robot import Robot
    from ccmc.simulate import StepCallback, Trajectory
    from ccmc.steplog import StepLog
    from ccmc.task_file import Task

PROGRESS_MIN_STEPS = 200
"""Runs at least this long show a progress bar on a terminal (unless --quiet)."""


def stop_reporter(echo: Any) -> Any:
    """An ``on_step`` callback that reports each step where the run stops being ok."""
    state = {"ok": True}

    def on_step(step: int, q_before: Array, command: Array, result: StepResult) -> None:
        if result.ok:
            state["ok"] = True
            return
        if state["ok"]:
            message = result.message
            if result.blocking and "; blocking: " in message:
                message = message.split("; blocking: ")[0]  # the rows follow, one a line
            echo(f"step {step}: {result.status}: {message}" if message else f"step {step}: {result.status}")
            for row in result.blocking:
                echo(f"  blocking: {row}")
        state["ok"] = False

    return on_step


def chain_callbacks(*callbacks: Any) -> Any:
    """One ``on_step`` calling each given callback (None entries are skipped)."""
    active = [c for c in callbacks if c is not None]

    def on_step(step: int, q_before: Array, command: Array, result: StepResult) -> None:
        for c in active:
            c(step, q_before, command, result)

    return on_step


@app.command()
def simulate(
    task: Annotated[str, typer.Argument(help="task file (YAML)")],
    robot: Annotated[str, typer.Option("--robot", metavar="FILE", help="robot file (YAML)")],
    out: Annotated[
        Path,
        typer.Option("--out", metavar="FILE", help="CSV to write, one row per step; a .json sidecar goes beside it"),
    ],
    steps: Annotated[
        int | None, typer.Option(metavar="N", help="number of steps (default: the task's protocol)")
    ] = None,
    command: Annotated[
        str | None,
        typer.Option(metavar="X,Y,Z,RX,RY,RZ", help="per-step command in mm, rad (default: the task's protocol)"),
    ] = None,
    mode: Annotated[
        str, typer.Option(metavar=choices(MODE_CHOICES), help="incremental (the paper's) or closed-loop")
    ] = "incremental",
    controller: Annotated[
        str, typer.Option(metavar=choices(CONTROLLER_CHOICES), help="ccmc (constrained) or pinv (the eq. 1 baseline)")
    ] = "ccmc",
    backend: Annotated[
        str | None,
        typer.Option(
            metavar=choices(BACKEND_CHOICES), help="solver backend of the ccmc controller (default: clarabel)"
        ),
    ] = None,
    plot: Annotated[
        Path | None,
        typer.Option("--plot", metavar="FILE", help="also draw desired vs achieved motion (.png, .pdf, .svg, ...)"),
    ] = None,
    plot_frame: Annotated[
        str | None, typer.Option(metavar="FRAME", help="frame to plot (default: the command frame)")
    ] = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="print nothing but errors")] = False,
    log: Annotated[
        Path | None, typer.Option("--log", metavar="FILE", help="also write a step log (JSON lines) to replay")
    ] = None,
    view: Annotated[
        Path | None,
        typer.Option("--view", metavar="FILE", help="also write the run's 3-D view (one HTML file, docs/view.md)"),
    ] = None,
) -> None:
    """Run TASK on a robot from its home pose and record every step.

    Every output (--out and its sidecar, --log, --plot, --view) is checked before the run and written
    whole or not at all: a failure leaves no partial file and keeps a previous one.
    """
    with cli_errors():
        from ccmc.backends import BACKENDS
        from ccmc.limits import MAX_STEPS
        from ccmc.output import Outputs
        from ccmc.robot_file import load_robot
        from ccmc.simulate import CONTROLLERS, MODES, POSE_DOFS, sidecar_path
        from ccmc.task_file import load_task

        # the command line first: nothing is read or written for a wrong option
        check_choice("--mode", mode, MODES)
        check_choice("--controller", controller, CONTROLLERS)
        if backend is not None:
            check_choice("--backend", backend, BACKENDS)
        check_count("--steps", steps, at_most=MAX_STEPS)
        cmd = parse_vector(command, "--command", POSE_DOFS, "mm, rad") if command is not None else None
        if log is not None and controller != "ccmc":
            raise InputError("--log needs a ccmc Controller (the log records its problem data); drop --controller pinv")
        if plot is not None:
            from ccmc.plots import check_plot_path

            check_plot_path(plot, "--plot")
        # the input files
        check_input_file(robot)
        check_input_file(task)
        r = load_robot(robot)
        t = load_task(task)
        if t.spec.stages:
            _check_staged(t, steps, mode, controller, log)
        if plot_frame is not None:
            r.check_frame(plot_frame)
        # the outputs, before the run: a target that cannot be written fails now
        with Outputs(protect=[task, robot]) as outs:
            if outs.add(out, "--out"):  # a file (not a stream): its sidecar goes beside it
                if sidecar_path(out) == out:
                    raise InputError(f"--out {out}: the run's JSON sidecar would be the same file; name the CSV *.csv")
                outs.add(sidecar_path(out), "the --out sidecar")
            if log is not None:
                outs.add(log, "--log")
            if plot is not None:
                outs.add(plot, "--plot")
            if view is not None:
                outs.add(view, "--view")
            run, steplog = _run(r, t, steps, cmd, mode, controller, backend, log, outs, quiet)
            written = [str(p) for p in run.write(out, outputs=outs)]
            if steplog is not None:
                with outs.writing(log):  # type: ignore[arg-type]
                    steplog.close()
                written.append(str(log))
            if plot is not None:
                from ccmc.plots import plot_run

                plot_run(run, plot, frame=plot_frame, outputs=outs)
                written.append(str(plot))
            if view is not None:
                from ccmc.view import write_html

                write_html(run, view, outputs=outs)
                written.append(str(view))
            outs.commit()
        _summary(run, mode, controller, written, quiet)


def _check_staged(t: Task, steps: int | None, mode: str, controller: str, log: Path | None) -> None:
    """A staged task runs its stages (ccmc.simulate.simulate_stages): the options it cannot take."""
    from ccmc.simulate import stage_step_cap

    why = f"task '{t.name}' is staged (its stages run in order, ccmc.stages.StagedController)"
    if mode != "incremental":
        raise InputError(f"{why}: its goal stages steer by the measured pose already; drop --mode {mode}")
    if controller != "ccmc":
        raise InputError(f"{why}: its stages need the ccmc controller; drop --controller {controller}")
    if log is not None:
        raise InputError(f"{why}: a step log records one controller, not its stages; drop --log")
    if steps is None and stage_step_cap(t) is None:
        open_ended = next(s.name for s in t.spec.stages if s.steps is None)
        raise InputError(f"{why}: stage '{open_ended}' has no steps (it ends on until alone); give --steps N")


def _run(
    r: Robot,
    t: Task,
    steps: int | None,
    cmd: Array | None,
    mode: str,
    controller: str,
    backend: str | None,
    log: Path | None,
    outs: Outputs,
    quiet: bool,
) -> tuple[Trajectory, StepLog | None]:
    """Build the controller (and the step log in its temporary file) and run; progress on stderr."""
    from ccmc.simulate import simulate as run_simulation

    ctrl: Any = controller
    steplog = None
    logger = None
    if log is not None:  # the log needs the controller object: build it here (ccmc only)
        from ccmc.simulate import make_controller
        from ccmc.steplog import StepLog

        ctrl = make_controller(controller, r, t, backend)
        with outs.writing(log) as where:
            steplog = StepLog(where, ctrl)
        logger = outs.guard(log, steplog.on_step)
    n_steps = steps if steps is not None else (t.spec.protocol.steps if t.spec.protocol else None)
    if t.spec.stages:
        from ccmc.simulate import stage_step_cap

        n_steps = steps if steps is not None else stage_step_cap(t)
    echo = (lambda _text: None) if quiet else typer.echo
    show_bar = not quiet and n_steps is not None and n_steps >= PROGRESS_MIN_STEPS

    def go(on_step: StepCallback) -> Trajectory:
        if t.spec.stages:
            from ccmc.simulate import simulate_stages

            return simulate_stages(r, t, steps=steps, command=cmd, backend=backend, on_step=on_step)
        return run_simulation(
            r, t, steps=steps, command=cmd, mode=mode, controller=ctrl, backend=backend, on_step=on_step
        )

    if show_bar:
        from rich.console import Console

        console = Console(stderr=True)
        show_bar = console.is_terminal  # a log file or a pipe gets no bar (and no blank line after it)
    if show_bar:
        from rich.progress import Progress

        with Progress(console=console, transient=True) as bar:
            job = bar.add_task(f"{t.name} on {r.name}", total=n_steps)

            def advance(step: int, q_before: Array, command: Array, result: StepResult) -> None:
                bar.update(job, completed=step)

            def say(text: str) -> None:
                bar.console.print(text, markup=False, highlight=False)

            return go(chain_callbacks(advance, stop_reporter(say), logger)), steplog
    return go(chain_callbacks(stop_reporter(echo), logger)), steplog


def _summary(run: Trajectory, mode: str, controller: str, written: list[str], quiet: bool) -> None:
    if quiet:
        return
    import numpy as np

    err = run.tracking_error()
    stop = run.stop()
    tracked = run.steps if stop is None else stop.step - 1
    pos, rot = err.max_until(tracked)
    counts = ", ".join(f"{k} {v}" for k, v in run.status_counts.items())
    median_ms = 1000 * float(np.median(run.step_times))
    typer.echo(f"{run.task.name} on {run.robot.name}: {run.steps} steps ({counts}), {mode}, controller {controller}")
    span = f"steps 1-{tracked}" if stop is not None else "all steps"
    typer.echo(
        f"{run.command_frame} tracking error, {span}: max {pos:.4f} mm, {1000 * rot:.3f} mrad; "
        f"after step {run.steps}: {err.position[-1]:.4f} mm, {1000 * err.rotation[-1]:.3f} mrad"
    )
    if run.stage_names is not None:
        spans = ", ".join(f"{name} (steps {a}-{b})" for name, a, b in run.stage_spans())
        typer.echo(f"stages: {spans or 'none run'}; {'finished' if run.finished else 'the last stage had not ended'}")
    typer.echo(f"median step time {median_ms:.2f} ms")
    typer.echo(f"wrote {', '.join(written)}")
