"""Stationary-camera detection on rendered planes: a held camera is stationary, a sliding one is not."""

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from artraj.core.camera import CameraTrack
from artraj.sfm.stationary import StationaryOptions, check_stationary
from tests.sfm.planes_scene import camera_path, planes, render

W, H = 480, 270


def _loader(cams, scene):
    def load(f):
        return cv2.cvtColor(render(cams, scene, f), cv2.COLOR_BGR2GRAY), None
    return load


def _held(n, jitter_deg, rng):
    """A still camera with a small random rotation per frame (hand-held), 1 cm wobble."""
    base = camera_path(n, W, H, moving=False)
    T = base.T_cam_world.copy()
    for f in range(1, n):
        dR = Rotation.from_rotvec(rng.normal(size=3) * np.radians(jitter_deg)).as_matrix()
        c = -T[f, :3, :3].T @ T[f, :3, 3] + rng.normal(size=3) * 0.01
        T[f, :3, :3] = dR @ T[f, :3, :3]
        T[f, :3, 3] = -T[f, :3, :3] @ c
    return CameraTrack(base.intrinsics, T)


def test_held_camera_is_stationary():
    rng = np.random.default_rng(0)
    scene = planes(rng)
    cams = _held(21, 0.3, rng)
    c = check_stationary(cams.n_frames, _loader(cams, scene), StationaryOptions(step=4))
    assert c.stationary, c.reason
    # 0.3 deg per axis at f = 416 px moves the view by a few pixels; 1 cm of wobble, little parallax
    assert 0.5 < c.motion_px < c.threshold_px
    assert c.parallax_px < c.parallax_threshold_px


def test_sliding_camera_is_not_stationary():
    rng = np.random.default_rng(0)
    scene = planes(rng)
    cams = camera_path(21, W, H, moving=True)  # 1.2 m sideways over 21 frames
    c = check_stationary(cams.n_frames, _loader(cams, scene), StationaryOptions(step=4))
    assert not c.stationary
    assert not np.isfinite(c.motion_px) or c.parallax_px > c.parallax_threshold_px or c.motion_px > c.threshold_px
