"""``ccmc reproduce``: Section V of the paper in one command (fig3.png, run CSVs, report.md)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from ccmc.cli.app import BACKEND_CHOICES, app, check_choice, check_count, choices, cli_errors

if TYPE_CHECKING:
    from ccmc.reproduce import Reproduction


@app.command()
def reproduce(
    out: Annotated[
        Path, typer.Option("--out", metavar="DIR", help="directory for fig3.png, report.md and the run CSVs")
    ],
    root: Annotated[
        Path | None,
        typer.Option(
            metavar="DIR", help="directory with tasks/ and robots/ (default: the current one, else the checkout)"
        ),
    ] = None,
    backend: Annotated[
        str | None,
        typer.Option(
            metavar=choices(BACKEND_CHOICES), help="solver backend of the ccmc controller (default: clarabel)"
        ),
    ] = None,
    steps: Annotated[
        int | None, typer.Option(metavar="N", help="steps per run instead of the protocols' (a quick look)")
    ] = None,
    plot: Annotated[bool, typer.Option("--plot/--no-plot", help="draw fig3.png (needs matplotlib)")] = True,
    view: Annotated[bool, typer.Option("--view/--no-view", help="write a 3-D view per run and index.html")] = True,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="print nothing but errors")] = False,
) -> None:
    """Section V of the paper: fig3.png, report.md and the run CSVs.

    Runs the four view tasks on the 8- and 5-axis PLRCM, the pinv baseline and the tuning experiment.

    --out is checked (created, written to) before the runs; every file is renamed into place
    after the last one is complete, so a failure leaves the folder as it was.
    """
    with cli_errors():
        from ccmc.backends import BACKENDS
        from ccmc.limits import MAX_STEPS
        from ccmc.output import prepare_directory
        from ccmc.reproduce import find_root
        from ccmc.reproduce import reproduce as run_reproduction

        if backend is not None:
            check_choice("--backend", backend, BACKENDS)
        check_count("--steps", steps, at_most=MAX_STEPS)
        if plot:
            from ccmc.plots import require_matplotlib

            require_matplotlib()
        find_root(root)
        prepare_directory(out, "--out")  # before the runs, after everything that could refuse them
        echo = (lambda _text: None) if quiet else typer.echo
        rep = run_reproduction(out, root=root, backend=backend, steps=steps, plot=plot, progress=echo, view=view)
        _summary(rep, echo)


def _summary(rep: Reproduction, echo: Callable[[str], None]) -> None:
    from ccmc.report import max_errors
    from ccmc.reproduce import CLOSED_LOOP_TARGET, TASKS

    for (task, robot), run in rep.runs.items():
        stop = run.stop()
        if stop is not None:
            echo(f"{task} on {robot}: {stop.describe()}")
    errors = [max_errors(run) for run in rep.closed_loop.values()]
    worst = (max((e[0] for e in errors), default=0.0), max((e[1] for e in errors), default=0.0))
    within = worst[0] <= CLOSED_LOOP_TARGET[0] and worst[1] <= CLOSED_LOOP_TARGET[1]
    echo(
        f"closed loop on the 8-axis robot: max gaze error {worst[0]:.4f} mm, {1000 * worst[1]:.3f} mrad over "
        f"{len(TASKS)} tasks ({'within' if within else 'OUTSIDE'} the {CLOSED_LOOP_TARGET[0]} mm / "
        f"{1000 * CLOSED_LOOP_TARGET[1]:g} mrad target)"
    )
    echo(f"wrote {len(rep.files)} files to {rep.out}; read {rep.out / 'report.md'}")
