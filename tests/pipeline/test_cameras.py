"""``artraj frames`` and ``artraj cameras``: extraction, SfM on rendered frames against the truth, bad input."""


from pathlib import Path

import cv2
import numpy as np
import pytest

from artraj.pipeline.cli import main
from artraj.pipeline.formats import read_cameras, read_keypoints2d
from artraj.pipeline.frames import list_frames
from artraj.sfm.evaluate import pose_errors
from artraj.sfm.mask import person_masks
from tests.paths import WALK_CLIP

pytestmark = pytest.mark.slow  # pycolmap on rendered videos

WALK = WALK_CLIP


def _render(out: Path, camera: str, frames: int, size: str = "480x270") -> Path:
    code = main(["render", str(WALK), "--camera", camera, "--frames", str(frames), "--start", "30", "--size", size,
                 "--seed", "1", "--out", str(out)])
    assert code == 0
    return out


@pytest.fixture(scope="module")
def orbit(tmp_path_factory):
    """A hand-held orbit, 24 frames at 480x270, and the camera stage run on it."""
    run = _render(tmp_path_factory.mktemp("cam") / "orbit", "orbit90", 24)
    assert main(["cameras", str(run), "--max-features", "1500"]) == 0
    return run


def test_orbit_against_truth(orbit):
    est = read_cameras(orbit / "cameras.json")
    truth = read_cameras(orbit / "truth" / "cameras.json")
    diag = __import__("json").loads((orbit / "cameras.json").read_text())["diagnostics"]
    assert diag["mode"] == "sfm" and not diag["motion_check"]["stationary"]
    assert est.units == "unknown" and est.n_frames == 24 and est.valid.all()
    assert diag["registered"] >= 23  # COLMAP itself places (nearly) every frame
    e = pose_errors(est, truth)
    assert e.median_rotation_deg < 0.5, e.rotation_deg
    assert e.median_center_rel < 0.02, e.center_rel
    # intrinsics.json is given and kept fixed
    assert np.allclose(est.intrinsics.K, truth.intrinsics.K, atol=1e-6)
    assert (orbit / "sfm" / "model" / "images.bin").exists() and not (orbit / "sfm" / "database.db").exists()
    assert len(list((orbit / "sfm" / "masks").glob("*.png"))) == 24


def test_orbit_with_estimated_intrinsics(orbit, tmp_path):
    """No intrinsics.json: one shared camera from a prior focal length, refined by COLMAP."""
    run = tmp_path / "run"
    run.mkdir()
    for name in ("keypoints2d.json", "frames"):
        (run / name).symlink_to(orbit / name)
    assert main(["cameras", str(run), "--mode", "sfm", "--max-features", "1500"]) == 0
    est = read_cameras(run / "cameras.json")
    truth = read_cameras(orbit / "truth" / "cameras.json")
    f_true, f_prior = truth.intrinsics.K[0, 0], 1.2 * 480
    # 24 frames with a 40 degree field of view pin the focal length down to a few percent (2-5% seen),
    # from COLMAP's prior 12% off
    assert abs(est.intrinsics.K[0, 0] - f_true) / f_true < 0.08 < abs(f_prior - f_true) / f_true
    e = pose_errors(est, truth)
    assert e.median_rotation_deg < 1.0 and e.median_center_rel < 0.03


def test_person_mask_covers_the_rendered_person(orbit):
    kp = read_keypoints2d(orbit / "keypoints2d.json")
    covered, area = [], []
    for f, mask in enumerate(person_masks(kp, list(range(kp.n_frames)), kp.image_size)):
        person = cv2.imread(str(orbit / "truth" / "masks" / f"{f:06d}.png"), cv2.IMREAD_GRAYSCALE) > 0
        covered.append((mask[person] == 0).mean())
        area.append((mask == 0).sum() / max(person.sum(), 1))
    assert np.median(covered) > 0.98 and min(covered) > 0.85
    assert np.median(area) < 4.0  # and it does not hide the whole scene


def test_stationary_camera_gets_one_pose(tmp_path):
    run = _render(tmp_path / "still", "stationary_near", 16)
    assert main(["cameras", str(run)]) == 0
    cams = read_cameras(run / "cameras.json")
    diag = __import__("json").loads((run / "cameras.json").read_text())["diagnostics"]
    assert diag["mode"] == "stationary" and diag["motion_check"]["stationary"]
    assert np.allclose(cams.T_cam_world, np.eye(4)) and cams.units == "unknown"
    assert not (run / "sfm" / "model").exists() and (run / "sfm" / "masks").is_dir()


def _video(path: Path, n: int, size=(160, 120)) -> None:
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 30, size)
    rng = np.random.default_rng(0)
    for i in range(n):
        img = rng.integers(0, 255, (size[1], size[0], 3), dtype=np.uint8)
        cv2.putText(img, str(i), (20, 80), cv2.FONT_HERSHEY_SIMPLEX, 2, (255, 255, 255), 4)
        w.write(img)
    w.release()


def test_frames_stride_and_max_size(tmp_path):
    _video(tmp_path / "video.mp4", 10)
    assert main(["frames", str(tmp_path), "--stride", "3", "--max-size", "80"]) == 0
    frames = list_frames(tmp_path / "frames")
    assert [i for i, _ in frames] == [0, 3, 6, 9]
    assert cv2.imread(str(frames[0][1])).shape == (60, 80, 3)
    assert main(["frames", str(tmp_path)]) == 0  # re-extraction replaces the folder
    assert [i for i, _ in list_frames(tmp_path / "frames")] == list(range(10))


def _nothing_written(run: Path) -> None:
    assert not (run / "cameras.json").exists() and not (run / "sfm").exists()
    assert not [p for p in run.iterdir() if p.name.startswith(".")]  # no temporary leftovers


def test_unreadable_video(tmp_path, capsys):
    (tmp_path / "video.mp4").write_bytes(b"not a video at all" * 100)
    assert main(["cameras", str(tmp_path)]) == 2
    assert "video.mp4" in capsys.readouterr().err
    _nothing_written(tmp_path)
    assert not (tmp_path / "frames").exists()


def test_mixed_frame_sizes(tmp_path, capsys):
    (tmp_path / "frames").mkdir()
    cv2.imwrite(str(tmp_path / "frames" / "000000.jpg"), np.zeros((48, 64, 3), np.uint8))
    cv2.imwrite(str(tmp_path / "frames" / "000001.jpg"), np.zeros((48, 80, 3), np.uint8))
    assert main(["cameras", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "000001.jpg: 80x48 pixels" in err and "one size" in err
    _nothing_written(tmp_path)


@pytest.mark.parametrize("features, words", [("tracks", "too little texture"), ("sift", "too few features")])
def test_too_little_texture(tmp_path, capsys, features, words):
    (tmp_path / "frames").mkdir()
    for i in range(12):  # smooth gradients: next to no corners or SIFT keypoints
        img = np.tile(np.linspace(0, 255, 160, dtype=np.uint8), (120, 1)) // 2 + 2 * i
        cv2.imwrite(str(tmp_path / "frames" / f"{i:06d}.jpg"), cv2.merge([img, img, img]))
    assert main(["cameras", str(tmp_path), "--mode", "sfm", "--features", features]) == 2
    err = capsys.readouterr().err
    assert words in err and "--mode stationary" in err and "cameras.json" in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    _nothing_written(tmp_path)


def test_model_covering_under_half_the_frames(tmp_path, capsys):
    """10 frames of a textured scene, then 12 unrelated textures that match nothing: the model has 10 of 22."""
    from tests.sfm.planes_scene import camera_path, planes, render, texture

    rng = np.random.default_rng(0)
    scene, cams = planes(rng), camera_path(10, 320, 180, slide_m=2.5)
    (tmp_path / "frames").mkdir()
    for i in range(22):
        img = render(cams, scene, i) if i < 10 else texture(rng, 320)[:180]
        cv2.imwrite(str(tmp_path / "frames" / f"{i:06d}.jpg"), img)
    assert main(["cameras", str(tmp_path), "--mode", "sfm", "--max-features", "1000"]) == 2
    err = capsys.readouterr().err
    assert "10 of 22 frames registered" in err and "at least half" in err
    assert "not registered: 10-21" in err  # the frames are named, not hidden
    _nothing_written(tmp_path)


JUMPS = WALK.parent / "cmu01_01_playground_jumps.amc"


def test_walkby_past_a_jumping_subject(tmp_path):
    """A large, fast subject (CMU 01_01's forward jumps) passed by a walking camera: every frame registered."""
    run = tmp_path / "jumps"
    assert main(["render", str(JUMPS), "--camera", "walkby", "--frames", "40", "--start", "30", "--size", "480x270",
                 "--seed", "2", "--out", str(run)]) == 0
    assert main(["cameras", str(run)]) == 0
    est, truth = read_cameras(run / "cameras.json"), read_cameras(run / "truth" / "cameras.json")
    diag = __import__("json").loads((run / "cameras.json").read_text())["diagnostics"]
    assert diag["features"] == "tracks" and diag["registered"] == 40 and diag["not_registered"] == []
    assert 8 <= len(diag["keyframes"]) < 40  # the others were registered against the keyframes' map
    e = pose_errors(est, truth)
    assert e.median_rotation_deg < 0.2 and e.median_center_rel < 0.01, (e.median_rotation_deg, e.median_center_rel)


@pytest.mark.parametrize("flag", ["--max-features", "--overlap"])
def test_non_positive_counts(tmp_path, capsys, flag):
    (tmp_path / "frames").mkdir()
    assert main(["cameras", str(tmp_path), flag, "0"]) == 2
    err = capsys.readouterr().err
    assert f"{flag} 0: expected a positive integer" in err and len(err.strip().splitlines()) == 1
