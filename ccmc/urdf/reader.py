"""Reading a URDF into a :class:`UrdfModel`: every link and joint checked, the tree verified.

Only ``<link>`` and ``<joint>`` children of ``<robot>`` are read, and of a joint only its
``parent``, ``child``, ``origin``, ``axis``, ``limit`` and ``mimic`` (visual, inertial,
transmission, gazebo ... are parsed, counted and dropped). Every problem is a
:class:`SpecError` issue with the URDF's file:line:col; all of a file's problems are
reported together.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

from ccmc.errors import SpecError, SpecIssue
from ccmc.limits import MAX_URDF_BYTES
from ccmc.urdf.model import MOVABLE, URDF_JOINT_TYPES, UrdfJoint, UrdfModel
from ccmc.urdf.names import name_problem, shown, suggest, unknown
from ccmc.urdf.numbers import metres_to_mm, read_numbers
from ccmc.urdf.safe_xml import Schema, XmlElement, parse_xml, paused_gc, read_bytes

_JOINT_PARTS = ("parent", "child", "origin", "axis", "limit", "mimic")
_SCHEMA: Schema = {
    "": {"*": ("name",)},
    "robot": {"link": ("name",), "joint": ("name", "type"), "*": ()},
    "joint": {
        "parent": ("link",),
        "child": ("link",),
        "origin": ("xyz", "rpy"),
        "axis": ("xyz",),
        "limit": ("lower", "upper"),
        "mimic": (),
    },
}
_ZERO_AXIS = 1e-9

_Add = Callable[[XmlElement, str, str], None]
"""Records one problem at an element: (element, field, message)."""
_MAX_ISSUES = 50


class _Issues:
    """The problems of one file: the first 50 in full, then how many more (a message stays short)."""

    def __init__(self, file: str) -> None:
        self.file = file
        self.items: list[SpecIssue] = []
        self.more = 0
        self.first_more: tuple[int, int] = (0, 0)

    def add(self, el: XmlElement, fld: str, message: str) -> None:
        if len(self.items) < _MAX_ISSUES:
            self.items.append(SpecIssue(self.file, el.line, el.column, fld, message))
            return
        if not self.more:
            self.first_more = (el.line, el.column)
        self.more += 1

    def raise_if_any(self) -> None:
        if self.more:
            message = f"{self.more} more problems from here on are not shown; fix the ones above first"
            self.items.append(SpecIssue(self.file, *self.first_more, "", message))
        if self.items:
            raise SpecError(self.items)


def read_urdf(path: str | Path) -> UrdfModel:
    """Read and check a URDF file (a regular file of at most MAX_URDF_BYTES); SpecError with file:line:col."""
    file = str(path)
    return parse_urdf(read_bytes(path, MAX_URDF_BYTES, "URDF file"), file)


def parse_urdf(data: bytes | str, file: str = "<urdf>") -> UrdfModel:
    """Parse URDF text into a :class:`UrdfModel`: every link and joint checked, tree verified."""
    with paused_gc():
        return _parse_urdf(data, file)


def _parse_urdf(data: bytes | str, file: str) -> UrdfModel:
    if isinstance(data, str):
        try:
            data = data.encode("utf-8")
        except UnicodeEncodeError as exc:
            raise SpecError([SpecIssue(file, 0, 0, "", f"the text is not valid Unicode: {exc.reason}")]) from None
    if len(data) > MAX_URDF_BYTES:
        raise SpecError(
            [SpecIssue(file, 0, 0, "", f"the URDF is larger than {MAX_URDF_BYTES} bytes (ccmc.limits.MAX_URDF_BYTES)")]
        )
    root = parse_xml(data, file, _SCHEMA)
    issues = _Issues(file)
    add = issues.add

    if root.tag != "robot":
        hint = " (run xacro on it first)" if root.tag.startswith("xacro") else ""
        raise SpecError(
            [
                SpecIssue(
                    file,
                    root.line,
                    root.column,
                    "",
                    f"the root element is <{shown(root.tag)[1:-1]}>, not <robot>{hint}",
                )
            ]
        )
    robot_name = root.attrib.get("name")
    if robot_name is not None and (problem := name_problem(robot_name)) is not None:
        add(root, "robot.name", f"robot name {shown(robot_name)} {problem}")
    links: dict[str, tuple[int, int]] = {}
    joint_elements: list[XmlElement] = []
    for el in root.children:
        if el.tag == "link":
            _read_link(el, links, add)
        elif el.tag == "joint":
            joint_elements.append(el)
        elif el.tag.startswith("xacro:"):
            add(
                el,
                shown(el.tag)[1:-1],
                "xacro macros are not URDF; expand the file with `xacro in.urdf.xacro > out.urdf` first",
            )
    joints: dict[str, UrdfJoint] = {}
    parent_joint: dict[str, UrdfJoint] = {}
    for el in joint_elements:
        joint = _read_joint(el, links, add)
        if joint is None:
            continue
        if joint.name in joints:
            add(
                el,
                f"joint[{joint.name}]",
                f"joint {shown(joint.name)} is declared twice (first at line {joints[joint.name].line})",
            )
            continue
        joints[joint.name] = joint
        if joint.child in parent_joint:
            other = parent_joint[joint.child]
            add(
                el,
                f"joint[{joint.name}].child",
                f"link {shown(joint.child)} is already the child of joint {shown(other.name)} (line {other.line}); "
                "a URDF is a tree: every link has at most one parent joint",
            )
            continue
        parent_joint[joint.child] = joint
    issues.raise_if_any()
    default_name = Path(file).stem if robot_name is None else robot_name
    model = UrdfModel(file, default_name, links, joints, parent_joint)
    _check_no_loops(model)
    return model


def _read_link(el: XmlElement, links: dict[str, tuple[int, int]], add: _Add) -> None:
    name = el.attrib.get("name")
    if name is None:
        add(el, "link", 'a <link> needs a name attribute, e.g. <link name="base_link"/>')
        return
    problem = name_problem(name)
    if problem is not None:  # still declared: joints that name it are not reported as well
        add(el, "link", f"link name {shown(name)} {problem}")
    if name in links:
        add(el, f"link[{shown(name)[1:-1]}]", f"link {shown(name)} is declared twice (first at line {links[name][0]})")
    else:
        links[name] = (el.line, el.column)


def _parts(el: XmlElement, fld: str, add: _Add) -> dict[str, XmlElement] | None:
    """The joint's parent, child, origin, axis, limit and mimic elements; None if one is doubled."""
    found: dict[str, XmlElement] = {}
    ok = True
    for sub in el.children:
        if sub.tag in found:
            add(
                sub,
                f"{fld}.{sub.tag}",
                f"a joint has one <{sub.tag}>; this is the second (first at line {found[sub.tag].line})",
            )
            ok = False
        else:
            found[sub.tag] = sub
    return found if ok else None


def _read_joint(el: XmlElement, links: dict[str, tuple[int, int]], add: _Add) -> UrdfJoint | None:
    name = el.attrib.get("name")
    if name is None:
        add(el, "joint", 'a <joint> needs a name attribute, e.g. <joint name="j1" type="revolute">')
        return None
    problem = name_problem(name)
    if problem is not None:
        add(el, "joint", f"joint name {shown(name)} {problem}")
        return None
    fld = f"joint[{name}]"
    parts = _parts(el, fld, add)
    if parts is None:
        return None
    ok = True
    kind = el.attrib.get("type", "")
    if kind not in URDF_JOINT_TYPES:
        add(
            el,
            f"{fld}.type",
            f"joint type {shown(kind)} is not a URDF joint type{suggest(kind, URDF_JOINT_TYPES)}; "
            f"types: {', '.join(URDF_JOINT_TYPES)}",
        )
        ok = False
    ends: dict[str, str] = {}
    for end in ("parent", "child"):
        sub = parts.get(end)
        link = sub.attrib.get("link", "") if sub is not None else ""
        if sub is None or not link:
            add(sub or el, f"{fld}.{end}", f'joint {shown(name)} has no <{end} link="..."/>')
            ok = False
        elif link not in links:
            add(sub, f"{fld}.{end}", f'{unknown("link", link, links)}; declare it with <link name="..."/>')
            ok = False
        ends[end] = link
    if ok and ends["parent"] == ends["child"]:
        add(el, fld, f"joint {shown(name)} has link {shown(ends['child'])} as both parent and child")
        ok = False
    xyz_mm: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    origin = parts.get("origin")
    if origin is not None:
        xyz_text = origin.attrib.get("xyz", "0 0 0")
        xyz = read_numbers("xyz", xyz_text, 3, "0 0 0")
        rpy_read = read_numbers("rpy", origin.attrib.get("rpy", "0 0 0"), 3, "0 0 0")
        for problem_or_values, attr in ((xyz, "xyz"), (rpy_read, "rpy")):
            if isinstance(problem_or_values, str):
                add(origin, f"{fld}.origin.{attr}", problem_or_values)
                ok = False
        if not isinstance(xyz, str) and not isinstance(rpy_read, str):
            x, y, z = xyz_text.split()
            xyz_mm = (metres_to_mm(x), metres_to_mm(y), metres_to_mm(z))
            rpy = (rpy_read[0], rpy_read[1], rpy_read[2])
    axis: tuple[float, float, float] = (1.0, 0.0, 0.0)
    axis_el = parts.get("axis")
    if axis_el is not None and kind in MOVABLE:
        read = read_numbers("xyz", axis_el.attrib.get("xyz", "1 0 0"), 3, "1 0 0")
        if isinstance(read, str):
            add(axis_el, f"{fld}.axis.xyz", read)
            ok = False
        else:
            norm = math.hypot(*read)
            if norm < _ZERO_AXIS:
                add(
                    axis_el,
                    f"{fld}.axis",
                    f"joint {shown(name)} has a zero axis (length below {_ZERO_AXIS:g}); "
                    'give a direction such as "0 0 1"',
                )
                ok = False
            else:
                axis = (read[0] / norm, read[1] / norm, read[2] / norm)
    lower = upper = 0.0
    limit = parts.get("limit")
    if kind in ("revolute", "prismatic"):
        if limit is None:
            add(
                el, f"{fld}.limit", f'a {kind} joint needs <limit lower="..." upper="..." effort="..." velocity="..."/>'
            )
            ok = False
        else:
            values = []
            for attr in ("lower", "upper"):
                read = read_numbers(attr, limit.attrib.get(attr, "0"), 1, "-1.57")
                if isinstance(read, str):
                    add(limit, f"{fld}.limit.{attr}", read)
                    ok = False
                    values.append(0.0)
                else:
                    text = limit.attrib.get(attr, "0")
                    values.append(metres_to_mm(text.strip()) if kind == "prismatic" else read[0])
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
        mimic="mimic" in parts,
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
            shown_names = [shown(n)[1:-1] for n in names[:20]] + (["..."] if len(names) > 20 else [])
            raise SpecError(
                [
                    model.issue(
                        first,
                        f"joint[{first.name}]",
                        "the joints form a loop: "
                        + " -> ".join(shown_names)
                        + f" -> {shown_names[0]}; a URDF is a tree, remove one of them",
                    )
                ]
            )
        for k in walk:
            state[k] = 2
