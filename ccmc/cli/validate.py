"""``ccmc validate``: check robot and task files, for a lab's CI and pre-commit."""

from __future__ import annotations

from typing import Annotated

import typer

from ccmc.cli.app import app


@app.command()
def validate(
    paths: Annotated[list[str], typer.Argument(help="robot/task files, or directories of *.yaml")],
    robot: Annotated[str | None, typer.Option(help="also compile each task against this robot file")] = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="print only errors")] = False,
) -> None:
    """Exit 0 when every file is valid; otherwise print one file:line:col line per error, exit 1."""
    from ccmc.validate import validate_paths

    report = validate_paths(paths, robot)
    for issue in report.issues:
        typer.echo(str(issue))
    if not report.checked and report.ok:
        typer.echo("error: no files to check", err=True)
        raise typer.Exit(1)
    if not quiet:
        bad = len({i.file for i in report.issues})
        typer.echo(f"{len(report.checked)} file(s) checked, {bad} with errors", err=True)
    if not report.ok:
        raise typer.Exit(1)
