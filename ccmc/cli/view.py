"""``ccmc view``: a run's CSV (and its sidecar) as one self-contained HTML page that animates it."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ccmc.cli.app import app, check_input_file, cli_errors, input_file_problem


@app.command()
def view(
    run: Annotated[Path, typer.Argument(help="run CSV written by ccmc simulate --out (its .json sidecar beside it)")],
    out: Annotated[
        Path | None, typer.Option("--out", help="HTML file to write (default: the CSV's name with .html)")
    ] = None,
    robot: Annotated[str | None, typer.Option("--robot", help="robot file instead of the one the run names")] = None,
    task: Annotated[str | None, typer.Option("--task", help="task file instead of the one the run names")] = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="print nothing but errors")] = False,
) -> None:
    """Write RUN's 3-D view: one HTML file that opens offline in any browser.

    It animates the run (play, pause, step slider, speed) and shows the robot's joints and
    links, its frames, the camera's view and the gaze point, the port and shaft of rcm
    constraints, the keep-in / keep-out regions and the parts they keep, the commanded and
    achieved paths, and per step the status, the blocking constraints, the envelopes'
    clearances and the joint values (docs/view.md). The robot and task files are the ones the
    run's sidecar names (inside the current folder or the run's folder), or --robot, --task.
    """
    with cli_errors():
        from ccmc.errors import SpecError, SpecIssue
        from ccmc.limits import MAX_RUN_CSV_BYTES
        from ccmc.output import Outputs
        from ccmc.simulate import sidecar_path
        from ccmc.view import write_scene
        from ccmc.view.run_file import read_run_files, run_scene

        problem = input_file_problem(run, max_bytes=MAX_RUN_CSV_BYTES)
        if problem is not None:
            raise SpecError([SpecIssue(str(run), 0, 0, "", problem)])
        for given in (robot, task):
            if given is not None:
                check_input_file(given)
        files = read_run_files(run, robot, task)
        target = out if out is not None else run.with_suffix(".html")
        inputs = [run, sidecar_path(run), files.robot_file, files.task_file]
        with Outputs(protect=inputs) as outs:
            outs.add(target, "--out")
            scene = run_scene(files)
            write_scene(scene, target, outputs=outs)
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
