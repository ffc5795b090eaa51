"""``ccmc schema``: JSON Schemas of robot and task files, for editors."""

from __future__ import annotations

from typing import Annotated, Any

import typer

from ccmc.cli.app import app, cli_errors

SCHEMA_FILES = {"robot": "robot.schema.json", "task": "task.schema.json", "sweep": "sweep.schema.json"}


def cached_schemas(use_cache: bool = True) -> dict[str, dict[str, Any]]:
    """:func:`schemas`, from ccmc's cache when this code generated them before (:mod:`ccmc.cache`:
    keyed by the code alone, since nothing else goes into them), else generated and kept."""
    from ccmc.cache import cache_folder, code_fingerprint, key_of, read_entry, write_entry

    folder = cache_folder("schema") if use_cache else None
    if folder is None:
        return schemas()
    try:
        key = key_of(code_fingerprint())
    except (OSError, ValueError):
        return schemas()
    entry = read_entry(folder, key)
    found = entry.get("schemas") if entry is not None else None
    if isinstance(found, dict) and set(found) == set(SCHEMA_FILES) and all(isinstance(v, dict) for v in found.values()):
        return found
    generated = schemas()
    write_entry(folder, key, {"schemas": generated})
    return generated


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
    no_cache: Annotated[
        bool, typer.Option("--no-cache", help="generate them again, not from the cache of an earlier run (docs/cli.md)")
    ] = False,
) -> None:
    """JSON Schemas of robot, task and sweep files, for editors.

    Printed, or written to --out DIR as robot.schema.json, task.schema.json and sweep.schema.json.
    Generated from the pydantic models, or taken from the cache when this same code generated
    them before (--no-cache: generate them again).
    """
    with cli_errors():
        from ccmc.output import Outputs, prepare_directory, strict_json

        folder = None if out is None else prepare_directory(out, "--out")  # checked before the work
        generated = cached_schemas(use_cache=not no_cache)
        if folder is None:
            typer.echo(strict_json(generated, sort_keys=True))
            return
        with Outputs() as outs:
            for kind, name in SCHEMA_FILES.items():
                outs.add(folder / name, f"the {kind} schema")
                outs.write_text(folder / name, schema_text(generated[kind]))
            written = outs.commit()
        for path in written:
            typer.echo(f"wrote {path}")
