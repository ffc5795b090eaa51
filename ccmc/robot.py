"""Robots as data: build a :class:`Robot` from a robot file (or a :class:`RobotSpec`)."""

from __future__ import annotations

import math
import os
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ccmc.errors import InputError, SpecError, SpecIssue, did_you_mean, unknown_name
from ccmc.kinematics.chain import Chain, FrameKinematics, FrameMount, JointElement
from ccmc.kinematics.transforms import AXES, Array, elementary
from ccmc.revision import Watched
from ccmc.spec.loader import Source, load_source, validate
from ccmc.spec.quantity import looks_like_quantity, parse_quantity
from ccmc.spec.robot import RobotSpec

_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_\-]*$")
_MERGED_KEYS = ("constants", "joints", "frames", "lock")
RESERVED_FRAMES = ("joints",)


class Robot:
    """A serial robot: joints, limits, named frames, FK and body Jacobians (mm, rad).

    Build one with :func:`load_robot`. ``q`` always has one entry per joint in
    ``joint_names`` order, locked and passive joints included.
    """

    # assigning these bumps ccmc.revision (the fast path lays them out again)
    lower = Watched()
    upper = Watched()

    def __init__(
        self,
        name: str,
        joint_names: Sequence[str],
        prismatic: Sequence[bool],
        lower: Array,
        upper: Array,
        passive: Sequence[bool],
        lock: dict[str, float],
        chain: Chain,
        home: Array,
        redundant: bool | None = None,
        source: str = "",
    ) -> None:
        self.name = name
        self.source = source
        self.joint_names: tuple[str, ...] = tuple(joint_names)
        self.n = len(self.joint_names)
        self.prismatic = np.asarray(prismatic, dtype=bool)
        self.lower = np.asarray(lower, dtype=float)
        self.upper = np.asarray(upper, dtype=float)
        self.passive = np.asarray(passive, dtype=bool)
        self.lock = dict(lock)
        self.locked = np.array([j in self.lock for j in self.joint_names], dtype=bool)
        self.home = np.asarray(home, dtype=float)
        self.chain = chain
        self.frames: tuple[str, ...] = chain.frame_names
        self.n_free = int(np.sum(~self.locked & ~self.passive))
        self.redundant = bool(self.n_free >= 6) if redundant is None else bool(redundant)
        self._q_shape = (self.n,)
        for arr in (self.lower, self.upper, self.prismatic, self.passive, self.home):
            arr.setflags(write=False)

    def __repr__(self) -> str:
        return f"Robot({self.name!r}, joints={list(self.joint_names)}, frames={list(self.frames)})"

    # -- input checks -------------------------------------------------------------------
    def check_q(self, q: Any) -> Array:
        """``q`` as a float array of length n (mm, rad); :class:`InputError` otherwise."""
        try:
            arr = np.asarray(q, dtype=float)
        except (TypeError, ValueError):
            raise InputError(f"q must be {self.n} numbers ({', '.join(self.joint_names)}), got {q!r}") from None
        if arr.shape != self._q_shape:
            raise InputError(
                f"q must have {self.n} entries ({', '.join(self.joint_names)}), got shape {arr.shape}"
            )
        # hot path: a float sum in Python (no numpy warnings) is finite when every entry is;
        # when it is not (or it overflowed), look closer
        if not math.isfinite(sum(arr.tolist())) and not np.isfinite(arr).all():
            bad = [self.joint_names[i] for i in np.flatnonzero(~np.isfinite(arr))]
            raise InputError(f"q must be finite numbers; not finite: {', '.join(bad)}")
        return arr

    def check_frame(self, frame: str) -> str:
        """``frame`` if the robot has it; :class:`InputError` listing the frames otherwise."""
        if frame not in self.chain.mounts:
            raise InputError(unknown_name("frame", frame, self.frames))
        return frame

    def joint_index(self, name: str) -> int:
        """Index of joint ``name`` in q; :class:`InputError` listing the joints otherwise."""
        if name not in self.joint_names:
            raise InputError(unknown_name("joint", name, self.joint_names))
        return self.joint_names.index(name)

    # -- kinematics ---------------------------------------------------------------------
    def fk(self, q: Any, frame: str) -> Array:
        """4x4 pose of ``frame`` in base coordinates (mm) at joint vector ``q`` (mm, rad)."""
        self.check_frame(frame)
        self.chain.update(self.check_q(q))
        return self.chain.frame_pose(frame)

    def jacobian(self, q: Any, frame: str) -> Array:
        """Body Jacobian (6, n) of ``frame``: rows [v (mm); w (rad)] in the frame's own axes."""
        return self.fk_jacobian(q, frame).jacobian

    def fk_jacobian(self, q: Any, frame: str) -> FrameKinematics:
        """Pose (4, 4) and body Jacobian (6, n) of ``frame`` from one FK pass: ``T, J = ...``."""
        if frame not in self.chain.mounts:
            self.check_frame(frame)
        return self.chain.pose_jacobian(self.check_q(q), frame)

    def kinematics(self, q: Any, frames: Sequence[str] | None = None) -> dict[str, FrameKinematics]:
        """Poses and body Jacobians of several frames (default: all) from one FK pass."""
        names = self.frames if frames is None else [self.check_frame(f) for f in frames]
        self.chain.update(self.check_q(q))
        return {f: FrameKinematics(self.chain.frame_pose(f), self.chain.frame_jacobian(f)) for f in names}

    def within_limits(self, q: Any) -> bool:
        """True when every joint of ``q`` is inside [lower, upper] (limits included)."""
        arr = self.check_q(q)
        return bool(np.all(arr >= self.lower) and np.all(arr <= self.upper))


# -- loading ---------------------------------------------------------------------------------


def load_robot(path: str | Path) -> Robot:
    """Read, validate and build a robot file. Raises :class:`SpecError` with file:line:col."""
    source = _load_with_extends(Path(path), ())
    spec = validate(RobotSpec, source)
    default_name = Path(path).stem
    return build_robot(spec, source, default_name)


def _load_with_extends(path: Path, seen: tuple[Path, ...]) -> Source:
    """Load ``path`` and, recursively, the files it extends; ``seen``: the files extending it."""
    source = load_source(path)
    base = source.data.get("extend")
    if base is None:
        return source
    if not isinstance(base, str) or not base.strip():
        raise SpecError([source.issue(("extend",), f"extend must be a file name, got {base!r}")])
    # shown as the user would write it (relative to the extending file), compared resolved
    base_path = Path(os.path.normpath(path.parent / base))
    try:
        here = (*seen, path.resolve())
        resolved = base_path.resolve()
        found = base_path.is_file()
    except (OSError, ValueError) as exc:  # too long, NUL or unencodable characters, ...
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        raise SpecError([source.issue(("extend",), f"cannot use {base!r} as a file name: {reason}")]) from None
    if resolved in here:
        names = [p.name for p in here[here.index(resolved) :]]
        cycle = " -> ".join([*names, base_path.name])
        raise SpecError([source.issue(("extend",), f"the files extend each other in a cycle: {cycle}")])
    if not found:
        raise SpecError([source.issue(("extend",), f"file '{base}' not found (looked for {base_path})")])
    parent = _load_with_extends(base_path, here)
    return _merge(parent, source)


def _merge(parent: Source, child: Source) -> Source:
    """The child's data over the parent's: mappings in ``_MERGED_KEYS`` merge per entry."""
    data = {k: v for k, v in parent.data.items() if k not in ("extend", "name", "description")}
    replaced: list[tuple[str | int, ...]] = []
    for key, value in child.data.items():
        if key in _MERGED_KEYS and isinstance(value, dict) and isinstance(data.get(key), dict):
            data[key] = {**data[key], **value}
            replaced.extend((key, sub) for sub in value)
        else:
            data[key] = value
            replaced.append((key,))
    # values the child replaced must not be located in the parent's file
    return Source(child.file, data, child.positions, parent=parent.without(replaced))


class _Issues:
    def __init__(self, source: Source | None) -> None:
        self.source = source
        self.items: list[SpecIssue] = []

    def add(self, path: Sequence[str | int], message: str) -> None:
        if self.source is None:
            from ccmc.spec.loader import format_path

            self.items.append(SpecIssue("<spec>", 0, 0, format_path(path), message))
        else:
            self.items.append(self.source.issue(path, message))

    def raise_if_any(self) -> None:
        if self.items:
            raise SpecError(self.items)


def build_robot(spec: RobotSpec, source: Source | None = None, default_name: str = "robot") -> Robot:
    """Turn a validated :class:`RobotSpec` into a :class:`Robot`; all semantic checks here."""
    issues = _Issues(source)

    constants: dict[str, float | str] = {}
    for cname, cvalue in spec.constants.items():
        if not _NAME.match(cname):
            issues.add(("constants", cname), f"'{cname}' is not a valid name (letters, digits, _ and -)")
        if cname in spec.joints:
            issues.add(("constants", cname), f"'{cname}' is both a constant and a joint; rename one")
        constants[cname] = cvalue

    def value_of(raw: float | str, kind: str, path: tuple[str | int, ...]) -> float | None:
        ref = raw
        if isinstance(raw, str) and raw.strip() in constants:
            ref = constants[raw.strip()]
            if isinstance(ref, str) and ref.strip() in constants:
                issues.add(path, f"constant '{raw}' refers to another constant; write its value")
                return None
        try:
            return parse_quantity(ref, kind)
        except ValueError as exc:
            if isinstance(raw, str) and not looks_like_quantity(raw):
                names = list(constants) + list(spec.joints)
                issues.add(path, f"'{raw}' is not a number, a constant or a joint{did_you_mean(raw, names)}")
            else:
                issues.add(path, str(exc))
            return None

    joint_names = list(spec.joints)
    lower = np.zeros(len(joint_names))
    upper = np.zeros(len(joint_names))
    home = np.zeros(len(joint_names))
    prismatic = [False] * len(joint_names)
    used = [False] * len(joint_names)
    referenced: set[str] = set()
    elements: list[JointElement] = []
    joint_segment: dict[str, int] = {}
    before = np.eye(4)

    def parse_element(entry: dict[str, float | str], path: tuple[str | int, ...]) -> tuple[str, float | str] | None:
        if len(entry) != 1:
            keys = ", ".join(entry) or "nothing"
            issues.add(path, f"each transform has exactly one key (one of {', '.join(AXES)}), got {keys}")
            return None
        ((kind, raw),) = entry.items()
        if kind not in AXES:
            hint = _suggest_axis(kind)
            issues.add((*path, kind), f"unknown transform '{kind}'{hint}; transforms: {', '.join(AXES)}")
            if isinstance(raw, str) and raw.strip() in spec.joints:
                referenced.add(raw.strip())  # its place is wrong, not missing: say it once
            return None
        return kind, raw

    def constant_transform(entry: dict[str, float | str], path: tuple[str | int, ...]) -> Array:
        parsed = parse_element(entry, path)
        if parsed is None:
            return np.eye(4)
        kind, raw = parsed
        if isinstance(raw, str) and raw.strip() in spec.joints:
            issues.add((*path, kind), f"joint '{raw}' cannot be used here; offsets are fixed transforms")
            return np.eye(4)
        value = value_of(raw, "length" if kind[0] == "t" else "angle", (*path, kind))
        return elementary(kind, value) if value is not None else np.eye(4)

    if not spec.chain:
        issues.add(("chain",), "the chain is empty; list elementary transforms such as {tx: d1}")
    elif not spec.joints:
        issues.add(("joints",), "the robot has no joints; declare e.g. {d1: {lower: -100, upper: 100}}")
    for i, entry in enumerate(spec.chain):
        path: tuple[str | int, ...] = ("chain", i)
        parsed = parse_element(entry, path)
        if parsed is None:
            continue
        kind, raw = parsed
        if isinstance(raw, str) and raw.strip() in spec.joints:
            jname = raw.strip()
            j = joint_names.index(jname)
            if used[j]:
                issues.add((*path, kind), f"joint '{jname}' is used twice in the chain; each joint moves one axis")
                continue
            used[j] = True
            prismatic[j] = kind[0] == "t"
            joint_segment[jname] = len(elements)
            elements.append(JointElement(before, kind, j))
            before = np.eye(4)
        else:
            before = before @ constant_transform(entry, path)
    tail = before

    for j, (jname, jspec) in enumerate(spec.joints.items()):
        jpath: tuple[str | int, ...] = ("joints", jname)
        if not _NAME.match(jname):
            issues.add(jpath, f"'{jname}' is not a valid joint name (letters, digits, _ and -)")
        if not used[j]:
            if jname not in referenced:
                issues.add(jpath, f"joint '{jname}' is not used in the chain; add e.g. {{rz: {jname}}} or remove it")
            continue  # its type (mm or rad) is unknown, so its limits cannot be read
        kind = "length" if prismatic[j] else "angle"
        lo = value_of(jspec.lower, kind, (*jpath, "lower"))
        hi = value_of(jspec.upper, kind, (*jpath, "upper"))
        h = value_of(jspec.home, kind, (*jpath, "home"))
        if h is not None:
            home[j] = h
        if lo is None or hi is None:
            continue
        lower[j], upper[j] = lo, hi
        if lo > hi:
            issues.add((*jpath, "lower"), f"lower ({_fmt(lo)}) is above upper ({_fmt(hi)})")
        elif h is not None and not lo <= h <= hi:  # (with lower > upper, say that only)
            issues.add((*jpath, "home"), f"home ({_fmt(h)}) is outside [{_fmt(lo)}, {_fmt(hi)}]")

    mounts: dict[str, FrameMount] = {}
    for fname, fspec in spec.frames.items():
        fpath: tuple[str | int, ...] = ("frames", fname)
        if fname in RESERVED_FRAMES or not _NAME.match(fname):
            issues.add(fpath, f"'{fname}' cannot be a frame name ('joints' is reserved for joint space)")
        offset = np.eye(4)
        for k, entry in enumerate(fspec.offset):
            offset = offset @ constant_transform(entry, (*fpath, "offset", k))
        if fspec.after == "base":
            mounts[fname] = FrameMount(-1, offset)
        elif fspec.after == "end":
            mounts[fname] = FrameMount(len(elements) - 1, tail @ offset)
        elif fspec.after in joint_segment:
            mounts[fname] = FrameMount(joint_segment[fspec.after], offset)
        elif fspec.after not in spec.joints:
            hint = did_you_mean(fspec.after, ["base", "end", *joint_names])
            issues.add(
                (*fpath, "after"),
                f"'{fspec.after}' is not a position in the chain{hint}; use base, end or a joint name",
            )
    if not spec.frames:
        issues.add(("frames",), "no frames; name at least one, e.g. {tool: {after: end}}")

    lock: dict[str, float] = {}
    for jname, band in spec.lock.items():
        lpath: tuple[str | int, ...] = ("lock", jname)
        if jname not in spec.joints:
            issues.add(lpath, unknown_name("joint", jname, joint_names))
            continue
        j = joint_names.index(jname)
        value = value_of(band, "length" if prismatic[j] else "angle", lpath)
        if value is not None:
            if value < 0:
                issues.add(lpath, f"lock band must be >= 0, got {_fmt(value)}")
            lock[jname] = value

    issues.raise_if_any()
    chain = Chain(elements, mounts, len(joint_names))
    name = spec.name or default_name
    return Robot(
        name=name,
        joint_names=joint_names,
        prismatic=prismatic,
        lower=lower,
        upper=upper,
        passive=[spec.joints[j].passive for j in joint_names],
        lock=lock,
        chain=chain,
        home=home,
        redundant=spec.redundant,
        source=source.file if source else "",
    )


_AXIS_SPELLING = re.compile(r"^(?P<op>rot(ate)?|r|trans(late)?|t)[\s_\-]*(?P<axis>[xyz])$", re.IGNORECASE)


def _suggest_axis(kind: str) -> str:
    """Did-you-mean for a transform: 'rotz', 'Rz', 'trans_x' -> rz, rz, tx; else by spelling."""
    m = _AXIS_SPELLING.match(kind.strip())
    if m:
        return f" (did you mean '{m.group('op')[0].lower()}{m.group('axis').lower()}'?)"
    return did_you_mean(kind, AXES)


def _fmt(x: float) -> str:
    return f"{x:.6g}"
