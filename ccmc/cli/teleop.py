"""``ccmc teleop``: the streaming teleoperation loop on stdin or UDP (a shell over TeleopLoop)."""

from __future__ import annotations

import sys
from typing import Annotated

import typer

from ccmc.backends import DEFAULT_BACKEND
from ccmc.cli.app import app, cli_errors
from ccmc.cli.fk import parse_vector


@app.command()
def teleop(
    task: Annotated[str, typer.Argument(help="task file (YAML)")],
    robot: Annotated[str, typer.Option(help="robot file (YAML)")],
    rate: Annotated[float, typer.Option(help="control rate (Hz); the loop never runs faster")] = 100.0,
    input_: Annotated[str, typer.Option("--input", help="stdin, or udp://127.0.0.1:PORT (port 0: any)")] = "stdin",
    timeout: Annotated[float, typer.Option(help="dead-man timeout (ms): zero motion without a fresh command")] = 250.0,
    q0: Annotated[str | None, typer.Option(help="start joints, comma-separated (mm, rad; default: home)")] = None,
    backend: Annotated[str, typer.Option(help="solver backend")] = DEFAULT_BACKEND,
    deadline: Annotated[
        float | None, typer.Option(help="step time budget (ms): a later step holds position (status deadline)")
    ] = None,
    max_cycles: Annotated[int | None, typer.Option(help="stop after this many cycles")] = None,
) -> None:
    """Read JSON-line commands, step the controller at a fixed rate, write one JSON line per cycle.

    Messages and output records: docs/teleop.md. Ends on {"stop": true}, end of input or Ctrl-C.
    """
    from ccmc.controller import Controller
    from ccmc.robot_file import load_robot
    from ccmc.task import load_task
    from ccmc.teleop import JsonLinesSink, TeleopLoop, open_source

    with cli_errors():
        r = load_robot(robot)
        budget = deadline / 1e3 if deadline is not None else None
        controller = Controller(r, load_task(task), backend, deadline=budget)
        start = parse_vector(q0, "--q0") if q0 is not None else None
        source = open_source(input_)
        try:
            sink = JsonLinesSink(sys.stdout, source, errors=sys.stderr)
            loop = TeleopLoop(
                controller, source, sink, rate_hz=rate, timeout_s=timeout / 1e3, q0=start, max_cycles=max_cycles
            )
            summary = loop.run()
        finally:
            source.close()
    if summary.reason == "output-closed":
        typer.echo("teleop: the output was closed; stopped", err=True)
        raise typer.Exit(1)
    if summary.reason == "interrupt":
        raise typer.Exit(130)
