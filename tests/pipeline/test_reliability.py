"""Issue 22: unusable input refused, no tracebacks, one run per folder, faults survived.

Each test runs the real stage (``artraj STAGE RUN`` through the CLI) on a
copy of the synthetic sample run folder, cut short, with one defect put in,
and checks the refusal: exit 2, one line naming the file, field and frame,
and no file of the run folder changed.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any, Callable

import cv2
import numpy as np
import pytest

from pipeline.cli import main

from .synth_sample import copy_sample

N_FRAMES = 20


def snapshot(folder: Path) -> dict[str, str]:
    """{relative path: sha256} of every file under ``folder``."""
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def edit(path: Path, change: Callable[[dict], Any]) -> None:
    doc = json.loads(path.read_text())
    change(doc)
    path.write_text(json.dumps(doc))


def refused(capsys, run: Path, argv: list[str], *parts: str) -> str:
    """Run ``artraj argv``; assert exit 2, one error line holding ``parts``, and ``run`` unchanged."""
    before = snapshot(run)
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.startswith(f"artraj {argv[0]}: error:")]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    for part in parts:
        assert part in lines[0], f"{part!r} not in {lines[0]!r}"
    assert snapshot(run) == before
    return lines[0]


@pytest.fixture
def run(tmp_path) -> Path:
    """The synthetic sample's run folder (keypoints, cameras in metres, root, skeleton), 20 frames."""
    return copy_sample(tmp_path / "run", N_FRAMES)


def first_seen(doc: dict, frame: int, joint: str) -> int:
    j = doc["joints"].index(joint)
    assert doc["frames"][frame]["points"][j] is not None
    return j


# --- 1. output invented from unusable input --------------------------------


def test_limbs_refuses_keypoints_that_are_all_null(run, capsys):
    def all_null(doc):
        for frame in doc["frames"]:
            frame["points"] = [None] * len(doc["joints"])

    edit(run / "keypoints2d.json", all_null)
    refused(capsys, run, ["limbs", str(run)], f"{run / 'keypoints2d.json'}: joints ['head', 'l_elbow'",
            "seen in none of the 20 frames")
    assert not (run / "motion.json").exists()


def test_limbs_refuses_a_limb_joint_never_seen(run, capsys):
    def no_wrist(doc):
        j = doc["joints"].index("r_wrist")
        for frame in doc["frames"]:
            frame["points"][j] = None

    edit(run / "keypoints2d.json", no_wrist)
    refused(capsys, run, ["limbs", str(run)], "joints ['r_wrist'] are seen in none of the 20 frames")


def test_cameras_refuse_frames_that_stop_before_the_keypoints(run, capsys):
    """18 images (what decodes of a damaged video) against 20 frames of keypoints: no poses made up for 18, 19."""
    (run / "frames").mkdir()
    for i in range(18):
        cv2.imwrite(str(run / "frames" / f"{i:06d}.jpg"), np.full((54, 96, 3), 128, np.uint8))
    refused(capsys, run, ["cameras", str(run)], f"{run / 'frames'}: images of frames 0..17 (18 images)",
            "keypoints2d.json has 20 frames (0..19)")


def test_cameras_refuse_a_video_shorter_than_the_keypoints(run, capsys):
    """A video of 12 frames (whole as far as OpenCV knows) against 20 frames of keypoints."""
    w = cv2.VideoWriter(str(run / "video.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 30, (96, 54))
    for i in range(12):
        w.write(np.full((54, 96, 3), 10 * i, np.uint8))
    w.release()
    (run / "cameras.json").unlink()
    before = snapshot(run)
    capsys.readouterr()
    assert main(["cameras", str(run)]) == 2
    err = capsys.readouterr().err
    assert "images of frames 0..11 (12 images)" in err and "has 20 frames (0..19)" in err, err
    assert not (run / "cameras.json").exists() and not (run / "sfm").exists()
    after = snapshot(run)
    assert {k: v for k, v in after.items() if not k.startswith("frames/")} == before  # only the frames, as decoded


def test_keypoints_far_outside_the_image_are_refused(run, capsys):
    def far(doc):
        doc["frames"][5]["points"][first_seen(doc, 5, "l_wrist")][0] = 960 + 5000.0

    edit(run / "keypoints2d.json", far)
    refused(capsys, run, ["limbs", str(run)], "keypoints2d.json: frames[5].points[9][0] (l_wrist): x = 5960 px",
            "expected -960 to 1920 px")


def test_image_size_disagreeing_with_the_cameras_is_refused(run, capsys):
    edit(run / "keypoints2d.json", lambda d: d.__setitem__("image_size", [1920, 1080]))
    for stage in ("root", "limbs"):
        refused(capsys, run, [stage, str(run)], "keypoints2d.json: image_size 1920x1080",
                "cameras.json: intrinsics are for a 960x540 image")


def test_intrinsics_of_another_aspect_ratio_are_refused(run, capsys):
    edit(run / "intrinsics.json", lambda d: d["intrinsics"].__setitem__("height", 720))
    (run / "cameras.json").unlink()
    refused(capsys, run, ["cameras", str(run)], "intrinsics.json: intrinsics for a 960x720 image",
            "image_size 960x540 has another aspect ratio")


def test_root_in_unknown_units_beside_metric_cameras_is_refused(run, capsys):
    edit(run / "root.json", lambda d: d.__setitem__("units", "unknown"))
    refused(capsys, run, ["limbs", str(run)], "root.json: units: 'unknown', expected 'm'")


# --- 2. values the readers accepted, then tracebacks -------------------------


@pytest.mark.parametrize("stage, value, axis", [("limbs", 1e300, 0), ("root", 1e300, 1), ("cameras", 1e12, 0),
                                                ("smooth", -1e12, 1)])
def test_keypoint_at_an_absurd_pixel_is_refused_by_every_stage(run, capsys, stage, value, axis):
    if stage == "cameras":
        (run / "cameras.json").unlink()
    if stage == "smooth":
        assert main(["limbs", str(run)]) == 0

    def absurd(doc):
        doc["frames"][7]["points"][first_seen(doc, 7, "r_knee")][axis] = value

    edit(run / "keypoints2d.json", absurd)
    refused(capsys, run, [stage, str(run)], f"keypoints2d.json: frames[7].points[12][{axis}] (r_knee): "
                                            f"{'xy'[axis]} = {value:g} px")


@pytest.mark.parametrize("length", [1e-300, 1e300, 0.001, 3.0])
def test_bone_length_out_of_range_is_refused(run, capsys, length):
    edit(run / "skeleton.json", lambda d: d["joints"][9].__setitem__("length_m", length))
    refused(capsys, run, ["limbs", str(run)], f"skeleton.json: joints[9].length_m (l_wrist): {length:g} m",
            "expected 0.02 m to 1.5 m")


def test_height_out_of_range_is_refused(run, capsys):
    for stage in ("root", "limbs"):
        refused(capsys, run, [stage, str(run), "--height-m", "1e300"], "--height-m 1e+300", "0.5 to 2.5")


def test_root_stage_on_1e300_coordinates_names_the_field(run, capsys):
    """Was: "must not contain infs or NaNs" from deep inside the solver."""
    edit(run / "cameras.json", lambda d: d["frames"][4]["T_cam_world"][2].__setitem__(3, 1e300))
    line = refused(capsys, run, ["root", str(run)], "cameras.json: frames[4].T_cam_world[2][3]: 1e+300 m",
                   "expected -100000 m to 100000 m")
    assert "infs or NaNs" not in line
