"""URDF import: one serial chain of a URDF (base link to tip link) as a ccmc robot file.

A URDF joint's transform is ``T(origin.xyz) R_z(yaw) R_y(pitch) R_x(roll)`` times its
motion about (revolute, continuous) or along (prismatic) ``axis``, in the child frame.
It becomes elementary transforms: ``tx ty tz`` (metres -> mm), ``rz ry rx``, then the
joint. An axis of +x, +y or +z is the joint's own transform (``rx: q`` ...); any other
axis ``a`` is wrapped in constant rotations ``C`` with ``C z = a`` (``C = R_z(phi) R_y(theta)``,
or ``R_z(pi)`` / ``R_x(pi)`` for -x, -y, -z): ``C R_z(q) C^T`` is the rotation by ``q``
about ``a``, so ccmc's q is exactly the URDF's q (same sign, same limits).

The XML is read with the standard library's expat parser with every DOCTYPE (and so
every entity declaration, internal or external, billion laughs included) refused, and
only ``<link>`` and ``<joint>`` children of ``<robot>`` are read (visual, inertial,
transmission, gazebo ... are ignored). Every problem is a :class:`SpecError` with the
URDF's file:line:col.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from decimal import Decimal, InvalidOperation
from pathlib import Path
from xml.parsers import expat

import numpy as np

from ccmc.errors import CcmcError, SpecError, SpecIssue, did_you_mean, unknown_name
from ccmc.kinematics.transforms import Array, elementary
from ccmc.robot import Robot
from ccmc.robot_file import build_robot
from ccmc.spec.loader import parse_source, validate
from ccmc.spec.quantity import looks_like_quantity
from ccmc.spec.robot import RobotSpec

MAX_BYTES = 16 * 1024 * 1024
"""Largest URDF read (bytes); real robot descriptions are far below this."""
MAX_ELEMENTS = 200_000
MAX_DEPTH = 64

SUPPORTED = ("fixed", "revolute", "continuous", "prismatic")
URDF_JOINT_TYPES = (*SUPPORTED, "floating", "planar")
CONTINUOUS_LIMIT = math.pi
"""Default range of a continuous joint: [-pi, pi] rad (ccmc joints need finite limits)."""

_NUMBER = re.compile(r"^[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?$")
_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_\-]*$")
_AXIS_TOL = 1e-12
_RESERVED = ("joints", "base", "end")


# -- XML with positions ------------------------------------------------------------------------


@dataclass
class XmlElement:
    """One XML element with the 1-based line and column of its start tag."""

    tag: str
    attrib: dict[str, str]
    line: int
    column: int
    children: list[XmlElement] = field(default_factory=list)

    def child(self, tag: str) -> XmlElement | None:
        return next((c for c in self.children if c.tag == tag), None)


_Add = Callable[[XmlElement, str, str], None]
"""Records one problem at an element: (element, field, message)."""


class _RefusedError(Exception):
    def __init__(self, message: str, line: int, column: int) -> None:
        super().__init__(message)
        self.line, self.column = line, column


def parse_xml(data: bytes, file: str = "<urdf>") -> XmlElement:
    """Parse XML into :class:`XmlElement` s; DOCTYPE and entity declarations are refused."""
    if len(data) > MAX_BYTES:
        raise SpecError([SpecIssue(file, 0, 0, "", f"the file is larger than {MAX_BYTES} bytes")])
    parser = expat.ParserCreate()
    parser.SetParamEntityParsing(expat.XML_PARAM_ENTITY_PARSING_NEVER)
    stack: list[XmlElement] = []
    roots: list[XmlElement] = []
    count = 0

    def where() -> tuple[int, int]:
        return parser.CurrentLineNumber, parser.CurrentColumnNumber + 1

    def refuse(what: str) -> None:
        raise _RefusedError(
            f"{what} is not allowed in a URDF (entities could expand without bound); remove it", *where()
        )

    def start(tag: str, attrib: dict[str, str]) -> None:
        nonlocal count
        count += 1
        if count > MAX_ELEMENTS:
            raise _RefusedError(f"more than {MAX_ELEMENTS} elements", *where())
        if len(stack) >= MAX_DEPTH:
            raise _RefusedError(f"elements nested deeper than {MAX_DEPTH} levels", *where())
        element = XmlElement(tag, dict(attrib), *where())
        (stack[-1].children if stack else roots).append(element)
        stack.append(element)

    def end(tag: str) -> None:
        stack.pop()

    parser.StartElementHandler = start
    parser.EndElementHandler = end
    parser.StartDoctypeDeclHandler = lambda *args: refuse("a DOCTYPE")
    parser.EntityDeclHandler = lambda *args: refuse("an ENTITY declaration")
    parser.ExternalEntityRefHandler = lambda *args: refuse("an external entity")  # type: ignore[assignment]
    try:
        parser.Parse(data, True)
    except _RefusedError as exc:
        raise SpecError([SpecIssue(file, exc.line, exc.column, "", str(exc))]) from None
    except expat.ExpatError as exc:
        message = expat.ErrorString(exc.code) if exc.code else str(exc)
        raise SpecError([SpecIssue(file, exc.lineno, exc.offset + 1, "", f"XML syntax error: {message}")]) from None
    if not roots:
        raise SpecError([SpecIssue(file, 1, 1, "", "the file has no XML element")])
    return roots[0]


# -- the URDF model ----------------------------------------------------------------------------


@dataclass(frozen=True)
class UrdfJoint:
    """A URDF joint, in ccmc units: origin translation mm, angles rad, prismatic limits mm."""

    name: str
    type: str
    parent: str
    child: str
    xyz: tuple[float, float, float]
    rpy: tuple[float, float, float]
    axis: tuple[float, float, float]
    lower: float
    upper: float
    mimic: bool
    line: int
    column: int

    @property
    def movable(self) -> bool:
        return self.type in ("revolute", "continuous", "prismatic")

    def origin(self) -> Array:
        """4x4 transform parent link -> joint frame at q = 0 (mm)."""
        roll, pitch, yaw = self.rpy
        T = np.eye(4)
        T[:3, 3] = self.xyz
        return T @ elementary("rz", yaw) @ elementary("ry", pitch) @ elementary("rx", roll)

    def motion(self, q: float) -> Array:
        """4x4 motion of the joint by ``q`` (mm or rad) about / along its unit axis."""
        out = np.eye(4)
        a = np.asarray(self.axis)
        if self.type == "prismatic":
            out[:3, 3] = a * q
        elif self.movable:
            K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
            out[:3, :3] = np.eye(3) + math.sin(q) * K + (1.0 - math.cos(q)) * (K @ K)
        return out


@dataclass
class UrdfModel:
    """The links and joints of a URDF, with the parent joint of every child link."""

    file: str
    name: str
    links: dict[str, tuple[int, int]]
    """link name -> (line, column)"""
    joints: dict[str, UrdfJoint]
    parent_joint: dict[str, UrdfJoint]
    """child link -> the joint that has it as child"""

    def issue(self, joint: UrdfJoint | None, field: str, message: str) -> SpecIssue:
        line, column = (joint.line, joint.column) if joint else (0, 0)
        return SpecIssue(self.file, line, column, field, message)

    def check_link(self, link: str, option: str) -> None:
        if link not in self.links:
            raise SpecError([SpecIssue(self.file, 0, 0, option, unknown_name("link", link, self.links))])

    def root_of(self, link: str) -> str:
        while link in self.parent_joint:
            link = self.parent_joint[link].parent
        return link

    def ancestors(self, link: str) -> list[str]:
        """``link`` and every link above it, up to its root."""
        out = [link]
        while out[-1] in self.parent_joint:
            out.append(self.parent_joint[out[-1]].parent)
        return out

    def path(self, base: str, tip: str) -> list[UrdfJoint]:
        """The joints from ``base`` down to ``tip`` (base first); SpecError if there is none."""
        self.check_link(base, "--base")
        self.check_link(tip, "--tip")
        above = self.ancestors(tip)
        if base not in above:
            hint = " (did you swap --base and --tip?)" if tip in self.ancestors(base) else ""
            raise SpecError(
                [
                    SpecIssue(
                        self.file,
                        *self.links[tip],
                        "--tip",
                        f"no chain of joints leads from base link '{base}' down to tip link '{tip}'{hint}; "
                        f"links above '{tip}': {', '.join(above[1:]) or 'none (it is a root)'}",
                    )
                ]
            )
        return [self.parent_joint[link] for link in reversed(above[: above.index(base)])]

    def fk(self, joints: Sequence[UrdfJoint], q: Mapping[str, float]) -> Array:
        """Transform from the first joint's parent to the last joint's child (mm) at ``q``."""
        T = np.eye(4)
        for j in joints:
            T = T @ j.origin()
            if j.movable:
                T = T @ j.motion(q[j.name])
        return T


def read_urdf(path: str | Path) -> UrdfModel:
    """Read and check a URDF file; raise :class:`SpecError` with file:line:col."""
    file = str(path)
    try:
        data = Path(path).read_bytes()
    except FileNotFoundError:
        raise SpecError([SpecIssue(file, 0, 0, "", "file not found")]) from None
    except OSError as exc:
        raise SpecError([SpecIssue(file, 0, 0, "", f"cannot read file: {exc}")]) from None
    return parse_urdf(data, file)


def parse_urdf(data: bytes | str, file: str = "<urdf>") -> UrdfModel:
    """Parse URDF text into a :class:`UrdfModel`: every link and joint checked, tree verified."""
    if isinstance(data, str):
        data = data.encode("utf-8")
    root = parse_xml(data, file)
    issues: list[SpecIssue] = []

    def add(el: XmlElement, fld: str, message: str) -> None:
        issues.append(SpecIssue(file, el.line, el.column, fld, message))

    if root.tag != "robot":
        hint = " (run xacro on it first)" if root.tag.startswith("xacro") else ""
        raise SpecError(
            [SpecIssue(file, root.line, root.column, "", f"the root element is <{root.tag}>, not <robot>{hint}")]
        )
    for el in root.children:
        if el.tag.startswith("xacro:"):
            add(el, el.tag, "xacro macros are not URDF; expand the file with `xacro in.urdf.xacro > out.urdf` first")
    links: dict[str, tuple[int, int]] = {}
    for el in root.children:
        if el.tag != "link":
            continue
        name = el.attrib.get("name", "")
        if not name:
            add(el, "link", "a <link> needs a name attribute")
        elif name in links:
            add(el, f"link[{name}]", f"link '{name}' is declared twice (first at line {links[name][0]})")
        else:
            links[name] = (el.line, el.column)
    joints: dict[str, UrdfJoint] = {}
    parent_joint: dict[str, UrdfJoint] = {}
    for el in root.children:
        if el.tag != "joint":
            continue
        joint = _read_joint(el, links, add)
        if joint is None:
            continue
        if joint.name in joints:
            add(
                el,
                f"joint[{joint.name}]",
                f"joint '{joint.name}' is declared twice (first at line {joints[joint.name].line})",
            )
            continue
        joints[joint.name] = joint
        if joint.child in parent_joint:
            other = parent_joint[joint.child]
            add(
                el,
                f"joint[{joint.name}].child",
                f"link '{joint.child}' is already the child of joint '{other.name}' (line {other.line}); "
                "a URDF is a tree: every link has at most one parent joint",
            )
            continue
        parent_joint[joint.child] = joint
    if issues:
        raise SpecError(issues)
    model = UrdfModel(file, root.attrib.get("name", Path(file).stem), links, joints, parent_joint)
    _check_no_loops(model)
    return model


def _floats(el: XmlElement, attr: str, count: int, default: str, add: _Add) -> tuple[float, ...] | None:
    text = el.attrib.get(attr, default)
    parts = text.split()
    if len(parts) != count or not all(_NUMBER.match(p) for p in parts):
        add(el, f"{el.tag}.{attr}", f'{attr}="{text}" must be {count} numbers separated by spaces, e.g. "{default}"')
        return None
    values = tuple(float(p) for p in parts)
    if not all(math.isfinite(v) for v in values):
        add(el, f"{el.tag}.{attr}", f'{attr}="{text}" is not finite')
        return None
    return values


def _metres_to_mm(text: str) -> float:
    """Decimal text in metres -> float mm, exact up to the final rounding (0.1 m -> 100.0)."""
    try:
        return float(Decimal(text) * 1000)
    except InvalidOperation:  # pragma: no cover - text matched _NUMBER already
        return float(text) * 1000.0


def _read_joint(el: XmlElement, links: dict[str, tuple[int, int]], add: _Add) -> UrdfJoint | None:
    name = el.attrib.get("name", "")
    if not name:
        add(el, "joint", "a <joint> needs a name attribute")
        return None
    fld = f"joint[{name}]"
    ok = True
    kind = el.attrib.get("type", "")
    if kind not in URDF_JOINT_TYPES:
        add(
            el,
            f"{fld}.type",
            f"joint type '{kind}' is not a URDF joint type{did_you_mean(kind, URDF_JOINT_TYPES)}; "
            f"types: {', '.join(URDF_JOINT_TYPES)}",
        )
        ok = False
    ends: dict[str, str] = {}
    for end in ("parent", "child"):
        sub = el.child(end)
        link = sub.attrib.get("link", "") if sub is not None else ""
        if sub is None or not link:
            add(sub or el, f"{fld}.{end}", f"joint '{name}' has no <{end} link=\"...\"/>")
            ok = False
        elif link not in links:
            add(sub, f"{fld}.{end}", f'{unknown_name("link", link, links)}; declare it with <link name="{link}"/>')
            ok = False
        ends[end] = link
    if ok and ends["parent"] == ends["child"]:
        add(el, fld, f"joint '{name}' has link '{ends['child']}' as both parent and child")
        ok = False
    origin = el.child("origin")
    xyz_mm: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    if origin is not None:
        xyz = _floats(origin, "xyz", 3, "0 0 0", add)
        rpy_read = _floats(origin, "rpy", 3, "0 0 0", add)
        if xyz is None or rpy_read is None:
            ok = False
        else:
            parts = origin.attrib.get("xyz", "0 0 0").split()
            xyz_mm = (_metres_to_mm(parts[0]), _metres_to_mm(parts[1]), _metres_to_mm(parts[2]))
            rpy = (rpy_read[0], rpy_read[1], rpy_read[2])
    axis: tuple[float, float, float] = (1.0, 0.0, 0.0)
    axis_el = el.child("axis")
    if axis_el is not None and kind in ("revolute", "continuous", "prismatic"):
        read = _floats(axis_el, "xyz", 3, "1 0 0", add)
        if read is None:
            ok = False
        else:
            norm = math.sqrt(sum(v * v for v in read))
            if norm < 1e-9:
                add(axis_el, f"{fld}.axis", f"joint '{name}' has a zero axis; give a direction such as \"0 0 1\"")
                ok = False
            else:
                axis = (read[0] / norm, read[1] / norm, read[2] / norm)
    lower = upper = 0.0
    limit = el.child("limit")
    if kind in ("revolute", "prismatic"):
        if limit is None:
            add(
                el, f"{fld}.limit", f'a {kind} joint needs <limit lower="..." upper="..." effort="..." velocity="..."/>'
            )
            ok = False
        else:
            values = []
            for attr in ("lower", "upper"):
                text = limit.attrib.get(attr, "0")
                if not _NUMBER.match(text) or not math.isfinite(float(text)):
                    add(limit, f"{fld}.limit.{attr}", f'{attr}="{text}" is not a finite number')
                    ok = False
                    values.append(0.0)
                else:
                    values.append(_metres_to_mm(text) if kind == "prismatic" else float(text))
            lower, upper = values
            if ok and lower > upper:
                add(limit, f"{fld}.limit", f"lower ({lower:g}) is above upper ({upper:g})")
                ok = False
    if not ok:
        return None
    return UrdfJoint(
        name=name,
        type=kind,
        parent=ends["parent"],
        child=ends["child"],
        xyz=xyz_mm,
        rpy=rpy,
        axis=axis,
        lower=lower,
        upper=upper,
        mimic=el.child("mimic") is not None,
        line=el.line,
        column=el.column,
    )


def _check_no_loops(model: UrdfModel) -> None:
    state: dict[str, int] = {}  # 1: on the current walk, 2: known to reach a root
    for start in model.links:
        walk: list[str] = []
        link = start
        while link in model.parent_joint and state.get(link) is None:
            state[link] = 1
            walk.append(link)
            link = model.parent_joint[link].parent
        if state.get(link) == 1:
            loop = walk[walk.index(link) :]
            names = [model.parent_joint[k].name for k in loop]
            first = model.parent_joint[loop[0]]
            raise SpecError(
                [
                    model.issue(
                        first,
                        f"joint[{first.name}]",
                        "the joints form a loop: "
                        + " -> ".join(names)
                        + f" -> {names[0]}; a URDF is a tree, remove one of them",
                    )
                ]
            )
        for k in walk:
            state[k] = 2


# -- conversion --------------------------------------------------------------------------------


@dataclass(frozen=True)
class ImportedRobot:
    """The result of :func:`import_urdf`: the robot file's text and the robot it builds."""

    text: str
    robot: Robot
    joint_names: dict[str, str]
    """ccmc joint name -> URDF joint name"""
    frames: dict[str, str]
    """ccmc frame name -> URDF link"""


@dataclass
class _Writer:
    chain: list[str] = field(default_factory=list)
    pending: list[str] = field(default_factory=list)
    """Elements since the last joint's motion (the offset of a frame mounted after it)."""

    def constant(self, kind: str, value: float, comment: str = "") -> bool:
        """Append a constant transform (none for a zero value); True if one was written."""
        if value == 0.0:
            return False
        text = f"{{{kind}: {_num(value)}}}"
        self.chain.append(f"  - {text}" + (f"  # {comment}" if comment else ""))
        self.pending.append(text)
        return True

    def origin(self, j: UrdfJoint, comment: str) -> None:
        roll, pitch, yaw = j.rpy
        for kind, v in (*zip(("tx", "ty", "tz"), j.xyz, strict=True), ("rz", yaw), ("ry", pitch), ("rx", roll)):
            if self.constant(kind, v, comment):
                comment = ""


def _num(x: float) -> str:
    """A float as YAML reads it back exactly (a dot before any exponent)."""
    s = repr(float(x))
    if "e" in s and "." not in s:
        mantissa, exp = s.split("e")
        s = f"{mantissa}.0e{exp}"
    return s


def _q(text: str) -> str:
    """A YAML double-quoted string (JSON's escapes are valid YAML)."""
    return json.dumps(text)


def _ccmc_name(name: str, used: set[str], prefix: str) -> str:
    out = re.sub(r"[^A-Za-z0-9_\-]", "_", name)
    if not _NAME.match(out) or looks_like_quantity(out) or out in _RESERVED:
        out = f"{prefix}_{out}"
    base, k = out, 2
    while out in used:
        out = f"{base}_{k}"
        k += 1
    used.add(out)
    return out


def _axis_rotation(axis: tuple[float, float, float]) -> list[tuple[str, float]]:
    """Elementary rotations C with C z = axis (empty for +z)."""
    ax, ay, az = axis
    if az > 1 - _AXIS_TOL:
        return []
    if az < -1 + _AXIS_TOL:
        return [("rx", math.pi)]
    theta = math.acos(max(-1.0, min(1.0, az)))
    phi = math.atan2(ay, ax)
    return [("rz", phi), ("ry", theta)]


def _joint_elements(axis: tuple[float, float, float], prismatic: bool) -> tuple[list[tuple[str, float]], str]:
    """(constant rotations before the joint, the joint's transform kind); undo after with -angles."""
    kind_prefix = "t" if prismatic else "r"
    for i, name in enumerate("xyz"):
        if axis[i] > 1 - _AXIS_TOL:
            return [], kind_prefix + name
        if axis[i] < -1 + _AXIS_TOL:
            # R_z(pi) maps x to -x and y to -y; R_x(pi) maps z to -z
            return [("rx" if name == "z" else "rz", math.pi)], kind_prefix + name
    return _axis_rotation(axis), kind_prefix + "z"


def urdf_to_robot_text(
    model: UrdfModel,
    base: str,
    tip: str,
    frames: Mapping[str, str] | None = None,
    *,
    name: str | None = None,
    continuous_limit: float = CONTINUOUS_LIMIT,
) -> tuple[str, dict[str, str], dict[str, str]]:
    """The robot file text of the chain base -> tip, its joint-name map and frame map.

    ``frames`` maps ccmc frame names to URDF links on the chain or hanging off it through
    fixed joints; the tip link is always a frame (named after it unless ``frames`` names it).
    """
    if not (continuous_limit > 0 and math.isfinite(continuous_limit)):
        raise SpecError(
            [
                SpecIssue(
                    model.file,
                    0,
                    0,
                    "--continuous-limit",
                    f"must be a positive number of rad, got {continuous_limit!r}",
                )
            ]
        )
    path = model.path(base, tip)
    issues: list[SpecIssue] = []
    for j in path:
        if j.type not in SUPPORTED:
            issues.append(
                model.issue(
                    j,
                    f"joint[{j.name}].type",
                    f"joint '{j.name}' between '{base}' and '{tip}' is {j.type}; "
                    f"ccmc reads only {', '.join(SUPPORTED)} joints (a {j.type} joint is several "
                    "axes: model it as prismatic and revolute joints with links between)",
                )
            )
        elif j.mimic:
            issues.append(
                model.issue(
                    j,
                    f"joint[{j.name}].mimic",
                    f"joint '{j.name}' mimics another joint; ccmc joints "
                    "move independently, so remove <mimic> (or make the joint fixed)",
                )
            )
    if not any(j.movable for j in path):
        issues.append(
            SpecIssue(
                model.file,
                *model.links[tip],
                "--tip",
                f"no revolute, continuous or prismatic joint between '{base}' and '{tip}'",
            )
        )
    if issues:
        raise SpecError(issues)

    used_joint_names: set[str] = set()
    joint_names: dict[str, str] = {}  # URDF -> ccmc
    for j in path:
        if j.movable:
            joint_names[j.name] = _ccmc_name(j.name, used_joint_names, "j")

    # frames: each link's mount (the last moving joint above it) and its fixed offset below it
    wanted: dict[str, str] = {}
    for fname, link in (frames or {}).items():
        if not _NAME.match(fname) or fname in _RESERVED:
            raise SpecError(
                [
                    SpecIssue(
                        model.file,
                        0,
                        0,
                        "--frame",
                        f"frame name '{fname}' must be letters, digits, _ and - "
                        "(and not joints, base or end), e.g. --frame tool=tool_link",
                    )
                ]
            )
        if fname in joint_names.values():
            raise SpecError(
                [SpecIssue(model.file, 0, 0, "--frame", f"frame name '{fname}' is also a joint name; choose another")]
            )
        model.check_link(link, "--frame")
        wanted[fname] = link
    if tip not in wanted.values():
        tip_name = _ccmc_name(tip, set(joint_names.values()) | set(wanted), "link")
        wanted = {tip_name: tip, **wanted}

    w = _Writer()
    mount_of_link: dict[str, tuple[str, list[str]]] = {base: ("base", [])}
    last = "base"
    for j in path:
        label = f"URDF joint {_q(j.name)} ({j.type})"
        if not j.movable:
            w.origin(j, label + " origin")
            mount_of_link[j.child] = (last, list(w.pending))
            continue
        w.origin(j, label + " origin")
        before, kind = _joint_elements(j.axis, j.type == "prismatic")
        for k, v in before:
            w.constant(k, v, "align z with the joint axis" if kind.endswith("z") else "flip the joint axis")
        jname = joint_names[j.name]
        axis_text = " ".join(f"{a:g}" for a in j.axis)
        w.chain.append(f"  - {{{kind}: {_q(jname)}}}  # {label}, axis {axis_text}")
        w.pending = []
        last = jname
        for k, v in reversed(before):
            w.constant(k, -v, "undo the alignment")
        mount_of_link[j.child] = (last, list(w.pending))

    frame_lines: list[str] = []
    frame_map: dict[str, str] = {}
    for fname, link in wanted.items():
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
                            f"link '{link}' is not below base link '{base}'; frames must be links on the "
                            f"chain {base} -> {tip} or fixed to one of them",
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
                        f"link '{link}' hangs off the chain {base} -> {tip} through "
                        f"{moving[0].type} joint '{moving[0].name}', which the chain does not move; "
                        "pick a --tip below that joint or a frame on the chain",
                    )
                ]
            )
        after, offset = mount_of_link[at]
        bw = _Writer()
        for j in reversed(branch):
            bw.origin(j, "")
        after_text = "end" if link == tip else after if after == "base" else _q(after)
        elements = offset + bw.pending
        frame_lines.append(f"  {_q(fname)}:")
        frame_lines.append(f"    after: {after_text}")
        if elements and link != tip:
            frame_lines.append(f"    offset: [{', '.join(elements)}]")
        frame_lines.append(f"    description: {_q(f'URDF link {link}')}")
        frame_map[fname] = link

    joint_lines = []
    for j in path:
        if not j.movable:
            continue
        lo, hi = (j.lower, j.upper) if j.type != "continuous" else (-continuous_limit, continuous_limit)
        home = min(max(0.0, lo), hi)
        note = "  # continuous in the URDF: ccmc's limits" if j.type == "continuous" else ""
        home_text = f", home: {_num(home)}" if home != 0.0 else ""
        joint_lines.append(f"  {_q(joint_names[j.name])}: {{lower: {_num(lo)}, upper: {_num(hi)}{home_text}}}{note}")

    robot_name = name or model.name
    source_name = Path(model.file).name
    lines = [
        f"# Generated by `ccmc import-urdf` from {source_name} (base link {base}, tip link {tip}).",
        "# Re-run the import after changing the URDF rather than editing this file by hand.",
        "# Units: mm and rad. Each URDF joint origin is tx ty tz (metres -> mm), then rz(yaw) ry(pitch) rx(roll);",
        "# a joint axis other than +x, +y, +z is wrapped in constant rotations, so q is the URDF's q.",
        f"name: {_q(robot_name)}",
        f"description: {_q(f'{robot_name} imported from {source_name}, chain {base} -> {tip}')}",
        "",
        "joints:",
        *joint_lines,
        "",
        "chain:",
        *w.chain,
        "",
        "frames:",
        *frame_lines,
        "",
    ]
    return "\n".join(lines), {v: k for k, v in joint_names.items()}, frame_map


def import_urdf(
    path: str | Path,
    base: str | None,
    tip: str,
    frames: Mapping[str, str] | None = None,
    *,
    name: str | None = None,
    out: str | Path | None = None,
    continuous_limit: float = CONTINUOUS_LIMIT,
) -> ImportedRobot:
    """Convert the chain ``base`` -> ``tip`` of a URDF file into a ccmc robot (file).

    ``base`` None means the root link above ``tip``. The produced text is loaded back and
    its FK compared with the URDF's own at the home and at random configurations; the
    file is written to ``out`` only when that check passes.
    """
    model = read_urdf(path)
    model.check_link(tip, "--tip")
    base_link = base if base is not None else model.root_of(tip)
    text, joint_map, frame_map = urdf_to_robot_text(
        model, base_link, tip, frames, name=name, continuous_limit=continuous_limit
    )
    label = str(out) if out is not None else "<generated>"
    source = parse_source(text, label)
    robot = build_robot(validate(RobotSpec, source), source, Path(label).stem)
    _check_fk(model, base_link, robot, joint_map, frame_map)
    if out is not None:
        try:
            Path(out).write_text(text, encoding="utf-8")
        except OSError as exc:
            raise CcmcError(f"cannot write {out}: {exc}") from None
    return ImportedRobot(text, robot, joint_map, frame_map)


def _check_fk(model: UrdfModel, base: str, robot: Robot, joint_map: dict[str, str], frame_map: dict[str, str]) -> None:
    """The robot's FK must equal the URDF's; a mismatch is a bug in this converter."""
    rng = np.random.default_rng(0)
    configurations = [robot.home] + [rng.uniform(robot.lower, robot.upper) for _ in range(3)]
    for q in configurations:
        q_urdf = {joint_map[n]: float(v) for n, v in zip(robot.joint_names, q, strict=True)}
        for fname, link in frame_map.items():
            T_urdf = model.fk(model.path(base, link), q_urdf)
            T_ccmc = robot.fk(q, fname)
            if not np.allclose(T_urdf, T_ccmc, rtol=0.0, atol=1e-9 * max(1.0, float(np.abs(T_urdf).max()))):
                raise CcmcError(
                    f"internal error: the converted FK of frame '{fname}' differs from the URDF's at q = {q.tolist()}; "
                    "please report this with the URDF"
                )
