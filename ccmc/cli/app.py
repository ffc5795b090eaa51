"""The typer application object and the one place CLI errors are printed."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import TypeVar

import typer

from ccmc.errors import CcmcError

app = typer.Typer(
    name="ccmc",
    help="Constrained Cartesian motion control: robots and tasks as YAML, one QP per control step.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

F = TypeVar("F", bound=Callable[..., object])


@contextmanager
def cli_errors() -> Iterator[None]:
    """Turn ccmc errors into a clear message on stderr and exit code 1 (2 for spec errors)."""
    from ccmc.errors import SpecError

    try:
        yield
    except SpecError as exc:
        for issue in exc.issues:
            typer.echo(str(issue), err=True)
        raise typer.Exit(2) from None
    except CcmcError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(1) from None


@app.callback()
def _root() -> None:
    """Constrained Cartesian motion control: robots and tasks as YAML, one QP per control step."""
