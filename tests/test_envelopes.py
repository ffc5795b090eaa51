"""Safety motion envelopes (docs/envelopes.md): regions, rows, the check, sliding, runtime changes.

Distances are checked against tests/envelope_oracle.py (the region's definition and cvxpy, no
ccmc code); rows against finite differences of forward kinematics.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from envelope_oracle import clearance, depth_inside, distance_outside, shape_from_spec
from envelope_scenarios import ANALYTIC, region_near
from shipped import ROOT, robot

import ccmc
from ccmc import InputError
from ccmc.envelope import regions
from ccmc.spec.task import TaskSpec

CMD = [1.0, 0, 0, 0, 0, 0]


def _region(kind: str, p: dict) -> regions.Region:
    if kind == "sphere":
        return regions.Sphere(tuple(p["center"]), p["radius"])
    if kind == "cylinder":
        return regions.Cylinder(tuple(p["start"]), tuple(p["end"]), p["radius"])
    if kind == "cone":
        return regions.Cone(tuple(p["apex"]), tuple(p["axis"]), p["angle"], p["length"])
    if kind == "box":
        E = p["axes"]
        return regions.Box(tuple(p["center"]), tuple(np.array(p["size"]) / 2), tuple(tuple(E[:, k]) for k in range(3)))
    if kind == "half-space":
        return regions.HalfSpace(tuple(p["point"]), tuple(p["normal"]))
    return regions.Polytope([(tuple(h["point"]), tuple(h["normal"])) for h in p["planes"]])


@pytest.mark.parametrize("kind", ANALYTIC)
def test_signed_distance_equals_the_regions_definition(kind: str) -> None:
    """Outside: the Euclidean distance (a polytope: a lower bound of it); inside: the depth."""
    rng = np.random.default_rng(3)
    for trial in range(12):
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        p = region_near(kind, "in" if trial % 2 else "out", np.zeros(3), d, 5.0, rng)
        region, shape = _region(kind, p), shape_from_spec(kind, p)
        for _ in range(4):
            x = rng.normal(size=3) * 30
            sd = region.signed_distance(tuple(x))
            if sd > 0:
                exact = distance_outside(shape, x, None)
                if kind == "polytope":
                    assert sd <= exact + 1e-7
                else:
                    assert sd == pytest.approx(exact, abs=1e-6)
            else:
                assert -sd == pytest.approx(depth_inside(shape, x), abs=1e-9)


@pytest.mark.parametrize("kind", ANALYTIC)
def test_the_keep_out_plane_separates_the_region_from_the_point(kind: str) -> None:
    """Every point of the region is on the plane's far side: max n.(y - c) over the region <= 0."""
    import cvxpy as cp
    from envelope_oracle import _member

    rng = np.random.default_rng(5)
    for _ in range(6):
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        p = region_near(kind, "out", np.zeros(3), d, 4.0, rng)
        region, shape = _region(kind, p), shape_from_spec(kind, p)
        c, n = region.closest((0.0, 0.0, 0.0))
        y = cp.Variable(3)
        prob = cp.Problem(cp.Maximize(np.array(n) @ (y - np.array(c))), [*_member(shape, y), cp.norm(y) <= 1e4])
        prob.solve(solver=cp.CLARABEL)
        assert prob.value <= 1e-6
        assert float(np.dot(n, -np.array(c))) > 0  # and the point is on the near side


def _task(region: dict, keep: str = "out", margin: float = 1.0, part: dict | None = None, **extra: object) -> TaskSpec:
    return TaskSpec.model_validate({
        "command": "gaze",
        "objectives": [{"frame": "gaze", "target": "command", "weights": "HHHHHH"}, {"frame": "joints", "weights": 0.001}],
        "geometry": {"tip": part or {"frame": "camera", "point": [0, 0, 0]}},
        "constraints": [{"kind": "joint-limits"},
                        {"kind": f"keep-{keep}", "name": "wall", "geometry": "tip", "region": region, "margin": margin,
                         **extra}],
    })  # fmt: skip


def _wall_at_45_deg(r: ccmc.Robot, q: np.ndarray, ahead: float) -> tuple[np.ndarray, np.ndarray, dict]:
    """A keep-out half-space ``ahead`` mm in front of the camera tip, at 45 deg to the gaze x axis."""
    G = r.fk(q, "gaze")
    d = G[:3, 0]
    side = np.cross(d, G[:3, 2])
    n = (d + side / np.linalg.norm(side)) / math.sqrt(2)
    tip = r.fk(q, "camera")[:3, 3]
    point = tip + ahead * n
    return n, point, {"half-space": {"point": point.tolist(), "normal": n.tolist()}}


def test_a_command_into_a_wall_keeps_its_tangential_part() -> None:
    """45 deg into a plane: the tip stops at the margin and keeps >= 99% of the motion along it."""
    r = robot("plrcm")
    q = r.home.copy()
    n, point, region = _wall_at_45_deg(r, q, 3.0)
    ctrl = ccmc.Controller(r, _task(region, margin=1.0))
    cmd = np.array([0.5, 0, 0, 0, 0, 0])
    touching = 0
    for _ in range(30):
        res = ctrl.step(q, cmd)
        assert res.status == "ok", res.message
        Gb = r.fk(q, "gaze")[:3, :3]
        want, got = Gb @ cmd[:3], Gb @ res.achieved[:3]
        along, got_along = want - want.dot(n) * n, got - got.dot(n) * n
        assert got_along.dot(along) / along.dot(along) >= 0.99
        q = q + res.dq
        gap = -n.dot(r.fk(q, "camera")[:3, 3] - point)
        assert gap >= 1.0 - 1e-6  # the actual tip, not only the linearized one
        touching += "wall" in res.active
    assert touching >= 15


@pytest.mark.parametrize("kind", ["sphere", "box", "cylinder", "cone", "polytope"])
@pytest.mark.parametrize("keep", ["in", "out"])
def test_pushing_into_the_boundary_stops_at_the_margin(kind: str, keep: str) -> None:
    r = robot("plrcm")
    q = r.home.copy()
    rng = np.random.default_rng(11)
    G = r.fk(q, "gaze")
    d = G[:3, :3] @ np.array([1.0, 0.0, 0.0])  # the command's direction
    tip = r.fk(q, "camera")[:3, 3]
    params = region_near(kind, keep, tip, d, 4.0, rng)
    spec = {k: v for k, v in params.items() if k != "axes"}
    ctrl = ccmc.Controller(r, _task({kind: spec}, keep=keep, margin=1.0))
    shape = shape_from_spec(kind, params)
    for _ in range(12):
        res = ctrl.step(q, CMD)
        assert res.status == "ok", res.message
        q = q + res.dq
        assert clearance(shape, keep, [r.fk(q, "camera")[:3, 3]], 0.0) >= 1.0 - 1e-6
    # it got there: to the margin and the allowance (0.02 mm); a curved wall from inside keeps the
    # extra of its tangent plane (step^2 / 2 rho: 0.5 mm in this narrow cone) and its ring
    near = 2.5 if keep == "in" and kind in ("sphere", "cylinder", "cone") else 1.2
    assert clearance(shape, keep, [r.fk(q, "camera")[:3, 3]], 0.0) < near


def test_rows_are_the_derivative_of_the_part_along_the_plane_normal() -> None:
    """Each row is -n' dx/dq of its point, n the plane's inward normal (finite differences of FK),
    for both ends of a segment: a box keep-in, whose planes are its faces (the base's axes)."""
    r = robot("panda-laparoscope")
    q = r.home + 0.01
    part = {"frame": "tool", "segment": [[0, 0, -350], [0, 0, -250]], "radius": 2.0}
    region = {"box": {"center": [0, 0, -100], "size": [300, 300, 180]}}
    ctrl = ccmc.Controller(r, _task(region, keep="in", part=part, margin=1.0))
    p = ctrl.load(q, CMD)
    term = ctrl.compiled.constraint("wall")
    rows = p.layout.rows[p.layout.terms.index(term)]
    J = p.B[rows.b]
    # the box's planes in order: its +x face (inward normal -x), -x, +y, -y, +z, -z
    inward = [np.array(v, dtype=float) for v in ([-1, 0, 0], [1, 0, 0], [0, -1, 0], [0, 1, 0], [0, 0, -1], [0, 0, 1])]
    h = 1e-6
    for e, o in enumerate(term.rows.part.points):
        fd = np.empty((6, r.n))
        for j in range(r.n):
            dq = np.zeros(r.n)
            dq[j] = h
            Tp, Tm = r.fk(q + dq, "tool"), r.fk(q - dq, "tool")
            dx = (Tp[:3, :3] @ o + Tp[:3, 3] - Tm[:3, :3] @ o - Tm[:3, 3]) / (2 * h)
            fd[:, j] = [-n.dot(dx) for n in inward]
        np.testing.assert_allclose(J[6 * e : 6 * e + 6], fd, atol=1e-5, rtol=1e-6)


def test_a_start_inside_a_keep_out_may_only_move_out() -> None:
    r = robot("plrcm")
    q = r.home.copy()
    n, point, region = _wall_at_45_deg(r, q, -0.5)  # the tip 0.5 mm inside the region
    ctrl = ccmc.Controller(r, _task(region, margin=1.0))
    res = ctrl.step(q, CMD)
    assert res.status == "outside-limits"
    assert "'tip' starts" in res.message and "deeper" in res.message
    before = -n.dot(r.fk(q, "camera")[:3, 3] - point)
    after = -n.dot(r.fk(q + res.dq, "camera")[:3, 3] - point)
    assert after >= before - 1e-9
    back = ctrl.step(q, [-1.0, 0, 0, 0, 0, 0])  # out of it: allowed
    assert back.moved


def test_a_step_the_linearization_breaks_is_solved_again_tighter() -> None:
    """Without an allowance the rows reach the margin only linearly: pivoting about the port the
    tip moves on an arc and the first solve would take it past the margin. The controller
    solves such steps again with the rows tightened; the actual motion keeps the margin."""
    r = robot("panda-laparoscope")
    q = r.home.copy()
    tip = r.fk(q, "camera")[:3, 3]
    n = np.array([0.3, 0.2, -1.0]) / np.linalg.norm([0.3, 0.2, -1.0])  # the tip stays below a plane
    point = tip - 2.5 * n
    region = {"half-space": {"point": point.tolist(), "normal": n.tolist()}}
    task = _task(region, keep="in", margin=0.5, allowance=0.0)
    rcm = {"kind": "rcm", "frame": "tool", "port": [0, 0, 0], "bound": 2.0}
    task.constraints.append(TaskSpec.model_validate({"command": "gaze", "constraints": [rcm]}).constraints[0])
    ctrl = ccmc.Controller(r, task)
    term = ctrl.compiled.constraint("wall")
    worst, tightened = math.inf, 0.0
    for _ in range(30):
        G = r.fk(q, "gaze")[:3, :3]
        res = ctrl.step(q, np.concatenate([G.T @ np.array([3.0, 0.0, 2.0]), [0.0, 0.0, 0.0]]))  # up: the arc
        # of a tip pivoting about the port above it curves up, into the plane
        tightened = max(tightened, term.rows.extra)
        if not res.moved:
            assert "wall" in res.message, res.message
            continue
        q = q + res.dq
        worst = min(worst, float(n.dot(r.fk(q, "camera")[:3, 3] - point)))
    assert worst >= 0.5 - 1e-6
    assert worst < 0.52  # it reached the margin
    assert tightened > 0.0  # and some step needed a correction


def test_scene_frames_and_envelopes_change_at_run_time() -> None:
    r = robot("plrcm")
    q = r.home.copy()
    n, point, _ = _wall_at_45_deg(r, q, 3.0)
    spec = _task({"half-space": {"point": point.tolist(), "normal": n.tolist()}}, margin=1.0, scene="patient")
    spec.scene = TaskSpec.model_validate({"command": "gaze", "scene": {"patient": {}}}).scene
    ctrl = ccmc.Controller(r, spec)
    assert ctrl.scene_names == ["patient"]
    assert ctrl.envelope_names == ["wall"]
    shift = np.eye(4)
    shift[:3, 3] = 2.0 * n  # the wall 2 mm further away
    ctrl.set_scene_pose("patient", shift)
    ctrl.set_envelope("wall", margin=0.5)
    for _ in range(20):
        q = q + ctrl.step(q, [0.5, 0, 0, 0, 0, 0]).dq
    gap = -n.dot(r.fk(q, "camera")[:3, 3] - (point + 2.0 * n))
    assert 0.5 - 1e-6 <= gap <= 0.6
    ctrl.set_envelope("wall", enabled=False)
    res = ctrl.step(q, [0.5, 0, 0, 0, 0, 0])
    assert res.moved and "wall" not in res.active
    assert -n.dot(r.fk(q + res.dq, "camera")[:3, 3] - (point + 2.0 * n)) < gap  # now it goes on


BAD_POSES = [
    np.full((4, 4), np.nan),
    [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1, 1]],
    [[2, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]],  # not a rotation
    [[-1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]],  # a reflection
    [[1, 0, 0, 10**400], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]],
    [[1, 0, 0, 1e300], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]],
    "eye(4)",
    None,
    np.eye(3),
    [[True, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]],
]


@pytest.mark.parametrize("bad", BAD_POSES, ids=range(len(BAD_POSES)))
def test_a_bad_pose_is_refused_and_changes_nothing(bad: object) -> None:
    r = robot("plrcm")
    spec = _task({"sphere": {"center": [0, -85, -200], "radius": 10}}, scene="s")
    spec.scene = TaskSpec.model_validate({"command": "gaze", "scene": {"s": {}}}).scene
    ctrl = ccmc.Controller(r, spec)
    before = ctrl.step(r.home, CMD)
    with pytest.raises(InputError):
        ctrl.set_scene_pose("s", bad)
    if bad is not None:  # pose=None: leave the pose as it is
        with pytest.raises(InputError):
            ctrl.set_envelope("wall", margin=0.25, pose=bad)
    assert ctrl.compiled.constraint("wall").margin == 1.0  # nothing applied
    after = ctrl.step(r.home, CMD)
    np.testing.assert_array_equal(before.dq, after.dq)


@pytest.mark.parametrize("value", [-1.0, float("nan"), float("inf"), "2 mm", 10**400, True, [1.0]])
def test_a_bad_margin_is_refused(value: object) -> None:
    ctrl = ccmc.Controller(robot("plrcm"), _task({"sphere": {"center": [0, -85, -200], "radius": 10}}))
    with pytest.raises(InputError, match="margin"):
        ctrl.set_envelope("wall", margin=value)
    with pytest.raises(InputError, match="enabled"):
        ctrl.set_envelope("wall", enabled="yes")
    with pytest.raises(InputError, match="not a keep-in or keep-out"):
        ctrl.set_envelope("joint-limits", margin=1.0)
    with pytest.raises(InputError, match="scene frame"):
        ctrl.set_scene_pose("nowhere", np.eye(4))


def test_the_reference_backend_takes_the_same_steps() -> None:
    """cvxpy (the reference, its Parameters from the same rows) and clarabel on the fast path."""
    for robot_name, task_name in (("plrcm", "envelope-organ"), ("panda-laparoscope", "envelope-cavity"),
                                  ("panda-laparoscope", "envelope-elbow")):  # fmt: skip
        r = robot(robot_name)
        t = ccmc.load_task(ROOT / "tasks" / f"{task_name}.yaml")
        fast, ref = ccmc.Controller(r, t), ccmc.Controller(r, t, backend="cvxpy")
        q = r.home.copy()
        cmd = np.asarray(t.spec.protocol.command, dtype=float)
        for _ in range(30):
            a, b = fast.step(q, cmd), ref.step(q, cmd)
            assert a.status == b.status
            np.testing.assert_allclose(a.dq, b.dq, atol=2e-6)
            q = q + a.dq


# -- parts named in a robot file -------------------------------------------------------------------

ELBOW_TASK = """\
command: gaze
objectives:
  - {frame: gaze, target: command, weights: [L, L, L, H, H, H]}
  - {frame: joints, weights: L}
constraints:
  - kind: rcm
    frame: tool
    port: [0, 0, 0]
    bound: 0.5 mm
  - kind: keep-out
    geometry: forearm
    region: {box: {center: [0, 0, -900], size: [50, 50, 50]}}
    margin: 10 mm
"""


def _robot_file(tmp_path: Path, geometry: str) -> Path:
    (tmp_path / "panda-laparoscope.yaml").write_text((ROOT / "robots" / "panda-laparoscope.yaml").read_text())
    path = tmp_path / "arm.yaml"
    path.write_text(f"extend: panda-laparoscope.yaml\nname: arm\ngeometry:\n{geometry}")
    return path


def test_a_part_named_in_the_robot_file_is_used_by_a_task(tmp_path: Path) -> None:
    r = robot("panda-laparoscope")
    assert set(r.parts) == {"forearm"} and r.parts["forearm"].radius == 60.0
    task = tmp_path / "task.yaml"
    task.write_text(ELBOW_TASK)
    ctrl = ccmc.Controller(r, ccmc.load_task(task))
    assert len(ctrl.envelope_names) == 1
    # a robot that extends it adds its own parts to the ones it inherits
    arm = ccmc.load_robot(_robot_file(tmp_path, "  wrist: {frame: flange, point: [0, 0, 0], radius: 40 mm}\n"))
    assert set(arm.parts) == {"forearm", "wrist"} and arm.parts["wrist"].radius == 40.0
    with pytest.raises(TypeError):  # read-only
        arm.parts["x"] = arm.parts["wrist"]  # type: ignore[index]


@pytest.mark.parametrize(
    ("geometry", "message"),
    [
        ("  wrist: {frame: flang, point: [0, 0, 0]}\n", "'flang' is not a frame of this robot (did you mean 'flange'?)"),
        ("  wrist: {frame: flange, point: [0, 0, 0], radius: -1 mm}\n", "must be >= 0 mm"),
        ("  wrist: {frame: flange, point: [0, 0, 0], radius: 3 deg}\n", "radius"),
        ("  wrist: {frame: flange, segment: [[0, 0, 0], [0, 0, 0]]}\n", "the two points of a segment must differ"),
        ("  wrist: {frame: flange}\n", "give point: [x, y, z] or segment"),
        ("  'a b': {frame: flange, point: [0, 0, 0]}\n", "is not a valid name"),
    ],
)
def test_bad_parts_in_a_robot_file_are_located(tmp_path: Path, geometry: str, message: str) -> None:
    path = _robot_file(tmp_path, geometry)
    with pytest.raises(ccmc.SpecError) as info:
        ccmc.load_robot(path)
    text = str(info.value)
    assert text.startswith(f"{path}:4:"), text
    assert message in text, text


def test_a_part_in_both_the_task_and_the_robot_is_an_error(tmp_path: Path) -> None:
    task = tmp_path / "task.yaml"
    task.write_text(ELBOW_TASK + "geometry:\n  forearm: {frame: tool, point: [0, 0, 0]}\n")
    with pytest.raises(ccmc.SpecError, match="declared by the task and by robot 'panda-laparoscope'"):
        ccmc.Controller(robot("panda-laparoscope"), ccmc.load_task(task))


def test_clearances_are_the_exact_distance_less_the_radius() -> None:
    r = robot("panda-laparoscope")
    ctrl = ccmc.Controller(r, ccmc.load_task(ROOT / "tasks" / "envelope-cavity.yaml"))
    q = r.home.copy()
    for _ in range(3):
        tip = r.fk(q, "camera")[:3, 3]
        expected = float(np.linalg.norm(tip - np.array([-28.0, 35.0, -168.0]))) - 22.0 - 2.0  # the organ sphere
        assert ctrl.clearances(q)["organ"] == pytest.approx(expected, abs=1e-9)
        q = q + ctrl.step(q, CMD).dq
    ctrl.set_envelope("organ", enabled=False)
    assert ctrl.clearances(q)["organ"] == math.inf
    with pytest.raises(InputError):
        ctrl.clearances([math.nan] * r.n)


@pytest.mark.parametrize(
    ("task_name", "old", "new", "message"),
    [
        ("envelope-elbow", "margin: 10 mm", "margin: 1e300", "must be a number in [0, 1e+09]"),
        ("aim-laser-staged", "bound: 0.05 mm", "bound: -1e300", "a norm bound is a radius: it must be >= 0"),
    ],
)
def test_values_a_term_refuses_are_located_errors_of_the_task(
    tmp_path: Path, task_name: str, old: str, new: str, message: str
) -> None:
    """Found by the loader fuzz campaign: a value past a builder's checks that the term itself
    refuses was an InputError from compile_task, not a located SpecError."""
    text = (ROOT / "tasks" / f"{task_name}.yaml").read_text()
    assert old in text
    path = tmp_path / "task.yaml"
    path.write_text(text.replace(old, new, 1))
    r = robot("panda-laparoscope" if task_name == "envelope-elbow" else "plrcm")
    with pytest.raises(ccmc.SpecError) as info:
        ccmc.Controller(r, ccmc.load_task(path))
    assert str(info.value).startswith(f"{path}:") and message in str(info.value), str(info.value)
