"""``ccmc view``: a run's CSV (and its sidecar), or a step log, as one self-contained HTML page that animates it."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from ccmc.cli.app import app, check_input_file, cli_errors, failed_on, input_file_problem, read_key

if TYPE_CHECKING:
    from collections.abc import Callable

    from ccmc.output import Outputs
    from ccmc.view import Scene

    _Build = Callable[[Outputs, Path], Scene]
    """Builds the scene and writes its page to the path, as one of the outputs."""


@app.command()
def view(
    run: Annotated[
        Path,
        typer.Argument(
            help="run CSV written by ccmc simulate --out (its .json sidecar beside it), or a step log "
            "(ccmc simulate --log, ccmc teleop --log), told apart by their content"
        ),
    ],
    out: Annotated[
        Path | None, typer.Option("--out", help="HTML file to write (default: RUN's name with .html)")
    ] = None,
    robot: Annotated[
        str | None, typer.Option("--robot", metavar="FILE", help="robot file instead of the one the run names")
    ] = None,
    task: Annotated[
        str | None, typer.Option("--task", metavar="FILE", help="task file instead of the one the run names")
    ] = None,
    allow_unproven: Annotated[
        bool,
        typer.Option(
            "--allow-unproven",
            help="a step log: view one that cannot prove it is complete (no closing record: truncated, or the "
            "run crashed; or format 1); the page says so",
        ),
    ] = False,
    key_file: Annotated[
        Path | None,
        typer.Option("--key-file", metavar="FILE", help="a step log: the key of one chained with HMAC-SHA256"),
    ] = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="print nothing but errors")] = False,
) -> None:
    """Write RUN's 3-D view: one HTML file that opens offline in any browser.

    It animates the run (play, pause, step slider, speed) and shows the robot's joints and
    links, its frames, the camera's view and the gaze point, the port and shaft of rcm
    constraints, the keep-in / keep-out regions and the parts they keep, the commanded and
    achieved paths, and per step the status, the blocking constraints, the envelopes'
    clearances and the joint values (docs/view.md).

    RUN is a run's CSV or a step log. The robot and task files are the ones the run's
    sidecar names (inside the current folder or the run's folder) or the log names (with
    the SHA-256 it recorded, as ccmc replay finds them), or --robot, --task. A step log is
    checked whole first, as ccmc replay checks it, and its view draws each step's scene
    poses and envelopes as the log recorded them (exit 3: the log is not whole).
    """
    from ccmc.steplog import LogIntegrityError

    with cli_errors(), failed_on(LogIntegrityError):
        from ccmc.errors import InputError, SpecError, SpecIssue
        from ccmc.output import Outputs
        from ccmc.view.log_file import is_step_log

        problem = input_file_problem(run, max_bytes=None)
        if problem is not None:
            raise SpecError([SpecIssue(str(run), 0, 0, "", problem)])
        for given in (robot, task):
            if given is not None:
                check_input_file(given)
        target = out if out is not None else run.with_suffix(".html")
        if is_step_log(run):
            key = read_key(key_file) if key_file is not None else None
            inputs, build = _log_view(run, robot, task, key, allow_unproven)
        else:
            if key_file is not None or allow_unproven:
                used = "--key-file" if key_file is not None else "--allow-unproven"
                raise InputError(f"{used} is for a step log; {run} is a run's CSV")
            inputs, build = _run_view(run, robot, task)
        with Outputs(protect=inputs) as outs:
            outs.add(target, "--out")
            scene = build(outs, target)
            outs.commit()
        for note in scene.notes:
            typer.echo(f"warning: {note}", err=True)
        if not quiet:
            size = Path(target).stat().st_size if Path(target).is_file() else 0
            counts: dict[str, int] = {}
            for s in scene.status:
                counts[s] = counts.get(s, 0) + 1
            summary = ", ".join(f"{k} {v}" for k, v in counts.items())
            shown = f" ({size / 1e6:.2f} MB)" if size else ""
            typer.echo(f"{scene.title}: {scene.steps} steps ({summary}); wrote {target}{shown}")


def _run_view(run: Path, robot: str | None, task: str | None) -> tuple[list[Path], _Build]:
    """The files a run's view reads, and what writes it (the run's CSV and its sidecar)."""
    from ccmc.errors import SpecError, SpecIssue
    from ccmc.limits import MAX_RUN_CSV_BYTES
    from ccmc.simulate import sidecar_path
    from ccmc.view import write_scene
    from ccmc.view.run_file import read_run_files, run_scene

    problem = input_file_problem(run, max_bytes=MAX_RUN_CSV_BYTES)
    if problem is not None:
        raise SpecError([SpecIssue(str(run), 0, 0, "", problem)])
    files = read_run_files(run, robot, task)

    def build(outs: Outputs, target: Path) -> Scene:
        scene = run_scene(files)
        write_scene(scene, target, outputs=outs)
        return scene

    return [run, sidecar_path(run), files.robot_file, files.task_file], build


def _log_view(
    log: Path, robot: str | None, task: str | None, key: bytes | None, allow_unproven: bool
) -> tuple[list[Path], _Build]:
    """The files a step log's view reads, and what writes it."""
    from ccmc.view import write_scene
    from ccmc.view.log_file import log_scene, read_log_run

    files = read_log_run(log, robot, task, key=key, allow_unproven=allow_unproven)

    def build(outs: Outputs, target: Path) -> Scene:
        scene = log_scene(files)
        write_scene(scene, target, outputs=outs)
        return scene

    return [log, files.robot_file, files.task_file], build
