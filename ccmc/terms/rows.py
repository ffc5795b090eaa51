"""What a term declares once: its rows, as coefficients on the error of a source of rows.

A term's mathematics is written once, as one :class:`Block`. The rows of a block act on
the error ``e = J_S dq - t`` of a :class:`Source`, d rows of the step's kinematics (``J_S``,
one column per joint) with their target ``t``:

* ``objective``: the residual rows ``C e`` (minimized in the least-squares sense);
* ``inequality``: ``C e <= beta``;
* ``cone``: ``||C e||_2 <= beta`` (one beta);

with, per row, ``beta = a + b |dx_d[of]| + Q q[dofs]`` clamped into ``[floor, cap]``, plus what
an optional ``dynamic`` function of the step adds. A source is a frame's DOF with a target
(:class:`FrameRows`: linear in the stacked Jacobians and the target vector, which the fast path
lays out as constant coefficients) or rows that a function writes each step from the poses
(:class:`StepRows`: the upright angle, the rcm port offset).

From blocks alone the compiler makes the cvxpy problem (:mod:`ccmc.compiler`), the fast path
its stacked arrays (:mod:`ccmc.problem`), and the checker (:mod:`ccmc.checker`) reads the
same arrays: no engine module names a term class.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from ccmc.errors import InputError
from ccmc.kinematics.transforms import Array
from ccmc.revision import Sealed
from ccmc.values import frozen

if TYPE_CHECKING:
    from ccmc.problem import StepView

Stack = Literal["objective", "inequality", "cone"]
MAGNITUDES = ("translation", "rotation", "all")
"""What a relative bound scales with: |dx_d[x, y, z]|, |dx_d[rx, ry, rz]| or |dx_d|."""

TARGETS = ("command", "carried", "zero", "constant")
"""A frame source's target: the command itself, the command carried into the frame (eq. 14-15),
zero, or a constant vector."""


class Source(Sealed):
    """d rows of the step's kinematics and their target: the error ``e = J_S dq - t``."""

    FIXED = frozenset({"frame", "size"})
    REBUILD = "compile the task anew"
    frame: str
    size: int
    """d, the number of rows."""
    frame_dofs = True
    """True when the rows are DOF of the frame, whose rank the controller's singular test checks."""

    def prepare(self) -> None:
        """Build what the per-step writes need, once, before the first step: ``compile_task``
        calls it (``ccmc validate``, which makes terms but never steps, does not)."""


@dataclass(eq=False)
class FrameRows(Source):
    """DOF ``dofs`` of ``frame`` (or of joint space, frame ``joints``) with a target of kind
    ``command``, ``carried``, ``zero`` or ``constant`` (then ``constant``, one entry per DOF
    of the frame): ``e = J[dofs] dq - target[dofs]``."""

    frame: str
    dofs: Array
    target_kind: str
    constant: Array | None = None
    frame_size: int = 6
    """DOF of the frame: 6, or n for joint space."""

    FIXED = frozenset({"frame", "dofs", "target_kind", "constant", "frame_size", "size"})

    def __post_init__(self) -> None:
        if self.target_kind not in TARGETS:
            raise InputError(f"a target is one of {', '.join(TARGETS)}, not {self.target_kind!r}")
        self.dofs = frozen(self.dofs, dtype=np.intp)
        if self.constant is not None:
            self.constant = frozen(self.constant)
        self.size = len(self.dofs)
        self.seal()


class StepRows(Source, ABC):
    """Rows that depend on the pose in a nonlinear way, written by :meth:`write` each step."""

    frame_dofs = False

    @abstractmethod
    def write(self, step: StepView, J: Array, t: Array) -> None:
        """This step's rows into ``J`` (d, n) and their target into ``t`` (d)."""

    @abstractmethod
    def actual_error(self, displacement: Array) -> Array:
        """The error e (d) after the frame's actual motion ``displacement`` (6: [p; rotation
        vector] in its axes at the step's q), for the FK check of the step."""

    def started_outside(self) -> str:
        """Why the last written step started where the rows only forbid going deeper (a part
        inside a keep-out region), or '' (the step's status is then ``outside-limits``)."""
        return ""


@dataclass(frozen=True, eq=False)
class Block:
    """A term's rows, declared once (see the module doc). Arrays are read-only."""

    stack: Stack
    source: Source
    C: Array
    """(count, d) coefficients on the source's error."""
    names: tuple[str, ...]
    """Row names (a cone: one name, the term's)."""
    units: tuple[str, ...]
    a: Array
    """(count,) constant part of beta (a cone: (1,); an objective: zeros)."""
    b: Array | None = None
    """(count,) factor of |dx_d[of]| in beta."""
    of: tuple[str, ...] | None = None
    """Per row (or the cone's one), the magnitude ``b`` scales: translation, rotation or all."""
    Q: Array | None = None
    """(count, d) part of beta on q[source dofs] (joint limits: ``hi - q``)."""
    floor: Array | None = None
    cap: Array | None = None
    """beta clamped into [floor, cap] per row (joint limits: [0, UNBOUNDED])."""
    box: bool = False
    """Rows ``+-dq_j <= beta`` on single joints (joint limits, locks): the solvers' simple bounds."""
    check: Array | None = None
    """The bound the actual motion is checked against (FK after q + dq), when not beta's ``a``
    (rcm: the linearized rows hold eps - margin, the motion is checked against eps)."""
    dynamic: Callable[[Any], Array] | None = None
    """A function of the step whose value is added to beta each step (a user's bound function)."""

    @property
    def count(self) -> int:
        return int(self.C.shape[0])


def block(
    stack: Stack,
    source: Source,
    C: Any,
    names: Sequence[str],
    units: Sequence[str],
    a: Any = None,
    **fields: Any,
) -> Block:
    """A :class:`Block` with read-only copies of its arrays and its shapes checked."""
    C = frozen(C)
    count = C.shape[0] if C.ndim == 2 else 0
    if C.ndim != 2 or C.shape[1] != source.size:
        raise InputError(f"a block's C must be (rows, {source.size}), got {C.shape}")
    beta_rows = 1 if stack == "cone" else count
    a = frozen(np.zeros(beta_rows) if a is None else a)
    arrays = {key: frozen(v) if isinstance(v, np.ndarray | list) else v for key, v in fields.items()}
    out = Block(stack, source, C, tuple(names), tuple(units), a, **arrays)
    for key in ("a", "b", "floor", "cap", "check"):
        v = getattr(out, key)
        if v is not None and v.shape != (beta_rows,):
            raise InputError(f"a block's {key} must have {beta_rows} entries, got shape {v.shape}")
    if out.Q is not None and out.Q.shape != (count, source.size):
        raise InputError(f"a block's Q must be ({count}, {source.size}), got {out.Q.shape}")
    if out.of is not None and (len(out.of) != beta_rows or any(o not in MAGNITUDES for o in out.of)):
        raise InputError(f"a block's 'of' must name {beta_rows} of {', '.join(MAGNITUDES)}, got {out.of}")
    if len(out.names) != (1 if stack == "cone" else count):
        raise InputError(f"a block of {count} rows needs {beta_rows} names, got {len(out.names)}")
    return out
