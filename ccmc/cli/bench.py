"""``ccmc bench``: Table II of the paper (control rate per task and robot) on this machine."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Annotated

import typer

from ccmc.cli.app import app, check_choice, check_count, check_input_file, cli_errors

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
    steps: Annotated[int | None, typer.Option(help=_STEPS)] = None,
    backend: Annotated[str, typer.Option(help="backend name, or 'all' (reference first)")] = "all",
    task: Annotated[list[str] | None, typer.Option(help=_TASK)] = None,
    robot: Annotated[list[str] | None, typer.Option(help=_ROBOT)] = None,
    lean: Annotated[bool, typer.Option(help=_LEAN)] = False,
    numpy_only: Annotated[bool, typer.Option("--numpy", help=_NUMPY)] = False,
    as_json: Annotated[bool, typer.Option("--json", help="machine-readable output (seconds, Hz)")] = False,
) -> None:
    """Time the Section V protocol: rate (Hz), median and p99 full-step time, compile time."""
    with cli_errors():
        from ccmc.backends import BACKENDS
        from ccmc.bench import (
            LEAN,
            TABLE_II_ROBOTS,
            TABLE_II_TASKS,
            format_table,
            machine,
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
        cells = table_ii(backend, steps, task or TABLE_II_TASKS, robot or TABLE_II_ROBOTS, options=options)
        if as_json:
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
        typer.echo(format_table(cells))
