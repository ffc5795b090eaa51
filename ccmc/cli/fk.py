"""``ccmc fk``: poses (and Jacobians) of a robot's frames, for debugging a robot file."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Annotated

import typer

from ccmc.cli.app import app, check_input_file, cli_errors, shorten
from ccmc.errors import InputError
from ccmc.limits import MAX_LIST_ITEMS

if TYPE_CHECKING:
    import numpy as np


def parse_vector(text: str, what: str, names: Sequence[str] | None = None, units: str = "") -> np.ndarray:
    """``"1,2,3"`` -> array; InputError that names the bad value and says what is expected.

    With ``names`` the vector must have one finite number per name (``--command`` needs
    x,y,z,rx,ry,rz); without, any count of numbers (non-finite values are the caller's to check).
    """
    if names is not None:
        unit = f" ({units})" if units else ""
        example = ",".join(["1", *["0"] * (len(names) - 1)])
        expected = f"give {len(names)} comma-separated numbers {','.join(names)}{unit}, e.g. {example}"
    else:
        expected = "give comma-separated numbers, e.g. 0,0,0"
    if text.count(",") >= MAX_LIST_ITEMS:
        raise InputError(f"{what} has more than {MAX_LIST_ITEMS} values; {expected}")
    items = [v.strip() for v in text.split(",")]
    items = [v for v in items if v != ""]
    values = []
    for i, item in enumerate(items):
        label = names[i] if names is not None and i < len(names) else f"value {i + 1}"
        try:
            number = float(item)
        except ValueError:
            raise InputError(f"{what}: {label} is {shorten(item)}, not a number; {expected}") from None
        if names is not None and not math.isfinite(number):
            raise InputError(f"{what}: {label} is {shorten(item)}, not a finite number; {expected}")
        values.append(number)
    if names is not None and len(values) != len(names):
        raise InputError(f"{what} needs {len(names)} numbers, got {len(values)}; {expected}")
    import numpy as np

    return np.array(values, dtype=float)


def format_row(row: np.ndarray, decimals: int = 6) -> str:
    """Fixed-width numbers; values that round to zero print as 0.000000, never -0.000000."""
    import numpy as np

    clean = np.round(row, decimals) + 0.0  # -0.0 + 0.0 == +0.0
    return "  ".join(f"{v:12.{decimals}f}" for v in clean)


@app.command()
def fk(
    robot: Annotated[str, typer.Argument(metavar="ROBOT", help="robot file (YAML)")],
    q: Annotated[
        str,
        typer.Option(
            "--q", metavar="Q1,...,QN", help="joint values, comma-separated (mm, rad), in the file's joint order"
        ),
    ],
    frame: Annotated[str | None, typer.Option(metavar="FRAME", help="one frame (default: all)")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="JSON output, with body Jacobians")] = False,
) -> None:
    """Poses (and Jacobians) of a robot's frames at q.

    Prints the pose of one or all frames at joint vector q (and with --json their body Jacobians).

    A q at which a pose or Jacobian is not finite (FK overflows) is refused (exit 1): the
    output, text or JSON, only ever holds finite numbers.
    """
    with cli_errors():
        import numpy as np

        from ccmc.output import strict_json
        from ccmc.robot_file import load_robot

        check_input_file(robot)
        r = load_robot(robot)
        qv = r.check_q(parse_vector(q, "--q", r.joint_names, "mm, rad"))
        frames = [r.check_frame(frame)] if frame else list(r.frames)
        with np.errstate(all="ignore"):  # overflow is checked below, on the results
            kin = r.kinematics(qv, frames)
        for f, (T, J) in kin.items():
            if not (np.all(np.isfinite(T)) and (not as_json or np.all(np.isfinite(J)))):
                i = int(np.argmax(np.abs(qv)))
                raise InputError(
                    f"--q: the pose of frame '{f}' is not finite at this q (the kinematics overflow; "
                    f"{r.joint_names[i]} = {qv[i]:g}); give joint values of a physical size"
                )
        if as_json:
            out = {
                "robot": r.name,
                "units": "mm, rad; jacobian rows [vx, vy, vz, wx, wy, wz] in the frame's own axes",
                "joints": dict(zip(r.joint_names, qv.tolist(), strict=True)),
                "frames": {
                    f: {"pose": (T + 0.0).tolist(), "jacobian": (J + 0.0).tolist()} for f, (T, J) in kin.items()
                },
            }
            typer.echo(strict_json(out))
            return
        for f, (T, _) in kin.items():
            typer.echo(f"{f}:  (pose in base coordinates, mm)")
            for row in T:
                typer.echo("  " + format_row(row))
