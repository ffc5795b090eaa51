"""pydantic model of sweep files: a campaign of runs over tasks, robots, starts, commands and weights.

A sweep names task and robot files (relative to the sweep file), the run settings shared by
every run (steps, command, mode, backend) and a list of ``axes``. Each axis varies one thing
(``start`` joint, start ``pose`` of a frame, a ``command`` DOF or the whole command, an
objective's ``weight``, a constraint's ``bound`` or ``margin``, a joint ``limit``) over values
given by one generator: ``values`` or ``grid`` / ``log`` (every value, a grid axis) or
``uniform`` / ``normal`` / ``choice`` (``samples`` seeded random draws). The runs are every
combination of the grid axes (and of the listed tasks, robots, modes and backends), each with
``samples`` draws of the random axes. What the names mean is checked against the robots and
tasks when the sweep is planned (:mod:`ccmc.sweep.plan`), with the same ``file:line:col``.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import Field, field_validator, model_validator

from ccmc.limits import MAX_STEPS, MAX_SWEEP_AXIS_VALUES, MAX_SWEEP_SAMPLES, MAX_WEIGHT
from ccmc.spec.base import Spec
from ccmc.spec.task import Relative

Number = float | str
"""A plain number (mm or rad) or text with a unit, e.g. ``'5 deg'``, ``'2 mm'``."""

Vector = list[Number]


class SegmentSpec(Spec):
    """A stretch of a command sequence: ``steps`` steps of the same per-step ``command``."""

    steps: int = Field(ge=1, le=MAX_STEPS, description="number of steps of this segment")
    command: Vector = Field(description="per-step command x, y, z, rx, ry, rz (mm, rad) in the command frame")


Sequence = list[SegmentSpec]
"""A command sequence: segments run in order; the run's steps are their sum."""

AxisValue = float | str | Relative | list[float | str] | list[SegmentSpec]
"""One value of an axis: a number (or text with a unit), a relative bound, a vector, a sequence."""


class RangeSpec(Spec):
    """``count`` values from ``from`` to ``to`` (both included): evenly spaced, or geometric for ``log``."""

    start: Number = Field(alias="from", description="first value")
    stop: Number = Field(alias="to", description="last value")
    count: int = Field(ge=1, le=MAX_SWEEP_AXIS_VALUES, description="number of values")


class UniformSpec(Spec):
    """Random values drawn uniformly from ``[low, high]``."""

    low: Number
    high: Number


class NormalSpec(Spec):
    """Random values from a normal distribution (``sd`` >= 0), optionally clipped to ``[low, high]``."""

    mean: Number
    sd: Number
    low: Number | None = None
    high: Number | None = None


class PoseDofSpec(Spec):
    """One DOF of a frame's start pose: an offset from the frame's pose at the run's start joints."""

    frame: str = Field(description="a Cartesian frame of the robot")
    dof: Literal["x", "y", "z", "rx", "ry", "rz"] = Field(description="DOF in the frame's own axes (mm, rad)")


class LimitSpec(Spec):
    """One joint limit."""

    joint: str
    side: Literal["lower", "upper"]


TARGETS = ("start", "pose", "command", "weight", "bound", "margin", "limit")
"""What an axis may vary (exactly one per axis)."""
GRID_GENERATORS = ("values", "grid", "log")
RANDOM_GENERATORS = ("uniform", "normal", "choice")
GENERATORS = GRID_GENERATORS + RANDOM_GENERATORS


class AxisSpec(Spec):
    """One thing varied over values: exactly one target key and one generator key."""

    name: str | None = Field(None, description="column name in the results (default: derived, e.g. start.d1)")
    start: str | None = Field(None, description="a joint: its value at the start of the run (mm or rad)")
    pose: PoseDofSpec | None = Field(None, description="a start pose DOF of a frame; the start joints follow by IK")
    command: str | None = Field(
        None, description="a command DOF (x .. rz: that entry of every step's command) or 'all' (vectors or sequences)"
    )
    weight: str | None = Field(None, description="an objective: its importance (one value or one per DOF)")
    bound: str | None = Field(None, description="a constraint: its bound (a number, text with a unit, {relative: k})")
    margin: str | None = Field(
        None, description="an rcm, keep-in or keep-out constraint: its margin (mm); column margin_mm.<constraint>"
    )
    limit: LimitSpec | None = Field(None, description="a joint limit (mm or rad)")
    values: list[AxisValue] | None = Field(None, description="every value listed (a grid axis)")
    grid: RangeSpec | None = Field(None, description="evenly spaced values (a grid axis)")
    log: RangeSpec | None = Field(None, description="geometrically spaced values, from and to > 0 (a grid axis)")
    uniform: UniformSpec | None = Field(None, description="random values, uniform in [low, high]")
    normal: NormalSpec | None = Field(None, description="random values, normal (mean, sd)")
    choice: list[AxisValue] | None = Field(None, description="random values, one of these with equal chance")

    @field_validator("values", "choice")
    @classmethod
    def _some(cls, v: list[Any] | None) -> list[Any] | None:
        if v is not None and not 1 <= len(v) <= MAX_SWEEP_AXIS_VALUES:
            raise ValueError(f"give 1 to {MAX_SWEEP_AXIS_VALUES} values (ccmc.limits.MAX_SWEEP_AXIS_VALUES)")
        return v

    @model_validator(mode="after")
    def _one_each(self) -> AxisSpec:
        targets = [t for t in TARGETS if getattr(self, t) is not None]
        generators = [g for g in GENERATORS if getattr(self, g) is not None]
        if len(targets) != 1:
            given = f"got {', '.join(targets)}" if targets else "got none"
            raise ValueError(f"an axis varies exactly one of {', '.join(TARGETS)} ({given})")
        if len(generators) != 1:
            given = f"got {', '.join(generators)}" if generators else "got none"
            raise ValueError(f"an axis has exactly one of {', '.join(GENERATORS)} ({given})")
        return self

    @property
    def target(self) -> str:
        return next(t for t in TARGETS if getattr(self, t) is not None)

    @property
    def generator(self) -> str:
        return next(g for g in GENERATORS if getattr(self, g) is not None)

    @property
    def random(self) -> bool:
        return self.generator in RANDOM_GENERATORS

    def default_name(self) -> str:
        """``start.d1``, ``pose.gaze.x``, ``command.rx``, ``weight.joints``, ``limit.d3.lower``,
        ``margin_mm.organ``..."""
        if self.pose is not None:
            return f"pose.{self.pose.frame}.{self.pose.dof}"
        if self.limit is not None:
            return f"limit.{self.limit.joint}.{self.limit.side}"
        if self.margin is not None:  # margin.<constraint> is the run's smallest slack to it
            return f"margin_mm.{self.margin}"
        return f"{self.target}.{getattr(self, self.target)}"

    @property
    def column(self) -> str:
        return self.name or self.default_name()


class PlotSpec(Spec):
    """A figure of the report: a ``map`` of a value over two axes, or a ``line`` over one."""

    kind: Literal["map", "line"]
    x: str = Field(description="an axis name (its column)")
    y: str | None = Field(None, description="map: the second axis; line: the value plotted (default ok_fraction)")
    value: str = Field("ok_fraction", description="map: the result column shown in colour")
    log: bool = Field(False, description="logarithmic x axis")
    log_y: bool = Field(False, description="line: logarithmic y axis (values <= 0 are not drawn)")
    title: str | None = None


ModeName = Literal["incremental", "closed-loop"]


def _one_or_many(value: Any) -> Any:
    return [value] if isinstance(value, str) else value


class SweepSpec(Spec):
    """A sweep file."""

    name: str | None = Field(None, description="name of the sweep (default: the file name)")
    description: str | None = None
    tasks: Annotated[list[str], Field(min_length=1, max_length=64)] = Field(
        description="task files, relative to the sweep file"
    )
    robots: Annotated[list[str], Field(min_length=1, max_length=64)] = Field(
        description="robot files, relative to the sweep file"
    )
    steps: int | None = Field(None, ge=1, le=MAX_STEPS, description="steps per run (default: each task's protocol)")
    command: Vector | Sequence | None = Field(
        None, description="per-step command or a sequence of {steps, command} (default: each task's protocol)"
    )
    modes: list[ModeName] | ModeName = Field(
        default_factory=lambda: ["incremental"],  # type: ignore[arg-type]
        description="incremental, closed-loop, or a list of both",
    )
    backends: list[str] | str = Field(
        default_factory=lambda: ["clarabel"], description="solver backends (one or a list)"
    )
    seed: int = Field(0, ge=0, le=2**63 - 1, description="seed of every random axis")
    samples: int = Field(1, ge=1, le=MAX_SWEEP_SAMPLES, description="random draws per grid point")
    timeout: float = Field(60.0, gt=0, le=86400, description="a run stops after this long (s) and is an error row")
    worst: int = Field(5, ge=0, le=100, description="how many of the worst runs get a step log to replay")
    axes: Annotated[list[AxisSpec], Field(max_length=32)] = Field(default_factory=list, description="what varies")
    plots: Annotated[list[PlotSpec], Field(max_length=32)] = Field(default_factory=list, description="report figures")

    @field_validator("modes", "backends", mode="before")
    @classmethod
    def _listed(cls, v: Any) -> Any:
        return _one_or_many(v)

    @field_validator("modes", "backends")
    @classmethod
    def _distinct(cls, v: list[str]) -> list[str]:
        if not v:
            raise ValueError("give at least one")
        if len(set(v)) != len(v):
            raise ValueError("a value is listed twice")
        return v

    @model_validator(mode="after")
    def _axes(self) -> SweepSpec:
        names = [a.column for a in self.axes]
        for name in names:
            if names.count(name) > 1:
                raise ValueError(f"two axes are named '{name}': give one of them a name")
        if self.samples > 1 and not any(a.random for a in self.axes):
            raise ValueError("samples > 1 repeats identical runs: add a random axis (uniform, normal, choice)")
        return self


WEIGHT_RANGE = (0.0, MAX_WEIGHT)
"""What a weight axis's values may be (importance, as in task files)."""
