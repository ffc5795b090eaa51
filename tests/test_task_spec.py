"""Task files: every kind of error names file:line:col, the field, and how to fix it."""

from __future__ import annotations

from pathlib import Path

import pytest
from shipped import ROBOT_NAMES, TASKS, robot

import ccmc
from ccmc.compiler import compile_task

GOOD = """\
name: t
command: gaze
objectives:
  - frame: gaze
    weights: [H, H, H, L, L, H]
  - frame: joints
    weights: L
constraints:
  - kind: interval
    frame: gaze
    dofs: [x, y]
    bound: {relative: 0.001}
  - kind: joint-limits
"""


def errors(tmp_path: Path, text: str, robot: ccmc.Robot | None = None) -> list[str]:
    path = tmp_path / "task.yaml"
    path.write_text(text)
    with pytest.raises(ccmc.SpecError) as info:
        task = ccmc.load_task(path)
        if robot is not None:
            compile_task(robot, task)
    return [str(i).replace(str(path), "task.yaml") for i in info.value.issues]


def test_good_task_compiles(tmp_path: Path, plrcm: ccmc.Robot) -> None:
    path = tmp_path / "task.yaml"
    path.write_text(GOOD)
    compile_task(plrcm, ccmc.load_task(path))


@pytest.mark.parametrize(
    ("old", "new", "expected"),
    [
        (
            "    weights: L\n",
            "    weights: L\n    wieghts: 2\n",
            "task.yaml:8:5: objectives[1].wieghts: unknown key 'wieghts' (did you mean 'weights'?); "
            "valid keys: name, when, frame, target, weights, scale",
        ),
        (
            "kind: interval",
            "kind: intervall",
            "task.yaml:9:5: constraints[0].kind: unknown kind 'intervall' (did you mean 'interval'?); "
            "choose from interval, norm, polygon, linear, joint-limits",
        ),
        (
            "  - frame: joints\n",
            "  - frme: joints\n",
            "task.yaml:6:5: objectives[1].frme: unknown key 'frme' (did you mean 'frame'?); valid keys: name, when, frame, target, weights, scale",
        ),
        ("command: gaze\n", "", "task.yaml:1:1: command: required key is missing"),
        (
            "    bound: {relative: 0.001}\n",
            "    bound: {relative: -1}\n",
            "task.yaml:12:13: constraints[0].bound.relative: Input should be greater than or equal to 0",
        ),
        (
            "    bound: {relative: 0.001}\n",
            "    bound: 1\n    upper: 2\n",
            "task.yaml:9:5: constraints[0]: give either bound or lower/upper, not both",
        ),
        (
            "name: t\n",
            "name: t\nprotocol: {steps: 10, command: [1, 0]}\n",
            "task.yaml:2:23: protocol.command: command needs 6 numbers [x, y, z, rx, ry, rz], got 2",
        ),
        (
            "    weights: L\n",
            "    weights: {a: 1}\n",
            "task.yaml:7:5: objectives[1].weights: Input should be a valid list or a valid number",
        ),
        ("name: t\n", "name: t\n  bad: [\n", "task.yaml:2:6: YAML syntax error: mapping values are not allowed"),
        (
            "name: t\n",
            "name: !!python/object/apply:os.system ['true']\n",
            "task.yaml:1:1: name: unsupported YAML tag '!!python/object/apply:os.system'",
        ),
        ("name: t\n", "name: t\nname: u\n", "task.yaml:2:1: name: duplicate key"),
    ],
)
def test_file_errors(tmp_path: Path, old: str, new: str, expected: str) -> None:
    assert old in GOOD
    found = errors(tmp_path, GOOD.replace(old, new, 1))
    assert any(e.startswith(expected) for e in found), found
    assert len(found) == 1, found  # one error, not one per member of a union


@pytest.mark.parametrize(
    ("old", "new", "expected"),
    [
        (
            "command: gaze",
            "command: gaez",
            "task.yaml:2:1: command: frame 'gaez' does not exist on robot 'plrcm' (did you mean 'gaze'?); frames: tool, camera, gaze, joints",
        ),
        (
            "  - frame: gaze\n",
            "  - frame: gazee\n",
            "task.yaml:4:5: objectives[0].frame: frame 'gazee' does not exist on robot 'plrcm' (did you mean 'gaze'?)",
        ),
        ("[H, H, H, L, L, H]", "[H, H]", "task.yaml:5:5: objectives[0].weights: gaze has 6 DOF, got 2 weights"),
        (
            "[H, H, H, L, L, H]",
            "HHXLLH",
            "task.yaml:5:5: objectives[0].weights: weights 'HHXLLH': use letters H, M, L (e.g. 'HHHLLH') or numbers",
        ),
        (
            "[H, H, H, L, L, H]",
            "[H, H, H, L, L, -1]",
            "task.yaml:5:30: objectives[0].weights[5]: a weight is a number from 0 to 1e+06 (ccmc.limits.MAX_WEIGHT)",
        ),
        (
            "dofs: [x, y]",
            "dofs: [x, yy]",
            "task.yaml:11:5: constraints[0].dofs: unknown DOF 'yy' (did you mean 'y'?); choose from x, y, z, rx, ry, rz",
        ),
        (
            "dofs: [x, y]",
            "dofs: [x, rx]",
            "task.yaml:12:5: constraints[0].bound: relative bound over translation and rotation DOF: say of: translation, rotation or all",
        ),
        (
            "    frame: gaze\n    dofs",
            "    frame: joints\n    dofs",
            "task.yaml:11:5: constraints[0].dofs: unknown joint 'x'",
        ),
        (
            "    weights: L\n",
            "    weights: L\n    target: command\n",
            "task.yaml:8:5: objectives[1].target: target 'command' needs a Cartesian frame",
        ),
        (
            "  - kind: joint-limits\n",
            "  - kind: joint-limits\n    joints: [d3, d9]\n",
            "task.yaml:14:5: constraints[1].joints: unknown joint 'd9'; joints: d1, d2, d3, theta4, theta5, d6, theta7, theta8",
        ),
        (
            "kind: interval\n    frame: gaze\n    dofs: [x, y]",
            "kind: polygon\n    frame: gaze\n    dofs: [x, y, z]",
            "task.yaml:11:5: constraints[0].dofs: a polygon (eq. 4) approximates a 2-D norm: give exactly 2 DOF, got 3",
        ),
        (
            "  - kind: joint-limits\n",
            "  - kind: linear\n    frame: gaze\n    dofs: [x]\n    H: [[1, 2]]\n    h: [0]\n",
            "task.yaml:16:5: constraints[1].H: H has 2 columns but 1 DOF are selected",
        ),
        (
            "    bound: {relative: 0.001}\n",
            "    bound: 5 parsecs\n",
            "task.yaml:12:5: constraints[0].bound: unit 'parsecs' is not allowed for a length; use mm",
        ),
    ],
)
def test_errors_against_a_robot(tmp_path: Path, plrcm: ccmc.Robot, old: str, new: str, expected: str) -> None:
    assert old in GOOD
    found = errors(tmp_path, GOOD.replace(old, new, 1), plrcm)
    assert any(e.startswith(expected) for e in found), found


def test_all_errors_reported_at_once(tmp_path: Path, plrcm: ccmc.Robot) -> None:
    text = GOOD.replace("command: gaze", "command: gaez").replace("[H, H, H, L, L, H]", "[H]")
    found = errors(tmp_path, text, plrcm)
    assert len(found) == 2


def test_no_objective_is_an_error(tmp_path: Path, plrcm: ccmc.Robot) -> None:
    found = errors(tmp_path, "command: gaze\nconstraints:\n  - kind: joint-limits\n", plrcm)
    assert found == ["task.yaml:1:1: objectives: a task needs at least one objective, e.g. {frame: joints, weights: L}"]


def test_shipped_tasks_validate_against_every_pl_robot() -> None:
    """Every shipped task compiles on a shipped robot (``ccmc validate robots tasks``' rule), and
    one that compiles on the PLRCM compiles on each PLRCM variant too."""
    robots = [robot(name) for name in ROBOT_NAMES]
    for task_file in sorted(TASKS.glob("*.yaml")):
        task = ccmc.load_task(task_file)
        compiles = []
        for r in robots:
            try:
                compile_task(r, task)
                compiles.append(r.name)
            except ccmc.SpecError:
                pass
        assert compiles, f"{task_file.name} compiles on no shipped robot"
        if "plrcm" in compiles:
            assert {"plrcm-distal", "plrcm-0deg"} <= set(compiles), (task_file.name, compiles)


def test_no_objective_for_this_robot_is_an_error(tmp_path: Path) -> None:
    distal = robot("plrcm-distal")
    text = "command: gaze\nobjectives:\n  - frame: gaze\n    weights: H\n    when: redundant\n"
    found = errors(tmp_path, text, distal)
    assert found == [
        "task.yaml:2:1: objectives: no objective applies to robot 'plrcm-distal' (deficient: 5 free axes); "
        "give at least one objective `when: always` or `when: deficient`"
    ]


# -- numbers: booleans, ranges, huge values ------------------------------------------------------

KITCHEN_SINK = """\
command: gaze
objectives:
  - {frame: gaze, weights: [1, 0.5, 0.1, 1, 1, 1], scale: [0.5, 0.5, 0.5, 1, 1, 1], target: [1, 0, 0, 0, 0, 0]}
  - {frame: joints, weights: 0.1, scale: 2}
  - {kind: upright, frame: gaze, weights: 0.5, up: [0, 0, 1], angle: 0.1}
constraints:
  - {kind: interval, name: env, frame: tool, dofs: [x, y], bound: 2}
  - {kind: interval, frame: tool, dofs: [x, y], lower: [-1, -2], upper: [1, 2]}
  - {kind: interval, frame: gaze, dofs: [x, y], bound: {relative: 0.001}}
  - {kind: norm, name: beam, frame: gaze, dofs: [x, y], bound: 0.05}
  - {kind: polygon, frame: gaze, dofs: [x, y], bound: 0.05, sides: 8}
  - {kind: linear, frame: gaze, dofs: [x, y], H: [[1, 0], [0, 1]], h: [-1, -1]}
  - {kind: upright, frame: gaze, bound: 0.1, angle: 0, up: [0, 1, 1]}
  - {kind: rcm, frame: tool, port: [0, 0, 1], bound: 0.5, margin: 0.01, sides: 6, form: polygon}
  - {kind: keep-out, geometry: tip, region: {sphere: {center: [0, 0, -200], radius: 10}}, margin: 1, allowance: 0.1}
  - {kind: keep-in, geometry: shaft, region: {cylinder: {start: [0, 0, 0], end: [0, 0, -100], radius: 30}}, step: 1}
  - {kind: keep-out, geometry: tip, region: {box: {center: [0, 0, 5], size: [10, 10, 10], rotation: [{rz: 0.1}]}}}
  - {kind: keep-in, geometry: tip, region: {cone: {apex: [0, 0, -200], axis: [0, 0, 1], angle: 0.5, length: 300}}}
  - {kind: keep-out, geometry: tip, scene: patient, region: {half-space: {point: [0, 0, -300], normal: [0, 0, -1]}}}
  - {kind: keep-in, geometry: tip, region: {polytope: {planes: [{point: [0, 0, -500], normal: [0, 0, 1]}]}}}
  - {kind: keep-out, geometry: tip, region: {mesh: {file: organ.stl}}, faces: 4}
geometry:
  tip: {frame: camera, point: [0, 0, 0], radius: 1}
  shaft: {frame: tool, segment: [[0, 0, 0], [0, 0, 100]], radius: 5}
scene:
  patient: {pose: [{tz: -10}, {rx: 0.2}]}
protocol: {steps: 10, command: [1, 0, 0, 0, 0, 0]}
stages:
  - name: a
    steps: 5
    weights: {gaze: 2}
    bounds: {env: 3, beam: {relative: 0.5}}
    command: [0, 1, 0, 0, 0, 0]
    until: {residual: gaze, below: 0.001}
  - name: b
    goal: {position: [1, 2, 3], speed: 0.5}
    until: {distance: 0.01}
    constraints: [{kind: norm, frame: gaze, dofs: [x, y], bound: 1}]
"""


def _numeric_fields(model: type, seen: set[type] | None = None) -> set[str]:
    """Names of the fields of ``model`` and the models below it whose type admits a number."""
    import typing

    from pydantic import BaseModel

    seen = seen if seen is not None else set()
    if model in seen:
        return set()
    seen.add(model)
    out: set[str] = set()

    def walk(tp: object, name: str) -> None:
        if tp in (int, float):
            out.add(name)
        elif isinstance(tp, type) and issubclass(tp, BaseModel):
            out.update(_numeric_fields(tp, seen))
        for arg in typing.get_args(tp):
            walk(arg, name)

    for name, info in model.model_fields.items():  # type: ignore[attr-defined]
        walk(info.annotation, name)
    return out


def _numeric_leaves(data: object, path: tuple = ()) -> list[tuple]:
    if isinstance(data, dict):
        return [p for k, v in data.items() for p in _numeric_leaves(v, (*path, k))]
    if isinstance(data, list):
        return [p for i, v in enumerate(data) for p in _numeric_leaves(v, (*path, i))]
    return [path] if isinstance(data, int | float) and not isinstance(data, bool) else []


def _keys(data: object) -> set[str]:
    if isinstance(data, dict):
        return set(data) | {k for v in data.values() for k in _keys(v)}
    if isinstance(data, list):
        return {k for v in data for k in _keys(v)}
    return set()


def test_a_boolean_is_never_a_number_in_a_task(tmp_path: Path) -> None:
    """Regression: YAML booleans (yes, off, on) passed as 1 and 0 wherever a task expects a number.

    Every numeric value of a task that uses every numeric field of the task models (checked
    against the models themselves, so a new field cannot be missed) is replaced by a boolean,
    in turn: each must be a SpecError at that value, saying that YAML read a boolean.
    """
    from ccmc.spec.loader import format_path, parse_source, validate
    from ccmc.spec.task import TaskSpec

    base = parse_source(KITCHEN_SINK, "sink.yaml")
    validate(TaskSpec, base)  # the kitchen sink itself is valid
    missing = _numeric_fields(TaskSpec) - _keys(base.data)
    assert not missing, f"the kitchen sink lacks numeric fields {missing}"
    leaves = _numeric_leaves(base.data)
    assert len(leaves) > 100
    lines = KITCHEN_SINK.splitlines()
    for path in leaves:
        line, column = base.positions[path]
        for word in ("yes", "off"):
            # replace the number in the text at its position (a mapping entry's position is its key)
            text_line = lines[line - 1]
            start = column - 1 if isinstance(path[-1], int) else text_line.index(":", column - 1) + 2
            end = start
            while end < len(text_line) and text_line[end] not in ",]} ":
                end += 1
            changed = [*lines[: line - 1], text_line[:start] + word + text_line[end:], *lines[line:]]
            source = parse_source("\n".join(changed) + "\n", "sink.yaml")
            with pytest.raises(ccmc.SpecError) as info:
                validate(TaskSpec, source)
            issues = info.value.issues
            assert any(i.field == format_path(path) and "YAML reads true/false" in i.message for i in issues), (
                path,
                word,
                [str(i) for i in issues],
            )


@pytest.mark.parametrize(
    ("weights", "where"),
    [("1e300", "5:5"), ("-1", "5:5"), ("2000000", "5:5"), ("[1, 1, 1, 1, 1, 1e7]", "5:30"), ("'1e300'", "5:5")],
)
def test_weights_outside_the_range_name_it(tmp_path: Path, weights: str, where: str) -> None:
    """Regression: 'weights: 1e300' said "use letters H, M, L or numbers"; now the range, where it is."""
    found = errors(tmp_path, GOOD.replace("[H, H, H, L, L, H]", weights))
    assert len(found) == 1, found
    assert found[0].startswith(f"task.yaml:{where}: objectives[0].weights"), found
    assert "1e+06" in found[0] and ("MAX_WEIGHT" in found[0] or "numbers from 0 to" in found[0]), found


def test_scales_outside_the_range_name_it(tmp_path: Path) -> None:
    found = errors(tmp_path, GOOD.replace("    weights: L\n", "    weights: L\n    scale: 1e300\n"))
    assert found == [
        "task.yaml:8:5: objectives[1].scale: a scale is a number from 0 to 1e+06 (ccmc.limits.MAX_WEIGHT); got 1e+300"
    ]


@pytest.mark.parametrize(
    ("value", "message"),
    [
        ("1e301", "this number is too large"),
        ("-1.5e300", "this number is too large"),
        (str(10**400), "a number of more than 400 characters"),
        ("1" + "0" * 350, "this number is too large"),
        (".inf", "infinity (.inf) is refused"),
        ("'1e300/1e-300 mm'", "is too large: numbers must be finite and at most 1e+300"),
    ],
)
def test_huge_numbers_in_a_task(tmp_path: Path, plrcm: ccmc.Robot, value: str, message: str) -> None:
    """Numbers beyond 1e300 (ccmc.limits.MAX_SPEC_NUMBER), as YAML or as text with a unit: a located error."""
    found = errors(tmp_path, GOOD.replace("{relative: 0.001}", value), plrcm)
    assert len(found) == 1 and found[0].startswith("task.yaml:12:") and message in found[0], found


def test_yaml_1_2_exponents_are_numbers(tmp_path: Path) -> None:
    """'1e-3' (no point, YAML 1.1 reads it as text) is a number; '1.0e+3' still is."""
    path = tmp_path / "task.yaml"
    path.write_text(GOOD.replace("{relative: 0.001}", "{relative: 1e-3}").replace("weights: L\n", "weights: 2.5E2\n"))
    spec = ccmc.load_task(path).spec
    assert spec.constraints[0].bound.relative == 0.001  # type: ignore[union-attr]
    assert spec.objectives[1].weights == 250.0  # type: ignore[union-attr]
