"""``ccmc schema``: JSON Schemas of robot and task files, for editors."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

import typer

from ccmc.cli.app import app

SCHEMA_FILES = {"robot": "robot.schema.json", "task": "task.schema.json"}


def schemas() -> dict[str, dict[str, Any]]:
    """The JSON Schemas of robot and task files, generated from the pydantic models."""
    from ccmc.spec.robot import RobotSpec
    from ccmc.spec.task import TaskSpec

    out = {}
    for kind, model in (("robot", RobotSpec), ("task", TaskSpec)):
        schema = model.model_json_schema()
        schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
        schema["title"] = f"ccmc {kind} file"
        out[kind] = schema
    return out


def schema_text(schema: dict[str, Any]) -> str:
    return json.dumps(schema, indent=2, sort_keys=True) + "\n"


@app.command()
def schema(
    out: Annotated[str | None, typer.Option(help="write robot.schema.json and task.schema.json here")] = None,
) -> None:
    """Print (or write to --out DIR) the JSON Schemas of robot and task files."""
    generated = schemas()
    if out is None:
        typer.echo(json.dumps(generated, indent=2, sort_keys=True))
        return
    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    for kind, name in SCHEMA_FILES.items():
        (folder / name).write_text(schema_text(generated[kind]))
        typer.echo(f"wrote {folder / name}")
