"""Elementary transforms, rotation vectors and the eq. (14)-(15) frame map (ccmc/kinematics/transforms.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ccmc.kinematics.transforms import (
    AXES,
    elementary,
    elementary_basis,
    frame_map,
    inverse,
    pose_displacement,
    rotation_from_vector,
    rotation_vector,
    skew,
)


def random_pose(rng: np.random.Generator) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = rotation_from_vector(rng.normal(size=3))
    T[:3, 3] = rng.normal(size=3) * 100.0
    return T


def test_elementary_matches_the_textbook_matrices() -> None:
    c, s = math.cos(0.3), math.sin(0.3)
    assert elementary("tx", 2.5)[:3, 3].tolist() == [2.5, 0.0, 0.0]
    assert elementary("ty", 2.5)[:3, 3].tolist() == [0.0, 2.5, 0.0]
    assert elementary("tz", 2.5)[:3, 3].tolist() == [0.0, 0.0, 2.5]
    np.testing.assert_array_equal(elementary("rx", 0.3)[:3, :3], [[1, 0, 0], [0, c, -s], [0, s, c]])
    np.testing.assert_array_equal(elementary("ry", 0.3)[:3, :3], [[c, 0, s], [0, 1, 0], [-s, 0, c]])
    np.testing.assert_array_equal(elementary("rz", 0.3)[:3, :3], [[c, -s, 0], [s, c, 0], [0, 0, 1]])
    for kind in AXES:
        assert elementary(kind, 0.3)[3].tolist() == [0.0, 0.0, 0.0, 1.0]


@pytest.mark.parametrize("kind", AXES)
def test_elementary_basis_reconstructs_the_transform(kind: str) -> None:
    A0, A1, A2 = elementary_basis(kind)
    for v in (-2.0, 0.0, 0.7, 3.0):
        a1, a2 = (v, 0.0) if kind[0] == "t" else (math.cos(v), math.sin(v))
        np.testing.assert_allclose(A0 + a1 * A1 + a2 * A2, elementary(kind, v), atol=1e-15)


def test_inverse_and_skew() -> None:
    rng = np.random.default_rng(3)
    for _ in range(10):
        T = random_pose(rng)
        np.testing.assert_allclose(inverse(T) @ T, np.eye(4), atol=1e-12)
        p, v = rng.normal(size=(2, 3))
        np.testing.assert_allclose(skew(p) @ v, np.cross(p, v), atol=1e-15)


def test_frame_map_is_eq_15_with_the_papers_cross_product_convention() -> None:
    # *J = [[R^T, R^T [p]], [0, R^T]] with [p] v = v x p (the paper's "right-handed" tensor)
    rng = np.random.default_rng(4)
    T = random_pose(rng)
    R, p = T[:3, :3], T[:3, 3]
    M = frame_map(T)
    np.testing.assert_allclose(M[:3, :3], R.T)
    np.testing.assert_allclose(M[3:, 3:], R.T)
    assert not M[3:, :3].any()
    for v in rng.normal(size=(5, 3)):
        np.testing.assert_allclose(M[:3, 3:] @ v, R.T @ np.cross(v, p), atol=1e-12)


def test_frame_map_matches_the_velocity_of_a_rigidly_attached_frame() -> None:
    # a body twist [v; w] of {e} moves {f} = {e} eTf with body twist *J [v; w]
    rng = np.random.default_rng(5)
    b_T_e, e_T_f = random_pose(rng), random_pose(rng)
    twist = rng.normal(size=6)
    h = 1e-7
    moved = np.eye(4)
    moved[:3, :3] = rotation_from_vector(h * twist[3:])
    moved[:3, 3] = h * twist[:3]
    dx = pose_displacement(b_T_e @ e_T_f, b_T_e @ moved @ e_T_f) / h
    np.testing.assert_allclose(dx, frame_map(e_T_f) @ twist, rtol=1e-5, atol=1e-5)


def test_frame_maps_compose() -> None:
    rng = np.random.default_rng(6)
    A, B = random_pose(rng), random_pose(rng)
    np.testing.assert_allclose(frame_map(A @ B), frame_map(B) @ frame_map(A), atol=1e-10)
    np.testing.assert_allclose(frame_map(np.eye(4)), np.eye(6))


@pytest.mark.parametrize(
    "angle", [0.0, 1e-12, 1e-8, 1e-7, 1e-3, 0.5, 2.0, math.pi - 1e-2, math.pi - 1e-4, math.pi - 1e-7]
)
def test_rotation_vector_round_trip(angle: float) -> None:
    rng = np.random.default_rng(8)
    for axis in rng.normal(size=(20, 3)):
        v = axis / np.linalg.norm(axis) * angle
        R = rotation_from_vector(v)
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-15)
        np.testing.assert_allclose(rotation_vector(R), v, rtol=0, atol=1e-13)


def test_rotation_vector_at_exactly_pi() -> None:
    for axis in (np.array([1.0, 0, 0]), np.array([0, 1.0, 1.0]) / math.sqrt(2), np.array([0.6, -0.8, 0])):
        v = rotation_vector(rotation_from_vector(axis * math.pi))
        assert np.linalg.norm(v) == pytest.approx(math.pi, abs=1e-12)
        assert min(np.abs(v - axis * math.pi).max(), np.abs(v + axis * math.pi).max()) < 1e-7


def test_pose_displacement_is_in_the_first_frame() -> None:
    rng = np.random.default_rng(9)
    T = random_pose(rng)
    local = elementary("tx", 3.0) @ elementary("rz", 0.25)
    np.testing.assert_allclose(pose_displacement(T, T @ local), [3.0, 0, 0, 0, 0, 0.25], atol=1e-12)
    np.testing.assert_allclose(pose_displacement(T, T), np.zeros(6), atol=1e-12)
