"""The learned bone-direction prior: lattice, densities, conditioning, mirroring, and the limb stage with it."""

from __future__ import annotations

import numpy as np
import pytest

from artraj.core.limbs import default_options, reconstruct_limbs
from artraj.core.pose_prior import PosePrior, bone_directions, fibonacci_sphere, nearest, swing_frames
from artraj.core.priors import PriorKind
from artraj.core.skeleton import JOINTS, LIMB_JOINTS, TORSO, Skeleton, bone_lengths_from_positions
from artraj.core.synthetic import CameraKind, SceneOptions, make_scene
from artraj.pipeline.mocap import load_mocap
from tests.paths import MOCAP_CLIPS

CLIPS = MOCAP_CLIPS
J = {j: i for i, j in enumerate(JOINTS)}


def test_fibonacci_lattice_is_unit_and_even():
    g = fibonacci_sphere(500)
    np.testing.assert_allclose(np.linalg.norm(g, axis=1), 1.0, atol=1e-12)
    cos = g @ g.T
    np.fill_diagonal(cos, -1)
    spacing = np.degrees(np.arccos(cos.max(axis=1)))  # each point's nearest neighbour
    # 500 cells of 4 pi / 500 sr: about 9 degrees apart, none crowded, none isolated
    assert 6.0 < spacing.min() and spacing.max() < 11.0
    x = np.array([[0.0, 1.0, 0.0], [np.nan, 0, 0]])
    i = nearest(g, x)
    assert i[1] == -1 and g[i[0]] @ x[0] > np.cos(np.radians(7))


def _standing(n: int, rng) -> np.ndarray:
    """(n, 15, 3) a Y-up body facing +Z, legs straight down; each arm either hangs straight down
    or has its upper arm down-forward and its forearm bent forward (horizontal), at random."""
    X = np.zeros((n, len(JOINTS), 3))
    X[:, J["pelvis"]] = [0, 1.0, 0]
    X[:, J["l_hip"]], X[:, J["r_hip"]] = [0.1, 1.0, 0], [-0.1, 1.0, 0]
    X[:, J["neck"]] = [0, 1.5, 0]
    X[:, J["l_shoulder"]], X[:, J["r_shoulder"]] = [0.2, 1.5, 0], [-0.2, 1.5, 0]
    X[:, J["head"]] = [0, 1.75, 0.05]
    for side in ("l", "r"):
        bent = rng.random(n)[:, None] < 0.5
        upper = np.where(bent, [0.0, -0.7071, 0.7071], [0.0, -1.0, 0.0])
        lower = np.where(bent, [0.0, 0.0, 1.0], upper)
        X[:, J[f"{side}_elbow"]] = X[:, J[f"{side}_shoulder"]] + 0.3 * upper
        X[:, J[f"{side}_wrist"]] = X[:, J[f"{side}_elbow"]] + 0.25 * lower
        X[:, J[f"{side}_knee"]] = X[:, J[f"{side}_hip"]] + [0, -0.45, 0]
        X[:, J[f"{side}_ankle"]] = X[:, J[f"{side}_knee"]] + [0, -0.45, 0]
    return X


def test_densities_peak_where_the_data_is_and_condition_on_the_parent():
    X = _standing(400, np.random.default_rng(0))
    prior = PosePrior.fit([X], n_grid=600, n_parent=200, n_up=50)
    down, forward, back = np.array([[0, -1.0, 0]]), np.array([[0, 0, 1.0]]), np.array([[0, 0, -1.0]])
    # upper arm: down and down-forward are seen, straight back never
    assert prior.nll("l_elbow", down)[0] < prior.nll("l_elbow", back)[0] - 3
    # the same table serves the right arm, mirrored
    np.testing.assert_allclose(prior.nll("r_elbow", down), prior.nll("l_elbow", down))
    # forearm given the upper arm: forward after a down-forward upper arm, down after a hanging one
    up_fwd = np.array([[0, -0.7071, 0.7071]])
    assert prior.nll("l_wrist", forward, up_fwd)[0] < prior.nll("l_wrist", down, up_fwd)[0] - 3
    assert prior.nll("l_wrist", down, down)[0] < prior.nll("l_wrist", forward, down)[0] - 3
    # the floor keeps every direction possible, and nothing is cheaper than the bone's best
    assert np.isfinite(prior.nll("l_wrist", back, down)).all()
    assert prior.nll("l_elbow", down)[0] >= prior.nll_floor("l_elbow") - 1e-9
    with pytest.raises(ValueError, match="needs the upper bone"):
        prior.nll("l_wrist", down)


def test_swing_frames_take_the_hanging_bone_to_each_direction():
    u = fibonacci_sphere(64)
    R = swing_frames(u)
    np.testing.assert_allclose(R @ np.array([0, -1.0, 0]), u, atol=1e-12)
    np.testing.assert_allclose(np.einsum("nij,nkj->nik", R, R), np.tile(np.eye(3), (64, 1, 1)), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    # a swing without twist: a bone swung forward keeps the torso's x as its own
    np.testing.assert_allclose(swing_frames(np.array([[0, 0, 1.0]]))[0] @ [1.0, 0, 0], [1.0, 0, 0], atol=1e-12)
    # straight up (the axis ill-defined): half a turn about x
    np.testing.assert_allclose(swing_frames(np.array([[0, 1.0, 0]]))[0], np.diag([1.0, -1.0, -1.0]))


def test_lower_bone_falls_back_on_its_flexion_where_the_upper_bone_was_not_seen():
    # the data's upper arms hang or point down-forward; never sideways. Given a sideways upper arm,
    # the swing fallback carries the elbow's flexions over (forearm straight on: likely; hanging down
    # the torso: not), the marginal one the forearm's directions in the torso frame (the reverse)
    X = _standing(400, np.random.default_rng(0))
    side, down = np.array([[1.0, 0, 0]]), np.array([[0, -1.0, 0]])
    swing = PosePrior.fit([X], n_grid=600, n_parent=200, n_up=50, lower_fallback="swing")
    marginal = PosePrior.fit([X], n_grid=600, n_parent=200, n_up=50, lower_fallback="marginal")
    # measured: swing -1.0 straight, 7.1 down; marginal 7.1 straight, -1.1 down
    assert swing.nll("l_wrist", side, side)[0] < swing.nll("l_wrist", down, side)[0] - 6
    assert marginal.nll("l_wrist", down, side)[0] < marginal.nll("l_wrist", side, side)[0] - 6
    assert swing.settings["lower_fallback"] == "swing" and swing.settings["lower_samples"] == 2000.0
    with pytest.raises(ValueError, match="lower_fallback"):
        PosePrior.fit([X[:20]], n_grid=100, n_parent=50, n_up=20, lower_fallback="nearest")


def test_bone_directions_mirror_the_right_side():
    X = _standing(10, np.random.default_rng(1))
    d = bone_directions(X, JOINTS)
    np.testing.assert_allclose(d["l_knee"], d["r_knee"], atol=1e-12)
    np.testing.assert_allclose(d["up"], np.tile([0, 1.0, 0], (10, 1)), atol=1e-12)


def test_arrays_round_trip_and_are_checked():
    prior = PosePrior.fit([_standing(100, np.random.default_rng(2))], n_grid=200, n_parent=50, n_up=20)
    header, arrays = prior.to_arrays()
    again = PosePrior.from_arrays(header, arrays)
    v = fibonacci_sphere(50)
    np.testing.assert_allclose(again.nll("l_wrist", v, v[::-1]), prior.nll("l_wrist", v, v[::-1]), atol=0.01)
    with pytest.raises(ValueError, match="format"):
        PosePrior.from_arrays({**header, "format": "artraj.pose_prior/0"}, arrays)
    with pytest.raises(ValueError, match="shapes"):
        PosePrior.from_arrays(header, {**arrays, "lower_forearm": arrays["lower_forearm"][:-1]})


def test_learned_prior_beats_the_hand_set_rules_on_another_subject():
    """Trained on the shipped walk and hop clips of subjects 131 and 02, tested on subject 01's
    playground jumps (another activity): the learned prior chooses the mirror side better."""
    train = [load_mocap(CLIPS / c) for c in ("cmu131_01_walk_bvh11.bvh", "cmu131_03_hop_bvh11.bvh",
                                              "cmu02_01_walk_ccrig60.bvh")]
    prior = PosePrior.fit([m.positions_world[::4] for m in train])
    test = load_mocap(CLIPS / "cmu01_01_playground_jumps_mb.bvh")
    li = [J[j] for j in LIMB_JOINTS]
    errors = {"anatomical": [], "learned": []}
    for start in (10, 350):
        scene = make_scene(test, np.random.default_rng(0),
                           SceneOptions(camera=CameraKind.STATIONARY_NEAR, n_frames=150, start_frame=start))
        truth = scene.motion.positions_world
        skel = Skeleton(lengths_m=bone_lengths_from_positions(truth))
        for name, opts in (("anatomical", default_options(PriorKind.ANATOMICAL)),
                           ("learned", default_options(PriorKind.LEARNED, pose_prior=prior))):
            est, _ = reconstruct_limbs(scene.cameras, scene.keypoints, scene.motion.subset(TORSO), skel, opts)
            errors[name].append(np.mean(np.linalg.norm(est.positions_world[:, li] - truth[:, li], axis=-1)))
    # measured: 45.2 and 27.8 mm (anatomical 42.8, 47.5; learned 26.3, 29.3)
    assert np.mean(errors["learned"]) < np.mean(errors["anatomical"]) - 0.010
    assert np.mean(errors["learned"]) < 0.035


def test_learned_needs_a_prior():
    with pytest.raises(ValueError, match="needs a pose_prior"):
        default_options(PriorKind.LEARNED)


def test_torso_tilt_table():
    # bodies standing upright, some leaning 30 degrees forward: the up in the torso frame is +y or
    # tilted back towards -z (a torso leaning forward sees the world's up behind its spine)
    X = _standing(300, np.random.default_rng(3))
    lean = np.radians(30)
    R = np.array([[1, 0, 0], [0, np.cos(lean), -np.sin(lean)], [0, np.sin(lean), np.cos(lean)]])  # about x
    bent = X.copy()
    bent[:100] = (X[:100] - X[:100, J["pelvis"]][:, None]) @ R.T + X[:100, J["pelvis"]][:, None]
    prior = PosePrior.fit([bent], n_grid=600, n_parent=100, n_up=30)
    upright = np.array([[0, 1.0, 0]])
    leaning = np.array([[0, np.cos(lean), -np.sin(lean)]])
    lying = np.array([[0, 0, 1.0]])
    assert prior.nll_torso_up(upright)[0] < 0.5 and prior.nll_torso_up(upright)[0] < prior.nll_torso_up(leaning)[0]
    assert prior.nll_torso_up(leaning)[0] < prior.nll_torso_up(lying)[0] - 3
    # left and right pooled: leaning left costs what leaning right does
    side = np.array([[np.sin(0.3), np.cos(0.3), 0], [-np.sin(0.3), np.cos(0.3), 0]])
    # the smooth version follows the table and is continuous (the lattice's nearest point is not
    # mirror-symmetric, so the sides are compared on it)
    f = prior.torso_up_smooth()
    a, b = f(side)
    assert abs(a - b) < 0.15
    np.testing.assert_allclose(f(np.vstack([upright, leaning, lying])), prior.nll_torso_up(
        np.vstack([upright, leaning, lying])), atol=0.6)
    t = np.radians(np.linspace(0, 60, 61))
    path = f(np.stack([np.zeros_like(t), np.cos(t), np.sin(t)], -1))
    assert np.abs(np.diff(path)).max() < 0.5
    # round trip, and a file built before the table loads without it
    header, arrays = prior.to_arrays()
    np.testing.assert_allclose(PosePrior.from_arrays(header, arrays).nll_torso_up(leaning),
                               prior.nll_torso_up(leaning), atol=0.01)
    old = PosePrior.from_arrays({k: v for k, v in header.items() if k != "torso_up"},
                                {k: v for k, v in arrays.items() if k != "torso_up"})
    assert old.log_torso_up is None
    with pytest.raises(ValueError, match="no torso table"):
        old.nll_torso_up(upright)
    with pytest.raises(ValueError, match="torso table of shape"):
        PosePrior.from_arrays(header, {**arrays, "torso_up": arrays["torso_up"][:-1]})


def test_pair_table_couples_the_thighs_of_a_gait():
    # a gait: the thighs swing in antiphase (one forward when the other is back), the arms hang;
    # given the left thigh forward, the right thigh's density peaks backward, and the other way round
    X = _standing(400, np.random.default_rng(4))
    swing = np.radians(30) * np.sin(np.linspace(0, 8 * np.pi, 400))
    for side, s in (("l", 1.0), ("r", -1.0)):
        d = np.stack([np.zeros(400), -np.cos(s * swing), np.sin(s * swing)], axis=1)
        X[:, J[f"{side}_knee"]] = X[:, J[f"{side}_hip"]] + 0.45 * d
        X[:, J[f"{side}_ankle"]] = X[:, J[f"{side}_knee"]] + 0.45 * d
    prior = PosePrior.fit([X], n_grid=600, n_parent=100, n_up=30, pairs=("upper_arm", "thigh"))
    assert prior.has_pair("r_knee") and not prior.has_pair("r_wrist")
    assert not PosePrior.fit([X], n_grid=200, n_parent=50, n_up=20).has_pair("r_knee")  # arms only by default
    fwd = np.array([[0, -np.cos(0.5), np.sin(0.5)]])
    back = np.array([[0, -np.cos(0.5), -np.sin(0.5)]])
    for joint in ("r_knee", "l_knee"):
        # the bone's own table cannot tell forward from back (both seen as often) ...
        assert abs(prior.nll(joint, fwd)[0] - prior.nll(joint, back)[0]) < 0.5
        # ... its partner can: the table's peak given the partner forward lies backward, and vice versa
        assert prior.nll_pair(joint, back, fwd)[0] < prior.nll_pair(joint, fwd, fwd)[0] - 2
        assert prior.nll_pair(joint, fwd, back)[0] < prior.nll_pair(joint, back, back)[0] - 2
    best = prior.grid[np.argmax(prior.log_pair["thigh"][nearest(prior.parent_grid, fwd)[0]])]
    assert best[2] < -0.3 and best[1] < -0.7
    # the right side is the left mirrored: a right thigh out to its right given a left one out to its left
    out_l, out_r = np.array([[0.5, -0.866, 0]]), np.array([[-0.5, -0.866, 0]])
    np.testing.assert_allclose(prior.nll_pair("r_knee", out_r, out_l), prior.nll_pair("l_knee", out_l, out_r))
    # round trip; a file built before the table loads without it
    header, arrays = prior.to_arrays()
    np.testing.assert_allclose(PosePrior.from_arrays(header, arrays).nll_pair("r_knee", back, fwd),
                               prior.nll_pair("r_knee", back, fwd), atol=0.01)
    old = PosePrior.from_arrays({k: v for k, v in header.items() if k != "pair"},
                                {k: v for k, v in arrays.items() if not k.startswith("pair_")})
    assert old.log_pair is None
    with pytest.raises(ValueError, match="no thigh pair table"):
        old.nll_pair("r_knee", back, fwd)
    assert not old.has_pair("r_elbow")


def test_pair_prior_in_the_limb_stage():
    """The upper arms' pair table through the limb stage: two passes, one, or none, and a prior
    without the table (a file built before it) solving each arm alone."""
    train = [load_mocap(CLIPS / c) for c in ("cmu131_01_walk_bvh11.bvh", "cmu02_01_walk_ccrig60.bvh")]
    prior = PosePrior.fit([m.positions_world[::4] for m in train], n_grid=400, n_parent=100, n_up=30)
    assert prior.has_pair("l_elbow") and prior.has_pair("r_elbow")
    header, arrays = prior.to_arrays()
    old = PosePrior.from_arrays({k: v for k, v in header.items() if k != "pair"},
                                {k: v for k, v in arrays.items() if not k.startswith("pair_")})
    test = load_mocap(CLIPS / "cmu01_01_playground_jumps_mb.bvh")
    scene = make_scene(test, np.random.default_rng(0),
                       SceneOptions(camera=CameraKind.STATIONARY_NEAR, n_frames=60, start_frame=10))
    skel = Skeleton(lengths_m=bone_lengths_from_positions(scene.motion.positions_world))
    out = {}
    for name, p, mode in (("two-pass", prior, "two-pass"), ("off", prior, "off"), ("old", old, "two-pass")):
        est, _ = reconstruct_limbs(scene.cameras, scene.keypoints, scene.motion.subset(TORSO), skel,
                                   default_options(PriorKind.LEARNED, pose_prior=p, pair_prior=mode))
        out[name] = est
        assert np.isfinite(est.positions_world).all()
    assert out["two-pass"].diagnostics["options"]["pair_tables"] == ["upper_arm"]
    assert out["old"].diagnostics["options"]["pair_tables"] == []
    # without the table, two passes are the limbs alone; the legs and head never see the arms' table
    np.testing.assert_array_equal(out["old"].positions_world, out["off"].positions_world)
    legs = [J[j] for j in ("head", "l_knee", "r_knee", "l_ankle", "r_ankle")]
    np.testing.assert_array_equal(out["two-pass"].positions_world[:, legs], out["off"].positions_world[:, legs])
