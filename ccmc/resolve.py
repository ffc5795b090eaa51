"""Spec values to numbers, against a robot: frames, DOF, units, weights, targets, bounds.

A :class:`Resolver` turns the fields of a task file into what terms are made of, and collects
every problem as a located :class:`~ccmc.errors.SpecIssue` (``file:line:col``). The compiler's
builders (one per spec kind, :mod:`ccmc.terms.registry`) and the staged controller's bounds use
the same one: one weights parser, one bound resolver.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ccmc.envelope.scene import SceneFrame
from ccmc.errors import InputError, SpecError, SpecIssue, did_you_mean
from ccmc.kinematics.transforms import Array, elementary
from ccmc.limits import MAX_VALUE, MAX_WEIGHT
from ccmc.robot import Robot
from ccmc.spec.loader import Source, format_path
from ccmc.spec.quantity import parse_quantity
from ccmc.spec.task import CARTESIAN_DOFS, DIMENSION_SCALE, Dofs, Relative
from ccmc.terms.bound import Bound, constant_bound, relative_bound
from ccmc.terms.rows import FrameRows
from ccmc.values import importance

PathKey = tuple[str | int, ...]


class Resolver:
    """Turns spec fields into numbers for ``robot``, collecting located errors."""

    def __init__(self, robot: Robot, source: Source | None, command_frame: str, task: Any = None) -> None:
        self.robot = robot
        self.source = source
        self.command_frame = command_frame
        self.task = task
        """The task spec being compiled (its ``geometry`` and ``scene``), or None."""
        self.issues: list[SpecIssue] = []
        self.shared: dict[str, Any] = {}
        """What the builders of one task make once and share (its scene frames, loaded meshes)."""

    @property
    def folder(self) -> Path | None:
        """The task file's folder (None for a task built in Python): where its files are."""
        return None if self.source is None or self.source.file.startswith("<") else Path(self.source.file).parent

    def error(self, path: PathKey, message: str) -> None:
        if self.source is not None:
            self.issues.append(self.source.issue(path, message))
        else:
            self.issues.append(SpecIssue("<task>", 0, 0, format_path(path), message))

    # -- the scene -------------------------------------------------------------------------
    def scene(self) -> dict[str, SceneFrame]:
        """The task's scene frames, made once (their poses checked; errors located)."""
        made = self.shared.get("scene")
        if made is None:
            made = self.shared["scene"] = {}
            frames = {} if self.task is None else self.task.scene
            for name, spec in frames.items():
                pose = self.pose(spec.pose, ("scene", name, "pose"))
                if pose is not None:
                    made[name] = SceneFrame(name, pose)
        return made

    def scene_frame(self, name: str, path: PathKey) -> SceneFrame | None:
        """The scene frame ``name`` (None with an error if the task has none of that name)."""
        frames = self.scene()
        if name not in frames:
            known = list(self.task.scene) if self.task is not None else []
            if name in known:
                return None  # its pose is invalid: reported where it is given
            listed = f"; scene frames: {', '.join(known)}" if known else "; the task has no scene: section"
            self.error(path, f"no scene frame '{name}'{did_you_mean(name, known)}{listed}")
            return None
        return frames[name]

    def pose(self, elements: list[dict[str, Any]], path: PathKey) -> Array | None:
        """A 4x4 pose from elementary transforms ({tx: 10}, {rz: 30 deg}, ...), or None with errors."""
        T = np.eye(4)
        ok = True
        for i, item in enumerate(elements):
            ((kind, value),) = item.items()
            x = self.number(value, "mm" if kind.startswith("t") else "rad", (*path, i, kind))
            if x is not None and kind.startswith("t") and abs(x) > MAX_VALUE:
                self.error((*path, i, kind), f"a translation is at most {MAX_VALUE:g} mm in magnitude, got {x:g}")
                x = None
            if x is None:
                ok = False
                continue
            T = T @ elementary(kind, x)
        return T if ok else None

    def raise_if_any(self) -> None:
        if self.issues:
            raise SpecError(self.issues)

    # -- frames and DOF ------------------------------------------------------------------
    def frame(self, frame: str, path: PathKey, *, cartesian: str = "") -> bool:
        """True if ``frame`` is a robot frame or ``joints``; with ``cartesian`` (the kind's
        name), joint space is refused too."""
        if cartesian and frame == "joints":
            self.error(path, f"a {cartesian} term needs a Cartesian frame, not joints")
            return False
        if frame == "joints" or frame in self.robot.frames:
            return True
        choices = [*self.robot.frames, "joints"]
        self.error(
            path,
            f"frame '{frame}' does not exist on robot '{self.robot.name}'{did_you_mean(frame, choices)}; "
            f"frames: {', '.join(choices)}",
        )
        return False

    def dof_names(self, frame: str) -> tuple[str, ...]:
        return self.robot.joint_names if frame == "joints" else CARTESIAN_DOFS

    def units(self, frame: str) -> list[str]:
        if frame == "joints":
            return ["mm" if p else "rad" for p in self.robot.prismatic]
        return ["mm", "mm", "mm", "rad", "rad", "rad"]

    def dofs(self, dofs: Dofs, frame: str, path: PathKey) -> tuple[Any, list[str]] | None:
        names = self.dof_names(frame)
        if dofs is None:
            return np.arange(len(names)), list(names)
        given = dofs.replace(",", " ").split() if isinstance(dofs, str) else list(dofs)
        if not given:
            self.error(path, "dofs is empty; list e.g. [x, y]")
            return None
        index = []
        for d in given:
            if d not in names:
                what = "joint" if frame == "joints" else "DOF"
                self.error(path, f"unknown {what} '{d}'{did_you_mean(d, names)}; choose from {', '.join(names)}")
                return None
            if names.index(d) in index:
                self.error(path, f"DOF '{d}' is listed twice")
                return None
            index.append(names.index(d))
        return np.array(index, dtype=np.intp), given

    def frame_rows(
        self, spec: Any, path: PathKey, *, one_unit: str = ""
    ) -> tuple[FrameRows, list[str], list[str]] | None:
        """The source of a frame term: ``spec.frame``'s ``spec.dofs`` (all, when the spec has
        none) with ``spec.target``; (rows, DOF names, units). With ``one_unit`` (the kind's
        name) the DOF must share a unit (a norm's bound is all mm or all rad)."""
        if not self.frame(spec.frame, (*path, "frame")):
            return None
        size = len(self.dof_names(spec.frame))
        picked = self.dofs(getattr(spec, "dofs", None), spec.frame, (*path, "dofs"))
        target = self.target(spec, path, size)
        if picked is None or target is None:
            return None
        index, names = picked
        units = [self.units(spec.frame)[j] for j in index]
        if one_unit and len(set(units)) > 1:
            self.error((*path, "dofs"), f"a {one_unit} bound covers DOF of one kind (all mm or all rad)")
            return None
        return FrameRows(spec.frame, index, target[0], target[1], size), names, units

    # -- weights -------------------------------------------------------------------------
    def weights(self, weights: Any, scale: Any, frame: str, size: int, path: PathKey) -> Array | None:
        """Effective weights (importance x dimensional scale, eq. 21) of ``size`` rows."""
        try:
            value = importance(weights, size, frame)
        except InputError as exc:
            self.error((*path, "weights"), str(exc))
            return None
        factor = self.scale(frame, scale, size, (*path, "scale"))
        if factor is None:
            return None
        if np.any(value * factor > MAX_WEIGHT):
            self.error((*path, "scale"), f"importance x scale must be at most {MAX_WEIGHT:g}; use a smaller scale")
            return None
        return value * factor

    def scale(self, frame: str, scale: Any, size: int, path: PathKey) -> Array | None:
        if scale is None:
            if frame == "joints":
                return np.where(self.robot.prismatic, DIMENSION_SCALE, 1.0)
            if size != 6:
                return np.ones(size)
            return np.array([DIMENSION_SCALE] * 3 + [1.0] * 3)
        arr = np.full(size, float(scale)) if isinstance(scale, int | float) else np.asarray(scale, dtype=float)
        if arr.shape != (size,) or not np.all((arr >= 0) & (arr <= MAX_WEIGHT)):
            self.error(path, f"scale must be one number or {size} numbers in [0, {MAX_WEIGHT:g}]")
            return None
        return arr

    # -- targets -------------------------------------------------------------------------
    def target(self, spec: Any, path: PathKey, size: int) -> tuple[str, Array | None] | None:
        target = spec.target
        frame = spec.frame
        command = self.command_frame
        if target is None:
            return ("command" if frame == command else "zero"), None
        if isinstance(target, list):
            if len(target) != size:
                self.error((*path, "target"), f"a constant target for {frame} needs {size} numbers, got {len(target)}")
                return None
            return "constant", np.asarray(target, dtype=float)
        if frame == "joints" and target != "zero":
            self.error(
                (*path, "target"),
                f"target '{target}' needs a Cartesian frame; joint-space targets are zero or a constant",
            )
            return None
        if target == "carried" and frame == command:
            return "command", None
        return target, None

    # -- numbers and bounds --------------------------------------------------------------
    def number(self, value: float | str, unit: str, path: PathKey) -> float | None:
        """``value`` in mm (``unit`` mm) or rad, or None with an error."""
        try:
            return parse_quantity(value, "length" if unit == "mm" else "angle")
        except ValueError as exc:
            self.error(path, str(exc))
            return None

    def bound(self, bound: Any, units: list[str], path: PathKey, *, relative: bool = True) -> Bound | None:
        """A bound of ``len(units)`` rows: one number (or text with a unit) for all, a list, or
        ``{relative: k}`` (``relative=False``: refused, e.g. for joint space or an rcm)."""
        try:
            return self._bound(bound, units, path, relative)
        except InputError as exc:  # a value the Bound refuses
            self.error(path, str(exc))
            return None

    def _bound(self, bound: Any, units: list[str], path: PathKey, relative: bool) -> Bound | None:
        k = len(units)
        if isinstance(bound, Relative):
            if not relative:
                self.error(path, "a relative bound needs a Cartesian frame (it scales with |dx_d|)")
                return None
            of = bound.of
            if of is None:
                kinds = set(units)
                if len(kinds) > 1:
                    self.error(
                        path, "relative bound over translation and rotation DOF: say of: translation, rotation or all"
                    )
                    return None
                of = "translation" if kinds == {"mm"} else "rotation"
            return relative_bound(bound.relative, of, k)
        if isinstance(bound, list):
            if len(bound) != k:
                self.error(path, f"{len(bound)} bounds for {k} DOF")
                return None
            values = []
            for i, (b, u) in enumerate(zip(bound, units, strict=True)):
                if isinstance(b, Relative):
                    self.error((*path, i), "relative bounds cannot be mixed into a list; use one relative bound")
                    return None
                v = self.number(b, u, (*path, i))
                if v is None:
                    return None
                values.append(v)
            return constant_bound(np.array(values))
        if isinstance(bound, str) and len(set(units)) > 1:
            self.error(path, "a bound with a unit covers DOF of one kind; split translation and rotation")
            return None
        v = self.number(bound, units[0], path)
        return None if v is None else constant_bound(np.full(k, v))
