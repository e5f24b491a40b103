"""The real-video development check: the Qualisys calibration reader, triangulation, the scores,
and (when ../shared/data/real is here) the four-view reference of Pose2Sim's demo."""

from __future__ import annotations

import importlib.util
import warnings

import numpy as np
import pytest

from artraj.core.camera import Intrinsics, look_at
from artraj.core.skeleton import JOINTS
from artraj.pipeline import pose2sim
from artraj.pipeline.errors import InputError
from artraj.pipeline.formats import read_intrinsics
from benchmarks import real as bench_real

#: cam A: 640 x 480 in a 700 x 500 sensor window starting at (10, 20); fx 800, fy 810, centre
#: (330, 260) on the sensor, all times 64; turned 90 degrees about the world z axis, at (1, 2, 3) m
QCA = """<?xml version='1.0' encoding='ASCII'?>
<calibration source="hand-written" type="regular">
  <cameras>
    <camera active="1" avg-residual="0.25" model="none" serial="camA" viewrotation="0">
      <fov_video bottom="499" left="10" right="649" top="20"/>
      <transform r11="0" r12="-1" r13="0" r21="1" r22="0" r23="0" r31="0" r32="0" r33="1"
                 x="1000" y="2000" z="3000"/>
      <intrinsic centerPointU="21120" centerPointV="16640" focalLengthU="51200" focalLengthV="51840"
                 radialDistortion1="-0.05" radialDistortion2="0.1" radialDistortion3="0"
                 skew="0" tangentalDistortion1="0.001" tangentalDistortion2="-0.002"/>
    </camera>
  </cameras>
</calibration>
"""


def test_qca_reader_scales_intrinsics_and_turns_the_axes(tmp_path):
    path = tmp_path / "Calib.qca.txt"
    path.write_text(QCA)
    (cam,) = pose2sim.read_qca(path)
    assert cam.name == "camA" and cam.avg_residual == 0.25
    assert (cam.intrinsics.width, cam.intrinsics.height) == (640, 480)
    # focal and centre / 64, the centre relative to the video window's corner (330 - 10, 260 - 20)
    np.testing.assert_allclose(cam.intrinsics.K, [[800, 0, 320], [0, 810, 240], [0, 0, 1]], atol=1e-12)
    np.testing.assert_allclose(cam.intrinsics.dist, [-0.05, 0.1, 0.001, -0.002, 0.0])
    # R = diag(1, -1, -1) M: Qualisys's camera looks along its -z with y up, OpenCV's along +z, y down
    M = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]])
    R = np.array([[0, -1, 0], [-1, 0, 0], [0, 0, -1.0]])
    np.testing.assert_allclose(cam.R_cam_world, R, atol=1e-12)
    np.testing.assert_allclose(cam.R_cam_world, np.diag([1, -1, -1]) @ M, atol=1e-12)
    np.testing.assert_allclose(cam.t_cam_world, -R @ [1, 2, 3], atol=1e-12)
    np.testing.assert_allclose(cam.center_world, [1, 2, 3], atol=1e-12)
    assert np.linalg.det(cam.R_cam_world) == pytest.approx(1.0)
    # a point 2 m down the optical axis (world -z from the camera) lands on the principal point
    np.testing.assert_allclose(cam.project(np.array([1.0, 2.0, 1.0])), [320, 240], atol=1e-9)
    # world x is camera -y (image up), world y camera -x (image left): 0.1 m at 2 m is 40 px / 40.5 px,
    # distorted (r^2 = 0.0025 there)
    xn = np.array([0.0, -0.05])
    from artraj.core.camera import distort

    expect = distort(xn, cam.intrinsics.dist) * [800, 810] + [320, 240]
    np.testing.assert_allclose(cam.project(np.array([1.1, 2.0, 1.0])), expect, atol=1e-9)
    # and back
    np.testing.assert_allclose(cam.normalised(expect), xn, atol=1e-9)
    # its intrinsics.json
    pose2sim.write_intrinsics_json(tmp_path / "intrinsics.json", cam)
    back = read_intrinsics(tmp_path / "intrinsics.json")
    np.testing.assert_allclose(back.K, cam.intrinsics.K)
    np.testing.assert_allclose(back.dist, cam.intrinsics.dist)
    # binning halves the pixels
    (binned,) = pose2sim.read_qca(path, binning_factor=2)
    assert binned.intrinsics.K[0, 0] == pytest.approx(400)


def test_qca_reader_refuses_what_it_cannot_read(tmp_path):
    path = tmp_path / "bad.qca.txt"
    path.write_text(QCA.replace(' focalLengthV="51840"', ""))
    with pytest.raises(InputError, match=r"camera\[0\]/intrinsic: no attribute 'focalLengthV'"):
        pose2sim.read_qca(path)
    path.write_text(QCA.replace('viewrotation="0"', 'viewrotation="90"'))
    with pytest.raises(InputError, match="viewrotation: '90', expected 0"):
        pose2sim.read_qca(path)
    path.write_text(QCA.replace('r33="1"', 'r33="-1"'))
    with pytest.raises(InputError, match="not a rotation"):
        pose2sim.read_qca(path)
    path.write_text("not xml")
    with pytest.raises(InputError, match="not XML"):
        pose2sim.read_qca(path)
    with pytest.raises(InputError, match="file not found"):
        pose2sim.read_qca(tmp_path / "missing.qca.txt")


def _ring(n_views: int = 4) -> list[pose2sim.CalibratedCamera]:
    """Cameras 4 m around the origin, 1.5 m up, looking at (0, 0, 1) (z up), with mild distortion."""
    K = np.array([[1500.0, 0, 539.5], [0, 1500.0, 959.5], [0, 0, 1]])
    cams = []
    for i in range(n_views):
        a = 2 * np.pi * i / n_views + 0.3
        T = look_at(np.array([4 * np.cos(a), 4 * np.sin(a), 1.5]), np.array([0, 0, 1.0]), np.array([0, 0, 1.0]))
        cams.append(pose2sim.CalibratedCamera(f"cam{i}", Intrinsics(1080, 1920, K, [-0.05, 0.12, 0.001, -0.001, 0]),
                                              T[:3, :3], T[:3, 3]))
    return cams


def test_triangulation_recovers_points_exactly_without_noise_and_closely_with():
    rng = np.random.default_rng(0)
    cams = _ring()
    X = rng.uniform([-0.4, -0.4, 0.1], [0.4, 0.4, 1.8], size=(50, 15, 3))
    px = np.stack([c.project(X) for c in cams])
    w = rng.uniform(0.3, 1.0, size=px.shape[:-1])
    est = pose2sim.triangulate(cams, px, w)
    assert np.max(np.linalg.norm(est - X, axis=-1)) < 1e-8
    assert np.max(pose2sim.reprojection_errors(cams, est, px)) < 1e-5
    # 2 px of noise at 4 m with a 1500 px focal is 5.3 mm across a ray: four rays meet within about that
    noisy = px + rng.normal(scale=2.0, size=px.shape)
    est = pose2sim.triangulate(cams, noisy, w)
    err_mm = 1000 * np.linalg.norm(est - X, axis=-1)
    assert 2 < np.mean(err_mm) < 10 and np.max(err_mm) < 40
    assert 1.0 < np.mean(pose2sim.reprojection_errors(cams, est, noisy)) < 2.5
    # a view without the point (NaN or weight 0) is left out; one view alone gives nothing
    px2, w2 = px.copy(), w.copy()
    px2[0, :, 0] = np.nan
    w2[1, :, 1] = 0
    px2[1:, :, 2] = np.nan
    est = pose2sim.triangulate(cams, px2, w2)
    assert np.max(np.linalg.norm(est[:, :2] - X[:, :2], axis=-1)) < 1e-8
    assert np.all(np.isnan(est[:, 2]))


def test_robust_triangulation_leaves_out_the_view_that_disagrees():
    rng = np.random.default_rng(1)
    cams = _ring()
    X = rng.uniform([-0.4, -0.4, 0.1], [0.4, 0.4, 1.8], size=(20, 15, 3))
    px = np.stack([c.project(X) for c in cams]) + rng.normal(scale=1.0, size=(4, 20, 15, 2))
    px[2, :, 5] += [80.0, -60.0]  # view 2 has joint 5 on someone else
    w = np.ones(px.shape[:-1])
    plain = pose2sim.triangulate(cams, px, w)
    est, used = pose2sim.triangulate_robust(cams, px, w, max_error_px=15)
    assert np.mean(np.linalg.norm(plain[:, 5] - X[:, 5], axis=-1)) > 0.02
    assert np.max(np.linalg.norm(est - X, axis=-1)) < 0.02
    assert not used[2, :, 5].any() and used[:, :, 5].sum(0).min() == 3
    assert used[:, :, [0, 1, 2, 3, 4, 6]].all()


def test_mirrored_views_are_found_and_the_majority_labelling_kept():
    rng = np.random.default_rng(2)
    cams = _ring()
    X = np.zeros((30, len(JOINTS), 3))
    X[:] = rng.uniform([-0.4, -0.4, 0.1], [0.4, 0.4, 1.8], size=(len(JOINTS), 3))
    X += rng.normal(scale=0.02, size=X.shape)
    px = np.stack([c.project(X) for c in cams]) + rng.normal(scale=1.0, size=(4, 30, len(JOINTS), 2))
    mirror = pose2sim.mirror_index(JOINTS)
    assert [JOINTS[i] for i in mirror[:5]] == ["pelvis", "r_hip", "l_hip", "neck", "r_shoulder"]
    px[1, 10:20] = px[1, 10:20][:, mirror]  # view 1 mirrored for ten frames
    flip = pose2sim.repair_mirrored_views(cams, px, np.ones(px.shape[:-1]), mirror)
    expect = np.zeros((4, 30), bool)
    expect[1, 10:20] = True
    np.testing.assert_array_equal(flip, expect)


def test_scores_of_a_similar_copy_and_of_the_mean_pose():
    rng = np.random.default_rng(3)
    pose = rng.normal(scale=0.3, size=(len(JOINTS), 3))
    F = 40
    from scipy.spatial.transform import Rotation

    Rs = Rotation.from_rotvec(rng.normal(scale=0.5, size=(F, 3))).as_matrix()
    ref = np.einsum("fij,kj->fki", Rs, pose) + rng.normal(size=(F, 1, 3))
    # a scaled, turned, moved copy of the whole sequence scores 0 both ways
    Rg = Rotation.from_rotvec([0.3, -1.0, 0.2]).as_matrix()
    copy = 2.5 * ref @ Rg.T + [4.0, -1.0, 0.5]
    s = bench_real.mpjpe_mm(copy, ref)
    assert s["pa_mm"] < 1e-6 and s["wa_mm"] < 1e-6 and s["frames_scored"] == F
    # the rigid shape's mean pose held still: per-frame alignment makes it exact, one alignment cannot
    M = bench_real.mean_pose(ref)
    const = np.broadcast_to(M, ref.shape)
    s = bench_real.mpjpe_mm(const, ref)
    assert s["pa_mm"] < 1e-6 and s["wa_mm"] > 100
    np.testing.assert_allclose(M[0], 0, atol=1e-12)  # pelvis-centred
    np.testing.assert_allclose(np.linalg.norm(M - M[0], axis=1), np.linalg.norm(pose - pose[0], axis=1), atol=1e-9)
    # noise in a frame raises its PA error; a NaN joint is left out
    noisy = ref + rng.normal(scale=0.01, size=ref.shape)
    noisy[5, 3] = np.nan
    s = bench_real.mpjpe_mm(noisy, ref)
    assert 5 < s["pa_mm"] < 20 and s["joints_scored"] == F * len(JOINTS) - 1


def test_the_check_is_skipped_without_the_data(tmp_path, monkeypatch):
    monkeypatch.setattr(bench_real, "DATA", tmp_path / "absent")
    data = bench_real.measure(quick=True)
    assert "absent" in data["skipped"]
    md = bench_real.render(data, "python -m benchmarks real --quick")
    assert md.startswith(bench_real.SECTION_TITLE) and "Skipped" in md
    assert "Command: `python -m benchmarks real --quick`" in md
    assert "**What it shows.**" in md and "**Where" in md


@pytest.mark.skipif(bench_real.skip_reason() is not None or importlib.util.find_spec("mediapipe") is None,
                    reason="Pose2Sim's demo (../shared/data/real/pose2sim_demo_multiperson) or MediaPipe is absent")
@pytest.mark.slow
def test_the_real_reference_reprojects_within_a_few_pixels(tmp_path):
    """The calibration's conventions are right if the four views' detections of the man meet in 3D."""
    cams = pose2sim.read_qca(bench_real.DATA / "Calib.qca.txt")
    assert [c.name for c in cams] == list(bench_real.VIEWS)
    assert all((c.intrinsics.width, c.intrinsics.height) == (1088, 1920) for c in cams)
    dets = [bench_real.detect_view(v, "mediapipe", tmp_path) for v in bench_real.VIEWS]
    assert [d.frames_found for d in dets] >= [95] * 4
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        ref = bench_real.build_reference(cams, [d.keypoints for d in dets])
        used_err = np.where(ref.used, ref.errors_px, np.nan)
        per_view = np.nanmean(used_err, axis=(1, 2))
        # the views kept per joint agree within MediaPipe's noise: 6-8 px on the demo
        assert np.all(per_view < 10), per_view
        # each view is kept for most of the joints it sees, cam03 (occluded by the woman) the least
        share = ref.used.sum((1, 2)) / np.isfinite(ref.errors_px).sum((1, 2))
        assert np.all(share > 0.35) and np.sum(share > 0.65) >= 3, share
    assert np.isfinite(ref.points_world).all(-1).mean() > 0.9
    # an adult man's bones, left and right alike
    bones = bench_real.bone_lengths(ref.points_world)
    for side in "lr":
        assert 0.22 < bones[f"{side}_elbow"][0] < 0.34 and 0.20 < bones[f"{side}_wrist"][0] < 0.32
        assert 0.33 < bones[f"{side}_knee"][0] < 0.47 and 0.32 < bones[f"{side}_ankle"][0] < 0.46
    assert 0.45 < bones["neck"][0] < 0.60
    assert abs(bones["l_knee"][0] - bones["r_knee"][0]) < 0.03
    # z is up in Qualisys's world: the head above the pelvis above the ankles
    z = np.nanmedian(ref.points_world[..., 2], axis=0)
    assert z[JOINTS.index("head")] > z[JOINTS.index("pelvis")] + 0.4 > z[JOINTS.index("l_ankle")] + 0.4


def test_the_development_clip_needs_its_folder(tmp_path, monkeypatch, capsys):
    """real-dev reads a Pose2Sim Demo_SinglePerson folder (calibration/ and videos/); without one it says
    which, and an incomplete one is skipped naming what is missing."""
    from benchmarks import real_dev
    from benchmarks.output import Output
    from benchmarks.registry import Settings

    monkeypatch.delenv("ARTRAJ_REAL_DEV", raising=False)
    with pytest.raises(SystemExit, match="--data DIR or ARTRAJ_REAL_DEV"):
        real_dev.compute(Settings(), Output(tmp_path))
    (tmp_path / "calibration").mkdir()
    (tmp_path / "calibration" / "Calib.qca.txt").write_text("x")
    data = bench_real.dev_dataset(tmp_path)
    assert data.dev and data.person_px is None and data.calibration == tmp_path / "calibration" / "Calib.qca.txt"
    records = real_dev.compute(Settings(quick=True, options={"data": tmp_path}), Output(tmp_path))
    assert "absent" in records["skipped"] and records["dev"]
    md = real_dev.render(records, "python -m benchmarks real-dev --data D")
    assert md.startswith(bench_real.DEV_TITLE) and "--data" in md
