"""A sweep's report: ``report.md``, its figures, and the worst runs' step logs.

Read from the rows in ``DIR/runs`` (whatever session wrote them), so a resumed sweep's report
covers every run. The figures (matplotlib, ``ccmc[plot]``; without it the report says so):
the sweep file's ``plots`` (a ``map`` of a result over two axes, a ``line`` over one), or by
default a feasibility map over the first two numeric grid axes; histograms of the margins
and tracking errors. The worst runs (errors first, then the fewest ok steps, the largest
final tracking error, the smallest margin) are run again with a step log
(:mod:`ccmc.sweep.worst`), replayable with ``ccmc replay``.
"""

from __future__ import annotations

import json
import math
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from ccmc.output import Outputs
from ccmc.result import STATUSES
from ccmc.spec.sweep import PlotSpec
from ccmc.sweep.plan import Plan
from ccmc.sweep.run import status_column, text_value
from ccmc.sweep.store import read_rows


def _fmt(x: Any, digits: int = 4) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    if isinstance(x, float):
        return f"{x:.{digits}g}"
    return str(x)


def _column(table: Any, name: str) -> np.ndarray:
    """A numeric column as floats, NaN where empty (no Python object per row)."""
    import pyarrow as pa
    import pyarrow.compute as pc

    column = pc.fill_null(table.column(name).cast(pa.float64()), math.nan)
    return np.asarray(column.to_numpy(), dtype=float)


def _groups(keys: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
    """The distinct ``keys`` (floats: NaN is one key) and the row indices of each, in one sort."""
    order = np.argsort(keys, kind="stable")
    ordered = keys[order]
    if not len(ordered):
        return ordered, []
    same = (ordered[1:] == ordered[:-1]) | (np.isnan(ordered[1:]) & np.isnan(ordered[:-1]))
    starts = np.flatnonzero(np.concatenate([[True], ~same]))
    return ordered[starts], np.split(order, starts[1:])


def _text_codes(table: Any, name: str) -> tuple[list[Any], np.ndarray]:
    """A text column as (its distinct values, each row's code into them)."""
    encoded = table.column(name).combine_chunks().dictionary_encode()
    codes = np.asarray(encoded.indices.fill_null(-1).to_numpy(zero_copy_only=False), dtype=float)
    return encoded.dictionary.to_pylist(), codes


def _stats(values: np.ndarray) -> tuple[float, float, float, float]:
    v = values[np.isfinite(values)]
    if not len(v):
        return (math.nan,) * 4
    return float(v.min()), float(np.percentile(v, 5)), float(np.median(v)), float(v.max())


def write_report(plan: Plan, folder: Path) -> Path:
    """Write ``report.md`` (and figures, worst-run logs) into ``folder``; returns its path."""
    from ccmc.sweep.worst import write_worst

    table = read_rows(folder, plan)
    rows = table.num_rows
    lines = [f"# Sweep {plan.name}", ""]
    if plan.spec.description:
        lines += [plan.spec.description.strip(), ""]
    record = _manifest(folder)
    dims = [d for d in plan.dims if len(d.values) > 1]
    shape = " x ".join(f"{len(d.values)} {d.name}" for d in dims) or "1 grid point"
    lines.append(
        f"{plan.total} runs ({shape}" + (f", {plan.samples} samples each" if plan.samples > 1 else "") + f"); "
        f"{rows} in `runs/`."
    )
    if record:
        lines.append(
            f"Last session: {record.get('ran', 0)} runs on the {record.get('engine')} engine with "
            f"{record.get('workers')} workers in {_fmt(record.get('elapsed_s'), 3)} s "
            f"({_fmt(record.get('runs_per_s'), 3)} runs/s); {record.get('skipped_as_done', 0)} runs were already done."
        )
    lines.append("")
    if rows == 0:
        lines.append("No runs have finished yet.")
        return _write(folder, lines, [])
    ok = _column(table, "ok_fraction")
    no_error = np.asarray(table.column("error_kind").is_null().to_numpy(zero_copy_only=False), dtype=bool)
    lines += ["## Outcome", "", "| runs | every step ok | stopped (a step not ok) | errors |", "|---|---|---|---|"]
    n_err = int(np.sum(~no_error))
    all_ok = int(np.sum((ok == 1.0) & no_error))
    lines += [f"| {rows} | {all_ok} | {rows - all_ok - n_err} | {n_err} |", ""]
    statuses = {s: int(np.nansum(_column(table, status_column(s)))) for s in STATUSES}
    lines += ["Steps by status over all runs: " + ", ".join(f"{s} {n}" for s, n in statuses.items() if n) + ".", ""]
    first = _counts(table, "first_bad_status")
    if first:
        lines.append(
            "First step not ok, by status: " + ", ".join(f"{s} in {n} runs" for s, n in first.most_common()) + "."
        )
        blocking: Counter[str] = Counter()
        flat = table.column("first_bad_blocking").combine_chunks().flatten()
        for b, n in _value_counts(flat).items():
            blocking[b.split(":")[0]] += n
        if blocking:
            lines.append(
                "Blocking constraints at that step: "
                + ", ".join(f"{b} ({n})" for b, n in blocking.most_common(8))
                + "."
            )
        lines.append("")
    kinds = _counts(table, "error_kind")
    if kinds:
        lines.append(
            "Errors: " + ", ".join(f"{k} {n}" for k, n in kinds.most_common()) + " (the `error` column says each)."
        )
        lines.append("")
    # by axis
    final = _column(table, "track_final_mm")
    steps = _column(table, "steps")
    for d in dims:
        column = d.name
        header = f"| {column} | runs | every step ok | mean ok steps | median final error (mm) |"
        lines += [f"## By {column}", "", header,
                  "|---|---|---|---|---|"]  # fmt: skip
        numeric = d.axis is not None and d.axis.numeric
        if numeric:
            keys = _column(table, column)
            wanted = [(float(v), v) for v in d.values]
        else:
            names, keys = _text_codes(table, column)
            code = {name: float(k) for k, name in enumerate(names)}
            shown_of = plan.task_names if column == "task" else plan.robot_names if column == "robot" else None
            wanted = []
            for v in d.values:
                shown = shown_of[v] if shown_of is not None else v
                stored = shown if shown_of is not None or d.axis is None else text_value(shown)
                wanted.append((code.get(stored, math.nan), shown))
        distinct, members = _groups(keys)
        where = {float(k): m for k, m in zip(distinct, members, strict=True) if not math.isnan(k)}
        for key, shown in wanted:
            match = where.get(key)
            if match is None:
                continue
            f = final[match]
            lines.append(
                f"| {_fmt(shown)} | {len(match)} | {int(np.sum(ok[match] == 1.0))} "
                f"| {_fmt(float(np.mean(ok[match])) * float(np.mean(steps[match])))} "
                f"| {_fmt(float(np.nanmedian(f)) if np.isfinite(f).any() else None)} |"
            )
        lines.append("")
    # margins and errors
    lines += ["## Margins to the hard constraints", "",
              "Smallest slack of each constraint's rows over the executed steps of a run (mm or rad; "
              "negative: violated, linearized), across runs:", "",
              "| constraint | min | 5% | median | max | runs below 0 |", "|---|---|---|---|---|---|"]  # fmt: skip
    for c in plan.constraints:
        m = _column(table, f"margin.{c}")
        lo, p5, med, hi = _stats(m)
        below = int(np.sum(m < -1e-9))
        lines.append(f"| {c} | {_fmt(lo)} | {_fmt(p5)} | {_fmt(med)} | {_fmt(hi)} | {below} |")
    lines += ["", "| result | min | 5% | median | max |", "|---|---|---|---|---|"]
    for name, label in (("track_max_mm", "largest tracking error while ok (mm)"),
                        ("track_max_rad", "largest tracking error while ok (rad)"),
                        ("track_final_mm", "tracking error after the last step (mm)"),
                        ("shortfall", "shortfall of the commanded motion"),
                        ("solve_time_median_s", "median solve time of a run (s)"),
                        ("solve_time_p99_s", "99th percentile solve time of a run (s)")):  # fmt: skip
        lo, p5, med, hi = _stats(_column(table, name))
        lines.append(f"| {label} | {_fmt(lo)} | {_fmt(p5)} | {_fmt(med)} | {_fmt(hi)} |")
    worst_nonlinear = [(c, _stats(_column(table, f"nonlinear.{c}"))[3]) for c in plan.constraints]
    lines += ["", "Largest nonlinear violation (FK after the step) per constraint: "
              + ", ".join(f"{c} {_fmt(v)}" for c, v in worst_nonlinear) + ".", ""]  # fmt: skip
    figures = _figures(plan, table, folder)
    if figures:
        lines += ["## Figures", ""]
        lines += [f"![{title}]({name})" for name, title in figures]
        lines.append("")
    lines += write_worst(plan, table, folder)
    return _write(folder, lines, [])


def _counts(table: Any, name: str) -> Counter[str]:
    """How often each value of a text column occurs (empty ones not counted), most common first."""
    return _value_counts(table.column(name).combine_chunks())


def _value_counts(array: Any) -> Counter[str]:
    found: Counter[str] = Counter()
    for item in array.drop_null().value_counts().to_pylist():
        if item["values"]:
            found[item["values"]] = int(item["counts"])
    return found


def _manifest(folder: Path) -> dict[str, Any]:
    try:
        return dict(json.loads((folder / "sweep.json").read_text()))
    except (OSError, ValueError):
        return {}


def _write(folder: Path, lines: list[str], _: list[str]) -> Path:
    target = folder / "report.md"
    with Outputs() as outs:
        outs.add(target, "the report")
        outs.write_text(target, "\n".join(lines).rstrip() + "\n")
        outs.commit()
    return target


# -- figures ------------------------------------------------------------------------------


def _default_plots(plan: Plan) -> list[PlotSpec]:
    numeric = [d for d in plan.dims if d.axis is not None and d.axis.numeric and len(d.values) > 1]
    out = []
    if len(numeric) >= 2:
        out.append(PlotSpec(kind="map", x=numeric[0].name, y=numeric[1].name))
    elif len(numeric) == 1:
        out.append(PlotSpec(kind="line", x=numeric[0].name))
    return out


def _figures(plan: Plan, table: Any, folder: Path) -> list[tuple[str, str]]:
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        return [("", "figures need matplotlib: pip install 'ccmc[plot]'")]
    from ccmc.plots import _figure

    made: list[tuple[str, str]] = []
    with Outputs() as outs:
        for i, spec in enumerate(plan.spec.plots or _default_plots(plan)):
            name = f"plot-{i + 1}-{spec.kind}.png"
            fig = _figure(6.4, 4.8)
            ax = fig.add_subplot(1, 1, 1)
            title = spec.title or _draw(spec, table, ax, fig)
            if spec.title:
                _draw(spec, table, ax, fig)
            ax.set_title(title, fontsize=10)
            outs.add(folder / name, "a figure")
            fig.savefig(outs.path(folder / name), dpi=110, bbox_inches="tight")
            made.append((name, title))
        hist = [c for c in plan.constraints if np.isfinite(_column(table, f"margin.{c}")).any()]
        if hist:
            fig = _figure(3.2 * min(3, len(hist)) + 0.5, 2.8 * math.ceil(len(hist) / 3))
            for k, c in enumerate(hist):
                ax = fig.add_subplot(math.ceil(len(hist) / 3), min(3, len(hist)), k + 1)
                v = _column(table, f"margin.{c}")
                ax.hist(v[np.isfinite(v)], bins=30)
                ax.set_title(f"min margin: {c}", fontsize=8)
            outs.add(folder / "margins.png", "a figure")
            fig.savefig(outs.path(folder / "margins.png"), dpi=110, bbox_inches="tight")
            made.append(("margins.png", "smallest margin per run, per hard constraint"))
        v = _column(table, "track_final_mm")
        if np.isfinite(v).any():
            fig = _figure(6.4, 3.2)
            ax = fig.add_subplot(1, 2, 1)
            ax.hist(v[np.isfinite(v)], bins=30)
            ax.set_xlabel("final tracking error (mm)")
            ax = fig.add_subplot(1, 2, 2)
            r = _column(table, "track_final_rad")
            ax.hist(r[np.isfinite(r)], bins=30)
            ax.set_xlabel("final tracking error (rad)")
            outs.add(folder / "errors.png", "a figure")
            fig.savefig(outs.path(folder / "errors.png"), dpi=110, bbox_inches="tight")
            made.append(("errors.png", "tracking error of the command frame after the last step"))
        outs.commit()
    return made


def _draw(spec: PlotSpec, table: Any, ax: Any, fig: Any) -> str:
    x = _column(table, spec.x)
    if spec.kind == "map":
        assert spec.y is not None
        y = _column(table, spec.y)
        z = _column(table, spec.value)
        xs, ys = np.unique(x[np.isfinite(x)]), np.unique(y[np.isfinite(y)])
        grid = np.full((len(ys), len(xs)), np.nan)
        sel = np.isfinite(x) & np.isfinite(y) & np.isfinite(z)
        cell = np.searchsorted(ys, y[sel]) * len(xs) + np.searchsorted(xs, x[sel])
        count = np.bincount(cell, minlength=grid.size)
        total = np.bincount(cell, weights=z[sel], minlength=grid.size)
        with np.errstate(invalid="ignore", divide="ignore"):
            grid.flat[:] = np.where(count > 0, total / np.maximum(count, 1), np.nan)
        extent = _edges(xs) + _edges(ys)
        image = ax.imshow(grid, origin="lower", aspect="auto", extent=extent, cmap="viridis")
        fig.colorbar(image, ax=ax, label=spec.value)
        ax.set_xlabel(spec.x)
        ax.set_ylabel(spec.y)
        if spec.log:
            ax.set_xscale("log")
        return f"{spec.value} over {spec.x} and {spec.y} (mean over the other axes)"
    value = spec.y or "ok_fraction"
    y = _column(table, value)
    distinct, members = _groups(x)
    keep = ~np.isnan(distinct)
    xs = distinct[keep]
    med = [float(np.nanmedian(y[m])) if np.isfinite(y[m]).any() else np.nan
           for m, k in zip(members, keep, strict=True) if k]  # fmt: skip
    ax.plot(xs, med, "o-")
    ax.set_xlabel(spec.x)
    ax.set_ylabel(value)
    if spec.log:
        ax.set_xscale("log")
    if spec.log_y:
        ax.set_yscale("log")
    ax.grid(True, alpha=0.3)
    return f"{value} against {spec.x} (median over the other axes)"


def _edges(values: np.ndarray) -> list[float]:
    if len(values) == 1:
        return [float(values[0]) - 0.5, float(values[0]) + 0.5]
    step = (values[-1] - values[0]) / (len(values) - 1)
    return [float(values[0] - step / 2), float(values[-1] + step / 2)]
