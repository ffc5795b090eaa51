"""What a worker does with a batch, on every engine: the same function, the same rows.

:func:`run_batch` runs a batch (run indices that share one compiled problem) and returns its
rows; ``on_row`` hears each row as it is made (the local pool sends it to the driver at once,
so a worker that dies loses only the run it was in). Compiled problems are kept per process
(:data:`CACHE`, the last :data:`CACHE_SIZE` used), so a worker compiles each robot x task
variant once, however many batches of it it gets.
"""

from __future__ import annotations

import json
from collections import OrderedDict
from collections.abc import Sequence
from typing import Any

from ccmc.sweep.plan import Plan
from ccmc.sweep.run import Prepared, RowCallback, execute, prepare

CACHE_SIZE = 8
"""Compiled problems a worker process keeps (least recently used dropped first)."""

CACHE: OrderedDict[tuple[str, str], Prepared] = OrderedDict()
"""Per process: (plan id, compile key) -> prepared controller."""

COMPILES = [0]
"""Per process: how many problems this process compiled (for tests and benchmarks)."""


def prepared_for(plan: Plan, index: int) -> Prepared:
    run = plan.run(index)
    key = (plan.id, json.dumps(run.compile_key(), sort_keys=True))
    found = CACHE.get(key)
    if found is not None:
        CACHE.move_to_end(key)
        return found
    made = prepare(plan, run)
    COMPILES[0] += 1
    CACHE[key] = made
    while len(CACHE) > CACHE_SIZE:
        CACHE.popitem(last=False)
    return made


def run_batch(plan: Plan, indices: Sequence[int], on_row: RowCallback | None = None) -> list[dict[str, Any]]:
    """Rows of the runs ``indices`` (one compiled problem), in that order."""
    rows = []
    for index in indices:
        run = plan.run(index)
        row = execute(plan, run, prepared_for(plan, index))
        if on_row is not None:
            on_row(row)
        rows.append(row)
    return rows
