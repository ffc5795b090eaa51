"""One chain of a URDF model (base link to tip link) as a :class:`RobotDraft` of elementary transforms.

A joint's origin becomes ``tx ty tz`` (mm), ``rz(yaw) ry(pitch) rx(roll)``, then the joint.
An axis of +x, +y or +z is the joint's own transform (``rx: q`` ...); any other axis ``a``
is wrapped in constant rotations ``C`` with ``C z = a`` (``C = R_z(phi) R_y(theta)``, or
``R_z(pi)`` / ``R_x(pi)`` for -x, -y, -z): ``C R_z(q) C^T`` is the rotation by ``q`` about
``a``, so ccmc's q is exactly the URDF's q (same sign, same limits). A frame is mounted
after the last moving joint above its link, times the fixed joints' origins below it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from ccmc.errors import SpecError, SpecIssue
from ccmc.limits import MAX_JOINTS, MAX_LIST_ITEMS, MAX_URDF_FRAMES, MAX_URDF_NUMBER, MAX_URDF_VALUE_CHARS
from ccmc.urdf.draft import DraftFrame, DraftJoint, Element, RobotDraft
from ccmc.urdf.model import SUPPORTED, UrdfJoint, UrdfModel
from ccmc.urdf.names import CCMC_NAME, PLAIN, RESERVED, ccmc_name, name_problem, plain_or_shown, shown
from ccmc.urdf.writer import quote

CONTINUOUS_LIMIT = math.pi
"""Default range of a continuous joint: [-pi, pi] rad (ccmc joints need finite limits)."""
_AXIS_TOL = 1e-12


@dataclass(frozen=True)
class Conversion:
    """A chain converted: the robot file's content and how its names map to the URDF's."""

    draft: RobotDraft
    joint_names: dict[str, str]
    """ccmc joint name -> URDF joint name"""
    frames: dict[str, str]
    """ccmc frame name -> URDF link"""
    base: str
    """the base link"""
    notes: tuple[str, ...] = ()
    """What the import chose that the user did not ask for (a renamed tip frame)."""


@dataclass
class _Chain:
    elements: list[Element] = field(default_factory=list)
    pending: list[Element] = field(default_factory=list)
    """Elements since the last joint's motion (the offset of a frame mounted after it)."""

    def constant(self, kind: str, value: float, comment: str = "") -> bool:
        """Append a constant transform (none for a zero value); True if one was added."""
        if value == 0.0:
            return False
        self.elements.append(Element(kind, value, comment))
        self.pending.append(Element(kind, value))
        return True

    def origin(self, j: UrdfJoint, comment: str) -> None:
        roll, pitch, yaw = j.rpy
        for kind, v in (*zip(("tx", "ty", "tz"), j.xyz, strict=True), ("rz", yaw), ("ry", pitch), ("rx", roll)):
            if self.constant(kind, v, comment):
                comment = ""


def _axis_rotation(axis: tuple[float, float, float]) -> list[tuple[str, float]]:
    """Elementary rotations C with C z = axis (empty for +z): ``R_z(phi) R_y(theta)``.

    ``theta`` by atan2 (not acos of z, which loses half the digits near the poles).
    """
    ax, ay, az = axis
    off = math.hypot(ax, ay)
    if off <= _AXIS_TOL:
        return [] if az > 0 else [("rx", math.pi)]
    return [("rz", math.atan2(ay, ax)), ("ry", math.atan2(off, az))]


def _joint_elements(axis: tuple[float, float, float], prismatic: bool) -> tuple[list[tuple[str, float]], str]:
    """(constant rotations before the joint, the joint's transform kind); undo after with -angles.

    An axis is +-x, +-y or +-z when its other two components are within 1e-12 of 0 (an angle
    of 1e-12 rad: that close, the FK differs by less than the check's tolerance).
    """
    kind_prefix = "t" if prismatic else "r"
    for i, name in enumerate("xyz"):
        others = [axis[k] for k in range(3) if k != i]
        if math.hypot(*others) <= _AXIS_TOL:
            if axis[i] > 0:
                return [], kind_prefix + name
            # R_z(pi) maps x to -x and y to -y; R_x(pi) maps z to -z
            return [("rx" if name == "z" else "rz", math.pi)], kind_prefix + name
    return _axis_rotation(axis), kind_prefix + "z"


def _shown_plain(text: str) -> str:
    """A name in a comment: as it is when plain, else quoted (escaped)."""
    return text if PLAIN.fullmatch(text) else quote(text)


def _arg_error(model: UrdfModel, option: str, message: str) -> SpecError:
    return SpecError([SpecIssue(model.file, 0, 0, option, message)])


def _robot_name(model: UrdfModel, name: str | None) -> str:
    if name is not None:
        problem = name_problem(name)
        if problem is not None:
            raise _arg_error(model, "--name", f"robot name {shown(name)} {problem}")
        return name
    problem = name_problem(model.name)
    if problem is not None:  # the file's stem: a name read from <robot name> was checked already
        raise _arg_error(
            model,
            "--name",
            f"the URDF's <robot> has no name, and its file name {shown(model.name)} {problem}; give --name",
        )
    return model.name


def _check_frame_name(model: UrdfModel, fname: object, joint_names: Mapping[str, str]) -> str:
    if not isinstance(fname, str) or not CCMC_NAME.fullmatch(fname) or fname in RESERVED:
        what = shown(fname) if isinstance(fname, str) else repr(type(fname).__name__)
        raise _arg_error(
            model,
            "--frame",
            f"frame name {what} must be letters, digits, _ and - (starting with a letter or _; "
            "not joints, base or end), e.g. --frame tool=tool_link",
        )
    if len(fname) > MAX_URDF_VALUE_CHARS:
        raise _arg_error(
            model,
            "--frame",
            f"frame name {shown(fname)} is {len(fname)} characters long; at most {MAX_URDF_VALUE_CHARS} "
            "(ccmc.limits.MAX_URDF_VALUE_CHARS)",
        )
    if fname in joint_names.values():
        raise _arg_error(model, "--frame", f"frame name {shown(fname)} is also a joint name; choose another")
    return fname


def convert(
    model: UrdfModel,
    base: str,
    tip: str,
    frames: Mapping[str, str] | None = None,
    *,
    name: str | None = None,
    continuous_limit: float = CONTINUOUS_LIMIT,
    home: str | Sequence[float] | None = None,
) -> Conversion:
    """The robot file content of the chain ``base`` -> ``tip`` and its name maps.

    ``frames`` maps ccmc frame names to URDF links on the chain or hanging off it through
    fixed joints; the tip link is always a frame (named after it unless ``frames`` names it:
    a frame of ``frames`` with the tip's name at another link is refused). ``home``: None or
    ``"zero"`` (q = 0, or the limit nearest 0 where 0 is outside a joint's limits), ``"mid"``
    (the middle of every joint's limits), or one value per moving joint (mm, rad), within
    its limits.
    Raises :class:`SpecError`: located in the URDF, or naming the option (``--tip`` ...).
    """
    if not (0 < continuous_limit <= MAX_URDF_NUMBER):  # NaN fails too
        raise _arg_error(
            model,
            "--continuous-limit",
            f"must be a positive number of rad, at most {MAX_URDF_NUMBER:g}, got {continuous_limit!r}",
        )
    robot_name = _robot_name(model, name)
    path = model.path(base, tip)
    issues: list[SpecIssue] = []
    for j in path:
        if j.type not in SUPPORTED:
            issues.append(
                model.issue(
                    j,
                    f"joint[{j.name}].type",
                    f"joint {shown(j.name)} between {shown(base)} and {shown(tip)} is {j.type}; "
                    f"ccmc reads only {', '.join(SUPPORTED)} joints (a {j.type} joint is several "
                    "axes: model it as prismatic and revolute joints with links between)",
                )
            )
        elif j.mimic:
            issues.append(
                model.issue(
                    j,
                    f"joint[{j.name}].mimic",
                    f"joint {shown(j.name)} mimics another joint; ccmc joints "
                    "move independently, so remove <mimic> (or make the joint fixed)",
                )
            )
    if not any(j.movable for j in path):
        issues.append(
            SpecIssue(
                model.file,
                *model.links[tip],
                "--tip",
                f"no revolute, continuous or prismatic joint between {shown(base)} and {shown(tip)}",
            )
        )
    if issues:
        raise SpecError(issues)

    used_joint_names: set[str] = set()
    joint_names: dict[str, str] = {}  # URDF -> ccmc
    for j in path:
        if j.movable:
            joint_names[j.name] = ccmc_name(j.name, used_joint_names, "j")

    wanted: dict[str, str] = {}
    for fname, link in (frames or {}).items():
        checked = _check_frame_name(model, fname, joint_names)
        if not isinstance(link, str):
            raise _arg_error(
                model, "--frame", f"frame {shown(checked)}: the link must be a name, got {type(link).__name__}"
            )
        model.check_link(link, "--frame")
        wanted[checked] = link
    notes: list[str] = []
    if tip not in wanted.values():
        if tip in wanted:  # the tip's frame would be renamed: refuse rather than rename it silently
            raise _arg_error(
                model,
                "--frame",
                f"--frame {plain_or_shown(tip)}={plain_or_shown(wanted[tip])}: {shown(tip)} is the name of the tip's "
                "frame (the tip link is always a frame, named after it unless a --frame names that link); "
                f"name the frame at {plain_or_shown(wanted[tip])} otherwise, or also name the tip's frame: "
                f"--frame NAME={plain_or_shown(tip)}",
            )
        tip_name = ccmc_name(tip, set(joint_names.values()) | set(wanted), "link")
        if tip_name != tip:
            why = "is also a joint's name" if tip in joint_names.values() else "is not a ccmc name"
            notes.append(
                f"the tip link {shown(tip)} is frame {shown(tip_name)} ({shown(tip)} {why}; "
                f"--frame NAME={plain_or_shown(tip)} names it)"
            )
        wanted = {tip_name: tip, **wanted}
    if len(wanted) > MAX_URDF_FRAMES:
        raise _arg_error(
            model,
            "--frame",
            f"{len(wanted)} frames (the tip included); ccmc imports at most {MAX_URDF_FRAMES} "
            "(ccmc.limits.MAX_URDF_FRAMES)",
        )

    chain = _Chain()
    mount_of_link: dict[str, tuple[str, list[Element]]] = {base: ("base", [])}
    last = "base"
    for j in path:
        label = f"URDF joint {quote(j.name)} ({j.type})"
        chain.origin(j, label + " origin")
        if j.movable:
            before, kind = _joint_elements(j.axis, j.type == "prismatic")
            for k, v in before:
                chain.constant(k, v, "align z with the joint axis" if kind.endswith("z") else "flip the joint axis")
            jname = joint_names[j.name]
            axis_text = " ".join(f"{a:g}" for a in j.axis)
            chain.elements.append(Element(kind, jname, f"{label}, axis {axis_text}"))
            chain.pending = []
            last = jname
            for k, v in reversed(before):
                chain.constant(k, -v, "undo the alignment")
        mount_of_link[j.child] = (last, list(chain.pending))

    draft_frames = [_frame(model, base, tip, fname, link, mount_of_link) for fname, link in wanted.items()]
    transforms = len(chain.elements) + sum(len(f.offset) for f in draft_frames)
    if transforms > MAX_LIST_ITEMS:  # each is a line to read back: bounded, like every list of a spec file
        raise _arg_error(
            model,
            "--frame",
            f"the robot file would hold {transforms} elementary transforms (the chain {len(chain.elements)}, "
            f"the frames' offsets the rest); ccmc writes at most {MAX_LIST_ITEMS} (ccmc.limits.MAX_LIST_ITEMS): "
            "import fewer frames, or frames nearer the chain",
        )

    movable = [j for j in path if j.movable]
    limits = [(j.lower, j.upper) if j.type != "continuous" else (-continuous_limit, continuous_limit) for j in movable]
    homes = _homes(model, home, [joint_names[j.name] for j in movable], limits)
    draft_joints = []
    for j, (lo, hi), h in zip(movable, limits, homes, strict=True):
        notes_j = ["continuous in the URDF: ccmc's limits"] if j.type == "continuous" else []
        if home is None and h != 0.0:
            notes_j.append("home: the limit nearest 0 (0 is outside the limits)")
        draft_joints.append(DraftJoint(joint_names[j.name], lo, hi, h, "; ".join(notes_j)))

    source_name = Path(model.file).name
    header = (
        f"Generated by `ccmc import-urdf` from {_shown_plain(source_name)} "
        f"(base link {_shown_plain(base)}, tip link {_shown_plain(tip)}).",
        "Re-run the import after changing the URDF rather than editing this file by hand.",
        "Units: mm and rad. Each URDF joint origin is tx ty tz (metres -> mm), then rz(yaw) ry(pitch) rx(roll);",
        "a joint axis other than +x, +y, +z is wrapped in constant rotations, so q is the URDF's q.",
    )
    draft = RobotDraft(
        header=header,
        name=robot_name,
        description=f"{robot_name} imported from {source_name}, chain {base} -> {tip}",
        joints=tuple(draft_joints),
        chain=tuple(chain.elements),
        frames=tuple(draft_frames),
    )
    return Conversion(draft, {v: k for k, v in joint_names.items()}, dict(wanted), base, tuple(notes))


def _frame(
    model: UrdfModel,
    base: str,
    tip: str,
    fname: str,
    link: str,
    mount_of_link: Mapping[str, tuple[str, list[Element]]],
) -> DraftFrame:
    """The frame at ``link``: mounted where its branch leaves the chain, through fixed joints only."""
    branch: list[UrdfJoint] = []
    at = link
    while at not in mount_of_link:
        if at not in model.parent_joint:
            raise SpecError(
                [
                    SpecIssue(
                        model.file,
                        *model.links[link],
                        "--frame",
                        f"link {shown(link)} is not below base link {shown(base)}; frames must be links on the "
                        f"chain {plain_or_shown(base)} -> {plain_or_shown(tip)} or fixed to one of them",
                    )
                ]
            )
        if len(branch) >= MAX_JOINTS:
            raise SpecError(
                [
                    SpecIssue(
                        model.file,
                        *model.links[link],
                        "--frame",
                        f"link {shown(link)} is more than {MAX_JOINTS} joints off the chain "
                        f"(ccmc.limits.MAX_JOINTS); pick a link nearer to it",
                    )
                ]
            )
        branch.append(model.parent_joint[at])
        at = model.parent_joint[at].parent
    moving = [j for j in branch if j.type != "fixed"]
    if moving:
        raise SpecError(
            [
                model.issue(
                    moving[0],
                    "--frame",
                    f"link {shown(link)} hangs off the chain {plain_or_shown(base)} -> {plain_or_shown(tip)} through "
                    f"{moving[0].type} joint {shown(moving[0].name)}, which the chain does not move; "
                    "pick a --tip below that joint or a frame on the chain",
                )
            ]
        )
    after, offset = mount_of_link[at]
    branch_chain = _Chain()
    for j in reversed(branch):
        branch_chain.origin(j, "")
    if link == tip:
        return DraftFrame(fname, "end", (), f"URDF link {link}")
    return DraftFrame(fname, after, tuple(offset + branch_chain.pending), f"URDF link {link}")


HOMES = ("zero", "mid")
"""Named homes of an import: q = 0 (clamped into the limits), or the middle of the limits."""


def _homes(
    model: UrdfModel, home: str | Sequence[float] | None, names: list[str], limits: list[tuple[float, float]]
) -> list[float]:
    """The home of every moving joint (see :func:`convert`); SpecError naming ``--home`` otherwise."""
    if home is None or home == "zero":
        return [min(max(0.0, lo), hi) for lo, hi in limits]
    if home == "mid":
        return [0.5 * lo + 0.5 * hi for lo, hi in limits]
    if isinstance(home, str):
        raise _arg_error(model, "--home", f"must be zero, mid or one value per joint, got {shown(home)}")
    values = list(home)
    if len(values) != len(names):
        raise _arg_error(
            model,
            "--home",
            f"needs {len(names)} values, one per joint ({', '.join(names[:12])}{', ...' if len(names) > 12 else ''}), "
            f"got {len(values)}",
        )
    out = []
    for jname, value, (lo, hi) in zip(names, values, limits, strict=True):
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise _arg_error(model, "--home", f"{jname} must be a finite number (mm, rad), got {value!r:.40}")
        if not lo <= value <= hi:
            raise _arg_error(model, "--home", f"{jname} = {value:g} is outside its limits [{lo:g}, {hi:g}]")
        out.append(float(value))
    return out
