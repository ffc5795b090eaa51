"""The rows of a sweep on disk: a Parquet dataset of part files in ``DIR/runs/``.

Rows are kept in memory as they arrive and written as one part file
(``runs/part-<n>.parquet``) every :data:`FLUSH_ROWS` rows or :data:`FLUSH_SECONDS` seconds,
at the end, and on an interruption. Each part is written to a hidden temporary file beside
it, flushed to disk and renamed: a part is whole or absent, so a sweep killed at any moment
leaves only whole parts, and ``--resume`` runs what they do not hold. The folder reads as one
table (``pyarrow.dataset.dataset(DIR / "runs")``, ``pandas.read_parquet(DIR / "runs")``);
:func:`read_rows` gives this sweep's rows of it, one per run key.
"""

from __future__ import annotations

import os
import re
import time
from pathlib import Path
from typing import Any

from ccmc.errors import CcmcError
from ccmc.output import OutputError, reason
from ccmc.result import STATUSES
from ccmc.sweep.plan import Plan
from ccmc.sweep.run import TIMING_COLUMNS, status_column

FLUSH_ROWS = 5000
FLUSH_SECONDS = 30.0
RUNS_FOLDER = "runs"
PLAN_KEY = b"ccmc_sweep_plan"
"""Parquet metadata of a part: the id of the plan whose runs it holds."""
_PART = re.compile(r"^part-(\d{6,})\.parquet$")


def import_pyarrow() -> Any:
    try:
        import pyarrow
        import pyarrow.parquet
    except ImportError:
        raise CcmcError("ccmc sweep writes Parquet: pip install 'ccmc[sweep]' (pyarrow)") from None
    return pyarrow


def schema(plan: Plan) -> Any:
    """The columns of every row of ``plan``, typed (pyarrow schema)."""
    pa = import_pyarrow()
    f64, i64, text = pa.float64(), pa.int64(), pa.string()
    fields = [
        ("index", i64), ("key", text), ("sample", i64), ("task", text), ("robot", text), ("backend", text),
        ("mode", text),
    ]  # fmt: skip
    fields += [(a.column, f64 if a.numeric else text) for a in plan.axes]
    fields += [("q0", pa.list_(f64)), ("steps", i64), ("steps_run", i64)]
    fields += [(status_column(s), i64) for s in STATUSES]
    fields += [("steps_other", i64), ("ok_fraction", f64), ("first_bad_step", i64), ("first_bad_status", text)]
    fields += [("first_bad_message", text), ("first_bad_blocking", pa.list_(text))]
    fields += [(c, f64) for c in ("track_max_mm", "track_max_rad", "track_final_mm", "track_final_rad", "shortfall")]
    fields += [(f"margin.{c}", f64) for c in plan.constraints]
    fields += [(f"nonlinear.{c}", f64) for c in plan.constraints]
    fields += [(f"residual.{o}", f64) for o in plan.objectives]
    fields += [("error", text), ("error_kind", text)]
    fields += [(c, f64) for c in TIMING_COLUMNS]
    return pa.schema(fields)


class Store:
    """Part files of ``folder``: :meth:`add` rows, :meth:`flush` them into a new part."""

    def __init__(self, folder: Path, plan: Plan) -> None:
        self.folder = folder / RUNS_FOLDER
        self.plan = plan
        self.schema = schema(plan)
        self.rows: list[dict[str, Any]] = []
        self.written = 0
        self._last = time.monotonic()
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputError(f"cannot create {self.folder}: {reason(exc)}", reason(exc)) from None
        numbers = [int(m.group(1)) for p in self.folder.iterdir() if (m := _PART.match(p.name))]
        self._next = max(numbers, default=-1) + 1

    def parts(self) -> list[Path]:
        return sorted(p for p in self.folder.iterdir() if _PART.match(p.name))

    def add(self, row: dict[str, Any]) -> None:
        self.rows.append(row)
        if len(self.rows) >= FLUSH_ROWS or time.monotonic() - self._last > FLUSH_SECONDS:
            self.flush()

    def flush(self) -> None:
        """Write the rows held into a new part file (atomically); nothing if there are none."""
        self._last = time.monotonic()
        if not self.rows:
            return
        pa = import_pyarrow()
        import pyarrow.parquet as pq

        table = pa.Table.from_pylist(self.rows, schema=self.schema.with_metadata({PLAN_KEY: self.plan.id}))
        target = self.folder / f"part-{self._next:06d}.parquet"
        temp = self.folder / f".{target.name}.{os.getpid()}.tmp"
        try:
            pq.write_table(table, temp)
            fd = os.open(temp, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
            os.replace(temp, target)
        except OSError as exc:
            temp.unlink(missing_ok=True)
            raise OutputError(f"cannot write {target}: {reason(exc)}", reason(exc)) from None
        self._next += 1
        self.written += len(self.rows)
        self.rows = []

    def keys(self) -> set[str]:
        """The run keys of every row already on disk (``--resume`` skips them)."""
        import pyarrow.parquet as pq

        found: set[str] = set()
        for part in self.parts():
            try:
                found.update(pq.read_table(part, columns=["key"]).column("key").to_pylist())
            except Exception as exc:
                raise CcmcError(
                    f"{part}: not a readable part of a sweep ({type(exc).__name__}); move it away"
                ) from None
        return found


def read_rows(folder: Path, plan: Plan, columns: list[str] | None = None) -> Any:
    """This plan's rows under ``folder/runs``, one per run, sorted by run index, as a pyarrow
    Table of ``plan``'s schema. Rows written for an earlier version of the sweep file count
    when their key is a run of this plan (their ``index`` is then this plan's)."""
    pa = import_pyarrow()
    import pyarrow.compute as pc
    import pyarrow.parquet as pq

    wanted = schema(plan)
    tables = []
    index_of: dict[str, int] | None = None
    for part in sorted((folder / RUNS_FOLDER).glob("part-*.parquet")):
        table = pq.read_table(part)
        if (table.schema.metadata or {}).get(PLAN_KEY) != plan.id.encode():
            if table.schema.names != wanted.names:
                continue  # another sweep's columns: none of its runs is one of this plan
            if index_of is None:
                index_of = {plan.run(i).key(plan): i for i in range(plan.total)}
            keys = pa.array(list(index_of), pa.string())
            table = table.filter(pc.is_in(table.column("key"), value_set=keys))
            index = pa.array([index_of[k] for k in table.column("key").to_pylist()], pa.int64())
            table = table.set_column(0, "index", index)
        tables.append(table.replace_schema_metadata(None).cast(wanted))
    table = pa.concat_tables(tables) if tables else wanted.empty_table()
    if table.num_rows:
        # one row per key: the first written
        _, first = _unique_first(table.column("key").to_pylist())
        table = table.take(pa.array(first))
        table = table.sort_by("index")
    if columns is not None:
        table = table.select(columns)
    return table


def _unique_first(keys: list[str]) -> tuple[list[str], list[int]]:
    seen: dict[str, int] = {}
    for i, k in enumerate(keys):
        seen.setdefault(k, i)
    return list(seen), sorted(seen.values())
