"""The root part: rigid torso fit, scale from the trajectory basis, the static case, the floor, gaps."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from artraj.core.basis import dct_basis
from artraj.core.camera import CameraTrack, Intrinsics, look_at
from artraj.core.root import RootOptions, RootTuning, depth_outliers, find_floor, reconstruct_root, torso_template
from artraj.core.skeleton import JOINTS, TORSO, Skeleton, bone_lengths_from_positions
from artraj.core.synthetic import CameraKind, SceneOptions, make_scene
from artraj.core.tracks import Keypoints2D
from artraj.pipeline.formats import read_cameras, read_keypoints2d
from tests.paths import MOCAP_CLIPS, TEST_DATA

CLIPS = MOCAP_CLIPS
UP = np.array([0.0, 1.0, 0.0])


def rigid_scene(F=90, *, static=False, seed=0, noise_px=0.0):
    """A rigid torso (the template itself) moving smoothly, seen by a jittering orbiting camera.

    Returns cameras in metres, keypoints (all 15 joints, only the torso seen),
    the true torso world positions (F, 6, 3) and the template.
    """
    rng = np.random.default_rng(seed)
    S = torso_template(None, 1.70) + np.array([0.0, 0.0, 0.0])
    S[3:, 2] -= 0.03  # shoulders a little behind the hips: not exactly planar
    B = dct_basis(F, 3)
    if static:
        pos = np.repeat(np.array([[0.2, 0.95, 0.1]]), F, 0)
        yaw = np.full(F, 0.3)
    else:
        pos = np.array([0.0, 0.95, 0.0]) + B @ rng.normal(scale=[2.0, 0.05, 2.0], size=(3, 3))
        yaw = 0.3 + B @ rng.normal(scale=0.5, size=3)
    Rw = Rotation.from_euler("y", yaw[:, None]).as_matrix()
    X = np.einsum("fij,nj->fni", Rw, S) + pos[:, None]
    ang = np.linspace(-0.8, 0.8, F)
    centres = pos.mean(0) + 4.0 * np.stack([np.sin(ang), np.zeros(F), np.cos(ang)], 1)
    centres[:, 1] = 1.5
    centres += rng.normal(scale=0.05, size=(F, 3))  # hand-held: outside any smooth basis
    T = np.stack([look_at(c, pos.mean(0), UP) for c in centres])
    intr = Intrinsics(960, 540, np.array([[900.0, 0, 479.5], [0, 900.0, 269.5], [0, 0, 1]]))
    cams = CameraTrack(intr, T, "m")
    uv = np.full((F, len(JOINTS), 2), np.nan)
    idx = [JOINTS.index(j) for j in TORSO]
    uv[:, idx] = cams.project(X) + rng.normal(scale=noise_px, size=(F, 6, 2)) * (noise_px > 0)
    scores = np.where(np.isfinite(uv[..., 0]), 0.9, np.nan)
    kp = Keypoints2D(uv, scores, (960, 540), 30.0)
    return cams, kp, X, S


def in_units(cams: CameraTrack, metres_per_unit: float) -> CameraTrack:
    T = cams.T_cam_world.copy()
    T[:, :3, 3] /= metres_per_unit
    return CameraTrack(cams.intrinsics, T, "unknown")


def template_skeleton(S):
    lengths = np.full(len(JOINTS), np.nan)
    lengths[JOINTS.index("l_hip")] = lengths[JOINTS.index("r_hip")] = np.linalg.norm(S[1] - S[0])
    lengths[JOINTS.index("neck")] = np.linalg.norm(S[3] - S[0])
    lengths[JOINTS.index("l_shoulder")] = lengths[JOINTS.index("r_shoulder")] = np.linalg.norm(S[4] - S[3])
    return Skeleton(lengths_m=lengths)


def test_static_torso_is_the_papers_similarity_exactly():
    cams, kp, X, S = rigid_scene(static=True)
    res = reconstruct_root(in_units(cams, 0.37), kp, template_skeleton(S), RootOptions(shape_sigma_m=1e-4))
    assert res.scale.method == "static-torso"
    assert res.scale.scale == pytest.approx(0.37, rel=1e-3)
    err = np.linalg.norm(res.motion.positions_world - X, axis=-1)
    assert err.max() < 2e-3
    assert res.cameras.units == "m"
    np.testing.assert_allclose(res.cameras.centers_world(), cams.centers_world(), atol=2e-3)


def test_scale_search_on_a_moving_torso():
    cams, kp, X, S = rigid_scene(static=False)
    res = reconstruct_root(in_units(cams, 2.5), kp, template_skeleton(S), RootOptions(shape_sigma_m=1e-4))
    assert res.scale.method == "trajectory-basis"
    assert res.scale.scale == pytest.approx(2.5, rel=0.01)
    assert np.median(np.linalg.norm(res.motion.positions_world - X, axis=-1)) < 0.01


def test_wrong_scale_is_not_explained_by_the_basis():
    """The search is a real minimum: the estimate moves with the true scale."""
    cams, kp, X, S = rigid_scene(static=False, seed=3)
    a = reconstruct_root(in_units(cams, 0.5), kp, template_skeleton(S)).scale.scale
    b = reconstruct_root(in_units(cams, 5.0), kp, template_skeleton(S)).scale.scale
    assert a == pytest.approx(0.5, rel=0.02) and b == pytest.approx(5.0, rel=0.02)


def test_missing_torso_points_and_unseen_frames_are_filled_and_flagged():
    cams, kp, X, S = rigid_scene(static=False, noise_px=1.0)
    uv = kp.points_px.copy()
    idx = [JOINTS.index(j) for j in TORSO]
    uv[40:44, idx] = np.nan  # the torso unseen for 4 frames
    uv[10:30, idx[1]] = np.nan  # one hip missing for 20 frames
    uv[50:52, idx[:4]] = np.nan  # only the shoulders seen: too few for a pose
    kp2 = Keypoints2D(uv, np.where(np.isfinite(uv[..., 0]), 0.9, np.nan), kp.image_size, kp.fps)
    res = reconstruct_root(cams, kp2, template_skeleton(S))
    assert res.diagnostics["filled_frames"] == [40, 41, 42, 43, 50, 51]
    assert np.isfinite(res.motion.positions_world).all()
    err = np.linalg.norm(res.motion.positions_world - X, axis=-1)
    assert np.median(err[10:30]) < 0.05
    assert err[40:44].max() < 0.15  # bridged by the basis over 4 frames of smooth motion


def test_too_few_torso_points_is_a_clear_error():
    cams, kp, X, S = rigid_scene(F=20)
    uv = kp.points_px.copy()
    uv[:, [JOINTS.index(j) for j in TORSO[:3]]] = np.nan
    kp2 = Keypoints2D(uv, np.where(np.isfinite(uv[..., 0]), 0.9, np.nan), kp.image_size, kp.fps)
    with pytest.raises(ValueError, match="posed in 0 of 20 frames"):
        reconstruct_root(cams, kp2)


def test_floor_plane_found_and_gives_the_scale():
    cams, kp, X, S = rigid_scene(static=False, seed=1)
    rng = np.random.default_rng(5)
    floor = np.c_[rng.uniform(-6, 6, 800), rng.normal(scale=0.005, size=800), rng.uniform(-6, 6, 800)]
    wall = np.c_[rng.uniform(-6, 6, 400), rng.uniform(0, 3, 400), np.full(400, -7.0)]
    pts = np.vstack([floor, wall])
    plane = find_floor(pts, UP, cams.centers_world())
    assert plane is not None
    np.testing.assert_allclose(plane[0], UP, atol=0.01)
    assert abs(plane[1]) < 0.01
    # the template's pelvis stands 0.95 m above the floor, about 0.95 of its leg length
    units = 0.37
    skel = template_skeleton(S)
    lengths = skel.lengths_m.copy()
    lengths[JOINTS.index("l_knee")] = 0.46
    lengths[JOINTS.index("l_ankle")] = 0.47
    res = reconstruct_root(in_units(cams, units), kp, Skeleton(lengths_m=lengths), scene_points=pts / units)
    assert res.diagnostics["floor_scale"] is not None
    assert res.scale.method == "floor"
    assert res.scale.scale == pytest.approx(units, rel=0.05)


def test_synthetic_mocap_scene_torso_within_3_percent_of_camera_distance():
    from artraj.pipeline.mocap import load_mocap

    motion = load_mocap(CLIPS / "cmu131_03_hop_bvh11.bvh")
    scene = make_scene(motion, np.random.default_rng(0),
                       SceneOptions(camera=CameraKind.ORBIT90, n_frames=60, start_frame=90))
    X = scene.motion.positions_world
    res = reconstruct_root(scene.cameras, scene.keypoints, Skeleton(lengths_m=bone_lengths_from_positions(X)))
    assert res.scale.method == "given"
    truth = scene.motion.subset(TORSO).positions_world
    dist = np.median(np.linalg.norm(truth[:, 0] - scene.cameras.centers_world(), axis=1))
    rel = np.linalg.norm(res.motion.positions_world - truth, axis=-1) / dist
    assert np.median(rel) < 0.03


def test_look_at_gives_an_upright_image():
    T = look_at(np.array([0.0, 1.5, 4.0]), np.array([0.0, 1.0, 0.0]), UP)
    cams = CameraTrack(Intrinsics(640, 480, np.array([[500.0, 0, 319.5], [0, 500.0, 239.5], [0, 0, 1]])), T[None])
    head, feet, left = cams.project(np.array([[[0.0, 1.8, 0.0], [0.0, 0.0, 0.0], [-1.0, 1.0, 0.0]]]))[0]
    assert head[1] < feet[1]  # up is up in the image
    assert left[0] < 320  # the camera looks along -z, so world -x is on the image's left
    R = T[:3, :3]
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)


def test_depth_outliers_are_frames_far_off_their_neighbours():
    z = np.full(20, 4.0)
    z[5], z[12] = 0.8, 1e17
    t = np.zeros((20, 3))
    t[:, 2] = z
    t[15] = np.nan  # unposed: neither flagged nor used
    far = depth_outliers(t, 1.5)
    assert np.flatnonzero(far).tolist() == [5, 12]
    t[5, 2], t[12, 2] = 5.0, 3.0  # within 1.5x
    assert not depth_outliers(t, 1.5).any()
    # behind (or at) the camera: off, however few placed neighbours it has (the last frames of a render
    # of CMU 01_01 seen still: the subject leaving the image, five frames at z < 0 were kept as posed)
    t[17:, 2] = [-0.1, 0.0, -0.1]
    assert np.flatnonzero(depth_outliers(t, 1.5)).tolist() == [17, 18, 19]


def test_a_torso_seen_edge_on_stays_at_its_neighbours_depth():
    """20 frames of a render of CMU 55_01 seen orbiting (tests/data/root/README.md): in one frame the hips
    are nearly on top of each other and the neck unseen, PnP put the torso at 0.8 m among frames at 3.7 m, and
    the bundle adjustment carried it to about 1e7 m (1e17 m on the whole clip), which the stage then refused
    to write. That frame is now adjusted again from its neighbours' pose."""
    kp = read_keypoints2d(TEST_DATA / "root" / "edge_on_keypoints2d.json")
    cams = read_cameras(TEST_DATA / "root" / "edge_on_cameras.json")
    options = RootOptions(height_m=1.86, fit_proportions=True)
    res = reconstruct_root(cams, kp, None, options)
    pelvis = res.motion.positions_world[:, 0]
    dist = np.linalg.norm(pelvis - res.cameras.centers_world(), axis=1)
    assert np.isfinite(dist).all()
    assert dist.max() / np.median(dist) < 1.3 and dist.min() / np.median(dist) > 0.75
    assert res.diagnostics["filled_frames"] == []  # adjusted again from its neighbours, it stays posed
    z = res.fit.t[:, 2]
    assert z.max() / np.median(z) < 1.3 and z.min() / np.median(z) > 0.75
    # without the check (the ratio infinite) the same input runs away: the test sees the failure
    off = reconstruct_root(cams, kp, None, replace(options, tuning=RootTuning(depth_outlier_ratio=np.inf)))
    assert np.nanmax(off.fit.t[:, 2]) > 100 * np.nanmedian(off.fit.t[:, 2])
    assert off.diagnostics["filled_frames"] == []


def test_a_width_that_cannot_be_measured_does_not_veto_the_spine(caplog: pytest.LogCaptureFixture):
    """The jumps of CMU 01 seen by the orbiting camera, the height given: the hips measure 0.7 of the table
    (a torso seen mostly side-on), which once threw out the whole fitted torso, the spine with it, and the
    torso came out 9% too far (subject 01's spine is 9% shorter than the table's). An implausible width now
    falls back on the table's alone; the spine, which sets the depth, stays fitted."""
    from artraj.core.skeleton import LENGTH_FRACTION_OF_HEIGHT
    from artraj.pipeline.mocap import load_mocap

    scene = make_scene(load_mocap(CLIPS / "cmu01_01_playground_jumps_mb.bvh"), np.random.default_rng(0),
                       SceneOptions(camera=CameraKind.ORBIT90, n_frames=150))
    X = scene.motion.positions_world
    L = bone_lengths_from_positions(X)
    chain = ("l_knee", "l_ankle", "neck", "head")  # as benchmarks/root.py: the height from the standing chain
    height = float(sum(L[JOINTS.index(j)] for j in chain) / sum(LENGTH_FRACTION_OF_HEIGHT[j] for j in chain))
    with caplog.at_level("INFO", logger="artraj.core.root"):
        res = reconstruct_root(scene.cameras, scene.keypoints, None, RootOptions(height_m=height))
    assert "hip width from the images" in caplog.text  # the path under test was taken
    fitted = res.diagnostics["torso_proportions"]
    assert fitted is not None and fitted["hip_width"] == 1.0  # the table's width, the fitted spine
    true_spine = L[JOINTS.index("neck")] / (LENGTH_FRACTION_OF_HEIGHT["neck"] * height)
    assert fitted["spine"] == pytest.approx(true_spine, abs=0.03)
    # the legs, measured with the spine, set the pelvis's height for the floor's scale
    legs = ("l_knee", "l_ankle")
    true_legs = sum(L[JOINTS.index(j)] for j in legs) / (sum(LENGTH_FRACTION_OF_HEIGHT[j] for j in legs) * height)
    assert fitted["legs"] == pytest.approx(true_legs, abs=0.03)
    truth = scene.motion.subset(TORSO).positions_world
    depth = np.linalg.norm(res.motion.positions_world[:, 0] - scene.cameras.centers_world(), axis=1)
    true_depth = np.linalg.norm(truth[:, 0] - scene.cameras.centers_world(), axis=1)
    assert np.median(np.abs(depth / true_depth - 1)) < 0.03


def test_an_implausible_fitted_shape_is_refused_for_the_template():
    """A real view from behind (Pose2Sim's multi-person demo, view 3; MediaPipe's keypoints,
    tests/data/real/README.md), the height not given: one still camera cannot tell the torso's width from
    its turn, and fitted freely its shoulders came out 1.6 times the template's and its hips 1.35, the
    torso turned the more. No adult's torso is that wide for their height: the shape is refused and the
    torso fitted again with the template's."""
    from artraj.core.root import MEDIAPIPE, torso_measures
    from artraj.pipeline import pose2sim

    kp = read_keypoints2d(TEST_DATA / "real" / "pose2sim_cam03_keypoints2d.json")
    cam = {c.name: c for c in pose2sim.read_qca(TEST_DATA / "real" / "pose2sim_Calib.qca.txt")}["cam03"]
    cams = CameraTrack(cam.intrinsics, np.broadcast_to(np.eye(4), (kp.n_frames, 4, 4)).copy(), "m")
    options = RootOptions(height_m=1.7, definition="mediapipe", rigid_sigma_m=0.03, fit_proportions=False)
    template = torso_measures(torso_template(None, 1.7, MEDIAPIPE))
    res = reconstruct_root(cams, kp, None, options)
    assert res.diagnostics["shape_refused"] == ["shoulder width"]
    assert torso_measures(res.fit.shape) / template == pytest.approx(1.0, abs=1e-6)
    # the guard off: the failure it catches
    off = reconstruct_root(cams, kp, None, replace(options, tuning=RootTuning(shape_max_ratio=np.inf)))
    ratio = torso_measures(off.fit.shape) / template
    assert off.diagnostics["shape_refused"] == [] and ratio[1] > 1.5


def test_a_shape_narrowed_when_outlier_frames_are_adjusted_again_is_refused():
    """CMU 01_01's jumps seen by a camera walking by (tests/data/root/README.md): the first bundle
    adjustment's torso is plausible, but adjusting its frames far off their neighbours' depth again
    narrowed the hips to 0.41 of the template's and the shoulders to 0.58. The guard checks the shape
    the fit ends with, and holds the template's from the poses reached."""
    from artraj.core.root import torso_measures

    kp = read_keypoints2d(TEST_DATA / "root" / "jumps_walkby_keypoints2d.json")
    cams = read_cameras(TEST_DATA / "root" / "jumps_walkby_cameras.json")
    options = RootOptions(height_m=1.659, fit_proportions=True)
    template = torso_measures(torso_template(None, 1.659))
    res = reconstruct_root(cams, kp, None, options)
    assert res.diagnostics["shape_refused"] == ["hip width", "shoulder width"]
    assert torso_measures(res.fit.shape) / template == pytest.approx(1.0, abs=1e-6)
    assert res.diagnostics["posed_frames"] == 150
    off = reconstruct_root(cams, kp, None, replace(options, tuning=RootTuning(shape_max_ratio=np.inf)))
    ratio = torso_measures(off.fit.shape) / template
    assert off.diagnostics["shape_refused"] == [] and ratio[0] < 0.5 and ratio[1] < 0.667
