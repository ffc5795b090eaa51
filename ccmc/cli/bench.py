"""``ccmc bench``: Table II of the paper (control rate per task and robot) on this machine."""

from __future__ import annotations

import json
from typing import Annotated

import typer

from ccmc.cli.app import app, cli_errors

_STEPS = "timed steps per cell (default 1000), after 20 warm-up steps"
_TASK = "task name in tasks/ or a task file (repeatable; default: the four of Table II)"
_ROBOT = "robot name in robots/ or a robot file (repeatable; default: plrcm-distal, plrcm)"
_LEAN = "controller without the optional per-step checks (singular rows, FK of q + dq)"
_PER_TERM = "the per-term path (each term sets its cvxpy Parameters; Controller(..., fused=False))"
_NUMPY = "the fast path in numpy even with numba installed (Controller(..., compiled_loops=False))"


@app.command()
def bench(
    steps: Annotated[int | None, typer.Option(help=_STEPS)] = None,
    backend: Annotated[str, typer.Option(help="backend name, or 'all' (reference first)")] = "all",
    task: Annotated[list[str] | None, typer.Option(help=_TASK)] = None,
    robot: Annotated[list[str] | None, typer.Option(help=_ROBOT)] = None,
    lean: Annotated[bool, typer.Option(help=_LEAN)] = False,
    per_term: Annotated[bool, typer.Option("--per-term", help=_PER_TERM)] = False,
    numpy_only: Annotated[bool, typer.Option("--numpy", help=_NUMPY)] = False,
    as_json: Annotated[bool, typer.Option("--json", help="machine-readable output (seconds, Hz)")] = False,
) -> None:
    """Time the Section V protocol: rate (Hz), median and p99 full-step time, compile time."""
    from ccmc.bench import LEAN, TABLE_II_ROBOTS, TABLE_II_TASKS, format_table, machine, table_ii, to_json
    from ccmc.errors import InputError

    with cli_errors():
        if steps is not None and steps < 1:
            raise InputError(f"--steps must be at least 1, got {steps}")
        options = {
            **(LEAN if lean else {}),
            **({"fused": False} if per_term else {}),
            **({"compiled_loops": False} if numpy_only else {}),
        } or None
        cells = table_ii(backend, steps, task or TABLE_II_TASKS, robot or TABLE_II_ROBOTS, options=options)
        if as_json:
            typer.echo(json.dumps(to_json(cells, options), indent=2))
            return
        info = machine()
        typer.echo(f"machine: {info['cpu']}, {info['cores']} cores, Python {info['python']}, numpy {info['numpy']}")
        chosen = (("--lean", lean), ("--per-term", per_term), ("--numpy", numpy_only))
        flags = "".join(f"; {name}" for name, on in chosen if on)
        typer.echo("speedup: reference (cvxpy) median / this backend's median, same run" + flags)
        typer.echo(
            "path: compiled (fast path, numba loops) | numpy (fast path) | per-term;"
            " exact: steps answered by the KKT-checked shortcut"
        )
        typer.echo(format_table(cells))
