"""The safety envelopes in a view (ccmc/view/envelopes.py): regions, parts and clearances.

Each region kind of a task file is drawn as the region the controller keeps: points sampled
around it are inside the drawn shape (in the page's conventions, docs/view.md) exactly when
they are inside the region by its definition (tests/envelope_oracle.py, no ccmc code). A
region in a scene frame is drawn where the scene pose puts it; each envelope's clearance per
state is the constraint's own measure and agrees with the oracle's distance.
"""

from __future__ import annotations

import base64
import math
from pathlib import Path

import numpy as np
import pytest
from envelope_oracle import clearance, depth_inside, shape_from_spec
from shipped import ROOT, task

from ccmc import Controller, Robot
from ccmc.simulate import Trajectory, simulate
from ccmc.spec.task import TaskSpec
from ccmc.task_file import Task
from ccmc.view import Region, scene_from_trajectory, task_envelopes, write_html
from ccmc.view.envelopes import AT_MARGIN
from ccmc.view.html import page_data


def rz(deg: float) -> np.ndarray:
    a = math.radians(deg)
    return np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1.0]])


def rx(deg: float) -> np.ndarray:
    a = math.radians(deg)
    return np.array([[1.0, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])


PATIENT = np.eye(4)
PATIENT[:3, :3], PATIENT[:3, 3] = rz(90), [20, 0, 0]  # [{tx: 20}, {rz: 90 deg}]

# name, keep, the region as a task file gives it, the oracle's numbers where they differ (rad,
# the box's axes), whether it is in the scene frame 'patient', where to sample points around it
KINDS = [
    ("floor", "in", {"half-space": {"point": [0, 0, -300], "normal": [0.2, 0.1, 1]}}, {}, False, [0, 0, -300]),
    ("bone", "out", {"box": {"center": [50, -20, -150], "size": [40, 20, 30], "rotation": [{"rz": "30 deg"}, {"rx": "10 deg"}]}},
     {"axes": rz(30) @ rx(10)}, False, [50, -20, -150]),
    ("liver", "out", {"sphere": {"center": [-40, 30, -160], "radius": 15}}, {}, False, [-40, 30, -160]),
    ("trocar", "in", {"cylinder": {"start": [0, 0, -100], "end": [30, 10, -200], "radius": 12}}, {}, False,
     [15, 5, -150]),
    ("approach", "in", {"cone": {"apex": [0, 0, -50], "axis": [0.1, 0, -1], "angle": "25 deg", "length": 120}},
     {"angle": math.radians(25)}, False, [5, 0, -100]),
    ("vessel", "out", {"polytope": {"planes": [
        {"point": [0, 0, -140], "normal": [0, 0, -1]}, {"point": [0, 0, -160], "normal": [0, 0, 1]},
        {"point": [-10, 0, 0], "normal": [1, 0, 0]}, {"point": [10, 0, 0], "normal": [-1, 0.2, 0]},
        {"point": [0, -10, 0], "normal": [0, 1, 0]}, {"point": [0, 10, 0], "normal": [0.1, -1, 0]}]}}, {}, False,
     [0, 0, -150]),
    ("wedge", "out", {"polytope": {"planes": [
        {"point": [0, 0, -120], "normal": [0, 0.3, -1]}, {"point": [60, 0, 0], "normal": [1, 0, 0]}]}}, {}, False,
     [60, 0, -120]),
    ("table", "out", {"box": {"center": [150, 50, -100], "size": [60, 40, 20]}}, {}, True, [-30, 150, -100]),
]  # fmt: skip


def envelope_task(kinds: list) -> Task:
    """A task with the envelopes ``kinds`` (rows of KINDS) on the PLRCM's camera tip."""
    constraints: list[dict] = [{"kind": "joint-limits"}]
    for name, keep, region, _, in_scene, _ in kinds:
        entry = {"kind": f"keep-{keep}", "name": name, "geometry": "tip", "region": region, "margin": 2}
        constraints.append({**entry, "scene": "patient"} if in_scene else entry)
    spec = TaskSpec.model_validate({
        "name": "every-region",
        "command": "gaze",
        "objectives": [{"frame": "gaze", "target": "command", "weights": "HHHHHH"}, {"frame": "joints", "weights": "L"}],
        "geometry": {"tip": {"frame": "camera", "point": [0, 0, 0], "radius": 1}},
        "scene": {"patient": {"pose": [{"tx": 20}, {"rz": "90 deg"}]}},
        "constraints": constraints,
    })  # fmt: skip
    return Task.from_spec(spec)


def kinds_task() -> Task:
    """An envelope of every analytic kind, one in a scene frame."""
    return envelope_task(KINDS)


def oracle_shape(kind: str, region: dict, extra: dict, in_scene: bool):  # type: ignore[no-untyped-def]
    p = {k: v for k, v in region[kind].items() if k != "rotation"}
    return shape_from_spec(kind, {**p, **extra}, PATIENT if in_scene else None)


def inside_drawn(region: Region, x: np.ndarray) -> np.ndarray:
    """Which points ``x`` (N, 3, base) are inside the shape the page draws (docs/view.md's table)."""
    T = np.asarray(region.pose)
    y = (x - T[:3, 3]) @ T[:3, :3]  # in the region's own frame
    s = region.size
    radial = np.hypot(y[:, 0], y[:, 1])
    if region.kind == "half-space":
        return y[:, 2] <= 0
    if region.kind == "box":
        return np.all(np.abs(y) <= s, axis=1)
    if region.kind == "sphere":
        return np.linalg.norm(y, axis=1) <= s[0]
    if region.kind == "cylinder":
        return (np.abs(y[:, 2]) <= s[1]) & (radial <= s[0])
    if region.kind == "cone":
        return (y[:, 2] >= 0) & (y[:, 2] <= s[1]) & (radial <= y[:, 2] * math.tan(s[0]))
    assert region.kind == "polytope" and region.halfspaces is not None
    h = np.asarray(region.halfspaces)
    return np.all(y @ h[:, :3].T <= h[:, 3], axis=1)


@pytest.fixture(scope="module")
def kinds_run(plrcm: Robot) -> Trajectory:
    return simulate(plrcm, kinds_task(), steps=3, command=[0.2, 0, 0, 0, 0, 0])


def test_every_region_kind_is_drawn_as_the_region_the_controller_keeps(plrcm: Robot) -> None:
    found = task_envelopes(Controller(plrcm, kinds_task()))
    assert [(r.name, r.kind, r.keep) for r in found.regions] == [
        ("floor", "half-space", "in"), ("bone", "box", "out"), ("liver", "sphere", "out"),
        ("trocar", "cylinder", "in"), ("approach", "cone", "in"), ("vessel", "polytope", "out"),
        ("wedge", "polytope", "out"), ("table", "box", "out"),
    ]  # fmt: skip
    assert [r.scene for r in found.regions].count("patient") == 1 and found.regions[-1].scene == "patient"
    assert [r.margin for r in found.regions] == [2.0] * len(KINDS) and found.notes == []
    rng = np.random.default_rng(15)
    for region, (name, _, spec, extra, in_scene, around) in zip(found.regions, KINDS, strict=True):
        kind = next(iter(spec))
        shape = oracle_shape(kind, spec, extra, in_scene)
        x = np.asarray(around, dtype=float) + rng.uniform(-30, 30, size=(1000, 3))
        depth = np.array([depth_inside(shape, p) for p in x])
        clear = np.abs(depth) > 1e-6
        drawn = inside_drawn(region, x)
        assert 10 < drawn[clear].sum() < 990, name  # points on both sides of the boundary
        assert np.array_equal(drawn[clear], depth[clear] > 0), name


def test_the_tip_is_one_part_of_every_envelope(plrcm: Robot) -> None:
    found = task_envelopes(Controller(plrcm, kinds_task()))
    assert len(found.parts) == 1
    tip = found.parts[0]
    assert (tip.name, tip.frame, tip.points.tolist(), tip.radius) == ("tip", "camera", [[0, 0, 0]], 1.0)
    assert tip.shape == "ball"
    assert [(e.name, e.part, e.region) for e in found.envelopes] == [(k[0], 0, i) for i, k in enumerate(KINDS)]


def test_the_page_cuts_unbounded_regions_to_the_view(kinds_run: Trajectory) -> None:
    scene = scene_from_trajectory(kinds_run)
    g = scene.geometry()
    data = page_data(scene, g)
    drawn = {r["name"]: r for r in data["regions"]}
    assert [n for n, r in drawn.items() if not r["bounded"]] == ["floor", "wedge"]
    wedge = np.frombuffer(base64.b64decode(drawn["wedge"]["vertices"]), "<f4").reshape(-1, 3)
    assert len(wedge) >= 6 and np.all(wedge[:, 0] >= 60 - 1e-3)  # its own plane x >= 60
    assert np.abs(wedge - g.center).max() <= 1.2 * g.radius + 1e-3  # and the view's cube
    # the half-space is drawn around the point of its plane nearest the view's centre
    floor = g.poses[0, drawn["floor"]["slot"]]
    n = np.array([0.2, 0.1, 1]) / np.linalg.norm([0.2, 0.1, 1])
    assert np.allclose(floor[:, 2], -n) and n @ (floor[:, 3] - [0, 0, -300]) == pytest.approx(0, abs=1e-9)
    assert np.allclose(np.cross(floor[:, 3] - g.center, n), 0, atol=1e-6)
    # every bounded region is inside the view's extent
    for region in scene.regions:
        corners = region.corners()
        if corners is not None:
            T = np.asarray(region.pose)
            assert np.all(np.linalg.norm(corners @ T[:3, :3].T + T[:3, 3] - g.center, axis=1) <= g.radius * 1.01)
    assert data["parts"] == [{"name": "tip", "frame": "camera", "slot": g.frame_slot["camera"],
                              "points": [[0.0, 0.0, 0.0]], "radius": 1.0}]  # fmt: skip
    assert [e["name"] for e in data["envelopes"]] == [k[0] for k in KINDS]


def test_a_region_in_a_scene_frame_moves_with_the_scene_pose(panda: Robot) -> None:
    elbow = task("envelope-elbow")
    ctrl = Controller(panda, elbow)
    moved = np.eye(4)
    moved[:3, :3], moved[:3, 3] = rz(-20), [30, -40, 10]
    ctrl.set_scene_pose("patient", moved)  # a registration: the patient is not where the file says
    run = simulate(panda, elbow, steps=12, controller=ctrl)
    scene = scene_from_trajectory(run, controller=ctrl)
    (box,) = scene.regions
    assert (box.name, box.kind, box.keep, box.scene, box.size) == ("patient", "box", "out", "patient", (150, 100, 150))
    assert np.allclose(box.pose, moved @ [[1, 0, 0, 150], [0, 1, 0, 250], [0, 0, 1, 50], [0, 0, 0, 1]])
    (forearm,) = scene.parts
    assert (forearm.frame, forearm.shape, forearm.radius) == ("elbow", "capsule", 60.0)
    shape = shape_from_spec("box", {"center": [150, 250, 50], "size": [300, 200, 300]}, moved)
    (envelope,) = scene.envelopes
    for k in (0, 6, 12):
        T = panda.fk(scene.q[k], "elbow")
        ends = [T[:3, :3] @ p + T[:3, 3] for p in forearm.points]
        assert envelope.clearance[k] == pytest.approx(clearance(shape, "out", ends, 60.0), abs=1e-4)
    # the file's scene pose (the base) when the run's own controller is not given
    unmoved = scene_from_trajectory(run).regions[0]
    assert np.allclose(np.asarray(unmoved.pose)[:3, 3], [150, 250, 50])


def test_envelope_changes_on_the_runs_controller_are_drawn(plrcm: Robot) -> None:
    ctrl = Controller(plrcm, kinds_task())
    ctrl.set_envelope("liver", enabled=False, margin=4.0)
    run = simulate(plrcm, ctrl.task, steps=2, command=[0.2, 0, 0, 0, 0, 0], controller=ctrl)
    scene = scene_from_trajectory(run, controller=ctrl)
    liver = scene.regions[2]
    assert (liver.name, liver.enabled, liver.margin) == ("liver", False, 4.0)
    assert np.all(scene.envelopes[2].clearance == np.inf)  # off: no clearance
    assert np.all(np.isfinite(scene.envelopes[1].clearance))
    assert page_data(scene)["regions"][2]["enabled"] is False
    assert scene_from_trajectory(run).regions[2].enabled  # the task file's, without the controller


def test_clearances_of_a_shipped_run_hold_their_margins(panda: Robot) -> None:
    run = simulate(panda, task("envelope-cavity"), steps=100)
    scene = scene_from_trajectory(run)
    assert [(r.name, r.kind, r.keep, r.closed) for r in scene.regions] == [
        ("cavity", "mesh", "in", True), ("organ", "sphere", "out", True)
    ]  # fmt: skip
    assert [(p.name, p.shape) for p in scene.parts] == [("shaft", "capsule"), ("tip", "ball")]
    cavity, organ = scene.envelopes
    ok = np.array([True] + [s == "ok" for s in scene.status])
    for e in (cavity, organ):
        assert np.all(e.clearance[ok] >= e.margin - 1e-6), e.name  # what the controller guarantees
    assert organ.clearance.min() <= organ.margin + AT_MARGIN  # the tip slides around the organ at its margin
    sphere = shape_from_spec("sphere", {"center": [-28, 35, -168], "radius": 22})
    for k in (0, 50, 100):
        tip = panda.fk(scene.q[k], "camera")[:3, 3]
        assert organ.clearance[k] == pytest.approx(clearance(sphere, "out", [tip], 2.0), abs=1e-6)
    # the mesh is the file's, in mm
    trimesh = pytest.importorskip("trimesh", reason="the reference reader (the test extra)")
    stl = trimesh.load(ROOT / "tasks" / "meshes" / "cavity.stl", force="mesh")
    vertices, faces = scene.regions[0].mesh()
    assert len(faces) == len(stl.faces) and np.allclose(np.sort(vertices, axis=0), np.sort(stl.vertices, axis=0))


def test_an_open_mesh_is_marked_and_a_large_one_drawn_as_its_box(plrcm: Robot, monkeypatch: pytest.MonkeyPatch) -> None:
    ctrl = Controller(plrcm, task("envelope-organ"))
    (organ,) = task_envelopes(ctrl).regions
    assert (organ.kind, organ.keep, organ.closed) == ("mesh", "out", False)
    monkeypatch.setattr("ccmc.view.envelopes.MAX_REGION_FACES", 100)
    found = task_envelopes(ctrl)
    (box,) = found.regions
    vertices = np.asarray(organ.vertices)
    assert box.kind == "box" and np.allclose(box.size, (vertices.max(axis=0) - vertices.min(axis=0)) / 2)
    assert found.notes == [
        f"region 'organ': its mesh has {len(np.asarray(organ.faces))} faces, more than the view draws "
        "(ccmc.limits.MAX_REGION_FACES, 100 for all regions): drawn as its bounding box"
    ]


def test_an_empty_region_is_a_note_not_a_failure(plrcm: Robot, tmp_path: Path) -> None:
    planes = [{"point": [0, 0, 0], "normal": [0, 0, 1]}, {"point": [0, 0, -10], "normal": [0, 0, -1]}]  # fmt: skip
    nothing = envelope_task([("nothing", "out", {"polytope": {"planes": planes}}, {}, False, [])])  # z >= 0, <= -10
    run = simulate(plrcm, nothing, steps=1, command=[0.2, 0, 0, 0, 0, 0])
    scene = scene_from_trajectory(run)
    assert scene.regions == [] and scene.envelopes == []
    assert scene.notes == [
        "region 'nothing' is not drawn: region 'nothing': the polytope is empty (its half-spaces have no common interior)"
    ]
    assert write_html(run, tmp_path / "v.html").stat().st_size > 0


@pytest.mark.parametrize(
    ("args", "message"),
    [
        ({"points": [[0, 0]]}, r"points must be 1 or 2 points \[x, y, z\] \(mm\), got shape \(1, 2\)"),
        ({"points": [[0, 0, 0]] * 3}, "points must be 1 or 2 points"),
        ({"points": "abc"}, "points must be 1 or 2 points"),
        ({"points": [[0, 0, math.nan]]}, "must be finite numbers within 1e"),
        ({"points": [[0, 0, 1e300]]}, "must be finite numbers within 1e"),
        ({"radius": -1.0}, r"radius >= 0"),
        ({"radius": "5 mm"}, r"radius >= 0"),
        ({"name": ""}, "name must be a non-empty string"),
    ],
)
def test_a_wrong_part_says_which_field(args: dict, message: str) -> None:
    from ccmc import InputError
    from ccmc.view import DrawnPart

    with pytest.raises(InputError, match=message):
        DrawnPart(**{"name": "tip", "frame": "camera", "points": [[0, 0, 0]], "radius": 1.0, **args})


def test_a_scene_checks_its_parts_and_envelopes(kinds_run: Trajectory) -> None:
    import dataclasses

    from ccmc import InputError
    from ccmc.view import DrawnEnvelope, DrawnPart

    scene = scene_from_trajectory(kinds_run)
    wrong = [
        ({"envelopes": [DrawnEnvelope("x", "out", 3, 0, 1.0)]}, "envelope 'x': its part or region is not one of"),
        ({"envelopes": [DrawnEnvelope("x", "out", 0, 0, 1.0)]}, "envelope 'x' is keep-out, its region keep-in"),
        ({"envelopes": [DrawnEnvelope("x", "out", 0, 1, 1.0, np.zeros(2))]}, r"clearance must be 4 values \(mm; inf"),
        ({"parts": [DrawnPart("p", "nope", [[0, 0, 0]])]}, "frame 'nope' does not exist"),
        ({"parts": ["p"]}, "parts must be ccmc.view.envelopes.DrawnPart objects"),
    ]
    for change, message in wrong:
        with pytest.raises(InputError, match=message):
            dataclasses.replace(scene, **change).check()
    with pytest.raises(InputError, match="closed must be true or false"):
        Region("m", "sphere", "out", np.eye(4), size=(1,), closed="yes")  # type: ignore[arg-type]
