"""Euler angles and forward kinematics: known answers, scipy agreement, invariants, bad input."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from artraj.core.kinematics import axis_rotation, euler_to_matrix, extrinsic_to_intrinsic, forward_kinematics

ORDERS = ["XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX", "ZXZ", "XY", "ZX", "Y"]


@pytest.mark.parametrize("order", ORDERS)
def test_euler_matches_scipy_intrinsic(order: str) -> None:
    rng = np.random.default_rng(0)
    a = rng.uniform(-180, 180, (200, len(order)))
    want = Rotation.from_euler(order, a, degrees=True).as_matrix()
    np.testing.assert_allclose(euler_to_matrix(a, order), want, atol=1e-12)


def test_euler_known_answers() -> None:
    x, y, z = np.eye(3)
    np.testing.assert_allclose(euler_to_matrix([90.0], "Z") @ x, y, atol=1e-15)
    np.testing.assert_allclose(euler_to_matrix([90.0], "X") @ y, z, atol=1e-15)
    np.testing.assert_allclose(euler_to_matrix([90.0], "Y") @ z, x, atol=1e-15)
    # Order matters: Rx(90) Ry(90) x = Rx(90) (-z) = y, Ry(90) Rx(90) x = -z.
    np.testing.assert_allclose(euler_to_matrix([90.0, 90.0], "XY") @ x, y, atol=1e-15)
    np.testing.assert_allclose(euler_to_matrix([90.0, 90.0], "YX") @ x, -z, atol=1e-15)


def test_euler_shapes_and_lowercase() -> None:
    a = np.zeros((4, 5, 3))
    assert euler_to_matrix(a, "zyx").shape == (4, 5, 3, 3)
    np.testing.assert_allclose(euler_to_matrix(a, "ZYX"), np.broadcast_to(np.eye(3), (4, 5, 3, 3)))


def test_extrinsic_is_intrinsic_reversed() -> None:
    rng = np.random.default_rng(1)
    a = rng.uniform(-180, 180, (50, 3))
    want = Rotation.from_euler("xyz", a, degrees=True).as_matrix()  # scipy lower case = extrinsic
    got = euler_to_matrix(a[:, ::-1], extrinsic_to_intrinsic("XYZ"))
    np.testing.assert_allclose(got, want, atol=1e-12)
    manual = axis_rotation(a[:, 2], "Z") @ axis_rotation(a[:, 1], "Y") @ axis_rotation(a[:, 0], "X")
    np.testing.assert_allclose(got, manual, atol=1e-12)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-720, 720), min_size=3, max_size=3), st.sampled_from(ORDERS[:6]))
def test_euler_is_a_rotation(angles: list[float], order: str) -> None:
    R = euler_to_matrix(np.array(angles), order)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)


@pytest.mark.parametrize("order", ["", "XYZX", "XQ"])
def test_euler_rejects_bad_order(order: str) -> None:
    with pytest.raises(ValueError, match="order"):
        euler_to_matrix(np.zeros(max(len(order), 1)), order)


def test_euler_rejects_wrong_angle_count() -> None:
    with pytest.raises(ValueError, match=r"expected \(\.\.\., 3\)"):
        euler_to_matrix(np.zeros((2, 2)), "ZYX")


def test_fk_chain_known_answer() -> None:
    # root at t, joint 1 one unit along x, joint 2 one unit along x of joint 1.
    parents = [-1, 0, 1]
    offsets = np.array([[0.0, 0, 0], [1, 0, 0], [1, 0, 0]])
    R = np.broadcast_to(np.eye(3), (2, 3, 3, 3)).copy()
    R[1, 0] = euler_to_matrix([90.0], "Z")  # frame 1: root turned 90 deg about z
    R[1, 1] = euler_to_matrix([90.0], "Z")  # and joint 1 another 90
    t = np.array([[0.0, 0, 0], [5, 0, 0]])
    pos, rot = forward_kinematics(parents, offsets, R, t)
    np.testing.assert_allclose(pos[0], [[0, 0, 0], [1, 0, 0], [2, 0, 0]], atol=1e-15)
    np.testing.assert_allclose(pos[1], [[5, 0, 0], [5, 1, 0], [4, 1, 0]], atol=1e-15)
    np.testing.assert_allclose(rot[1, 2], euler_to_matrix([180.0], "Z"), atol=1e-15)


def test_fk_per_frame_offsets_and_branching() -> None:
    parents = [-1, 0, 0]
    offsets = np.array([[[0.0, 0, 0], [1, 0, 0], [0, 2, 0]], [[0.0, 0, 0], [3, 0, 0], [0, 2, 0]]])
    R = np.broadcast_to(np.eye(3), (2, 3, 3, 3))
    pos, _ = forward_kinematics(parents, offsets, R)
    np.testing.assert_allclose(pos[:, 1, 0], [1, 3])
    np.testing.assert_allclose(pos[:, 2], [[0, 2, 0], [0, 2, 0]])


def test_fk_rejects_bad_input() -> None:
    R = np.broadcast_to(np.eye(3), (1, 2, 3, 3))
    with pytest.raises(ValueError, match="parents"):
        forward_kinematics([1, -1], np.zeros((2, 3)), R)
    with pytest.raises(ValueError, match="roots"):
        forward_kinematics([-1, -1], np.zeros((2, 3)), R)
    with pytest.raises(ValueError, match=r"offsets.shape"):
        forward_kinematics([-1, 0], np.zeros((3, 3)), R)
    with pytest.raises(ValueError, match=r"local_rotations.shape"):
        forward_kinematics([-1, 0], np.zeros((2, 3)), np.zeros((1, 2, 3)))


def test_rotation_onto_takes_a_onto_b_also_when_opposite():
    from artraj.core.kinematics import rotation_onto

    rng = np.random.default_rng(0)
    pairs = [tuple(rng.normal(size=(2, 3))) for _ in range(5)] + [((0, -1, 0), (0, 1, 0)), ((1, 0, 0), (-2, 0, 0))]
    for a, b in pairs:
        R = rotation_onto(a, b)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) > 0
        np.testing.assert_allclose(R @ (np.asarray(a) / np.linalg.norm(a)), np.asarray(b) / np.linalg.norm(b), atol=1e-12)
    np.testing.assert_allclose(rotation_onto((0, 0, 2), (0, 0, 1)), np.eye(3))
