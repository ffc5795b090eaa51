"""URDF import: FK against an independent URDF FK (ElementTree + scipy), and hostile files."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from shipped import ROOT, robot
from typer.testing import CliRunner

import ccmc
from ccmc import urdf
from ccmc.cli.main import app
from ccmc.errors import CcmcError, SpecError

PLRCM_URDF = ROOT / "robots" / "urdf" / "plrcm.urdf"
PLRCM_FRAMES = {"tool": "instrument", "camera": "camera", "gaze": "gaze"}

# A robot that exercises every conversion rule: a fixed joint above the base, rpy on every
# origin, +z, -y, -x, -z and two general axes, a continuous joint, a name with a space,
# fixed joints in the middle and on branches, a moving and a planar joint off the chain.
ZOO = """<?xml version="1.0"?>
<robot name="zoo">
  <link name="world"/> <link name="base_link"/> <link name="l1"/> <link name="l2"/> <link name="l3"/>
  <link name="l4"/> <link name="l5"/> <link name="l6"/> <link name="l7"/> <link name="tool"/>
  <link name="camera"/> <link name="sensor"/> <link name="sensor_tip"/> <link name="finger"/> <link name="cart"/>
  <joint name="mount" type="fixed">
    <parent link="world"/> <child link="base_link"/> <origin xyz="0.1 0.2 0.3" rpy="0.1 -0.2 0.3"/>
  </joint>
  <joint name="j1" type="revolute">
    <parent link="base_link"/> <child link="l1"/> <origin xyz="0 0 0.25" rpy="0 0 0.4"/>
    <axis xyz="0 0 1"/> <limit lower="-2" upper="2" effort="1" velocity="1"/>
  </joint>
  <joint name="j2" type="revolute">
    <parent link="l1"/> <child link="l2"/> <origin xyz="0.05 0 0" rpy="1.5707963 0 0"/>
    <axis xyz="0 -1 0"/> <limit lower="-1" upper="1.5" effort="1" velocity="1"/>
  </joint>
  <joint name="joint 3" type="prismatic">
    <parent link="l2"/> <child link="l3"/> <origin xyz=".3 .01 -.02" rpy="0.2 0.3 -0.1"/>
    <axis xyz="1 1 0"/> <limit lower="-0.05" upper="0.1" effort="1" velocity="1"/>
  </joint>
  <joint name="elbow_offset" type="fixed">
    <parent link="l3"/> <child link="l4"/> <origin xyz="0 0.1 0" rpy="0.3 0 0"/>
  </joint>
  <joint name="j4" type="continuous">
    <parent link="l4"/> <child link="l5"/> <origin xyz="0.01 0 0.02" rpy="0.1 0.2 0.3"/>
    <axis xyz="0.3 -0.4 0.866"/>
  </joint>
  <joint name="j5" type="revolute">
    <parent link="l5"/> <child link="l6"/> <origin xyz="0 0 0.1"/>
    <axis xyz="-1 0 0"/> <limit lower="0.2" upper="1.0" effort="1" velocity="1"/>
  </joint>
  <joint name="j6" type="prismatic">
    <parent link="l6"/> <child link="l7"/> <origin xyz="0.01 0.02 0.03" rpy="-0.4 0.5 2.0"/>
    <axis xyz="0 0 -1"/> <limit lower="-0.02" upper="0.03" effort="1" velocity="1"/>
  </joint>
  <joint name="tool_joint" type="fixed">
    <parent link="l7"/> <child link="tool"/> <origin xyz="0 0 0.05" rpy="0 3.14159 0"/>
  </joint>
  <joint name="cam_joint" type="fixed">
    <parent link="l5"/> <child link="camera"/> <origin xyz="0.02 0 0" rpy="0 0 1.0"/>
  </joint>
  <joint name="sensor_joint" type="fixed">
    <parent link="l3"/> <child link="sensor"/> <origin xyz="0 0 0.01" rpy="0.5 0 0"/>
  </joint>
  <joint name="sensor_tip_joint" type="fixed">
    <parent link="sensor"/> <child link="sensor_tip"/> <origin xyz="0.003 0 0" rpy="0 0 -0.5"/>
  </joint>
  <joint name="gripper" type="revolute">
    <parent link="tool"/> <child link="finger"/> <axis xyz="0 1 0"/> <limit lower="0" upper="1"/>
  </joint>
  <joint name="slider" type="planar">
    <parent link="world"/> <child link="cart"/>
  </joint>
  <transmission name="t"><joint name="j1"/></transmission>
</robot>
"""
ZOO_FRAMES = {"camera": "camera", "sensor": "sensor_tip", "mid": "l3", "start": "base_link"}


# -- an FK of the URDF that shares no code with ccmc ----------------------------------------------


def urdf_fk(text: str, base: str, link: str, q: dict[str, float]) -> np.ndarray:
    """Pose of ``link`` in ``base`` (mm) with URDF joint values ``q`` (rad; prismatic mm)."""
    root = ET.fromstring(text)
    by_child = {j.find("child").get("link"): j for j in root.findall("joint")}  # type: ignore[union-attr]
    joints = []
    while link != base:
        j = by_child[link]
        joints.append(j)
        link = j.find("parent").get("link")  # type: ignore[union-attr,assignment]
    T = np.eye(4)
    for j in reversed(joints):
        origin = j.find("origin")
        xyz = [float(v) for v in (origin.get("xyz", "0 0 0") if origin is not None else "0 0 0").split()]
        rpy = [float(v) for v in (origin.get("rpy", "0 0 0") if origin is not None else "0 0 0").split()]
        A = np.eye(4)
        A[:3, :3] = Rotation.from_euler("xyz", rpy).as_matrix()  # extrinsic x, y, z: Rz Ry Rx
        A[:3, 3] = np.array(xyz) * 1000.0
        kind = j.get("type")
        if kind != "fixed":
            axis_el = j.find("axis")
            axis = np.array([float(v) for v in (axis_el.get("xyz") if axis_el is not None else "1 0 0").split()])
            axis /= np.linalg.norm(axis)
            M = np.eye(4)
            if kind == "prismatic":
                M[:3, 3] = axis * q[j.get("name")]  # type: ignore[index]
            else:
                M[:3, :3] = Rotation.from_rotvec(axis * q[j.get("name")]).as_matrix()  # type: ignore[index]
            A = A @ M
        T = T @ A
    return T


def assert_same_fk(text: str, base: str, imported: urdf.ImportedRobot, frames: dict[str, str], n: int = 25) -> None:
    robot = imported.robot
    rng = np.random.default_rng(7)
    for _ in range(n):
        q = rng.uniform(robot.lower, robot.upper)
        q_urdf = {imported.joint_names[name]: v for name, v in zip(robot.joint_names, q, strict=True)}
        for fname, link in frames.items():
            np.testing.assert_allclose(robot.fk(q, fname), urdf_fk(text, base, link, q_urdf), rtol=0, atol=1e-9)


def write(tmp_path: Path, text: str, name: str = "robot.urdf") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


# -- conversion ----------------------------------------------------------------------------------


def test_zoo_matches_independent_fk(tmp_path: Path) -> None:
    path = write(tmp_path, ZOO)
    out = tmp_path / "zoo.yaml"
    imported = urdf.import_urdf(path, "base_link", "tool", ZOO_FRAMES, out=out)
    assert out.read_text() == imported.text
    robot = ccmc.load_robot(out)
    assert robot.joint_names == ("j1", "j2", "joint_3", "j4", "j5", "j6")
    assert imported.joint_names["joint_3"] == "joint 3"
    assert set(robot.frames) == {"tool", *ZOO_FRAMES}
    assert list(robot.prismatic) == [False, False, True, False, False, True]
    np.testing.assert_allclose(robot.lower, [-2, -1, -50, -np.pi, 0.2, -20])
    np.testing.assert_allclose(robot.upper, [2, 1.5, 100, np.pi, 1.0, 30])
    assert robot.home[4] == 0.2  # 0 is outside [0.2, 1.0]: the nearest limit
    assert_same_fk(ZOO, "base_link", imported, {"tool": "tool", **ZOO_FRAMES})
    # the file as loaded from disk gives the same FK as the robot import_urdf returned
    q = robot.home
    np.testing.assert_array_equal(robot.fk(q, "tool"), imported.robot.fk(q, "tool"))


def test_default_base_is_the_root_and_includes_fixed_joints_above(tmp_path: Path) -> None:
    imported = urdf.import_urdf(write(tmp_path, ZOO), None, "tool", {"cam": "camera"})
    assert_same_fk(ZOO, "world", imported, {"tool": "tool", "cam": "camera"}, n=5)


def test_frames_before_the_first_joint_and_general_axes_in_text(tmp_path: Path) -> None:
    text = urdf.import_urdf(write(tmp_path, ZOO), "base_link", "tool", ZOO_FRAMES).text
    assert '"start":\n    after: base\n' in text
    assert "# align z with the joint axis" in text  # general axes of 'joint 3' and j4
    assert "# flip the joint axis" in text  # -y, -x and -z axes
    assert "continuous in the URDF" in text
    assert "{tx: 0.0}" not in text and "{rx: 0.0}" not in text  # zero transforms omitted


def test_continuous_limit_option(tmp_path: Path) -> None:
    imported = urdf.import_urdf(write(tmp_path, ZOO), "base_link", "tool", continuous_limit=10.0)
    assert imported.robot.upper[3] == 10.0 and imported.robot.lower[3] == -10.0
    with pytest.raises(SpecError, match="--continuous-limit"):
        urdf.import_urdf(write(tmp_path, ZOO), "base_link", "tool", continuous_limit=-1.0)


def test_shipped_plrcm_urdf_is_the_plrcm() -> None:
    imported = urdf.import_urdf(PLRCM_URDF, "base_link", "gaze", PLRCM_FRAMES, name="plrcm-urdf")
    shipped = ROOT / "robots" / "plrcm-urdf.yaml"
    assert shipped.read_text() == imported.text, "robots/plrcm-urdf.yaml is stale: re-run the import in README"
    assert_same_fk(PLRCM_URDF.read_text(), "base_link", imported, PLRCM_FRAMES)
    reference = robot("plrcm")
    converted = ccmc.load_robot(shipped)
    assert converted.joint_names == reference.joint_names
    rng = np.random.default_rng(3)
    for _ in range(20):
        q = rng.uniform(reference.lower, reference.upper)
        for f in PLRCM_FRAMES:
            np.testing.assert_allclose(converted.fk(q, f), reference.fk(q, f), rtol=0, atol=1e-9)
            np.testing.assert_allclose(converted.jacobian(q, f), reference.jacobian(q, f), rtol=0, atol=1e-9)


def test_joint_names_that_ccmc_cannot_use_are_renamed(tmp_path: Path) -> None:
    text = """<robot name="r"><link name="a"/><link name="b"/><link name="c"/><link name="d"/>
      <joint name="pi" type="continuous"><parent link="a"/><child link="b"/></joint>
      <joint name="2nd/joint" type="continuous"><parent link="b"/><child link="c"/></joint>
      <joint name="end" type="continuous"><parent link="c"/><child link="d"/></joint></robot>"""
    imported = urdf.import_urdf(write(tmp_path, text), "a", "d")
    assert imported.robot.joint_names == ("j_pi", "j_2nd_joint", "j_end")
    assert_same_fk(text, "a", imported, {"d": "d"}, n=5)


# -- hostile and malformed files -----------------------------------------------------------------

BILLION_LAUGHS = """<?xml version="1.0"?>
<!DOCTYPE lolz [
 <!ENTITY lol "lol">
 <!ENTITY lol2 "&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;">
 <!ENTITY lol3 "&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;">
 <!ENTITY lol9 "&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;">
]>
<robot name="&lol9;"><link name="a"/></robot>
"""

EXTERNAL = """<?xml version="1.0"?>
<!DOCTYPE robot [<!ENTITY secret SYSTEM "file:///etc/passwd">]>
<robot name="&secret;"><link name="a"/></robot>
"""


def two_links(joint: str, links: str = '<link name="a"/><link name="b"/>') -> str:
    return f'<?xml version="1.0"?>\n<robot name="r">\n{links}\n{joint}\n</robot>\n'


REVOLUTE = '<joint name="j" type="revolute"><parent link="a"/><child link="b"/><limit lower="-1" upper="1"/></joint>'


@pytest.mark.parametrize(
    ("text", "line", "message"),
    [
        (BILLION_LAUGHS, 2, "a DOCTYPE is not allowed in a URDF"),
        (EXTERNAL, 2, "a DOCTYPE is not allowed"),
        ('<robot name="&undefined;"/>', 1, "XML syntax error: undefined entity"),
        ('<robot name="r">\n<link name="a">\n</robot>', 3, "XML syntax error: mismatched tag"),
        ("<model/>", 1, "the root element is <model>, not <robot>"),
        ('<robot><xacro:macro name="m"/></robot>', 1, "xacro macros are not URDF"),
        (two_links(REVOLUTE.replace('"a"', '"nowhere"')), 4, "link 'nowhere' does not exist"),
        (two_links(REVOLUTE.replace('<parent link="a"/>', "")), 4, "joint 'j' has no <parent link"),
        (two_links(REVOLUTE.replace("revolute", "revolut")), 4, "did you mean 'revolute'"),
        (two_links(REVOLUTE.replace('"-1"', '"x"')), 4, 'lower="x" must be a number'),
        (two_links(REVOLUTE.replace('"-1"', '"2"')), 4, "lower (2) is above upper (1)"),
        (two_links(REVOLUTE.replace('<limit lower="-1" upper="1"/>', "")), 4, "a revolute joint needs <limit"),
        (two_links(REVOLUTE.replace("<limit", '<axis xyz="0 0 0"/><limit')), 4, "has a zero axis"),
        (two_links(REVOLUTE.replace("<limit", '<origin xyz="1 2"/><limit')), 4, 'xyz="1 2" must be 3 numbers'),
        (two_links(REVOLUTE.replace("<limit", '<origin rpy="nan 0 0"/><limit')), 4, "must be 3 numbers"),
        (
            two_links(REVOLUTE + REVOLUTE.replace('name="j"', 'name="k"')),
            4,
            "link 'b' is already the child of joint 'j'",
        ),
        (two_links(REVOLUTE + REVOLUTE), 4, "joint 'j' is declared twice"),
        (two_links(REVOLUTE, '<link name="a"/><link name="b"/><link name="a"/>'), 3, "link 'a' is declared twice"),
    ],
)
def test_bad_files_say_where(tmp_path: Path, text: str, line: int, message: str) -> None:
    path = write(tmp_path, text)
    with pytest.raises(SpecError) as info:
        urdf.import_urdf(path, "a", "b")
    assert message in str(info.value)
    assert any(i.file == str(path) and i.line == line for i in info.value.issues), str(info.value)
    assert isinstance(info.value, CcmcError)


def test_a_loop_of_joints_is_an_error(tmp_path: Path) -> None:
    text = two_links(
        '<joint name="up" type="fixed"><parent link="a"/><child link="b"/></joint>\n'
        '<joint name="down" type="fixed"><parent link="b"/><child link="a"/></joint>'
    )
    with pytest.raises(SpecError, match=r"the joints form a loop: (up -> down|down -> up)"):
        urdf.import_urdf(write(tmp_path, text), "a", "b")


@pytest.mark.parametrize("kind", ["floating", "planar"])
def test_unsupported_joint_on_the_chain(tmp_path: Path, kind: str) -> None:
    text = two_links(f'<joint name="free" type="{kind}"><parent link="a"/><child link="b"/></joint>')
    with pytest.raises(SpecError) as info:
        urdf.import_urdf(write(tmp_path, text), "a", "b")
    assert f"joint 'free' between 'a' and 'b' is {kind}; ccmc reads only fixed, revolute" in str(info.value)
    assert info.value.issues[0].line == 4


def test_unsupported_joint_off_the_chain_is_ignored(tmp_path: Path) -> None:
    imported = urdf.import_urdf(write(tmp_path, ZOO), "base_link", "tool")  # 'slider' is planar
    assert "slider" not in imported.robot.joint_names


def test_mimic_joint_on_the_chain(tmp_path: Path) -> None:
    text = two_links(REVOLUTE.replace("</joint>", '<mimic joint="other"/></joint>'))
    with pytest.raises(SpecError, match="joint 'j' mimics another joint"):
        urdf.import_urdf(write(tmp_path, text), "a", "b")


def test_no_path_from_base_to_tip(tmp_path: Path) -> None:
    path = write(tmp_path, ZOO)
    with pytest.raises(
        SpecError,
        match=r"no chain of joints leads from base link 'tool' down to tip link 'l3' "
        r"\(did you swap --base and --tip\?\)",
    ):
        urdf.import_urdf(path, "tool", "l3")
    with pytest.raises(SpecError, match="no chain of joints leads from base link 'camera' down to tip link 'tool'"):
        urdf.import_urdf(path, "camera", "tool")
    with pytest.raises(SpecError, match=r"--tip: link 'tol' does not exist \(did you mean 'tool'\?\)"):
        urdf.import_urdf(path, "base_link", "tol")
    with pytest.raises(SpecError, match="no revolute, continuous or prismatic joint between 'l3' and 'l4'"):
        urdf.import_urdf(path, "l3", "l4")


def test_frames_must_hang_off_the_chain_through_fixed_joints(tmp_path: Path) -> None:
    path = write(tmp_path, ZOO)
    with pytest.raises(
        SpecError, match="link 'finger' hangs off the chain base_link -> tool through revolute joint 'gripper'"
    ):
        urdf.import_urdf(path, "base_link", "tool", {"finger": "finger"})
    with pytest.raises(SpecError, match="link 'world' is not below base link 'base_link'"):
        urdf.import_urdf(path, "base_link", "tool", {"w": "world"})
    with pytest.raises(SpecError, match="frame name 'joints' must be"):
        urdf.import_urdf(path, "base_link", "tool", {"joints": "l3"})
    with pytest.raises(SpecError, match="frame name 'j1' is also a joint name"):
        urdf.import_urdf(path, "base_link", "tool", {"j1": "l3"})


def test_size_limit(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(urdf.reader, "MAX_URDF_BYTES", 100)
    with pytest.raises(SpecError, match="is larger than 100 bytes"):
        urdf.import_urdf(write(tmp_path, ZOO), "base_link", "tool")


def test_deep_nesting_is_refused(tmp_path: Path) -> None:
    text = "<robot>" + "<a>" * 100 + "</a>" * 100 + "</robot>"
    with pytest.raises(SpecError, match="nested deeper than 64"):
        urdf.import_urdf(write(tmp_path, text), "a", "b")


# -- CLI -----------------------------------------------------------------------------------------


def test_cli_writes_a_robot_file(tmp_path: Path) -> None:
    out = tmp_path / "zoo.yaml"
    args = [
        "import-urdf",
        str(write(tmp_path, ZOO)),
        "--base",
        "base_link",
        "--tip",
        "tool",
        "--frame",
        "cam=camera",
        "--out",
        str(out),
    ]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    assert f"wrote {out}: robot 'zoo', 6 joints" in result.output
    assert ccmc.load_robot(out).frames == ("tool", "cam")


def test_cli_prints_without_out(tmp_path: Path) -> None:
    result = CliRunner().invoke(app, ["import-urdf", str(write(tmp_path, ZOO)), "--tip", "tool"])
    assert result.exit_code == 0
    assert result.output.startswith("# Generated by `ccmc import-urdf` from robot.urdf (base link world")


@pytest.mark.parametrize(
    ("text", "args", "code", "message"),
    [
        (BILLION_LAUGHS, ["--base", "a", "--tip", "b"], 2, "DOCTYPE is not allowed"),
        (ZOO, ["--tip", "tool", "--frame", "cam"], 1, "--frame must be NAME=LINK"),
        (ZOO, ["--base", "tool", "--tip", "l3"], 2, "did you swap --base and --tip?"),
    ],
)
def test_cli_errors_exit_non_zero(tmp_path: Path, text: str, args: list[str], code: int, message: str) -> None:
    out = tmp_path / "never.yaml"
    result = CliRunner().invoke(app, ["import-urdf", str(write(tmp_path, text)), *args, "--out", str(out)])
    assert result.exit_code == code
    assert message in result.output
    assert not out.exists()
