"""``ccmc sweep``: run a sweep file's campaign into a folder (locally, or on a Dask cluster)."""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated, Any

import typer

from ccmc.cli.app import app, check_count, check_input_file, cli_errors

MAX_WORKERS = 1024
ESTIMATE_RUNS = 3
"""``--dry-run`` times this many runs (spread over the sweep) to estimate the whole."""


@app.command()
def sweep(
    sweep_file: Annotated[str, typer.Argument(metavar="SWEEP.yaml", help="sweep file (YAML)")],
    out: Annotated[Path | None, typer.Option("--out", help="folder for runs/, report.md, figures and worst/")] = None,
    workers: Annotated[int | None, typer.Option(help="local worker processes (default: this machine's cores)")] = None,
    scheduler: Annotated[
        str | None, typer.Option(help="run on this Dask scheduler (e.g. tcp://host:8786) instead; ccmc[cluster]")
    ] = None,
    resume: Annotated[bool, typer.Option("--resume", help="continue a sweep in --out: skip the runs it holds")] = False,
    dry_run: Annotated[
        bool, typer.Option("--dry-run", help="print the runs and an estimate of the time, run nothing")
    ] = False,
    batch: Annotated[int | None, typer.Option(help="runs per batch (default: from the runs and workers)")] = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="print nothing but errors")] = False,
) -> None:
    """Run every combination of a sweep file's axes; one row per run in --out/runs (Parquet).

    Interrupted sweeps continue with --resume (finished runs, found by a hash of their inputs,
    are skipped). A run that raises or times out is a row with its error; a worker that dies
    has its runs redone. The results do not depend on --workers or on interruptions.
    """
    with cli_errors():
        from ccmc.errors import InputError
        from ccmc.sweep.plan import plan_sweep

        check_count("--workers", workers, at_most=MAX_WORKERS)
        check_count("--batch", batch, at_most=100_000)
        if workers is not None and scheduler is not None:
            raise InputError("--workers is for the local pool; a Dask cluster has its own workers (drop one)")
        if out is None and not dry_run:
            raise InputError("give --out DIR, the folder for the results (or --dry-run)")
        check_input_file(sweep_file)
        plan = plan_sweep(sweep_file)
        echo = (lambda _text: None) if quiet else (lambda text: typer.echo(text, err=True))
        if dry_run:
            _dry_run(plan, workers, resume, out)
            return
        assert out is not None
        from ccmc.sweep.campaign import check_folder, run_sweep
        from ccmc.sweep.store import import_pyarrow

        import_pyarrow()
        check_folder(out, resume)  # before anything is printed or started
        echo(f"sweep {plan.name}: {plan.total} runs")
        with _terminate_as_interrupt(), _Progress(quiet, plan.name) as progress:
            outcome = run_sweep(plan, out, workers=workers, scheduler=scheduler, resume=resume, batch=batch,
                                progress=progress)  # fmt: skip
        if outcome.skipped:
            echo(f"{outcome.skipped} runs were already done in {out}")
        rate = f"{outcome.rate:.1f} runs/s" if outcome.ran else "nothing to run"
        echo(
            f"{outcome.ran} runs in {outcome.elapsed_s:.1f} s on the {outcome.engine} engine with {outcome.workers} "
            f"workers ({rate}); {outcome.errors} error rows, {outcome.worker_deaths} workers replaced"
        )
        written = [str(outcome.folder / "runs"), str(outcome.folder / "sweep.json")]
        if outcome.report is not None:
            written.append(str(outcome.report))
        echo(f"wrote {', '.join(written)}")


@contextmanager
def _terminate_as_interrupt() -> Iterator[None]:
    """While the sweep runs, SIGTERM (a batch system's stop) ends it as Ctrl-C does: the rows
    received are kept. The handler before it is put back afterwards."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():  # only the main thread has signals
        yield
        return

    def stop(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, stop)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


class _Progress:
    """A rich progress bar on a terminal (runs done, rate, time left); nothing elsewhere."""

    def __init__(self, quiet: bool, name: str) -> None:
        self.quiet = quiet
        self.name = name
        self.bar: Any = None
        self.job: Any = None

    def __enter__(self) -> Any:
        if self.quiet:
            return None
        from rich.console import Console

        console = Console(stderr=True)
        if not console.is_terminal:
            return None
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

        self.bar = Progress(
            TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
            TextColumn("{task.fields[rate]}"), TimeRemainingColumn(), console=console, transient=True,
        )  # fmt: skip
        self.bar.__enter__()
        self.job = self.bar.add_task(self.name, total=None, rate="")
        start = time.monotonic()
        first: list[int] = []

        def update(done: int, total: int) -> None:
            if not first:
                first.append(done)
            elapsed = time.monotonic() - start
            rate = (done - first[0]) / elapsed if elapsed > 0 else 0.0
            self.bar.update(self.job, completed=done, total=total, rate=f"{rate:.1f} runs/s")

        return update

    def __exit__(self, *exc: object) -> None:
        if self.bar is not None:
            self.bar.__exit__(None, None, None)


def _dry_run(plan: Any, workers: int | None, resume: bool, out: Path | None) -> None:
    """Print the runs, batches and an estimate from a few timed runs (in this process)."""
    from ccmc.sweep.campaign import default_workers, done_runs
    from ccmc.sweep.run import execute, prepare

    n_workers = workers or default_workers()
    done = 0
    if resume and out is not None and (out / "runs").is_dir():
        from ccmc.sweep.store import Store

        done = len(done_runs(plan, Store(out, plan).keys()))
    groups = plan.total // plan.group_size()
    typer.echo(f"sweep {plan.name}: {plan.total} runs, {groups} compiled problem{'s' if groups != 1 else ''}")
    for d in plan.dims:
        if len(d.values) > 1:
            typer.echo(f"  {d.name}: {len(d.values)} values")
    for a in plan.random_axes:
        typer.echo(f"  {a.column}: random, {plan.samples} samples per grid point")
    steps = plan.steps_total()
    if steps >= 0:
        typer.echo(f"  {steps} control steps in all")
    if done:
        typer.echo(f"  {done} runs already done in {out}; {plan.total - done} to run")
    picks = sorted({round(k * (plan.total - 1) / max(1, ESTIMATE_RUNS - 1)) for k in range(ESTIMATE_RUNS)})
    times = []
    for index in picks:
        run = plan.run(index)
        prepared = prepare(plan, run)
        execute(plan, run, prepared)  # the first run of a controller loads the compiled loops
        row = execute(plan, run, prepared)
        times.append(float(row["run_time_s"]))
    per_run = sorted(times)[len(times) // 2]
    todo = plan.total - done
    estimate = per_run * todo / n_workers
    typer.echo(
        f"estimate: {per_run * 1e3:.1f} ms per run (median of {len(times)} timed here) x {todo} runs / "
        f"{n_workers} workers = {_duration(estimate)}, plus start-up"
    )


def _duration(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.1f} s"
    if seconds < 7200:
        return f"{seconds / 60:.1f} min"
    return f"{seconds / 3600:.1f} h"
