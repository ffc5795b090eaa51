"""A constraint kind defined outside ccmc (examples/halfspace.py): spec model, term, builder.

Registered with ``ccmc.register_kind`` and nothing else, it must load from a task file (with
located errors), compile, and step on the cvxpy reference and the fast path alike; its rows are
checked, diagnosed and FK-checked like any shipped kind's (docs/extending.md).
"""

from __future__ import annotations

import importlib.util
import sys
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType

import fd
import numpy as np
import pytest
from shipped import KIND_ROBOTS, ROOT, robot
from steps import FrameTerm, actual_error, actual_violations, compile_text, random_dq, source, states, term_rows

import ccmc
from ccmc.spec.task import TaskSpec
from ccmc.terms.registry import unregister_kind

TASK = """\
name: translate-gaze-behind-a-plane
command: gaze
objectives:
  - {frame: gaze, target: command, weights: [H, H, H, L, L, H]}
  - {frame: joints, weights: L}
constraints:
  - {kind: halfspace, name: plane, frame: gaze, target: zero, normal: [1, 0, 0], offset: 0.25}
  - {kind: joint-limits}
"""


@pytest.fixture(scope="module")
def halfspace() -> Iterator[ModuleType]:
    spec = importlib.util.spec_from_file_location("halfspace", ROOT / "examples" / "halfspace.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["halfspace"] = module  # as an import would: pydantic resolves the annotations there
    spec.loader.exec_module(module)  # registers the kind
    yield module
    unregister_kind(module.HalfspaceSpec)
    del sys.modules["halfspace"]


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "task.yaml"
    path.write_text(text)
    return path


def test_the_new_kind_steps_on_the_reference_and_the_fast_path_alike(halfspace: ModuleType, tmp_path: Path) -> None:
    task = ccmc.load_task(write(tmp_path, TASK))
    assert isinstance(task.spec.constraints[0], halfspace.HalfspaceSpec)
    r = robot("plrcm")
    fast, reference = ccmc.Controller(r, task), ccmc.Controller(r, task, backend="cvxpy")
    assert isinstance(fast.compiled.constraint("plane"), halfspace.Halfspace)
    q = np.zeros(r.n)
    moved_x = []
    for k in range(10):
        a, b = fast.step(q, [1, 0, 0, 0, 0, 0]), reference.step(q, [1, 0, 0, 0, 0, 0])
        assert a.status == b.status == "ok", (k, a.message, b.message)
        np.testing.assert_allclose(a.dq, b.dq, rtol=0, atol=1e-6)
        assert "plane" in a.active  # the plane binds: 0.25 mm of the commanded 1 mm
        assert a.nonlinear["plane"] == pytest.approx(b.nonlinear["plane"], abs=1e-9)
        moved_x.append(float((r.jacobian(q, "gaze") @ a.dq)[0]))
        q = q + a.dq
    np.testing.assert_allclose(moved_x, 0.25, rtol=0, atol=1e-6)


FD_TASK = """
command: gaze
objectives:
  - {frame: joints, weights: L}
constraints:
  - {kind: halfspace, name: plane, frame: gaze, normal: [1, 2, 2], offset: -0.2}
  - {kind: halfspace, name: floor, frame: tool, target: carried, normal: [0, 0, -1], offset: -0.1}
"""
FD_TERMS = {  # the plane's unit normal and offset, as the text gives them
    "plane": (FrameTerm("plane", "gaze", (0, 1, 2), "command"), np.array([1, 2, 2]) / 3.0, -0.2),
    "floor": (FrameTerm("floor", "tool", (0, 1, 2), "carried"), np.array([0.0, 0.0, -1.0]), -0.1),
}


@pytest.mark.parametrize("robot_name", KIND_ROBOTS)
def test_the_new_rows_are_the_finite_differences_of_the_frame_error(halfspace: ModuleType, robot_name: str) -> None:
    """``n . (J_S dq - t) <= offset``: the rows ``n J_S`` and ``n . t + offset``, with J_S and t
    from finite differences of FK; the FK check is ``max(0, n . e - offset)`` after q + dq."""
    r = robot(robot_name)
    ctrl = compile_text(r, FD_TASK)
    rng = np.random.default_rng(81 + len(robot_name))
    largest = dict.fromkeys(FD_TERMS, 0.0)
    for k, (q, cmd) in enumerate(states(r, seed=83 + len(robot_name))):
        for name, (term, normal, offset) in FD_TERMS.items():
            J, t = source(r, q, cmd, "gaze", term)
            got = term_rows(ctrl, name, q, cmd)
            fd.assert_rows(got.B, normal @ J, f"{robot_name} state {k}: {name} row")
            fd.assert_rows(got.V[:, None], np.array([[normal @ t + offset]]), f"{robot_name} state {k}: {name} bound")
        for scale in (0.0, 1.0, 3.0):
            found, dq = actual_violations(ctrl, q, cmd, random_dq(r, rng, scale))
            for name, (term, normal, offset) in FD_TERMS.items():
                excess = max(0.0, float(normal @ actual_error(r, q, dq, cmd, "gaze", term)) - offset)
                assert found[name] == pytest.approx(excess, rel=fd.RTOL, abs=fd.RTOL), (name, q, dq)
                largest[name] = max(largest[name], excess)
    assert all(v > 1e-3 for v in largest.values()), largest


def test_the_new_kind_is_checked_and_diagnosed(halfspace: ModuleType, tmp_path: Path) -> None:
    conflict = TASK.replace(
        "  - {kind: joint-limits}\n",
        "  - {kind: halfspace, name: wall, frame: gaze, target: zero, normal: [-1, 0, 0], offset: -0.5}\n"
        "  - {kind: joint-limits}\n",
    )  # x <= 0.25 and x >= 0.5: nothing meets both
    r = robot("plrcm")
    c = ccmc.Controller(r, ccmc.load_task(write(tmp_path, conflict)))
    result = c.step(np.zeros(r.n), [1, 0, 0, 0, 0, 0])
    assert result.status == "infeasible"
    assert any(row.startswith("plane: needs") for row in result.blocking), result.blocking
    assert any(row.startswith("wall: needs") for row in result.blocking), result.blocking
    # the checker reads the new rows like any: a dq through the plane is refused, in the kind's words
    ok = ccmc.Controller(r, ccmc.load_task(write(tmp_path, TASK)))
    dq = ok.step(np.zeros(r.n), [1, 0, 0, 0, 0, 0]).dq
    found = ok.violations(np.zeros(r.n), [1, 0, 0, 0, 0, 0], 3 * dq)
    assert [v.row for v in found] == ["plane"] and "beyond the target along the normal" in found[0].detail


def test_a_bad_entry_of_the_new_kind_is_a_located_error(halfspace: ModuleType, tmp_path: Path) -> None:
    path = write(tmp_path, TASK.replace("normal: [1, 0, 0]", "normal: [0, 0, 0]"))
    with pytest.raises(ccmc.SpecError) as info:
        ccmc.load_task(path)
    (issue,) = info.value.issues
    assert (issue.line, issue.field) == (7, "constraints[0].normal")
    assert "normal must be a non-zero direction" in issue.message
    joints = write(tmp_path, TASK.replace("frame: gaze, target: zero", "frame: joints, target: zero"))
    with pytest.raises(ccmc.SpecError, match="a halfspace term needs a Cartesian frame"):
        ccmc.Controller(robot("plrcm"), ccmc.load_task(joints))


def test_the_new_kind_is_in_the_json_schema_and_the_python_builder(halfspace: ModuleType) -> None:
    schema = str(TaskSpec.model_json_schema())
    assert "halfspace" in schema and "HalfspaceSpec" in schema
    spec = ccmc.new_task("gaze").add_objective("gaze", weights="H")
    spec.add_constraint("halfspace", "gaze", normal=[0, 0, 1], offset=1.0)
    assert ccmc.Controller(robot("plrcm"), spec).step(np.zeros(8), [0, 0, 1, 0, 0, 0]).ok


def test_unregistered_the_kind_is_refused_again(halfspace: ModuleType, tmp_path: Path) -> None:
    unregister_kind(halfspace.HalfspaceSpec)
    try:
        with pytest.raises(ccmc.SpecError, match="halfspace"):
            ccmc.load_task(write(tmp_path, TASK))
    finally:
        ccmc.register_kind(halfspace.HalfspaceSpec, halfspace.build_halfspace)
