"""ccmc.view: the scene's poses come from the robot's kinematics, regions and ports, and the page.

The page itself is opened in a real browser by tests/test_view_browser.py; here it is checked as
text: self-contained (no fetches), escaped, small enough, and its data decode to what ccmc computed.
"""

from __future__ import annotations

import base64
import json
import re
from pathlib import Path

import numpy as np
import pytest
from shipped import ROOT, robot, task

from ccmc import InputError, Robot
from ccmc.kinematics.transforms import elementary
from ccmc.robot_file import build_robot
from ccmc.simulate import Trajectory, simulate
from ccmc.spec.loader import parse_source, validate
from ccmc.spec.robot import RobotSpec
from ccmc.view import REGION_KINDS, Region, render_html, scene_from_trajectory, task_ports, write_html
from ccmc.view.html import asset, grid_step, page_data
from ccmc.view.regions import polytope_mesh
from ccmc.view.scene import _blocking_steps


@pytest.fixture(scope="module")
def pivot(plrcm: Robot) -> Trajectory:
    """pivot-gaze on the 8-axis PLRCM: ok for 70 steps, then infeasible (Section V)."""
    return simulate(plrcm, task("pivot-gaze"))


@pytest.fixture(scope="module")
def rcm_run() -> Trajectory:
    """rcm-pivot-gaze on the Panda holding a laparoscope: a virtual RCM, 20 steps."""
    return simulate(robot("panda-laparoscope"), task("rcm-pivot-gaze"), steps=20)


def decode(data: dict, key: str, dtype: str) -> np.ndarray:
    return np.frombuffer(base64.b64decode(data[key]), dtype=dtype)


def embedded(page: str) -> dict:
    """The scene data a page embeds (its JSON script element)."""
    found = re.search(r'<script id="ccmc-scene" type="application/json">(.*?)</script>', page, re.S)
    assert found is not None
    return json.loads(found.group(1))


# -- the poses are ccmc's kinematics -------------------------------------------------------------


def test_every_named_frame_is_drawn_at_its_fk_pose(pivot: Trajectory) -> None:
    scene = scene_from_trajectory(pivot)
    g = scene.geometry()
    assert g.states == pivot.steps + 1
    for k in (0, 35, 70, 100):
        q = pivot.q0 if k == 0 else pivot.q[k - 1]
        for frame, slot in g.frame_slot.items():
            assert np.allclose(g.poses[k, slot], pivot.robot.fk(q, frame)[:3], atol=1e-9), (frame, k)


def test_joint_frames_slide_and_turn_as_their_joints(pivot: Trajectory) -> None:
    robot = pivot.robot
    g = scene_from_trajectory(pivot).geometry()
    k = 70
    q = pivot.q[k - 1]
    for i, e in enumerate(robot.chain.elements):
        before, after = np.eye(4), np.eye(4)
        before[:3], after[:3] = g.poses[k, 2 * i], g.poses[k, 2 * i + 1]
        # after = before @ the joint's own elementary transform at its value
        assert np.allclose(after, before @ elementary(e.kind, q[e.joint]), atol=1e-9)
        if i:  # before = the previous joint's frame @ the constant transform between them
            previous = np.eye(4)
            previous[:3] = g.poses[k, 2 * i - 1]
            assert np.allclose(before, previous @ e.before, atol=1e-9)
    # the commanded and achieved paths: the run's own poses
    scene = scene_from_trajectory(pivot)
    assert np.allclose(scene.achieved[1:], pivot.achieved[:, :3, 3])
    assert np.allclose(scene.commanded[1:], pivot.desired[:, :3, 3])


def test_the_view_cone_reaches_the_gaze_point(pivot: Trajectory) -> None:
    g = scene_from_trajectory(pivot).geometry()
    assert np.allclose(g.view_length, 30.0)  # plrcm.yaml: cTg = T(z, 30 mm) R(y, 180 deg)


def test_ports_and_shafts_of_rcm_constraints(rcm_run: Trajectory) -> None:
    from ccmc.compiler import compile_task
    from ccmc.terms.rcm import port_distance

    ports = task_ports(compile_task(rcm_run.robot, rcm_run.task))
    assert [(p.name, p.frame, p.bound) for p in ports] == [("port", "tool", 0.5)]
    scene = scene_from_trajectory(rcm_run)
    g = scene.geometry()
    for k in (0, 10, 20):
        T = rcm_run.robot.fk(scene.q[k], "tool")
        assert g.port_distance[k, 0] == pytest.approx(port_distance(T, ports[0].position))
        a, b = g.shafts[k, 0]
        p, z = T[:3, 3], T[:3, 2]
        ta, tb = z @ (a - p), z @ (b - p)  # both ends on the tool's z-axis, one at its origin
        assert np.allclose(a, p + ta * z) and np.allclose(b, p + tb * z) and min(abs(ta), abs(tb)) == 0
        assert min(ta, tb) + 5 < z @ (ports[0].position - p) < max(ta, tb) - 5  # the port is on it, not at an end
    assert task_ports(compile_task(rcm_run.robot, task("pivot-gaze"))) == []


# -- regions ------------------------------------------------------------------------------------------


def at(x: float, y: float, z: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = [x, y, z]
    return T


CUBE = np.array([[1, 0, 0, 10], [-1, 0, 0, 10], [0, 1, 0, 10], [0, -1, 0, 10], [0, 0, 1, 10], [0, 0, -1, 10]], float)
TETRA = (
    np.array([[0, 0, 0], [10, 0, 0], [0, 10, 0], [0, 0, 10]], float),
    np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]),
)


def every_kind() -> list[Region]:
    return [
        Region("floor", "half-space", "in", at(0, 0, -250), margin=5),
        Region("liver", "sphere", "out", at(50, 0, -150), margin=5, size=(20,)),
        Region("bone", "box", "out", at(-50, 0, -150), size=(10, 20, 30)),
        Region("trocar", "cylinder", "in", at(0, 0, 0), margin=1, size=(30, 50)),
        Region("view", "cone", "in", at(0, 0, -200), size=(0.4, 100)),
        Region("organ", "polytope", "out", at(0, 60, -150), halfspaces=CUBE),
        Region("vessel", "mesh", "out", at(0, -60, -150), vertices=TETRA[0], faces=TETRA[1]),
    ]


def test_every_region_kind_reaches_the_page(pivot: Trajectory) -> None:
    regions = every_kind()
    assert sorted(r.kind for r in regions) == sorted(REGION_KINDS)
    moving = Region("tool zone", "sphere", "out", np.stack([at(k, 0, -100) for k in range(101)]), size=(5,))
    scene = scene_from_trajectory(pivot, regions=[*regions, moving])
    data = page_data(scene)
    drawn = {r["name"]: r for r in data["regions"]}
    assert list(drawn) == [r.name for r in [*regions, moving]]
    assert {r["keep"] for r in drawn.values()} == {"in", "out"}
    poses = decode(data, "poses", "<f4").reshape(scene.states, data["slots"], 3, 4)
    assert np.allclose(poses[:, drawn["liver"]["slot"], :, 3], [50, 0, -150])
    assert np.allclose(poses[:, drawn["tool zone"]["slot"], 0, 3], np.arange(101))  # one pose per state
    vertices = decode(drawn["organ"], "vertices", "<f4").reshape(-1, 3)
    assert len(vertices) == 8 and np.allclose(np.abs(vertices), 10, atol=1e-5)  # the cube's corners
    assert decode(drawn["vessel"], "faces", "<u4").reshape(-1, 3).tolist() == TETRA[1].tolist()


def test_polytope_triangles_face_outward() -> None:
    points, faces = polytope_mesh(CUBE)
    tri = points[faces]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    assert len(faces) == 12 and np.all(np.einsum("ij,ij->i", normal, tri.mean(axis=1)) > 0)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"kind": "torus"}, "kind 'torus' is not one of half-space, box"),
        ({"keep": "maybe"}, "keep must be 'in' or 'out'"),
        ({"pose": np.eye(3)}, "pose must be a 4x4 pose or one per state"),
        ({"pose": np.full((4, 4), np.nan)}, "pose must be finite numbers"),
        ({"margin": -1}, "margin must be >= 0 mm"),
        ({"size": (0,)}, r"size \(radius\) must be > 0"),
        ({"size": (1, 2)}, "size must have shape 1"),
        ({"kind": "cone", "size": (2.0, 10)}, "half angle must be below pi/2"),
        ({"kind": "polytope", "size": (), "halfspaces": CUBE[:0]}, "needs 1 to 1000 half-spaces"),
        (
            {"kind": "mesh", "size": (), "vertices": TETRA[0], "faces": TETRA[1] + 1},
            "faces must be indices into vertices",
        ),
        ({"kind": "mesh", "size": ()}, "a mesh region needs vertices"),
        ({"halfspaces": CUBE}, "a sphere region has no halfspaces"),
        ({"name": ""}, "name must be a non-empty string"),
    ],
)
def test_a_wrong_region_says_which_field(kwargs: dict, message: str) -> None:
    args = {"name": "r", "kind": "sphere", "keep": "out", "pose": np.eye(4), "size": (5,), **kwargs}
    with pytest.raises(InputError, match=message):
        Region(**args)


def test_polytopes_that_cannot_be_drawn(pivot: Trajectory) -> None:
    open_box = CUBE[:5]  # no bottom
    with pytest.raises(InputError, match="unbounded"):
        Region("o", "polytope", "out", np.eye(4), halfspaces=np.vstack([open_box, open_box[0]])).mesh()
    empty = np.vstack([CUBE, [[1, 0, 0, -20]]])
    with pytest.raises(InputError, match="empty"):
        Region("e", "polytope", "out", np.eye(4), halfspaces=empty).mesh()
    wedge = Region("x", "polytope", "out", np.eye(4), halfspaces=CUBE[:1])  # x <= 10: unbounded, cut to a cube
    assert not wedge.bounded and wedge.corners() is None
    vertices, _ = wedge.mesh(clip=(np.zeros(3), 50.0))
    assert vertices[:, 0].max() == pytest.approx(10) and np.abs(vertices).max(axis=0) == pytest.approx([50, 50, 50])
    with pytest.raises(InputError, match="empty"):
        wedge.mesh(clip=(np.array([100.0, 0, 0]), 50.0))  # a cube beyond it: nothing to draw
    wrong_states = Region("w", "sphere", "out", np.stack([np.eye(4)] * 3), size=(1,))
    with pytest.raises(InputError, match="needs one per drawn state"):
        scene_from_trajectory(pivot, regions=[wrong_states])


# -- steps ------------------------------------------------------------------------------------------


def test_blocking_rows_carry_through_an_undiagnosed_stretch() -> None:
    status = ["ok", "infeasible", "infeasible", "ok", "infeasible", "unverified", "infeasible"]
    blocking = [(), ("a",), (), (), ("b",), (), ()]
    assert _blocking_steps(status, blocking) == [0, 2, 2, 0, 5, 0, 0]


def test_pivot_gaze_stops_at_its_first_infeasible_step_with_the_rows_it_names(pivot: Trajectory) -> None:
    data = page_data(scene_from_trajectory(pivot))
    first = data["status"].index("infeasible") + 1
    assert first == pivot.stop().step == 71
    assert data["blocking_step"][first - 1 :] == [first] * (100 - first + 1)
    assert any(row.startswith("joint-limits d3 lower") for row in data["blocking"][first - 1])
    assert data["message"][first - 1] == "no motion meets every hard constraint"  # the rows are listed apart


def test_locked_and_passive_joints_are_marked(distal: Robot) -> None:
    run = simulate(distal, task("zoom-gaze"), steps=2)
    joints = {j["name"]: j for j in page_data(scene_from_trajectory(run))["joints"]}
    assert [n for n, j in joints.items() if j["locked"]] == ["d1", "d2", "d3"]
    assert joints["d1"]["lock"] == pytest.approx(0.0001) and joints["d1"]["type"] == "prismatic"
    assert joints["theta4"]["type"] == "revolute" and joints["theta4"]["axis"] == "x"
    run = simulate(robot("passive-wrist"), task("rcm-zoom-gaze"), steps=2)
    passive = [j["name"] for j in page_data(scene_from_trajectory(run))["joints"] if j["passive"]]
    assert passive == ["theta6", "theta7"]


# -- the page -------------------------------------------------------------------------------------


def test_the_page_fetches_nothing(pivot: Trajectory) -> None:
    page = render_html(scene_from_trajectory(pivot))
    # the only URL anywhere is the XHTML namespace three.js creates its canvas in (not a fetch)
    assert set(re.findall(r"https?://[^\s\"'<>)]*", page)) == {"http://www.w3.org/1999/xhtml"}
    assert not re.search(r"""<(script|link|img|iframe)[^>]*\s(src|href)\s*=""", page, re.I)
    assert not re.search(r"\bimport\s*\(|\bfetch\s*\(|XMLHttpRequest|@import|url\(", page)
    assert page.count("<script") == 3  # the data, three.js, the viewer: all inline


def test_a_100_step_view_is_small(pivot: Trajectory, tmp_path: Path) -> None:
    path = write_html(pivot, tmp_path / "pivot.html")
    size = path.stat().st_size
    assert 500_000 < size < 1_500_000  # three.js is 0.58 MB of it
    assert path.read_text(encoding="utf-8").startswith("<!DOCTYPE html>")


def test_the_vendored_three_is_the_pinned_release_with_its_licence() -> None:
    three = asset("three.min.js")
    pinned = json.loads((ROOT / "tools" / "three" / "package.json").read_text())["devDependencies"]["three"]
    assert three.startswith(f"/*! three.js r{pinned.split('.')[1]} (npm three@{pinned})")
    assert f'"{pinned.split(".")[1]}"' in three  # THREE.REVISION
    assert asset("three-LICENSE").startswith("The MIT License")
    for name in ("three.min.js", "viewer.js"):
        assert not re.search(r"</script|<!--", asset(name), re.I)


HOSTILE = "</script><script>alert(1)</script><!--&"


def hostile_run() -> Trajectory:
    """A run whose robot and task names (free text in their files) try to end the page's script."""
    from ccmc.spec.task import TaskSpec
    from ccmc.task_file import Task

    spec = TaskSpec.model_validate(
        {"name": HOSTILE, "command": "tool", "objectives": [{"frame": "tool", "target": "command", "weights": "H"}]}
    )
    text = f"""
name: "{HOSTILE}"
joints:
  d1: {{lower: -10, upper: 10}}
  j2: {{lower: -1, upper: 1}}
chain:
  - tz: d1
  - ry: j2
  - tz: 50
frames:
  tool: {{after: end}}
"""
    robot = build_robot(validate(RobotSpec, parse_source(text, "hostile.yaml")))
    return simulate(robot, Task.from_spec(spec), steps=2, command=[0, 0, 0.1, 0, 0, 0])


def test_names_from_files_cannot_break_out_of_the_page(tmp_path: Path) -> None:
    run = hostile_run()
    region = Region(HOSTILE, "sphere", "out", np.eye(4), size=(1,))
    page = write_html(run, tmp_path / "x.html", regions=[region]).read_text()
    assert HOSTILE not in page and "alert(1)</script>" not in page
    assert page.count("</script>") == 3 and "<!--" not in page
    data = embedded(page)
    assert data["title"] == f"{HOSTILE} on {HOSTILE}" and data["regions"][0]["name"] == HOSTILE
    assert "&lt;/script&gt;" in page.split("<title>")[1].split("</title>")[0]


def test_write_html_is_whole_or_nothing(pivot: Trajectory, tmp_path: Path) -> None:
    from ccmc.output import OutputError, Outputs

    target = tmp_path / "view.html"
    target.write_text("previous")
    with pytest.raises(RuntimeError), Outputs() as outs:
        write_html(pivot, target, outputs=outs)
        raise RuntimeError("a failure before the commit")
    assert target.read_text() == "previous" and sorted(p.name for p in tmp_path.iterdir()) == ["view.html"]
    with pytest.raises(OutputError, match="is a directory"):
        write_html(pivot, tmp_path)


def test_frames_a_robot_lacks_are_refused_unless_default(pivot: Trajectory) -> None:
    with pytest.raises(InputError, match="frame 'eye' does not exist"):
        scene_from_trajectory(pivot, camera_frame="eye")
    scene = scene_from_trajectory(hostile_run())  # no camera, no gaze frame: the defaults are not drawn
    assert scene.camera_frame is None and scene.gaze_frame is None


def test_grid_squares_are_round_numbers() -> None:
    assert [grid_step(r) for r in (131.2, 503.5, 10.0, 0.01, 2e4)] == [50.0, 200.0, 2.0, 0.002, 5000.0]


def test_a_view_holds_a_bounded_number_of_poses_and_faces(pivot: Trajectory, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("ccmc.view.scene.MAX_VIEW_POSES", 1000)
    with pytest.raises(InputError, match=r"the view would hold 101 states x 19 drawn frames, more than 1000 poses"):
        scene_from_trajectory(pivot)
    monkeypatch.undo()
    monkeypatch.setattr("ccmc.view.regions.MAX_REGION_FACES", 6)
    two = [Region(f"t{i}", "mesh", "out", np.eye(4), vertices=TETRA[0], faces=TETRA[1]) for i in range(2)]
    with pytest.raises(InputError, match="more than 6 mesh faces together"):
        scene_from_trajectory(pivot, regions=two)
