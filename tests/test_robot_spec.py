"""Robot files: loading, validation errors with file:line:col, extend/lock, and Robot input errors."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from ccmc import CcmcError, InputError, Robot, SpecError, load_robot
from ccmc.spec.compose import HAS_LIBYAML
from ccmc.spec.quantity import parse_quantity

GOOD = """\
joints:
  a: {lower: -1, upper: 1}
  d: {lower: 0, upper: 50}
chain:
  - rz: a
  - tx: 10
  - tz: d
frames:
  tip: {after: d}
"""


def write(tmp_path: Path, text: str, name: str = "robot.yaml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def load_error(path: Path) -> list[str]:
    """The lines of the SpecError that loading ``path`` raises."""
    with pytest.raises(SpecError) as info:
        load_robot(path)
    assert isinstance(info.value, CcmcError)
    lines = str(info.value).splitlines()
    assert lines == [str(issue) for issue in info.value.issues]
    return lines


def test_a_good_small_robot_loads(tmp_path: Path) -> None:
    robot = load_robot(write(tmp_path, GOOD))
    assert robot.name == "robot"
    assert robot.joint_names == ("a", "d")
    assert robot.prismatic.tolist() == [False, True]
    assert robot.lower.tolist() == [-1.0, 0.0] and robot.upper.tolist() == [1.0, 50.0]
    assert robot.frames == ("tip",)
    assert robot.n_free == 2 and robot.redundant is False
    np.testing.assert_allclose(robot.fk([math.pi / 2, 5.0], "tip")[:3, 3], [0.0, 10.0, 5.0], atol=1e-12)


def test_shipped_robots_load(robots_dir: Path, plrcm: Robot) -> None:
    assert plrcm.joint_names == ("d1", "d2", "d3", "theta4", "theta5", "d6", "theta7", "theta8")
    assert plrcm.frames == ("tool", "camera", "gaze")
    assert plrcm.prismatic.tolist() == [True, True, True, False, False, True, False, False]
    assert plrcm.lower.tolist() == [-100, -100, -100, -1.2, -1.2, -100, -math.pi, -math.pi]
    assert plrcm.upper.tolist() == [100, 100, 100, 1.2, 1.2, 100, math.pi, math.pi]
    assert not plrcm.passive.any() and not plrcm.locked.any()
    for name in ("plrcm", "plrcm-distal", "plrcm-0deg"):
        assert load_robot(robots_dir / f"{name}.yaml").name == name


# -- each kind of bad file: its own message, at its own place ---------------------------------


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        pytest.param(
            GOOD.replace("- tx: 10", "- txx: 10"),
            "6:5: chain[1].txx: unknown transform 'txx' (did you mean 'tx'?); transforms: tx, ty, tz, rx, ry, rz",
            id="unknown-transform",
        ),
        pytest.param(
            GOOD.replace("- tx: 10", "- trans_x: 10"),
            "6:5: chain[1].trans_x: unknown transform 'trans_x' (did you mean 'tx'?); transforms: tx, ty, tz, rx, ry, rz",
            id="unknown-transform-spelled-out",
        ),
        pytest.param(
            GOOD.replace("- rz: a", "- rot: a"),
            "5:5: chain[0].rot: unknown transform 'rot'; transforms: tx, ty, tz, rx, ry, rz",
            id="unknown-transform-on-a-joint",
        ),
        pytest.param(
            GOOD.replace("  d: {lower: 0, upper: 50}", "  a: {lower: 0, upper: 50}"),
            "3:3: joints.a: duplicate key; each key may appear once",
            id="duplicate-joint-name",
        ),
        pytest.param(
            GOOD.replace("- tz: d", "- tz: d\n  - rx: a"),
            "8:5: chain[3].rx: joint 'a' is used twice in the chain; each joint moves one axis",
            id="joint-used-twice",
        ),
        pytest.param(
            GOOD.replace("{after: d}", "{after: dd}"),
            "9:9: frames.tip.after: 'dd' is not a position in the chain (did you mean 'd'?);"
            " use base, end or a joint name",
            id="frame-on-missing-position",
        ),
        pytest.param(
            GOOD.replace("d: {lower: 0, upper: 50}", "d: {lower: 120, upper: 100}"),
            "3:7: joints.d.lower: lower (120) is above upper (100)",
            id="lower-above-upper",
        ),
        pytest.param(
            GOOD.replace("lower: -1", "lower: -.inf"),
            "2:7: joints.a.lower: infinity (.inf) is refused; write a finite number",
            id="non-finite-yaml-inf",
        ),
        pytest.param(
            GOOD.replace("- tx: 10", "- tx: 1e999"),
            "6:5: chain[1].tx: this number is too large: numbers must be at most 1e+300 in magnitude",
            id="non-finite-1e999",
        ),
        pytest.param(
            GOOD.replace("- tx: 10", "- tx: .nan"),
            "6:5: chain[1].tx: not a number (.nan) is refused; write a finite number",
            id="non-finite-nan",
        ),
        pytest.param(
            GOOD.replace("upper: 50", "uper: 50"),
            "3:17: joints.d.uper: unknown key 'uper' (did you mean 'upper'?); valid keys: lower, upper, passive, home",
            id="unknown-key-in-joint",
        ),
        pytest.param(
            GOOD.replace("frames:", "frame:"),
            "8:1: frame: unknown key 'frame' (did you mean 'frames'?); valid keys: name, description, extend,"
            " constants, joints, chain, frames, geometry, lock, redundant",
            id="unknown-top-level-key",
        ),
        pytest.param(
            GOOD.replace("upper: 1}", "upper: 1"),
            # libyaml's words (PyYAML's own parser: "expected ',' or '}', but got ':'")
            f"3:4: YAML syntax error: {'did not find expected' if HAS_LIBYAML else 'expected'} ',' or '}}'"
            f"{'' if HAS_LIBYAML else ', but got :'} (while parsing a flow mapping at line 2, column 6)",
            id="yaml-syntax-error",
        ),
        pytest.param(
            GOOD.replace("- tx: 10", '- tx: !!python/object/apply:os.system ["touch pwned"]'),
            "6:5: chain[1].tx: unsupported YAML tag '!!python/object/apply:os.system';"
            " only plain mappings, lists, numbers, strings and booleans are allowed",
            id="unsafe-tag",
        ),
        pytest.param(
            GOOD.replace("- tx: 10", "- tx: !!binary aGVsbG8="),
            "6:5: chain[1].tx: unsupported YAML tag '!!binary';"
            " only plain mappings, lists, numbers, strings and booleans are allowed",
            id="binary-tag",
        ),
        pytest.param(
            GOOD.replace("- tx: 10", "- tx: 10 deg"),
            "6:5: chain[1].tx: unit 'deg' is not allowed for a length; use mm",
            id="angle-unit-on-a-length",
        ),
        pytest.param(
            GOOD.replace("- tx: 10", "- {tx: 10, ty: 2}"),
            "6:5: chain[1]: each transform has exactly one key (one of tx, ty, tz, rx, ry, rz), got tx, ty",
            id="two-keys-in-one-transform",
        ),
        pytest.param(
            GOOD.replace("- tx: 10", "- tx: tenn"),
            "6:5: chain[1].tx: 'tenn' is not a number, a constant or a joint",
            id="unknown-name-as-value",
        ),
        pytest.param(
            GOOD.replace("  d: {lower: 0, upper: 50}\n", "  d: {lower: 0, upper: 50}\n  e: {lower: 0, upper: 1}\n"),
            "4:3: joints.e: joint 'e' is not used in the chain; add e.g. {tz: e} (prismatic, limits in mm) or "
            "{rz: e} (revolute, limits in rad) or remove it",
            id="unused-joint",
        ),
        pytest.param(
            GOOD.replace("{after: d}", "{after: d, offset: [{tz: a}]}"),
            "9:29: frames.tip.offset[0].tz: joint 'a' cannot be used here; offsets are fixed transforms",
            id="joint-in-an-offset",
        ),
        pytest.param(
            GOOD + "lock: {b: 0.1}\n",
            "10:8: lock.b: joint 'b' does not exist; joints: a, d",
            id="lock-unknown-joint",
        ),
        pytest.param(
            GOOD.replace("upper: 50}", "upper: 50, home: 60}"),
            "3:28: joints.d.home: home (60) is outside [0, 50]",
            id="home-outside-limits",
        ),
        pytest.param(
            GOOD.replace("lower: -1", "lower: [1]"),
            "2:7: joints.a.lower: Input should be a valid number or a valid string (got [1])",
            id="wrong-type",
        ),
    ],
)
def test_bad_robot_file_gives_one_clear_error(tmp_path: Path, text: str, expected: str) -> None:
    path = write(tmp_path, text)
    assert load_error(path) == [f"{path}:{expected}"]


def test_the_readme_example_errors(robots_dir: Path, tmp_path: Path) -> None:
    text = (robots_dir / "plrcm.yaml").read_text()
    text = text.replace("d3: {lower: -100, upper: 100}", "d3: {lower: 120, upper: 100}")
    text = text.replace("  - rx: theta4", "  - rotz: theta4").replace(
        "camera: {after: theta8,", "camera: {after: theta9,"
    )
    path = write(tmp_path, text, "x.yaml")
    assert load_error(path) == [
        f"{path}:30:5: chain[3].rotz: unknown transform 'rotz' (did you mean 'rz'?); transforms: tx, ty, tz, rx, ry, rz",
        f"{path}:19:8: joints.d3.lower: lower (120) is above upper (100)",
        f"{path}:41:12: frames.camera.after: 'theta9' is not a position in the chain (did you mean 'theta8'?);"
        " use base, end or a joint name",
    ]


def test_missing_required_key(tmp_path: Path) -> None:
    path = write(tmp_path, GOOD.replace("{lower: -1, upper: 1}", "{lower: -1}"))
    assert load_error(path) == [f"{path}:2:3: joints.a.upper: required key is missing"]


def test_several_problems_are_reported_together(tmp_path: Path) -> None:
    text = GOOD.replace("- tx: 10", "- tq: 10").replace("{after: d}", "{after: x}")
    path = write(tmp_path, text)
    lines = load_error(path)
    assert [line.split(": ", 2)[1] for line in lines] == ["chain[1].tq", "frames.tip.after"]


def test_empty_and_non_mapping_files(tmp_path: Path) -> None:
    assert load_error(write(tmp_path, "")) == [f"{tmp_path / 'robot.yaml'}:1:1: the file is empty"]
    path = write(tmp_path, "- 1\n- 2\n", "list.yaml")
    assert load_error(path) == [f"{path}:1:1: the top level must be a mapping of keys to values"]
    missing = tmp_path / "nope.yaml"
    assert load_error(missing) == [f"{missing}: file not found"]


def test_a_chain_without_joints(tmp_path: Path) -> None:
    path = write(tmp_path, "chain: [{tx: 1}]\nframes: {tip: {after: end}}\n")
    assert load_error(path) == [
        f"{path}:1:1: joints: the robot has no joints; declare e.g. {{d1: {{lower: -100, upper: 100}}}}"
    ]


def test_alias_bombs_are_stopped(tmp_path: Path) -> None:
    lines = ["a: &a [x, x, x, x, x, x, x, x, x, x]"]
    for i in range(1, 8):
        lines.append(f"{chr(97 + i)}: &{chr(97 + i)} [{', '.join(['*' + chr(96 + i)] * 10)}]")
    path = write(tmp_path, "\n".join(lines) + "\n")
    (line,) = load_error(path)
    assert ": more than 20000 keys and values (ccmc.limits.MAX_SPEC_VALUES); aliases expand too far" in line


# -- extend and lock ----------------------------------------------------------------------------


def test_extend_of_a_missing_file(tmp_path: Path) -> None:
    path = write(tmp_path, "extend: base.yaml\nlock: {a: 0.1}\n", "child.yaml")
    assert load_error(path) == [f"{path}:1:1: extend: file 'base.yaml' not found (looked for {tmp_path / 'base.yaml'})"]


def test_extend_cycles(tmp_path: Path) -> None:
    one = write(tmp_path, "extend: two.yaml\n", "one.yaml")
    two = write(tmp_path, "extend: one.yaml\n", "two.yaml")
    assert load_error(one) == [
        f"{two}:1:1: extend: the files extend each other in a cycle: one.yaml -> two.yaml -> one.yaml"
    ]
    me = write(tmp_path, "extend: me.yaml\n", "me.yaml")
    assert load_error(me) == [f"{me}:1:1: extend: the files extend each other in a cycle: me.yaml -> me.yaml"]


def test_extend_merges_and_errors_point_into_the_right_file(tmp_path: Path) -> None:
    base = write(tmp_path, GOOD, "base.yaml")
    child = write(tmp_path, "extend: base.yaml\nname: child\nlock: {a: 0.01}\n", "child.yaml")
    robot = load_robot(child)
    assert robot.name == "child" and robot.lock == {"a": 0.01} and robot.n_free == 1
    # an error in the base file is reported in the base file
    base.write_text(GOOD.replace("- tx: 10", "- tx: ten"))
    assert load_error(child) == [f"{base}:6:5: chain[1].tx: 'ten' is not a number, a constant or a joint"]
    # a chain the child replaces is located in the child, even where the base has a value too
    base.write_text(GOOD)
    child.write_text("extend: base.yaml\nchain:\n  - rz: a\n  - rx: 10 mm\n  - tz: d\n")
    assert load_error(child) == [f"{child}:4:5: chain[1].rx: unit 'mm' is not allowed for an angle; use rad, deg"]


def test_extend_over_two_levels(tmp_path: Path) -> None:
    deeper = tmp_path / "sub" / "deeper"
    deeper.mkdir(parents=True)
    grand = write(deeper, GOOD.replace("upper: 50", "upper: -5"), "grand.yaml")
    write(tmp_path / "sub", "extend: deeper/grand.yaml\nname: parent\n", "parent.yaml")
    child = write(tmp_path, "extend: sub/parent.yaml\nname: child\n", "child.yaml")
    assert load_error(child) == [f"{grand}:3:7: joints.d.lower: lower (0) is above upper (-5)"]
    grand.write_text(GOOD)
    assert load_robot(child).name == "child"


def test_lock_band_must_not_be_negative(tmp_path: Path) -> None:
    path = write(tmp_path, GOOD + "lock: {a: -0.1}\n")
    assert load_error(path) == [f"{path}:10:8: lock.a: lock band must be >= 0, got -0.1"]


def test_passive_and_redundant_flags(tmp_path: Path) -> None:
    text = GOOD.replace("d: {lower: 0, upper: 50}", "d: {lower: 0, upper: 50, passive: true}")
    robot = load_robot(write(tmp_path, text + "redundant: true\n"))
    assert robot.passive.tolist() == [False, True] and robot.n_free == 1 and robot.redundant is True


# -- sizes, booleans and huge numbers -------------------------------------------------------------


def _robot_text(joints: int, frames: int = 1) -> str:
    lines = ["joints:"] + [f"  j{i}: {{lower: -1, upper: 1}}" for i in range(joints)]
    lines += ["chain:"] + [f"  - rz: j{i}" for i in range(joints)]
    lines += ["frames:"] + [f"  f{i}: {{after: end}}" for i in range(frames)]
    return "\n".join(lines) + "\n"


def test_too_many_joints_is_refused_before_the_chain_is_built(tmp_path: Path) -> None:
    """Regression: a 5 000-joint robot (200 KB) made numpy allocate 8.9 GiB for the chain."""
    import time
    import tracemalloc

    path = write(tmp_path, _robot_text(5000))
    tracemalloc.start()
    start = time.perf_counter()
    (line,) = load_error(path)
    seconds = time.perf_counter() - start
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert "(ccmc.limits.MAX_SPEC_VALUES" in line  # 5 000 joints are 30 000 keys and values
    assert seconds < 5 and peak < 200e6, (seconds, peak)  # generous: about 0.2 s and 30 MB
    path = write(tmp_path, _robot_text(300))
    assert load_error(path) == [
        f"{path}:258:3: joints.j256: the robot has 300 joints; at most 256 (ccmc.limits.MAX_JOINTS)"
    ]
    assert load_robot(write(tmp_path, _robot_text(256))).n == 256


def test_too_many_frames(tmp_path: Path) -> None:
    path = write(tmp_path, _robot_text(2, frames=65))
    assert load_error(path) == [
        f"{path}:72:3: frames.f64: the robot has 65 frames; at most 64 (ccmc.limits.MAX_FRAMES)"
    ]


def test_size_limits_of_a_spec_built_in_python() -> None:
    """build_robot checks the limits itself (a RobotSpec made in Python, not read from a file)."""
    from ccmc.robot_file import build_robot
    from ccmc.spec.robot import RobotSpec

    spec = RobotSpec(
        joints={f"j{i}": {"lower": -1, "upper": 1} for i in range(257)},  # type: ignore[misc]
        chain=[{"rz": f"j{i}"} for i in range(257)],
        frames={"tip": {"after": "end"}},  # type: ignore[dict-item]
    )
    with pytest.raises(SpecError, match=r"joints.j256: the robot has 257 joints; at most 256"):
        build_robot(spec)


ROBOT_SINK = """\
constants: {c: 2, angle: -31 deg}
joints:
  a: {lower: -1, upper: 1, home: 0.5}
  d: {lower: 0, upper: 50, home: 1}
chain:
  - rz: a
  - tx: 10
  - ry: 0.5 rad
  - tz: d
frames:
  tip: {after: d, offset: [{tz: 3}, {rx: 90 deg}]}
lock: {d: 0.001}
"""


def test_a_boolean_is_never_a_number_in_a_robot() -> None:
    """Regression: {lower: off, upper: yes} loaded as limits [0, 1] and 'rz: on' as a 1 rad turn.

    Every number (plain or with a unit) of a robot file using every numeric field is
    replaced by a YAML boolean in turn: each is an error at that value.
    """
    from ccmc.robot_file import build_robot
    from ccmc.spec.loader import format_path, parse_source, validate
    from ccmc.spec.robot import RobotSpec

    base = parse_source(ROBOT_SINK, "sink.yaml")
    build_robot(validate(RobotSpec, base), base)
    lines = ROBOT_SINK.splitlines()
    checked = 0
    for path, (line, column) in base.positions.items():
        value: object = base.data
        for part in path:
            value = value[part]  # type: ignore[index]
        is_number = isinstance(value, int | float) or (isinstance(value, str) and value[0] in "-0123456789")
        if not path or isinstance(value, bool) or not is_number:
            continue
        for word in ("on", "no"):
            text_line = lines[line - 1]
            start = text_line.index(":", column - 1) + 2
            end = start
            while end < len(text_line) and text_line[end] not in ",}":
                end += 1
            changed = [*lines[: line - 1], text_line[:start] + word + text_line[end:], *lines[line:]]
            source = parse_source("\n".join(changed) + "\n", "sink.yaml")
            with pytest.raises(SpecError) as info:
                build_robot(validate(RobotSpec, source), source)
            assert any(
                i.field == format_path(path) and "YAML reads true/false" in i.message for i in info.value.issues
            ), (
                path,
                [str(i) for i in info.value.issues],
            )
            checked += 1
    assert checked == 2 * 13


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        (
            "- tx: 10",
            "- tx: 1e308 mm",
            "chain[1].tx: '1e308 mm' is too large: numbers must be finite and at most 1e+300",
        ),
        ("- tx: 10", "- tx: 1.5e300", "chain[1].tx: this number is too large: numbers must be at most 1e+300"),
        ("- tx: 10", "- tx: 1e300/1e-300", "chain[1].tx: '1e300/1e-300' is too large"),
        ("- tx: 10", f"- tx: {10**400}", "chain[1].tx: a number of more than 400 characters"),
        ("{after: d}", "{after: d, offset: [{rx: 1e308 deg}]}", "'1e308 deg' is too large"),
        ("lower: -1,", "lower: -1e301,", "joints.a.lower: this number is too large"),
    ],
)
def test_huge_numbers_in_a_robot(tmp_path: Path, old: str, new: str, message: str) -> None:
    """Nothing overflows to inf inside the loader: numbers beyond 1e300 are a located error."""
    (line,) = load_error(write(tmp_path, GOOD.replace(old, new)))
    assert message in line, line


def test_huge_finite_limits_load(tmp_path: Path) -> None:
    """Finite joint limits up to 1e300 are accepted (huge limits behave as unbounded at run time)."""
    robot = load_robot(write(tmp_path, GOOD.replace("{lower: -1, upper: 1}", "{lower: -1e20, upper: 1e300}")))
    assert robot.lower[0] == -1e20 and robot.upper[0] == 1e300
    assert np.all(np.isfinite(robot.fk(robot.home, "tip")))


# -- numbers with units -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "kind", "value"),
    [
        ("-31 deg", "angle", -31 * math.pi / 180),
        ("pi/2", "angle", math.pi / 2),
        ("-pi", "angle", -math.pi),
        ("0.5 pi rad", "angle", math.pi / 2),
        ("2*pi", "angle", 2 * math.pi),
        ("-165.464 mm", "length", -165.464),
        ("1e3", "length", 1000.0),
        (12, "length", 12.0),
    ],
)
def test_quantities(text: str | int, kind: str, value: float) -> None:
    assert parse_quantity(text, kind) == pytest.approx(value, rel=1e-15)


@pytest.mark.parametrize(
    ("text", "kind", "message"),
    [
        ("pi mm", "length", "'pi mm': pi makes sense only for angles"),
        ("3 m", "length", "unit 'm' is not allowed for a length; use mm"),
        ("3 mm", "angle", "unit 'mm' is not allowed for an angle; use rad, deg"),
        ("1/0", "angle", "'1/0' divides by zero"),
        ("-inf", "angle", "'-inf' is not a finite number"),
        ("abc", "angle", "cannot read 'abc' as a number; write e.g. 12.5, '-31 deg', 'pi/2' or '-165.464 mm'"),
    ],
)
def test_bad_quantities(text: str, kind: str, message: str) -> None:
    with pytest.raises(ValueError) as info:
        parse_quantity(text, kind)
    assert str(info.value) == message


# -- Robot input errors -----------------------------------------------------------------------------

JOINTS = "d1, d2, d3, theta4, theta5, d6, theta7, theta8"


@pytest.mark.parametrize(
    ("q", "message"),
    [
        ([0.0] * 7, f"q must have 8 entries ({JOINTS}), got shape (7,)"),
        (np.zeros((1, 8)), f"q must have 8 entries ({JOINTS}), got shape (1, 8)"),
        ("abc", f"q must be 8 numbers ({JOINTS}), got 'abc' (text is not a number)"),
        ([0.0] * 7 + [math.nan], "q must be finite numbers; not finite: theta8"),
        ([math.inf] + [0.0] * 6 + [-math.inf], "q must be finite numbers; not finite: d1, theta8"),
    ],
)
def test_bad_q(plrcm: Robot, q: object, message: str) -> None:
    for call in (plrcm.fk, plrcm.jacobian, plrcm.fk_jacobian):
        with pytest.raises(InputError) as info:
            call(q, "gaze")
        assert str(info.value) == message
    assert issubclass(InputError, CcmcError)


def test_q_up_to_max_value_is_accepted_and_beyond_it_refused(plrcm: Robot) -> None:
    q = np.zeros(8)
    q[:3] = 1e9, 1e9, -1e-300
    assert plrcm.fk(q, "tool")[0, 3] == 1e9
    q[:3] = 1e308, 1e308, -1e-300  # a sum or q . q would overflow; the check names the joints
    with pytest.raises(InputError, match=r"^q must be within ±1e\+09 \(ccmc.limits\); too large: d1, d2$"):
        plrcm.fk(q, "tool")


def test_unknown_frame(plrcm: Robot) -> None:
    for call in (plrcm.fk, plrcm.jacobian, plrcm.fk_jacobian):
        with pytest.raises(InputError) as info:
            call(np.zeros(8), "gaez")
        assert str(info.value) == "frame 'gaez' does not exist (did you mean 'gaze'?); frames: tool, camera, gaze"
    with pytest.raises(InputError, match=r"^frame 'joints' does not exist; frames: tool, camera, gaze$"):
        plrcm.kinematics(np.zeros(8), ["joints"])


def test_joint_index_and_limits(plrcm: Robot) -> None:
    assert plrcm.joint_index("theta8") == 7
    with pytest.raises(InputError, match=r"^joint 'theta9' does not exist \(did you mean 'theta8'\?\); joints: d1,"):
        plrcm.joint_index("theta9")
    assert plrcm.within_limits(np.zeros(8))
    assert not plrcm.within_limits([0, 0, 0, 1.3, 0, 0, 0, 0])
