"""Sweeps: campaigns of runs over tasks, robots, start poses, commands, weights and bounds.

``plan_sweep(path)`` reads and checks a sweep file into a :class:`Plan`; ``run_sweep(plan, out)``
runs it on the local pool (or a Dask cluster) into a folder of Parquet rows, a report, figures
and the worst runs' step logs. See docs/sweeps.md.
"""

from ccmc.sweep.campaign import SweepOutcome, run_sweep
from ccmc.sweep.plan import Plan, RunSpec, load_sweep, plan_sweep
from ccmc.sweep.worker import run_batch

__all__ = ["Plan", "RunSpec", "SweepOutcome", "load_sweep", "plan_sweep", "run_batch", "run_sweep"]
