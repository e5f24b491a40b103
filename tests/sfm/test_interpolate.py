"""Poses of unregistered frames: SLERP rotations, linear centres, held ends."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from artraj.core.camera import CameraTrack, Intrinsics
from artraj.sfm.interpolate import fill_poses


def _pose(rotvec, center):
    R = Rotation.from_rotvec(rotvec).as_matrix()
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = -R @ np.asarray(center, float)
    return T


def test_midpoint_and_ends():
    T = np.full((12, 4, 4), np.nan)
    T[2] = _pose([0, 0, 0], [0, 0, 0])
    T[8] = _pose([0, np.radians(60), 0], [3, 0, 0])
    T[9] = _pose([0, np.radians(66), 0], [3, 1, 0])
    out, filled = fill_poses(T)
    assert filled.tolist() == [True, True, False, True, True, True, True, True, False, False, True, True]
    np.testing.assert_array_equal(out[[2, 8, 9]], T[[2, 8, 9]])
    # frame 5 is half way from 2 to 8: 30 degrees about y, centre (1.5, 0, 0)
    angle = np.degrees(Rotation.from_matrix(out[5, :3, :3]).as_rotvec())
    assert np.allclose(angle, [0, 30, 0], atol=1e-9)
    centers = CameraTrack(Intrinsics.from_fov(10, 10), out).centers_world()
    assert np.allclose(centers[5], [1.5, 0, 0], atol=1e-12)
    assert np.allclose(centers[3], [0.5, 0, 0], atol=1e-12)
    # before the first and after the last registered frame the pose is held
    np.testing.assert_allclose(out[0], T[2], atol=1e-12)
    np.testing.assert_allclose(out[11], T[9], atol=1e-12)


def test_single_pose_and_none():
    T = np.full((4, 4, 4), np.nan)
    T[1] = _pose([0.1, 0.2, 0.3], [1, 2, 3])
    out, filled = fill_poses(T)
    assert filled.sum() == 3 and np.allclose(out, T[1])
    with pytest.raises(ValueError, match="no frame has a pose"):
        fill_poses(np.full((3, 4, 4), np.nan))
