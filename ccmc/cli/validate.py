"""``ccmc validate``: check robot and task files, for a lab's CI and pre-commit."""

from __future__ import annotations

from typing import Annotated

import typer

from ccmc.cli.app import EXIT_SPEC, app, cli_errors, input_file_problem, one_line


@app.command()
def validate(
    paths: Annotated[list[str], typer.Argument(help="robot/task files, or directories of *.yaml")],
    robot: Annotated[str | None, typer.Option(help="also compile each task against this robot file")] = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="print only errors")] = False,
) -> None:
    """Exit 0 when every file is valid; otherwise print one file:line:col line per error, exit 2.

    The error lines are the command's result and go to stdout; the count goes to stderr.
    """
    with cli_errors():
        from ccmc.errors import InputError, SpecIssue
        from ccmc.validate import ValidationReport, validate_paths

        # a path that cannot be read is an error line like any other, and is not opened
        # (a FIFO without a writer would block, /dev/zero would never end)
        unreadable = ValidationReport()
        readable = []
        for path in paths:
            problem = input_file_problem(path, directory_ok=True)
            if problem is None:
                readable.append(path)
            else:
                unreadable.checked.append(path)
                unreadable.issues.append(SpecIssue(path, 0, 0, "", problem))
        robot_problem = input_file_problem(robot) if robot is not None else None
        if robot is not None and robot_problem is not None:
            unreadable.issues.append(SpecIssue(robot, 0, 0, "", robot_problem))
            report = ValidationReport(checked=readable)  # nothing compiles without the robot
        else:
            report = validate_paths(readable, robot) if readable else ValidationReport()
        checked = unreadable.checked + report.checked
        issues = unreadable.issues + report.issues
        for issue in issues:
            typer.echo(one_line(str(issue)))
        if not checked:
            raise InputError(f"no files to check: no *.yaml file in {', '.join(paths)}")
        if not quiet:
            bad = len({i.file for i in issues})
            typer.echo(f"{len(checked)} file(s) checked, {bad} with errors", err=True)
        if issues:
            raise typer.Exit(EXIT_SPEC)
