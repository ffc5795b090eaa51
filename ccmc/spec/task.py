"""pydantic models of task files: Table I of the paper as data (see README, "Task files").

A task names the command frame, objectives (eq. 6, 9, 13, 16, 18) and hard constraints
(eq. 3-5, 7, 8, 10-12, 17, 19), each in a task frame (a robot frame or ``joints``), and
when each applies (``redundant``, ``deficient`` or ``always``: Table I's r,d column).
The builder methods give the Python API of the appendix's ``rc_add_objective`` /
``rc_add_constraint``.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Annotated, Any, Literal, Union, get_args, get_origin

from pydantic import AfterValidator, Discriminator, Field, Tag, field_validator, model_validator

from ccmc.errors import InputError
from ccmc.limits import MAX_VALUE, MAX_WEIGHT
from ccmc.spec.base import Spec
from ccmc.spec.envelope import KeepInSpec, KeepOutSpec, PartSpec, SceneFrameSpec
from ccmc.spec.term import TermSpec, When
from ccmc.spec.text import cut, shown

CARTESIAN_DOFS = ("x", "y", "z", "rx", "ry", "rz")
"""DOF names of a Cartesian frame: translation (mm) and rotation (rad) in its own axes."""

IMPORTANCE = {"H": 1.0, "M": 0.5, "L": 0.1}
"""Symbolic importance of the appendix: RC_WHI, RC_MED, RC_WLO."""

DIMENSION_SCALE = math.pi / 180.0
"""Default dimensional scale of translational / prismatic DOF (eq. 21): 1 mm weighs like 1 deg."""



def _importance(value: float) -> float:
    if not 0 <= value <= MAX_WEIGHT:
        raise ValueError(
            f"a weight is a number from 0 to {MAX_WEIGHT:g} (ccmc.limits.MAX_WEIGHT) or H, M, L; got {value:g}"
        )
    return value


def _letters(value: str) -> str:
    if not value or any(c not in IMPORTANCE for c in value):
        raise ValueError(
            f"weights '{cut(value)}': use letters H, M, L (e.g. 'HHHLLH') or numbers from 0 to {MAX_WEIGHT:g}"
        )
    return value


def _scale(value: float) -> float:
    if not 0 <= value <= MAX_WEIGHT:
        raise ValueError(f"a scale is a number from 0 to {MAX_WEIGHT:g} (ccmc.limits.MAX_WEIGHT); got {value:g}")
    return value


_RANGE = Field(json_schema_extra={"minimum": 0, "maximum": MAX_WEIGHT})  # for editors; the validators say why
Importance = Annotated[float, AfterValidator(_importance), _RANGE]
"""A numeric weight: 0 to ``MAX_WEIGHT`` (H is 1)."""
Weight = Importance | Literal["H", "M", "L"]
Weights = list[Weight] | Weight | Annotated[str, AfterValidator(_letters)]
"""Per-DOF importance: a list (one per DOF), one value for all, or letters such as 'HHHLLH'."""
Scale = Annotated[float, AfterValidator(_scale), _RANGE]
"""A dimensional scale (eq. 21): 0 to ``MAX_WEIGHT``."""
TargetName = Literal["command", "carried", "zero"]
Target = TargetName | list[float]
Dofs = list[str] | str | None
"""DOF names: a list, or one string such as 'x y' or 'rx ry rz'; None means all."""


class Relative(Spec):
    """A bound relative to the command's magnitude: ``relative * |dx_d[of]|``.

    ``of`` defaults to the kind of the constrained DOF (translation or rotation), the
    reading of Table I's ``0.001 * |dx_d|``.
    """

    relative: float = Field(ge=0, description="factor on the command magnitude")
    of: Literal["translation", "rotation", "all"] | None = None


Bound = float | str | Relative
"""Absolute (mm or rad, or text with a unit such as '0.5 deg') or relative to the command."""


class FrameTermSpec(TermSpec):
    """An entry on a task frame (``frame``, ``target``)."""

    frame: str = Field(description="a robot frame, or 'joints' for joint space")
    target: Target | None = Field(
        None,
        description="command, carried (command mapped by eq. 14-15), zero, or a constant vector; "
        "default: command in the command frame, zero elsewhere",
    )


class ObjectiveSpec(FrameTermSpec):
    """Minimize ``||W (dx_f - target)||`` (eq. 6, 9, 13, 16)."""

    weights: Weights = Field(description="importance per DOF: H, M, L (1.0, 0.5, 0.1) or numbers")
    scale: Scale | list[Scale] | None = Field(
        None, description="dimensional scale per DOF (default pi/180 for mm DOF, 1 for rad DOF, eq. 21)"
    )


class IntervalSpec(FrameTermSpec):
    """Per-DOF bounds on the error e = dx_f - target (eq. 8, 10): |e_i| <= bound, or lower/upper."""

    kind: Literal["interval"]
    dofs: Dofs = None
    bound: Bound | None = Field(None, description="symmetric bound |e_i| <= bound")
    lower: Bound | list[Bound] | None = Field(None, description="e_i >= lower (use with upper)")
    upper: Bound | list[Bound] | None = Field(None, description="e_i <= upper")

    @model_validator(mode="after")
    def _one_form(self) -> IntervalSpec:
        if self.bound is None and self.lower is None and self.upper is None:
            raise ValueError("give bound (symmetric) or lower and/or upper")
        if self.bound is not None and (self.lower is not None or self.upper is not None):
            raise ValueError("give either bound or lower/upper, not both")
        return self


class NormSpec(FrameTermSpec):
    """``||e[dofs]||_2 <= bound`` (eq. 3): an exact second-order cone."""

    kind: Literal["norm"]
    dofs: Dofs = None
    bound: Bound


class PolygonSpec(FrameTermSpec):
    """n half-planes approximating a 2-D norm bound (eq. 4), for QP-only solvers."""

    kind: Literal["polygon"]
    dofs: Dofs = None
    bound: Bound
    sides: int = Field(8, ge=3, le=1024, description="number of half-planes n")
    fit: Literal["outer", "inner"] = Field(
        "outer", description="outer: eq. (4) as printed (circumscribes the circle); inner: inside it"
    )


class LinearSpec(FrameTermSpec):
    """General linear constraint ``H e[dofs] >= h`` (eq. 5, 7)."""

    kind: Literal["linear"]
    dofs: Dofs = None
    H: list[list[float]] = Field(description="rows of coefficients, one column per DOF")
    h: list[float] = Field(description="right-hand side, one per row")

    @model_validator(mode="after")
    def _shapes(self) -> LinearSpec:
        if len(self.H) != len(self.h):
            raise ValueError(f"H has {len(self.H)} rows but h has {len(self.h)} entries")
        widths = {len(row) for row in self.H}
        if len(widths) > 1:
            raise ValueError(f"rows of H have different lengths {sorted(widths)}")
        return self


class JointLimitsSpec(TermSpec):
    """``q_lo - q <= dq <= q_hi - q`` (eq. 10-12) for the listed joints (default: all)."""

    kind: Literal["joint-limits"]
    frame: Literal["joints"] = "joints"
    joints: list[str] | Literal["all"] = "all"


# -- Section VI and beyond (docs/section6.md) -------------------------------------------------


class _UprightTerm(TermSpec):
    """The projected angle between a world "up" and a frame's y-axis, in that frame's x-y plane."""

    frame: str = Field(description="the view frame (z: view axis, y: image up), e.g. gaze")
    up: list[float] = Field([0.0, 0.0, 1.0], description="the world 'up' direction in base coordinates")
    angle: float | str = Field(
        0.0,
        description="target projected angle (rad, or '5 deg'; 0 = upright), or 'command': "
        "the angle turns only as the command rotates the frame (for rotate-view)",
    )

    @field_validator("up")
    @classmethod
    def _up(cls, v: list[float]) -> list[float]:
        if len(v) != 3 or not all(math.isfinite(x) for x in v) or math.hypot(*v) < 1e-9:
            raise ValueError(f"up must be a non-zero direction [x, y, z] in base coordinates, got {shown(v)}")
        return v


class UprightObjectiveSpec(_UprightTerm):
    """Section VI's upright camera: minimize the projected angle's error, ``w |phi - angle|``."""

    kind: Literal["upright"]
    weights: Weight | list[Weight] = Field("H", description="importance: H, M, L or a number (rad scale 1)")


class UprightSpec(_UprightTerm):
    """A hard bound on the projected angle's error after the step: ``|phi + dphi - angle| <= bound``."""

    kind: Literal["upright"]
    bound: float | str = Field(description="largest error of the projected angle (rad, or '2 deg')")


class RcmSpec(TermSpec):
    """A remote centre of motion (or fulcrum): the instrument shaft keeps passing through a port.

    The lateral displacement of the shaft at the port point after the step is bounded by eps:
    an exact second-order cone (``form: cone``) or ``sides`` half-planes (``form: polygon``,
    for QP-only backends). On a robot with passive joints this is the fulcrum constraint that
    determines their motion.
    """

    kind: Literal["rcm"]
    frame: str = Field(description="a frame on the instrument whose z-axis is the shaft axis, e.g. tool")
    port: str | list[float] = Field(
        description="a robot frame fixed to the base whose origin is the port, or [x, y, z] (mm, base)"
    )
    bound: float | str = Field(description="eps: the shaft's distance from the port point (mm)")
    margin: float | str | None = Field(
        None,
        description="the linearized bound is bound - margin, so that the nonlinear distance stays within "
        "bound (default 5% of bound)",
    )
    form: Literal["cone", "polygon"] = Field("cone", description="cone: exact SOC; polygon: half-planes (QP)")
    sides: int = Field(8, ge=3, le=1024, description="number of half-planes of the polygon form")
    fit: Literal["outer", "inner"] = Field(
        "inner", description="polygon inside the circle (inner: the eps bound always holds) or around it"
    )

    @field_validator("port")
    @classmethod
    def _port(cls, v: str | list[float]) -> str | list[float]:
        return _port_point(v)


def _port_point(v: str | list[float]) -> str | list[float]:
    if isinstance(v, list) and (len(v) != 3 or not all(math.isfinite(x) for x in v)):
        raise ValueError(f"port must be a frame name or 3 numbers [x, y, z] (mm, base), got {shown(v)}")
    return v


class RcmObjectiveSpec(TermSpec):
    """Pull the instrument shaft back to the port: minimize ``w ||o(dq)||``, the port's lateral
    offset from the shaft after the step (mm), so that an ``rcm`` constraint's bound is a safety
    limit the shaft stays well inside, not where it rides. Its rows are those of the task's
    first ``rcm`` constraint on the same frame and port, when it has one (moving either's port
    moves both)."""

    kind: Literal["rcm"]
    frame: str = Field(description="a frame on the instrument whose z-axis is the shaft axis, e.g. tool")
    port: str | list[float] = Field(
        description="a robot frame fixed to the base whose origin is the port, or [x, y, z] (mm, base)"
    )
    weights: Weight | list[Weight] = Field(
        "M", description="importance of the offset (one weight: H, M, L or a number), times scale"
    )
    scale: Scale | None = Field(
        None, description="dimensional scale of the offset (default pi/180 per mm: 1 mm weighs like 1 deg, eq. 21)"
    )

    @field_validator("port")
    @classmethod
    def _port(cls, v: str | list[float]) -> str | list[float]:
        return _port_point(v)


CONSTRAINT_KINDS: dict[str, type[Spec]] = {
    "interval": IntervalSpec,
    "norm": NormSpec,
    "polygon": PolygonSpec,
    "linear": LinearSpec,
    "joint-limits": JointLimitsSpec,
    "upright": UprightSpec,
    "rcm": RcmSpec,
    "keep-in": KeepInSpec,
    "keep-out": KeepOutSpec,
}
"""Constraint entries by ``kind``; :func:`register_kind` adds one (docs/extending.md)."""

OBJECTIVE_KINDS: dict[str, type[Spec]] = {"upright": UprightObjectiveSpec, "rcm": RcmObjectiveSpec}
"""Objective entries with a ``kind`` (an entry without one is a frame objective, :class:`ObjectiveSpec`)."""


def _constraint_entry() -> Any:
    return Annotated[Union[tuple(CONSTRAINT_KINDS.values())], Field(discriminator="kind")]  # noqa: UP007


def _objective_kind(value: object) -> str:
    # an entry with a kind is a kinded objective: a wrong kind is then reported at the kind's
    # position, with the kinds there are
    kind = value.get("kind") if isinstance(value, dict) else getattr(value, "kind", None)
    if kind is None:
        return "frame-objective"
    return kind if isinstance(kind, str) and kind in OBJECTIVE_KINDS else next(iter(OBJECTIVE_KINDS))


def _objective_entry() -> Any:
    tagged = [Annotated[ObjectiveSpec, Tag("frame-objective")]]
    tagged += [Annotated[model, Tag(kind)] for kind, model in OBJECTIVE_KINDS.items()]
    return Annotated[Union[tuple(tagged)], Discriminator(_objective_kind)]  # noqa: UP007


if TYPE_CHECKING:  # what a type checker sees: the shipped kinds
    ConstraintSpec = (
        IntervalSpec | NormSpec | PolygonSpec | LinearSpec | JointLimitsSpec | UprightSpec | RcmSpec | KeepInSpec
        | KeepOutSpec
    )
    ObjectiveEntry = ObjectiveSpec | UprightObjectiveSpec | RcmObjectiveSpec
else:
    ConstraintSpec = _constraint_entry()
    """A constraint: one of :data:`CONSTRAINT_KINDS`, told apart by ``kind``."""
    ObjectiveEntry = _objective_entry()
    """An objective: a frame objective (no ``kind``) or one of :data:`OBJECTIVE_KINDS`."""


def kind_of(model: type[Spec]) -> str:
    """The ``kind`` a spec model stands for: its ``kind: Literal['...']`` field's one value."""
    field = model.model_fields.get("kind")
    values = get_args(field.annotation) if field is not None else ()
    literal = field is not None and get_origin(field.annotation) is Literal
    if not literal or len(values) != 1 or not isinstance(values[0], str):
        raise InputError(f"{model.__name__} needs a field kind: Literal['<its kind>'] (one string)")
    return values[0]


def register_kind(model: type[Spec], *, objective: bool = False) -> None:
    """Accept entries of ``model`` in task files and specs (constraints, or ``objective``s) from
    now on: ``model`` is a :class:`TermSpec` subclass with a ``kind: Literal['...']`` field. Its
    builder is registered with :func:`ccmc.terms.registry.builds` (or both at once with
    :func:`ccmc.register_kind`)."""
    if not (isinstance(model, type) and issubclass(model, TermSpec)):
        raise InputError(f"a term kind's model derives from ccmc.spec.task.TermSpec, got {model!r}")
    kinds = OBJECTIVE_KINDS if objective else CONSTRAINT_KINDS
    kind = kind_of(model)
    if kinds.get(kind, model) is not model:
        what = "objective" if objective else "constraint"
        raise InputError(f"{what} kind '{kind}' is taken by {kinds[kind].__name__}")
    kinds[kind] = model
    _rebuild()


def unregister_kind(model: type[Spec], *, objective: bool = False) -> None:
    """Undo :func:`register_kind` (for tests and plugins that go away)."""
    kinds = OBJECTIVE_KINDS if objective else CONSTRAINT_KINDS
    kind = kind_of(model)
    if kinds.get(kind) is model:
        del kinds[kind]
        _rebuild()


def _rebuild() -> None:
    """TaskSpec and StageSpec take the kinds there are now."""
    constraints, objectives = _constraint_entry(), _objective_entry()
    globals().update(ConstraintSpec=constraints, ObjectiveEntry=objectives)
    StageSpec.model_fields["constraints"].annotation = list[constraints]  # type: ignore[valid-type]
    TaskSpec.model_fields["constraints"].annotation = list[constraints]  # type: ignore[valid-type]
    TaskSpec.model_fields["objectives"].annotation = list[objectives]  # type: ignore[valid-type]
    StageSpec.model_rebuild(force=True)
    TaskSpec.model_rebuild(force=True)


def _within_max_value(values: list[float], what: str) -> list[float]:
    """``values`` when each is within ``±MAX_VALUE`` (mm, rad: what a controller accepts at run time)."""
    big = [i for i, x in enumerate(values) if not abs(x) <= MAX_VALUE]
    if big:
        raise ValueError(
            f"{what} entries must be within ±{MAX_VALUE:g} (mm, rad; ccmc.limits.MAX_VALUE); "
            f"entry {big[0]} is {values[big[0]]:g}"
        )
    return values


class UntilSpec(Spec):
    """When a stage ends on an error: the goal distance, or an objective's residual, below a value."""

    distance: float | str | None = Field(None, description="the command frame within this of the stage goal (mm)")
    residual: str | None = Field(None, description="an objective's name: its weighted residual ...")
    below: float | None = Field(None, ge=0, description="... falls below this value")

    @model_validator(mode="after")
    def _one(self) -> UntilSpec:
        if (self.distance is None) == (self.residual is None):
            raise ValueError("give distance (to the stage goal) or residual (an objective) with below")
        if self.residual is not None and self.below is None:
            raise ValueError("residual needs below: the value its weighted residual must fall under")
        return self


class GoalSpec(Spec):
    """A position for the command frame's origin, approached along a straight line."""

    position: list[float] = Field(description="[x, y, z] in base coordinates (mm)")
    speed: float | str = Field(description="largest translation commanded per step (mm)")

    @field_validator("position")
    @classmethod
    def _three(cls, v: list[float]) -> list[float]:
        if len(v) != 3:
            raise ValueError(f"position needs 3 numbers [x, y, z] (mm, base), got {len(v)}")
        return _within_max_value(v, "position")


class StageSpec(Spec):
    """One stage of a staged task (Section IV-A-3): its weights, bounds, command, and when it ends.

    A stage ends after ``steps`` steps or when ``until`` holds, whichever comes first.
    Stages that add no ``constraints`` share one compiled problem: switching only sets values.
    """

    name: str
    steps: int | None = Field(None, ge=1, le=10_000_000, description="the stage ends after this many steps")
    until: UntilSpec | None = Field(None, description="the stage ends when this error is small enough")
    weights: dict[str, Weights] = Field(default_factory=dict, description="objective name -> weights")
    bounds: dict[str, Bound] = Field(default_factory=dict, description="constraint name -> bound")
    command: list[float] | None = Field(None, description="per-step command [x, y, z, rx, ry, rz] (mm, rad)")
    goal: GoalSpec | None = Field(None, description="per-step command towards a goal position")
    constraints: list[ConstraintSpec] = Field(
        default_factory=list, description="constraints of this stage only (a second compiled problem)"
    )

    @model_validator(mode="after")
    def _profile(self) -> StageSpec:
        if self.command is not None and self.goal is not None:
            raise ValueError("give command (fixed per step) or goal (towards a position), not both")
        if self.command is not None and len(self.command) != 6:
            raise ValueError(f"command needs 6 numbers [x, y, z, rx, ry, rz], got {len(self.command)}")
        if self.command is not None:
            _within_max_value(self.command, "command")
        if self.until is not None and self.until.distance is not None and self.goal is None:
            raise ValueError("until: distance needs a goal in this stage")
        return self


class ProtocolSpec(Spec):
    """A default command profile: ``steps`` uniform command steps (Section V-B)."""

    steps: int = Field(100, ge=1, le=10_000_000)
    command: list[float] = Field(description="the per-step command [x, y, z, rx, ry, rz] (mm, rad)")

    @field_validator("command")
    @classmethod
    def _six(cls, v: list[float]) -> list[float]:
        if len(v) != 6:
            raise ValueError(f"command needs 6 numbers [x, y, z, rx, ry, rz], got {len(v)}")
        return _within_max_value(v, "command")


class TaskSpec(Spec):
    """A task: command frame, objectives, constraints (one row group of Table I)."""

    name: str | None = None
    description: str | None = None
    command: str = Field(description="frame in which the operator's displacement dx_d is given")
    objectives: list[ObjectiveEntry] = Field(default_factory=list)
    constraints: list[ConstraintSpec] = Field(default_factory=list)
    protocol: ProtocolSpec | None = Field(None, description="default command profile for simulate/reproduce")
    geometry: dict[str, PartSpec] = Field(
        default_factory=dict, description="parts of the mechanism that keep-in / keep-out constraints name"
    )
    scene: dict[str, SceneFrameSpec] = Field(
        default_factory=dict, description="frames of the scene that regions are given in; movable at run time"
    )
    stages: list[StageSpec] = Field(
        default_factory=list, description="a staged task: run in order by ccmc.stages.StagedController"
    )

    # -- Python builder (the appendix's rc_add_objective / rc_add_constraint) --------------
    def add_objective(
        self,
        frame: str,
        weights: Weights,
        target: Target | None = None,
        *,
        scale: float | list[float] | None = None,
        when: When = "always",
        name: str | None = None,
    ) -> TaskSpec:
        """Add ``||W (dx_frame - target)||`` to the objective; returns self for chaining."""
        self.objectives.append(
            ObjectiveSpec(frame=frame, weights=weights, target=target, scale=scale, when=when, name=name)
        )
        return self

    def add_constraint(self, kind: str, frame: str = "joints", **fields: object) -> TaskSpec:
        """Add a hard constraint of ``kind`` (one of :data:`CONSTRAINT_KINDS`: interval, norm,
        polygon, linear, joint-limits, upright, rcm, and any registered one)."""
        models = CONSTRAINT_KINDS
        if kind not in models:
            from ccmc.errors import unknown_name

            raise InputError(unknown_name("constraint kind", kind, models))
        spec = models[kind].model_validate({"kind": kind, "frame": frame, **fields})
        self.constraints.append(spec)  # type: ignore[arg-type]
        return self

    def add_upright(self, frame: str = "gaze", weights: Weight = "H", **fields: object) -> TaskSpec:
        """Add Section VI's upright objective on ``frame`` (fields: up, angle, when, name)."""
        fields = {"kind": "upright", "frame": frame, "weights": weights, **fields}
        self.objectives.append(UprightObjectiveSpec.model_validate(fields))
        return self
