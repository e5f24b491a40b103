"""The smoothing factor graph (artraj.core.smoothing) and its stage (artraj smooth)."""

import json

import numpy as np
import pytest

from artraj.core.camera import CameraTrack
from artraj.core.skeleton import JOINTS, LIMB_JOINTS, PARENTS, bone_lengths_from_positions
from artraj.core.smoothing import (
    SmoothingOptions,
    frame_noise_m,
    huber_weights,
    jitter,
    marginal_sigma_m,
    smooth_motion,
    variable_key,
)
from artraj.core.synthetic import CameraKind, SceneOptions, make_scene
from artraj.core.tracks import Keypoints2D, Motion
from artraj.pipeline.cli import main
from artraj.pipeline.formats import RunFolder, read_motion, write_motion
from artraj.pipeline.mocap import load_mocap
from tests.paths import REPO
from tests.pipeline.synth_sample import copy_sample

ROOT = REPO
WALK = ROOT / "data_samples" / "mocap" / "cmu131_01_walk_bvh11.bvh"
LIMBS = [JOINTS.index(j) for j in LIMB_JOINTS]
#: These tests start from the truth plus noise rather than a limb result: a weak prior, and a jerk sigma
#: near this walk's own (the default, 14 m/s^3 with Huber reweighting, is tighter, to halve the limb
#: stage's jitter).
#: The truth's own lengths are given, and this CMU skeleton is not symmetric (upper arms 240 and 252 mm):
#: one length per bone, not per left-right pair.
WEAK = SmoothingOptions(sigma_prior_m=0.1, sigma_jerk_mps3=60.0, symmetric_lengths=False)
#: The same on free 3-D points with soft bone lengths (rigid=False), the graph before the rigid skeleton.
FREE = SmoothingOptions(sigma_prior_m=0.1, sigma_jerk_mps3=60.0, rigid=False)


@pytest.fixture(scope="module")
def scene():
    rng = np.random.default_rng(3)
    return make_scene(load_mocap(WALK), rng, SceneOptions(camera=CameraKind.ORBIT90, n_frames=60, start_frame=60))


def _noisy(scene, sigma_m=0.04, seed=1) -> Motion:
    rng = np.random.default_rng(seed)
    X = scene.motion.positions_world + rng.normal(0, sigma_m, scene.motion.positions_world.shape)
    return Motion(X, scene.motion.fps, scene.motion.joints)


def _err_mm(X, truth):
    return 1000 * float(np.nanmean(np.linalg.norm(X - truth, axis=-1)))


def test_graph_pulls_a_noisy_motion_back_to_the_truth(scene):
    truth = scene.motion.positions_world
    noisy = _noisy(scene)
    lengths = bone_lengths_from_positions(truth)
    res = smooth_motion(noisy, scene.cameras, scene.keypoints, lengths, WEAK)
    X = res.motion.positions_world
    # 4 cm of noise per coordinate (about 69 mm per joint) comes down to 2 px keypoints' worth
    assert _err_mm(noisy.positions_world, truth) > 60
    assert _err_mm(X, truth) < 25
    assert jitter(X, 30) < 0.05 * jitter(noisy.positions_world, 30)
    # keypoints have 2 px noise per axis: the truth itself reprojects at about 2.8 px RMS. The smoothed
    # motion is held near that: a little below it (each frame is free to follow its keypoints, and the
    # robust jerk lets sharp moves through) but not down to fitting the noise, and not far above it
    uv = scene.cameras.project(truth) - scene.keypoints.points_px
    truth_rms = np.sqrt(np.nanmean(np.sum(uv**2, axis=-1)))
    assert 0.85 * truth_rms < res.diagnostics["reprojection_rms_px_after"] < 1.5 * truth_rms
    d = np.linalg.norm(X[:, 1:] - X[:, [JOINTS.index(p) for p in
                                        ("pelvis", "pelvis", "pelvis", "neck", "neck", "neck", "l_shoulder",
                                         "r_shoulder", "l_elbow", "r_elbow", "l_hip", "r_hip", "l_knee", "r_knee")]],
                       axis=-1)
    assert np.max(np.abs(d - lengths[1:])) < 0.02  # bone lengths held to sigma_bone_m = 5 mm
    assert res.motion.sigma_m.shape == (60, 15)
    assert np.all((res.motion.sigma_m > 0.001) & (res.motion.sigma_m < 0.1))


def test_marginal_sigma_equals_gtsam_marginals(scene):
    import gtsam

    captured = {}
    real = gtsam.LevenbergMarquardtOptimizer

    def keep(graph, values, params):
        captured["graph"] = graph
        return real(graph, values, params)

    short = slice(0, 20)
    kp = Keypoints2D(scene.keypoints.points_px[short], scene.keypoints.scores[short], scene.keypoints.image_size, 30.0)
    cams = CameraTrack(scene.cameras.intrinsics, scene.cameras.T_cam_world[short])
    noisy = _noisy(scene)
    limbs = Motion(noisy.positions_world[short], 30.0)
    gtsam.LevenbergMarquardtOptimizer = keep
    try:
        res = smooth_motion(limbs, cams, kp, bone_lengths_from_positions(scene.motion.positions_world), FREE)
    finally:
        gtsam.LevenbergMarquardtOptimizer = real
    values = gtsam.Values()
    for f in range(20):
        for j in range(15):
            values.insert(variable_key(f, j, 15), gtsam.Point3(*res.motion.positions_world[f, j]))
    ours = marginal_sigma_m(captured["graph"], values, 20, 15)
    marginals = gtsam.Marginals(captured["graph"], values)
    for f, j in [(0, 0), (4, 9), (10, 13), (18, 6), (19, 14)]:
        cov = marginals.marginalCovariance(variable_key(f, j, 15))
        assert ours[f, j] == pytest.approx(np.sqrt(np.linalg.eigvalsh(cov)[-1]), rel=1e-6)


def test_frames_without_keypoints_are_bridged(scene):
    truth = scene.motion.positions_world
    gap = slice(25, 33)
    pts = scene.keypoints.points_px.copy()
    pts[gap] = np.nan
    kp = Keypoints2D(pts, scene.keypoints.scores, scene.keypoints.image_size, 30.0)
    noisy = _noisy(scene, sigma_m=0.02)
    X = noisy.positions_world.copy()
    X[gap] = np.nan  # no limb result there either
    res = smooth_motion(Motion(X, 30.0), scene.cameras, kp, bone_lengths_from_positions(truth), WEAK)
    out = res.motion.positions_world
    assert np.all(np.isfinite(out))
    assert res.diagnostics["bridged_frames"] == 8
    # an 8-frame (0.27 s) gap bridged by the constant-acceleration model: within a few centimetres
    assert _err_mm(out[gap][:, LIMBS], truth[gap][:, LIMBS]) < 80
    # and the uncertainty says so: larger in the middle of the gap than where keypoints are seen
    assert np.median(res.motion.sigma_m[29]) > 1.5 * np.median(res.motion.sigma_m[10])


def test_smoothing_factor_trades_reprojection_for_jitter(scene):
    noisy = _noisy(scene)
    lengths = bone_lengths_from_positions(scene.motion.positions_world)
    out = {s: smooth_motion(noisy, scene.cameras, scene.keypoints, lengths,
                            SmoothingOptions(smoothing=s, sigma_prior_m=0.1, sigma_jerk_mps3=60.0, marginals=False))
           for s in (0.0, 1.0, 4.0)}
    jit = {s: jitter(r.motion.positions_world, 30) for s, r in out.items()}
    rep = {s: r.diagnostics["reprojection_rms_px_after"] for s, r in out.items()}
    assert out[0.0].diagnostics["factors"]["smoothness"] == 0
    assert out[1.0].diagnostics["factors"]["smoothness"] == 15 * (60 - 3)
    assert jit[0.0] > 3 * jit[1.0]  # more smoothing, less jitter
    assert jit[4.0] < jit[1.0]
    assert rep[0.0] < rep[1.0] < rep[4.0]
    assert rep[0.0] < 2.0  # without smoothness the joints sit on their rays (2 px noise)


def test_huber_weights():
    d3 = np.array([[0.0, 0.0, 0.0], [0.003, 0.004, 0.0], [0.0, 0.0, -0.05]])  # norms 0, 5 mm, 50 mm
    assert huber_weights(d3, 0.01, 1.0) == pytest.approx([1.0, 1.0, 0.2])
    assert huber_weights(d3, 0.01, 0.25) == pytest.approx([1.0, 0.5, 0.05])


def test_robust_jerk_keeps_sharp_moves_that_least_squares_bends(scene):
    """Same jerk sigma, Huber reweighting against plain least squares, from the truth plus 5 mm noise
    (prior 5 mm, as on a limb result).

    A walk's jerk is concentrated at foot strikes; a quadratic jerk penalty strong enough to remove the
    noise rounds them off (the result is further from the truth than its input), the Huber weights let
    them through and the rest is smoothed.
    """
    truth = scene.motion.positions_world
    noisy = _noisy(scene, sigma_m=0.005)
    lengths = bone_lengths_from_positions(truth)
    err = {}
    for k in (0.0, 1.0):
        res = smooth_motion(noisy, scene.cameras, scene.keypoints, lengths,
                            SmoothingOptions(jerk_huber_k=k, prior_noise_factor=0, marginals=False, rigid=False))
        err[k] = _err_mm(res.motion.positions_world, truth)
    e_in = _err_mm(noisy.positions_world, truth)  # about 8 mm
    assert err[0.0] > e_in  # measured 10.8 mm
    assert err[1.0] < 0.85 * e_in  # measured 6.0 mm
    assert err[1.0] < 0.7 * err[0.0]


def test_frame_noise_is_measured_and_sets_the_prior(scene):
    truth = scene.motion.positions_world
    assert frame_noise_m(truth) < 0.001  # a walk at 30 fps: its own jerk reads as well under 1 mm
    for sigma in (0.01, 0.03):
        assert frame_noise_m(_noisy(scene, sigma_m=sigma).positions_world) == pytest.approx(sigma, rel=0.1)
    lengths = bone_lengths_from_positions(truth)
    noisy = _noisy(scene, sigma_m=0.03)
    d = smooth_motion(noisy, scene.cameras, scene.keypoints, lengths, SmoothingOptions(marginals=False)).diagnostics
    assert d["prior_sigma_m"] == pytest.approx(2 * d["input_noise_m"]) and 0.05 < d["prior_sigma_m"] < 0.07
    d = smooth_motion(noisy, scene.cameras, scene.keypoints, lengths,
                      SmoothingOptions(marginals=False, prior_noise_factor=0)).diagnostics
    assert d["prior_sigma_m"] == 0.005


def test_options_are_checked():
    with pytest.raises(ValueError, match="smoothing"):
        SmoothingOptions(smoothing=-1)
    with pytest.raises(ValueError, match="sigma_px"):
        SmoothingOptions(sigma_px=0)
    with pytest.raises(ValueError, match="jerk_huber_k"):
        SmoothingOptions(jerk_huber_k=-1)
    with pytest.raises(ValueError, match="jerk_reweights"):
        SmoothingOptions(jerk_reweights=-1)


# --- the stage ---------------------------------------------------------------


@pytest.fixture()
def run_dir(synth_run):
    """The sample run folder, 60 frames, with the truth plus 3 cm noise as the limb result."""
    out = synth_run(60)
    truth = read_motion(RunFolder(out).truth_motion)
    rng = np.random.default_rng(0)
    noisy = Motion(truth.positions_world + rng.normal(0, 0.03, truth.positions_world.shape), truth.fps,
                   truth.joints, diagnostics={"limbs": {"head": {"basis_size": 6}}})
    write_motion(RunFolder(out).motion_limbs, noisy)
    return out


def test_stage_keeps_the_limb_result_and_can_be_rerun(run_dir):
    run = RunFolder(run_dir)
    limb_text = run.motion_limbs.read_text()
    assert main(["smooth", str(run_dir), "--sigma-prior-m", "0.1", "--sigma-jerk", "60"]) == 0
    assert run.motion_limbs.read_text() == limb_text  # kept, byte for byte
    smoothed = read_motion(run.motion)
    truth = read_motion(run.truth_motion).positions_world
    limbs = read_motion(run.motion_limbs).positions_world
    assert _err_mm(smoothed.positions_world, truth) < 0.5 * _err_mm(limbs, truth)
    assert smoothed.sigma_m is not None and np.all(np.isfinite(smoothed.sigma_m)) and np.all(smoothed.sigma_m > 0)
    assert smoothed.diagnostics["limbs"] == {"head": {"basis_size": 6}}  # the limb diagnostics travel on
    assert smoothed.diagnostics["smoothing"]["options"]["smoothing"] == 1.0
    assert smoothed.diagnostics["smoothing"]["options"]["sigma_jerk_mps3"] == 60.0
    timings = json.loads((run_dir / "timings.json").read_text())
    assert timings["format"] == "artraj.timings/1" and timings["stages"]["smooth"]["seconds"] > 0
    # re-run with other settings from the same input
    assert main(["smooth", str(run_dir), "--smoothing", "0", "--sigma-prior-m", "0.1", "--no-marginals"]) == 0
    assert run.motion_limbs.read_text() == limb_text
    rough = read_motion(run.motion)
    assert rough.sigma_m is None
    assert jitter(rough.positions_world, 30) > 3 * jitter(smoothed.positions_world, 30)


def test_bad_input_exits_2_and_writes_nothing(run_dir, capsys):
    run = RunFolder(run_dir)
    assert main(["smooth", str(run_dir), "--smoothing", "-1"]) == 2
    assert "smoothing" in capsys.readouterr().err
    assert main(["smooth", str(run_dir), "--sigma-jerk", "-1"]) == 2  # the core's sigma_jerk_mps3: the flag named
    assert "option --sigma-jerk: sigma_jerk_mps3=-1.0" in capsys.readouterr().err
    assert main(["smooth", str(run_dir), "--sigma-length-m", "0"]) == 2
    assert "option --sigma-length-m: sigma_length_m=0.0" in capsys.readouterr().err
    assert not run.motion.exists()
    assert main(["smooth", str(run_dir)]) == 0
    run.motion_limbs.unlink()  # motion.json is smoothed: it must not become the limb input
    before = run.motion.read_text()
    assert main(["smooth", str(run_dir)]) == 2
    err = capsys.readouterr().err
    assert "already smoothed" in err and "artraj limbs" in err
    assert run.motion.read_text() == before and not run.motion_limbs.exists()
    run.motion.unlink()
    assert main(["smooth", str(run_dir)]) == 2
    assert "motion_limbs.json: missing" in capsys.readouterr().err
    # frame counts that disagree
    truth = read_motion(run.truth_motion)
    write_motion(run.motion_limbs, Motion(truth.positions_world[:50], truth.fps, truth.joints))
    assert main(["smooth", str(run_dir)]) == 2
    assert "50 frames" in capsys.readouterr().err
    assert not run.motion.exists()


def test_defaults_on_a_limb_result_halve_the_jitter_and_keep_the_error(tmp_path):
    """The stage's defaults on the sample's real limb result (60 frames, K = 6)."""
    out = copy_sample(tmp_path / "run", 60)
    assert main(["limbs", str(out), "--basis-size", "6"]) == 0
    assert main(["smooth", str(out)]) == 0
    run = RunFolder(out)
    truth = read_motion(run.truth_motion).positions_world
    limbs = read_motion(run.motion_limbs).positions_world
    smoothed = read_motion(run.motion).positions_world
    e0, e1 = _err_mm(limbs[:, LIMBS], truth[:, LIMBS]), _err_mm(smoothed[:, LIMBS], truth[:, LIMBS])
    # the benchmark's criterion is "never worse" (missed there by up to 0.3 mm, docs/smoothing.md); this
    # short sample is not one of its scenes, so allow a little (measured +1.03 mm at the rigid skeleton's
    # jerk sigma; docs/smoothing.md)
    assert e1 < e0 + 1.2
    assert jitter(smoothed, 30) < 0.5 * jitter(limbs, 30)


def test_a_new_limb_result_is_what_smoothing_reads(run_dir):
    run = RunFolder(run_dir)
    assert main(["smooth", str(run_dir), "--no-marginals"]) == 0
    truth = read_motion(run.truth_motion)
    newer = Motion(truth.positions_world + 0.01, truth.fps, truth.joints, diagnostics={"limbs": {"run": 2}})
    write_motion(run.motion_limbs, newer)  # as if `artraj limbs` ran again
    newer_bytes = run.motion_limbs.read_bytes()
    assert main(["smooth", str(run_dir), "--no-marginals"]) == 0
    assert run.motion_limbs.read_bytes() == newer_bytes  # the limb stage's file, never the smoothing stage's
    assert read_motion(run.motion).diagnostics["limbs"] == {"run": 2}


def test_an_old_layout_limb_result_in_motion_json_moves_to_motion_limbs_json(run_dir):
    """A folder of the old layout: the old limb stage wrote motion.json alone. It is smoothed as before, and
    becomes motion_limbs.json (the same bytes) when the smoothed motion.json is written."""
    run = RunFolder(run_dir)
    run.motion_limbs.replace(run.motion)
    limb_bytes = run.motion.read_bytes()
    assert run.latest_motion() == run.motion and run.limb_result() == run.motion
    assert main(["smooth", str(run_dir), "--no-marginals"]) == 0
    assert run.motion_limbs.read_bytes() == limb_bytes
    assert "smoothing" in read_motion(run.motion).diagnostics
    smoothed = run.motion.read_bytes()
    assert main(["smooth", str(run_dir), "--no-marginals"]) == 0  # again: now from motion_limbs.json
    assert run.motion_limbs.read_bytes() == limb_bytes
    assert json.loads(run.motion.read_bytes())["frames"] == json.loads(smoothed)["frames"]


def test_keypoints_where_the_camera_is_null_are_refused(run_dir, capsys):
    """The one rule of every stage (artraj.pipeline.checks.posed_where_seen): no keypoints in an unposed frame."""
    run = RunFolder(run_dir)
    doc = json.loads(run.cameras.read_text())
    doc["frames"][9]["T_cam_world"] = None
    run.cameras.write_text(json.dumps(doc))
    assert main(["smooth", str(run_dir)]) == 2
    err = capsys.readouterr().err
    assert "cameras.json: frames[9].T_cam_world: null" in err and "keypoints2d.json" in err
    assert not run.motion.exists()


def test_rigid_graph_keeps_one_length_per_bone_and_its_rotations_give_the_positions(scene):
    """The default graph: root pose, joint rotations and one length per bone (artraj.core.rig)."""

    truth = scene.motion.positions_world
    noisy = _noisy(scene, sigma_m=0.01)
    lengths = bone_lengths_from_positions(truth)
    res = smooth_motion(noisy, scene.cameras, scene.keypoints, lengths, SmoothingOptions(sigma_prior_m=0.03))
    X = res.motion.positions_world
    par = [JOINTS.index(PARENTS[j]) for j in JOINTS[1:]]
    d = np.linalg.norm(X[:, 1:] - X[:, par], axis=-1)
    assert d.std(axis=0).max() < 1e-6  # exactly rigid (the free graph: millimetres)
    assert np.abs(res.rig.positions(X[:, 0]) - X).max() < 1e-9
    # lengths estimated within a couple of cm of the truth's, each with a marginal sigma of millimetres
    assert np.abs(res.rig.lengths_m[1:] - lengths[1:]).max() < 0.03
    assert np.all((res.rig.length_sigma_m[1:] > 1e-4) & (res.rig.length_sigma_m[1:] < 0.01))
    # No rigid artraj15 skeleton fits this motion capture exactly (its spine bends by 4 cm): the rig
    # fitted to the truth itself is 13.7 mm off. The graph ends near that floor from 1 cm of noise per
    # coordinate (measured 20.7 mm with the pairs tied, 20.2 one length per bone, at the rigid jerk sigma
    # 10.5; 19.6 and 19.1 at the free points' 12.5; the free graph 15.4), with the jitter removed
    from artraj.core.rig import fit_rotations, parent_indices, rest_offsets, rig_positions
    off = rest_offsets(truth, lengths)
    floor = _err_mm(rig_positions(truth[:, 0], fit_rotations(truth, off), off, parent_indices()), truth)
    assert 12 < floor < 15
    assert _err_mm(X, truth) < floor + 7.5
    assert jitter(X, 30) < 0.1 * jitter(noisy.positions_world, 30)
    # knees and elbows turn about their hinge (soft, 0.05 rad)
    from artraj.core.rig import HINGES
    R = res.rig.rotations_world
    for upper, lower, h in HINGES:
        off = np.linalg.norm(R[:, JOINTS.index(lower)] @ h - R[:, JOINTS.index(upper)] @ h, axis=-1)
        assert off.max() < 0.2, (upper, lower)


def test_left_and_right_bones_share_one_length_by_default(scene):
    """The default rigid graph ties each left-right pair of bones (artraj.core.smoothing.length_tie). Given
    lengths that disagree left to right by +-3 cm (as a noisy limb result's medians do), the fitted pairs
    are equal and come back near the truth's pair means; with the pairs apart, some stay more than 1 cm apart."""
    from artraj.core.skeleton import MIRROR
    from artraj.core.smoothing import length_tie

    tie = length_tie(True)
    assert tie.shape == (14, 8) and np.all(tie.sum(axis=1) == 1)
    truth = scene.motion.positions_world
    lengths = bone_lengths_from_positions(truth)
    given = lengths.copy()
    for j, name in enumerate(JOINTS):
        if name.startswith("l_"):
            given[j] += 0.03
            given[JOINTS.index(MIRROR[name])] -= 0.03
    noisy = _noisy(scene, sigma_m=0.01)
    opts = SmoothingOptions(sigma_prior_m=0.03)
    res = smooth_motion(noisy, scene.cameras, scene.keypoints, given, opts)
    L, d = res.rig.lengths_m, res.diagnostics["bone_lengths_m"]
    pairs = [(JOINTS.index(n), JOINTS.index(MIRROR[n])) for n in JOINTS if n.startswith("l_")]
    assert len(pairs) == 6
    for left, right in pairs:
        assert abs(L[left] - L[right]) < 1e-9
        assert d[JOINTS[left]] == d[JOINTS[right]]
        assert abs(res.rig.length_sigma_m[left] - res.rig.length_sigma_m[right]) < 1e-12
        # the truth's pair mean to within 1.5 cm (the given lengths were 3 cm off on each side)
        assert abs(L[left] - 0.5 * (lengths[left] + lengths[right])) < 0.015, JOINTS[left]
    X = res.motion.positions_world
    par = [JOINTS.index(PARENTS[j]) for j in JOINTS[1:]]
    bone = np.linalg.norm(X[:, 1:] - X[:, par], axis=-1)
    assert np.abs(bone - L[1:]).max() < 1e-6  # the positions are the tied rig's forward kinematics
    apart = smooth_motion(noisy, scene.cameras, scene.keypoints, given,
                          SmoothingOptions(sigma_prior_m=0.03, symmetric_lengths=False, marginals=False))
    assert max(abs(apart.rig.lengths_m[a] - apart.rig.lengths_m[b]) for a, b in pairs) > 0.01


def test_stage_writes_equal_left_and_right_lengths(run_dir):
    """motion.json's rig: the left and right bones of a pair have one length (to 1e-6 m, its rounding);
    --asymmetric-lengths gives each bone its own."""
    from artraj.core.skeleton import MIRROR
    from artraj.pipeline.formats import read_motion_rig

    run = RunFolder(run_dir)
    left = [n for n in JOINTS if n.startswith("l_")]
    assert main(["smooth", str(run_dir), "--no-marginals"]) == 0
    L = read_motion_rig(run.motion).lengths_m
    assert max(abs(L[JOINTS.index(n)] - L[JOINTS.index(MIRROR[n])]) for n in left) <= 1e-6
    assert main(["smooth", str(run_dir), "--no-marginals", "--asymmetric-lengths"]) == 0
    L = read_motion_rig(run.motion).lengths_m
    assert max(abs(L[JOINTS.index(n)] - L[JOINTS.index(MIRROR[n])]) for n in left) > 1e-4


def test_a_length_the_images_would_collapse_is_held(scene):
    # shoulder keypoints drawn on the neck in every frame: the reprojection alone would shrink the
    # shoulders towards nothing; the graph holds them at the input's length and says so
    from artraj.core.smoothing import LENGTH_RANGE

    truth = scene.motion.positions_world
    lengths = bone_lengths_from_positions(truth)
    px = scene.keypoints.points_px.copy()
    for side in ("l_shoulder", "r_shoulder"):
        px[:, JOINTS.index(side)] = px[:, JOINTS.index("neck")]
    kp = Keypoints2D(px, scene.keypoints.scores, scene.keypoints.image_size, scene.keypoints.fps,
                     scene.keypoints.joints)
    opts = SmoothingOptions(sigma_prior_m=0.1, sigma_jerk_mps3=60.0, sigma_length_m=0.1)
    res = smooth_motion(_noisy(scene, 0.01), scene.cameras, kp, lengths, opts)
    got = res.diagnostics["bone_lengths_m"]
    assert set(res.diagnostics["lengths_held"]) >= {"l_shoulder", "r_shoulder"}
    want = 0.5 * (lengths[JOINTS.index("l_shoulder")] + lengths[JOINTS.index("r_shoulder")])
    assert LENGTH_RANGE[0] * want < got["l_shoulder"] == got["r_shoulder"] < LENGTH_RANGE[1] * want
    assert abs(got["l_shoulder"] - want) < 0.005
    # the clean keypoints hold nothing
    clean = smooth_motion(_noisy(scene, 0.01), scene.cameras, scene.keypoints, lengths, opts)
    assert clean.diagnostics["lengths_held"] == []


def test_jerk_sigma_default_depends_on_the_graph():
    """None resolves to the graph's own default (the rigid skeleton is jerkier at the same sigma); a given
    sigma is kept; the stage's flag leaves it unset."""
    from artraj.core.smoothing import FREE_JERK_MPS3, RIGID_JERK_MPS3
    from artraj.pipeline.smooth import Config

    assert (RIGID_JERK_MPS3, FREE_JERK_MPS3) == (10.5, 12.5)
    assert SmoothingOptions().sigma_jerk_mps3 == 10.5
    assert SmoothingOptions(rigid=False).sigma_jerk_mps3 == 12.5
    assert SmoothingOptions(rigid=False, sigma_jerk_mps3=60.0).sigma_jerk_mps3 == 60.0
    assert Config().smoothing_options().sigma_jerk_mps3 == 10.5
    assert Config(free_points=True).smoothing_options().sigma_jerk_mps3 == 12.5
    with pytest.raises(ValueError, match="sigma_jerk_mps3=0.0"):
        SmoothingOptions(sigma_jerk_mps3=0.0)


def test_presmoothed_start_is_the_least_squares_of_prior_and_jerk():
    """The rigid graph's start: the banded solve equals the dense normal equations, frames without a
    prior are bridged, and a straight line (no jerk) is kept."""
    from artraj.core.smoothing import _presmoothed

    F = 20
    D = np.zeros((F - 3, F))
    for i, c in enumerate([-1.0, 3.0, -3.0, 1.0]):
        D[np.arange(F - 3), np.arange(F - 3) + i] = c
    rng = np.random.default_rng(0)
    X = rng.normal(size=(F, 2, 3))
    sigma = rng.uniform(0.5, 2.0, (F, 2))
    sigma[5:8, 0] = np.inf  # no prior there
    out = _presmoothed(X, sigma, 0.3)
    for j in range(2):
        p = 1.0 / sigma[:, j] ** 2
        p = np.maximum(p, 1e-9 * p.max())
        ref = np.linalg.solve(np.diag(p) + D.T @ D / 0.3**2, p[:, None] * X[:, j])
        assert np.abs(out[:, j] - ref).max() < 1e-10
    line = np.arange(F)[:, None, None] * np.array([0.01, -0.02, 0.03]) + np.zeros((F, 2, 3))
    assert np.abs(_presmoothed(line, sigma, 1e-3) - line).max() < 1e-9


def test_torso_shape_estimates_the_torso_offsets_as_vectors(scene):
    """``torso_shape`` (off by default): the torso's rest offsets are unknown vectors, a pair's right one
    the left's mirror; the skeleton stays exactly rigid. From 1 cm of noise on this walk it ends at
    20.1 mm against 20.7 with the input's median directions (measured)."""
    truth = scene.motion.positions_world
    noisy = _noisy(scene, sigma_m=0.01)
    lengths = bone_lengths_from_positions(truth)
    res = {ts: smooth_motion(noisy, scene.cameras, scene.keypoints, lengths,
                             SmoothingOptions(sigma_prior_m=0.03, torso_shape=ts, marginals=ts))
           for ts in (False, True)}
    X, rig = res[True].motion.positions_world, res[True].rig
    par = [JOINTS.index(PARENTS[j]) for j in JOINTS[1:]]
    assert np.linalg.norm(X[:, 1:] - X[:, par], axis=-1).std(axis=0).max() < 1e-6
    assert np.abs(rig.positions(X[:, 0]) - X).max() < 1e-9
    o, mirror = rig.offsets_m, np.array([-1.0, 1.0, 1.0])
    for left, right in (("l_hip", "r_hip"), ("l_shoulder", "r_shoulder")):
        assert np.abs(o[JOINTS.index(right)] - mirror * o[JOINTS.index(left)]).max() < 1e-12
    # the head's direction in the neck's axes moved off the input's median plane (z = 0 there by construction)
    assert abs(res[False].rig.offsets_m[JOINTS.index("head"), 2]) < 1e-12
    assert abs(o[JOINTS.index("head"), 2]) > 1e-4
    assert np.all((rig.length_sigma_m[1:] > 1e-4) & (rig.length_sigma_m[1:] < 0.01))
    e = {ts: _err_mm(r.motion.positions_world, truth) for ts, r in res.items()}
    assert 19.5 < e[True] < 20.5 and 20.2 < e[False] < 21.2
