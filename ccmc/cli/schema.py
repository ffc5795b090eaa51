"""``ccmc schema``: JSON Schemas of robot and task files, for editors."""

from __future__ import annotations

from typing import Annotated, Any

import typer

from ccmc.cli.app import app, cli_errors

SCHEMA_FILES = {"robot": "robot.schema.json", "task": "task.schema.json", "sweep": "sweep.schema.json"}


def schemas() -> dict[str, dict[str, Any]]:
    """The JSON Schemas of robot, task and sweep files, generated from the pydantic models."""
    from ccmc.spec.robot import RobotSpec
    from ccmc.spec.sweep import SweepSpec
    from ccmc.spec.task import TaskSpec

    out = {}
    for kind, model in (("robot", RobotSpec), ("task", TaskSpec), ("sweep", SweepSpec)):
        schema = model.model_json_schema()
        schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
        schema["title"] = f"ccmc {kind} file"
        out[kind] = schema
    return out


def schema_text(schema: dict[str, Any]) -> str:
    from ccmc.output import strict_json

    return strict_json(schema, sort_keys=True) + "\n"


@app.command()
def schema(
    out: Annotated[
        str | None,
        typer.Option(metavar="DIR", help="write robot.schema.json, task.schema.json and sweep.schema.json here"),
    ] = None,
) -> None:
    """JSON Schemas of robot, task and sweep files, for editors.

    Printed, or written to --out DIR as robot.schema.json, task.schema.json and sweep.schema.json.
    """
    with cli_errors():
        from ccmc.output import Outputs, prepare_directory, strict_json

        if out is None:
            typer.echo(strict_json(schemas(), sort_keys=True))
            return
        folder = prepare_directory(out, "--out")
        generated = schemas()
        with Outputs() as outs:
            for kind, name in SCHEMA_FILES.items():
                outs.add(folder / name, f"the {kind} schema")
                outs.write_text(folder / name, schema_text(generated[kind]))
            written = outs.commit()
        for path in written:
            typer.echo(f"wrote {path}")
