"""The limb method on constructed scenes: exact recovery without noise."""

import numpy as np
import pytest

from artraj.core.basis import dct_basis
from artraj.core.camera import CameraTrack, Intrinsics, look_at
from artraj.core.limbs import LimbOptions, Program, reconstruct_limbs
from artraj.core.priors import PriorKind
from artraj.core.skeleton import JOINTS, LIMB_JOINTS, PARENTS, TORSO, Skeleton, anthropometric_lengths
from artraj.core.spherical import SphericalTrajectory, fit_spherical, from_angles, pole_rotation, to_angles
from artraj.core.synthetic import UP_WORLD
from artraj.core.tracks import Keypoints2D, Motion


def smooth_body(F: int, k: int, rng: np.random.Generator) -> np.ndarray:
    """(F, 15, 3) a body whose limb angles lie exactly in a K-term DCT basis."""
    L = anthropometric_lengths(1.7)
    theta = dct_basis(F, k)
    X = np.zeros((F, len(JOINTS), 3))
    t = np.linspace(0, 1, F)
    X[:, 0] = np.stack([1.2 * t - 0.6, 0.95 + 0.02 * np.sin(3 * t), 0.3 * t], 1)
    torso = {"l_hip": [L[1], 0, 0], "r_hip": [-L[2], 0, 0], "neck": [0, L[3], 0]}
    for j, off in torso.items():
        X[:, JOINTS.index(j)] = X[:, 0] + off
    X[:, JOINTS.index("l_shoulder")] = X[:, JOINTS.index("neck")] + [L[4], 0, 0]
    X[:, JOINTS.index("r_shoulder")] = X[:, JOINTS.index("neck")] - [L[5], 0, 0]
    rest = {"head": [0, 1, 0.3], "l_elbow": [0.1, -1, 0.1], "r_elbow": [-0.1, -1, 0.1], "l_wrist": [0, -1, 0.6],
            "r_wrist": [0, -1, 0.6], "l_knee": [0.05, -1, 0.15], "r_knee": [-0.05, -1, 0.15],
            "l_ankle": [0, -1, -0.3], "r_ankle": [0, -1, -0.3]}
    for j in LIMB_JOINTS:
        i, p = JOINTS.index(j), JOINTS.index(PARENTS[j])
        d0 = np.asarray(rest[j], float)
        R = pole_rotation(np.array([d0, d0 + [0.3, 0, 0], d0 + [0, 0, 0.3]]))
        th0, ph0 = to_angles(d0[None] / np.linalg.norm(d0), R)
        a_th = np.zeros(k)
        a_ph = np.zeros(k)
        a_th[0], a_ph[0] = th0[0] * np.sqrt(F), ph0[0] * np.sqrt(F)
        a_th[1:] = rng.normal(scale=0.25, size=k - 1) / np.arange(1, k)
        a_ph[1:] = rng.normal(scale=0.25, size=k - 1) / np.arange(1, k)
        X[:, i] = X[:, p] + SphericalTrajectory(R, a_th, a_ph, L[i]).relative(theta)
    return X


def orbit_cameras(X: np.ndarray, dist: float = 4.0) -> CameraTrack:
    F = len(X)
    target = X[:, 0].mean(0)
    ang = np.linspace(-np.pi / 4, np.pi / 4, F)
    T = np.stack([look_at(target + dist * np.array([np.sin(a), 0.5 / dist, np.cos(a)]), target, UP_WORLD) for a in ang])
    return CameraTrack(Intrinsics.from_fov(960, 540, 60), T, units="m")


@pytest.mark.parametrize("seed", [0, 1])
def test_noise_free_moving_camera_recovered_under_1mm(seed):
    F, k = 90, 6
    rng = np.random.default_rng(seed)
    X = smooth_body(F, k, rng)
    cams = orbit_cameras(X)
    uv = cams.project(X)
    kp = Keypoints2D(uv, np.ones(uv.shape[:2]), (960, 540), 30.0)
    L = anthropometric_lengths(1.7)
    root = Motion(X[:, [JOINTS.index(j) for j in TORSO]], 30.0, TORSO)
    est, results = reconstruct_limbs(cams, kp, root, Skeleton(lengths_m=L), LimbOptions(k=k, prior=PriorKind.NONE, program=Program.FRAMES))
    err = np.linalg.norm(est.positions_world - X, axis=-1)
    assert err.max() < 1e-3, {j: float(err[:, JOINTS.index(j)].max()) for j in LIMB_JOINTS}
    assert all(r.reprojection_rms_px < 0.01 for r in results)


def test_unwrap_across_the_seam():
    # a trajectory circling the pole crosses phi = +-pi; unwrapped it stays continuous
    F = 200
    phi = np.linspace(0, 4 * np.pi, F)
    theta = np.full(F, 1.2)
    R = np.eye(3)
    rel = from_angles(theta, phi, 0.3, R)
    th, ph = to_angles(rel, R)
    assert np.max(np.abs(np.diff(ph))) < 0.1
    np.testing.assert_allclose(ph - ph[0], phi - phi[0], atol=1e-9)
    np.testing.assert_allclose(th, theta, atol=1e-9)


def test_pole_is_away_from_the_trajectory():
    F = 120
    t = np.linspace(0, 2 * np.pi, F)
    rel = np.stack([np.cos(t), 0.2 * np.sin(3 * t), np.sin(t)], 1)  # near the x-z plane
    R = pole_rotation(rel)
    assert abs(abs(R[2] @ [0, 1, 0]) - 1) < 0.05  # pole along y, far from every direction
    sph = fit_spherical(rel * 0.3 / np.linalg.norm(rel, axis=1, keepdims=True), dct_basis(F, 20), 0.3)
    back = sph.relative(dct_basis(F, 20))
    assert np.abs(np.linalg.norm(back, axis=1) - 0.3).max() < 1e-12


def test_knee_hinge_plane_prior():
    from artraj.core.priors import violation

    thigh = np.array([[0.0, -1.0, 0.0]])  # body axes: x left, y up, z forward
    bent_back = np.array([[0.0, -np.cos(0.8), -np.sin(0.8)]])  # flexed 46 deg in the sagittal plane
    assert violation("l_ankle", bent_back, thigh)[0] == 0.0
    # the same flexion with the hinge axis turned by hip rotation within 40 degrees: still fine
    psi = np.radians(30)
    turned = np.array([[np.sin(0.8) * np.sin(psi), -np.cos(0.8), -np.sin(0.8) * np.cos(psi)]])
    assert violation("l_ankle", turned, thigh)[0] == pytest.approx(0.0, abs=1e-12)
    # bent sideways by the same angle (the mirror image of a flexed shank seen from the front):
    # out of plane by the flexion minus what 40 degrees of hip rotation allows
    sideways = np.array([[np.sin(0.8), -np.cos(0.8), 0.0]])
    v = violation("l_ankle", sideways, thigh)[0]
    expected = 0.8 - np.arcsin(np.sin(0.8) * np.sin(np.radians(40)))
    assert v == pytest.approx(expected, rel=1e-9)
    # hyperextension (shank forward) is a violation too
    forward = np.array([[0.0, -np.cos(0.8), np.sin(0.8)]])
    assert violation("l_ankle", forward, thigh)[0] > np.radians(30)


def test_elbow_hinge_plane_prior():
    from artraj.core.priors import DEFAULT_TUNING, violation

    upper = np.array([[0.0, -1.0, 0.0]])  # the arm hanging; body axes: x left, y up, z forward
    flexed = np.array([[0.0, -np.cos(1.2), np.sin(1.2)]])  # forearm forward, 69 deg of flexion
    assert violation("l_wrist", flexed, upper)[0] == 0.0
    # turned towards the belly by 60 degrees of humeral rotation: within the 70 allowed
    psi = np.radians(60)
    across = np.array([[-np.sin(1.2) * np.sin(psi), -np.cos(1.2), np.sin(1.2) * np.cos(psi)]])
    assert violation("l_wrist", across, upper)[0] == pytest.approx(0.0, abs=1e-12)
    # straight out sideways (90 degrees of rotation): out of plane by what 70 degrees does not allow
    sideways = np.array([[np.sin(1.2), -np.cos(1.2), 0.0]])
    expected = 1.2 - np.arcsin(np.sin(1.2) * np.sin(np.radians(DEFAULT_TUNING.humeral_rotation_deg)))
    assert violation("l_wrist", sideways, upper)[0] == pytest.approx(expected, rel=1e-9)
    assert violation("r_wrist", sideways * [[-1, 1, 1]], upper)[0] == pytest.approx(expected, rel=1e-9)


def test_child_segment_choice_keeps_one_child_sign_per_child_segment():
    from artraj.core.priors import child_segment_choice

    # the child's + candidate is cheap in frames 0-2 and its - candidate in 3-5: per frame the
    # stretch would pay nothing, but frames 0-5 are one child segment (no graze), so it pays the
    # better single sign there (3.0); frame 7, outside the child's segments, pays its minimum
    costs = np.array([[0, 0, 0, 1, 1, 1, 5, 2.0],
                      [1, 1, 1, 0, 0, 0, 5, 3.0]])
    frames = np.ones(8, bool)
    frames[6] = False  # not in the knee's stretch
    cost, sign = child_segment_choice(costs, [(0, 6)], frames)
    assert cost == pytest.approx(3.0 + 2.0)
    np.testing.assert_array_equal(sign, [0, 0, 0, 0, 0, 0, 0, 1])  # 3 against 3: the hinge does not choose
    cost, sign = child_segment_choice(costs, [(0, 3), (3, 6)], frames)
    assert cost == pytest.approx(0.0 + 2.0)
    np.testing.assert_array_equal(sign, [1, 1, 1, -1, -1, -1, 0, 1])
    cost, sign = child_segment_choice(costs, [], frames)
    assert cost == pytest.approx(2.0)
    np.testing.assert_array_equal(sign, [1, 1, 1, -1, -1, -1, 0, 1])


def test_a_gap_is_bridged_without_swinging():
    # a limb swinging at 0.5 Hz, 1 cm noise, a 25-frame gap, a 30-vector basis whose first 12
    # coefficients are free: without the gap's terms the free coefficients swing the endpoint
    # 0.42 m off inside the gap (measured); with them 0.18 m, the seen frames unchanged (0.08 m with
    # the acceleration alone, which a sinusoid suits: it carries the swing on through the gap; see
    # the next test for the walking ankle it throws out)
    from artraj.core.basis import dct_basis

    F = 120
    t = np.arange(F)
    ang = 0.8 * np.sin(2 * np.pi * t / 60)
    rel = np.stack([np.sin(ang), -np.cos(ang), 0.1 * np.ones(F)], axis=1)
    rel *= 0.4 / np.linalg.norm(rel, axis=1, keepdims=True)
    noisy = rel + np.random.default_rng(0).normal(0, 0.01, rel.shape)
    noisy[40:65] = np.nan
    B = dct_basis(F, 30)
    err = {}
    for factor in (0.0, None):
        sph = fit_spherical(noisy, B, 0.4, accel_ridge=1e-2, free_k=12, gap_factor=factor)
        err[factor] = np.linalg.norm(sph.relative(B) - rel, axis=1)
    assert err[0.0][40:65].max() > 0.3
    assert err[None][40:65].max() < 0.21
    seen = np.isfinite(noisy[:, 0])
    assert err[None][seen].mean() < 1.05 * err[0.0][seen].mean()


def _benchmark_scene(clip: str, camera: str, seed: int, n_frames: int, start_frame: int):
    """A scene as the limb benchmark draws it (a shipped CMU clip, 2 px noise, 5% missing)."""
    from artraj.core.synthetic import CameraKind, SceneOptions, make_scene
    from artraj.pipeline.mocap import load_mocap
    from benchmarks.limbs import CLIPS

    return make_scene(load_mocap(CLIPS / clip), np.random.default_rng(seed),
                      SceneOptions(camera=CameraKind(camera), n_frames=n_frames, start_frame=start_frame))


def _joint_errors(scene, options: LimbOptions) -> dict[str, np.ndarray]:
    """Per limb joint, (F,) metres from the truth of the limb stage with the true torso and lengths."""
    from artraj.core.skeleton import bone_lengths_from_positions

    truth = scene.motion.positions_world
    motion, _ = reconstruct_limbs(scene.cameras, scene.keypoints, scene.motion.subset(TORSO),
                                  Skeleton(lengths_m=bone_lengths_from_positions(truth)), options)
    return {j: np.linalg.norm(motion.positions_world[:, JOINTS.index(j)] - truth[:, JOINTS.index(j)], axis=1)
            for j in LIMB_JOINTS}


def test_a_long_gap_is_bridged_by_the_shortest_way(monkeypatch):
    # the walk-by scene of the limb benchmark (CMU 131_01): the right ankle is unseen for 28-29
    # frames while the shank swings forwards and back. With the acceleration rows alone the
    # refinement carries the end velocities on and throws the shank out the other way (432 mm
    # mean error in the gap, measured); with the long gap's velocity rows 90 mm, the seen frames
    # unchanged (27 -> 29 mm)
    import artraj.core.basis as basis

    scene = _benchmark_scene("cmu131_01_walk_bvh11.bvh", "walkby", 3, 150, 60)
    unseen = ~np.all(np.isfinite(scene.keypoints.joint("r_ankle")), axis=1)
    assert unseen[25:54].all() and unseen.sum() < 40  # one long gap
    err = {}
    for factor in (0.0, basis.GAP_VELOCITY_FACTOR):
        monkeypatch.setattr(basis, "GAP_VELOCITY_FACTOR", factor)
        err[factor] = _joint_errors(scene, LimbOptions())["r_ankle"]
    no_velocity, ours = err[0.0], err[basis.GAP_VELOCITY_FACTOR]
    assert no_velocity[25:54].mean() > 0.3
    assert ours[25:54].mean() < 0.15
    assert ours[~unseen].mean() < 1.15 * no_velocity[~unseen].mean()


def test_the_elbows_and_knees_choice_guides_their_childs():
    # the hop clip seen by the orbiting camera of the limb benchmark (seed 0): the wrists' and
    # ankles' mean error is 59 mm when they decide alone, 50 mm when the candidate farther from
    # the point the elbow's (knee's) program chose pays the small cost (measured; the left wrist
    # 48 -> 21 mm); the elbows and knees, decided before, are the same either way
    scene = _benchmark_scene("cmu131_03_hop_bvh11.bvh", "orbit90", 0, 150, 90)
    alone = _joint_errors(scene, LimbOptions(parent_choice_weight=0.0))
    guided = _joint_errors(scene, LimbOptions())
    assert LimbOptions().parent_choice_weight > 0
    ends = ("l_wrist", "r_wrist", "l_ankle", "r_ankle")
    assert np.mean([guided[j].mean() for j in ends]) < 0.9 * np.mean([alone[j].mean() for j in ends])
    assert guided["l_wrist"].mean() < 0.6 * alone["l_wrist"].mean()
    for j in ("l_elbow", "r_elbow", "l_knee", "r_knee", "head"):
        np.testing.assert_array_equal(guided[j], alone[j])


def test_gap_rows_add_velocity_only_across_long_gaps():
    from artraj.core.basis import GAP_VELOCITY_MIN_FRAMES, dct_basis, gap_rows

    F, n = 60, GAP_VELOCITY_MIN_FRAMES
    B = dct_basis(F, F)
    seen = np.ones(F, bool)
    seen[[5, 9]] = False  # two dropped frames: their accelerations only
    assert gap_rows(B, seen).shape == (2, F)
    seen[30 : 30 + n] = False  # a long run: its n accelerations and n + 1 velocities
    rows = gap_rows(B, seen)
    assert rows.shape == (2 + n + n + 1, F)
    ramp = B.T @ np.arange(F, dtype=float)  # a ramp of slope 1 (the full basis spans it)
    np.testing.assert_allclose((rows @ ramp)[-(n + 1) :], 1.0, atol=1e-9)
    np.testing.assert_allclose((rows @ ramp)[: 2 + n], 0.0, atol=1e-9)


def test_elbow_hyperextension_follows_the_upper_arm():
    from artraj.core.priors import violation

    # arm raised forwards: flexion takes the forearm up, so a forearm dropping 40 degrees below
    # the upper arm's line is hyperextended by 40 - 15 degrees
    forward = np.array([[0.0, 0.0, 1.0]])
    up = np.array([[0.0, np.sin(0.7), np.cos(0.7)]])
    down = np.array([[0.0, -np.sin(0.7), np.cos(0.7)]])
    assert violation("l_wrist", up, forward)[0] == 0.0
    assert violation("l_wrist", down, forward)[0] == pytest.approx(0.7 - np.radians(15), rel=1e-9)
    # arm held out sideways: the humerus' rotation sets the axis, so no direction is ruled out
    sideways = np.array([[1.0, 0.0, 0.0]])
    for lower in (up, down, -forward):
        assert violation("l_wrist", lower, sideways)[0] == 0.0


def test_wrist_hinge_cue_picks_the_elbow_branch_on_mocap(walk_scene):
    # with the true shoulders, each elbow candidate pays the hinge its wrist's ray leaves below
    # it: on the decisive frames of this scene the true elbow pays 0.014 m^2 in all, its mirror
    # 0.79 (measured, with the forearm's soft band), and the cue favours the true one in 34
    # frames against 2
    from artraj.core.candidates import ray_sphere_candidates
    from artraj.core.priors import body_frames, child_hinge_costs
    from artraj.core.skeleton import bone_lengths_from_positions

    X = walk_scene.motion.positions_world
    L = bone_lengths_from_positions(X)
    C, rays = walk_scene.cameras.rays_world(walk_scene.keypoints.points_px)
    body = body_frames({j: X[:, JOINTS.index(j)] for j in JOINTS})
    true_cost = mirror_cost = right = wrong = 0.0
    for j, c in (("l_elbow", "l_wrist"), ("r_elbow", "r_wrist")):
        i, p, k = JOINTS.index(j), JOINTS.index(PARENTS[j]), JOINTS.index(c)
        cand = ray_sphere_candidates(C, rays[:, i], X[:, p], L[i])
        dp, dm = cand.points(np.ones(60)), cand.points(-np.ones(60))
        pair = child_hinge_costs(c, (dp, dm), X[:, p], C, rays[:, k], L[k], body, 20.0)
        cp, cm = (np.minimum(costs[0], costs[1]) for costs, _ in pair)
        d = X[:, i] - X[:, p]
        plus = np.linalg.norm(dp - d, axis=1) <= np.linalg.norm(dm - d, axis=1)
        ct, cw = np.where(plus, cp, cm), np.where(plus, cm, cp)
        dec = cand.observed & (cand.half > 0.3 * L[i])
        true_cost += ct[dec].sum()
        mirror_cost += cw[dec].sum()
        right += np.sum((ct < cw)[dec])
        wrong += np.sum((ct > cw)[dec])
    assert true_cost < 0.05 * mirror_cost
    assert right >= 5 * max(wrong, 1)


def test_forearm_turned_far_pays_a_little():
    # 60 degrees of humeral rotation is within the 70-degree limit (no violation) but beyond the
    # soft band's 40: a tenth of the limit's cost for the excess
    from artraj.core.priors import DEFAULT_TUNING, candidate_costs, preference, violation

    upper = np.array([[0.0, -1.0, 0.0]])
    psi = np.radians(60)
    across = np.array([[-np.sin(1.2) * np.sin(psi), -np.cos(1.2), np.sin(1.2) * np.cos(psi)]])
    assert violation("l_wrist", across, upper)[0] == pytest.approx(0.0, abs=1e-12)
    excess = np.arcsin(np.sin(1.2) * np.sin(psi)) - np.arcsin(np.sin(1.2) * np.sin(np.radians(40)))
    assert preference("l_wrist", across, upper)[0] == pytest.approx(excess, rel=1e-9)
    assert preference("l_ankle", across, upper)[0] == 0.0  # no band for the shank
    cp, _ = candidate_costs("l_wrist", (across, across), np.eye(3)[None], upper, 0.25, 100.0)
    assert cp[0] == pytest.approx(100.0 * 0.25**2 * DEFAULT_TUNING.soft_weight * excess**2, rel=1e-9)


def test_thigh_adducted_beyond_the_soft_band_pays_a_little():
    # body axes x left, y up, z forward; the left thigh hanging, turned by a degrees towards the
    # right leg (adduction) or away from it (abduction)
    from artraj.core.priors import DEFAULT_TUNING, preference, violation

    limit_deg, soft_deg = DEFAULT_TUNING.hip_adduction_deg, DEFAULT_TUNING.hip_adduction_soft_deg

    def thigh(add_deg: float) -> np.ndarray:
        a = np.radians(add_deg)
        return np.array([[-np.sin(a), -np.cos(a), 0.0]])

    assert preference("l_knee", thigh(soft_deg - 5), None)[0] == 0.0
    assert preference("l_knee", thigh(-40.0), None)[0] == 0.0  # abduction: no band
    assert preference("l_knee", thigh(25.0), None)[0] == pytest.approx(np.radians(25.0 - soft_deg))
    assert violation("l_knee", thigh(25.0), None)[0] == 0.0  # inside the limit: a preference only
    assert violation("l_knee", thigh(limit_deg + 5), None)[0] == pytest.approx(np.radians(5))
    # the right thigh mirrors it: adduction turns it towards +x
    assert preference("r_knee", thigh(-25.0), None)[0] == pytest.approx(np.radians(25.0 - soft_deg))


@pytest.fixture(scope="module")
def walk_scene():
    return _benchmark_scene("cmu131_01_walk_bvh11.bvh", "stationary_far", 0, 60, 60)


def test_knee_hinge_picks_the_ankle_branch_on_mocap(walk_scene):
    # with the true knee, the hinge-plane prior puts nearly every decisive ankle frame on the
    # true intersection (measured 1.00 on this scene; the smoothness alone is near chance)
    from artraj.core.candidates import ray_sphere_candidates
    from artraj.core.limbs import _priors
    from artraj.core.priors import body_frames
    from artraj.core.segments import solve_segments
    from artraj.core.skeleton import bone_lengths_from_positions

    X = walk_scene.motion.positions_world
    L = bone_lengths_from_positions(X)
    C, rays = walk_scene.cameras.rays_world(walk_scene.keypoints.points_px)
    pos = {j: X[:, JOINTS.index(j)] for j in JOINTS}
    body = body_frames(pos)
    for j in ("l_ankle", "r_ankle"):
        i, p = JOINTS.index(j), JOINTS.index(PARENTS[j])
        cand = ray_sphere_candidates(C, rays[:, i], X[:, p], L[i])
        pp, pm = _priors(j, cand, body, X[:, p] - pos[PARENTS[PARENTS[j]]], L[i], LimbOptions())
        sol = solve_segments(cand, 6, pp, pm, radius_m=L[i])
        d = X[:, i] - X[:, p]
        truth = np.where(np.linalg.norm(cand.points(np.ones(60)) - d, axis=1)
                         <= np.linalg.norm(cand.points(-np.ones(60)) - d, axis=1), 1, -1)
        decisive = cand.observed & (cand.half > 0.3 * L[i])
        assert decisive.sum() >= 10
        assert np.mean(sol.sign[decisive] == truth[decisive]) >= 0.9, j


def test_default_beats_the_papers_method_on_mocap(walk_scene):
    # 60 frames of CMU walking from 5 m, 2 px noise, 5% missing: measured 33 mm (default)
    # against 201 mm (prior none, the paper's method) and a per-frame oracle of 22 mm
    from artraj.core.skeleton import bone_lengths_from_positions

    X = walk_scene.motion.positions_world
    skel = Skeleton(lengths_m=bone_lengths_from_positions(X))
    root = walk_scene.motion.subset(TORSO)
    li = [JOINTS.index(j) for j in LIMB_JOINTS]
    errs = {}
    for prior in (PriorKind.NONE, PriorKind.ANATOMICAL):
        est, results = reconstruct_limbs(walk_scene.cameras, walk_scene.keypoints, root, skel, LimbOptions(prior=prior))
        errs[prior] = 1000 * np.mean(np.linalg.norm(est.positions_world[:, li] - X[:, li], axis=-1))
        if prior is PriorKind.ANATOMICAL:
            assert all(r.diagnostics()["certified"] for r in results)
    assert errs[PriorKind.ANATOMICAL] < 60, errs
    assert errs[PriorKind.ANATOMICAL] < 0.3 * errs[PriorKind.NONE], errs


def test_free_basis_size_is_cross_validated_per_limb(walk_scene):
    # the segment program's limbs pick the refinement's unpenalised basis by held-out keypoints:
    # every limb records the held-out error of each candidate size (pixels, near the 2 px noise)
    # and uses the best; --basis-size overrides it
    from artraj.core.skeleton import bone_lengths_from_positions

    X = walk_scene.motion.positions_world
    skel = Skeleton(lengths_m=bone_lengths_from_positions(X))
    root = walk_scene.motion.subset(TORSO)
    _, results = reconstruct_limbs(walk_scene.cameras, walk_scene.keypoints, root, skel, LimbOptions())
    for r in results:
        cv = r.diagnostics()["cv_reprojection_px"]
        assert sorted(int(k) for k in cv) == [6, 9, 12, 15], r.joint  # 0.1 to 0.25 of 60 frames
        assert r.k == int(min(cv, key=cv.get)), (r.joint, cv)
        assert 1.0 < cv[str(r.k)] < 8.0, (r.joint, cv)
    _, fixed = reconstruct_limbs(walk_scene.cameras, walk_scene.keypoints, root, skel, LimbOptions(k=8))
    assert all(r.k == 8 and not r.diagnostics()["cv_reprojection_px"] for r in fixed)


def test_unknown_lengths_are_measured_from_the_rays(walk_scene):
    """Subject 131's arms are about 16% shorter than the anthropometric table gives for the height;
    the parent's distance to the rays measures them within a few per cent: the 90th percentile
    within 3% with the true parents (measured), the default 75th within 9% (it is lower because a
    real root stage's noisy torso moves the distances up; see docs/limbs.md)."""
    from artraj.core.candidates import ray_sphere_candidates
    from artraj.core.limbs import _length_from_rays
    from artraj.core.skeleton import bone_lengths_from_positions

    X = walk_scene.motion.positions_world
    true = bone_lengths_from_positions(X)
    table = Skeleton(lengths_m=np.full(len(JOINTS), np.nan)).filled(1.53)
    C, rays = walk_scene.cameras.rays_world(walk_scene.keypoints.points_px)
    opts = LimbOptions()
    for j in ("l_elbow", "r_elbow", "l_wrist", "r_wrist", "l_knee", "r_ankle"):
        i, p = JOINTS.index(j), JOINTS.index(PARENTS[j])
        cand = ray_sphere_candidates(C, rays[:, i], X[:, p], table.length(j))
        est = _length_from_rays(j, cand, table.length(j), LimbOptions(length_percentile=90))
        assert abs(est / true[i] - 1) < 0.04, (j, est, true[i], table.length(j))
        est = _length_from_rays(j, cand, table.length(j), opts)
        assert abs(est / true[i] - 1) < 0.09, (j, est, true[i], table.length(j))
        if j.endswith(("elbow", "wrist")):
            assert abs(table.length(j) / true[i] - 1) > 0.12  # the table alone is far off
    # the paper's method (prior none) keeps the table's length, and so does the head
    cand = ray_sphere_candidates(C, rays[:, JOINTS.index("l_wrist")], X[:, JOINTS.index("l_elbow")], 0.22)
    assert _length_from_rays("l_wrist", cand, 0.22, LimbOptions(prior="none")) == 0.22
    assert _length_from_rays("head", cand, 0.22, opts) == 0.22
    with pytest.raises(ValueError, match="length_percentile"):
        LimbOptions(length_percentile=120)
    with pytest.raises(ValueError, match="parent_choice_weight"):
        LimbOptions(parent_choice_weight=-0.1)


def test_options_take_names_as_well_as_enums():
    from artraj.core.limbs import Program

    opts = LimbOptions(prior="anatomical", program="frames")
    assert opts.program is Program.FRAMES and opts.prior is PriorKind.ANATOMICAL
    with pytest.raises(ValueError):
        LimbOptions(program="viterbi")


def _with_depths(scene, sign: float = 1.0, scale: float = 0.3) -> Keypoints2D:
    """The scene's keypoints with a detector's depths as MediaPipe gives them: relative to the hips'
    midpoint, in pixels at the hips' distance, 1 / ``scale`` times too deep (``sign`` -1: backwards)."""
    X = scene.motion.positions_world
    T = scene.cameras.T_cam_world
    Zc = np.einsum("fi,fji->fj", T[:, 2, :3], X) + T[:, 2, 3][:, None]
    hips = (Zc[:, JOINTS.index("l_hip")] + Zc[:, JOINTS.index("r_hip")]) / 2
    f = scene.cameras.K()[:, 0, 0]
    depth = sign * (Zc - hips[:, None]) * (f / hips)[:, None] / scale
    kp = scene.keypoints
    return Keypoints2D(kp.points_px, kp.scores, kp.image_size, kp.fps, kp.joints, np.where(kp.seen, depth, np.nan))


def test_depth_hints_pick_the_legs_branch_and_only_when_asked(walk_scene):
    # a still camera, the paper's method (no prior): the legs' mirror choice is near chance, and the
    # detector's depths decide it (measured: legs 223 mm without, 68 with the true depths, 296 with
    # them reversed); the arms do not use them (DEPTH_HINT_JOINTS)
    from artraj.core.limbs import DEPTH_HINT_JOINTS
    from artraj.core.skeleton import bone_lengths_from_positions

    X = walk_scene.motion.positions_world
    skel = Skeleton(lengths_m=bone_lengths_from_positions(X))
    root = walk_scene.motion.subset(TORSO)
    legs = [JOINTS.index(j) for j in DEPTH_HINT_JOINTS if j != "head"]
    arms = [JOINTS.index(j) for j in LIMB_JOINTS if j not in DEPTH_HINT_JOINTS]

    def run(kp, weight):
        est, _ = reconstruct_limbs(walk_scene.cameras, kp, root, skel, LimbOptions(prior="none", depth_weight=weight))
        e = 1000 * np.linalg.norm(est.positions_world - X, axis=-1)
        return est.positions_world, e[:, legs].mean(), e[:, arms].mean()

    plain, legs_plain, arms_plain = run(walk_scene.keypoints, 0.0)
    same, _, _ = run(_with_depths(walk_scene), 0.0)
    np.testing.assert_array_equal(same, plain)  # weight 0: depths present or not, the same result
    _, legs_hint, arms_hint = run(_with_depths(walk_scene), 3.0)
    _, legs_wrong, _ = run(_with_depths(walk_scene, sign=-1.0), 3.0)
    assert legs_hint < 0.4 * legs_plain and legs_hint < 90, (legs_plain, legs_hint)
    assert legs_wrong > legs_plain + 20, (legs_plain, legs_wrong)
    assert abs(arms_hint - arms_plain) < 1e-6  # an arm's choice does not read its depth


def test_depth_options_are_checked():
    with pytest.raises(ValueError, match="depth_weight"):
        LimbOptions(depth_weight=-1)
    with pytest.raises(ValueError, match="depth_scale"):
        LimbOptions(depth_scale=0)


def test_the_knee_hinge_reads_the_ankles_depth_hint(walk_scene):
    # the knee's segment program chooses an ankle with each knee candidate (the hinge below it) and
    # passes it on to the ankle's program; with depth hints on, that choice weighs the ankle's
    # detected depth as the ankle's own program does (measured on this scene, the true knee signs,
    # ankles within 5 cm: left 0.80 / 0.80 / 0.16, right 0.66 / 0.72 / 0.38 without hints, with
    # the true depths, with them reversed)
    from artraj.core.candidates import ray_sphere_candidates
    from artraj.core.limbs import _ChildHinge, default_options
    from artraj.core.priors import body_frames
    from artraj.core.skeleton import bone_lengths_from_positions
    from artraj.pipeline.prior import load_prior

    X = walk_scene.motion.positions_world
    F, L = len(X), bone_lengths_from_positions(X)
    J = {j: i for i, j in enumerate(JOINTS)}
    centers, rays = walk_scene.cameras.rays_world(walk_scene.keypoints.points_px)
    body = body_frames({j: X[:, J[j]] for j in TORSO})
    opts = default_options(PriorKind.LEARNED, pose_prior=load_prior(), depth_weight=3.0)
    depths = {s: _with_depths(walk_scene, s).depth_px for s in (1.0, -1.0)}
    for side in ("l", "r"):
        hip, knee, ankle = J[f"{side}_hip"], J[f"{side}_knee"], J[f"{side}_ankle"]
        cand = ray_sphere_candidates(centers, rays[:, knee], X[:, hip], L[knee])
        near_plus = (np.linalg.norm(cand.points(np.ones(F)) - (X[:, knee] - X[:, hip]), axis=1)
                     <= np.linalg.norm(cand.points(-np.ones(F)) - (X[:, knee] - X[:, hip]), axis=1))
        sign = np.where(near_plus, 1, -1)
        bounds = np.concatenate([[0], np.flatnonzero(np.diff(sign)) + 1, [F]])
        segments = list(zip(bounds[:-1].tolist(), bounds[1:].tolist()))
        child = (X[:, hip], centers, rays[:, ankle], float(L[ankle]))
        share = {}
        for name, depth in (("plain", None), ("hinted", depths[1.0]), ("reversed", depths[-1.0])):
            hint = None if depth is None else (walk_scene.cameras, depth[:, ankle] - depth[:, knee])
            hinge = _ChildHinge(f"{side}_knee", cand, child, body, opts, walk_scene.cameras.up_world, hint)
            err = np.linalg.norm(hinge.implied_child(segments, sign[bounds[:-1]]) - X[:, ankle], axis=1)
            share[name] = np.mean(err[np.isfinite(err)] < 0.05)
        assert share["hinted"] >= share["plain"] and share["reversed"] < share["plain"] - 0.2, (side, share)
