"""``ccmc replay``: check a step log (``ccmc simulate --log``, ``ccmc teleop --log``), re-run it, report any
difference."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ccmc.cli.app import BACKEND_CHOICES, EXIT_FAILED, app, choices, cli_errors, failed_on, read_key


@app.command()
def replay(
    log: Annotated[
        Path,
        typer.Argument(metavar="LOG", help="step log (JSON lines) written by ccmc simulate --log or ccmc teleop --log"),
    ],
    backend: Annotated[
        str | None,
        typer.Option(metavar=choices(BACKEND_CHOICES), help="solve with this backend instead of the logged one"),
    ] = None,
    robot: Annotated[
        str | None, typer.Option("--robot", metavar="FILE", help="robot file instead of the logged one")
    ] = None,
    task: Annotated[
        str | None, typer.Option("--task", metavar="FILE", help="task file instead of the logged one")
    ] = None,
    tol: Annotated[
        float, typer.Option("--tol", metavar="X", help="accept dq differences up to this (mm, rad); 0: bit-exact")
    ] = 0.0,
    allow_unproven: Annotated[
        bool,
        typer.Option(
            "--allow-unproven",
            help="replay a log that cannot prove it is complete (no closing record: truncated, or the run "
            "crashed; or format 1); the report says so",
        ),
    ] = False,
    key_file: Annotated[
        Path | None, typer.Option("--key-file", metavar="FILE", help="the key of a log chained with HMAC-SHA256")
    ] = None,
) -> None:
    """Check a step log, then re-run every step of it.

    The log is checked whole first; each step is re-run from its logged inputs.

    With the logged backend and ccmc version every dq must be bit-identical.

    Exit 0: the log is complete and intact and every step the same.

    Exit 3: a step differs, or the log is not whole (a line changed, missing, added or moved, no
    closing record), or a file it names changed since the run.

    Exit 2: the log, or a file it names, is malformed or unusable (file:line). Exit 1: a wrong
    option. The other codes: docs/cli.md.
    """
    from ccmc.errors import InputError
    from ccmc.steplog import LogIntegrityError
    from ccmc.steplog import replay as run_replay

    with cli_errors(), failed_on(LogIntegrityError):
        if not tol >= 0:
            raise InputError(f"--tol must be >= 0, got {tol}")
        key = read_key(key_file) if key_file is not None else None
        report = run_replay(
            log,
            backend=backend,
            robot_path=robot,
            task_path=task,
            tolerance=tol,
            allow_unproven=allow_unproven,
            key=key,
        )
        typer.echo(report.summary())
        if not report.identical:
            raise typer.Exit(EXIT_FAILED)
