"""``ccmc import-urdf``: one chain of a URDF as a ccmc robot file (a shell over ccmc.urdf)."""

from __future__ import annotations

from typing import Annotated

import typer

from ccmc.cli.app import app, cli_errors, one_line
from ccmc.cli.fk import parse_vector
from ccmc.errors import InputError


def parse_frames(items: list[str]) -> dict[str, str]:
    """``["tool=tool_link", ...]`` -> ``{"tool": "tool_link"}``; InputError otherwise."""
    from ccmc.urdf.names import shown

    out: dict[str, str] = {}
    for item in items:
        name, sep, link = item.partition("=")
        if not sep or not name.strip() or not link.strip():
            raise InputError(f"--frame must be NAME=LINK, e.g. --frame tool=tool_link; got {shown(item)}")
        if name.strip() in out:
            raise InputError(f"--frame {shown(name.strip())} is given twice")
        out[name.strip()] = link.strip()
    return out


@app.command("import-urdf")
def import_urdf(
    urdf: Annotated[str, typer.Argument(metavar="URDF", help="URDF file (plain URDF; run xacro first)")],
    tip: Annotated[str, typer.Option(metavar="LINK", help="last link of the chain")],
    base: Annotated[
        str | None, typer.Option(metavar="LINK", help="first link of the chain (default: the root above --tip)")
    ] = None,
    frame: Annotated[
        list[str] | None,
        typer.Option(metavar="NAME=LINK", help="a named frame at a link (repeatable; the tip is always one)"),
    ] = None,
    out: Annotated[str | None, typer.Option(metavar="FILE", help="robot file to write (default: print it)")] = None,
    name: Annotated[str | None, typer.Option(metavar="NAME", help="robot name (default: the URDF's)")] = None,
    continuous_limit: Annotated[
        float, typer.Option(metavar="RAD", help="continuous joints get limits [-L, L] (rad)")
    ] = 3.141592653589793,
    home: Annotated[
        str | None,
        typer.Option(
            metavar="zero|mid|Q1,...,QN",
            help="the home written: zero (q = 0, or the limit nearest 0 where 0 is outside the limits; the "
            "default), mid (the middle of the limits) or one value per joint (mm, rad)",
        ),
    ] = None,
) -> None:
    """A robot file from one chain of a URDF.

    The chain runs from --base to --tip; its FK is checked against the URDF's.

    The home chosen is printed on stderr, with a warning when a joint's home is at a limit or
    the home is singular for the tip frame (--home sets it).
    """
    from ccmc.urdf import import_urdf as convert
    from ccmc.urdf.convert import HOMES
    from ccmc.urdf.names import listing, plain_or_shown, shown

    with cli_errors():
        chosen: str | list[float] | None = home
        if home is not None and home.strip() not in HOMES:
            chosen = parse_vector(home, "--home").tolist()
        elif home is not None:
            chosen = home.strip()
        result = convert(
            urdf,
            base,
            tip,
            parse_frames(frame or []),
            name=name,
            out=out,
            continuous_limit=continuous_limit,
            home=chosen,
        )
        r = result.robot
        if out is None:
            message = result.text
        else:
            message = (
                f"wrote {plain_or_shown(out, 200)}: robot {shown(r.name)}, {r.n} joints ({listing(r.joint_names)}), "
                f"frames {listing(r.frames)}; FK checked against the URDF\n"
            )
        try:
            typer.echo(message, nl=False)
        except OSError as exc:  # a full or closed standard output
            from ccmc.output import OutputError

            raise OutputError(f"cannot write to standard output: {exc.strerror or exc}") from None
        say = [result.home_text(), *(f"note: {n}" for n in result.notes), *(f"warning: {w}" for w in result.warnings)]
        for line in say:
            typer.echo(one_line(line), err=True)
