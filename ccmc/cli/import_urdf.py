"""``ccmc import-urdf``: one chain of a URDF as a ccmc robot file (a shell over ccmc.urdf)."""

from __future__ import annotations

from typing import Annotated

import typer

from ccmc.cli.app import app, cli_errors
from ccmc.errors import InputError
from ccmc.output import OutputError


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
    urdf: Annotated[str, typer.Argument(help="URDF file (plain URDF; run xacro first)")],
    tip: Annotated[str, typer.Option(help="last link of the chain")],
    base: Annotated[str | None, typer.Option(help="first link of the chain (default: the root above --tip)")] = None,
    frame: Annotated[
        list[str] | None, typer.Option(help="NAME=LINK: a named frame at a link (repeatable; the tip is always one)")
    ] = None,
    out: Annotated[str | None, typer.Option(help="robot file to write (default: print it)")] = None,
    name: Annotated[str | None, typer.Option(help="robot name (default: the URDF's)")] = None,
    continuous_limit: Annotated[
        float, typer.Option(help="continuous joints get limits [-L, L] (rad)")
    ] = 3.141592653589793,
) -> None:
    """Convert the chain --base .. --tip of a URDF into a robot file; its FK is checked against the URDF's."""
    from ccmc.urdf import import_urdf as convert
    from ccmc.urdf.names import listing, plain_or_shown, shown

    with cli_errors():
        result = convert(
            urdf, base, tip, parse_frames(frame or []), name=name, out=out, continuous_limit=continuous_limit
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
            raise OutputError(f"cannot write to standard output: {exc.strerror or exc}") from None
