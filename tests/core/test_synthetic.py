"""Synthetic scenes: camera paths, projection, noise and gaps."""


import numpy as np
import pytest

from artraj.core.synthetic import DISTANCE_M, CameraKind, SceneOptions, make_scene
from artraj.pipeline.mocap import load_mocap
from tests.paths import WALK_CLIP

CLIP = WALK_CLIP


@pytest.fixture(scope="module")
def walk():
    return load_mocap(CLIP)


@pytest.mark.parametrize("kind", list(CameraKind))
def test_camera_paths(walk, kind):
    sc = make_scene(walk, np.random.default_rng(0), SceneOptions(camera=kind, start_frame=60, jitter=False))
    C = sc.cameras.centers_world()
    pelvis = sc.motion.joint("pelvis")
    dist = np.linalg.norm((C - pelvis)[:, [0, 2]], axis=1)
    if kind.moving:
        assert abs(np.median(dist) - DISTANCE_M[kind]) < 0.5
        travel = np.linalg.norm(C[-1] - C[0])
        assert travel > 2.0
    else:
        assert np.ptp(C, axis=0).max() < 1e-9
        assert abs(np.linalg.norm((C[0] - pelvis.mean(0))[[0, 2]]) - DISTANCE_M[kind]) < 0.1
    # the floor is y = 0 and the camera is at eye height
    ankles = sc.motion.positions_world[:, [13, 14], 1]
    assert 0.0 < np.percentile(ankles, 2) < 0.15
    assert np.allclose(C[:, 1], 1.5)


def test_keypoints_are_projections_within_the_noise(walk):
    opts = SceneOptions(camera=CameraKind.ORBIT90, noise_px=2.0, missing=0.0, start_frame=60)
    sc = make_scene(walk, np.random.default_rng(3), opts)
    uv = sc.cameras.project(sc.motion.positions_world)
    d = sc.keypoints.points_px - uv
    ok = np.isfinite(d[..., 0])
    assert ok.mean() > 0.95
    assert abs(np.std(d[ok]) - 2.0) < 0.1
    s = sc.keypoints.scores[ok]
    assert s.min() >= 0 and s.max() <= 1


def test_missing_rate_and_bursts(walk):
    opts = SceneOptions(camera=CameraKind.STATIONARY_FAR, missing=0.10, start_frame=60)
    sc = make_scene(walk, np.random.default_rng(5), opts)
    miss = ~sc.keypoints.seen
    assert 0.07 < miss.mean() < 0.14
    runs = [np.diff(np.flatnonzero(np.diff(np.r_[0, m.astype(int), 0]))).max(initial=0) for m in miss.T]
    assert max(runs) >= 4  # bursts exist


def test_deterministic_for_a_seed(walk):
    a = make_scene(walk, np.random.default_rng(7), SceneOptions())
    b = make_scene(walk, np.random.default_rng(7), SceneOptions())
    np.testing.assert_array_equal(a.keypoints.points_px, b.keypoints.points_px)
    np.testing.assert_array_equal(a.cameras.T_cam_world, b.cameras.T_cam_world)


def test_resample_changes_rate(walk):
    sc = make_scene(walk, np.random.default_rng(0), SceneOptions(fps=24.0, n_frames=48))
    assert sc.motion.n_frames == 48 and sc.keypoints.fps == 24.0


def test_synth_command_writes_a_run_folder(tmp_path):
    from artraj.pipeline.cli import main
    from artraj.pipeline.formats import RunFolder, read_cameras, read_keypoints2d, read_motion, read_root, read_skeleton

    out = tmp_path / "run"
    assert main(["synth", str(CLIP), "--camera", "walkby", "--frames", "30", "--out", str(out)]) == 0
    run = RunFolder(out)
    kp, cams = read_keypoints2d(run.keypoints2d), read_cameras(run.cameras)
    root, skel, truth = read_root(run.root_json), read_skeleton(run.skeleton), read_motion(run.truth_motion)
    assert kp.n_frames == cams.n_frames == root.n_frames == truth.n_frames == 30
    assert len(root.joints) == 6 and len(truth.joints) == 15
    assert np.all(np.isfinite(skel.lengths_m[1:]))


def test_synth_bad_size(tmp_path, capsys):
    from artraj.pipeline.cli import main

    assert main(["synth", str(CLIP), "--size", "big", "--out", str(tmp_path / "r")]) == 2
    assert "--size" in capsys.readouterr().err
