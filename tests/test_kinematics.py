"""Forward kinematics and body Jacobians (ccmc/kinematics/chain.py through ccmc.Robot)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from shipped import robot as shipped_robot

from ccmc import Robot, load_robot
from ccmc.kinematics import frame_map

# Central differences with H_MM / H_RAD: truncation ~ h^2 |f'''| ~ 1e-12 * 200 mm and rounding
# ~ eps * 200 mm / h ~ 4e-8, both far inside the tolerance below.
H = 1e-6
RTOL = 1e-6
"""Jacobian vs finite differences: |J - J_fd| <= RTOL * max(1, max |J|), entry by entry."""
N_CONFIGS = 24


# -- an independent PLRCM, written out by hand from eq. (23)-(25) (no ccmc code) ------------


def Tx(d: float) -> np.ndarray:  # noqa: N802  (the paper's T(x, d), R(x, t))
    return np.array([[1, 0, 0, d], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], dtype=float)


def Ty(d: float) -> np.ndarray:  # noqa: N802  (the paper's T(x, d), R(x, t))
    return np.array([[1, 0, 0, 0], [0, 1, 0, d], [0, 0, 1, 0], [0, 0, 0, 1]], dtype=float)


def Tz(d: float) -> np.ndarray:  # noqa: N802  (the paper's T(x, d), R(x, t))
    return np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, d], [0, 0, 0, 1]], dtype=float)


def Rx(t: float) -> np.ndarray:  # noqa: N802  (the paper's T(x, d), R(x, t))
    c, s = math.cos(t), math.sin(t)
    return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1]])


def Ry(t: float) -> np.ndarray:  # noqa: N802  (the paper's T(x, d), R(x, t))
    c, s = math.cos(t), math.sin(t)
    return np.array([[c, 0, s, 0], [0, 1, 0, 0], [-s, 0, c, 0], [0, 0, 0, 1]])


def Rz(t: float) -> np.ndarray:  # noqa: N802  (the paper's T(x, d), R(x, t))
    c, s = math.cos(t), math.sin(t)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])


DEG = math.pi / 180.0


def plrcm_by_hand(q: np.ndarray, camera_tilt_deg: float = 150.0) -> dict[str, np.ndarray]:
    """bTe, bTc, bTg of eq. (23)-(25), one elementary 4x4 matrix at a time."""
    d1, d2, d3, t4, t5, d6, t7, t8 = q
    b_T_e = Tx(d1) @ Ty(d2) @ Tz(d3) @ Rx(t4) @ Ry(t5) @ Rx(-31 * DEG) @ Tz(d6) @ Rz(t7)
    e_T_c = Tz(-165.464) @ Rx(camera_tilt_deg * DEG)  # eq. (24)
    b_T_c = b_T_e @ e_T_c @ Rz(t8)
    c_T_g = Tz(30.0) @ Ry(180 * DEG)  # eq. (25)
    return {"tool": b_T_e, "camera": b_T_c, "gaze": b_T_c @ c_T_g}


def random_configs(robot: Robot, count: int = N_CONFIGS, seed: int = 20240601) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.uniform(robot.lower, robot.upper, size=(count, robot.n))


def fd_jacobian(robot: Robot, q: np.ndarray, frame: str, h: float = H) -> np.ndarray:
    """Body Jacobian by central differences: D = inv(T) (T(q + h e_i) - T(q - h e_i)) / 2h."""
    T_inv = np.linalg.inv(robot.fk(q, frame))
    J = np.empty((6, robot.n))
    for i in range(robot.n):
        step = np.zeros(robot.n)
        step[i] = h
        D = T_inv @ (robot.fk(q + step, frame) - robot.fk(q - step, frame)) / (2 * h)
        J[:3, i] = D[:3, 3]
        J[3:, i] = D[2, 1], D[0, 2], D[1, 0]
    return J


def assert_jacobian_matches_fd(robot: Robot, q: np.ndarray, frame: str) -> None:
    J = robot.jacobian(q, frame)
    J_fd = fd_jacobian(robot, q, frame)
    scale = max(1.0, float(np.abs(J).max()))
    err = np.abs(J - J_fd).max()
    assert err <= RTOL * scale, f"{robot.name}.{frame} at q={q.tolist()}: max |J - J_fd| = {err:.3g}"


# -- home pose -------------------------------------------------------------------------------


def test_home_pose_gaze_matches_paper_numbers(plrcm: Robot) -> None:
    T = plrcm.fk(np.zeros(8), "gaze")
    np.testing.assert_allclose(T[:3, 3], [0.0, -111.459, -156.375], atol=5e-4)
    np.testing.assert_allclose(T[:3, 2], [0.0, 0.875, 0.485], atol=5e-4)


def test_home_pose_derived_by_hand(plrcm: Robot) -> None:
    # At q = 0: bTg = R(x, -31) T(z, -165.464) R(x, 150) T(z, 30) R(y, 180). Rotations about x
    # keep the x component 0 and map (0, 0, z) to (0, -z sin a, z cos a); R(x,-31) R(x,150) =
    # R(x, 119). So the origin is R(x,-31) (0,0,-165.464) + R(x,119) (0,0,30) and the z-axis is
    # R(x, 119) R(y, 180) e_z = R(x, 119) (0, 0, -1).
    a, b = -31 * DEG, 119 * DEG
    origin = np.array(
        [0.0, 165.464 * math.sin(a) - 30 * math.sin(b), -165.464 * math.cos(a) + 30 * math.cos(b)]
    )
    z_axis = np.array([0.0, math.sin(b), -math.cos(b)])
    assert origin.round(3).tolist() == [0.0, -111.459, -156.375]
    assert z_axis.round(3).tolist() == [0.0, 0.875, 0.485]
    T = plrcm.fk(np.zeros(8), "gaze")
    np.testing.assert_allclose(T[:3, 3], origin, atol=1e-9)
    np.testing.assert_allclose(T[:3, 2], z_axis, atol=1e-12)
    np.testing.assert_allclose(T, plrcm_by_hand(np.zeros(8))["gaze"], atol=1e-12)


def test_fk_matches_hand_written_chain_at_random_q(plrcm: Robot) -> None:
    for q in random_configs(plrcm):
        by_hand = plrcm_by_hand(q)
        for frame in ("tool", "camera", "gaze"):
            np.testing.assert_allclose(plrcm.fk(q, frame), by_hand[frame], rtol=0, atol=1e-10)


def test_home_is_zero_and_fk_is_rigid(plrcm: Robot) -> None:
    assert plrcm.home.tolist() == [0.0] * 8
    for q in random_configs(plrcm, 5):
        for frame in plrcm.frames:
            T = plrcm.fk(q, frame)
            np.testing.assert_allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-14)
            assert T[3].tolist() == [0.0, 0.0, 0.0, 1.0]
            assert np.linalg.det(T[:3, :3]) == pytest.approx(1.0, abs=1e-14)


# -- Jacobians against finite differences ------------------------------------------------------


@pytest.mark.parametrize("robot_name", ["plrcm", "plrcm-distal", "plrcm-0deg"])
def test_every_frame_jacobian_matches_finite_differences(robot_name: str) -> None:
    robot = shipped_robot(robot_name)
    for q in random_configs(robot):
        for frame in robot.frames:
            assert_jacobian_matches_fd(robot, q, frame)


ODD_ROBOT = """
# joints declared out of chain order; prismatic runs broken by rotations; a frame inside a
# run of prismatic joints, one at the base, one at the end with a tail; a revolute joint
# after prismatic joints along other axes; constants between joints
constants: {tilt: 20 deg}
joints:
  r3: {lower: -pi, upper: pi}
  p1: {lower: -50, upper: 50}
  p2: {lower: -50, upper: 50}
  r1: {lower: -2, upper: 2}
  p3: {lower: -50, upper: 50}
  r2: {lower: -2, upper: 2}
  p4: {lower: 0, upper: 80}
chain:
  - rz: 0.3
  - tx: p1
  - tz: 12.5
  - ty: p2
  - rx: r1
  - tx: 40
  - ry: tilt
  - tz: p3
  - ty: 5
  - tz: p4
  - rz: r2
  - tx: 10
  - ry: r3
  - tz: 25
  - rx: 90 deg
frames:
  world: {after: base, offset: [{tx: 1}, {rz: 0.2}]}
  mid: {after: p1}
  carrier: {after: p4, offset: [{ty: 3}]}
  wrist: {after: r2}
  tip: {after: end, offset: [{tz: 7}, {ry: 180 deg}]}
"""


def test_odd_chain_jacobians_match_finite_differences(tmp_path: Path) -> None:
    path = tmp_path / "odd.yaml"
    path.write_text(ODD_ROBOT)
    robot = load_robot(path)
    assert robot.joint_names == ("r3", "p1", "p2", "r1", "p3", "r2", "p4")
    assert robot.prismatic.tolist() == [False, True, True, False, True, False, True]
    for q in random_configs(robot):
        for frame in robot.frames:
            assert_jacobian_matches_fd(robot, q, frame)
    J = robot.jacobian(random_configs(robot, 1)[0], "mid")
    # only p1 (and nothing after it) moves 'mid'; base frames do not move at all
    assert np.count_nonzero(np.abs(J).sum(axis=0)) == 1
    assert not robot.jacobian(np.zeros(7), "world").any()
    np.testing.assert_allclose(robot.fk(np.zeros(7), "world")[:3, 3], [1.0, 0.0, 0.0])


def test_jacobian_maps_small_motions(plrcm: Robot) -> None:
    # eq. (22): the body displacement of the gaze frame is J dq to first order
    from ccmc.kinematics import pose_displacement

    rng = np.random.default_rng(7)
    q = random_configs(plrcm, 1)[0]
    dq = rng.normal(size=8) * 1e-4
    dx = pose_displacement(plrcm.fk(q, "gaze"), plrcm.fk(q + dq, "gaze"))
    np.testing.assert_allclose(dx, plrcm.jacobian(q, "gaze") @ dq, atol=1e-6)


def test_fk_jacobian_and_kinematics_agree_with_fk_and_jacobian(plrcm: Robot) -> None:
    q = random_configs(plrcm, 1)[0]
    T, J = plrcm.fk_jacobian(q, "gaze")
    assert np.array_equal(T, plrcm.fk(q, "gaze"))
    assert np.array_equal(J, plrcm.jacobian(q, "gaze"))
    kin = plrcm.kinematics(q)
    assert list(kin) == ["tool", "camera", "gaze"]
    for frame, (T_f, J_f) in kin.items():
        assert np.array_equal(T_f, plrcm.fk(q, frame))
        assert np.array_equal(J_f, plrcm.jacobian(q, frame))
    assert list(plrcm.kinematics(q, ["gaze"])) == ["gaze"]


def test_results_are_fresh_arrays(plrcm: Robot) -> None:
    q0, q1 = random_configs(plrcm, 2)
    T0, J0 = plrcm.fk_jacobian(q0, "gaze")
    kept_T, kept_J = T0.copy(), J0.copy()
    plrcm.fk_jacobian(q1, "gaze")
    plrcm.kinematics(q1)
    assert np.array_equal(T0, kept_T) and np.array_equal(J0, kept_J)
    T0[:] = 0.0  # writing to a result does not touch the robot
    assert np.array_equal(plrcm.fk(q0, "gaze"), kept_T)


def test_q_is_not_modified_and_lists_are_accepted(plrcm: Robot) -> None:
    q = random_configs(plrcm, 1)[0]
    before = q.copy()
    T = plrcm.fk(q, "gaze")
    assert np.array_equal(q, before)
    assert np.array_equal(plrcm.fk(q.tolist(), "gaze"), T)


# -- eq. (14)-(15) ---------------------------------------------------------------------------


def test_frame_map_gives_the_gaze_jacobian_from_the_camera_jacobian(plrcm: Robot) -> None:
    c_T_g = Tz(30.0) @ Ry(math.pi)  # gaze = camera * T(z, 30) R(y, 180), eq. (25)
    for q in random_configs(plrcm):
        mapped = frame_map(c_T_g) @ plrcm.jacobian(q, "camera")
        np.testing.assert_allclose(mapped, plrcm.jacobian(q, "gaze"), rtol=0, atol=1e-10)


def test_frame_map_gives_camera_and_gaze_from_the_tool_jacobian(plrcm: Robot) -> None:
    # eq. (14) with {e} = tool: exact for every joint before the tool; theta8 moves the
    # camera but not the tool, so its column is the only one the map cannot produce.
    for q in random_configs(plrcm):
        T_tool, J_tool = plrcm.fk_jacobian(q, "tool")
        for frame in ("camera", "gaze"):
            T_f, J_f = plrcm.fk_jacobian(q, frame)
            mapped = frame_map(np.linalg.inv(T_tool) @ T_f) @ J_tool
            np.testing.assert_allclose(mapped[:, :7], J_f[:, :7], rtol=0, atol=1e-10)
            assert not J_tool[:, 7].any()


# -- the other PLRCM files -------------------------------------------------------------------


def test_distal_robot_has_five_free_axes_and_the_same_fk(plrcm: Robot, distal: Robot) -> None:
    assert distal.n_free == 5
    assert distal.redundant is False
    assert plrcm.n_free == 8 and plrcm.redundant is True
    assert distal.n == 8 and distal.joint_names == plrcm.joint_names
    assert distal.lock == {"d1": 1e-4, "d2": 1e-4, "d3": 1e-4}
    assert distal.locked.tolist() == [True] * 3 + [False] * 5
    assert distal.frames == plrcm.frames
    assert np.array_equal(distal.lower, plrcm.lower) and np.array_equal(distal.upper, plrcm.upper)
    for q in random_configs(plrcm):
        for frame in plrcm.frames:
            assert np.array_equal(distal.fk(q, frame), plrcm.fk(q, frame))
            assert np.array_equal(distal.jacobian(q, frame), plrcm.jacobian(q, frame))


def test_zero_degree_scope_differs_only_in_the_camera_calibration(plrcm: Robot) -> None:
    zero = shipped_robot("plrcm-0deg")
    assert zero.name == "plrcm-0deg"
    assert zero.joint_names == plrcm.joint_names and zero.frames == plrcm.frames
    assert zero.n_free == 8
    c_T_c0 = Rx(30 * DEG)  # R(x, 150)^-1 R(x, 180): the only difference, fixed in the camera frame
    for q in random_configs(plrcm):
        assert np.array_equal(zero.fk(q, "tool"), plrcm.fk(q, "tool"))
        np.testing.assert_allclose(zero.fk(q, "camera"), plrcm_by_hand(q, 180.0)["camera"], atol=1e-10)
        np.testing.assert_allclose(zero.fk(q, "gaze"), plrcm_by_hand(q, 180.0)["gaze"], atol=1e-10)
        # the camera rotation stage turns about the camera's view axis, which is now the tool axis
        np.testing.assert_allclose(zero.fk(q, "camera")[:3, 2], -plrcm.fk(q, "tool")[:3, 2], atol=1e-12)
    # at theta8 = 0 the camera frames differ by R(x, 30) about the camera's own x-axis
    q = np.zeros(8)
    q[:7] = random_configs(plrcm, 1)[0][:7]
    np.testing.assert_allclose(plrcm.fk(q, "camera") @ c_T_c0, zero.fk(q, "camera"), atol=1e-12)


def random_robot_yaml(rng: np.random.Generator) -> tuple[str, list[tuple[str, str | float]]]:
    """A random chain (YAML) and its elements, to build the same FK by hand."""
    elements: list[tuple[str, str | float]] = []
    joints: list[str] = []
    # mostly translations, so that runs of prismatic joints (which the chain merges) are common
    weights = [0.22, 0.22, 0.22, 0.11, 0.11, 0.12]
    for _ in range(int(rng.integers(1, 12))):
        kind = str(rng.choice(["tx", "ty", "tz", "rx", "ry", "rz"], p=weights))
        if rng.random() < 0.6:
            name = f"j{len(joints)}"
            joints.append(name)
            elements.append((kind, name))
        else:
            value = rng.uniform(-2, 2) if kind[0] == "r" else rng.uniform(-50, 50)
            elements.append((kind, round(float(value), 6)))
    if not joints:
        joints.append("j0")
        elements.append(("rz", "j0"))
    order = list(rng.permutation(joints))  # declared in another order than the chain's
    lines = ["joints:"]
    for name in order:
        lines.append(f"  {name}: {{lower: -1.5, upper: 1.5}}")
    lines.append("chain:")
    lines += [f"  - {{{kind}: {value}}}" for kind, value in elements]
    lines.append("frames:")
    for k, name in enumerate(joints):
        if rng.random() < 0.3:  # frames cut the chain's groups: only on some joints
            lines.append(f"  f{k}: {{after: {name}}}")
    lines.append("  tip: {after: end, offset: [{tz: 5}, {rx: 0.7}]}")
    return "\n".join(lines) + "\n", elements


def test_random_chains_match_a_hand_built_product_and_finite_differences(tmp_path: Path) -> None:
    elementary_by_hand = {"tx": Tx, "ty": Ty, "tz": Tz, "rx": Rx, "ry": Ry, "rz": Rz}
    rng = np.random.default_rng(99)
    merged = 0
    for case in range(40):
        text, elements = random_robot_yaml(rng)
        path = tmp_path / f"random{case}.yaml"
        path.write_text(text)
        robot = load_robot(path)
        merged += robot.n - robot.chain.n_groups
        for q in random_configs(robot, 3, seed=case):
            values = dict(zip(robot.joint_names, q, strict=True))
            T = np.eye(4)
            expected = {}
            for kind, value in elements:
                T = T @ elementary_by_hand[kind](values[value] if isinstance(value, str) else value)
                if isinstance(value, str):
                    expected["f" + value[1:]] = T  # frame fk sits after joint jk
            expected["tip"] = T @ Tz(5) @ Rx(0.7)
            for frame in robot.frames:
                np.testing.assert_allclose(robot.fk(q, frame), expected[frame], rtol=0, atol=1e-9, err_msg=text)
                assert_jacobian_matches_fd(robot, q, frame)
    assert merged >= 10  # the cases exercise joints that share one group transform


def test_plrcm_chain_is_five_groups(plrcm: Robot) -> None:
    # [d1 d2 d3] [theta4] [theta5] [d6 theta7] [theta8]: 5 transforms, 4 products per FK
    assert plrcm.chain.n_groups == 5
