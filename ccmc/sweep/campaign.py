"""Running a sweep into a folder: batches to an engine, rows to Parquet, then the report.

:func:`run_sweep` is what ``ccmc sweep`` does: check the folder (a folder with results needs
``resume=True``), find the runs not done yet (by key), cut them into batches of one compiled
problem each, run them on the local pool or a Dask cluster (the same
:func:`~ccmc.sweep.worker.run_batch`), keep every row (:class:`~ccmc.sweep.store.Store`), and
write ``report.md``, the figures and the worst runs' step logs
(:mod:`ccmc.sweep.report`). ``DIR/sweep.json`` records what ran, where and how fast.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ccmc.errors import InputError
from ccmc.output import prepare_directory, strict_json, write_text_file
from ccmc.sweep.plan import Plan
from ccmc.sweep.store import RUNS_FOLDER, Store

MAX_BATCH = 64
"""Most runs in one batch (smaller batches balance the load; a worker compiles once either way)."""
BATCHES_PER_WORKER = 8
"""The default batch size aims at this many batches per worker, so that none waits at the end."""

ProgressCallback = Callable[[int, int], None]
"""``progress(done, total)``: runs done (this session's and earlier ones') out of all."""


@dataclass
class SweepOutcome:
    """What :func:`run_sweep` did."""

    folder: Path
    total: int
    skipped: int
    ran: int
    engine: str
    workers: int
    elapsed_s: float
    run_time_s: float
    """The runs' own time (sum of ``run_time_s`` over this session's rows)."""
    errors: int
    worker_deaths: int
    report: Path | None

    @property
    def rate(self) -> float:
        return self.ran / self.elapsed_s if self.elapsed_s > 0 else 0.0


def default_workers() -> int:
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1))


def batch_size(todo: int, workers: int, group: int) -> int:
    return max(1, min(MAX_BATCH, group, math.ceil(todo / max(1, workers * BATCHES_PER_WORKER))))


def done_runs(plan: Plan, keys: set[str]) -> set[int]:
    """Indices of the runs of ``plan`` whose key is in ``keys`` (computes every run's key)."""
    if not keys:
        return set()
    return {index for index in range(plan.total) if plan.run(index).key(plan) in keys}


def batches(plan: Plan, done: set[int], size: int) -> Iterator[list[int]]:
    """Lists of at most ``size`` run indices of one compiled problem, skipping the ``done`` ones."""
    for group in plan.groups():
        batch: list[int] = []
        for index in group:
            if index in done:
                continue
            batch.append(index)
            if len(batch) >= size:
                yield batch
                batch = []
        if batch:
            yield batch


def check_folder(folder: Path, resume: bool) -> None:
    runs = folder / RUNS_FOLDER
    has_rows = runs.is_dir() and any(p.suffix == ".parquet" for p in runs.iterdir())
    if has_rows and not resume:
        raise InputError(
            f"--out {folder} already holds a sweep's results; add --resume to continue it, or choose another folder"
        )


def run_sweep(
    plan: Plan,
    out: str | Path,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    client: Any = None,
    resume: bool = False,
    batch: int | None = None,
    progress: ProgressCallback | None = None,
    report: bool = True,
    on_engine: Callable[[Any], None] | None = None,
) -> SweepOutcome:
    """Run ``plan`` into the folder ``out`` (see the module docstring); the rows go to ``out/runs``.

    ``workers``: local processes (default: this machine's cores); ``scheduler`` (an address) or
    ``client`` (a ``distributed.Client``): run on that Dask cluster instead. ``on_engine`` is
    called with the engine once it is started (tests use it to kill a worker).
    """
    from ccmc.sweep.store import import_pyarrow

    import_pyarrow()
    folder = prepare_directory(out, "--out")
    check_folder(folder, resume)
    store = Store(folder, plan)
    done = done_runs(plan, store.keys()) if resume else set()
    engine: Any
    if scheduler is not None or client is not None:
        from ccmc.sweep.cluster import DaskEngine

        engine = DaskEngine(plan, scheduler, client)
    else:
        from ccmc.sweep.local import LocalPool

        engine = LocalPool(plan, workers or default_workers())
    todo_estimate = plan.total - len(done)
    size = batch or batch_size(todo_estimate, engine.size, plan.group_size())
    counted = {"done": 0, "errors": 0, "time": 0.0}
    already = skipped = len(done)

    def on_row(row: dict[str, Any]) -> None:
        store.add(row)
        counted["done"] += 1
        counted["errors"] += row.get("error_kind") is not None
        counted["time"] += float(row.get("run_time_s") or 0.0)
        if progress is not None:
            progress(already + int(counted["done"]), plan.total)

    if progress is not None:
        progress(already, plan.total)
    if on_engine is not None:
        on_engine(engine)
    t0 = time.perf_counter()
    try:
        engine.run(batches(plan, done, size), on_row)
    finally:
        store.flush()  # every row received is kept, also on Ctrl-C or an error
    elapsed = time.perf_counter() - t0
    outcome = SweepOutcome(
        folder=folder,
        total=plan.total,
        skipped=skipped,
        ran=int(counted["done"]),
        engine=engine.name,
        workers=engine.size,
        elapsed_s=elapsed,
        run_time_s=float(counted["time"]),
        errors=int(counted["errors"]),
        worker_deaths=engine.deaths,
        report=None,
    )
    write_manifest(plan, outcome)
    if report:
        from ccmc.sweep.report import write_report

        outcome.report = write_report(plan, folder)
    return outcome


def write_manifest(plan: Plan, outcome: SweepOutcome) -> None:
    from ccmc import __version__

    data = {
        "sweep": plan.name,
        "sweep_file": plan.sweep_file,
        "plan_id": plan.id,
        "ccmc_version": __version__,
        "runs": plan.total,
        "skipped_as_done": outcome.skipped,
        "ran": outcome.ran,
        "errors": outcome.errors,
        "engine": outcome.engine,
        "workers": outcome.workers,
        "worker_deaths": outcome.worker_deaths,
        "elapsed_s": outcome.elapsed_s,
        "runs_own_time_s": outcome.run_time_s,
        "runs_per_s": outcome.rate,
        "robots": [r.path for r in plan.robots],
        "tasks": [t.path for t in plan.tasks],
    }
    write_text_file(outcome.folder / "sweep.json", strict_json(data) + "\n", "the sweep's record")
