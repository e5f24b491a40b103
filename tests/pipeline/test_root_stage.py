"""``artraj root``: files in and out, re-running, bad input."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from pipeline.cli import main
from pipeline.formats import read_cameras, read_motion, read_skeleton

SAMPLE = Path(__file__).resolve().parents[2] / "data_samples" / "walk_orbit90_synth"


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
    assert main(["root", str(run_dir)]) == 0
    root = read_motion(run_dir / "root.json")
    truth = read_motion(run_dir / "truth" / "motion.json").subset(root.joints)
    cams = read_cameras(run_dir / "cameras.json")
    dist = np.median(np.linalg.norm(truth.joint("pelvis") - cams.centers_world(), axis=1))
    err = np.linalg.norm(root.positions_world - truth.positions_world, axis=-1)
    assert np.median(err) / dist < 0.03
    assert root.diagnostics["scale"]["method"] == "given"
    assert not (run_dir / "cameras_sfm.json").exists()  # nothing to convert


def test_rerun_starts_from_the_camera_stage_output(run_dir):
    _to_unknown_units(run_dir / "cameras.json", 0.5)
    original = (run_dir / "cameras.json").read_bytes()
    assert main(["root", str(run_dir)]) == 0
    assert (run_dir / "cameras_sfm.json").read_bytes() == original
    first = json.loads((run_dir / "root.json").read_text())
    cams = read_cameras(run_dir / "cameras.json")
    assert cams.units == "m" and cams.up_world is not None
    scale = first["diagnostics"]["scale"]["value"]
    sfm = read_cameras(run_dir / "cameras_sfm.json")
    np.testing.assert_allclose(cams.centers_world(), sfm.centers_world() * scale, atol=1e-5)
    skel = read_skeleton(run_dir / "skeleton.json")
    assert np.isfinite(skel.lengths_m[1:]).all()
    assert main(["root", str(run_dir)]) == 0
    second = json.loads((run_dir / "root.json").read_text())
    assert second["diagnostics"]["cameras_source"] == "cameras_sfm.json"
    assert second["diagnostics"]["scale"]["value"] == pytest.approx(scale, rel=1e-6)
    assert second["frames"] == first["frames"]


def test_given_lengths_are_kept(run_dir):
    before = read_skeleton(run_dir / "skeleton.json").lengths_m
    assert main(["root", str(run_dir)]) == 0
    after = read_skeleton(run_dir / "skeleton.json").lengths_m
    known = np.isfinite(before)
    np.testing.assert_allclose(after[known], before[known], atol=1e-6)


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


def test_bad_height_is_a_clear_error(run_dir, capsys):
    assert main(["root", str(run_dir), "--height-m", "17"]) == 2
    assert "--height-m" in capsys.readouterr().err
