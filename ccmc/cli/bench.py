"""``ccmc bench``: Table II of the paper (control rate per task and robot) on this machine."""

from __future__ import annotations

import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated, Any

import typer

from ccmc.cli.app import BACKEND_CHOICES, app, check_choice, check_count, check_input_file, choices, cli_errors

_STEPS = "timed steps per cell (default 1000), after 20 warm-up steps"
_TASK = "task name in tasks/ or a task file (repeatable; default: the four of Table II)"
_ROBOT = "robot name in robots/ or a robot file (repeatable; default: plrcm-distal, plrcm)"
_LEAN = "controller without the optional per-step checks (singular rows, FK of q + dq)"
_NUMPY = "the step's data and checks in numpy even with numba installed (Controller(..., compiled_loops=False))"


def check_name_or_file(option: str, value: str, folder: str) -> None:
    """A shipped name (``plrcm``, ``translate-gaze``: did you mean, if not) or a readable file."""
    from ccmc.bench import REPO

    path = Path(value)
    if path.suffix in (".yaml", ".yml") or os.path.lexists(path) or os.sep in value:
        check_input_file(path)
        return
    shipped = sorted(f.stem for f in (REPO / folder).glob("*.yaml"))
    check_choice(option, value, shipped)


@app.command()
def bench(
    steps: Annotated[int | None, typer.Option(metavar="N", help=_STEPS)] = None,
    backend: Annotated[
        str, typer.Option(metavar=choices([*BACKEND_CHOICES, "all"]), help="a backend, or all (the reference first)")
    ] = "all",
    task: Annotated[list[str] | None, typer.Option(metavar="NAME|FILE", help=_TASK)] = None,
    robot: Annotated[list[str] | None, typer.Option(metavar="NAME|FILE", help=_ROBOT)] = None,
    lean: Annotated[bool, typer.Option(help=_LEAN)] = False,
    numpy_only: Annotated[bool, typer.Option("--numpy", help=_NUMPY)] = False,
    as_json: Annotated[bool, typer.Option("--json", help="machine-readable output (seconds, Hz)")] = False,
) -> None:
    """Table II on this machine: control rate per task, backend.

    Times the Section V protocol: rate (Hz), median and p99 full-step time, compile time. Each
    row is printed as it is measured (a progress bar on a terminal).
    """
    with cli_errors():
        from ccmc.backends import BACKENDS
        from ccmc.bench import (
            LEAN,
            TABLE_II_ROBOTS,
            TABLE_II_TASKS,
            BenchCell,
            TableWriter,
            machine,
            table_header,
            table_ii,
            to_json,
        )
        from ccmc.limits import MAX_STEPS
        from ccmc.output import strict_json

        check_count("--steps", steps, at_most=MAX_STEPS)
        check_choice("--backend", backend, [*BACKENDS, "all"])  # before any file is read
        for name in task or []:
            check_name_or_file("--task", name, "tasks")
        for name in robot or []:
            check_name_or_file("--robot", name, "robots")
        options = {
            **(LEAN if lean else {}),
            **({"compiled_loops": False} if numpy_only else {}),
        } or None
        tasks, robots = task or list(TABLE_II_TASKS), robot or list(TABLE_II_ROBOTS)
        if as_json:
            with _progress() as progress:
                cells = table_ii(backend, steps, tasks, robots, options=options, on_start=progress.start)
            typer.echo(strict_json(to_json(cells, options)))
            return
        info = machine()
        typer.echo(f"machine: {info['cpu']}, {info['cores']} cores, Python {info['python']}, numpy {info['numpy']}")
        chosen = (("--lean", lean), ("--numpy", numpy_only))
        flags = "".join(f"; {name}" for name, on in chosen if on)
        typer.echo("speedup: reference (cvxpy) median / this backend's median, same run" + flags)
        typer.echo(
            "path: compiled (numba loops) | numpy (the same arithmetic in numpy);"
            " exact: steps answered by the KKT-checked shortcut"
        )
        writer = TableWriter()
        for line in table_header():
            typer.echo(line)
        with _progress() as progress:

            def on_cell(cell: BenchCell, done: int, total: int) -> None:
                row = writer.row(cell)
                if row is not None:
                    progress.print(row)

            table_ii(backend, steps, tasks, robots, options=options, on_cell=on_cell, on_start=progress.start)
        for line in writer.footer():
            typer.echo(line)


class _Progress:
    """A progress bar on stderr while the cells run, when stderr is a terminal; rows go above it."""

    def __init__(self, bar: Any = None) -> None:
        self.bar = bar
        self.job: Any = None

    def start(self, task: str, robot: str, backend: str, index: int, total: int) -> None:
        if self.bar is None:
            return
        if self.job is None:
            self.job = self.bar.add_task("", total=total)
        self.bar.update(self.job, completed=index, description=f"{task} on {robot}, {backend}")

    def print(self, line: str) -> None:
        typer.echo(line)  # stdout; on a terminal with the bar, rich shows it above the bar


@contextmanager
def _progress() -> Iterator[_Progress]:
    from rich.console import Console

    console = Console(stderr=True)
    if not console.is_terminal:
        yield _Progress()
        return
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    # stdout to a file or pipe gets the rows alone; stdout on the terminal goes above the bar
    redirect = sys.stdout.isatty()
    with Progress(*columns, console=console, transient=True, redirect_stdout=redirect) as bar:
        yield _Progress(bar)
