"""COLMAP <-> artraj conventions: the same 3D point lands on the same pixel, 0.5 px apart."""

import numpy as np
import pycolmap
import pytest
from scipy.spatial.transform import Rotation

from artraj.core.camera import CameraTrack, Intrinsics
from artraj.sfm.conventions import MODELS, artraj_to_colmap, colmap_to_artraj

PARAMS = {
    "SIMPLE_PINHOLE": [800.0, 322.0, 241.0],
    "PINHOLE": [800.0, 790.0, 322.0, 241.0],
    "SIMPLE_RADIAL": [800.0, 322.0, 241.0, -0.08],
    "RADIAL": [800.0, 322.0, 241.0, -0.08, 0.02],
    "OPENCV": [800.0, 790.0, 322.0, 241.0, -0.08, 0.02, 0.001, -0.002],
    "FULL_OPENCV": [800.0, 790.0, 322.0, 241.0, -0.08, 0.02, 0.001, -0.002, 0.003, 0.0, 0.0, 0.0],
}


def _colmap_pose(rng):
    q = Rotation.random(random_state=rng.integers(1 << 31)).as_quat()  # x, y, z, w as pycolmap
    return pycolmap.Rigid3d(pycolmap.Rotation3d(q), rng.normal(size=3))


def _points_in_view(pose: pycolmap.Rigid3d, rng, n=50):
    """World points 2-6 m in front of the camera, inside a 30 degree cone."""
    X_cam = np.column_stack([rng.uniform(-0.25, 0.25, (n, 2)), np.ones(n)]) * rng.uniform(2, 6, (n, 1))
    return np.array([pose.inverse() * x for x in X_cam])


@pytest.mark.parametrize("model", MODELS)
def test_projection_matches_colmap(model):
    rng = np.random.default_rng(1)
    cam = pycolmap.Camera.create_from_model_name(1, model, 800.0, 640, 480)
    cam.params = PARAMS[model]
    poses = [_colmap_pose(rng) for _ in range(3)]
    M = np.stack([p.matrix() for p in poses])
    T, intr = colmap_to_artraj(M, model, np.asarray(cam.params), cam.width, cam.height)
    track = CameraTrack(intr, T, units="unknown")
    X = np.stack([_points_in_view(p, rng) for p in poses])
    uv_ours = track.project(X)
    uv_colmap = np.stack([[cam.img_from_cam(p * x) for x in Xf] for p, Xf in zip(poses, X)])
    assert np.abs(uv_ours - (uv_colmap - 0.5)).max() < 1e-6
    assert np.allclose(T[:, 3], [0, 0, 0, 1]) and np.allclose(T[:, :3, :], M)


@pytest.mark.parametrize("model", MODELS)
def test_rescaled_camera_matches_colmap_rescale(model):
    """SfM on half-size frames, intrinsics wanted at the keypoints' full size."""
    rng = np.random.default_rng(2)
    small = pycolmap.Camera.create_from_model_name(1, model, 400.0, 480, 270)
    small.params = np.asarray(PARAMS[model]) * np.r_[np.full(_n_intrinsic(model), 0.5), np.ones(len(PARAMS[model]) - _n_intrinsic(model))]
    pose = _colmap_pose(rng)
    _, intr = colmap_to_artraj(pose.matrix()[None], model, np.asarray(small.params), 480, 270, image_size=(960, 540))
    big = pycolmap.Camera(small.todict())
    big.rescale(960, 540)
    X = _points_in_view(pose, rng)
    T = np.r_[pose.matrix(), [[0, 0, 0, 1]]][None]
    uv = CameraTrack(intr, T, units="unknown").project(X[None])[0]
    uv_colmap = np.array([big.img_from_cam(pose * x) for x in X]) - 0.5
    assert (intr.width, intr.height) == (960, 540)
    assert np.abs(uv - uv_colmap).max() < 1e-6


def _n_intrinsic(model):
    return {"SIMPLE_PINHOLE": 3, "SIMPLE_RADIAL": 3, "RADIAL": 3}.get(model, 4)


@pytest.mark.parametrize("dist", [np.zeros(5), np.array([-0.1, 0.03, 0.001, 0.002, 0.0]),
                                  np.array([-0.1, 0.03, 0.001, 0.002, 0.01])])
def test_round_trip(dist):
    K = np.array([[900.0, 0, 479.5], [0, 905.0, 269.5], [0, 0, 1]])
    intr = Intrinsics(960, 540, K, dist)
    model, params = artraj_to_colmap(intr)
    assert params[2] == pytest.approx(480.0) and params[3] == pytest.approx(270.0)  # COLMAP's centre: +0.5
    _, back = colmap_to_artraj(np.zeros((3, 4)), model, params, 960, 540)
    assert np.allclose(back.K, K, atol=1e-12) and np.allclose(back.dist, dist, atol=1e-15)


def test_bad_input_is_refused():
    with pytest.raises(ValueError, match="not supported"):
        colmap_to_artraj(np.zeros((3, 4)), "FISHEYE", [1, 2, 3], 10, 10)
    with pytest.raises(ValueError, match="parameters for PINHOLE"):
        colmap_to_artraj(np.zeros((3, 4)), "PINHOLE", [1, 2, 3], 10, 10)
    with pytest.raises(ValueError, match="k4..k6"):
        colmap_to_artraj(np.zeros((3, 4)), "FULL_OPENCV", [1, 1, 5, 5, 0, 0, 0, 0, 0, 0.1, 0, 0], 10, 10)
    with pytest.raises(ValueError, match="aspect ratio"):
        colmap_to_artraj(np.zeros((3, 4)), "PINHOLE", [1, 1, 5, 5], 10, 10, image_size=(20, 10))
    with pytest.raises(ValueError, match="skew"):
        artraj_to_colmap(Intrinsics(10, 10, np.array([[5.0, 1.0, 5], [0, 5, 5], [0, 0, 1]])))
