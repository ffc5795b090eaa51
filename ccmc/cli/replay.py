"""``ccmc replay``: re-run a step log (``ccmc simulate --log``) and report any difference."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ccmc.cli.app import app, cli_errors


@app.command()
def replay(
    log: Annotated[Path, typer.Argument(help="step log (JSON lines) written by ccmc simulate --log")],
    backend: Annotated[str | None, typer.Option(help="solve with this backend instead of the logged one")] = None,
    robot: Annotated[str | None, typer.Option("--robot", help="robot file instead of the logged path")] = None,
    task: Annotated[str | None, typer.Option("--task", help="task file instead of the logged path")] = None,
    tol: Annotated[float, typer.Option("--tol", help="accept dq differences up to this (mm, rad); 0: bit-exact")] = 0.0,
) -> None:
    """Re-run every step of LOG from its logged inputs; exit 1 if any step differs.

    With the logged backend and ccmc version every dq must be bit-identical.
    """
    from ccmc.errors import InputError
    from ccmc.steplog import replay as run_replay

    with cli_errors():
        if not tol >= 0:
            raise InputError(f"--tol must be >= 0, got {tol}")
        report = run_replay(log, backend=backend, robot_path=robot, task_path=task, tolerance=tol)
        typer.echo(report.summary())
        if not report.identical:
            raise typer.Exit(1)
