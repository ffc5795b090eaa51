"""Plots of simulated runs (Fig. 3 style). matplotlib is imported only when a plot is drawn.

Figures are drawn with matplotlib's object API on an Agg canvas, so plotting never touches
pyplot's global state or a display. Every function returns the plotted data as
:class:`PlottedLine` records read back from the drawn lines, so tests can check that a
figure shows what the CSV says. Units: mm and rad, motion from the start pose in the
start frame's axes (:meth:`ccmc.simulate.Trajectory.motion`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ccmc.errors import CcmcError, InputError
from ccmc.kinematics.transforms import Array
from ccmc.simulate import Trajectory

if TYPE_CHECKING:
    from ccmc.output import Outputs

COMPONENTS = ("x", "y", "z")
COLOURS = ("tab:blue", "tab:orange", "tab:green")
IMAGE_FORMATS = ("png", "pdf", "svg", "svgz", "eps", "ps", "jpg", "jpeg", "tif", "tiff", "webp")
"""Image formats a plot can be written in, from the path's suffix (matplotlib's Agg and vector backends)."""
DESIRED, DEFICIENT, REDUNDANT = ":", "--", "-"
"""Line styles of Fig. 3: desired dotted, task-deficient dashed, task-redundant solid."""
DESIRED_STYLE: dict[str, Any] = {"lw": 2.6, "zorder": 3, "alpha": 0.9}
"""The desired line is drawn last and wider than the achieved ones (1 pt): where they agree its
dots sit on the achieved line as beads, instead of hiding under it."""
ACHIEVED_WIDTH = 1.0


def frame_axes_note(frame: str) -> str:
    """What the panels measure: the motion of ``frame`` from its start pose, in that pose's axes."""
    return (
        f"motion of frame '{frame}' from its start pose, in the axes of that start pose: "
        "translation x, y, z (mm), rotation vector rx, ry, rz (rad)"
    )


def _whole_steps(ax: Any) -> None:
    """Step ticks at whole numbers only (a 20-step run has no step 2.5)."""
    from matplotlib.ticker import MaxNLocator

    ax.xaxis.set_major_locator(MaxNLocator(integer=True))


class PlotError(CcmcError):
    """A plot cannot be drawn (for example matplotlib is not installed)."""


@dataclass(frozen=True)
class PlottedLine:
    """One drawn line: which axes (e.g. ``'rotate-view rotation'``), its label, its data."""

    axes: str
    label: str
    x: Array
    y: Array


def require_matplotlib() -> None:
    """Raise :class:`PlotError` with the install command if matplotlib is missing."""
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        raise PlotError("plots need matplotlib: pip install 'ccmc[plot]' (or pip install matplotlib)") from None


def _figure(width: float, height: float) -> Any:
    require_matplotlib()
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _collect(fig: Any, names: dict[Any, str]) -> list[PlottedLine]:
    out = []
    for ax, name in names.items():
        for line in ax.get_lines():
            label = str(line.get_label())
            if label.startswith("_"):
                continue
            x = np.asarray(line.get_xdata(), dtype=float)
            y = np.asarray(line.get_ydata(), dtype=float)
            out.append(PlottedLine(name, label, x, y))
    return out


def image_format(path: str | Path) -> str:
    """The image format of ``path`` from its suffix (``png`` without one); PlotError for one matplotlib lacks."""
    suffix = Path(path).suffix.lower().lstrip(".")
    if not suffix:
        return "png"
    if suffix not in IMAGE_FORMATS:
        raise PlotError(f"cannot draw a '.{suffix}' image; use one of: {', '.join('.' + f for f in IMAGE_FORMATS)}")
    return suffix


def check_plot_path(path: str | Path, what: str = "the plot") -> None:
    """Before a run: matplotlib is there and ``path`` names a format it draws (InputError otherwise)."""
    require_matplotlib()
    try:
        image_format(path)
    except PlotError as exc:
        raise InputError(f"{what} {path}: {exc}") from None


def _save(fig: Any, path: str | Path, outputs: Outputs | None = None) -> Path:
    """Draw ``fig`` to ``path`` whole or not at all (a temporary file renamed into place).

    With ``outputs`` the file joins that set (renamed by its commit); else it is committed here.
    """
    from ccmc.output import Outputs

    out = Path(path)
    kind = image_format(out)
    if outputs is None:
        with Outputs() as own:
            _save(fig, out, own)
            own.commit()
        return out
    if out not in outputs:
        outputs.add(out, "the plot")
    with outputs.writing(out) as where, open(where, "wb") as fh:
        fig.savefig(fh, format=kind)
    return out


def _shade_stops(ax: Any, run: Trajectory) -> None:
    """Grey band over the steps that did not execute the command."""
    bad = np.array([not r.ok for r in run.results])
    if not bad.any():
        return
    steps = np.arange(1, run.steps + 1)
    ax.fill_between(
        steps, 0, 1, where=bad, transform=ax.get_xaxis_transform(), color="0.85", step="mid", label="_not ok", zorder=0
    )


def plot_run(
    run: Trajectory, path: str | Path, frame: str | None = None, *, outputs: Outputs | None = None
) -> list[PlottedLine]:
    """Desired (dotted) and achieved (solid) motion of ``frame`` (default: the command frame).

    Two panels, translation (mm) and rotation (rad), against the step; steps that were not
    ``ok`` are shaded. Writes an image to ``path`` (PNG, or the format of its suffix), whole
    or not at all, or into ``outputs`` (:class:`ccmc.output.Outputs`); returns the plotted lines.
    """
    frame = frame or run.command_frame
    desired, achieved = run.motion(frame)
    steps = np.arange(1, run.steps + 1, dtype=float)
    fig = _figure(9.0, 6.0)
    ax_t, ax_r = fig.subplots(2, 1, sharex=True)
    names = {ax_t: "translation", ax_r: "rotation"}
    for ax, offset, unit in ((ax_t, 0, "mm"), (ax_r, 3, "rad")):
        for i, (c, colour) in enumerate(zip(COMPONENTS, COLOURS, strict=True)):
            comp = c if offset == 0 else f"r{c}"
            ax.plot(
                steps, achieved[:, offset + i], REDUNDANT, color=colour, lw=ACHIEVED_WIDTH, label=f"achieved {comp}"
            )
            ax.plot(steps, desired[:, offset + i], DESIRED, color=colour, label=f"desired {comp}", **DESIRED_STYLE)
        _shade_stops(ax, run)
        what = "translation" if offset == 0 else "rotation"
        ax.set_ylabel(f"{frame} {what} from start ({unit})")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize="small", ncols=3)
        _whole_steps(ax)
    ax_r.set_xlabel("step")
    counts = ", ".join(f"{k} {v}" for k, v in run.status_counts.items())
    fig.suptitle(
        f"{run.task.name} on {run.robot.name}: {run.mode}, {run.controller} ({counts})\n{frame_axes_note(frame)}",
        fontsize="medium",
    )
    lines = _collect(fig, names)
    _save(fig, path, outputs)
    return lines


def plot_fig3(
    pairs: Sequence[tuple[str, Trajectory, Trajectory]],
    path: str | Path,
    frame: str = "gaze",
    *,
    outputs: Outputs | None = None,
) -> list[PlottedLine]:
    """Fig. 3: per task a column of two panels (translation mm, rotation rad) of ``frame``.

    ``pairs`` holds ``(task name, redundant run, deficient run)``. Desired motion is dotted
    (from the redundant run; both runs share the start pose and command profile), the
    task-deficient robot dashed, the task-redundant robot solid, as in the paper.
    """
    fig = _figure(4.0 * max(len(pairs), 1), 6.5)
    axes = np.atleast_2d(fig.subplots(2, len(pairs), sharex="col", squeeze=False))
    names: dict[Any, str] = {}
    for col, (task, redundant, deficient) in enumerate(pairs):
        desired, ach_r = redundant.motion(frame)
        _, ach_d = deficient.motion(frame)
        steps_r = np.arange(1, redundant.steps + 1, dtype=float)
        steps_d = np.arange(1, deficient.steps + 1, dtype=float)
        for row, (offset, unit) in enumerate(((0, "mm"), (3, "rad"))):
            ax = axes[row, col]
            what = "translation" if offset == 0 else "rotation"
            names[ax] = f"{task} {what}"
            for i, (c, colour) in enumerate(zip(COMPONENTS, COLOURS, strict=True)):
                comp = c if offset == 0 else f"r{c}"
                ax.plot(steps_d, ach_d[:, offset + i], DEFICIENT, color=colour, label=f"{deficient.robot.name} {comp}")
                ax.plot(
                    steps_r,
                    ach_r[:, offset + i],
                    REDUNDANT,
                    color=colour,
                    lw=ACHIEVED_WIDTH,
                    label=f"{redundant.robot.name} {comp}",
                )
                ax.plot(
                    steps_r, desired[:, offset + i], DESIRED, color=colour, label=f"desired {comp}", **DESIRED_STYLE
                )
            ax.grid(True, alpha=0.3)
            _whole_steps(ax)
            ax.set_ylabel(f"{frame} {what} ({unit})")
            if row == 0:
                cmd = ", ".join(f"{v:g}" for v in redundant.profile[0])
                ax.set_title(f"{task}\ncommand [{cmd}]/step", fontsize="medium")
            else:
                ax.set_xlabel("step")
    _legend(fig, pairs)
    if pairs:
        fig.suptitle(f"Fig. 3: {frame_axes_note(frame)}", fontsize="medium")
    lines = _collect(fig, names)
    _save(fig, path, outputs)
    return lines


def _legend(fig: Any, pairs: Sequence[tuple[str, Trajectory, Trajectory]]) -> None:
    from matplotlib.lines import Line2D

    if not pairs:
        return
    _, redundant, deficient = pairs[0]
    handles = [Line2D([], [], color=c, label=f"{n} / r{n}") for n, c in zip(COMPONENTS, COLOURS, strict=True)]
    handles += [
        Line2D([], [], color="k", ls=DESIRED, lw=DESIRED_STYLE["lw"], label="desired"),
        Line2D([], [], color="k", ls=DEFICIENT, label=f"task-deficient ({deficient.robot.name})"),
        Line2D([], [], color="k", ls=REDUNDANT, lw=ACHIEVED_WIDTH, label=f"task-redundant ({redundant.robot.name})"),
    ]
    fig.legend(handles=handles, loc="outside lower center", ncols=len(handles), fontsize="small")
