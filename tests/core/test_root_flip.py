"""The root stage on a detector's keypoints: the planar flip, the detector's torso, depth in time."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from artraj.core.camera import CameraTrack, Intrinsics
from artraj.core.root import MEDIAPIPE, RootOptions, head_point, reconstruct_root, torso_template
from artraj.core.skeleton import JOINTS, TORSO
from artraj.core.tracks import Keypoints2D

HEIGHT = 1.70


def axes(X):
    """(F, 3, 3) torso frames from (F, 6, 3) torso points (TORSO order)."""
    x = X[:, 1] - X[:, 2] + X[:, 4] - X[:, 5]
    x /= np.linalg.norm(x, axis=-1, keepdims=True)
    y = X[:, 3] - X[:, 0]
    y -= np.sum(y * x, -1, keepdims=True) * x
    y /= np.linalg.norm(y, axis=-1, keepdims=True)
    return np.stack([x, y, np.cross(x, y)], -1)


def facing_scene(yaw_deg=35.0, F=120, noise_px=3.0, rigid_m=0.005, seed=0, distance=4.0, pitch_deg=0.0,
                 hip_scale=1.0):
    """A MediaPipe-like torso and nose (the detector's definitions) ``distance`` m before a still camera,
    turned ``yaw_deg`` from it and swaying, bent forward by ``pitch_deg`` at the pelvis; keypoint noise
    plus millimetres of non-rigidity.
    Returns the camera (world = camera frame, x right, y down), keypoints and the true torso points."""
    rng = np.random.default_rng(seed)
    S = torso_template(None, HEIGHT, MEDIAPIPE)
    head = head_point(S, MEDIAPIPE, HEIGHT)
    S[1:3, 0] *= hip_scale  # the subject's hips narrower or wider than the template's
    t = np.arange(F) / 30.0
    yaw = np.radians(yaw_deg) + 0.15 * np.sin(2 * np.pi * 0.3 * t)
    # body frame (x left, y up, z forward) to the camera's (x right, y down, z away) when facing the
    # camera: the subject's left is the image's right; then the turn, and the camera looking 15 degrees down
    base = np.diag([1.0, -1.0, -1.0])
    R = (Rotation.from_euler("x", -15, degrees=True).as_matrix()[None]
         @ np.einsum("ij,fjk->fik", base, Rotation.from_euler("y", yaw[:, None]).as_matrix()))
    pos = np.stack([0.2 * np.sin(t), 0.1 + 0.02 * np.sin(3 * t), distance + 0.3 * np.sin(0.5 * t)], -1)
    pts = np.concatenate([S, head[None]]) @ Rotation.from_euler("x", pitch_deg, degrees=True).as_matrix().T
    S = pts[:6]
    Xb = pts[None] + rng.normal(scale=rigid_m, size=(F, 7, 3))
    X = np.einsum("fij,fnj->fni", R, Xb) + pos[:, None]
    K = np.array([[1500.0, 0, 540], [0, 1500.0, 960], [0, 0, 1]])
    cams = CameraTrack(Intrinsics(1080, 1920, K), np.broadcast_to(np.eye(4), (F, 4, 4)).copy(), "unknown")
    uv = X[..., :2] / X[..., 2:] * 1500.0 + np.array([540, 960]) + rng.normal(scale=noise_px, size=(F, 7, 2))
    px = np.full((F, len(JOINTS), 2), np.nan)
    px[:, [JOINTS.index(j) for j in TORSO]] = uv[:, :6]
    px[:, JOINTS.index("head")] = uv[:, 6]
    scores = np.where(np.isfinite(px[..., 0]), 0.9, np.nan)
    return cams, Keypoints2D(px, scores, (1080, 1920), 30.0), np.einsum("fij,nj->fni", R, S) + pos[:, None]


def orientation_errors(res, X):
    A, B = axes(res.motion.positions_world), axes(X)
    cos = (np.trace(np.einsum("fji,fjk->fik", A, B), axis1=1, axis2=2) - 1) / 2
    return np.degrees(np.arccos(np.clip(cos, -1, 1)))


@pytest.mark.parametrize("yaw", [35.0, -35.0, 145.0])
def test_no_planar_flip_facing_towards_or_away(yaw):
    # the planar twin of a torso turned 35 degrees is 70 degrees off; none may be chosen, from the front
    # (the nose then in front of the torso's plane) or from behind
    cams, kp, X = facing_scene(yaw)
    # rigid_sigma_m 0: the scene's torso is rigid to 5 mm (the default's few centimetres for a real
    # detector down-weight the points, and near a frontal view the torso's tilt is then biased)
    opts = RootOptions(definition="mediapipe", rigid_sigma_m=0.0)
    err = orientation_errors(reconstruct_root(cams, kp, None, opts), X)
    assert np.mean(err > 45) == 0.0, f"{np.mean(err > 45):.0%} of frames flipped"
    assert np.median(err) < 8.0


def test_head_keypoint_is_used_for_the_turn():
    # the head's sideways offset in the image carries the torso's turn: a head keypoint shifted as if the
    # subject were turned further must turn the fitted torso with it
    cams, kp, X = facing_scene(20.0)
    opts = RootOptions(definition="mediapipe", rigid_sigma_m=0.0, head_sigma_m=0.02)
    base = reconstruct_root(cams, kp, None, opts)
    moved = kp.points_px.copy()
    moved[:, JOINTS.index("head"), 0] += 25.0
    shifted = reconstruct_root(cams, Keypoints2D(moved, kp.scores, kp.image_size, kp.fps), None, opts)
    dz = axes(shifted.motion.positions_world)[:, :, 2] - axes(base.motion.positions_world)[:, :, 2]
    assert np.median(dz[:, 0]) > 0.02  # the forward axis swings towards the image's +x, where the nose went


def test_detector_template_gives_the_depth_and_smooths_it():
    cams, kp, X = facing_scene(20.0)
    z_true = np.linalg.norm(X[:, 0], axis=-1)
    res = reconstruct_root(cams, kp, None, RootOptions(definition="mediapipe", rigid_sigma_m=0.0))
    z = np.linalg.norm(res.motion.positions_world[:, 0], axis=-1)
    assert abs(np.median(z / z_true - 1)) < 0.03  # the height is right, so the depth is
    # still camera: the depth is smoothed in time, not following each frame's foreshortening
    jitter = np.median(np.abs(np.diff(z, 2)))
    assert jitter < 0.005, jitter
    unsmoothed = reconstruct_root(cams, kp, None, RootOptions(definition="mediapipe", stationary_accel_sigma_m=np.inf))
    z_raw = np.linalg.norm(unsmoothed.motion.positions_world[:, 0], axis=-1)
    assert np.median(np.abs(np.diff(z_raw, 2))) > 2 * jitter
    # the joint-centre template is 19% shorter in the spine than the detector's: the depth comes out short
    res_jc = reconstruct_root(cams, kp, None, RootOptions(definition="joint-centres"))
    z_jc = np.linalg.norm(res_jc.motion.positions_world[:, 0], axis=-1)
    assert np.median(z_jc / z_true - 1) < -0.08


def test_unknown_definition_is_a_clear_error():
    cams, kp, _ = facing_scene(F=10)
    with pytest.raises(ValueError, match="definition 'openpose'"):
        reconstruct_root(cams, kp, None, RootOptions(definition="openpose"))


def test_tilt_prior_with_a_known_up_undoes_the_frontal_tilt():
    # seen from the front, a torso leaning towards the camera and one leaning away project alike; with a
    # detector's non-rigidity (3 cm) the points no longer pin the tilt down and it drifts (about 20 degrees
    # here). With the world's up known, the learned prior on the tilt holds it (the subject is upright).
    from dataclasses import replace

    from artraj.pipeline.prior import load_prior

    cams, kp, X = facing_scene(0.0, noise_px=4.0)
    up = Rotation.from_euler("x", -15, degrees=True).as_matrix() @ np.array([0, -1.0, 0])  # the scene's up
    opts = RootOptions(definition="mediapipe", rigid_sigma_m=0.03)
    without = orientation_errors(reconstruct_root(cams, kp, None, opts), X)
    res = reconstruct_root(replace(cams, up_world=up), kp, None, opts, pose_prior=load_prior())
    with_prior = orientation_errors(res, X)
    assert np.median(without) > 15.0  # the bias this is about
    assert np.median(with_prior) < 8.0, np.median(with_prior)
    assert res.diagnostics["lean_prior_up"] == "cameras"
    # with the weight at 0 (or no prior) nothing changes
    off = reconstruct_root(replace(cams, up_world=up), kp, None, replace(opts, lean_weight=0.0),
                           pose_prior=load_prior())
    np.testing.assert_allclose(orientation_errors(off, X), without, atol=1e-9)


def test_tilt_prior_keeps_a_bent_torso_bent():
    # a torso bent 40 degrees forward, seen from the side-front: the prior prefers upright, but the images
    # (the torso's points and the head in front of them) say otherwise and must win
    from dataclasses import replace

    from artraj.pipeline.prior import load_prior

    cams, kp, X = facing_scene(35.0, pitch_deg=40.0)
    up = Rotation.from_euler("x", -15, degrees=True).as_matrix() @ np.array([0, -1.0, 0])
    opts = RootOptions(definition="mediapipe", rigid_sigma_m=0.0)
    without = orientation_errors(reconstruct_root(cams, kp, None, opts), X)
    with_prior = orientation_errors(reconstruct_root(replace(cams, up_world=up), kp, None, opts,
                                                     pose_prior=load_prior()), X)
    assert np.median(without) < 8.0
    assert np.mean(with_prior > 45) == 0.0 and np.median(with_prior) < np.median(without) + 3.0, \
        (np.median(with_prior), np.median(without))


def _twist_deg(shape):
    """The fitted shape's twist: the hip line's turn about the spine against the shoulder line's, degrees."""
    hips, shoulders = shape[1] - shape[2], shape[4] - shape[5]
    return float(np.degrees(np.arctan2(hips[2], hips[0]) - np.arctan2(shoulders[2], shoulders[0])))


def test_shape_twist_prior_holds_the_hips_against_the_shoulders():
    # hips 20% narrower than the template, 3 cm of non-rigidity, seen nearly from the front: the fit
    # explains the narrow hips partly by turning them against the shoulders (a twist the body does
    # not have); the twist's prior holds it (measured: 12.4 degrees without, 0.1 at 0.1 mm). The prior
    # row is under the bundle adjustment's Huber loss like every row, so beyond 3 sigmas it grows
    # linearly: the default, 1 cm, chosen on real video (docs/root.md), lets these data twist the
    # hips by 12 degrees and MediaPipe's on the development clip by 14 to 22 (40 without)
    cams, kp, X = facing_scene(15.0, hip_scale=0.8, rigid_m=0.03)
    twist = {}
    for sigma in (1.0, 0.0001):
        res = reconstruct_root(cams, kp, None, RootOptions(definition="mediapipe", shape_twist_sigma_m=sigma))
        twist[sigma] = _twist_deg(np.asarray(res.motion.diagnostics["shape_m"]))
    assert abs(twist[1.0]) > 8, twist
    assert abs(twist[0.0001]) < 1, twist


def _with_torso_depths(kp, X, sign=1.0):
    """``kp`` with MediaPipe-like depths of the hips and shoulders from the true points ``X`` (camera
    frame): relative to the hips' midpoint, in pixels at its distance, as many times too deep as
    ``RootOptions.depth_turn_scales`` says (``sign`` -1: backwards)."""
    hips_z = 0.5 * (X[:, 1, 2] + X[:, 2, 2])
    hips, shoulders = RootOptions().depth_turn_scales
    scale = {"l_hip": hips, "r_hip": hips, "l_shoulder": shoulders, "r_shoulder": shoulders}
    depth = np.full(kp.points_px.shape[:2], np.nan)
    for j, name in enumerate(TORSO):
        if name in scale:
            depth[:, JOINTS.index(name)] = sign * (X[:, j, 2] - hips_z) * 1500.0 / hips_z / scale[name]
    return Keypoints2D(kp.points_px, kp.scores, kp.image_size, kp.fps, kp.joints, depth)


def _turn_error_deg(res, X):
    """Median error of the torso's facing about the true spine, degrees."""
    A, B = axes(res.motion.positions_world), axes(X)
    up = B[:, :, 1]
    f = A[:, :, 2] - np.sum(A[:, :, 2] * up, -1, keepdims=True) * up
    f /= np.linalg.norm(f, axis=-1, keepdims=True)
    return float(np.median(np.degrees(np.arccos(np.clip(np.sum(f * B[:, :, 2], -1), -1, 1)))))


def test_the_detectors_depths_turn_a_torso_seen_from_the_front():
    # nearly from the front the torso's widths hardly tell its turn, and 3 cm of non-rigidity (a
    # detector's surface points) leave it loose; the detector's depths of the hips and shoulders hold
    # it (measured: 13.0 degrees off without, 1.1 with the true depths, 5.6 with them reversed). Turned
    # further (the gate reads PnP's start, within 15 degrees of facing the camera: at 55 degrees no frame
    # starts there, at 40 a few do), or seen from the back, they are not read
    cams, kp, X = facing_scene(8.0, rigid_m=0.03, noise_px=4.0)
    opts = RootOptions(definition="mediapipe", rigid_sigma_m=0.03)
    runs = {name: reconstruct_root(cams, k, None, opts)
            for name, k in (("none", kp), ("true", _with_torso_depths(kp, X)),
                            ("reversed", _with_torso_depths(kp, X, -1.0)))}
    err = {name: _turn_error_deg(res, X) for name, res in runs.items()}
    assert not runs["none"].diagnostics["depth_turn"] and runs["true"].diagnostics["depth_turn"]
    assert err["true"] < 3.0 and err["none"] > err["true"] + 5.0 and err["reversed"] > err["true"] + 2.0, err
    off = reconstruct_root(cams, _with_torso_depths(kp, X), None, replace(opts, depth_turn_sigma_m=np.inf))
    assert _turn_error_deg(off, X) == pytest.approx(err["none"])
    for yaw in (55.0, 188.0):
        cams, kp, X = facing_scene(yaw, rigid_m=0.03, noise_px=4.0)
        a = reconstruct_root(cams, kp, None, opts).motion.positions_world
        b = reconstruct_root(cams, _with_torso_depths(kp, X), None, opts).motion.positions_world
        np.testing.assert_allclose(a, b, atol=1e-9, err_msg=f"yaw {yaw}")
