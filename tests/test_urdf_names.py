"""Property: any link, joint or robot name either imports into a file that reads back as exactly
the robot built, or is refused with a message that says why.

hypothesis draws names from all of Unicode (control characters, line and paragraph
separators, format characters, surrogates, quotes, YAML and XML syntax, long texts) for the
robot, every link and every joint of a 3-joint chain with a frame on a side branch; a name is
written into the XML as expat would read it back (``&#10;`` for a newline, ``&amp;`` ...) or
raw where XML cannot hold it. The expected outcome is computed independently of the importer:
refused when a name cannot be XML, breaks the name rules, or two names clash.
"""

from __future__ import annotations

import tempfile
import unicodedata
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_urdf import urdf_fk

import ccmc
from ccmc import urdf
from ccmc.errors import SpecError
from ccmc.limits import MAX_URDF_VALUE_CHARS
from ccmc.spec.loader import load_source, validate
from ccmc.spec.robot import RobotSpec

_HOSTILE = [
    "\n",
    "\r",
    "\t",
    "\x00",
    "\x1b",
    "\x7f",
    "\x85",
    "\u2028",
    "\u2029",
    "\u202e",
    "\u200b",
    "\ufeff",
    "\ufffe",
    "\ud800",
    "\U000e0001",
    "\U0010ffff",
    "\ue000",
    "\u00a0",
    "\u3000",
    '"',
    "'",
    "\\",
    "#",
    ": ",
    "{",
    "}",
    "[",
    "]",
    "&",
    "<",
    ">",
    "*",
    "!",
    "%",
    "|",
    "-",
    "---",
    "...",
    "lock: {j: 0}",
    "\\n",
    "\\x0a",
    "\U0001f600",
    "\u00e4",
    " ",
]
names = st.one_of(
    st.text(st.characters(), max_size=20),
    st.lists(st.sampled_from(_HOSTILE) | st.text(max_size=3), max_size=8).map("".join),
    st.integers(MAX_URDF_VALUE_CHARS - 2, MAX_URDF_VALUE_CHARS + 2).map(lambda n: "n" * n),
    st.sampled_from(["base_link", "joint 3", "pi", "end", "joints", "1e5", "j_pi"]),
)
_REFUSED = {"Cc", "Cf", "Cs", "Co", "Cn", "Zl", "Zp"}
printable_names = st.one_of(
    st.text(st.characters(blacklist_categories=tuple(_REFUSED)), min_size=1, max_size=30),
    st.lists(
        st.sampled_from([h for h in _HOSTILE if h.isprintable() or h in ("\u00a0", "\u3000")]), min_size=1, max_size=6
    ).map("".join),
)
"""Names the rules accept: printable, YAML- and XML-significant characters, any script."""


def xml_char_ok(c: str) -> bool:
    o = ord(c)
    return c in "\t\n\r" or 0x20 <= o <= 0xD7FF or 0xE000 <= o <= 0xFFFD or 0x10000 <= o <= 0x10FFFF


def attr(text: str) -> str:
    """``text`` as an XML attribute value that expat reads back as ``text`` (when XML can hold it)."""
    escapes = {"&": "&amp;", "<": "&lt;", '"': "&quot;", "\t": "&#9;", "\n": "&#10;", "\r": "&#13;"}
    return "".join(escapes.get(c, c) for c in text)


def name_ok(name: str) -> bool:
    return 0 < len(name) <= MAX_URDF_VALUE_CHARS and not any(unicodedata.category(c) in _REFUSED for c in name)


def build(robot: str, links: list[str], joints: list[str]) -> str:
    """base -> l1 -> l2 -> tip (revolute, prismatic, continuous), and a fixed side link off l2."""
    base, l1, l2, tip, side = links
    j1, j2, j3, j4 = joints
    return f"""<?xml version="1.0"?>
<robot name="{attr(robot)}">
  <link name="{attr(base)}"/><link name="{attr(l1)}"/><link name="{attr(l2)}"/>
  <link name="{attr(tip)}"/><link name="{attr(side)}"/>
  <joint name="{attr(j1)}" type="revolute"><parent link="{attr(base)}"/><child link="{attr(l1)}"/>
    <origin xyz="0.1 0 0.2" rpy="0 0.3 0"/><axis xyz="0 1 1"/><limit lower="-1" upper="1"/></joint>
  <joint name="{attr(j2)}" type="prismatic"><parent link="{attr(l1)}"/><child link="{attr(l2)}"/>
    <axis xyz="0 0 -1"/><limit lower="-0.1" upper="0.2"/></joint>
  <joint name="{attr(j3)}" type="continuous"><parent link="{attr(l2)}"/><child link="{attr(tip)}"/>
    <origin xyz="0 0.05 0"/></joint>
  <joint name="{attr(j4)}" type="fixed"><parent link="{attr(l2)}"/><child link="{attr(side)}"/>
    <origin xyz="0.01 0.02 0.03" rpy="0.1 0.2 0.3"/></joint>
</robot>
"""


@pytest.mark.slow
@settings(max_examples=150, deadline=None, suppress_health_check=list(HealthCheck), database=None)
@given(
    robot=printable_names,
    links=st.lists(printable_names, min_size=5, max_size=5),
    joints=st.lists(printable_names, min_size=4, max_size=4),
    option_name=st.none() | printable_names,
    spoil=st.none() | st.tuples(st.integers(0, 10), names),
)
def test_names_round_trip_or_are_refused_with_a_reason(
    robot: str, links: list[str], joints: list[str], option_name: str | None, spoil: tuple[int, str] | None
) -> None:
    if spoil is not None:  # one name (of the robot, a link, a joint or --name) from all of Unicode
        where, bad = spoil
        if where == 0:
            robot = bad
        elif where <= 5:
            links[where - 1] = bad
        elif where <= 9:
            joints[where - 6] = bad
        else:
            option_name = bad
    everything = [robot, *links, *joints] + ([option_name] if option_name is not None else [])
    file_names = [robot, *links, *joints]
    xml_ok = all(xml_char_ok(c) for n in file_names for c in n)
    unique = len(set(links)) == 5 and len(set(joints)) == 4
    expect_ok = xml_ok and unique and all(name_ok(n) for n in everything)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "r.urdf"
        path.write_bytes(build(robot, links, joints).encode("utf-8", "surrogatepass"))
        out = Path(tmp) / "r.yaml"
        try:
            imported = urdf.import_urdf(path, links[0], links[3], {"side": links[4]}, name=option_name, out=out)
        except SpecError as exc:
            assert not expect_ok, f"refused names that are fine: {exc}"
            assert not out.exists()
            text = str(exc)
            reasons = (
                "XML syntax error",
                "names must be printable text",
                "is empty",
                "characters long",
                "is declared twice",
                "is already the child of",
                "the joints form a loop",
                "has link",  # as both parent and child
                "frame name",  # links[4]'s frame named side is fine; a clash with a joint's ccmc name
            )
            assert any(r in text for r in reasons), text
            assert all(i.line >= 1 or i.field.startswith("--") for i in exc.issues), text
            return
        assert expect_ok, f"imported names the rules refuse: {everything!r}"
        check_round_trip(imported, out, path, robot if option_name is None else option_name, links, joints)


def check_round_trip(
    imported: urdf.ImportedRobot, out: Path, path: Path, robot_name: str, links: list[str], joints: list[str]
) -> None:
    spec = validate(RobotSpec, load_source(out))
    assert spec.name == robot_name
    assert spec.lock == {} and spec.constants == {} and spec.extend is None and spec.redundant is None
    assert spec.description == f"{robot_name} imported from r.urdf, chain {links[0]} -> {links[3]}"
    tip_frame = next(f for f, link in imported.frames.items() if link == links[3])
    assert set(spec.frames) == {tip_frame, "side"}
    assert spec.frames["side"].description == f"URDF link {links[4]}"
    assert spec.frames[tip_frame].description == f"URDF link {links[3]}"
    robot = ccmc.load_robot(out)
    assert [imported.joint_names[n] for n in robot.joint_names] == joints[:3]
    assert list(robot.prismatic) == [False, True, False]
    np.testing.assert_array_equal(robot.lower, [-1.0, -100.0, -np.pi])
    np.testing.assert_array_equal(robot.upper, [1.0, 200.0, np.pi])
    parsed = yaml.safe_load(out.read_text(encoding="utf-8"))
    assert set(parsed) == {"name", "description", "joints", "chain", "frames"}
    for line in out.read_text(encoding="utf-8").splitlines():  # one value or comment a line
        assert line.isprintable(), repr(line)
    text = path.read_bytes().decode("utf-8")
    rng = np.random.default_rng(0)
    for _ in range(3):
        q = rng.uniform(robot.lower, robot.upper)
        q_urdf = {imported.joint_names[n]: v for n, v in zip(robot.joint_names, q, strict=True)}
        for frame, link in ((tip_frame, links[3]), ("side", links[4])):
            np.testing.assert_allclose(robot.fk(q, frame), urdf_fk(text, links[0], link, q_urdf), rtol=0, atol=1e-9)


@settings(max_examples=100, deadline=None, suppress_health_check=list(HealthCheck), database=None)
@given(frame=names)
def test_frame_names_are_ccmc_names_or_refused_with_a_reason(frame: str) -> None:
    from test_urdf_hostile import PLRCM

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "plrcm.urdf"
        path.write_text(PLRCM)
        fine = (
            urdf.names.CCMC_NAME.fullmatch(frame) is not None
            and frame not in ("joints", "base", "end")
            and len(frame) <= MAX_URDF_VALUE_CHARS
            and frame not in ("d1", "d2", "d3", "theta4", "theta5", "d6", "theta7", "theta8")
        )
        try:
            imported = urdf.import_urdf(path, None, "gaze", {frame: "camera"}, out=Path(tmp) / "r.yaml")
        except SpecError as exc:
            assert not fine, str(exc)
            assert exc.issues[0].field == "--frame"
            assert any(r in str(exc) for r in ("must be letters, digits", "characters long", "is also a joint name")), (
                str(exc)
            )
            return
        assert fine, frame
        assert frame in ccmc.load_robot(Path(tmp) / "r.yaml").frames
        assert imported.frames[frame] == "camera"
