"""``artraj detect``: MediaPipe on a real video, the person followed, swaps repaired, bad input refused.

The video is a real one (``tests/data/real``: Pose2Sim's demo, view 2), and
MediaPipe runs for real: its wheel ships the model, so nothing is mocked.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from artraj.core.skeleton import JOINTS
from artraj.core.tracks import Keypoints2D
from artraj.pipeline.cli import main
from artraj.pipeline.detect import detect
from artraj.pipeline.formats import read_keypoints2d
from artraj.pipeline.keypoints import import_keypoints
from artraj.pipeline.keypoints.swaps import BODY_PAIRS, LEG_PAIRS, repair_swaps
from tests.paths import SAMPLES, TEST_DATA

REAL = TEST_DATA / "real" / "pose2sim_cam02.mp4"
SAMPLE = SAMPLES / "walk_orbit90" / "keypoints2d.json"
MAN = "572,660"  # a pixel on the man on the treadmill in frame 0 (tests/data/real/README.md)
J = {name: i for i, name in enumerate(JOINTS)}


def _run_with_video(tmp: Path, video: Path = REAL, name: str = "video.mp4") -> Path:
    run = tmp / "run"
    run.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(video, run / name)
    return run


@pytest.fixture(scope="module")
def man(tmp_path_factory):
    """The man followed with --person, with and without the swap repair."""
    run = _run_with_video(tmp_path_factory.mktemp("man"))
    raw, _ = detect(run, person=MAN, repair=False)
    fixed, record = detect(run, person=MAN)
    return raw, fixed, record


def test_default_is_mediapipe_itself_up_to_the_import(tmp_path):
    """--person auto, no repair: exactly MediaPipe's landmarks, imported as `artraj keypoints` imports them."""
    from mediapipe.python.solutions import pose

    run = _run_with_video(tmp_path)
    ours, record = detect(run, repair=False)
    frames = []
    cap = cv2.VideoCapture(str(REAL))
    with pose.Pose() as mp_pose:  # MediaPipe's defaults
        while True:
            ok, image = cap.read()
            if not ok:
                break
            r = mp_pose.process(cv2.cvtColor(image, cv2.COLOR_BGR2RGB))
            frames.append(None if r.pose_landmarks is None else
                          [{"x": p.x, "y": p.y, "z": p.z, "visibility": p.visibility}
                           for p in r.pose_landmarks.landmark])
    export = tmp_path / "mediapipe.json"
    export.write_text(json.dumps(frames))
    theirs = import_keypoints(export, "mediapipe", run_dir=run)
    assert record["frames"] == len(frames) == 100
    np.testing.assert_array_equal(np.isnan(ours.points_px), np.isnan(theirs.points_px))
    np.testing.assert_allclose(ours.points_px, theirs.points_px, atol=1e-9, equal_nan=True)
    np.testing.assert_allclose(ours.scores, theirs.scores, atol=1e-9, equal_nan=True)


def test_person_chosen_by_a_point_is_followed(man):
    raw, fixed, record = man
    assert record["frames_with_person"] >= 98  # the 98% of frames
    # the man, not the woman in front: his feet are on the treadmill, hers below it (y > 1300 px)
    ankles = fixed.points_px[:, [J["l_ankle"], J["r_ankle"]], 1]
    assert np.nanmedian(ankles) < 1200
    # he faces the camera, so his left shoulder is on the image's right in every frame after the repair
    dx = fixed.points_px[:, J["l_shoulder"], 0] - fixed.points_px[:, J["r_shoulder"], 0]
    assert np.nanmin(dx) > 0
    # MediaPipe itself mirrored him in a stretch of frames (the 33 of 100 on a Pose2Sim view)
    dx_raw = raw.points_px[:, J["l_shoulder"], 0] - raw.points_px[:, J["r_shoulder"], 0]
    assert 20 <= np.sum(dx_raw < 0) <= 50
    assert record["swaps_repaired"] >= np.sum(dx_raw < 0)


def test_mediapipe_depths_are_kept_and_follow_the_repair(man):
    # MediaPipe's z (depth from the hips' midpoint) is kept per joint where the joint is seen
    raw, fixed, _ = man
    for kp in (raw, fixed):
        assert kp.depth_px is not None
        np.testing.assert_array_equal(np.isnan(kp.depth_px), ~kp.seen)
    # the pelvis is the hips' midpoint, MediaPipe's origin of z
    assert np.nanmax(np.abs(fixed.depth_px[:, J["pelvis"]])) < 1.0
    # he swings his arms in front of him: the wrists are nearer the camera than the hips in most frames
    assert np.nanmean(fixed.depth_px[:, [J["l_wrist"], J["r_wrist"]]] < 0) > 0.6
    # where the repair swapped the sides, the depths were swapped with the points
    swapped = np.isclose(fixed.points_px[:, J["l_knee"], 0], raw.points_px[:, J["r_knee"], 0]) & \
        ~np.isclose(raw.points_px[:, J["l_knee"], 0], raw.points_px[:, J["r_knee"], 0])
    assert swapped.sum() >= 10
    np.testing.assert_array_equal(fixed.depth_px[swapped, J["l_knee"]], raw.depth_px[swapped, J["r_knee"]])


def _inject(kp: Keypoints2D, body: slice, legs: slice) -> Keypoints2D:
    p, s = kp.points_px.copy(), kp.scores.copy()
    for frames, pairs in ((body, BODY_PAIRS), (legs, LEG_PAIRS)):
        for a, b in pairs:
            a, b = J[a], J[b]
            p[frames, a], p[frames, b] = p[frames, b].copy(), p[frames, a].copy()
            s[frames, a], s[frames, b] = s[frames, b].copy(), s[frames, a].copy()
    return Keypoints2D(p, s, kp.image_size, kp.fps)


@pytest.mark.parametrize("source", ["rendered", "real"])
def test_injected_swaps_are_undone(source, man):
    clean = read_keypoints2d(SAMPLE) if source == "rendered" else man[1]
    n = clean.n_frames
    swapped = _inject(clean, slice(n // 8, n // 8 + n // 4), slice(n // 2, n // 2 + n // 8))
    fixed, report = repair_swaps(swapped)
    same = np.all((fixed.points_px == clean.points_px) | np.isnan(clean.points_px), axis=(1, 2))
    assert same.mean() >= 0.97, np.flatnonzero(~same)
    assert abs(report.repaired - (n // 4 + n // 8)) <= 0.03 * n
    _, untouched = repair_swaps(clean)
    assert untouched.repaired <= 0.02 * n


@pytest.mark.slow
def test_run_on_a_video_alone_detects(tmp_path, capsys):
    """`artraj run` on a folder with only a video: the detect stage makes the keypoints."""
    folder = tmp_path / "in"
    folder.mkdir()
    shutil.copyfile(REAL, folder / "clip.mp4")
    out = tmp_path / "run"
    code = main(["run", str(folder), "--out", str(out), "--set", f"detect.person={MAN}",
                 "--set", "cameras.mode=stationary"])
    assert code == 0
    doc = json.loads((out / "keypoints2d.json").read_text())
    assert doc["detector"]["backend"] == "mediapipe" and doc["detector"]["frames_with_person"] >= 98
    printed = capsys.readouterr().out
    assert "detect: mediapipe" in printed and "focal length: no intrinsics.json, so ASSUMED" in printed
    assert (out / "motion.json").is_file()
    report = (out / "export" / "report.html").read_text()
    assert "found the person in 100/100 frames" in report and "so ASSUMED" in report
    assert sorted(p.name for p in folder.iterdir()) == ["clip.mp4"]  # INPUT untouched


def _write_avi(path: Path, n: int, person: bool = False) -> None:
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30, (320, 240))
    for i in range(n):
        image = np.full((240, 320, 3), 40 + 2 * i, np.uint8)
        cv2.putText(image, str(i), (40, 140), cv2.FONT_HERSHEY_SIMPLEX, 2, (255, 255, 255), 3)
        w.write(image)
    w.release()


def test_no_person_is_an_error_and_writes_nothing(tmp_path, capsys):
    video = tmp_path / "blank.avi"
    _write_avi(video, 20)
    run = _run_with_video(tmp_path, video, "video.avi")
    assert main(["detect", str(run)]) == 2
    assert "no person found in any of its 20 frames" in capsys.readouterr().err
    assert sorted(p.name for p in run.iterdir()) == ["video.avi"]


@pytest.mark.parametrize("damage", ["truncated", "corrupt"])
def test_damaged_video_stops_at_the_frame(tmp_path, capsys, damage):
    video = tmp_path / "ok.avi"
    _write_avi(video, 60)
    data = bytearray(video.read_bytes())
    if damage == "truncated":
        data = data[: len(data) // 2]
    else:  # wipe the start of frame 30's JPEG
        starts = [i for i in range(len(data) - 1) if data[i] == 0xFF and data[i + 1] == 0xD8]
        data[starts[30]: starts[30] + 2000] = bytes(2000)
    bad = tmp_path / "bad.avi"
    bad.write_bytes(bytes(data))
    run = _run_with_video(tmp_path, bad, "video.avi")
    assert main(["detect", str(run)]) == 2
    err = capsys.readouterr().err
    assert "decoding stopped at frame" in err and "of the 60 the video states" in err
    if damage == "corrupt":
        assert "decoding stopped at frame 30 " in err
    assert not (run / "keypoints2d.json").exists()


def test_missing_models_name_the_fix(tmp_path, capsys):
    run = _run_with_video(tmp_path)
    assert main(["detect", str(run), "--model", "lite"]) == 2
    err = capsys.readouterr().err
    assert "pose_landmark_lite.tflite" in err and "--model full" in err
    import importlib.util

    if importlib.util.find_spec("rtmlib") is None:
        assert main(["detect", str(run), "--backend", "rtmpose"]) == 2
        assert "pip install rtmlib onnxruntime" in capsys.readouterr().err
    assert main(["detect", str(run), "--person", "left"]) == 2
    assert "expected auto, or X,Y" in capsys.readouterr().err
    assert sorted(p.name for p in run.iterdir()) == ["video.mp4"]
