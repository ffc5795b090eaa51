"""URDF import on hostile input: injection, encodings, special files, sizes, numbers, output.

Each test is a class of input that broke the importer (a traceback, a hang, unbounded memory
or a robot file whose structure the input changed); each must now end in a located error or
in a robot file that reads back as exactly the robot built.
"""

from __future__ import annotations

import contextlib
import errno
import os
import subprocess
import sys
import threading
import time
import tracemalloc
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import yaml
from shipped import ROOT
from shipped import robot as shipped_robot
from typer.testing import CliRunner

import ccmc
from ccmc import urdf
from ccmc.cli.app import EXIT_IO
from ccmc.cli.main import app
from ccmc.errors import CcmcError, InputError, SpecError
from ccmc.limits import (
    MAX_JOINTS,
    MAX_URDF_ATTRIBUTES,
    MAX_URDF_BYTES,
    MAX_URDF_DEPTH,
    MAX_URDF_ELEMENTS,
    MAX_URDF_FRAMES,
    MAX_URDF_NUMBER,
    MAX_URDF_VALUE_CHARS,
)
from ccmc.spec.loader import load_source, validate
from ccmc.spec.robot import RobotSpec

PLRCM = (ROOT / "robots" / "urdf" / "plrcm.urdf").read_text()
FRAMES = {"tool": "instrument", "camera": "camera", "gaze": "gaze"}


def write(tmp_path: Path, text: str | bytes, name: str = "robot.urdf") -> Path:
    path = tmp_path / name
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text, encoding="utf-8")
    return path


def issue_lines(error: SpecError) -> list[tuple[int, int]]:
    return [(i.line, i.column) for i in error.issues]


def chain(n: int, kind: str = "revolute", extra: str = "") -> str:
    """A URDF chain l0 -> ln of n joints with origins and a general axis."""
    links = "".join(f'<link name="l{i}"/>' for i in range(n + 1))
    joints = "".join(
        f'<joint name="j{i}" type="{kind}"><parent link="l{i}"/><child link="l{i + 1}"/>'
        f'<origin xyz="0.1 0.02 0.3" rpy="0.1 0.2 0.3"/><axis xyz="0.3 0.4 0.5"/>'
        f'<limit lower="-1" upper="1"/></joint>'
        for i in range(n)
    )
    return f'<?xml version="1.0"?>\n<robot name="chain">{links}{joints}{extra}</robot>\n'


def traced_peak_mb(fn: Callable[[], object]) -> float:
    """Peak of the memory Python allocates (numpy's arrays included) while ``fn`` runs, in MB."""
    tracemalloc.start()
    try:
        with contextlib.suppress(CcmcError):
            fn()
        return tracemalloc.get_traced_memory()[1] / 1e6
    finally:
        tracemalloc.stop()


def child_peak_rss_mb(code: str) -> float:
    """Peak RSS (MB) of a fresh Python that runs ``code``: the process's whole memory, C included."""
    script = f"{code}\nimport resource\nprint(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)"
    run = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert run.returncode == 0, run.stderr
    return float(run.stdout.split()[-1])


# -- 10: names cannot change the structure of the robot file --------------------------------------

INJECTIONS = [
    "world&#10;lock: {d1: 0.0}&#10;#",
    "world&#13;lock: {d1: 0.0}",
    "a&#x85;lock: {d1: 0.0}",
    "a&#x2028;lock: {d1: 0.0}",
    "a&#x202E;b",
    "a&#x200B;b",
    "a&#9;b",
    "a&#xE000;b",
]


@pytest.mark.parametrize("name", INJECTIONS)
def test_a_link_name_with_a_line_break_or_invisible_character_is_refused(tmp_path: Path, name: str) -> None:
    path = write(tmp_path, PLRCM.replace('"base_link"', f'"{name}"'))
    out = tmp_path / "out.yaml"
    with pytest.raises(SpecError) as info:
        urdf.import_urdf(path, None, "gaze", out=out)
    first = info.value.issues[0]
    assert (first.line, first.file) == (10, str(path))
    assert "names must be printable text" in first.message and "(U+" in first.message
    assert "\n" not in str(first) and not out.exists()


def test_the_injection_of_the_finding_exits_2_and_writes_nothing(tmp_path: Path) -> None:
    path = write(tmp_path, PLRCM.replace('"base_link"', '"world&#10;lock: {d1: 0.0}&#10;#"'))
    out = tmp_path / "out.yaml"
    result = CliRunner().invoke(app, ["import-urdf", str(path), "--tip", "gaze", "--out", str(out)])
    assert result.exit_code == 2 and not out.exists()
    assert "link name 'world\\x0alock: {d1: 0.0}\\x0a#' contains a control character (U+000A)" in result.output


PRINTABLE_HOSTILE = [
    'x" : {lock: 1} #',
    "lock: {d1: 0.0}",
    "- {tx: d1}",
    "&amp;*alias !!python/object:os.system",
    "--- ... %YAML 1.1",
    "\\x0a\\n\\u2028 '\" `",
    "\U0001f600 \u00e4\u00df \u4e2d\u6587 \u05e9\u05dc\u05d5\u05dd",
    "a\u00a0b\u3000c",
    " leading and trailing ",
    "#",
    "x" * MAX_URDF_VALUE_CHARS,
]


def xml_attr(text: str) -> str:
    return text.replace("&", "&amp;").replace('"', "&quot;").replace("<", "&lt;")


@pytest.mark.parametrize("name", PRINTABLE_HOSTILE)
def test_printable_hostile_names_are_quoted_and_read_back_exactly(tmp_path: Path, name: str) -> None:
    text = (
        PLRCM.replace('"instrument"', f'"{xml_attr(name)}"')
        .replace('name="theta7"', f'name="{xml_attr(name)}"')
        .replace('robot name="plrcm"', f'robot name="{xml_attr(name)}"')
    )
    path = write(tmp_path, text, "plrcm.urdf")
    out = tmp_path / "out.yaml"
    frames = {"tool": name, "camera": "camera", "gaze": "gaze"}
    imported = urdf.import_urdf(path, "base_link", "gaze", frames, out=out)
    spec = validate(RobotSpec, load_source(out))
    assert spec.name == name
    assert spec.frames["tool"].description == f"URDF link {name}"
    assert spec.lock == {} and spec.constants == {} and spec.extend is None
    assert set(spec.frames) == {"tool", "camera", "gaze"}
    robot = ccmc.load_robot(out)
    assert robot.lock == {} and robot.n == 8
    assert imported.joint_names[robot.joint_names[6]] == name
    reference = shipped_robot("plrcm")
    q = reference.home + 0.1
    for f in FRAMES:
        np.testing.assert_allclose(robot.fk(q, f), reference.fk(q, f), rtol=0, atol=1e-9)


@pytest.mark.parametrize(
    ("name", "message"),
    [
        ("x\nlock: {d1: 0}", "contains a control character (U+000A)"),
        ("", "is empty"),
        ("x" * (MAX_URDF_VALUE_CHARS + 1), f"at most {MAX_URDF_VALUE_CHARS}"),
        ("a\u2029b", "a paragraph separator (U+2029)"),
        ("a\udcffb", "a surrogate (U+DCFF)"),
    ],
)
def test_name_option_is_checked(tmp_path: Path, name: str, message: str) -> None:
    with pytest.raises(SpecError) as info:
        urdf.import_urdf(write(tmp_path, PLRCM), None, "gaze", name=name)
    assert info.value.issues[0].field == "--name"
    assert message in info.value.issues[0].message


def test_a_file_name_that_cannot_be_a_robot_name_asks_for_name(tmp_path: Path) -> None:
    text = PLRCM.replace('robot name="plrcm"', "robot")
    path = write(tmp_path, text, "bad\nname.urdf")
    with pytest.raises(SpecError, match="has no name, and its file name 'bad\\\\x0aname' contains a control"):
        urdf.import_urdf(path, None, "gaze")
    imported = urdf.import_urdf(path, None, "gaze", name="ok")
    assert imported.robot.name == "ok"
    assert '# Generated by `ccmc import-urdf` from "bad\\x0aname.urdf" (base link' in imported.text


@pytest.mark.parametrize(
    ("frame", "message"),
    [
        ("a b", "must be letters, digits, _ and -"),
        ("x\nlock", "must be letters, digits, _ and -"),
        ("base", "not joints, base or end"),
        ("d1", "is also a joint name"),
        ("f" * (MAX_URDF_VALUE_CHARS + 1), "characters long"),
    ],
)
def test_frame_names_are_checked(tmp_path: Path, frame: str, message: str) -> None:
    with pytest.raises(SpecError) as info:
        urdf.import_urdf(write(tmp_path, PLRCM), None, "gaze", {frame: "camera"})
    assert info.value.issues[0].field == "--frame" and message in str(info.value)


def test_too_many_frames(tmp_path: Path) -> None:
    frames = {f"f{i}": "camera" for i in range(MAX_URDF_FRAMES)}
    with pytest.raises(SpecError, match=f"ccmc imports at most {MAX_URDF_FRAMES}"):
        urdf.import_urdf(write(tmp_path, PLRCM), None, "gaze", frames)


def test_arguments_of_the_wrong_type(tmp_path: Path) -> None:
    path = write(tmp_path, PLRCM)
    for kwargs, arg in [
        ({"path": 3}, "path"),
        ({"tip": None}, "tip"),
        ({"base": 1.5}, "base"),
        ({"frames": ["tool"]}, "frames"),
        ({"name": b"x"}, "name"),
        ({"out": 7}, "out"),
        ({"continuous_limit": "3"}, "continuous_limit"),
        ({"continuous_limit": True}, "continuous_limit"),
    ]:
        args = {"path": path, "base": None, "tip": "gaze", **kwargs}
        with pytest.raises(InputError, match=f"^{arg} must be"):
            urdf.import_urdf(**args)  # type: ignore[arg-type]
    with pytest.raises(SpecError, match="the link must be a name"):
        urdf.import_urdf(path, None, "gaze", {"tool": 3})  # type: ignore[dict-item]


@pytest.mark.parametrize(
    ("value", "message"),
    [
        (float("nan"), "got nan"),
        (float("inf"), "got inf"),
        (0.0, "positive"),
        (-1.0, "positive"),
        (MAX_URDF_NUMBER * 2, f"at most {MAX_URDF_NUMBER:g}"),
    ],
)
def test_continuous_limit_is_checked(tmp_path: Path, value: float, message: str) -> None:
    with pytest.raises(SpecError, match="--continuous-limit") as info:
        urdf.import_urdf(write(tmp_path, PLRCM), None, "gaze", continuous_limit=value)
    assert message in str(info.value)


def test_an_unknown_link_in_an_option_is_shown_bounded(tmp_path: Path) -> None:
    with pytest.raises(SpecError) as info:
        urdf.import_urdf(write(tmp_path, PLRCM), None, "x" * 1_000_000 + "\n")
    message = str(info.value)
    assert len(message) < 1000 and "(1000001 characters)" in message and "--tip" in message


# -- encodings, entities, DOCTYPE, XML shapes ------------------------------------------------------


@pytest.mark.parametrize(
    ("data", "message"),
    [
        (b'<?xml version="1.0" encoding="x-evil"?><robot/>', "encoding 'x-evil' is not supported"),
        (b'<?xml version="1.0" encoding="ISO-8859-1"?><robot/>', "encoding 'ISO-8859-1' is not supported"),
        (b'<?xml version="1.0" encoding="cp037"?><robot/>', "encoding 'cp037' is not supported"),
        (b'<?xml version="1.0" encoding="UTF-16"?><robot/>', "encoding 'UTF-16' is not supported"),
        ('<?xml version="1.0"?><robot name="r"/>'.encode("utf-16"), "the file is UTF-16; save it as UTF-8"),
        ('<?xml version="1.0"?><robot name="r"/>'.encode("utf-32"), "the file is UTF-32"),
        ('<robot name="g\xe4ze"/>'.encode("latin-1"), "XML syntax error: not well-formed"),
        (b"<robot>\x00</robot>", "XML syntax error"),
        (b"\xff\xfe\xfd", "the file is UTF-16"),
        (b"", "XML syntax error: no element found"),
        (b'<robot name="&#0;"/>', "reference to invalid character number"),
        (b'<robot name="&#xD800;"/>', "reference to invalid character number"),
        (b'<robot name="&undefined;"/>', "undefined entity"),
        (b'<!DOCTYPE r SYSTEM "file:///etc/passwd"><robot/>', "a DOCTYPE is not allowed"),
        (b'<!DOCTYPE r [<!ENTITY % p SYSTEM "file:///etc/passwd"> %p;]><robot/>', "a DOCTYPE is not allowed"),
        (b"<robot/><robot/>", "junk after document element"),
    ],
)
def test_encodings_entities_and_doctypes_are_located_errors(tmp_path: Path, data: bytes, message: str) -> None:
    path = write(tmp_path, data)
    with pytest.raises(SpecError) as info:
        urdf.import_urdf(path, None, "a")
    assert message in str(info.value)
    assert all(i.file == str(path) and i.line >= 1 and i.column >= 1 for i in info.value.issues)
    assert "root:" not in str(info.value)  # nothing of /etc/passwd


def test_a_utf8_bom_and_an_ascii_declaration_are_fine(tmp_path: Path) -> None:
    text = PLRCM.replace('<?xml version="1.0"?>', '<?xml version="1.0" encoding="us-ascii"?>')
    assert urdf.import_urdf(write(tmp_path, b"\xef\xbb\xbf" + text.encode()), None, "gaze").robot.n == 8


def test_deep_nesting_anywhere_is_refused_at_its_place(tmp_path: Path) -> None:
    deep = "<a>" * 10_000 + "</a>" * 10_000
    path = write(tmp_path, PLRCM.replace("<inertial>", deep + "<inertial>"))
    with pytest.raises(SpecError, match=f"nested deeper than {MAX_URDF_DEPTH} levels") as info:
        urdf.import_urdf(path, None, "gaze")
    assert info.value.issues[0].line == 11


def test_too_many_elements(tmp_path: Path) -> None:
    path = write(tmp_path, PLRCM.replace("</robot>", "<a/>" * MAX_URDF_ELEMENTS + "</robot>"))
    with pytest.raises(SpecError, match=f"more than {MAX_URDF_ELEMENTS} elements"):
        urdf.import_urdf(path, None, "gaze")


def test_an_element_with_too_many_attributes_is_refused_before_expat_builds_them(tmp_path: Path) -> None:
    attributes = " ".join(f"a{i}=''" for i in range(MAX_URDF_ATTRIBUTES + 1))
    path = write(tmp_path, PLRCM.replace("<inertial>", f"<inertial {attributes}>"))
    with pytest.raises(SpecError, match=f"more than {MAX_URDF_ATTRIBUTES} '='") as info:
        urdf.import_urdf(path, None, "gaze")
    assert info.value.issues[0].line == 11
    # at the limit, and spread over elements, attributes are fine
    spread = " ".join(f"a{i}=''" for i in range(MAX_URDF_ATTRIBUTES // 2))
    text = PLRCM.replace("<inertial>", f"<inertial {spread}>").replace("<visual>", f"<visual {spread}>")
    assert urdf.import_urdf(write(tmp_path, text), None, "gaze").robot.n == 8


def test_a_huge_attribute_value_is_refused_quickly(tmp_path: Path) -> None:
    for text in (
        PLRCM.replace('lower="-1.2"', 'lower="-' + "1" * 1_000_000 + '"'),  # the old number pattern was quadratic
        PLRCM.replace('"gaze"', '"' + "g" * 1_000_000 + '"'),
        PLRCM.replace('xyz="0 0 0.030"', 'xyz="' + "1 " * 500_000 + '"'),
    ):
        start = time.perf_counter()
        with pytest.raises(SpecError, match="characters long"):
            urdf.import_urdf(write(tmp_path, text), None, "gaze")
        assert time.perf_counter() - start < 5.0


def test_duplicate_parts_of_a_joint_are_refused(tmp_path: Path) -> None:
    for part in ('<origin xyz="1 0 0"/>', '<axis xyz="0 1 0"/>', '<limit lower="0" upper="0"/>', '<parent link="d"/>'):
        text = PLRCM.replace('<child link="stage_x"/>', '<child link="stage_x"/>' + part + part)
        with pytest.raises(SpecError, match="a joint has one <") as info:
            urdf.import_urdf(write(tmp_path, text), None, "gaze")
        assert info.value.issues[0].line == 35


# -- numbers -------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ('xyz="0 0 0.030"', 'xyz="nan 0 0"', "must be 3 numbers"),
        ('xyz="0 0 0.030"', 'xyz="inf 0 0"', "must be 3 numbers"),
        ('xyz="0 0 0.030"', 'xyz="1e400 0 0"', "larger than 1e+06 in magnitude"),
        ('xyz="0 0 0.030"', 'xyz="0x10 0 0"', "must be 3 numbers"),
        ('xyz="0 0 0.030"', 'xyz="1_0 0 0"', "must be 3 numbers"),
        ('xyz="0 0 0.030"', 'xyz="0 0 0 0"', "must be 3 numbers"),
        ('rpy="0 3.141592653589793 0"', 'rpy="0 1e7 0"', "larger than 1e+06"),
        ('lower="-1.2"', 'lower="-1e999"', "larger than 1e+06"),
        ('lower="-1.2"', 'lower="NaN"', "must be a number"),
        ('lower="-1.2"', 'lower=""', "must be a number"),
        ('lower="-1.2" upper="1.2"', 'lower="0" upper="-1e-320"', "lower (0) is above upper"),
        ('<axis xyz="1 0 0"/>', '<axis xyz="0 0 0"/>', "has a zero axis"),
        ('<axis xyz="1 0 0"/>', '<axis xyz="1e-10 0 0"/>', "has a zero axis"),
        ('<axis xyz="1 0 0"/>', '<axis xyz="1e-400 0 0"/>', "has a zero axis"),
        ('<axis xyz="1 0 0"/>', '<axis xyz="nan 0 0"/>', "must be 3 numbers"),
    ],
)
def test_bad_numbers_are_located_errors(tmp_path: Path, old: str, new: str, message: str) -> None:
    assert old in PLRCM
    with pytest.raises(SpecError) as info:
        urdf.import_urdf(write(tmp_path, PLRCM.replace(old, new, 1)), None, "gaze")
    assert message in str(info.value)
    assert all(i.line >= 1 for i in info.value.issues)


@pytest.mark.parametrize(
    ("old", "new"),
    [
        ('<axis xyz="1 0 0"/>', '<axis xyz="1e6 1e6 -1e6"/>'),  # huge: normalized without overflow
        ('<axis xyz="1 0 0"/>', '<axis xyz="3 4 0.1"/>'),  # non-unit
        ('<axis xyz="1 0 0"/>', '<axis xyz="1 1e-13 0"/>'),  # almost +x: +x
        ('<axis xyz="1 0 0"/>', '<axis xyz="1 1e-6 0"/>'),  # 1e-6 rad off +x: not +x (that was 1e-6 off the FK)
        ('<axis xyz="1 0 0"/>', '<axis xyz="-1e6 0.79 -0.59"/>'),  # within 1e-12 of -1 in x, not in angle
        ('<axis xyz="0 0 1"/>', '<axis xyz="1e-7 -1e-7 -1"/>'),  # near -z
        ('<axis xyz="0 0 1"/>', '<axis xyz="3e-7 0 1"/>'),  # near +z: theta by atan2, not acos
        ('<axis xyz="1 0 0"/>', '<axis xyz="-2 0 0"/>'),
        ('xyz="0 0 0.030"', 'xyz="1e6 -1e6 1e-300"'),
        ('xyz="0 0 0.030"', 'xyz="-0 +.5 5."'),
        ('rpy="0 3.141592653589793 0"', 'rpy="1e6 -1e6 999999.99"'),
        ('lower="-1.2" upper="1.2"', 'lower="-1e6" upper="1e6"'),
        ('lower="-1.2" upper="1.2"', 'lower="0.5" upper="0.5"'),
        ('lower="-0.1" upper="0.1"', 'lower="-1e6" upper="1e6"'),  # prismatic: 1e9 mm
    ],
)
def test_extreme_but_valid_numbers_import_with_the_urdf_fk(tmp_path: Path, old: str, new: str) -> None:
    from test_urdf import urdf_fk

    text = PLRCM.replace(old, new, 1)
    out = tmp_path / "r.yaml"
    imported = urdf.import_urdf(write(tmp_path, text), "base_link", "gaze", FRAMES, out=out)
    robot = ccmc.load_robot(out)
    rng = np.random.default_rng(5)
    for _ in range(5):
        q = rng.uniform(robot.lower, robot.upper)
        q_urdf = {imported.joint_names[n]: v for n, v in zip(robot.joint_names, q, strict=True)}
        for f, link in FRAMES.items():
            expected = urdf_fk(text, "base_link", link, q_urdf)
            np.testing.assert_allclose(robot.fk(q, f)[:3, :3], expected[:3, :3], rtol=0, atol=1e-9)
            scale = max(1.0, float(np.abs(expected[:3, 3]).max()), float(np.abs(robot.upper).max()))
            np.testing.assert_allclose(robot.fk(q, f)[:3, 3], expected[:3, 3], rtol=0, atol=1e-12 * scale)


# -- 8: sizes and special files ------------------------------------------------------------------


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda tmp: Path("/dev/zero"), "is not a regular file (a character device)"),
        (lambda tmp: Path("/dev/null"), "is not a regular file (a character device)"),
        (lambda tmp: tmp, "is a directory"),
        (lambda tmp: tmp / "missing.urdf", "file not found"),
        (lambda tmp: Path(str(tmp / "a") + "\x00b"), "cannot use"),
        (lambda tmp: tmp / ("x" * 5000), "cannot open the URDF file"),
    ],
)
def test_special_paths_are_refused(tmp_path: Path, make: object, message: str) -> None:
    path = make(tmp_path)  # type: ignore[operator]
    with pytest.raises(SpecError) as info:
        urdf.import_urdf(path, None, "a")
    assert message in str(info.value)


def test_a_fifo_does_not_block(tmp_path: Path) -> None:
    fifo = tmp_path / "pipe.urdf"
    os.mkfifo(fifo)
    outcome: list[BaseException | None] = []
    worker = threading.Thread(target=lambda: outcome.append(_error_of(fifo)), daemon=True)
    worker.start()
    worker.join(10)
    assert not worker.is_alive(), "reading a FIFO blocked"
    assert "is not a regular file (a FIFO)" in str(outcome[0])


def _error_of(path: Path) -> BaseException | None:
    try:
        urdf.import_urdf(path, None, "a")
    except CcmcError as exc:
        return exc
    return None


def test_symlinks_to_special_files_and_loops(tmp_path: Path) -> None:
    (tmp_path / "zero.urdf").symlink_to("/dev/zero")
    (tmp_path / "loop.urdf").symlink_to(tmp_path / "loop.urdf")
    with pytest.raises(SpecError, match="character device"):
        urdf.import_urdf(tmp_path / "zero.urdf", None, "a")
    with pytest.raises(SpecError, match="cannot open the URDF file: Too many levels of symbolic links"):
        urdf.import_urdf(tmp_path / "loop.urdf", None, "a")


def test_a_file_over_the_limit_is_refused_without_reading_it(tmp_path: Path) -> None:
    path = tmp_path / "sparse.urdf"
    with open(path, "wb") as f:
        f.truncate(64 * MAX_URDF_BYTES)  # a sparse 1 GiB: reading it whole would take the memory
    with pytest.raises(SpecError, match=f"larger than {MAX_URDF_BYTES} bytes"):
        urdf.import_urdf(path, None, "a")
    assert traced_peak_mb(lambda: urdf.import_urdf(path, None, "a")) < 10


@pytest.mark.slow
def test_dev_zero_on_the_command_line(tmp_path: Path) -> None:
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    for path, message in (("/dev/zero", "character device"), (str(fifo), "a FIFO")):
        run = subprocess.run(
            [sys.executable, "-m", "ccmc.cli.main", "import-urdf", path, "--tip", "a"],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert run.returncode == 2, run.stderr
        assert message in run.stderr and "Traceback" not in run.stderr
        assert len(run.stderr.splitlines()) == 1


@pytest.mark.slow
def test_a_chain_over_max_joints_is_refused_before_anything_is_built(tmp_path: Path) -> None:
    assert urdf.import_urdf(write(tmp_path, chain(MAX_JOINTS)), None, f"l{MAX_JOINTS}").robot.n == MAX_JOINTS
    path = write(tmp_path, chain(2000))
    start = time.perf_counter()
    with pytest.raises(SpecError, match=f"has 2000 joints \\(2000 movable\\); ccmc reads at most {MAX_JOINTS}") as info:
        urdf.import_urdf(path, None, "l2000")
    assert time.perf_counter() - start < 5.0
    assert traced_peak_mb(lambda: urdf.import_urdf(path, None, "l2000")) < 50  # it used 4.7 GB
    assert info.value.issues[0].field == "--tip" and info.value.issues[0].line == 2  # at <link name="l2000">
    # fixed joints count too: each is up to six elementary transforms in the chain
    fixed = chain(MAX_JOINTS + 1, kind="fixed").replace("</robot>", "")
    fixed += '<link name="t"/><joint name="m" type="continuous"><parent link="l257"/><child link="t"/></joint></robot>'
    with pytest.raises(SpecError, match="has 258 joints \\(1 movable\\)"):
        urdf.import_urdf(write(tmp_path, fixed), None, "t")


def test_a_frame_far_off_the_chain_is_refused(tmp_path: Path) -> None:
    branch = "".join(
        f'<link name="b{i + 1}"/><joint name="f{i}" type="fixed"><parent link="b{i}"/><child link="b{i + 1}"/>'
        '<origin xyz="0.1 0 0"/></joint>'
        for i in range(MAX_JOINTS)
    )
    text = chain(
        3, extra='<link name="b0"/><joint name="fb" type="fixed"><parent link="l3"/><child link="b0"/></joint>'
    )
    text = text.replace("</robot>", branch + "</robot>")
    with pytest.raises(SpecError, match=f"more than {MAX_JOINTS} joints off the chain"):
        urdf.import_urdf(write(tmp_path, text), None, "l3", {"far": f"b{MAX_JOINTS}"})
    imported = urdf.import_urdf(write(tmp_path, text), None, "l3", {"near": f"b{MAX_JOINTS - 1}"})
    assert "near" in imported.robot.frames


def test_frames_whose_offsets_would_make_a_huge_file_are_refused_quickly(tmp_path: Path) -> None:
    """Ten frames 256 fixed joints off the chain: 15 000 transforms took 20 s to read back."""
    links = '<link name="a"/><link name="b"/><link name="s0"/>'
    joints = '<joint name="j" type="revolute"><parent link="a"/><child link="b"/><limit lower="-1" upper="1"/></joint>'
    joints += '<joint name="f0" type="fixed"><parent link="b"/><child link="s0"/><origin xyz="1 1 1" rpy="1 1 1"/></joint>'
    for i in range(MAX_JOINTS - 1):
        links += f'<link name="s{i + 1}"/>'
        joints += (
            f'<joint name="f{i + 1}" type="fixed"><parent link="s{i}"/><child link="s{i + 1}"/>'
            '<origin xyz="1 1 1" rpy="1 1 1"/></joint>'
        )
    path = write(tmp_path, f'<robot name="r">{links}{joints}</robot>')
    frames = {f"f{i}": f"s{MAX_JOINTS - 1 - i}" for i in range(10)}
    start = time.perf_counter()
    with pytest.raises(SpecError, match=r"would hold \d+ elementary transforms") as info:
        urdf.import_urdf(path, None, "b", frames)
    assert time.perf_counter() - start < 5.0 and info.value.issues[0].field == "--frame"
    assert "frame" in urdf.import_urdf(path, None, "b", {"frame": f"s{MAX_JOINTS - 1}"}).robot.frames


def off_chain_urdf(size: int) -> bytes:
    """A URDF of about ``size`` bytes: a 2-joint chain and, hanging off it, as many joints as fit."""
    head = '<?xml version="1.0"?>\n<robot name="wide"><link name="a"/><link name="b"/><link name="c"/>'
    head += '<joint name="j1" type="revolute"><parent link="a"/><child link="b"/><limit lower="-1" upper="1"/></joint>'
    head += '<joint name="j2" type="prismatic"><parent link="b"/><child link="c"/><limit lower="-1" upper="1"/></joint>'
    parts = [head]
    total = len(head)
    i = 0
    pad = "x" * 2000
    # few elements (the element limit) but long comments: the bytes limit is reached
    while total < size - 4000 and i < MAX_URDF_ELEMENTS // 8:
        part = (
            f'<link name="o{i}"/><joint name="o{i}" type="revolute"><parent link="b"/><child link="o{i}"/>'
            f'<origin xyz="0.1 0.2 0.3" rpy="0.1 0.2 0.3"/><axis xyz="0 0 1"/><limit lower="-1" upper="1"/>'
            f"</joint><!-- {pad} -->\n"
        )
        parts.append(part)
        total += len(part)
        i += 1
    parts.append("<!-- " + "y" * max(0, size - total - 40) + " -->")
    parts.append("</robot>\n")
    return "".join(parts).encode()


@pytest.mark.slow
def test_a_urdf_of_the_largest_size_with_many_joints_off_the_chain(tmp_path: Path) -> None:
    data = off_chain_urdf(MAX_URDF_BYTES - 100)
    assert MAX_URDF_BYTES - 5000 < len(data) <= MAX_URDF_BYTES
    path = write(tmp_path, data)
    start = time.perf_counter()
    imported = urdf.import_urdf(path, None, "c")
    assert time.perf_counter() - start < 10.0
    assert imported.robot.n == 2
    code = f"from ccmc import urdf\nassert urdf.import_urdf({str(path)!r}, None, 'c').robot.n == 2"
    # beyond what importing ccmc alone costs (160 MB here, more on a machine with many cores)
    assert child_peak_rss_mb(code) - child_peak_rss_mb("from ccmc import urdf") < 300
    with pytest.raises(SpecError, match="larger than"):
        urdf.import_urdf(write(tmp_path, data + b" " * 200), None, "c")


# -- --out and standard output -------------------------------------------------------------------


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda tmp: "/dev/full", "is not a regular file"),
        (lambda tmp: "/dev/null", "is not a regular file"),
        (lambda tmp: str(tmp), "is a directory"),
        (lambda tmp: str(tmp / "missing" / "r.yaml"), "does not exist"),
        (lambda tmp: "", "give the name of the robot file"),
        (lambda tmp: str(tmp / "a\x00b"), "cannot use this path"),
        (lambda tmp: str(tmp / ("y" * 5000)), "cannot use this path: File name too long"),
        (lambda tmp: str(tmp / "robot.urdf" / "x.yaml"), "cannot use this path: Not a directory"),
    ],
)
def test_out_that_cannot_be_written(tmp_path: Path, make: object, message: str) -> None:
    out = make(tmp_path)  # type: ignore[operator]
    path = write(tmp_path, PLRCM)
    with pytest.raises(urdf.OutputError, match=r"^--out ") as info:
        urdf.import_urdf(path, None, "gaze", out=out)
    assert message in str(info.value)
    result = CliRunner().invoke(app, ["import-urdf", str(path), "--tip", "gaze", "--out", out])
    assert result.exit_code == EXIT_IO and "Traceback" not in result.output
    assert len(result.output.strip().splitlines()) == 1


def test_out_to_a_fifo_does_not_block(tmp_path: Path) -> None:
    fifo = tmp_path / "out.fifo"
    os.mkfifo(fifo)
    with pytest.raises(urdf.OutputError, match="is not a regular file"):
        urdf.import_urdf(write(tmp_path, PLRCM), None, "gaze", out=fifo)


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "robot.yaml"
    out.write_text("old\n")
    out.chmod(0o640)
    path = write(tmp_path, PLRCM)
    real_write = os.write
    calls = []

    def full_disk(fd: int, data: bytes) -> int:
        calls.append(fd)
        if len(calls) == 1:
            return real_write(fd, bytes(data)[:100])  # a partial write, then the disk is full
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "write", full_disk)
    with pytest.raises(urdf.OutputError, match="cannot write: No space left on device"):
        urdf.import_urdf(path, None, "gaze", out=out)
    monkeypatch.undo()
    assert out.read_text() == "old\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["robot.urdf", "robot.yaml"]
    imported = urdf.import_urdf(path, None, "gaze", out=out)
    assert out.read_text() == imported.text and (out.stat().st_mode & 0o777) == 0o640


def test_a_written_file_that_does_not_read_back_is_not_kept(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from ccmc.urdf import importer

    out = tmp_path / "robot.yaml"
    monkeypatch.setattr(importer, "_check_written", lambda p, d: (_ for _ in ()).throw(urdf.OutputError("--out: x")))
    with pytest.raises(urdf.OutputError):
        urdf.import_urdf(write(tmp_path, PLRCM), None, "gaze", out=out)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["robot.urdf"]


def test_out_through_a_symlink_replaces_its_target(tmp_path: Path) -> None:
    target = tmp_path / "real.yaml"
    target.write_text("old\n")
    link = tmp_path / "link.yaml"
    link.symlink_to(target)
    urdf.import_urdf(write(tmp_path, PLRCM), None, "gaze", out=link)
    assert link.is_symlink() and ccmc.load_robot(target).n == 8
    (tmp_path / "full.yaml").symlink_to("/dev/full")
    with pytest.raises(urdf.OutputError, match="is not a regular file"):
        urdf.import_urdf(write(tmp_path, PLRCM), None, "gaze", out=tmp_path / "full.yaml")


@pytest.mark.slow
def test_cli_standard_output_full_is_one_line(tmp_path: Path) -> None:
    path = write(tmp_path, PLRCM)
    with open("/dev/full", "w") as full:
        run = subprocess.run(
            [sys.executable, "-m", "ccmc.cli.main", "import-urdf", str(path), "--tip", "gaze"],
            stdout=full,
            stderr=subprocess.PIPE,
            text=True,
            timeout=60,
        )
    assert run.returncode == EXIT_IO
    assert "cannot write to standard output" in run.stderr and "Traceback" not in run.stderr


# -- the written file says exactly what was built ------------------------------------------------


def test_the_written_text_is_plain_yaml_of_the_draft(tmp_path: Path) -> None:
    text = PLRCM.replace('"camera"', '"cam: {x: 1}\u00a0#"')
    imported = urdf.import_urdf(write(tmp_path, text), None, "gaze", {"cam": "cam: {x: 1}\u00a0#"})
    data = yaml.safe_load(imported.text)
    assert set(data) == {"name", "description", "joints", "chain", "frames"}
    assert data["frames"]["cam"]["description"] == "URDF link cam: {x: 1}\u00a0#"
    assert "\\xa0" in imported.text  # a space other than U+0020 is escaped, so it shows
    for line in imported.text.splitlines():
        assert line.isprintable() or line == ""


@pytest.mark.slow
def test_the_attribute_count_scan_agrees_with_a_plain_count(monkeypatch: pytest.MonkeyPatch) -> None:
    import random

    from ccmc.urdf import safe_xml

    rng = random.Random(3)
    for _ in range(300):
        data = bytes(rng.choice(b"<=ab\n") for _ in range(rng.randint(0, 2000)))
        limit = rng.randint(0, 30)
        monkeypatch.setattr(safe_xml, "_CHUNK", rng.choice([1, 7, 64, 1 << 20]))  # gaps across chunks too
        expected = max(segment.count(b"=") for segment in data.split(b"<")) > limit
        try:
            safe_xml._check_attribute_counts(data, "x", limit)
            refused = False
        except SpecError as exc:
            refused = True
            assert exc.issues[0].line >= 1
        assert refused == expected
