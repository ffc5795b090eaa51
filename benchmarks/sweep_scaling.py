"""Throughput of ``ccmc sweep`` with 1 and 2 workers, on the local pool and a local Dask cluster.

A sweep of RUNS runs of 100 steps of translate-gaze on the 8-axis PLRCM (each from a random
start of theta4 and theta5 within +-0.05 rad: every step ok, as the Section V run) is run four
times: local pool with 1 and 2 workers, then a Dask ``LocalCluster`` (processes, one thread each)
with 1 and 2 workers, started before the timing. Printed per engine and worker count: wall time,
runs/s, the runs' own time (the sum of each run's ``run_time_s``, measured inside the worker:
its controller steps, and recording its row: margins, FK, statistics), the controller steps'
part of it (``Controller.step`` alone), the scheduling overhead
``(workers * wall - runs' own time) / runs' own time`` (start-up of the local pool's
processes, compiling, moving rows, writing Parquet, idle workers at the end) and the CPU time
per run (driver, scheduler and workers); the speed-up of 2 workers over 1, and the one the CPU
time allows (2 x CPU per run with 1 worker / CPU per run with 2: what 2 workers give when each
has a core of its own); the load average before and after, since the machine may be shared.
Then the driver's own costs per run, which bound a large cluster's throughput (docs/sweeps.md,
"10^7 runs on 100 nodes"): keeping a row (Store.add and its share of writing a Parquet part),
a run's key (what --resume computes for every run), and the report of the rows (reading them,
the summary, the figures; no worst-run logs).

    python benchmarks/sweep_scaling.py [--runs 10000] [--engines local,dask] [--json out.json]
    python benchmarks/sweep_scaling.py --engines '' --runs 2000    # the driver's costs alone
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

SWEEP = """name: scaling
tasks: [{root}/tasks/translate-gaze.yaml]
robots: [{root}/robots/plrcm.yaml]
samples: {runs}
worst: 0
axes:
  - start: theta4
    uniform: {{low: -0.05, high: 0.05}}
  - start: theta5
    uniform: {{low: -0.05, high: 0.05}}
"""


def one(plan: object, engine: str, workers: int, folder: Path) -> dict[str, float]:
    from ccmc.sweep import run_sweep

    if engine == "local":
        cpu0 = cpu_seconds()
        t0 = time.perf_counter()
        outcome = run_sweep(plan, folder, workers=workers, report=False)  # type: ignore[arg-type]
        wall = time.perf_counter() - t0
        cpu = cpu_seconds() - cpu0  # the pool's processes have ended: their time is counted
    else:
        from distributed import Client, LocalCluster

        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None)
        with cluster, Client(cluster) as client:
            before = sum(client.run(_own_cpu).values()) + _own_cpu()
            t0 = time.perf_counter()
            outcome = run_sweep(plan, folder, client=client, report=False)  # type: ignore[arg-type]
            wall = time.perf_counter() - t0
            cpu = sum(client.run(_own_cpu).values()) + _own_cpu() - before
    own = outcome.run_time_s
    from ccmc.sweep.store import read_rows

    table = read_rows(folder, plan, columns=["step_time_mean_s", "steps_run"])  # type: ignore[arg-type]
    steps = sum(t * n for t, n in zip(*(table.column(c).to_pylist() for c in table.column_names), strict=True))
    return {
        "controller_step_time_s": steps,
        "wall_s": wall,
        "runs_per_s": outcome.ran / wall,
        "runs_own_time_s": own,
        "overhead": (workers * wall - own) / own,
        "errors": outcome.errors,
        "ran": outcome.ran,
        "cpu_s": cpu,
        "cpu_per_run_s": cpu / outcome.ran,
    }


def cpu_seconds() -> float:
    """CPU time (user + system) of this process and of its ended child processes."""
    import resource

    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def _own_cpu() -> float:
    return time.process_time()


def driver_costs(plan: object, folder: Path, scratch: Path) -> dict[str, float]:
    """Seconds per run the driver spends on a row and a key, and on the whole report (medians of 3)."""
    import statistics

    from ccmc.sweep.report import write_report
    from ccmc.sweep.store import Store, read_rows

    rows = read_rows(folder, plan).to_pylist()  # type: ignore[arg-type]
    n = len(rows)
    store_s, key_s, report_s = [], [], []
    for k in range(3):
        store = Store(scratch / f"store-{k}", plan)  # type: ignore[arg-type]
        t0 = time.perf_counter()
        for row in rows:
            store.add(row)
        store.flush()
        store_s.append((time.perf_counter() - t0) / n)
        t0 = time.perf_counter()
        for i in range(n):
            plan.run(i).key(plan)  # type: ignore[attr-defined]
        key_s.append((time.perf_counter() - t0) / n)
        t0 = time.perf_counter()
        write_report(plan, scratch / f"store-{k}")  # type: ignore[arg-type]
        report_s.append(time.perf_counter() - t0)
    return {
        "rows": n,
        "store_per_row_s": statistics.median(store_s),
        "key_per_run_s": statistics.median(key_s),
        "report_s": statistics.median(report_s),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--runs", type=int, default=10_000)
    parser.add_argument("--engines", default="local,dask")
    parser.add_argument("--json", type=Path, default=None)
    from ccmc.sweep import plan_sweep

    args = parser.parse_args()
    results: dict[str, object] = {"runs": args.runs, "load_before": os.getloadavg()}
    with tempfile.TemporaryDirectory() as tmp:
        sweep_file = Path(tmp) / "scaling.yaml"
        sweep_file.write_text(SWEEP.format(root=ROOT, runs=args.runs))
        plan = plan_sweep(sweep_file)
        last = Path(tmp) / "local-1"
        for engine in args.engines.split(",") if args.engines else []:
            for workers in (1, 2):
                figures = one(plan, engine, workers, Path(tmp) / f"{engine}-{workers}")
                results[f"{engine}-{workers}"] = figures
                print(
                    f"{engine:5s} {workers} workers: {figures['wall_s']:7.1f} s, {figures['runs_per_s']:6.1f} runs/s, "
                    f"runs' own time {figures['runs_own_time_s']:7.1f} s, overhead {100 * figures['overhead']:5.1f}%, "
                    f"(controller steps alone {figures['controller_step_time_s']:7.1f} s), errors {figures['errors']}, "
                    f"CPU {1e3 * figures['cpu_per_run_s']:.1f} ms a run",
                    flush=True,
                )
            one_, two = results[f"{engine}-1"], results[f"{engine}-2"]
            speedup = two["runs_per_s"] / one_["runs_per_s"]  # type: ignore[index]
            results[f"{engine}-speedup"] = speedup
            bound = 2 * one_["cpu_per_run_s"] / two["cpu_per_run_s"]  # type: ignore[index]
            results[f"{engine}-cpu-bound-speedup"] = bound
            print(
                f"{engine:5s} speed-up of 2 workers over 1: {speedup:.2f}x (with a core each, from the CPU time a run "
                f"took: {bound:.2f}x)",
                flush=True,
            )
            last = Path(tmp) / f"{engine}-1"
        if not args.engines:
            from ccmc.sweep import run_sweep

            run_sweep(plan, last, workers=2, report=False)
        costs = driver_costs(plan, last, Path(tmp))
        results["driver"] = costs
        print(
            f"driver, per run ({costs['rows']} rows): keeping its row {1e6 * costs['store_per_row_s']:.1f} us, "
            f"its key {1e6 * costs['key_per_run_s']:.1f} us; the report of them {costs['report_s']:.2f} s",
            flush=True,
        )
    results["load_after"] = os.getloadavg()
    print(f"load average before: {results['load_before']}, after: {results['load_after']}")
    if args.json is not None:
        args.json.write_text(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    main()
