"""Sweeps on the engines: the local pool and a Dask LocalCluster give the same rows as one
process, bit for bit, with 1 or 2 workers, interrupted and resumed, and with a worker killed
mid-sweep; the command line (dry run, refusal to overwrite, resume, the worst runs' logs, a
SIGTERM)."""

from __future__ import annotations

import os
import signal
from pathlib import Path
from typing import Any

import pytest
from test_sweep import same_rows, sweep_file

from ccmc.sweep import plan_sweep, run_sweep
from ccmc.sweep.store import read_rows
from ccmc.sweep.worker import run_batch

pytest.importorskip("pyarrow", reason="sweeps write Parquet (ccmc[sweep])")

BODY = """steps: 4
seed: 3
samples: 3
worst: 2
axes:
  - start: d2
    values: [-30, 30]
  - weight: joints
    values: [0.1, 0.02]
  - start: theta5
    uniform: {low: -0.1, high: 0.1}
"""
RUNS = 12


@pytest.fixture(scope="module")
def plan_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return sweep_file(tmp_path_factory.mktemp("sweep"), BODY)


@pytest.fixture(scope="module")
def reference(plan_file: Path) -> list[dict[str, Any]]:
    """The rows made in this process, one run after the other."""
    plan = plan_sweep(plan_file)
    assert plan.total == RUNS
    return run_batch(plan, range(plan.total))


def rows_of(folder: Path, plan_file: Path) -> list[dict[str, Any]]:
    return read_rows(folder, plan_sweep(plan_file)).to_pylist()


class KillOnce:
    """A progress callback that kills one worker process after ``after`` rows."""

    def __init__(self, after: int) -> None:
        self.after = after
        self.pids: list[int] = []
        self.killed: int | None = None

    def __call__(self, done: int, total: int) -> None:
        if self.killed is None and done >= self.after and self.pids:
            self.killed = self.pids[0]
            os.kill(self.killed, signal.SIGKILL)


def test_local_pool_two_workers_with_a_worker_killed(plan_file: Path, reference: list[dict], tmp_path: Path) -> None:
    plan = plan_sweep(plan_file)
    killer = KillOnce(after=2)
    engines: list[Any] = []

    def on_engine(engine: Any) -> None:
        engines.append(engine)

    def progress(done: int, total: int) -> None:
        if engines and not killer.pids:
            killer.pids = engines[0].worker_pids()
        killer(done, total)

    outcome = run_sweep(plan, tmp_path / "out", workers=2, batch=3, progress=progress, on_engine=on_engine)
    assert killer.killed is not None and outcome.worker_deaths >= 1
    assert outcome.ran == RUNS and outcome.errors == 0
    assert same_rows(rows_of(tmp_path / "out", plan_file), reference)
    report = (tmp_path / "out" / "report.md").read_text()
    assert f"{RUNS} runs" in report and "## Worst runs" in report
    logs = sorted((tmp_path / "out" / "worst").glob("*/run.jsonl"))
    assert len(logs) == 2
    replay = ccmc("replay", logs[0])
    assert replay.exit_code == 0, replay.stdout + replay.stderr
    assert "IDENTICAL" in replay.stdout


def test_interrupted_and_resumed_gives_the_same_rows(plan_file: Path, reference: list[dict], tmp_path: Path) -> None:
    plan = plan_sweep(plan_file)

    def stop(done: int, total: int) -> None:
        if done >= 5:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_sweep(plan, tmp_path / "out", workers=1, batch=2, progress=stop, report=False)
    kept = rows_of(tmp_path / "out", plan_file)
    assert 5 <= len(kept) < RUNS
    outcome = run_sweep(plan, tmp_path / "out", workers=1, resume=True, report=False)
    assert outcome.skipped == len(kept) and outcome.ran == RUNS - len(kept)
    assert same_rows(rows_of(tmp_path / "out", plan_file), reference)


def test_dask_local_cluster_with_a_worker_killed(plan_file: Path, reference: list[dict], tmp_path: Path) -> None:
    distributed = pytest.importorskip("distributed", reason="the Dask engine needs ccmc[cluster]")
    plan = plan_sweep(plan_file)
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None)
    with cluster, distributed.Client(cluster) as client:
        killer = KillOnce(after=3)
        killer.pids = list(client.run(os.getpid).values())
        outcome = run_sweep(plan, tmp_path / "out", client=client, batch=3, progress=killer, report=False)
    assert killer.killed is not None
    assert outcome.ran == RUNS and outcome.errors == 0 and outcome.engine == "dask"
    assert same_rows(rows_of(tmp_path / "out", plan_file), reference)


def ccmc(*args: str | Path) -> Any:
    """The command in-process (typer's CliRunner: the code path of ``ccmc``, without its start-up)."""
    from typer.testing import CliRunner

    from ccmc.cli.main import app

    result = CliRunner().invoke(app, [str(a) for a in args])
    if result.exception is not None and not isinstance(result.exception, SystemExit):
        raise AssertionError(f"exception escaped the app: {result.exception!r}") from result.exception
    return result


def test_command_line(plan_file: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Dry run; a batch system's stop (SIGTERM) mid-sweep: exit 130, the rows received written,
    the signal handler before the command put back; an --out with rows refused without --resume;
    --resume runs the rest; bad options and files are one line each."""
    from ccmc.sweep.store import Store

    dry = ccmc("sweep", plan_file, "--dry-run", "--workers", "2")
    assert dry.exit_code == 0, dry.stderr
    assert f"{RUNS} runs, 1 compiled problem\n" in dry.stdout and "estimate:" in dry.stdout
    add = Store.add
    seen = [0]

    def add_then_stop(self: Store, row: dict[str, Any]) -> None:
        add(self, row)
        seen[0] += 1
        if seen[0] == 3:
            os.kill(os.getpid(), signal.SIGTERM)

    monkeypatch.setattr(Store, "add", add_then_stop)
    before = signal.getsignal(signal.SIGTERM)
    out = tmp_path / "out"
    stopped = ccmc("sweep", plan_file, "--out", out, "--workers", "1", "--batch", "2")
    assert stopped.exit_code == 130 and stopped.stderr.strip().endswith("error: interrupted"), stopped.stderr
    assert signal.getsignal(signal.SIGTERM) is before
    kept = len(rows_of(out, plan_file))
    assert 3 <= kept < RUNS
    monkeypatch.setattr(Store, "add", add)
    again = ccmc("sweep", plan_file, "--out", out)
    assert again.exit_code == 1
    assert (
        again.stderr.strip()
        == f"error: --out {out} already holds a sweep's results; add --resume to continue it, or choose another folder"
    )
    resumed = ccmc("sweep", plan_file, "--out", out, "--resume", "--workers", "1")
    assert resumed.exit_code == 0, resumed.stderr
    assert f"{kept} runs were already done" in resumed.stderr and f"{RUNS - kept} runs in" in resumed.stderr
    assert len(rows_of(out, plan_file)) == RUNS and (out / "report.md").is_file()
    bad = ccmc("sweep", plan_file, "--out", out, "--workers", "0")
    assert bad.exit_code == 1 and bad.stderr.strip() == "error: --workers must be at least 1, got 0"
    missing = ccmc("sweep", tmp_path / "nope.yaml", "--out", out)
    assert missing.exit_code == 2 and missing.stderr.strip() == f"{tmp_path / 'nope.yaml'}: file not found"
