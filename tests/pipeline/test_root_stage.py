"""``artraj root``: files in and out, re-running, bad input."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from artraj.pipeline.cli import main
from artraj.pipeline.formats import read_cameras, read_motion, read_skeleton
from tests.paths import SAMPLES, TEST_DATA

SAMPLE = SAMPLES / "walk_orbit90_synth"


@pytest.fixture
def run_dir(tmp_path):
    d = tmp_path / "run"
    shutil.copytree(SAMPLE, d)
    (d / "root.json").unlink()
    return d


def _to_unknown_units(path: Path, metres_per_unit: float) -> None:
    doc = json.loads(path.read_text())
    doc["units"] = "unknown"
    doc.pop("up_world", None)
    for f in doc["frames"]:
        for r in range(3):
            f["T_cam_world"][r][3] /= metres_per_unit
    path.write_text(json.dumps(doc))


def test_root_stage_with_metric_cameras_matches_truth(run_dir):
    cameras_before = (run_dir / "cameras.json").read_bytes()
    assert main(["root", str(run_dir)]) == 0
    root = read_motion(run_dir / "root.json")
    truth = read_motion(run_dir / "truth" / "motion.json").subset(root.joints)
    cams = read_cameras(run_dir / "cameras_metric.json")
    dist = np.median(np.linalg.norm(truth.joint("pelvis") - cams.centers_world(), axis=1))
    err = np.linalg.norm(root.positions_world - truth.positions_world, axis=-1)
    assert np.median(err) / dist < 0.03
    assert root.diagnostics["scale"]["method"] == "given"
    # the given cameras in metres, as they were: cameras_metric.json holds the same poses
    assert (run_dir / "cameras.json").read_bytes() == cameras_before
    np.testing.assert_array_equal(cams.T_cam_world, read_cameras(run_dir / "cameras.json").T_cam_world)
    assert not (run_dir / "cameras_sfm.json").exists()


def test_root_writes_files_of_its_own_and_reruns_from_the_same_inputs(run_dir):
    _to_unknown_units(run_dir / "cameras.json", 0.5)
    inputs = {name: (run_dir / name).read_bytes() for name in ("cameras.json", "skeleton.json", "keypoints2d.json")}
    assert main(["root", str(run_dir)]) == 0
    assert {name: (run_dir / name).read_bytes() for name in inputs} == inputs  # one writer each: never the root
    assert not (run_dir / "cameras_sfm.json").exists()
    first = json.loads((run_dir / "root.json").read_text())
    assert first["diagnostics"]["cameras_source"] == "cameras.json"
    assert not {"cameras_written_sha256", "skeleton_written_sha256"} & set(first["diagnostics"])
    cams = read_cameras(run_dir / "cameras_metric.json")
    assert cams.units == "m" and cams.up_world is not None
    scale = first["diagnostics"]["scale"]["value"]
    sfm = read_cameras(run_dir / "cameras.json")
    np.testing.assert_allclose(cams.centers_world(), sfm.centers_world() * scale, atol=1e-5)
    skel = read_skeleton(run_dir / "skeleton_fitted.json")
    assert np.isfinite(skel.lengths_m[1:]).all()
    assert main(["root", str(run_dir)]) == 0
    second = json.loads((run_dir / "root.json").read_text())
    assert second["diagnostics"]["cameras_source"] == "cameras.json"
    assert second["diagnostics"]["scale"]["value"] == pytest.approx(scale, rel=1e-6)
    assert second["frames"] == first["frames"]
    assert {name: (run_dir / name).read_bytes() for name in inputs} == inputs


def test_given_lengths_are_kept(run_dir):
    before = read_skeleton(run_dir / "skeleton.json").lengths_m
    assert main(["root", str(run_dir)]) == 0
    after = read_skeleton(run_dir / "skeleton_fitted.json").lengths_m
    known = np.isfinite(before)
    np.testing.assert_allclose(after[known], before[known], atol=1e-6)
    np.testing.assert_array_equal(read_skeleton(run_dir / "skeleton.json").lengths_m, before)


def _old_layout(run_dir: Path) -> None:
    """Turn the root stage's output into the layout the root stage wrote before issue 23: cameras.json
    rewritten in metres (without diagnostics), the camera stage's file kept as cameras_sfm.json,
    skeleton.json rewritten with the fitted lengths, and the hashes of both in root.json."""
    from artraj.pipeline.formats import sha256_of

    (run_dir / "cameras.json").replace(run_dir / "cameras_sfm.json")
    doc = json.loads((run_dir / "cameras_metric.json").read_text())
    doc.pop("diagnostics")
    (run_dir / "cameras.json").write_text(json.dumps(doc))
    (run_dir / "cameras_metric.json").unlink()
    (run_dir / "skeleton_fitted.json").replace(run_dir / "skeleton.json")
    root = json.loads((run_dir / "root.json").read_text())
    root["diagnostics"]["cameras_source"] = "cameras.json"
    root["diagnostics"]["cameras_written_sha256"] = sha256_of(run_dir / "cameras.json")
    root["diagnostics"]["skeleton_written_sha256"] = sha256_of(run_dir / "skeleton.json")
    (run_dir / "root.json").write_text(json.dumps(root))


def test_an_old_layout_run_folder_is_read_as_it_was_meant(run_dir):
    """A folder the old root stage wrote: readers take its metric cameras.json and filled skeleton.json, and
    the root stage starts again from cameras_sfm.json and the lengths that were given, as it did."""
    from artraj.pipeline.formats import RunFolder

    _to_unknown_units(run_dir / "cameras.json", 0.5)
    skel = json.loads((run_dir / "skeleton.json").read_text())
    for e in skel["joints"]:  # torso lengths not given: the old stage filled them into skeleton.json
        if e["name"] in ("l_hip", "r_hip", "neck", "l_shoulder", "r_shoulder"):
            e["length_m"] = None
    (run_dir / "skeleton.json").write_text(json.dumps(skel))
    assert main(["root", str(run_dir)]) == 0
    first = json.loads((run_dir / "root.json").read_text())
    _old_layout(run_dir)
    run = RunFolder(run_dir)
    assert run.given_cameras() == run.cameras_sfm
    assert run.latest_cameras() == run.cameras and read_cameras(run.latest_cameras()).units == "m"
    assert run.latest_skeleton() == run.skeleton
    old_files = {name: (run_dir / name).read_bytes() for name in ("cameras.json", "cameras_sfm.json", "skeleton.json")}
    for _ in range(2):  # and again, once the new root stage's files are there
        assert main(["root", str(run_dir)]) == 0
        again = json.loads((run_dir / "root.json").read_text())
        assert again["diagnostics"]["cameras_source"] == "cameras_sfm.json"
        assert again["diagnostics"]["skeleton_given_m"] == first["diagnostics"]["skeleton_given_m"]
        assert again["diagnostics"]["scale"]["value"] == pytest.approx(first["diagnostics"]["scale"]["value"], rel=1e-6)
        assert again["frames"] == first["frames"]
        assert {name: (run_dir / name).read_bytes() for name in old_files} == old_files
        assert run.latest_cameras() == run.cameras_metric and run.latest_skeleton() == run.skeleton_fitted
    # the camera stage run again: its new cameras.json is the root stage's input
    (run_dir / "cameras.json").write_bytes(old_files["cameras_sfm.json"])
    assert run.given_cameras() == run.cameras


@pytest.mark.parametrize("missing", ["cameras.json", "keypoints2d.json"])
def test_missing_input_is_a_clear_error(run_dir, missing, capsys):
    (run_dir / missing).unlink()
    assert main(["root", str(run_dir)]) == 2
    assert missing in capsys.readouterr().err
    assert not (run_dir / "root.json").exists()


def test_frame_count_mismatch_is_a_clear_error(run_dir, capsys):
    doc = json.loads((run_dir / "cameras.json").read_text())
    doc["frames"] = doc["frames"][:-1]
    (run_dir / "cameras.json").write_text(json.dumps(doc))
    before = (run_dir / "skeleton.json").read_bytes()
    assert main(["root", str(run_dir)]) == 2
    assert "cameras.json" in capsys.readouterr().err
    assert not (run_dir / "root.json").exists()
    assert (run_dir / "skeleton.json").read_bytes() == before
    assert not (run_dir / "cameras_metric.json").exists() and not (run_dir / "skeleton_fitted.json").exists()


def test_keypoints_where_the_camera_is_null_are_refused(run_dir, capsys):
    doc = json.loads((run_dir / "cameras.json").read_text())
    doc["frames"][5]["T_cam_world"] = None
    (run_dir / "cameras.json").write_text(json.dumps(doc))
    assert main(["root", str(run_dir)]) == 2
    err = capsys.readouterr().err
    assert "cameras.json: frames[5].T_cam_world: null" in err and "keypoints2d.json" in err
    assert not (run_dir / "root.json").exists()



def test_bad_height_is_a_clear_error(run_dir, capsys):
    assert main(["root", str(run_dir), "--height-m", "17"]) == 2
    assert "--height-m" in capsys.readouterr().err


def test_bad_lean_weight_and_prior_file_are_clear_errors(run_dir, capsys, tmp_path):
    assert main(["root", str(run_dir), "--lean-weight", "-1"]) == 2
    assert "--lean-weight" in capsys.readouterr().err
    bad = tmp_path / "nope.npz"
    assert main(["root", str(run_dir), "--prior-file", str(bad)]) == 2
    assert str(bad) in capsys.readouterr().err
    assert not (run_dir / "root.json").exists()


def test_tilt_prior_is_recorded(run_dir):
    # the sample's cameras are metric with their up: the tilt's prior uses it, and says so
    assert json.loads((run_dir / "cameras.json").read_text()).get("up_world") is not None
    assert main(["root", str(run_dir)]) == 0
    diag = json.loads((run_dir / "root.json").read_text())["diagnostics"]
    assert diag["up_source"] == "given" and diag["lean_prior_up"] == "cameras"
    assert main(["root", str(run_dir), "--lean-weight", "0"]) == 0
    assert json.loads((run_dir / "root.json").read_text())["diagnostics"]["lean_prior_up"] is None


def test_stationary_up_from_the_frames_vertical_lines(tmp_path):
    """The root stage's up for a still camera: from RUN/frames's vertical lines (Pose2Sim's cam02 and its
    calibration), recorded as such, instead of the leaning mean spine."""
    import cv2

    from artraj.core.camera import CameraTrack
    from artraj.core.skeleton import JOINTS
    from artraj.core.tracks import Keypoints2D
    from artraj.pipeline.pose2sim import read_qca
    from artraj.pipeline.root import up_from_lines

    data = TEST_DATA / "real"
    cam = {c.name: c for c in read_qca(data / "pose2sim_Calib.qca.txt")}["cam02"]
    frames = tmp_path / "frames"
    frames.mkdir()
    cap = cv2.VideoCapture(str(data / "pose2sim_cam02.mp4"))
    for i in range(3):
        ok, img = cap.read()
        assert ok
        cv2.imwrite(str(frames / f"{i:06d}.jpg"), img)
    F = 3
    # keypoints spanning the two people: their box is left out of the line search
    px = np.tile(np.linspace([250, 250], [1000, 1450], len(JOINTS))[None], (F, 1, 1))
    kp = Keypoints2D(px, np.full((F, len(JOINTS)), 0.9), (1088, 1920), 60.0)
    cams = CameraTrack(cam.intrinsics, np.broadcast_to(np.eye(4), (F, 4, 4)).copy(), "unknown")
    spine_like = np.array([0.0, -0.9, -0.44])  # a rough up, 25 degrees or so from the truth
    up, est = up_from_lines(tmp_path, cams, kp, spine_like / np.linalg.norm(spine_like))
    assert up is not None and est.segments >= 12
    truth = cam.R_cam_world @ np.array([0.0, 0.0, 1.0])
    assert np.degrees(np.arccos(np.clip(up @ truth, -1, 1))) < 4.0
    # no frames: no answer (the stage then keeps the spine's up and says so)
    assert up_from_lines(tmp_path / "elsewhere", cams, kp, spine_like)[0] is None


def test_scale_given_twice_and_disagreeing_is_warned(run_dir, caplog):
    # the sample's legs (0.41 + 0.39 m) are a 1.63 m person's
    with caplog.at_level("WARNING"):
        assert main(["root", str(run_dir), "--height-m", "1.65"]) == 0
    assert "given twice" not in caplog.text
    caplog.clear()
    with caplog.at_level("WARNING"):
        assert main(["root", str(run_dir), "--height-m", "1.90"]) == 0
    assert "given twice" in caplog.text and "1.90" in caplog.text and "1.63" in caplog.text
    d = read_motion(run_dir / "root.json").diagnostics
    assert d["height"]["source"] == "skeleton.json"


def test_height_not_given_is_assumed_with_its_uncertainty(run_dir):
    (run_dir / "skeleton.json").unlink()
    assert main(["root", str(run_dir)]) == 0
    h = read_motion(run_dir / "root.json").diagnostics["height"]
    assert h["source"] == "assumed" and h["value_m"] == 1.70 and 0.04 < h["sd_m"] / h["value_m"] < 0.07
    assert main(["root", str(run_dir), "--height-m", "1.80"]) == 0
    assert read_motion(run_dir / "root.json").diagnostics["height"] == {"source": "given", "value_m": 1.8}
