"""Robot files: read one (with the files it ``extend``s), validate it, build a :class:`Robot`."""

from __future__ import annotations

import os
import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ccmc.errors import SpecError, SpecIssue, did_you_mean, unknown_name
from ccmc.kinematics.chain import Chain, FrameMount, JointElement
from ccmc.kinematics.transforms import AXES, Array, elementary
from ccmc.robot import RESERVED_FRAMES, Robot
from ccmc.spec.loader import Source, load_source, validate
from ccmc.spec.quantity import looks_like_quantity, parse_quantity
from ccmc.spec.robot import RobotSpec

_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_\-]*$")
_MERGED_KEYS = ("constants", "joints", "frames", "lock")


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
