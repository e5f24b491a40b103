"""``artraj batch`` with real Ray on this machine: runs, skips, failures, records and bad input.

One local Ray session is shared by the module (Ray takes seconds to start on
this 2-core machine); the inputs are 40-frame cuts of the shipped
walk_tripod sample (a still camera: about 15 s a run).
"""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path

import pytest

from artraj.pipeline.cli import main
from tests.paths import SAMPLES

pytestmark = pytest.mark.slow  # whole pipeline runs on local Ray

SAMPLES = SAMPLES
FRAMES = 40


@pytest.fixture(scope="module")
def ray_session():
    import ray

    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


@pytest.fixture(scope="module")
def short_clip(tmp_path_factory) -> Path:
    """walk_tripod's first FRAMES frames: video, keypoints and intrinsics."""
    import cv2

    src, dst = SAMPLES / "walk_tripod", tmp_path_factory.mktemp("clip") / "walk_tripod_40"
    dst.mkdir()
    shutil.copy(src / "intrinsics.json", dst)
    kp = json.loads((src / "keypoints2d.json").read_text())
    kp["frames"] = kp["frames"][:FRAMES]
    (dst / "keypoints2d.json").write_text(json.dumps(kp))
    cap, writer = cv2.VideoCapture(str(src / "video.mp4")), None
    for _ in range(FRAMES):
        ok, image = cap.read()
        assert ok
        if writer is None:
            writer = cv2.VideoWriter(str(dst / "video.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 30.0,
                                     (image.shape[1], image.shape[0]))
        writer.write(image)
    writer.release()
    cap.release()
    return dst


def _records(runs: Path) -> dict[str, dict]:
    doc = json.loads((runs / "batch.json").read_text())
    assert doc["format"] == "artraj.batch/1"
    return {r["name"]: r for r in doc["runs"]}


def test_runs_skips_and_reports_each_input(ray_session, short_clip, tmp_path, capsys):
    inputs, runs = tmp_path / "inputs", tmp_path / "runs"
    for name in ("a", "b", "broken"):
        shutil.copytree(short_clip, inputs / name)
    kp_path = inputs / "broken" / "keypoints2d.json"
    kp = json.loads(kp_path.read_text())
    kp["frames"][3]["points"][0][0] = 1e300  # a pelvis x no image has
    kp_path.write_text(json.dumps(kp))
    (inputs / "nothing").mkdir()  # nothing usable: no video, no frames
    (inputs / "nothing" / "notes.txt").write_text("no video here\n")
    (inputs / "README.md").write_text("not an input\n")

    assert main(["batch", str(inputs), "--out", str(runs)]) == 1
    out = capsys.readouterr()
    assert "Traceback" not in out.out + out.err
    rec = _records(runs)
    assert sorted(rec) == ["a", "b", "broken", "nothing"]  # README.md is not an input
    for name in ("a", "b"):
        r = rec[name]
        assert r["status"] == "done" and r["exit_code"] == 0 and r["error"] == ""
        assert (runs / name / "motion.json").is_file() and (runs / name / "export" / "report.html").is_file()
        assert r["numbers"]["frames"] == FRAMES and r["numbers"]["cameras_placed"] == FRAMES
        assert 0 < r["numbers"]["torso_reprojection_px"] < 10  # 2 px keypoint noise: a few px
        assert r["seconds"] > 1 and r["stages_run"][0] == "prepare"
    # the failing input is named, with its own stage's message; the unusable one is reported, not run
    assert rec["broken"]["status"] == "bad input" and rec["broken"]["exit_code"] == 2
    assert "keypoints2d.json" in rec["broken"]["error"] and "frames[3]" in rec["broken"]["error"]
    assert rec["nothing"]["status"] == "bad input" and "no video" in rec["nothing"]["error"]
    assert rec["nothing"]["seconds"] is None
    # progress as inputs finish, then the table
    assert out.out.count("] a: done in") == 1 and out.out.count("] broken: bad input") == 1
    assert "failed: broken, nothing" in out.out
    index = (runs / "index.html").read_text()
    assert 'href="a/export/report.html"' in index and 'href="b/export/report.html"' in index
    assert 'href="broken/' not in index and "40 frames" in index
    assert "Traceback" not in (runs / ".batch" / "broken.log").read_text()

    # RUNS/a is `artraj run`'s run folder: a run on it with the batch's settings has nothing to do
    assert main(["run", str(inputs / "a"), "--out", str(runs / "a"), "--set", "cameras.threads=1"]) == 0
    assert " ran " not in capsys.readouterr().out

    # second call: the finished runs are skipped by their stamps, the unusable input is still reported
    state = (runs / "a" / ".artraj" / "state.json").stat().st_mtime_ns
    shutil.rmtree(inputs / "broken")
    t0 = time.perf_counter()
    assert main(["batch", str(inputs), "--out", str(runs)]) == 1
    assert time.perf_counter() - t0 < 15
    rec = _records(runs)
    assert [rec[n]["status"] for n in ("a", "b", "nothing")] == ["up to date", "up to date", "bad input"]
    assert rec["a"]["seconds"] is None and rec["a"]["numbers"]["frames"] == FRAMES
    assert (runs / "a" / ".artraj" / "state.json").stat().st_mtime_ns == state
    capsys.readouterr()

    # everything up to date: exit 0; another option makes the runs stale again (stamps, not file ages)
    shutil.rmtree(inputs / "nothing")
    assert main(["batch", str(inputs), "--out", str(runs)]) == 0
    from artraj.pipeline.runner import pending_stages, resolve_config

    assert pending_stages(inputs / "a", runs / "a", resolve_config(None, ["cameras.threads=1"])) == []
    assert pending_stages(inputs / "a", runs / "a", resolve_config(None, ["cameras.threads=2"])) == [
        "cameras", "root", "limbs", "smooth", "export", "report"]


def test_error_line_names_the_failing_stage_and_its_message():
    from artraj.pipeline.batch import error_line

    log = """artraj run: stage frames
frames: wrote 150 of 150 frames (stride 1) to runs/clip3/frames
artraj run: stage cameras
artraj cameras: error: runs/clip3/intrinsics.json: intrinsics for a 1000x540 image, but runs/clip3/keypoints2d.json: image_size 960x540 has another aspect ratio; expected intrinsics of the keypoints' images
artraj run: stage cameras failed: exit 2 (its message is above); outputs of earlier stages are kept in runs/clip3; fix it and run again to resume here
"""
    assert error_line(log) == ("stage cameras: artraj cameras: error: runs/clip3/intrinsics.json: intrinsics for a "
                               "1000x540 image, but runs/clip3/keypoints2d.json: image_size 960x540 has another "
                               "aspect ratio; expected intrinsics of the keypoints' images")
    assert error_line("Traceback (most recent call last):\n  ...\nZeroDivisionError: division by zero\n") == (
        "ZeroDivisionError: division by zero")  # a bug: its last line, not a made-up message
    assert error_line("") == "no output"


def test_empty_inputs_is_one_clear_line(tmp_path, capsys):
    (tmp_path / "inputs").mkdir()
    (tmp_path / "inputs" / "notes.txt").write_text("nothing to run\n")
    assert main(["batch", str(tmp_path / "inputs"), "--out", str(tmp_path / "runs")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "no inputs" in err and str(tmp_path / "inputs") in err


def test_one_input_folder_given_as_inputs_is_refused(tmp_path, capsys):
    assert main(["batch", str(SAMPLES / "walk_tripod"), "--out", str(tmp_path / "runs")]) == 2
    assert "looks like one input" in capsys.readouterr().err


def test_unreachable_address_fails_fast_naming_it(short_clip, tmp_path, capsys):
    inputs = tmp_path / "inputs"
    shutil.copytree(short_clip, inputs / "a")
    t0 = time.perf_counter()
    code = main(["batch", str(inputs), "--out", str(tmp_path / "runs"), "--address", "ray://127.0.0.1:1"])
    seconds = time.perf_counter() - t0
    err = capsys.readouterr().err.strip()
    assert code == 2 and seconds < 30
    assert err.count("\n") == 0 and "ray://127.0.0.1:1" in err and "Traceback" not in err
    assert _records(tmp_path / "runs")["a"]["status"] == "not run"
    assert not (tmp_path / "runs" / "a").exists()  # nothing started


def test_task_larger_than_any_node_is_refused(ray_session, short_clip, tmp_path, capsys):
    shutil.copytree(short_clip, tmp_path / "inputs" / "a")
    assert main(["batch", str(tmp_path / "inputs"), "--out", str(tmp_path / "runs"), "--cpus-per-task", "3"]) == 2
    assert "no node has that much" in capsys.readouterr().err  # instead of a task waiting forever
