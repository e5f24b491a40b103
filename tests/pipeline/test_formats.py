"""Run-folder files: round trips within the written precision, every validation error, atomic writes."""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from artraj.core.camera import CameraTrack, Intrinsics, look_at
from artraj.core.skeleton import JOINTS, PARENTS, TORSO, Skeleton, anthropometric_lengths
from artraj.core.tracks import Keypoints2D, Motion
from artraj.pipeline import formats as fm
from artraj.pipeline.atomic import atomic_path, write_bytes_atomic, write_text_atomic
from artraj.pipeline.errors import InputError

# Round-trip tolerances: half the written rounding step, plus float slack.
TOL_PX = 0.5e-3 + 1e-9
TOL_SCORE = 0.5e-4 + 1e-12
TOL_M = 0.5e-6 + 1e-12
TOL_TRANSFORM = 1e-10


# --- synthetic data -------------------------------------------------------


def random_keypoints(rng: np.random.Generator, n_frames: int, joints: tuple[str, ...] = JOINTS) -> Keypoints2D:
    points = rng.uniform([0, 0], [640, 480], (n_frames, len(joints), 2))
    scores = rng.uniform(0, 1, (n_frames, len(joints)))
    unseen = rng.uniform(size=(n_frames, len(joints))) < 0.2
    points[unseen] = np.nan
    scores[unseen] = np.nan
    return Keypoints2D(points, scores, (640, 480), 29.97, joints)


def random_cameras(rng: np.random.Generator, n_frames: int) -> CameraTrack:
    intr = Intrinsics(640, 480, np.array([[812.5, 0, 319.5], [0, 810.25, 239.5], [0, 0, 1]]),
                      np.array([-0.12, 0.03, 1e-4, -2e-4, 0.0]))
    T = np.stack([look_at(rng.normal(size=3) * 3 + [0, 1.5, 4], rng.normal(size=3) * 0.1, np.array([0, 1.0, 0]))
                  for _ in range(n_frames)])
    T[rng.uniform(size=n_frames) < 0.3] = np.nan
    K = np.broadcast_to(intr.K, (n_frames, 3, 3)).copy()
    K[::2, 0, 0] = K[::2, 1, 1] = rng.uniform(700, 900, K[::2].shape[0])
    return CameraTrack(intr, T, "unknown", K, np.array([0, 1.0, 0]))


def random_motion(rng: np.random.Generator, n_frames: int, joints: tuple[str, ...] = JOINTS) -> Motion:
    X = rng.normal(size=(n_frames, len(joints), 3)) * [0.5, 1.0, 0.5] + [0, 1, 3]
    X[rng.uniform(size=(n_frames, len(joints))) < 0.2] = np.nan
    sigma = rng.uniform(0.001, 0.05, (n_frames, len(joints)))
    sigma[rng.uniform(size=sigma.shape) < 0.2] = np.nan
    diagnostics = {"l_elbow": {"basis_size": np.int64(7), "gap": np.float64(1e-9), "reproj_px": np.array([0.5, np.nan])}}
    return Motion(X, 25.0, joints, "m", diagnostics, sigma)


def nan_close(a: np.ndarray, b: np.ndarray, atol: float) -> bool:
    """Same NaN pattern, finite entries within atol."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return a.shape == b.shape and np.array_equal(np.isnan(a), np.isnan(b)) and np.allclose(
        np.nan_to_num(a), np.nan_to_num(b), rtol=0, atol=atol)


def strict_json(text: str) -> Any:
    """Parse as the JSON standard does: NaN and Infinity are not JSON."""

    def reject(literal: str) -> None:
        raise AssertionError(f"non-standard literal {literal} in file")

    return json.loads(text, parse_constant=reject)


# --- round trips ----------------------------------------------------------


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2**32 - 1), n_frames=st.integers(0, 12),
       joints=st.lists(st.sampled_from(JOINTS), min_size=1, max_size=15, unique=True))
def test_keypoints2d_round_trip(tmp_path: Path, seed: int, n_frames: int, joints: list[str]) -> None:
    kp = random_keypoints(np.random.default_rng(seed), n_frames, tuple(joints))
    path = tmp_path / "keypoints2d.json"
    fm.write_keypoints2d(path, kp)
    back = fm.read_keypoints2d(path)
    assert back.joints == kp.joints and back.image_size == (640, 480) and back.fps == pytest.approx(29.97)
    assert nan_close(back.points_px, kp.points_px, TOL_PX)
    assert nan_close(back.scores, kp.scores, TOL_SCORE)
    strict_json(path.read_text())


def test_keypoints_partly_nan_point_is_written_as_unseen(tmp_path: Path) -> None:
    points = np.array([[[10.0, np.nan], [20.0, 30.0]]])
    kp = Keypoints2D(points, np.array([[0.5, 0.7]]), (64, 48), 30.0, ("pelvis", "neck"))
    fm.write_keypoints2d(tmp_path / "k.json", kp)
    back = fm.read_keypoints2d(tmp_path / "k.json")
    assert np.isnan(back.points_px[0, 0]).all() and np.isnan(back.scores[0, 0])
    assert back.points_px[0, 1].tolist() == [20.0, 30.0] and back.scores[0, 1] == 0.7


def test_keypoint_depths_round_trip_and_are_optional(tmp_path: Path) -> None:
    # the detector's depths (frames[i].depth) are written where given, null where a joint is unseen
    rng = np.random.default_rng(3)
    kp = random_keypoints(rng, 6)
    depth = np.where(kp.seen, rng.normal(scale=80.0, size=kp.scores.shape), np.nan)
    depth[2, 0] = np.nan  # seen but no depth
    with_depth = Keypoints2D(kp.points_px, kp.scores, kp.image_size, kp.fps, kp.joints, depth)
    fm.write_keypoints2d(tmp_path / "d.json", with_depth)
    back = fm.read_keypoints2d(tmp_path / "d.json")
    assert nan_close(back.depth_px, depth, 0.005)
    doc = json.loads((tmp_path / "d.json").read_text())
    unseen = int(np.flatnonzero(~kp.seen[1])[0]) if (~kp.seen[1]).any() else None
    if unseen is not None:
        assert doc["frames"][1]["depth"][unseen] is None
    fm.write_keypoints2d(tmp_path / "n.json", kp)
    assert "depth" not in (tmp_path / "n.json").read_text()
    assert fm.read_keypoints2d(tmp_path / "n.json").depth_px is None


def test_intrinsics_round_trip(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    K = np.array([[rng.uniform(300, 2000), 0.0, 319.5], [0, rng.uniform(300, 2000), 239.5], [0, 0, 1]])
    intr = Intrinsics(640, 480, K, rng.normal(scale=0.1, size=5))
    fm.write_intrinsics(tmp_path / "intrinsics.json", intr)
    back = fm.read_intrinsics(tmp_path / "intrinsics.json")
    assert (back.width, back.height) == (640, 480)
    np.testing.assert_allclose(back.K, intr.K, rtol=1e-11, atol=0)
    np.testing.assert_allclose(back.dist, intr.dist, rtol=1e-11, atol=0)


def test_intrinsics_dist_defaults_to_zero(tmp_path: Path) -> None:
    K = [[500.0, 0, 319.5], [0, 500.0, 239.5], [0, 0, 1]]
    doc = {"format": "artraj.intrinsics/1", "intrinsics": {"width": 640, "height": 480, "K": K}}
    (tmp_path / "i.json").write_text(json.dumps(doc))
    assert fm.read_intrinsics(tmp_path / "i.json").dist.tolist() == [0.0] * 5


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_cameras_round_trip(tmp_path: Path, seed: int) -> None:
    cams = random_cameras(np.random.default_rng(seed), 9)
    path = tmp_path / "cameras.json"
    fm.write_cameras(path, cams)
    back = fm.read_cameras(path)
    assert back.units == "unknown" and back.n_frames == 9
    assert nan_close(back.T_cam_world, cams.T_cam_world, TOL_TRANSFORM)
    assert np.array_equal(back.valid, cams.valid)
    np.testing.assert_allclose(back.K(), cams.K(), rtol=1e-11)
    np.testing.assert_allclose(back.intrinsics.dist, cams.intrinsics.dist, rtol=1e-11)
    np.testing.assert_allclose(back.up_world, [0, 1, 0])
    doc = strict_json(path.read_text())
    # Only the frames whose K differs from the shared one carry a "K".
    assert [("K" in f) for f in doc["frames"]] == [i % 2 == 0 for i in range(9)]
    assert all(f["T_cam_world"] is None for f, ok in zip(doc["frames"], cams.valid) if not ok)


def test_cameras_without_own_K_or_up(tmp_path: Path) -> None:
    cams = CameraTrack(Intrinsics.from_fov(64, 48), np.eye(4)[None].repeat(2, axis=0))
    fm.write_cameras(tmp_path / "c.json", cams)
    back = fm.read_cameras(tmp_path / "c.json")
    assert back.K_per_frame is None and back.up_world is None and back.units == "m"
    assert np.array_equal(back.T_cam_world, cams.T_cam_world)


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(order=st.permutations(JOINTS), seed=st.integers(0, 2**32 - 1))
def test_skeleton_any_file_order_reads_parents_first(tmp_path: Path, order: list[str], seed: int) -> None:
    rng = np.random.default_rng(seed)
    lengths = dict(zip(JOINTS, anthropometric_lengths(rng.uniform(1.4, 2.0))))
    entries = []
    for j in order:
        entry: dict[str, Any] = {"name": j, "parent": PARENTS[j]}
        if j != "pelvis" and rng.uniform() < 0.7:
            entry["length_m"] = lengths[j]
        entries.append(entry)
    path = tmp_path / "skeleton.json"
    path.write_text(json.dumps({"format": "artraj.skeleton/1", "root": "pelvis", "joints": entries}))
    skel = fm.read_skeleton(path)
    assert skel.joints == JOINTS  # canonical order whatever the file order
    assert skel.parents == tuple(PARENTS[j] for j in JOINTS)
    given_lengths = {e["name"]: e.get("length_m", np.nan) for e in entries}
    assert nan_close(skel.lengths_m, np.array([given_lengths[j] for j in JOINTS]), 1e-15)
    fm.write_skeleton(path, skel)
    again = fm.read_skeleton(path)
    assert again.joints == skel.joints and nan_close(again.lengths_m, skel.lengths_m, TOL_M)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2**32 - 1), n_frames=st.integers(0, 10),
       joints=st.lists(st.sampled_from(JOINTS), min_size=1, max_size=15, unique=True))
def test_motion_round_trip(tmp_path: Path, seed: int, n_frames: int, joints: list[str]) -> None:
    motion = random_motion(np.random.default_rng(seed), n_frames, tuple(joints))
    path = tmp_path / "motion.json"
    fm.write_motion(path, motion)
    back = fm.read_motion(path)
    assert back.joints == tuple(joints) and back.fps == 25.0 and back.units == "m"
    assert nan_close(back.positions_world, motion.positions_world, TOL_M)
    if n_frames == 0:
        assert back.sigma_m is None  # no frame to carry it
    else:
        assert back.sigma_m is not None and nan_close(back.sigma_m, motion.sigma_m, TOL_M)
    assert back.diagnostics == {"l_elbow": {"basis_size": 7, "gap": 1e-9, "reproj_px": [0.5, None]}}


def test_root_json_subset_in_any_order_without_sigma(tmp_path: Path) -> None:
    joints = tuple(reversed(TORSO))
    motion = random_motion(np.random.default_rng(5), 4, joints)
    motion = Motion(motion.positions_world, 30.0, joints, "unknown")
    fm.write_root(tmp_path / "root.json", motion)
    back = fm.read_root(tmp_path / "root.json")
    assert back.joints == joints and back.sigma_m is None and back.diagnostics == {} and back.units == "unknown"
    assert nan_close(back.positions_world, motion.positions_world, TOL_M)
    assert "sigma_m" not in (tmp_path / "root.json").read_text()


def test_written_files_have_one_frame_per_line_and_rounded_numbers(tmp_path: Path) -> None:
    motion = Motion(np.full((3, 1, 3), 1 / 3), 30.0, ("pelvis",))
    fm.write_motion(tmp_path / "m.json", motion)
    lines = (tmp_path / "m.json").read_text().splitlines()
    frame_lines = [line for line in lines if '"index"' in line]
    assert len(frame_lines) == 3
    assert all("[0.333333, 0.333333, 0.333333]" in line for line in frame_lines)
    assert lines[1].strip() == '"format": "artraj.motion/1",'


def test_readers_accept_unknown_extra_keys(tmp_path: Path) -> None:
    fm.write_motion(tmp_path / "m.json", Motion(np.zeros((2, 1, 3)), 30.0, ("pelvis",)))
    doc = json.loads((tmp_path / "m.json").read_text())
    doc["producer"] = {"name": "someone else's tool"}
    doc["frames"][1]["confidence"] = 0.5
    (tmp_path / "m.json").write_text(json.dumps(doc))
    assert fm.read_motion(tmp_path / "m.json").n_frames == 2


# --- validation: each message names the file, the field and the frame ----

Mutate = Callable[[dict[str, Any]], None]


def valid_doc(tmp_path: Path, kind: str) -> dict[str, Any]:
    """A valid document of one kind, as written by this module."""
    path = tmp_path / f"valid_{kind}.json"
    rng = np.random.default_rng(0)
    if kind == "keypoints2d":
        fm.write_keypoints2d(path, random_keypoints(rng, 5))
    elif kind == "cameras":
        fm.write_cameras(path, random_cameras(np.random.default_rng(1), 5))
    elif kind == "skeleton":
        fm.write_skeleton(path, Skeleton().filled())
    elif kind == "intrinsics":
        fm.write_intrinsics(path, Intrinsics.from_fov(640, 480))
    else:
        fm.write_motion(path, random_motion(rng, 5))
    return json.loads(path.read_text())


READERS: dict[str, Callable[[Path], object]] = {
    "keypoints2d": fm.read_keypoints2d, "cameras": fm.read_cameras, "skeleton": fm.read_skeleton,
    "intrinsics": fm.read_intrinsics, "motion": fm.read_motion,
}


def set_in(path: tuple[Any, ...], value: Any) -> Mutate:
    def mutate(doc: dict[str, Any]) -> None:
        target = doc
        for key in path[:-1]:
            target = target[key]
        target[path[-1]] = value
    return mutate


def first_seen(doc: dict[str, Any], frame: int) -> int:
    return next(j for j, p in enumerate(doc["frames"][frame]["points"]) if p is not None)


CASES: list[tuple[str, str, Mutate, tuple[str, ...]]] = [
    ("absent format", "motion", lambda d: d.pop("format"), ("format", "missing", "artraj.motion/1")),
    ("format version", "cameras", set_in(("format",), "artraj.cameras/2"), ("format", "artraj.cameras/2", "artraj.cameras/1")),
    ("other kind", "cameras", set_in(("format",), "artraj.motion/1"), ("format", "right file")),
    ("entries per frame", "keypoints2d", lambda d: d["frames"][3]["points"].pop(), ("frames[3].points", "14 entries", "15")),
    ("motion entries", "motion", lambda d: d["frames"][2]["positions_world"].append(None), ("frames[2].positions_world", "16 entries")),
    ("frame numbering", "motion", set_in(("frames", 2, "index"), 3), ("frames[2].index", "3", "expected 2")),
    ("dropped frame", "cameras", lambda d: d["frames"].pop(1), ("frames[1].index", "expected 1")),
    ("unknown joint", "motion", set_in(("joints", 4), "l_toe"), ("joints[4]", "unknown joint 'l_toe'")),
    ("duplicate joint", "keypoints2d", set_in(("joints", 1), "pelvis"), ("joints[1]", "twice")),
    ("non-rigid", "cameras", lambda d: d["frames"][4]["T_cam_world"][0].__setitem__(0, 1.5),
     ("frames[4].T_cam_world", "not orthonormal", "rigid")),
    ("reflection", "cameras", lambda d: d["frames"].__setitem__(4, {"index": 4, "T_cam_world": np.diag([1.0, 1, -1, 1]).tolist()}),
     ("frames[4].T_cam_world", "reflection")),
    ("T shape", "cameras", lambda d: d["frames"][4].__setitem__("T_cam_world", np.eye(3).tolist()),
     ("frames[4].T_cam_world", "4x4")),
    ("score", "keypoints2d", lambda d: d["frames"][2]["points"][first_seen(d, 2)].__setitem__(2, 1.5),
     ("frames[2].points[", "][2] (", "score 1.5", "[0, 1]")),
    ("point shape", "keypoints2d", lambda d: d["frames"][1]["points"].__setitem__(0, [1.0, 2.0]),
     ("frames[1].points[0] (pelvis)", "2 entries", "[x_px, y_px, score]")),
    ("point type", "keypoints2d", lambda d: d["frames"][1]["points"].__setitem__(0, [1.0, "2", 0.5]),
     ("frames[1].points[0][1] (pelvis)", "a string", "expected a number")),
    ("K shape", "cameras", set_in(("intrinsics", "K"), [[800, 0, 320], [0, 800, 240]]), ("intrinsics.K", "3x3")),
    ("frame K", "cameras", lambda d: d["frames"][3].__setitem__("K", [[1, 0], [0, 1]]), ("frames[3].K", "3x3")),
    ("dist", "intrinsics", set_in(("intrinsics", "dist"), [0, 0, 0, 0]), ("intrinsics.dist", "4 entries", "5")),
    ("units", "cameras", set_in(("units",), "mm"), ("units", "'mm'", "'m'", "'unknown'")),
    ("fps", "motion", set_in(("fps",), 0), ("fps", "positive")),
    ("fps type", "keypoints2d", set_in(("fps",), "30"), ("fps", "expected a number")),
    ("image size", "keypoints2d", set_in(("image_size",), [640.5, 480]), ("image_size[0]", "positive integer")),
    ("missing field", "keypoints2d", lambda d: d["frames"][4].pop("points"), ("frames[4].points", "missing")),
    ("up_world", "cameras", set_in(("up_world",), [0, 2, 0]), ("up_world", "unit vector")),
    ("sigma", "motion", set_in(("frames", 3, "sigma_m", 0), -0.1), ("frames[3].sigma_m[0] (pelvis)", ">= 0")),
    ("sigma entries", "motion", set_in(("frames", 1, "sigma_m"), [0.1]), ("frames[1].sigma_m", "1 entries", "15")),
    ("diagnostics", "motion", set_in(("diagnostics",), [1, 2]), ("diagnostics", "expected an object")),
    ("missing parent", "skeleton", set_in(("joints", 11, "parent"), "l_thigh"), ("joints[11].parent (l_knee)", "'l_thigh'")),
    ("parent type", "skeleton", set_in(("joints", 11, "parent"), ["l_hip"]), ("joints[11].parent (l_knee)", "['l_hip']")),
    ("root name", "skeleton", set_in(("root",), "neck"), ("root", "'neck'", "'pelvis'")),
    ("two roots", "skeleton", set_in(("joints", 3, "parent"), None), ("joints", "exactly one")),
    ("cycle", "skeleton", set_in(("joints", 1, "parent"), "l_knee"), ("joints", "cycle", "l_hip")),
    ("root length", "skeleton", set_in(("joints", 0, "length_m"), 0.3), ("joints[0].length_m (pelvis)", "null")),
    ("bone length", "skeleton", set_in(("joints", 7, "length_m"), -0.3), ("joints[7].length_m (l_elbow)", "positive")),
    # plausible ranges (artraj/pipeline/ranges.py): values that parse but no camera or person produces
    ("keypoint far outside", "keypoints2d", lambda d: d["frames"][2]["points"][first_seen(d, 2)].__setitem__(0, -5000.0),
     ("frames[2].points[", "][0] (", "x = -5000 px", "-640 to 1280 px")),
    ("keypoint at 1e300", "keypoints2d", lambda d: d["frames"][1]["points"][first_seen(d, 1)].__setitem__(1, 1e300),
     ("frames[1].points[", "][1] (", "y = 1e+300 px")),
    ("depth type", "keypoints2d", lambda d: d["frames"][2].__setitem__("depth", ["near"] + [None] * 14),
     ("frames[2].depth[0] (pelvis)", "expected a number")),
    ("depth entries", "keypoints2d", lambda d: d["frames"][2].__setitem__("depth", [0.0] * 3),
     ("frames[2].depth", "3 entries", "15")),
    ("depth 1e9", "keypoints2d", lambda d: d["frames"][4].__setitem__("depth", [None] * 7 + [1e9] + [None] * 7),
     ("frames[4].depth[7] (l_elbow)", "1e+09 px")),
    ("tiny image", "keypoints2d", set_in(("image_size",), [4, 3]), ("image_size[0]", "4 px", "16 px to 65536 px")),
    ("fps 1e12", "keypoints2d", set_in(("fps",), 1e12), ("fps", "1e+12 fps", "0.1 fps to 10000 fps")),
    ("focal 1e12", "intrinsics", set_in(("intrinsics", "K", 0, 0), 1e12), ("intrinsics.K", "fx = 1e+12 px", "64000 px")),
    ("principal point", "intrinsics", set_in(("intrinsics", "K", 1, 2), 1e5), ("intrinsics.K", "cy = 100000 px")),
    ("distortion", "intrinsics", set_in(("intrinsics", "dist", 0), 1e9), ("intrinsics.dist[0]", "1e+09", "-100 to 100")),
    ("frame focal", "cameras", lambda d: d["frames"][3].__setitem__("K", [[1e-3, 0, 320], [0, 1e-3, 240], [0, 0, 1]]),
     ("frames[3].K", "fx = 0.001 px", "32 to 64000 px")),
    ("translation 1e300", "cameras", lambda d: d["frames"][2]["T_cam_world"][1].__setitem__(3, 1e300),
     ("frames[2].T_cam_world[1][3]", "1e+300", "-100000 to 100000")),
    ("position 1e300", "motion", set_in(("frames", 3, "positions_world", 0), [0.0, 1e300, 0.0]),
     ("frames[3].positions_world[0][1] (pelvis)", "1e+300 m", "-100000 m to 100000 m")),
    ("sigma 1e300", "motion", set_in(("frames", 3, "sigma_m", 0), 1e300), ("frames[3].sigma_m[0] (pelvis)", "at most 1000 m")),
    ("bone 1e-300", "skeleton", set_in(("joints", 7, "length_m"), 1e-300), ("joints[7].length_m (l_elbow)", "1e-300 m", "0.02 m to 1.5 m")),
    ("bone 1e300", "skeleton", set_in(("joints", 9, "length_m"), 1e300), ("joints[9].length_m (l_wrist)", "1e+300 m", "0.02 m to 1.5 m")),
    ("skeleton joint", "skeleton", set_in(("joints", 7, "name"), "l_elbw"), ("joints[7].name", "unknown joint")),
    ("skeleton duplicate", "skeleton", set_in(("joints", 8, "name"), "l_elbow"), ("joints[8].name", "twice")),
]


@pytest.mark.parametrize("kind, mutate, parts", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_invalid_documents_are_rejected_naming_file_field_and_frame(
    tmp_path: Path, kind: str, mutate: Mutate, parts: tuple[str, ...]
) -> None:
    doc = valid_doc(tmp_path, kind)
    mutate(doc)
    path = tmp_path / "sub dir" / f"{kind}.json"
    path.parent.mkdir()
    path.write_text(json.dumps(doc))
    with pytest.raises(InputError) as err:
        READERS[kind](path)
    message = str(err.value)
    assert message.startswith(f"{path}: "), message
    for part in parts:
        assert part in message, f"{part!r} not in {message!r}"


@pytest.mark.parametrize("literal, shown", [("NaN", "NaN"), ("Infinity", "Infinity"), ("-Infinity", "-Infinity"),
                                            ("1e999", "1e999"), ("1" + "0" * 400, "100000")])
def test_non_finite_numbers_are_rejected_with_their_field(tmp_path: Path, literal: str, shown: str) -> None:
    doc = valid_doc(tmp_path, "motion")
    doc["frames"][3]["positions_world"][2] = [0.0, 12345.5, 1.0]
    text = json.dumps(doc).replace("12345.5", literal)
    path = tmp_path / "motion.json"
    path.write_text(text)
    with pytest.raises(InputError) as err:
        fm.read_motion(path)
    message = str(err.value)
    assert message.startswith(f"{path}: frames[3].positions_world[2][1]: non-finite number {shown}"), message


@pytest.mark.parametrize("content, parts", [
    (None, ("file not found",)),
    ('{"format": "artraj.motion/1", ', ("not JSON", "line 1")),
    (b"\xff\xfe{}", ("not JSON", "UTF-8")),
    ("[1, 2]", ("top level is a list", "object")),
])
def test_unreadable_files(tmp_path: Path, content: str | bytes | None, parts: tuple[str, ...]) -> None:
    path = tmp_path / "motion.json"
    if isinstance(content, bytes):
        path.write_bytes(content)
    elif content is not None:
        path.write_text(content)
    with pytest.raises(InputError) as err:
        fm.read_motion(path)
    assert str(err.value).startswith(f"{path}: ")
    assert all(p in str(err.value) for p in parts), str(err.value)


def test_writers_validate_and_leave_the_old_file(tmp_path: Path) -> None:
    path = tmp_path / "cameras.json"
    good = random_cameras(np.random.default_rng(0), 4)
    fm.write_cameras(path, good)
    before = path.read_bytes()
    T = good.T_cam_world.copy()
    T[2] = np.diag([2.0, 1, 1, 1])
    with pytest.raises(InputError, match=r"cameras\.json: frames\[2\]\.T_cam_world: rotation part not orthonormal"):
        fm.write_cameras(path, CameraTrack(good.intrinsics, T))
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cameras.json"]


def test_writer_rejects_partial_pose(tmp_path: Path) -> None:
    T = np.eye(4)[None].repeat(2, axis=0)
    T[1, 0, 3] = np.nan
    with pytest.raises(InputError, match=r"frames\[1\]\.T_cam_world: partly NaN"):
        fm.write_cameras(tmp_path / "c.json", CameraTrack(Intrinsics.from_fov(64, 48), T))
    assert not (tmp_path / "c.json").exists()


def test_writer_rejects_infinity_and_bad_scores(tmp_path: Path) -> None:
    X = np.zeros((3, 2, 3))
    X[1, 1, 2] = np.inf
    with pytest.raises(InputError, match=r"frames\[1\]\.positions_world\[1\]\[2\]: non-finite number inf"):
        fm.write_motion(tmp_path / "m.json", Motion(X, 30.0, ("pelvis", "neck")))
    kp = Keypoints2D(np.ones((2, 1, 2)), np.array([[0.5], [1.2]]), (64, 48), 30.0, ("head",))
    with pytest.raises(InputError, match=r"frames\[1\]\.points\[0\]\[2\] \(head\): score 1\.2"):
        fm.write_keypoints2d(tmp_path / "k.json", kp)
    kp = Keypoints2D(np.ones((2, 1, 2)), np.array([[0.5], [np.nan]]), (64, 48), 30.0, ("head",))
    with pytest.raises(InputError, match=r"frames\[1\]\.points\[0\] \(head\): score is NaN"):
        fm.write_keypoints2d(tmp_path / "k.json", kp)
    assert list(tmp_path.iterdir()) == []


def test_writer_rejects_unknown_joint_and_unserialisable_diagnostics(tmp_path: Path) -> None:
    with pytest.raises(InputError, match=r"m\.json: joints\[0\]: unknown joint 'toe'"):
        fm.write_motion(tmp_path / "m.json", Motion(np.zeros((1, 1, 3)), 30.0, ("toe",)))
    with pytest.raises(InputError, match=r"diagnostics\.solver: object value .* not JSON-serialisable"):
        fm.write_motion(tmp_path / "m.json", Motion(np.zeros((1, 1, 3)), 30.0, ("head",), diagnostics={"solver": object()}))


def test_check_same_frames() -> None:
    fm.check_same_frames("keypoints2d.json", 10, "cameras.json", 10)
    with pytest.raises(InputError, match=r"keypoints2d\.json has 10 frames but cameras\.json has 9"):
        fm.check_same_frames("keypoints2d.json", 10, "cameras.json", 9)


def test_format_ids_and_run_folder(tmp_path: Path) -> None:
    assert fm.FORMAT_IDS == {"keypoints2d": "artraj.keypoints2d/1", "intrinsics": "artraj.intrinsics/1",
                             "cameras": "artraj.cameras/1", "skeleton": "artraj.skeleton/1", "motion": "artraj.motion/1"}
    run = fm.RunFolder(str(tmp_path))
    assert run.root == tmp_path and run.frames_dir == tmp_path / "frames"
    assert run.cameras == tmp_path / "cameras.json" and run.root_json == tmp_path / "root.json"
    assert run.truth_motion == tmp_path / "truth" / "motion.json" and run.export_dir == tmp_path / "export"
    with pytest.raises(AttributeError):
        run.motion = tmp_path  # type: ignore[misc]


# --- atomic writes --------------------------------------------------------


def test_write_text_atomic_creates_parents_and_replaces(tmp_path: Path) -> None:
    path = tmp_path / "a" / "b" / "notes.txt"
    assert write_text_atomic(path, "one\r\n") == path
    write_text_atomic(path, "two\n")
    assert path.read_bytes() == b"two\n"
    write_bytes_atomic(path, b"\x00\x01")
    assert path.read_bytes() == b"\x00\x01"
    assert [p.name for p in path.parent.iterdir()] == ["notes.txt"]


def test_atomic_path_failure_keeps_target_and_removes_temp(tmp_path: Path) -> None:
    path = tmp_path / "motion.glb"
    path.write_bytes(b"old")
    with pytest.raises(RuntimeError, match="encoder crashed"):
        with atomic_path(path) as tmp:
            assert tmp.parent == tmp_path and tmp.name.startswith(".motion.") and tmp.suffix == ".glb"
            tmp.write_bytes(b"half a fi")
            raise RuntimeError("encoder crashed")
    assert path.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["motion.glb"]


def test_atomic_path_keeps_suffix_for_writers_that_need_it(tmp_path: Path) -> None:
    path = tmp_path / "export" / "basis.npz"
    with atomic_path(path) as tmp:
        np.savez(tmp, x=np.arange(4))  # savez appends ".npz" unless the name ends with it
    with np.load(path) as data:
        assert data["x"].tolist() == [0, 1, 2, 3]
    assert [p.name for p in path.parent.iterdir()] == ["basis.npz"]


def test_atomic_temp_names_differ_and_block_without_file_fails(tmp_path: Path) -> None:
    names = set()
    for _ in range(50):
        with pytest.raises(FileNotFoundError):
            with atomic_path(tmp_path / "x.json") as tmp:
                assert str(os.getpid()) in tmp.name
                names.add(tmp.name)
    assert len(names) == 50
    assert list(tmp_path.iterdir()) == []


def test_run_folder_reading_order(tmp_path):
    """One order for every reader (docs/formats.md): the latest stage's file first."""
    run = fm.RunFolder(tmp_path)
    assert (run.latest_cameras(), run.latest_skeleton(), run.latest_motion()) == (
        run.cameras, run.skeleton, run.motion_limbs)
    for p in (run.cameras, run.skeleton, run.motion_limbs):
        p.write_text("{}")
    assert (run.latest_cameras(), run.latest_skeleton(), run.latest_motion()) == (
        run.cameras, run.skeleton, run.motion_limbs)
    assert run.limb_result() == run.motion_limbs and run.given_cameras() == run.cameras
    for p in (run.cameras_metric, run.skeleton_fitted, run.motion):
        p.write_text("{}")
    assert (run.latest_cameras(), run.latest_skeleton(), run.latest_motion()) == (
        run.cameras_metric, run.skeleton_fitted, run.motion)
    assert run.limb_result() == run.motion_limbs
    run.motion_limbs.unlink()  # an old folder: the old limb stage wrote motion.json alone
    assert run.limb_result() == run.motion


def test_old_root_record_is_read_leniently(tmp_path):
    run = fm.RunFolder(tmp_path)
    assert run.old_root_record() == {}
    run.root_json.write_text("not json")
    assert run.old_root_record() == {}
    run.cameras.write_text("metric")
    run.cameras_sfm.write_text("sfm")
    run.root_json.write_text(json.dumps({"diagnostics": {"cameras_written_sha256": fm.sha256_of(run.cameras),
                                                         "scale": {}}}))
    assert run.old_root_record() == {"cameras_written_sha256": fm.sha256_of(run.cameras)}
    assert run.given_cameras() == run.cameras_sfm  # cameras.json is the old root stage's rewrite
    run.cameras.write_text("the camera stage ran again")
    assert run.given_cameras() == run.cameras
