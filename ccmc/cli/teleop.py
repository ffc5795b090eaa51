"""``ccmc teleop``: the streaming teleoperation loop on stdin or UDP (a shell over TeleopLoop)."""

from __future__ import annotations

import contextlib
import math
import os
import signal
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from ccmc.cli.app import (
    BACKEND_CHOICES,
    DEFAULT_BACKEND_CHOICE,
    EXIT_INTERNAL,
    EXIT_INTERRUPTED,
    EXIT_IO,
    app,
    choices,
    cli_errors,
    read_key,
)
from ccmc.cli.fk import parse_vector
from ccmc.errors import InputError
from ccmc.limits import MAX_MESSAGE_NUMBER, MAX_TELEOP_SECONDS

if TYPE_CHECKING:
    import numpy as np

    from ccmc.steplog import StepLog
    from ccmc.teleop import TeleopLoop


def check_options(rate: float, timeout_ms: float, deadline_ms: float | None, max_cycles: int | None) -> None:
    """Every numeric option finite and in its range, before anything is loaded; InputError otherwise."""
    from ccmc.teleop import check_timing

    try:
        check_timing(rate, timeout_ms / 1e3)
    except InputError as exc:
        raise InputError(f"--rate / --timeout: {exc}") from None
    if deadline_ms is not None and not (math.isfinite(deadline_ms) and 0 < deadline_ms <= MAX_TELEOP_SECONDS * 1e3):
        raise InputError(
            f"--deadline must be a step time budget in (0, {MAX_TELEOP_SECONDS * 1e3:g}] ms, got {deadline_ms}"
        )
    if max_cycles is not None and max_cycles < 1:
        raise InputError(f"--max-cycles must be >= 1, got {max_cycles}")


def parse_q0(text: str) -> np.ndarray:
    q = parse_vector(text, "--q0")
    if q.size and not (abs(q) <= MAX_MESSAGE_NUMBER).all():  # also false for NaN
        bound = f"{MAX_MESSAGE_NUMBER:.0e}".replace("e+", "e")
        raise InputError(f"--q0 must be finite numbers of magnitude at most {bound} (mm, rad)")
    return q


def check_log_target(log: Path, inputs: dict[str, Path | None]) -> None:
    """InputError if the step log would replace one of ``inputs`` (option -> file: the robot, the
    task, the key) or the file standard output or input is (the log's own checks, when it is
    opened, refuse directories, FIFOs and devices)."""
    try:
        target = os.stat(log)
    except (OSError, ValueError):
        return  # not there yet (or not a path: the log says so when it is opened)
    others: list[tuple[str, Any]] = [(name, path) for name, path in inputs.items() if path is not None]
    others += [("standard output", sys.stdout), ("standard input", sys.stdin)]
    for name, other in others:
        try:
            info = os.stat(other) if isinstance(other, Path) else os.fstat(other.fileno())
        except (OSError, ValueError, AttributeError):
            continue
        if (info.st_dev, info.st_ino) == (target.st_dev, target.st_ino):
            raise InputError(f"--log {log} is the file of {name}; give the session's log a file of its own")


@contextlib.contextmanager
def _interrupt_between_lines(loop: TeleopLoop) -> Iterator[None]:
    """Ctrl-C raises at once, as always, except while a step's log line and its record are being
    written: then just after both (TeleopLoop.interrupt), so that the log and the output agree."""
    previous: Any = None
    with contextlib.suppress(ValueError, OSError):  # not the main thread
        if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
            previous = signal.signal(signal.SIGINT, lambda *_: loop.interrupt())
    try:
        yield
    finally:
        if previous is not None:
            with contextlib.suppress(ValueError, OSError):
                signal.signal(signal.SIGINT, previous)


@contextlib.contextmanager
def _stop_on_sigterm(loop: TeleopLoop) -> Iterator[None]:
    """SIGTERM ends the loop at its next cycle, like a stop message (then the usual last records)."""
    previous: Any = None
    with contextlib.suppress(ValueError, OSError):  # not the main thread, or no such signal here
        previous = signal.signal(signal.SIGTERM, lambda *_: loop.request_stop())
    try:
        yield
    finally:
        if previous is not None:
            with contextlib.suppress(ValueError, OSError):
                signal.signal(signal.SIGTERM, previous)


def _silence_stdout() -> None:
    """After stdout broke, point it at /dev/null so that the interpreter's last flush is quiet."""
    with contextlib.suppress(Exception):
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)


@app.command()
def teleop(
    task: Annotated[str, typer.Argument(metavar="TASK", help="task file (YAML)")],
    robot: Annotated[str, typer.Option(metavar="FILE", help="robot file (YAML)")],
    rate: Annotated[
        float, typer.Option(metavar="HZ", help="control rate (Hz), in (0, 10000]; the loop never runs faster")
    ] = 100.0,
    input_: Annotated[
        str,
        typer.Option("--input", metavar="stdin|udp://HOST:PORT", help="stdin, or udp://127.0.0.1:PORT (port 0: any)"),
    ] = "stdin",
    timeout: Annotated[
        float,
        typer.Option(metavar="MS", help="dead-man timeout (ms), one cycle to 10000: no motion without a fresh command"),
    ] = 250.0,
    q0: Annotated[
        str | None, typer.Option(metavar="Q1,...,QN", help="start joints, comma-separated (mm, rad; default: home)")
    ] = None,
    backend: Annotated[
        str, typer.Option(metavar=choices(BACKEND_CHOICES), help="solver backend")
    ] = DEFAULT_BACKEND_CHOICE,
    deadline: Annotated[
        float | None,
        typer.Option(
            metavar="MS", help="step time budget (ms), in (0, 10000]: a later step holds position (status deadline)"
        ),
    ] = None,
    max_cycles: Annotated[int | None, typer.Option(metavar="N", help="stop after this many cycles")] = None,
    log: Annotated[
        Path | None,
        typer.Option(
            "--log",
            metavar="FILE",
            help="write a step log of the session (JSON lines, replaced if it exists) for ccmc replay and ccmc view",
        ),
    ] = None,
    key_file: Annotated[
        Path | None,
        typer.Option("--key-file", metavar="FILE", help="chain the log's lines with HMAC-SHA256 and this key"),
    ] = None,
) -> None:
    """The teleoperation loop: JSON-line commands in and out.

    Reads commands on stdin or UDP, steps the controller at a fixed rate, writes one JSON
    line per cycle.

    With --log every step is logged before its joint command is written; a log that cannot be
    written stops the loop after a zero-motion record (exit 4).

    Messages and output records: docs/teleop.md. Ends on {"stop": true}, end of input, SIGTERM or Ctrl-C.
    """
    from ccmc.controller import Controller
    from ccmc.robot_file import load_robot
    from ccmc.task_file import load_task
    from ccmc.teleop import JsonLinesSink, TeleopLoop, open_source

    with cli_errors():
        check_options(rate, timeout, deadline, max_cycles)
        if key_file is not None and log is None:
            raise InputError("--key-file keys a step log: give --log FILE too")
        key = read_key(key_file) if key_file is not None else None
        if key is not None:
            from ccmc.steplog import Chain

            try:
                Chain(key)
            except ValueError as exc:  # too short
                raise InputError(f"--key-file {key_file}: {exc}") from None
        if log is not None:
            check_log_target(log, {"--robot": Path(robot), "TASK": Path(task), "--key-file": key_file})
        start = parse_q0(q0) if q0 is not None else None
        # the reader starts first: what arrives while the controller is built is stamped when it arrived
        source = open_source(input_)
        steplog: StepLog | None = None
        try:
            r = load_robot(robot)
            if start is not None:
                r.check_q(start)
            budget = deadline / 1e3 if deadline is not None else None
            controller = Controller(r, load_task(task), backend, deadline=budget)
            if log is not None:  # opened and its header written before the loop starts: nothing moves unless it can be
                from ccmc.steplog import StepLog

                steplog = StepLog(log, controller, key=key)
            sink = JsonLinesSink(sys.stdout, source, errors=sys.stderr)
            loop = TeleopLoop(
                controller,
                source,
                sink,
                rate_hz=rate,
                timeout_s=timeout / 1e3,
                q0=start,
                max_cycles=max_cycles,
                log=steplog,
            )
            with _stop_on_sigterm(loop), _interrupt_between_lines(loop):
                summary = loop.run()
        finally:
            source.close()
            if steplog is not None:
                steplog.close()  # the loop has closed it (nothing to do), unless it never ran
    log_failed = (
        f"teleop: {summary.log_error}; the loop stopped after a zero-motion record, and the log has no closing "
        "record (ccmc replay --allow-unproven replays the steps it has)"
    )
    if summary.reason == "output-closed":
        _silence_stdout()
        with contextlib.suppress(Exception):
            typer.echo(f"teleop: the output was closed ({summary.message or 'no reader'}); stopped", err=True)
            if summary.log_error:
                typer.echo(log_failed, err=True)
        raise typer.Exit(EXIT_IO)
    if summary.reason == "error":
        typer.echo(f"teleop: internal error, the loop stopped after a zero-motion record: {summary.message}", err=True)
        raise typer.Exit(EXIT_INTERNAL)
    if summary.log_error:
        typer.echo(log_failed, err=True)
        raise typer.Exit(EXIT_IO)
    if summary.reason == "interrupt":
        raise typer.Exit(EXIT_INTERRUPTED)
