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


def format_row(row: np.ndarray, decimals: int = 6) -> str:
    """Fixed-width numbers; values that round to zero print as 0.000000, never -0.000000."""
    clean = np.round(row, decimals) + 0.0  # -0.0 + 0.0 == +0.0
    return "  ".join(f"{v:12.{decimals}f}" for v in clean)


@app.command()
def fk(
    robot: Annotated[str, typer.Argument(help="robot file (YAML)")],
    q: Annotated[str, typer.Option("--q", help="joint values, comma-separated (mm, rad), in the file's joint order")],
    frame: Annotated[str | None, typer.Option(help="one frame (default: all)")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="JSON output, with body Jacobians")] = False,
) -> None:
    """Print the pose of one or all frames at joint vector q (and with --json their body Jacobians)."""
    from ccmc.robot_file import load_robot

    with cli_errors():
        r = load_robot(robot)
        values = parse_vector(q, "--q")
        if values.shape != (r.n,):
            raise InputError(
                f"--q must have {r.n} values ({', '.join(r.joint_names)}) for robot {r.name}, got {values.size}"
            )
        qv = r.check_q(values)
        frames = [r.check_frame(frame)] if frame else list(r.frames)
        kin = r.kinematics(qv, frames)
        if as_json:
            out = {
                "robot": r.name,
                "units": "mm, rad; jacobian rows [vx, vy, vz, wx, wy, wz] in the frame's own axes",
                "joints": dict(zip(r.joint_names, qv.tolist(), strict=True)),
                "frames": {
                    f: {"pose": (T + 0.0).tolist(), "jacobian": (J + 0.0).tolist()} for f, (T, J) in kin.items()
                },
            }
            typer.echo(json.dumps(out, indent=2))
            return
        for f, (T, _) in kin.items():
            typer.echo(f"{f}:  (pose in base coordinates, mm)")
            for row in T:
                typer.echo("  " + format_row(row))
