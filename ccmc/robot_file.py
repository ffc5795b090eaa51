"""Robot files: read one (with the files it ``extend``s), validate it, build a :class:`Robot`."""

from __future__ import annotations

import os
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ccmc.envelope.parts import Part
from ccmc.errors import SpecError, SpecIssue, did_you_mean, unknown_name
from ccmc.kinematics.chain import Chain, FrameMount, JointElement
from ccmc.kinematics.transforms import AXES, Array, elementary
from ccmc.limits import MAX_EXTEND_DEPTH, MAX_FRAMES, MAX_JOINTS, MAX_LIST_ITEMS, MAX_SPEC_BYTES, MAX_VALUE
from ccmc.robot import RESERVED_FRAMES, Robot
from ccmc.spec.files import resolve_path
from ccmc.spec.loader import (
    MAX_ISSUES,
    Budget,
    Source,
    capped,
    check_kind,
    cut,
    format_path,
    load_source,
    shown,
    validate,
)
from ccmc.spec.quantity import looks_like_quantity, parse_quantity
from ccmc.spec.robot import RobotSpec

_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_\-]*$")
_MERGED_KEYS = ("constants", "joints", "frames", "geometry", "lock")
_FIELD_MERGED_KEYS = ("joints", "frames")
"""An extending file's joint or frame entry merges field by field into the base's entry of that name."""
_SUGGEST_FROM = 128
"""Did-you-mean looks among at most this many names (joints first, then constants)."""


def load_robot(path: str | Path) -> Robot:
    """Read, validate and build a robot file. Raises :class:`SpecError` with file:line:col."""
    source = read_robot_source(path)
    spec = validate(RobotSpec, source)
    default_name = Path(path).stem
    return build_robot(spec, source, default_name)


def read_robot_source(path: str | Path) -> Source:
    """A robot file merged over the files it ``extend``s (each value keeps its file and place)."""
    chain = extend_chain(path)
    source = chain[-1][0]
    for child, _ in reversed(chain[:-1]):
        source = _merge(child, source)
    return source


def robot_files(path: str | Path) -> list[Path]:
    """The robot file and the files it ``extend``s, in order, as :func:`load_robot` reads them."""
    return [file for _, file in extend_chain(path)]


def extend_chain(path: str | Path) -> list[tuple[Source, Path]]:
    """Read a robot file and, in turn, the files it extends: (source, resolved path) of each.

    An ``extend`` names a file relative to the extending file, in its folder or below it
    (after resolving symlinks: ``..`` or a link out of the folder is refused); the chain is
    at most ``MAX_EXTEND_DEPTH`` files beyond the first, has no cycle, and all its files
    together hold at most ``MAX_SPEC_BYTES`` bytes and ``MAX_SPEC_VALUES`` values. Each
    file must be a robot file (some top-level key a robot key), so that no message ever
    shows the content of another kind of file.
    """
    budget = Budget(MAX_SPEC_BYTES)
    first = load_source(path, budget)
    check_kind(RobotSpec, first)
    try:  # the first file's folder is the one it was named in (it may be a link to elsewhere)
        resolved, folder = resolve_path(Path(path)), resolve_path(Path(path).absolute().parent)
    except (OSError, ValueError, RuntimeError):
        resolved = Path(os.path.abspath(path))
        folder = resolved.parent
    chain = [(first, resolved)]
    while True:
        source = chain[-1][0]
        base = source.data.get("extend")
        if base is None:
            return chain
        chain.append(_extended(source, folder, base, [f for _, f in chain], budget))
        folder = chain[-1][1].parent


def _extended(source: Source, folder: Path, base: object, seen: list[Path], budget: Budget) -> tuple[Source, Path]:
    """The file that ``source`` (whose real folder is ``folder``) extends, read and checked."""

    def fail(message: str) -> SpecError:
        return SpecError([source.issue(("extend",), message)])

    if not isinstance(base, str) or not base.strip():
        raise fail(f"extend must be a file name, got {shown(base)}")
    if len(seen) > MAX_EXTEND_DEPTH:
        raise fail(f"the extend chain is longer than {MAX_EXTEND_DEPTH} files (ccmc.limits.MAX_EXTEND_DEPTH)")
    # shown as the user would write it (relative to the extending file's place), read resolved
    label = os.path.normpath(Path(source.file).parent / base)
    try:
        target = resolve_path(folder / base)
    except (OSError, ValueError, RuntimeError) as exc:  # too long, NUL, unencodable characters, a symlink loop
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc) or type(exc).__name__
        raise fail(f"cannot use {shown(base)} as a file name: {reason}") from None
    if not target.is_relative_to(folder):
        raise fail(
            f"{shown(base)} is outside this file's folder: extend names a robot file in the same folder or "
            "below it (no '..', no absolute path, no symlink out of the folder)"
        )
    if target in seen:
        names = [p.name for p in seen[seen.index(target) :]]
        raise fail(f"the files extend each other in a cycle: {' -> '.join([*names, target.name])}")
    try:
        parent = load_source(target, budget)
    except SpecError as exc:
        first = exc.issues[0]
        if first.line == 0:  # the file could not be read: say so where it is named
            if first.message == "file not found":
                raise fail(f"file {shown(base)} not found (looked for {label})") from None
            raise fail(f"cannot extend {shown(base)}: {first.message}") from None
        if first.line == 1 and first.message.startswith("the file is larger"):
            raise fail(f"cannot extend {shown(base)}: {first.message}") from None
        raise SpecError([SpecIssue(label, i.line, i.column, i.field, i.message) for i in exc.issues]) from None
    parent.file = label
    check_kind(
        RobotSpec, parent, fail(f"{shown(base)} is not a robot file (none of its top-level keys is a robot key)")
    )
    return parent, target


def _merge(child: Source, parent: Source) -> Source:
    """The child's data over the parent's: mappings in ``_MERGED_KEYS`` merge per entry, and an
    entry of ``joints`` or ``frames`` that the base has too merges field by field (``d1: {home: 5}``
    keeps the base's limits; a list such as a frame's ``offset`` is replaced whole)."""
    data = {k: v for k, v in parent.data.items() if k not in ("extend", "name", "description")}
    replaced: list[tuple[str | int, ...]] = []
    for key, value in child.data.items():
        if key in _MERGED_KEYS and isinstance(value, dict) and isinstance(data.get(key), dict):
            merged = dict(data[key])
            for sub, entry in value.items():
                base = merged.get(sub)
                if key in _FIELD_MERGED_KEYS and isinstance(entry, dict) and isinstance(base, dict):
                    merged[sub] = {**base, **entry}  # a joint or frame: field by field
                    replaced.extend((key, sub, name) for name in entry)
                else:
                    merged[sub] = entry
                    replaced.append((key, sub))
            data[key] = merged
        else:
            data[key] = value
            replaced.append((key,))
    # values the child replaced must not be located in the parent's file
    return Source(child.file, data, child.positions, parent=parent.without(replaced))


class _TooManyIssuesError(Exception):
    """Raised by :meth:`_Issues.add` past ``MAX_ISSUES``: the checks stop there."""


class _Issues:
    def __init__(self, source: Source | None) -> None:
        self.source = source
        self.items: list[SpecIssue] = []

    def add(self, path: Sequence[str | int], message: str) -> None:
        if self.source is None:
            self.items.append(SpecIssue("<spec>", 0, 0, format_path(path), message))
        else:
            self.items.append(self.source.issue(path, message))
        if len(self.items) > MAX_ISSUES:
            raise _TooManyIssuesError

    def raise_if_any(self) -> None:
        if self.items:
            raise SpecError(capped(self.items))


def _check_sizes(spec: RobotSpec, issues: _Issues) -> None:
    """The size limits, before anything is built: the kinematics' memory grows with them."""
    sizes: list[tuple[str, list[str] | None, int, int, str, str]] = [
        ("joints", list(spec.joints), len(spec.joints), MAX_JOINTS, "MAX_JOINTS", "the robot has {} joints"),
        ("frames", list(spec.frames), len(spec.frames), MAX_FRAMES, "MAX_FRAMES", "the robot has {} frames"),
        ("chain", None, len(spec.chain), MAX_LIST_ITEMS, "MAX_LIST_ITEMS", "the chain has {} transforms"),
        ("constants", list(spec.constants), len(spec.constants), MAX_LIST_ITEMS, "MAX_LIST_ITEMS", "{} constants"),
        ("lock", list(spec.lock), len(spec.lock), MAX_JOINTS, "MAX_JOINTS", "{} locked joints"),
        ("geometry", list(spec.geometry), len(spec.geometry), MAX_FRAMES, "MAX_FRAMES", "{} parts"),
    ]
    for key, names, count, limit, name, what in sizes:
        if count > limit:
            where: tuple[str | int, ...] = (key, limit) if names is None else (key, names[limit])
            issues.add(where, f"{what.format(count)}; at most {limit} (ccmc.limits.{name})")
    for fname, fspec in list(spec.frames.items())[:MAX_FRAMES]:
        if len(fspec.offset) > MAX_LIST_ITEMS:
            message = (
                f"an offset of {len(fspec.offset)} transforms; at most {MAX_LIST_ITEMS} (ccmc.limits.MAX_LIST_ITEMS)"
            )
            issues.add(("frames", fname, "offset", MAX_LIST_ITEMS), message)
    issues.raise_if_any()


def _suggest(raw: str, names: list[str]) -> str:
    """Did-you-mean among the first ``_SUGGEST_FROM`` names (a bounded cost per message)."""
    return did_you_mean(raw, names[:_SUGGEST_FROM]) if len(raw) <= 100 else ""


def build_robot(spec: RobotSpec, source: Source | None = None, default_name: str = "robot") -> Robot:
    """Turn a validated :class:`RobotSpec` into a :class:`Robot`; all semantic checks here.

    The size limits (``MAX_JOINTS``, ``MAX_FRAMES``, ``MAX_LIST_ITEMS``) are checked first;
    at most ``MAX_ISSUES`` problems are reported.
    """
    issues = _Issues(source)
    try:
        _check_sizes(spec, issues)
        return _build(spec, source, default_name, issues)
    except _TooManyIssuesError:
        raise SpecError(capped(issues.items, more=True)) from None


def _build(spec: RobotSpec, source: Source | None, default_name: str, issues: _Issues) -> Robot:
    constants: dict[str, float | str] = {}
    for cname, cvalue in spec.constants.items():
        if not _NAME.match(cname):
            issues.add(("constants", cname), f"'{cut(cname)}' is not a valid name (letters, digits, _ and -)")
        if cname in spec.joints:
            issues.add(("constants", cname), f"'{cut(cname)}' is both a constant and a joint; rename one")
        constants[cname] = cvalue

    def value_of(raw: float | str, kind: str, path: tuple[str | int, ...]) -> float | None:
        ref = raw
        if isinstance(raw, str) and raw.strip() in constants:
            ref = constants[raw.strip()]
            if isinstance(ref, str) and ref.strip() in constants:
                issues.add(path, f"constant '{cut(raw)}' refers to another constant; write its value")
                return None
        try:
            return parse_quantity(ref, kind)
        except ValueError as exc:
            if ref is not raw:  # a constant's value
                issues.add(path, _constant_of_wrong_kind(raw.strip(), ref, kind, path, exc))  # type: ignore[union-attr]
            elif isinstance(raw, str) and not looks_like_quantity(raw):
                names = [n for n in [*spec.joints, *constants] if n != raw.strip()]
                issues.add(path, f"'{cut(raw)}' is not a number, a constant or a joint{_suggest(raw, names)}")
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
            keys = ", ".join(cut(k) for k in list(entry)[:8]) or "nothing"
            issues.add(path, f"each transform has exactly one key (one of {', '.join(AXES)}), got {keys}")
            return None
        ((kind, raw),) = entry.items()
        if kind not in AXES:
            hint = _suggest_axis(kind)
            issues.add((*path, kind), f"unknown transform '{cut(kind)}'{hint}; transforms: {', '.join(AXES)}")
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
            issues.add((*path, kind), f"joint '{cut(raw)}' cannot be used here; offsets are fixed transforms")
            return np.eye(4)
        value = value_of(raw, "length" if kind[0] == "t" else "angle", (*path, kind))
        if value is not None and kind[0] == "t" and abs(value) > MAX_VALUE:
            issues.add(
                (*path, kind),
                f"a translation of {_fmt(value)} mm is beyond ±{MAX_VALUE:g} mm (ccmc.limits.MAX_VALUE): the "
                "kinematics would overflow; give the link's length in mm",
            )
            return np.eye(4)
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
                issues.add((*path, kind), f"joint '{cut(jname)}' is used twice in the chain; each joint moves one axis")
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
            issues.add(jpath, f"'{cut(jname)}' is not a valid joint name (letters, digits, _ and -)")
        if not used[j]:
            if jname not in referenced:
                hint = _unused_joint_hint(cut(jname), jspec.lower, jspec.upper, constants)
                issues.add(jpath, f"joint '{cut(jname)}' is not used in the chain; {hint} or remove it")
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
            issues.add(fpath, f"'{cut(fname)}' cannot be a frame name ('joints' is reserved for joint space)")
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
            hint = _suggest(fspec.after, ["base", "end", *joint_names])
            issues.add(
                (*fpath, "after"),
                f"'{cut(fspec.after)}' is not a position in the chain{hint}; use base, end or a joint name",
            )
    if not spec.frames:
        issues.add(("frames",), "no frames; name at least one, e.g. {tool: {after: end}}")

    lock: dict[str, float] = {}
    for jname, band in spec.lock.items():
        lpath: tuple[str | int, ...] = ("lock", jname)
        if jname not in spec.joints:
            listing = joint_names if len(joint_names) <= 32 else [*joint_names[:32], "..."]
            issues.add(lpath, unknown_name("joint", cut(jname), listing))
            continue
        j = joint_names.index(jname)
        value = value_of(band, "length" if prismatic[j] else "angle", lpath)
        if value is not None:
            if value < 0:
                issues.add(lpath, f"lock band must be >= 0, got {_fmt(value)}")
            lock[jname] = value

    parts = _parts(spec, mounts, value_of, issues)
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
        parts=parts,
    )


def _parts(spec: RobotSpec, mounts: dict[str, FrameMount], value_of: Any, issues: _Issues) -> dict[str, Part]:
    """The robot's named parts (``geometry:``): each in one of its frames, a radius >= 0."""
    parts: dict[str, Part] = {}
    frames = list(mounts)
    for pname, pspec in spec.geometry.items():
        ppath: tuple[str | int, ...] = ("geometry", pname)
        if not _NAME.match(pname):
            issues.add(ppath, f"'{cut(pname)}' is not a valid name (letters, digits, _ and -)")
            continue
        if pspec.frame not in mounts:
            hint = _suggest(pspec.frame, frames)
            shown = ", ".join(frames[:_SUGGEST_FROM])
            issues.add((*ppath, "frame"), f"'{cut(pspec.frame)}' is not a frame of this robot{hint}; frames: {shown}")
            continue
        radius = value_of(pspec.radius, "length", (*ppath, "radius"))
        if radius is None:
            continue
        if radius < 0:
            issues.add((*ppath, "radius"), f"must be >= 0 mm, got {_fmt(radius)}")
            continue
        raw = [pspec.point] if pspec.point is not None else list(pspec.segment or [])
        points = tuple((float(x[0]), float(x[1]), float(x[2])) for x in raw)
        if len(points) == 2 and points[0] == points[1]:
            issues.add((*ppath, "segment"), "the two points of a segment must differ (or give point:)")
            continue
        parts[pname] = Part(pname, pspec.frame, points, radius)
    return parts


_AXIS_SPELLING = re.compile(r"^(?P<op>rot(ate)?|r|trans(late)?|t)[\s_\-]*(?P<axis>[xyz])$", re.IGNORECASE)


def _suggest_axis(kind: str) -> str:
    """Did-you-mean for a transform: 'rotz', 'Rz', 'trans_x' -> rz, rz, tx; else by spelling."""
    m = _AXIS_SPELLING.match(kind.strip())
    if m:
        return f" (did you mean '{m.group('op')[0].lower()}{m.group('axis').lower()}'?)"
    return did_you_mean(kind, AXES)


def _fmt(x: float) -> str:
    return f"{x:.6g}"


_KIND_NAMES = {"length": "a length (mm)", "angle": "an angle (rad)"}


def _use_of(path: Sequence[str | int], kind: str) -> str:
    """Where a value of ``kind`` is used, for a message: 'tz translates', 'd1 is prismatic' ..."""
    last = path[-1] if path else ""
    if isinstance(last, str) and last in AXES:
        return f"{last} {'translates' if last[0] == 't' else 'rotates'}"
    if len(path) >= 2 and path[0] == "joints":
        return f"joint '{cut(str(path[1]))}' is {'prismatic' if kind == 'length' else 'revolute'}"
    if len(path) >= 2 and path[0] == "lock":
        return f"joint '{cut(str(path[1]))}' is {'prismatic' if kind == 'length' else 'revolute'}"
    return f"{format_path(path)} is {_KIND_NAMES[kind]}"


def _constant_of_wrong_kind(
    name: str, value: float | str, kind: str, path: Sequence[str | int], exc: ValueError
) -> str:
    """The message for a constant whose value cannot be read as ``kind`` where it is used."""
    other = "angle" if kind == "length" else "length"
    try:
        parse_quantity(value, other)
    except ValueError:
        return f"constant '{cut(name)}': {exc}"
    fix = "a length such as '30 mm'" if kind == "length" else "an angle such as '30 deg'"
    axes = "tx, ty or tz" if other == "length" else "rx, ry or rz"
    return (
        f"constant '{cut(name)}' is {_KIND_NAMES[other].split(' (')[0]} ({shown(value)}), used here as "
        f"{_KIND_NAMES[kind].split(' (')[0]} ({_use_of(path, kind)}); give it as {fix}, or use it in {axes}"
    )


def _unused_joint_hint(name: str, lower: float | str, upper: float | str, constants: dict[str, float | str]) -> str:
    """'add e.g. {tz: d1}' for a joint whose limits are lengths, {rz: ...} for angles, both if unknown."""
    kinds: set[str] = set()
    magnitude = 0.0
    for raw in (lower, upper):
        value = constants.get(raw.strip(), raw) if isinstance(raw, str) else raw
        readable = []
        for kind in ("length", "angle"):
            try:
                magnitude = max(magnitude, abs(parse_quantity(value, kind)))
                readable.append(kind)
            except ValueError:
                pass
        if len(readable) == 1:  # written with a unit (mm, or deg / rad / pi)
            kinds.add(readable[0])
    if not kinds and magnitude > 2 * np.pi + 1e-9:
        kinds.add("length")  # plain numbers beyond a turn: millimetres
    if kinds == {"length"}:
        return f"its limits are lengths: add e.g. {{tz: {name}}} (prismatic)"
    if kinds == {"angle"}:
        return f"its limits are angles: add e.g. {{rz: {name}}} (revolute)"
    return f"add e.g. {{tz: {name}}} (prismatic, limits in mm) or {{rz: {name}}} (revolute, limits in rad)"
