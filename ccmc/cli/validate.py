"""``ccmc validate``: check robot and task files, for a lab's CI and pre-commit."""

from __future__ import annotations

from typing import TYPE_CHECKING, Annotated

import typer

from ccmc.cli.app import EXIT_SPEC, app, check_choice, cli_errors, input_file_problem, one_line

if TYPE_CHECKING:
    from ccmc.errors import SpecIssue
    from ccmc.validate import FileResult, ValidationReport

CACHED_NOTE = "nothing changed since an earlier run on these files: its findings (--no-cache: check again)"
"""What ``--verbose`` says when the report comes from the cache (ccmc/validate_cache.py)."""
FORMATS = ("text", "json", "github")
"""Output formats: one ``file:line:col: field: message`` line per problem, JSON, or GitHub Actions
annotations (``::error file=...,line=...,col=...::...``)."""

_ROBOT_HELP = (
    "a robot file every task must compile on (repeatable); without it, each task must compile on "
    "at least one of the robot files among PATHS"
)


@app.command()
def validate(
    paths: Annotated[list[str], typer.Argument(metavar="PATHS", help="robot/task files, or folders of *.yaml")],
    robot: Annotated[list[str] | None, typer.Option("--robot", metavar="FILE", help=_ROBOT_HELP)] = None,
    output_format: Annotated[
        str, typer.Option("--format", metavar="|".join(FORMATS), help="how to print the findings")
    ] = "text",
    verbose: Annotated[
        bool,
        typer.Option(
            "--verbose", "-v", help="check each task on every robot file among PATHS and list where it does not compile"
        ),
    ] = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="print only the errors (no summary)")] = False,
    no_cache: Annotated[
        bool,
        typer.Option(
            "--no-cache", help="check again even when nothing changed since a run on the same files (docs/cli.md)"
        ),
    ] = False,
) -> None:
    """Check robot and task files, and each task on the robots.

    Exit 0 when all is valid, 2 on any error (docs/cli.md).

    Every problem is one file:line:col line on stdout, then a summary. A task is checked
    without a robot (units, DOF names, list lengths, weight symbols), then on the robots: the
    --robot files (it must compile on each), else the robot files among PATHS (on at least
    one). With no robot at all, the summary says what was not checked. A run on files that
    have not changed since the last one reuses its report (--no-cache: check again).
    """
    with cli_errors():
        from ccmc.errors import InputError, SpecIssue
        from ccmc.validate import ValidationReport

        check_choice("--format", output_format, FORMATS)
        # a path that cannot be read is an error line like any other, and is not opened
        # (a FIFO without a writer would block, /dev/zero would never end)
        unreadable: list[FileResult] = []
        readable = []
        for path in paths:
            problem = input_file_problem(path, directory_ok=True)
            if problem is None:
                readable.append(path)
            else:
                unreadable.append(_unreadable(path, problem))
        robots, robot_problems = [], []
        for path in robot or []:
            problem = input_file_problem(path)
            if problem is None:
                robots.append(path)
            else:
                robot_problems.append(SpecIssue(path, 0, 0, "", problem))
        given = robots if robot else None
        cached = False
        if readable or robot:
            report, cached = _checked(readable, given, verbose, use_cache=not no_cache)
        else:
            report = ValidationReport()
        report.files[:0] = unreadable
        report.robot_issues[:0] = robot_problems
        if not report.files:
            raise InputError(f"no files to check: no *.yaml file in {', '.join(paths)}")
        if output_format == "json":
            from ccmc.output import strict_json
            from ccmc.validate import report_dict

            typer.echo(strict_json(report_dict(report)))
        else:
            github = output_format == "github"
            for issue in report.issues:
                typer.echo(_annotation("error", issue) if github else one_line(str(issue)))
            if verbose:
                for note in report.notes:
                    typer.echo(_annotation("notice", note) if github else one_line(f"note: {note}"))
                if cached and not github:
                    typer.echo(f"note: {CACHED_NOTE}")
            if not quiet:
                for line in summary(report, given=robot or []):
                    typer.echo(one_line(line))
        if report.issues:
            raise typer.Exit(EXIT_SPEC)


def _checked(
    paths: list[str], robots: list[str] | None, verbose: bool, *, use_cache: bool
) -> tuple[ValidationReport, bool]:
    """The report of checking ``paths`` (on ``robots``), and whether it came from the cache."""
    from ccmc.spec.files import recording
    from ccmc.validate import validate_paths
    from ccmc.validate_cache import ValidateCache

    cache = ValidateCache.for_run(paths, robots, verbose) if use_cache else None
    report = cache.load() if cache is not None else None
    if report is not None:
        return report, True
    with recording() as noted:
        report = validate_paths(paths, robots, every_pair=verbose)
    if cache is not None:
        cache.store(report, noted)
    return report, False


def _unreadable(path: str, problem: str) -> FileResult:
    from ccmc.errors import SpecIssue
    from ccmc.validate import FileResult

    return FileResult(path, "", (SpecIssue(path, 0, 0, "", problem),), readable=False)


def _plural(count: int, word: str) -> str:
    return f"{count} {word}{'' if count == 1 else 's'}"


def summary(report: ValidationReport, given: list[str]) -> list[str]:
    """The summary lines: what was checked and found, and what was not checked."""
    robots, tasks = len(report.robot_files), len(report.tasks)
    sweeps = sum(1 for f in report.files if f.kind == "sweep")
    bad = sum(1 for f in report.files if f.readable and not f.ok)
    counts = (_plural(robots, "robot"), _plural(tasks, "task"), _plural(sweeps, "sweep"))
    kinds = ", ".join(part for part in counts if not part.startswith("0"))
    line = f"{_plural(len(report.checked), 'file')} checked{f' ({kinds})' if kinds else ''}, {bad} with errors"
    if report.unreadable:
        line += f"; {_plural(len(report.unreadable), 'path')} could not be read"
    lines = [line]
    if report.robot_issues:
        lines.append("--robot: not every file given is a valid robot (above); tasks are checked on the valid ones")
    if not tasks:
        return lines
    passed = sum(1 for f in report.tasks if f.ok)
    if report.every_robot and report.robots:
        names = ", ".join(f"'{n}'" for n in report.robots)
        lines.append(f"tasks checked on {names} (--robot: each task must compile on each): {passed} of {tasks} do")
    elif report.robots:
        pairs = sum(len(f.robots_failed) for f in report.tasks if f.ok)
        text = (
            f"tasks checked on the {_plural(len(report.robots), 'valid robot file')} given (each task must compile on "
            f"one of them): {passed} of {tasks} do"
        )
        if not report.every_pair:
            text += " (--verbose: on which robots each does not)"
        elif pairs:
            verb = "does" if pairs == 1 else "do"
            text += f"; {_plural(pairs, 'task-robot pair')} {verb} not compile (the notes above)"
        lines.append(text)
    elif report.robot_issues:
        lines.append("tasks not checked on a robot: no --robot file given is a valid robot")
    else:
        lines.append(
            "tasks not checked on a robot (frame and joint names, joint-space sizes and units, when, passive "
            "joints, stage names): give robot files too (ccmc validate robots tasks) or --robot FILE"
        )
    return lines


def _escape(text: str, *, prop: bool = False) -> str:
    """A value for a GitHub Actions workflow command (``%``, CR, LF; and ``:`` ``,`` in a property)."""
    out = text.replace("%", "%25").replace("\r", "%0D").replace("\n", "%0A")
    return out.replace(":", "%3A").replace(",", "%2C") if prop else out


def _annotation(level: str, issue: SpecIssue) -> str:
    """``::error file=F,line=L,col=C,title=T::message`` (GitHub Actions shows it on the file's line)."""
    props = [f"file={_escape(issue.file, prop=True)}"]
    if issue.line:
        props += [f"line={issue.line}", f"col={issue.column}"]
    props.append(f"title={_escape(issue.field or 'ccmc validate', prop=True)}")
    message = f"{issue.field}: {issue.message}" if issue.field else issue.message
    return one_line(f"::{level} {','.join(props)}::{_escape(message)}")
