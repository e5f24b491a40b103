"""``artraj export``: BVH and GLB read back by real readers (ours, bvhio, Blender, the Khronos validator).

Input: the true motion of the embedded sample (CMU 131_01 walk, all 15
joints, 30 fps) and its skeleton. Its spine is not rigid (pelvis -> neck
varies by 4 cm as the back bends), so the default export stretches neck and
head; ``--rigid`` is checked on a motion made rigid by construction.
"""

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pygltflib
import pytest
from scipy.spatial.transform import Rotation

from artraj.core.kinematics import forward_kinematics
from artraj.core.retarget import LIMBS, exact_mask, rest_pose, solve_animation
from artraj.core.skeleton import JOINTS
from artraj.core.tracks import Motion
from artraj.pipeline.cli import main
from artraj.pipeline.export.bvh import continuous_euler_deg
from artraj.pipeline.export.gltf import body_mesh, root_rest_position
from artraj.pipeline.formats import read_motion, read_skeleton, write_motion
from artraj.pipeline.mocap.bvh import read_bvh
from tests.paths import REPO

ROOT = REPO
SAMPLE = ROOT / "data_samples" / "walk_orbit90_synth"
BLENDER = shutil.which("blender")
NODE = shutil.which("node")
VALIDATOR = ROOT / "tools" / "js" / "node_modules" / "gltf-validator"
BLENDER_SCRIPT = ROOT / "tests" / "blender" / "import_check.py"
TOL_M = 1e-3  # the issue's 1 mm


def _truth(n: int | None = None) -> Motion:
    m = read_motion(SAMPLE / "truth" / "motion.json")
    return m if n is None else Motion(m.positions_world[:n], m.fps, m.joints, m.units)


def _run(tmp_path: Path, motion: Motion, name: str = "run") -> Path:
    run = tmp_path / name
    run.mkdir()
    shutil.copy(SAMPLE / "skeleton.json", run / "skeleton.json")
    shutil.copy(SAMPLE / "cameras.json", run / "cameras.json")
    write_motion(run / "motion.json", motion)
    return run


def _bvh_positions(path: Path) -> np.ndarray:
    """(F, 15, 3) artraj15 positions from our BVH reader, file units."""
    b = read_bvh(path)
    return b.positions()[:, [b.index(j) for j in JOINTS]]


def _bvhio_positions(path: Path, n_frames: int) -> np.ndarray:
    import bvhio

    root = bvhio.readAsHierarchy(str(path))
    joints = {j.Name: j for j, _, _ in root.layout()}
    out = np.empty((n_frames, len(JOINTS), 3))
    for f in range(n_frames):
        root.loadPose(f)
        out[f] = [tuple(joints[n].PositionWorld) for n in JOINTS]
    return out


def _err(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.linalg.norm(a - b, axis=-1)


# --- BVH read back by our reader and bvhio --------------------------------


def test_bvh_read_by_our_reader_and_bvhio_equals_motion(tmp_path):
    truth = _truth()
    run = _run(tmp_path, truth)
    assert main(["export", str(run), "--format", "bvh"]) == 0
    path = run / "export" / "motion.bvh"
    assert not (run / "export" / "motion.glb").exists()
    b = read_bvh(path)
    assert b.n_frames == 150 and b.frame_time_s == pytest.approx(1 / 30, abs=1e-8)
    assert [n for n, e in zip(b.names, b.end_site) if not e] == [
        "pelvis", "l_hip", "l_knee", "l_ankle", "r_hip", "r_knee", "r_ankle", "neck", "l_shoulder", "l_elbow",
        "l_wrist", "r_shoulder", "r_elbow", "r_wrist", "head"]
    assert sum(b.end_site) == 5  # head, wrists, ankles
    channels = dict(zip(b.names, b.channels))
    assert channels["pelvis"] == ("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation")
    # The mocap spine bends (neck and head change distance to their parents):
    # those two stretch; every other joint has exactly 3 rotation channels.
    assert {n for n in JOINTS if len(channels[n]) == 6} == {"pelvis", "neck", "head"}
    assert all(len(channels[n]) == 3 for n in JOINTS if n not in ("pelvis", "neck", "head"))
    ours = _bvh_positions(path)
    assert _err(ours, truth.positions_world).max() < TOL_M
    theirs = _bvhio_positions(path, truth.n_frames)
    assert _err(theirs, truth.positions_world).max() < TOL_M


def test_rigid_export_of_a_rigid_motion_is_exact_with_rotations_only(tmp_path):
    """A motion made by forward kinematics of the rest pose: --rigid needs no translations."""
    skel = read_skeleton(SAMPLE / "skeleton.json")
    rest = rest_pose(skel.joints, skel.parents, skel.lengths_m)
    rng = np.random.default_rng(0)
    f = 60
    t = np.arange(f) / 30.0
    # smooth random joint rotations, up to ~60 degrees, plus a turning, walking root
    rotvec = 0.6 * np.sin(2 * np.pi * (0.4 + rng.uniform(0, 0.8, (1, 15, 3))) * t[:, None, None]
                          + rng.uniform(0, 6.3, (1, 15, 3)))
    rotvec[:, 0] = np.stack([0 * t, 1.5 * t, 0 * t], axis=1)
    R = Rotation.from_rotvec(rotvec.reshape(-1, 3)).as_matrix().reshape(f, 15, 3, 3)
    root = np.stack([0.8 * t, 0.9 + 0.02 * np.sin(6 * t), 0.3 * t], axis=1)
    X, _ = forward_kinematics(rest.parents, rest.offsets, R, root)
    run = _run(tmp_path, Motion(X, 30.0))
    assert main(["export", str(run), "--format", "bvh", "--rigid"]) == 0
    b = read_bvh(run / "export" / "motion.bvh")
    assert all(len(c) == 3 for n, c, e in zip(b.names, b.channels, b.end_site) if n != "pelvis" and not e)
    assert _err(_bvh_positions(run / "export" / "motion.bvh"), X).max() < TOL_M
    # the default (stretch allowed) finds nothing to stretch here
    assert not solve_animation(X, rest).stretch.any()


def test_rigid_export_keeps_bone_lengths_of_the_skeleton(tmp_path):
    truth = _truth(60)
    run = _run(tmp_path, truth)
    assert main(["export", str(run), "--format", "bvh", "--rigid"]) == 0
    P = _bvh_positions(run / "export" / "motion.bvh")
    skel = read_skeleton(SAMPLE / "skeleton.json")
    for j, p in zip(skel.joints[1:], skel.parents[1:]):
        d = _err(P[:, JOINTS.index(j)], P[:, JOINTS.index(p)])
        assert np.abs(d - skel.length(j)).max() < 2e-6, j
    # What rigid bones cannot follow is kept where it does least harm: the spine's
    # direction is exact, so the upper body is off by no more than the spine's change
    # of length, and the hips (and legs) by the hip offset turned by the spine's sideways bend
    X = truth.positions_world
    spine = _err(X[:, JOINTS.index("neck")], X[:, 0])
    spine_error = np.abs(spine - skel.length("neck")).max()
    hip_line = X[:, JOINTS.index("l_hip")] - X[:, JOINTS.index("r_hip")]
    bend = np.abs(np.arcsin(np.sum(hip_line * (X[:, JOINTS.index("neck")] - X[:, 0]), axis=1)
                            / (np.linalg.norm(hip_line, axis=1) * spine))).max()
    err = _err(P, X).max(axis=0)
    upper = [JOINTS.index(j) for j in ("neck", "l_shoulder", "r_shoulder", "l_elbow", "r_elbow", "l_wrist", "r_wrist")]
    legs = [JOINTS.index(j) for j in ("l_hip", "r_hip", "l_knee", "r_knee", "l_ankle", "r_ankle")]
    assert 0.03 < spine_error < 0.05 and err[upper].max() < spine_error + TOL_M
    assert err[legs].max() < skel.length("l_hip") * np.sin(bend) + TOL_M


def test_units_and_up_axis_options(tmp_path):
    truth = _truth(30)
    run = _run(tmp_path, truth)
    assert main(["export", str(run), "--format", "bvh", "--units", "cm", "--up", "z", "--out", str(tmp_path / "o")]) == 0
    P = _bvh_positions(tmp_path / "o" / "motion.bvh")
    X = truth.positions_world
    expected = 100.0 * np.stack([X[..., 0], -X[..., 2], X[..., 1]], axis=-1)  # +Y up turned onto +Z
    assert _err(P, expected).max() < 0.1  # cm: 1 mm


def test_world_up_option_turns_a_z_up_world_upright(tmp_path):
    truth = _truth(30)
    X = truth.positions_world
    z_up = Motion(np.stack([X[..., 0], -X[..., 2], X[..., 1]], axis=-1), truth.fps)
    run = _run(tmp_path, z_up)
    (run / "cameras.json").unlink()
    assert main(["export", str(run), "--format", "bvh", "--world-up", "z"]) == 0
    assert _err(_bvh_positions(run / "export" / "motion.bvh"), X).max() < TOL_M


# --- rotations: swing and twist, continuity --------------------------------


def test_rotations_are_continuous_and_knees_bend_about_their_hinge():
    truth = _truth()
    skel = read_skeleton(SAMPLE / "skeleton.json")
    rest = rest_pose(skel.joints, skel.parents, skel.lengths_m)
    anim = solve_animation(truth.positions_world, rest)
    R = anim.local_rotations
    step = Rotation.from_matrix((np.swapaxes(R[:-1], -1, -2) @ R[1:]).reshape(-1, 3, 3)).magnitude()
    # no flips: a twist flip is a 180-degree turn between two frames; the fastest
    # genuine motion here is the right arm straightening by 35 degrees a frame
    assert np.rad2deg(step).max() < 60.0
    angles = continuous_euler_deg(R)
    assert np.abs(np.diff(angles, axis=0)).max() < 90.0
    # knees and elbows: the local rotation is about the rest hinge axis only
    for limb, (_, lower, _, hinge) in LIMBS.items():
        rv = Rotation.from_matrix(R[:, JOINTS.index(lower)]).as_rotvec()
        bent = np.linalg.norm(rv, axis=1) > np.deg2rad(20)
        assert bent.sum() > 10, limb
        along = np.abs(rv[bent] @ np.array(hinge)) / np.linalg.norm(rv[bent], axis=1)
        assert along.min() > 0.999, limb


def test_twist_of_a_limb_through_straight_has_no_flip():
    """An arm that straightens and bends the other way: the hinge axis turns smoothly, never by 180 degrees."""
    skel = read_skeleton(SAMPLE / "skeleton.json")
    rest = rest_pose(skel.joints, skel.parents, skel.lengths_m)
    X = np.tile(rest.world_positions + [0, 1.0, 0], (41, 1, 1))
    sh, el, wr = (JOINTS.index(n) for n in ("l_shoulder", "l_elbow", "l_wrist"))
    bend = np.deg2rad(np.linspace(60, -60, 41))  # elbow bend forward, through straight, to backward
    fore = skel.length("l_wrist")
    X[:, wr] = X[:, el] + fore * np.stack([np.cos(bend), 0 * bend, np.sin(bend)], axis=1)
    anim = solve_animation(X, rest)
    assert _err(anim.positions(), X).max() < 1e-9
    Rw = anim.local_rotations[:, sh]  # the shoulder's parent (neck) is still, so local == world up to a constant
    step = Rotation.from_matrix(np.swapaxes(Rw[:-1], -1, -2) @ Rw[1:]).magnitude()
    assert np.rad2deg(step).max() < 1e-6  # the upper arm does not move, so it must not twist either
    elbow = Rotation.from_matrix(anim.local_rotations[:, el]).as_rotvec()
    assert np.allclose(elbow[:, [0, 2]], 0, atol=1e-9)  # one hinge axis (-Y for the left arm) throughout
    assert np.all(np.diff(elbow[:, 1]) > 0)  # monotonic: -60 .. +60 degrees about -Y


# --- missing joints ---------------------------------------------------------


def _with_gaps(m: Motion) -> tuple[Motion, np.ndarray]:
    X = m.positions_world.copy()
    gaps = np.zeros(X.shape[:2], dtype=bool)
    for joint, frames in {"l_elbow": range(10, 15), "r_wrist": range(20, 23), "pelvis": range(30, 32),
                          "r_knee": range(0, 4), "head": range(35, 39)}.items():
        gaps[list(frames), JOINTS.index(joint)] = True
    X[gaps] = np.nan
    return Motion(X, m.fps), gaps


def _exact(m: Motion) -> np.ndarray:
    """(F, 15) where an export must reproduce m: the joint and all its ancestors
    known, and the ancestors' rotations solved from that frame's positions."""
    skel = read_skeleton(SAMPLE / "skeleton.json")
    rest = rest_pose(skel.joints, skel.parents, skel.lengths_m)
    solved = solve_animation(m.positions_world, rest).solved
    return exact_mask(np.all(np.isfinite(m.positions_world), axis=-1), solved, rest.parents)


def test_missing_joints_are_interpolated_in_rotation_and_known_ones_kept(tmp_path):
    truth = _truth(60)
    gappy, gaps = _with_gaps(truth)
    run = _run(tmp_path, gappy)
    assert main(["export", str(run), "--format", "bvh,glb"]) == 0
    P = _bvh_positions(run / "export" / "motion.bvh")
    assert np.all(np.isfinite(P))
    X = truth.positions_world
    err = _err(P, X)
    skel = read_skeleton(SAMPLE / "skeleton.json")
    par = rest_pose(skel.joints, skel.parents, skel.lengths_m).parents
    exact = _exact(gappy)
    assert exact.mean() > 0.85
    assert err[exact].max() < TOL_M
    # gaps: rotations slerped, so the filled joints stay near the truth (a walk, 30 fps, gaps <= 5 frames)
    assert err[gaps].max() < 0.05
    # bones keep their length through a gap (the elbow's and the knee's bones are rigid)
    for j in ("l_elbow", "r_knee", "l_wrist", "r_ankle"):
        k, p = JOINTS.index(j), par[JOINTS.index(j)]
        assert np.abs(_err(P[:, k], P[:, p]) - skel.length(j)).max() < 2e-6, j
    # the pelvis is interpolated linearly through its two missing frames
    mid = 0.5 * (X[29, 0] + X[32, 0])
    assert _err(P[30:32, 0], mid[None]).max() < 0.02


def test_a_missing_head_leaves_shoulders_and_arms_exact(tmp_path):
    truth = _truth(30)
    X = truth.positions_world.copy()
    X[:, JOINTS.index("head")] = np.nan
    X[10:15, JOINTS.index("l_shoulder")] = np.nan  # and a gap where the neck's twist cannot be solved at all
    run = _run(tmp_path, Motion(X, truth.fps))
    assert main(["export", str(run), "--format", "bvh"]) == 0
    P = _bvh_positions(run / "export" / "motion.bvh")
    arms = [JOINTS.index(j) for j in ("r_shoulder", "l_elbow", "r_elbow", "l_wrist", "r_wrist")]
    frames = np.r_[0:10, 15:30]
    assert _err(P[frames][:, arms], truth.positions_world[frames][:, arms]).max() < TOL_M
    # the head, never seen, keeps its rest offset in the neck frame: its bone length
    head, neck = JOINTS.index("head"), JOINTS.index("neck")
    assert np.abs(_err(P[:, head], P[:, neck]) - read_skeleton(SAMPLE / "skeleton.json").length("head")).max() < 2e-6


def test_a_joint_missing_everywhere_keeps_its_rest_pose(tmp_path):
    truth = _truth(20)
    X = truth.positions_world.copy()
    X[:, JOINTS.index("l_wrist")] = np.nan
    run = _run(tmp_path, Motion(X, truth.fps))
    assert main(["export", str(run), "--format", "bvh"]) == 0
    b = read_bvh(run / "export" / "motion.bvh")
    P = b.positions()[:, [b.index(j) for j in JOINTS]]
    sh, el, wr = (JOINTS.index(j) for j in ("l_shoulder", "l_elbow", "l_wrist"))
    assert _err(P[:, el], X[:, el]).max() < TOL_M  # the elbow itself is still known
    # the forearm keeps its rest pose relative to the upper arm: straight on
    upper = (P[:, el] - P[:, sh]) / np.linalg.norm(P[:, el] - P[:, sh], axis=1, keepdims=True)
    fore_m = read_skeleton(SAMPLE / "skeleton.json").length("l_wrist")
    assert _err(P[:, wr], P[:, el] + fore_m * upper).max() < 1e-5


# --- GLB ---------------------------------------------------------------------


def _glb_positions(path: Path) -> np.ndarray:
    """(F, 15, 3) joint positions by forward kinematics of the GLB's nodes and animation (pygltflib)."""
    g = pygltflib.GLTF2().load(str(path))
    blob = g.binary_blob()

    def data(acc_index):
        acc = g.accessors[acc_index]
        view = g.bufferViews[acc.bufferView]
        n = {"SCALAR": 1, "VEC3": 3, "VEC4": 4}[acc.type]
        a = np.frombuffer(blob, dtype=np.float32, count=acc.count * n, offset=view.byteOffset + (acc.byteOffset or 0))
        return a.reshape(acc.count, n)

    names = [n.name for n in g.nodes]
    idx = [names.index(j) for j in JOINTS]
    parent = {c: i for i, n in enumerate(g.nodes) for c in (n.children or [])}
    anim = g.animations[0]
    times = data(anim.samplers[0].input)[:, 0]
    f = len(times)
    T = np.array([[g.nodes[i].translation or [0, 0, 0]] * f for i in idx], dtype=float).transpose(1, 0, 2)
    Q = np.tile([0.0, 0, 0, 1], (f, 15, 1))
    for ch in anim.channels:
        k = idx.index(ch.target.node)
        values = data(anim.samplers[ch.sampler].output)
        if ch.target.path == "translation":
            T[:, k] = values
        else:
            Q[:, k] = values
    R = Rotation.from_quat(Q.reshape(-1, 4)).as_matrix().reshape(f, 15, 3, 3)
    parents = [-1 if i not in parent else idx.index(parent[i]) for i in idx]
    X, _ = forward_kinematics(parents, T, R)
    return X, times, g


def test_glb_holds_skeleton_skin_mesh_and_animation(tmp_path):
    truth = _truth(60)
    run = _run(tmp_path, truth)
    assert main(["export", str(run), "--format", "glb"]) == 0
    X, times, g = _glb_positions(run / "export" / "motion.glb")
    assert np.allclose(times, np.arange(60) / 30.0, atol=1e-6)
    assert _err(X, truth.positions_world).max() < TOL_M
    assert [n.name for n in g.nodes[:15]] == list(JOINTS)
    assert len(g.skins) == 1 and len(g.skins[0].joints) == 15
    prim = g.meshes[0].primitives[0]
    assert prim.attributes.JOINTS_0 is not None and prim.attributes.WEIGHTS_0 is not None
    assert g.accessors[prim.attributes.POSITION].count > 19 * 50  # 19 capsules
    paths = sorted((g.nodes[c.target.node].name, c.target.path) for c in g.animations[0].channels)
    assert paths == sorted([(j, "rotation") for j in JOINTS]
                           + [("pelvis", "translation"), ("neck", "translation"), ("head", "translation")])


@pytest.mark.parametrize("up", ["-0.3,0.2,0.93", "0,-1,0", "1,0,0"])
def test_report_viewer_turns_the_world_as_the_glb(up, tmp_path):
    """The report's 3D view and motion.glb turn a world's up onto +Y the same way (upside down too)."""
    from artraj.core.kinematics import rotation_onto
    from artraj.pipeline.report import viewer_positions

    truth = _truth(20)
    up_world = np.array([float(v) for v in up.split(",")])
    R = rotation_onto((0.0, 1.0, 0.0), up_world)  # a world whose up is up_world
    tilted = Motion(truth.positions_world @ R.T, truth.fps, truth.joints, truth.units)
    run = _run(tmp_path, tilted)
    assert main(["export", str(run), "--format", "glb", f"--world-up={up}"]) == 0
    X, _, _ = _glb_positions(run / "export" / "motion.glb")
    assert _err(X, truth.positions_world).max() < TOL_M
    assert _err(viewer_positions(tilted, up_world), X).max() < TOL_M


@pytest.mark.skipif(NODE is None or not VALIDATOR.exists(),
                    reason="node or tools/js/node_modules/gltf-validator missing (make test installs them: "
                           "scripts/install_system_tools.sh)")
def test_khronos_validator_reports_no_errors_or_warnings(tmp_path):
    gappy, _ = _with_gaps(_truth(60))
    run = _run(tmp_path, gappy)
    assert main(["export", str(run), "--format", "glb"]) == 0
    out = subprocess.run([NODE, str(ROOT / "tests" / "js" / "validate_gltf.cjs"), str(run / "export" / "motion.glb"),
                          str(VALIDATOR)], capture_output=True, text=True, timeout=120, check=True)
    report = json.loads(out.stdout)
    issues = report["issues"]
    assert (issues["numErrors"], issues["numWarnings"]) == (0, 0), issues["messages"]
    assert report["info"]["animationCount"] == 1 and report["info"]["totalVertexCount"] > 0


THREE = ROOT / "tools" / "js" / "node_modules" / "three"


@pytest.mark.skipif(NODE is None or not THREE.exists(),
                    reason="node or tools/js/node_modules/three missing (make test installs them: "
                           "scripts/install_system_tools.sh)")
def test_three_js_plays_both_files_as_the_motion(tmp_path):
    """three.js's BVHLoader (which adds position channels to OFFSETs) and GLTFLoader, played by its mixer."""
    truth = _truth(40)
    run = _run(tmp_path, truth)
    assert main(["export", str(run)]) == 0
    for kind in ("bvh", "glb"):
        out = subprocess.run([NODE, str(ROOT / "tests" / "js" / "three_positions.mjs"), kind,
                              str(run / "export" / f"motion.{kind}"), "40", "30", str(THREE), "0,20,39"],
                             capture_output=True, text=True, timeout=120, check=True)
        d = json.loads(out.stdout)
        P = np.array(d["positions"])[:, [d["names"].index(j) for j in JOINTS]]
        assert _err(P, truth.positions_world).max() < TOL_M, kind
    # the skin: as three.js deforms the mesh, every vertex of a bone's capsule stays at the
    # capsule's radius from the posed bone (bones that stretch excepted: their capsule is rigid)
    skel = read_skeleton(SAMPLE / "skeleton.json")
    anim = solve_animation(truth.positions_world, rest_pose(skel.joints, skel.parents, skel.lengths_m))
    body = body_mesh(anim, root_rest_position(anim))
    rigid = (body.child >= 0) & ~np.isin(body.child, np.flatnonzero(anim.stretch))
    assert rigid.sum() == 12 * np.count_nonzero(body.child == body.child[0])  # 12 of the 19 capsules
    for f, verts in d["skinned"].items():
        V = np.array(verts)[rigid]
        a = truth.positions_world[int(f), body.owner[rigid]]
        b = truth.positions_world[int(f), body.child[rigid]]
        u = np.clip(np.sum((V - a) * (b - a), axis=1) / np.sum((b - a) ** 2, axis=1), 0, 1)
        dist = np.linalg.norm(V - (a + u[:, None] * (b - a)), axis=1)
        assert np.abs(dist - body.radius[rigid]).max() < TOL_M, f


# --- Blender ---------------------------------------------------------------


def _blender_heads(kind: str, path: Path, frames: int, fps: float, tmp_path: Path,
                   options: tuple[str, ...] = ()) -> tuple[np.ndarray, dict]:
    out = tmp_path / f"blender_{kind}.json"
    proc = subprocess.run([BLENDER, "-b", "--factory-startup", "--python", str(BLENDER_SCRIPT), "--",
                           "--kind", kind, "--file", str(path), "--frames", str(frames), "--fps", str(fps),
                           "--out", str(out), *options], capture_output=True, text=True, timeout=300)
    if "No module named 'numpy'" in proc.stderr + proc.stdout:
        pytest.skip("Blender's Python lacks numpy, which its glTF importer needs (apt-get install python3-numpy; "
                    "scripts/install_system_tools.sh does it)")
    assert proc.returncode == 0 and out.exists(), proc.stdout[-2000:] + proc.stderr[-2000:]
    d = json.loads(out.read_text())
    H = np.array(d["heads"])
    return H[:, [d["bones"].index(j) for j in JOINTS]], d


def _in_blender_axes(X: np.ndarray) -> np.ndarray:
    """Blender's world (Z up) from a Y-up file, as both importers convert by default: (x, y, z) -> (x, -z, y)."""
    return np.stack([X[..., 0], -X[..., 2], X[..., 1]], axis=-1)


needs_blender = pytest.mark.skipif(BLENDER is None, reason="blender not installed (make test installs Debian's "
                                                           "blender: scripts/install_system_tools.sh)")


@needs_blender
@pytest.mark.parametrize("kind", ["bvh", "glb"])
def test_blender_imports_with_defaults_at_the_right_size_and_way_up(kind, tmp_path):
    truth, _ = _with_gaps(_truth(40))
    run = _run(tmp_path, truth)
    assert main(["export", str(run), "--format", kind]) == 0
    H, info = _blender_heads(kind, run / "export" / f"motion.{kind}", 40, truth.fps, tmp_path)
    # compare with what our own reader says the file holds (gaps filled), and
    # with motion.json where it is known
    expected = _bvh_positions(run / "export" / "motion.bvh") if kind == "bvh" else _glb_positions(
        run / "export" / "motion.glb")[0]
    assert _err(H, _in_blender_axes(expected)).max() < TOL_M
    ok = _exact(truth)
    assert _err(H, _in_blender_axes(truth.positions_world))[ok].max() < TOL_M
    # right way up and right size: Z up in metres; the subject stands (pelvis 0.76 m
    # above the floor), then crouches (0.39 m), the head always 0.3-0.8 m above the
    # pelvis, the ankles just above the floor
    pelvis_z, head_z = H[:, 0, 2], H[:, JOINTS.index("head"), 2]
    ankle_z = H[:, [JOINTS.index("l_ankle"), JOINTS.index("r_ankle")], 2].min()
    assert 0.7 < pelvis_z[0] < 0.8
    assert 0.3 < pelvis_z.min() and pelvis_z.max() < 1.1
    assert 0.3 < (head_z - pelvis_z).min() and (head_z - pelvis_z).max() < 0.8
    assert 0.0 < ankle_z < 0.2


@needs_blender
def test_blender_imports_a_centimetre_z_up_bvh_with_the_documented_settings(tmp_path):
    """--units cm --up z, imported with Scale 0.01, Forward Y, Up Z (docs/export.md), lands where the default does."""
    truth = _truth(30)
    run = _run(tmp_path, truth)
    assert main(["export", str(run), "--format", "bvh", "--units", "cm", "--up", "z"]) == 0
    H, _ = _blender_heads("bvh", run / "export" / "motion.bvh", 30, truth.fps, tmp_path,
                          ("--bvh-scale", "0.01", "--axis-forward", "Y", "--axis-up", "Z"))
    assert _err(H, _in_blender_axes(truth.positions_world)).max() < TOL_M


# --- bad input ---------------------------------------------------------------


def test_bad_input_exits_2_and_writes_nothing(tmp_path, capsys):
    truth = _truth(10)
    run = _run(tmp_path, truth)
    assert main(["export", str(run), "--format", "fbx"]) == 2
    assert "--format" in capsys.readouterr().err
    assert main(["export", str(run), "--motion", str(run / "nope.json")]) == 2
    assert "nope.json: file not found" in capsys.readouterr().err
    X = truth.positions_world.copy()
    X[:, 0] = np.nan
    write_motion(run / "motion.json", Motion(X, truth.fps))
    assert main(["export", str(run)]) == 2
    assert "pelvis is null in every frame" in capsys.readouterr().err
    doc = json.loads((run / "skeleton.json").read_text())
    doc["joints"] = [j for j in doc["joints"] if j["name"] != "head"]
    (run / "skeleton.json").write_text(json.dumps(doc))
    write_motion(run / "motion.json", truth)
    assert main(["export", str(run)]) == 2
    assert "expected the artraj15 tree" in capsys.readouterr().err
    assert not (run / "export").exists() or not any((run / "export").iterdir())


def test_export_reads_the_latest_motion_skeleton_and_cameras(tmp_path):
    """The reading order (docs/formats.md): the limb result when smoothing has not run, the root stage's
    skeleton_fitted.json and cameras_metric.json (its up_world) before skeleton.json and cameras.json."""
    truth = _truth(30)
    given = _run(tmp_path, truth, "given")
    assert main(["export", str(given), "--format", "bvh"]) == 0
    latest = _run(tmp_path, truth, "latest")
    (latest / "motion.json").replace(latest / "motion_limbs.json")
    (latest / "skeleton.json").replace(latest / "skeleton_fitted.json")
    (latest / "cameras.json").replace(latest / "cameras_metric.json")
    (latest / "skeleton.json").write_text("not read")
    (latest / "cameras.json").write_text("not read")
    assert main(["export", str(latest), "--format", "bvh"]) == 0
    assert (latest / "export" / "motion.bvh").read_bytes() == (given / "export" / "motion.bvh").read_bytes()
