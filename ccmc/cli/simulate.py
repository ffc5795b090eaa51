"""``ccmc simulate``: run a task on a robot, write the run's CSV (+ JSON sidecar) and a plot."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import numpy as np
import typer

from ccmc.cli.app import app, cli_errors
from ccmc.cli.fk import parse_vector
from ccmc.errors import InputError
from ccmc.kinematics.transforms import Array
from ccmc.result import StepResult

if TYPE_CHECKING:
    from ccmc.simulate import StepCallback, Trajectory

PROGRESS_MIN_STEPS = 200
"""Runs at least this long show a progress bar (unless --quiet)."""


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
    robot: Annotated[str, typer.Option("--robot", help="robot file (YAML)")],
    out: Annotated[Path, typer.Option("--out", help="CSV to write, one row per step; a .json sidecar goes beside it")],
    steps: Annotated[int | None, typer.Option(help="number of steps (default: the task's protocol)")] = None,
    command: Annotated[
        str | None, typer.Option(help="per-step command x,y,z,rx,ry,rz in mm, rad (default: the task's protocol)")
    ] = None,
    mode: Annotated[str, typer.Option(help="incremental (the paper's) or closed-loop")] = "incremental",
    controller: Annotated[str, typer.Option(help="ccmc (constrained) or pinv (the eq. 1 baseline)")] = "ccmc",
    backend: Annotated[str | None, typer.Option(help="solver backend of the ccmc controller")] = None,
    plot: Annotated[Path | None, typer.Option("--plot", help="also draw desired vs achieved motion as PNG")] = None,
    plot_frame: Annotated[str | None, typer.Option(help="frame to plot (default: the command frame)")] = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="print nothing but errors")] = False,
    log: Annotated[Path | None, typer.Option("--log", help="also write a step log (JSON lines) to replay")] = None,
) -> None:
    """Run TASK on a robot from its home pose and record every step (Section V's loop)."""
    from ccmc.robot_file import load_robot
    from ccmc.simulate import CONTROLLERS, MODES
    from ccmc.simulate import simulate as run_simulation
    from ccmc.task import load_task

    with cli_errors():
        if mode not in MODES:
            raise InputError(f"--mode '{mode}' does not exist; modes: {', '.join(MODES)}")
        if controller not in CONTROLLERS:
            raise InputError(f"--controller '{controller}' does not exist; controllers: {', '.join(CONTROLLERS)}")
        if plot is not None:
            from ccmc.plots import require_matplotlib

            require_matplotlib()
        r = load_robot(robot)
        t = load_task(task)
        if plot_frame is not None:
            r.check_frame(plot_frame)
        cmd = None
        if command is not None:
            cmd = parse_vector(command, "--command")
            if cmd.shape != (6,):
                raise InputError(f"--command needs 6 numbers x,y,z,rx,ry,rz (mm, rad), got {len(cmd)}")
        ctrl: Any = controller
        steplog = None
        if log is not None:  # the log needs the controller object: build it here (ccmc only)
            from ccmc.simulate import make_controller
            from ccmc.steplog import StepLog

            ctrl = make_controller(controller, r, t, backend)
            steplog = StepLog(log, ctrl)
        logger = steplog.on_step if steplog is not None else None
        n_steps = steps if steps is not None else (t.spec.protocol.steps if t.spec.protocol else None)
        echo = (lambda _text: None) if quiet else typer.echo
        show_bar = not quiet and n_steps is not None and n_steps >= PROGRESS_MIN_STEPS
        def go(on_step: StepCallback) -> Trajectory:
            return run_simulation(
                r, t, steps=steps, command=cmd, mode=mode, controller=ctrl, backend=backend, on_step=on_step
            )

        if show_bar:
            from rich.console import Console
            from rich.progress import Progress

            with Progress(console=Console(stderr=True), transient=True) as bar:
                job = bar.add_task(f"{t.name} on {r.name}", total=n_steps)

                def advance(step: int, q_before: Array, command: Array, result: StepResult) -> None:
                    bar.update(job, completed=step)

                def say(text: str) -> None:
                    bar.console.print(text, markup=False, highlight=False)

                run = go(chain_callbacks(advance, stop_reporter(say), logger))
        else:
            run = go(chain_callbacks(stop_reporter(echo), logger))
        csv_path, json_path = run.write(out)
        written = [str(csv_path), str(json_path)]
        if steplog is not None:
            steplog.close()
            written.append(str(log))
        if plot is not None:
            from ccmc.plots import plot_run

            plot_run(run, plot, frame=plot_frame)
            written.append(str(plot))
        err = run.tracking_error()
        stop = run.stop()
        tracked = run.steps if stop is None else stop.step - 1
        pos, rot = err.max_until(tracked)
        counts = ", ".join(f"{k} {v}" for k, v in run.status_counts.items())
        median_ms = 1000 * float(np.median(run.step_times))
        echo(f"{t.name} on {r.name}: {run.steps} steps ({counts}), {mode}, controller {controller}")
        span = f"steps 1-{tracked}" if stop is not None else "all steps"
        echo(
            f"{run.command_frame} tracking error, {span}: max {pos:.4f} mm, {1000 * rot:.3f} mrad; "
            f"after step {run.steps}: {err.position[-1]:.4f} mm, {1000 * err.rotation[-1]:.3f} mrad"
        )
        echo(f"median step time {median_ms:.2f} ms")
        echo(f"wrote {', '.join(written)}")
