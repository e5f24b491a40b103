"""Keypoint importers: each format's published layout round-trips to artraj15, one person is followed.

The writers here follow each format's own documentation and keep their own
keypoint tables (not ``artraj.pipeline.keypoints.layouts``), so a wrong index in the
importer's tables shows up as a wrong joint. The fixtures in
``tests/data/keypoints/`` were written by these writers from :func:`known`
(``python -m tests.pipeline.test_keypoints`` rewrites them).
"""

from __future__ import annotations

import csv
import json
import logging
from pathlib import Path

import numpy as np
import pytest

from artraj.core.skeleton import JOINTS
from artraj.core.tracks import Keypoints2D
from artraj.pipeline.cli import main
from artraj.pipeline.errors import InputError
from artraj.pipeline.formats import read_keypoints2d, write_keypoints2d
from artraj.pipeline.keypoints import detect_format, import_keypoints
from tests.paths import SAMPLES, TEST_DATA

FIXTURES = TEST_DATA / "keypoints"
SAMPLE = SAMPLES / "walk_orbit90_synth" / "keypoints2d.json"
SIZE = (640, 480)
THRESHOLD = 0.3
J = {name: i for i, name in enumerate(JOINTS)}

# --- the published layouts, as each format's documentation lists them ------------

# OpenPose doc/02_output.md, "Pose Output Format (BODY_25)".
BODY_25 = ["Nose", "Neck", "RShoulder", "RElbow", "RWrist", "LShoulder", "LElbow", "LWrist", "MidHip", "RHip",
           "RKnee", "RAnkle", "LHip", "LKnee", "LAnkle", "REye", "LEye", "REar", "LEar", "LBigToe", "LSmallToe",
           "LHeel", "RBigToe", "RSmallToe", "RHeel"]
# OpenPose doc/02_output.md, "Pose Output Format (COCO)".
COCO_18 = ["Nose", "Neck", "RShoulder", "RElbow", "RWrist", "LShoulder", "LElbow", "LWrist", "RHip", "RKnee",
           "RAnkle", "LHip", "LKnee", "LAnkle", "REye", "LEye", "REar", "LEar"]
# COCO person_keypoints categories[0].keypoints.
COCO_17 = ["nose", "left_eye", "right_eye", "left_ear", "right_ear", "left_shoulder", "right_shoulder",
           "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_hip", "right_hip", "left_knee",
           "right_knee", "left_ankle", "right_ankle"]
# MediaPipe PoseLandmark 0..32.
MEDIAPIPE_33 = ["nose", "left_eye_inner", "left_eye", "left_eye_outer", "right_eye_inner", "right_eye",
                "right_eye_outer", "left_ear", "right_ear", "mouth_left", "mouth_right", "left_shoulder",
                "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_pinky",
                "right_pinky", "left_index", "right_index", "left_thumb", "right_thumb", "left_hip", "right_hip",
                "left_knee", "right_knee", "left_ankle", "right_ankle", "left_heel", "right_heel",
                "left_foot_index", "right_foot_index"]

OPENPOSE_TO_ARTRAJ = {"Nose": "head", "Neck": "neck", "MidHip": "pelvis"} | {
    f"{s.upper()}{part.capitalize()}": f"{s}_{part}"
    for s in "lr" for part in ("shoulder", "elbow", "wrist", "hip", "knee", "ankle")}
SNAKE_TO_ARTRAJ = {"nose": "head"} | {
    f"{side}_{part}": f"{side[0]}_{part}"
    for side in ("left", "right") for part in ("shoulder", "elbow", "wrist", "hip", "knee", "ankle")}

# A standing person, 640x480 image, y down: joint offsets from the pelvis in pixels.
TEMPLATE = {"pelvis": (0, 0), "l_hip": (12, 0), "r_hip": (-12, 0), "neck": (0, -70), "l_shoulder": (22, -70),
            "r_shoulder": (-22, -70), "head": (0, -100), "l_elbow": (30, -40), "r_elbow": (-30, -40),
            "l_wrist": (34, -10), "r_wrist": (-34, -10), "l_knee": (14, 50), "r_knee": (-14, 50),
            "l_ankle": (15, 100), "r_ankle": (-15, 100)}


def with_midpoints(points: np.ndarray, scores: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pelvis and neck as artraj15 defines them: midpoints of hips and shoulders, the lower score."""
    p, s = points.copy(), scores.copy()
    for mid, (a, b) in (("pelvis", ("l_hip", "r_hip")), ("neck", ("l_shoulder", "r_shoulder"))):
        p[:, J[mid]] = (p[:, J[a]] + p[:, J[b]]) / 2
        s[:, J[mid]] = np.fmin(s[:, J[a]], s[:, J[b]])
        s[np.isnan(p[:, J[mid], 0]), J[mid]] = np.nan
    return p, s


def known() -> Keypoints2D:
    """Six frames of one walking person; frame 3 has nobody, two joints unseen, one below threshold."""
    rng = np.random.default_rng(7)
    F = 6
    offsets = np.array([TEMPLATE[j] for j in JOINTS], dtype=float)
    pelvis = np.stack([200 + 14.5 * np.arange(F), 260 + 3 * np.sin(np.arange(F))], axis=1)
    points = pelvis[:, None, :] + offsets[None] + rng.normal(0, 1.5, (F, len(JOINTS), 2))
    points = np.round(points, 3)
    scores = np.round(rng.uniform(0.5, 1.0, (F, len(JOINTS))), 4)
    points[3], scores[3] = np.nan, np.nan  # nobody in frame 3
    points[1, J["l_wrist"]], scores[1, J["l_wrist"]] = np.nan, np.nan
    points[5, J["r_ankle"]], scores[5, J["r_ankle"]] = np.nan, np.nan
    scores[4, J["r_knee"]] = 0.2  # detected, but below the threshold: imported as null
    p, s = with_midpoints(points, scores)
    return Keypoints2D(p, s, SIZE, 30.0)


def expected(kp: Keypoints2D, threshold: float = THRESHOLD) -> tuple[np.ndarray, np.ndarray]:
    """What an importer should return for ``kp``: below-threshold points null, midpoints recomputed."""
    p, s = kp.points_px.copy(), kp.scores.copy()
    low = ~(s >= threshold)
    p[low], s[low] = np.nan, np.nan
    return with_midpoints(p, s)


def assert_matches(kp: Keypoints2D, want: tuple[np.ndarray, np.ndarray], tol_px: float = 2e-3) -> None:
    p, s = want
    assert kp.joints == JOINTS
    np.testing.assert_array_equal(np.isnan(kp.points_px[..., 0]), np.isnan(p[..., 0]))
    np.testing.assert_allclose(kp.points_px, p, atol=tol_px, equal_nan=True)
    np.testing.assert_allclose(kp.scores, s, atol=2e-4, equal_nan=True)


# --- test-side writers, one per published layout ---------------------------------


def _source_point(kp: Keypoints2D, f: int, artraj: str | None) -> tuple[float, float, float] | None:
    if artraj is None or not np.isfinite(kp.points_px[f, J[artraj]]).all():
        return None
    x, y = kp.points_px[f, J[artraj]]
    return float(x), float(y), float(kp.scores[f, J[artraj]])


def _extra_point(kp: Keypoints2D, f: int, name: str) -> tuple[float, float, float] | None:
    """Eyes, ears, toes, fingers: near the head or the ankle/wrist of the same side, as a detector would."""
    n = name.lower()
    side = "l" if ("left" in n or n.startswith("l")) else "r"
    near = "head" if any(k in n for k in ("eye", "ear", "mouth")) else \
        f"{side}_wrist" if any(k in n for k in ("pinky", "index", "thumb")) and "foot" not in n else f"{side}_ankle"
    pt = _source_point(kp, f, near)
    return None if pt is None else (pt[0] + 3.0, pt[1] - 2.0, 0.5)


def _people_flat(kp: Keypoints2D, f: int, layout: list[str], to_artraj: dict[str, str]) -> list[float]:
    flat: list[float] = []
    for name in layout:
        pt = _source_point(kp, f, to_artraj[name]) if name in to_artraj else _extra_point(kp, f, name)
        flat += [round(pt[0], 3), round(pt[1], 3), round(pt[2], 4)] if pt else [0, 0, 0]
    return flat


def _frame_has_person(kp: Keypoints2D, f: int) -> bool:
    return bool(kp.seen[f].any())


def write_openpose(kp: Keypoints2D, folder: Path, layout: list[str], others: dict[int, list] | None = None,
                   skip_empty: bool = True) -> None:
    """OpenPose --write_json: <video>_<12 digits>_keypoints.json, 'people' with pose_keypoints_2d."""
    folder.mkdir(parents=True, exist_ok=True)
    for f in range(kp.n_frames):
        people = []
        if _frame_has_person(kp, f):
            people.append(_people_flat(kp, f, layout, OPENPOSE_TO_ARTRAJ))
        people += (others or {}).get(f, [])
        if not people and skip_empty:
            continue  # no file: a frame with no keypoints
        doc = {"version": 1.3, "people": [
            {"person_id": [-1], "pose_keypoints_2d": flat, "face_keypoints_2d": [], "hand_left_keypoints_2d": [],
             "hand_right_keypoints_2d": [], "pose_keypoints_3d": [], "face_keypoints_3d": [],
             "hand_left_keypoints_3d": [], "hand_right_keypoints_3d": []} for flat in people]}
        (folder / f"clip_{f:012d}_keypoints.json").write_text(json.dumps(doc))


def write_coco(kp: Keypoints2D, path: Path, first_id: int = 100, bystander: bool = True) -> None:
    """COCO keypoint results: one entry per person per image, several per image."""
    results = []
    for f in range(kp.n_frames):
        if not _frame_has_person(kp, f):
            continue
        flat = _people_flat(kp, f, COCO_17, SNAKE_TO_ARTRAJ)
        results.append({"image_id": first_id + f, "category_id": 1, "keypoints": flat, "score": 0.9})
        if bystander:  # a smaller person far to the right, listed first: not the one followed
            small = [round(v * 0.5 + (300 if i % 3 == 0 else 0), 3) if i % 3 < 2 else v for i, v in enumerate(flat)]
            small = [v if flat[i - i % 3 + 2] else 0 for i, v in enumerate(small)]
            results.insert(len(results) - 1, {"image_id": first_id + f, "category_id": 1, "keypoints": small,
                                              "score": 0.95})
    path.write_text(json.dumps(results))


def write_mediapipe(kp: Keypoints2D, path: Path) -> None:
    """A JSON list per frame of the 33 landmarks {x, y, z, visibility} (normalised), null for nobody."""
    W, H = kp.image_size
    frames = []
    for f in range(kp.n_frames):
        if not _frame_has_person(kp, f):
            frames.append(None)
            continue
        landmarks = []
        for name in MEDIAPIPE_33:
            pt = _source_point(kp, f, SNAKE_TO_ARTRAJ.get(name)) if name in SNAKE_TO_ARTRAJ else \
                _extra_point(kp, f, name)
            # MediaPipe reports every landmark; an unseen one has a low visibility.
            x, y, v = pt if pt else (W / 2, H / 2, 0.01)
            landmarks.append({"x": round((x + 0.5) / W, 9), "y": round((y + 0.5) / H, 9), "z": -0.1,
                              "visibility": round(v, 4), "presence": 0.99})
        frames.append(landmarks)
    # one landmark per line, as a person would read it
    text = ",\n".join("null" if lms is None else
                       "[\n" + ",\n".join("  " + json.dumps(lm) for lm in lms) + "\n]" for lms in frames)
    path.write_text("[\n" + text + "\n]\n")


def write_csv(kp: Keypoints2D, path: Path, drop_midpoints: bool = True) -> None:
    """The artraj CSV layout: frame,joint,x,y,score; pelvis and neck left out on even frames."""
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["frame", "joint", "x", "y", "score"])
        for i in range(kp.n_frames):
            for j, name in enumerate(JOINTS):
                if drop_midpoints and i % 2 == 0 and name in ("pelvis", "neck"):
                    continue
                if kp.seen[i, j]:
                    x, y = kp.points_px[i, j]
                    w.writerow([i, name, f"{x:.3f}", f"{y:.3f}", f"{kp.scores[i, j]:.4f}"])


def write_fixtures(folder: Path = FIXTURES) -> None:
    kp = known()
    write_openpose(kp, folder / "openpose_body25", BODY_25)
    write_openpose(kp, folder / "openpose_coco18", COCO_18)
    write_coco(kp, folder / "coco_results.json")
    write_mediapipe(kp, folder / "mediapipe_pose.json")
    write_csv(kp, folder / "keypoints.csv")


# --- each fixture imports as the artraj15 keypoints it was written from -----------

FIXTURE_FILES = {"openpose": ["openpose_body25", "openpose_coco18"], "coco": ["coco_results.json"],
                 "mediapipe": ["mediapipe_pose.json"], "csv": ["keypoints.csv"]}


@pytest.mark.parametrize("fmt,name", [(f, n) for f, names in FIXTURE_FILES.items() for n in names])
def test_fixture_round_trips(fmt, name):
    path = FIXTURES / name
    assert detect_format(path) == fmt
    kp = import_keypoints(path, "auto", image_size=SIZE, fps=25.0, n_frames=6)
    assert kp.n_frames == 6 and kp.image_size == SIZE and kp.fps == 25.0
    assert_matches(kp, expected(known()))
    assert not kp.seen[3].any()  # no person in frame 3 (no OpenPose file, no COCO entry, null, no rows)
    assert not kp.seen[4, J["r_knee"]]  # score 0.2 < 0.3


@pytest.mark.parametrize("fmt", ["openpose25", "openpose18", "coco", "mediapipe", "csv"])
def test_sample_round_trips_every_format(tmp_path, fmt):
    """150 frames of the walking sample (5% missing) through each layout and back."""
    s = read_keypoints2d(SAMPLE)
    p, sc = with_midpoints(np.round(s.points_px, 3), np.round(s.scores, 4))
    kp = Keypoints2D(p, sc, s.image_size, s.fps)
    path = tmp_path / "in"
    if fmt.startswith("openpose"):
        write_openpose(kp, path, BODY_25 if fmt == "openpose25" else COCO_18)
    elif fmt == "coco":
        path = path.with_suffix(".json")
        write_coco(kp, path)
    elif fmt == "mediapipe":
        path = path.with_suffix(".json")
        write_mediapipe(kp, path)
    else:
        path = path.with_suffix(".csv")
        write_csv(kp, path)
    got = import_keypoints(path, image_size=kp.image_size, fps=kp.fps, n_frames=kp.n_frames)
    want = expected(kp)
    assert_matches(got, want)
    assert got.seen.mean() > 0.9


def test_body25_pelvis_falls_back_to_midhip(tmp_path):
    """With one hip unseen, BODY_25's own MidHip is the pelvis (and Neck the neck)."""
    kp = known()
    p, s = kp.points_px.copy(), kp.scores.copy()
    p[0, J["pelvis"]] = (300.0, 250.0)  # MidHip as OpenPose detected it
    s[0, J["pelvis"]] = 0.8
    p[0, J["l_hip"]], s[0, J["l_hip"]] = np.nan, np.nan
    p[0, J["neck"]] = (301.0, 180.0)
    s[0, J["neck"]] = 0.7
    p[0, J["r_shoulder"]], s[0, J["r_shoulder"]] = np.nan, np.nan
    write_openpose(Keypoints2D(p, s, SIZE, 30.0), tmp_path / "op", BODY_25)
    got = import_keypoints(tmp_path / "op", image_size=SIZE, n_frames=6)
    np.testing.assert_allclose(got.points_px[0, J["pelvis"]], (300.0, 250.0))
    np.testing.assert_allclose(got.points_px[0, J["neck"]], (301.0, 180.0))
    assert got.scores[0, J["pelvis"]] == pytest.approx(0.8)
    # COCO-18 has no MidHip: the pelvis is unknown there
    write_openpose(Keypoints2D(p, s, SIZE, 30.0), tmp_path / "op18", COCO_18)
    got18 = import_keypoints(tmp_path / "op18", image_size=SIZE, n_frames=6)
    assert np.isnan(got18.points_px[0, J["pelvis"]]).all()
    np.testing.assert_allclose(got18.points_px[0, J["neck"]], (301.0, 180.0))


def test_threshold_sets_low_scores_to_null():
    kp0 = import_keypoints(FIXTURES / "keypoints.csv", image_size=SIZE, threshold=0.0)
    assert kp0.seen[4, J["r_knee"]] and kp0.scores[4, J["r_knee"]] == pytest.approx(0.2)
    kp9 = import_keypoints(FIXTURES / "keypoints.csv", image_size=SIZE, threshold=0.9)
    assert_matches(kp9, expected(known(), 0.9))
    assert np.nanmin(kp9.scores) >= 0.9 and 0 < kp9.seen.sum() < 0.5 * known().seen.sum()


# --- several people: one followed by box overlap -----------------------------------


def _walker(F: int, x0: float, dx: float, y0: float, scale: float, rng) -> np.ndarray:
    offsets = np.array([TEMPLATE[j] for j in JOINTS], dtype=float) * scale
    pelvis = np.stack([x0 + dx * np.arange(F), np.full(F, y0)], axis=1)
    return pelvis[:, None] + offsets[None] + rng.normal(0, 1.0, (F, len(JOINTS), 2))


def test_two_people_crossing_are_told_apart(tmp_path):
    """A walks right, B (3% smaller, 4 px higher) walks left through A; people[] order is shuffled.

    Near the crossing B's new box overlaps A's last box more than A's new box
    does, so linking by overlap with the last box alone would swap them.
    """
    rng = np.random.default_rng(3)
    F = 40
    a = _walker(F, 120, 10, 260, 1.0, rng)
    b = _walker(F, 525, -10, 256, 0.97, rng)
    ones = np.ones((F, len(JOINTS)))
    kp_a, kp_b = (Keypoints2D(*with_midpoints(x, 0.9 * ones), SIZE, 30.0) for x in (a, b))
    folder = tmp_path / "op"
    folder.mkdir()
    for f in range(F):
        people = [_people_flat(kp_a, f, BODY_25, OPENPOSE_TO_ARTRAJ), _people_flat(kp_b, f, BODY_25, OPENPOSE_TO_ARTRAJ)]
        if f == 25:
            people = people[1:]  # A missed in one frame, after the crossing
        if f == 12:
            continue  # no file at all for frame 12
        order = rng.permutation(len(people))
        doc = {"version": 1.3, "people": [{"pose_keypoints_2d": people[i]} for i in order]}
        (folder / f"walk_{f:012d}_keypoints.json").write_text(json.dumps(doc))
    crossing = int(np.argmin(np.abs(a[:, J["pelvis"], 0] - b[:, J["pelvis"], 0])))
    assert 15 <= crossing <= 25  # the boxes overlap almost entirely here

    got_a = import_keypoints(folder, image_size=SIZE)
    got_b = import_keypoints(folder, image_size=SIZE, person=1)
    for got, truth, missing in ((got_a, kp_a, [12, 25]), (got_b, kp_b, [12])):
        assert got.n_frames == F
        frames = np.setdiff1d(np.arange(F), missing)
        np.testing.assert_allclose(got.points_px[frames], truth.points_px[frames], atol=2e-3)
        assert not got.seen[missing].any()


def test_a_small_person_is_not_taken_over_by_a_large_one(tmp_path):
    """A child is followed; an adult walks in over the child while the child is missed for two frames."""
    rng = np.random.default_rng(5)
    F = 12
    child = _walker(F, 300, 2, 300, 0.45, rng)
    adult = _walker(F, 292, 2, 262, 1.0, rng)
    ones = np.ones((F, len(JOINTS)))
    kp_c, kp_a = (Keypoints2D(*with_midpoints(x, 0.9 * ones), SIZE, 30.0) for x in (child, adult))
    folder = tmp_path / "op"
    folder.mkdir()
    for f in range(F):
        people = [] if f in (5, 6) else [_people_flat(kp_c, f, BODY_25, OPENPOSE_TO_ARTRAJ)]
        if f >= 5:
            people.append(_people_flat(kp_a, f, BODY_25, OPENPOSE_TO_ARTRAJ))
        doc = {"people": [{"pose_keypoints_2d": flat} for flat in people]}
        (folder / f"v_{f:012d}_keypoints.json").write_text(json.dumps(doc))
    got = import_keypoints(folder, image_size=SIZE)
    frames = [0, 1, 2, 3, 4, 7, 8, 9, 10, 11]
    np.testing.assert_allclose(got.points_px[frames], kp_c.points_px[frames], atol=2e-3)
    assert not got.seen[[5, 6]].any()


def test_person_out_of_range_is_an_input_error(tmp_path, capsys):
    run = tmp_path / "run"
    code = main(["keypoints", str(FIXTURES / "coco_results.json"), "--out", str(run), "--size", "640x480",
                 "--person", "2"])
    assert code == 2
    err = capsys.readouterr().err
    assert "--person 2" in err and "2 of them" in err
    assert not run.exists() or not (run / "keypoints2d.json").exists()


def test_coco_bystander_is_second_person():
    got = import_keypoints(FIXTURES / "coco_results.json", image_size=SIZE, person=1)
    want_p, _ = expected(known())
    frames = [0, 1, 2, 4, 5]
    # the bystander is the followed person at half size, 300 px to the right
    np.testing.assert_allclose(got.points_px[frames, J["l_ankle"], 0],
                               np.round(want_p[frames, J["l_ankle"], 0] * 0.5 + 300, 3), atol=2e-3)


# --- frame numbering, image size, frame rate ----------------------------------------


def test_coco_frames_from_first_id_and_image_list(tmp_path):
    kp = known()
    path = tmp_path / "res.json"
    write_coco(kp, path, first_id=7, bystander=False)
    # the smallest id (7) is frame 0 by default; --first-id shifts every frame
    assert_matches(import_keypoints(path, image_size=SIZE), expected(kp))
    shifted = import_keypoints(path, image_size=SIZE, first_id=5, n_frames=8)
    assert_matches(Keypoints2D(shifted.points_px[2:], shifted.scores[2:], SIZE, 30.0), expected(kp))
    assert not shifted.seen[:2].any()
    # an image list: frames in file-name order, whatever the ids
    names = {7 + f: f"img_{f + 1}.jpg" for f in range(6)}
    ids = list(names)[::-1]
    images = [{"id": i, "file_name": names[i]} for i in ids] + [{"id": 99, "file_name": "img_10.jpg"}]
    (tmp_path / "ann.json").write_text(json.dumps({"images": images}))
    listed = import_keypoints(path, image_size=SIZE, coco_images=tmp_path / "ann.json")
    assert listed.n_frames == 7 and not listed.seen[6].any()  # img_10 sorts after img_6, not after img_1
    assert_matches(Keypoints2D(listed.points_px[:6], listed.scores[:6], SIZE, 30.0), expected(kp))


def test_size_fps_and_frame_count_from_the_run_folder(tmp_path, caplog):
    import cv2

    from artraj.core.camera import Intrinsics
    from artraj.pipeline.formats import write_intrinsics

    run = tmp_path / "run"
    write_intrinsics(run / "intrinsics.json", Intrinsics(800, 600, np.array([[700, 0, 400], [0, 700, 300], [0, 0, 1.0]]),
                                                          np.zeros(5)))
    with caplog.at_level(logging.WARNING):
        assert main(["keypoints", str(FIXTURES / "openpose_body25"), "--out", str(run)]) == 0
    kp = read_keypoints2d(run / "keypoints2d.json")
    assert kp.image_size == (800, 600) and kp.fps == 30.0 and kp.n_frames == 6
    assert "30 fps" in caplog.text

    # frames/ sets the frame count (and the image size when there are no intrinsics)
    run2 = tmp_path / "run2"
    (run2 / "frames").mkdir(parents=True)
    for i in range(9):
        cv2.imwrite(str(run2 / "frames" / f"{i:06d}.png"), np.zeros((48, 64, 3), np.uint8))
    assert main(["keypoints", str(FIXTURES / "mediapipe_pose.json"), "--out", str(run2), "--fps", "24"]) == 0
    kp2 = read_keypoints2d(run2 / "keypoints2d.json")
    assert kp2.image_size == (64, 48) and kp2.fps == 24.0 and kp2.n_frames == 9
    assert not kp2.seen[6:].any() and kp2.seen[0].sum() == 15
    # normalised coordinates scale with the image: x = u * W - 0.5
    small = expected(known())[0] + 0.5
    np.testing.assert_allclose(kp2.points_px[:6], small / np.array(SIZE) * (64, 48) - 0.5, atol=1e-3)


def test_size_and_fps_from_a_video_beside_the_input(tmp_path):
    import cv2

    folder = tmp_path / "input"
    folder.mkdir()
    writer = cv2.VideoWriter(str(folder / "video.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 12.5, (320, 240))
    for _ in range(3):
        writer.write(np.zeros((240, 320, 3), np.uint8))
    writer.release()
    (folder / "k.csv").write_text((FIXTURES / "keypoints.csv").read_text())
    kp = import_keypoints(folder / "k.csv")
    assert kp.image_size == (320, 240) and kp.fps == pytest.approx(12.5)
    assert kp.n_frames == 6  # the keypoints mention 6 frames, the video 3
    writer = cv2.VideoWriter(str(folder / "video.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 12.5, (320, 240))
    for _ in range(10):
        writer.write(np.zeros((240, 320, 3), np.uint8))
    writer.release()
    kp10 = import_keypoints(folder / "k.csv")
    assert kp10.n_frames == 10 and not kp10.seen[6:].any()  # the video's last frames have no keypoints


def test_frames_extracted_with_a_stride_count_by_their_numbers(tmp_path):
    """frames/000000.png, 000003.png, 000006.png (artraj frames --stride 3): 7 video frames, keypoints keep theirs."""
    import cv2

    run = tmp_path / "run"
    (run / "frames").mkdir(parents=True)
    for n in (0, 3, 6):
        cv2.imwrite(str(run / "frames" / f"{n:06d}.png"), np.zeros((120, 160, 3), np.uint8))
    kp = import_keypoints(FIXTURES / "openpose_body25", run_dir=run)
    assert kp.n_frames == 7 and kp.image_size == (160, 120)
    p, s = expected(known())
    assert_matches(Keypoints2D(kp.points_px[:6], kp.scores[:6], SIZE, 30.0), (p, s))
    assert not kp.seen[6].any()
    # a video beside the frames gives the size: frames may have been shrunk (--max-size), keypoints are not
    writer = cv2.VideoWriter(str(run / "video.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 30.0, (640, 480))
    for _ in range(8):
        writer.write(np.zeros((480, 640, 3), np.uint8))
    writer.release()
    kp = import_keypoints(FIXTURES / "openpose_body25", run_dir=run)
    assert kp.n_frames == 8 and kp.image_size == SIZE


def test_keypoints_past_the_last_frame_are_an_error(tmp_path, capsys):
    run = tmp_path / "run"
    code = main(["keypoints", str(FIXTURES / "keypoints.csv"), "--out", str(run), "--size", "640x480",
                 "--frames", "4"])
    assert code == 2
    assert "frame 5" in capsys.readouterr().err
    assert not (run / "keypoints2d.json").exists()


def test_artraj_keypoints2d_passes_through(tmp_path):
    assert detect_format(SAMPLE) == "artraj"
    kp = import_keypoints(SAMPLE)
    np.testing.assert_array_equal(kp.points_px, read_keypoints2d(SAMPLE).points_px)


def test_find_keypoints_in_an_input_folder(tmp_path):
    import shutil

    from artraj.core.camera import Intrinsics
    from artraj.pipeline.formats import write_intrinsics
    from artraj.pipeline.keypoints import find_keypoints

    folder = tmp_path / "input"
    folder.mkdir()
    assert find_keypoints(folder) is None
    write_intrinsics(folder / "intrinsics.json", Intrinsics(640, 480, np.array([[500, 0, 320], [0, 500, 240],
                                                                                [0, 0, 1.0]]), np.zeros(5)))
    shutil.copytree(FIXTURES / "openpose_coco18", folder / "openpose")
    assert find_keypoints(folder) == (folder / "openpose", "openpose")
    kp = import_keypoints(*find_keypoints(folder))  # the size comes from intrinsics.json beside it
    assert kp.image_size == SIZE
    assert_matches(kp, expected(known()))
    shutil.copy(FIXTURES / "coco_results.json", folder / "detections.json")
    with pytest.raises(InputError, match=r"several keypoint inputs \(openpose \(openpose\), detections.json \(coco\)"):
        find_keypoints(folder)
    write_keypoints2d(folder / "keypoints2d.json", kp)  # this project's own file wins
    assert find_keypoints(folder) == (folder / "keypoints2d.json", "artraj")


def test_openpose_before_1_2_wrote_pose_keypoints(tmp_path):
    src = tmp_path / "op"
    src.mkdir()
    for p in (FIXTURES / "openpose_body25").iterdir():
        doc = json.loads(p.read_text())
        doc["people"] = [{"pose_keypoints": q["pose_keypoints_2d"]} for q in doc["people"]]
        (src / p.name).write_text(json.dumps(doc))
    assert_matches(import_keypoints(src, image_size=SIZE, n_frames=6), expected(known()))


# --- bad input: exit 2, a message naming the file and field, nothing written -----------


def _bad(tmp_path, capsys, path: Path, *extra: str) -> str:
    run = tmp_path / "run"
    run.mkdir(exist_ok=True)
    before = read_keypoints2d(SAMPLE)
    write_keypoints2d(run / "keypoints2d.json", before)
    old = (run / "keypoints2d.json").read_bytes()
    assert main(["keypoints", str(path), "--out", str(run), "--size", "640x480", *extra]) == 2
    assert (run / "keypoints2d.json").read_bytes() == old  # the previous file is untouched
    assert [p.name for p in run.iterdir()] == ["keypoints2d.json"]  # no temporary left behind
    return capsys.readouterr().err


def test_unknown_format(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        main(["keypoints", str(FIXTURES / "keypoints.csv"), "--format", "alphapose", "--out", str(tmp_path)])
    assert e.value.code == 2
    assert "alphapose" in capsys.readouterr().err
    odd = tmp_path / "odd.json"
    odd.write_text(json.dumps({"poses": []}))
    err = _bad(tmp_path, capsys, odd)
    assert "odd.json" in err and "cannot tell the keypoint format" in err


def test_malformed_json_names_the_file(tmp_path, capsys):
    src = tmp_path / "op"
    src.mkdir()
    (src / "v_000000000000_keypoints.json").write_text('{"version": 1.3, "people": [{"pose_keypoints_2d": [1, 2')
    err = _bad(tmp_path, capsys, src, "--format", "openpose")
    assert "v_000000000000_keypoints.json" in err and "not JSON" in err


def test_wrong_field_type_names_file_and_field(tmp_path, capsys):
    src = tmp_path / "op"
    src.mkdir()
    flat = [1.0] * 75
    flat[7] = "x"
    (src / "v_000000000003_keypoints.json").write_text(json.dumps({"people": [{"pose_keypoints_2d": flat}]}))
    err = _bad(tmp_path, capsys, src)
    assert "v_000000000003_keypoints.json: people[0].pose_keypoints_2d[7]" in err and "expected a number" in err


@pytest.mark.parametrize("fmt", ["openpose", "coco", "mediapipe"])
def test_wrong_number_of_values_per_person(tmp_path, capsys, fmt):
    if fmt == "openpose":
        path = tmp_path / "op"
        path.mkdir()
        (path / "v_000000000000_keypoints.json").write_text(json.dumps({"people": [{"pose_keypoints_2d": [1.0] * 74}]}))
        want = "people[0].pose_keypoints_2d: 74 values, expected 54 (18 keypoints x 3) or 75 (25 keypoints x 3)"
    elif fmt == "coco":
        path = tmp_path / "res.json"
        path.write_text(json.dumps([{"image_id": 1, "category_id": 1, "keypoints": [1.0] * 54, "score": 1}]))
        want = "[0].keypoints: 54 values, expected 51 (17 keypoints x 3)"
    else:
        path = tmp_path / "mp.json"
        path.write_text(json.dumps([None, [{"x": 0.5, "y": 0.5, "visibility": 1.0}] * 32]))
        want = "[1]: 32 landmarks, expected 33"
    err = _bad(tmp_path, capsys, path)
    assert path.name in err and want in err


def test_csv_from_a_spreadsheet(tmp_path):
    """Excel's UTF-8 CSV: a byte-order mark, CRLF, columns in another order, no score, an extra column."""
    path = tmp_path / "k.csv"
    path.write_bytes("\ufeffjoint,frame,note,y,x\r\nhead,0,,20,10\r\nl_hip,2,a,5,5\r\nr_hip,2,,9,7\r\n".encode())
    assert detect_format(path) == "csv"
    kp = import_keypoints(path, image_size=(64, 48))
    assert kp.n_frames == 3 and int(kp.seen.sum()) == 4  # head, both hips, and the pelvis made from them
    np.testing.assert_allclose(kp.points_px[0, J["head"]], (10, 20))
    np.testing.assert_allclose(kp.points_px[2, J["pelvis"]], (6, 7))
    assert kp.scores[2, J["pelvis"]] == 1.0


def test_csv_unknown_joint(tmp_path, capsys):
    path = tmp_path / "k.csv"
    path.write_text("frame,joint,x,y,score\n0,pelvis,1,2,0.9\n0,left_toe,3,4,0.9\n")
    err = _bad(tmp_path, capsys, path)
    assert "k.csv: line 3: unknown joint 'left_toe'" in err


def test_mediapipe_needs_an_image_size(tmp_path, capsys):
    run = tmp_path / "run"
    code = main(["keypoints", str(FIXTURES / "mediapipe_pose.json"), "--out", str(run)])
    assert code == 2
    assert "--size" in capsys.readouterr().err
    assert not (run / "keypoints2d.json").exists()


if __name__ == "__main__":
    write_fixtures()
    print(f"wrote the fixtures in {FIXTURES}")
