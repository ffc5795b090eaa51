"""``ccmc fk``: poses (and Jacobians) of a robot's frames, for debugging a robot file."""

from __future__ import annotations

import json
from typing import Annotated

import numpy as np
import typer

from ccmc.cli.app import app, cli_errors
from ccmc.errors import InputError


def parse_vector(text: str, what: str) -> np.ndarray:
    """``"1,2,3"`` -> array; InputError with what was expected otherwise."""
    try:
        return np.array([float(v) for v in text.split(",") if v.strip() != ""], dtype=float)
    except ValueError:
        raise InputError(f"{what} must be comma-separated numbers, e.g. 0,0,0; got {text!r}") from None


@app.command()
def fk(
    robot: Annotated[str, typer.Argument(help="robot file (YAML)")],
    q: Annotated[str, typer.Option("--q", help="joint values, comma-separated (mm, rad)")],
    frame: Annotated[str | None, typer.Option(help="one frame (default: all)")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="JSON output, with body Jacobians")] = False,
) -> None:
    """Print the pose of one or all frames at joint vector q."""
    from ccmc.robot import load_robot

    with cli_errors():
        r = load_robot(robot)
        qv = r.check_q(parse_vector(q, "--q"))
        frames = [r.check_frame(frame)] if frame else list(r.frames)
        kin = r.kinematics(qv, frames)
        if as_json:
            out = {
                "robot": r.name,
                "joints": dict(zip(r.joint_names, qv.tolist(), strict=True)),
                "frames": {f: {"pose": T.tolist(), "jacobian": J.tolist()} for f, (T, J) in kin.items()},
            }
            typer.echo(json.dumps(out, indent=2))
            return
        np.set_printoptions(precision=6, suppress=True)
        for f, (T, _) in kin.items():
            typer.echo(f"{f}:  (pose in base coordinates, mm)")
            for row in T:
                typer.echo("  " + "  ".join(f"{v:12.6f}" for v in row))
