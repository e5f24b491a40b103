"""Pose errors after the similarity alignment: zero for a transformed copy, known for a perturbed one."""

import numpy as np
from scipy.spatial.transform import Rotation

from artraj.core.camera import CameraTrack, invert_rigid
from artraj.sfm.evaluate import pose_errors
from tests.sfm.planes_scene import camera_path


def _similar_copy(truth: CameraTrack, scale: float, rng) -> np.ndarray:
    """Poses of the same cameras in a world X' = (R X + t) / scale."""
    S = np.eye(4)
    S[:3, :3] = Rotation.random(random_state=int(rng.integers(1 << 31))).as_matrix()
    S[:3, 3] = rng.normal(size=3)
    T = truth.T_cam_world @ np.linalg.inv(S)  # cameras in the rotated, shifted world
    T[:, :3, 3] /= scale
    return T


def test_similar_copy_has_no_error():
    rng = np.random.default_rng(0)
    truth = camera_path(30, 320, 180)  # a straight path: centres alone cannot fix the rotation
    est = CameraTrack(truth.intrinsics, _similar_copy(truth, 7.0, rng), units="unknown")
    e = pose_errors(est, truth)
    assert e.median_rotation_deg < 1e-6 and np.nanmax(e.center_rel) < 1e-9
    assert abs(e.scale - 7.0) < 1e-9
    assert abs(e.path_length - 1.2 * np.hypot(1, 0.25)) < 1e-9


def test_perturbed_copy_reports_the_perturbation():
    rng = np.random.default_rng(1)
    truth = camera_path(30, 320, 180)  # as many +0.5 as -0.5: the best alignment is the true one
    T = _similar_copy(truth, 2.0, rng)
    # rotate every camera about its own centre by +-0.5 deg about its x axis, alternating
    for f in range(len(T)):
        dR = Rotation.from_rotvec([np.radians(0.5) * (-1) ** f, 0, 0]).as_matrix()
        W = invert_rigid(T[f])
        T[f, :3, :3] = dR @ T[f, :3, :3]
        T[f, :3, 3] = -T[f, :3, :3] @ W[:3, 3]
    e = pose_errors(CameraTrack(truth.intrinsics, T, units="unknown"), truth)
    assert abs(e.median_rotation_deg - 0.5) < 0.001
    assert np.nanmax(e.center_rel) < 1e-4  # centres were not moved; only the alignment's rotation tilts them
