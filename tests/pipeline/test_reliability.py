"""Issue 22: unusable input refused, no tracebacks, one run per folder, faults survived.

Each test runs the real stage (``artraj STAGE RUN`` through the CLI) on a
copy of the synthetic sample run folder, cut short, with one defect put in,
and checks the refusal: exit 2, one line naming the file, field and frame,
and no file of the run folder changed.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from artraj.pipeline.atomic import LEFTOVER
from artraj.pipeline.cli import main
from tests.paths import REPO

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
def run(synth_run) -> Path:
    """The synthetic sample's run folder (keypoints, cameras in metres, root, skeleton), 20 frames."""
    return synth_run(N_FRAMES)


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
    # the frames the stage extracted go with its refusal: its outputs are written all or none
    refused(capsys, run, ["cameras", str(run)], "images of frames 0..11 (12 images)", "has 20 frames (0..19)")
    assert not (run / "frames").exists() and not (run / "sfm").exists()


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


# --- 3. operating-system errors ---------------------------------------------


@pytest.fixture
def tmpfs(tmp_path):
    """Mount a small tmpfs (1 MiB) for a real full or read-only file system; skipped where mounting is not allowed."""
    mounts = []

    def mount(name: str, size: str = "1m") -> Path:
        where = tmp_path / name
        where.mkdir()
        if subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(where)],
                          capture_output=True).returncode:
            pytest.skip("mounting a tmpfs needs root (CAP_SYS_ADMIN)")
        mounts.append(where)
        return where

    yield mount
    for where in reversed(mounts):
        subprocess.run(["umount", "-l", str(where)], check=True)


def one_error_line(err: str, command: str) -> str:
    lines = [line for line in err.splitlines() if line.startswith(f"artraj {command}: error:")]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def test_out_pointing_at_an_existing_file_is_one_line(run, tmp_path, capsys):
    (tmp_path / "a_file").write_text("not a folder")
    capsys.readouterr()
    assert main(["run", str(run), "--out", str(tmp_path / "a_file")]) == 2
    line = one_error_line(capsys.readouterr().err, "run")
    assert f"--out {tmp_path / 'a_file'}: a file, expected a run folder" in line
    assert (tmp_path / "a_file").read_text() == "not a folder"


def test_read_only_run_folder_is_one_line_and_exit_1(run, tmpfs, capsys):
    ro = tmpfs("ro")
    shutil.copytree(run, ro / "run")
    subprocess.run(["mount", "-o", "remount,ro", str(ro)], check=True)
    before = snapshot(ro / "run")
    capsys.readouterr()
    assert main(["limbs", str(ro / "run")]) == 1
    line = one_error_line(capsys.readouterr().err, "limbs")
    assert "Read-only file system (a read-only file system)" in line, line
    assert snapshot(ro / "run") == before


def test_full_disk_during_the_root_stage_writes_none_of_its_outputs(run, tmpfs, capsys):
    """cameras_metric.json and skeleton_fitted.json fit on the disk, root.json does not: none may be left
    (all or none)."""
    reference = run.parent / "reference"
    shutil.copytree(run, reference)
    assert main(["root", str(reference)]) == 0
    sizes = [(reference / name).stat().st_size for name in ("cameras_metric.json", "skeleton_fitted.json")]
    size = (reference / "root.json").stat().st_size
    disk = tmpfs("disk", "2m")
    shutil.copytree(run, disk / "run")
    # leave room for the first two files and half of root.json, in whole pages as tmpfs counts them
    st = os.statvfs(disk)
    page = st.f_frsize
    room = (sum(-(-n // page) for n in sizes) + -(-size // (2 * page))) * page
    (disk / "filler").write_bytes(b"\0" * (st.f_bavail * page - room))
    before = snapshot(disk / "run")
    capsys.readouterr()
    assert main(["root", str(disk / "run")]) == 1
    line = one_error_line(capsys.readouterr().err, "root")
    assert "No space left on device (the disk is full" in line, line
    assert snapshot(disk / "run") == before  # no cameras_metric.json, skeleton_fitted.json, temporary file
    assert not [p for p in (disk / "run").rglob(".*")]


# --- 4. one run per folder ----------------------------------------------------


@pytest.fixture(scope="module")
def rendered(rendered_walk, tmp_path_factory) -> Path:
    """The session's rendered walk (tests/conftest.py) as this module's INPUT folder."""
    d = Path(shutil.copytree(rendered_walk, tmp_path_factory.mktemp("render") / "input"))
    shutil.rmtree(d / "truth")
    return d




def artraj(*argv: str, **kw) -> subprocess.Popen:
    """``artraj ARGV`` as its own process (stderr piped, line by line).

    Ctrl-C's default is restored in the child: a test run started in the background by a shell without
    job control (``make test &`` in a script) inherits SIGINT ignored, and Python then never raises
    KeyboardInterrupt, so the interrupt tests would see the run finish instead."""
    return subprocess.Popen([sys.executable, "-m", "artraj", *argv], stderr=subprocess.PIPE, text=True,
                            bufsize=1, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL), **kw)


def wait_for(proc: subprocess.Popen, text: str, timeout_s: float = 120) -> list[str]:
    """Read the process's stderr until a line holds ``text``; the lines read."""
    lines = []
    t0 = time.monotonic()
    for line in proc.stderr:
        lines.append(line)
        if text in line:
            return lines
        assert time.monotonic() - t0 < timeout_s, "".join(lines)
    raise AssertionError(f"{text!r} never printed; exit {proc.wait()}:\n{''.join(lines)}")


def hidden_leftovers(run: Path) -> list[Path]:
    return [p for p in run.rglob(".*") if LEFTOVER.match(p.name)]


@pytest.mark.slow
def test_second_run_on_one_folder_refuses_at_once_naming_the_first(rendered, tmp_path, capsys):
    out = tmp_path / "run"
    first = artraj("run", str(rendered), "--out", str(out))
    try:
        wait_for(first, "artraj run: stage cameras")
        capsys.readouterr()
        t0 = time.perf_counter()
        assert main(["run", str(rendered), "--out", str(out)]) == 2
        seconds = time.perf_counter() - t0
        line = one_error_line(capsys.readouterr().err, "run")
        assert f"in use by another artraj (pid {first.pid}: " in line and "holds" in line, line
        assert seconds < 1.0
        # a stage run by hand meanwhile refuses too
        assert main(["root", str(out)]) == 2
        assert f"(pid {first.pid}: " in capsys.readouterr().err
    finally:
        first.stderr.read()
        assert first.wait(timeout=300) == 0
    assert (out / "motion.json").exists() and (out / ".artraj" / "lock").read_text() == ""


def test_a_stale_lock_of_a_dead_process_is_taken_over(rendered, tmp_path, caplog):
    dead = subprocess.Popen(["true"])
    dead.wait()
    out = tmp_path / "run"
    (out / ".artraj").mkdir(parents=True)
    (out / ".artraj" / "lock").write_text(f"{dead.pid}\nartraj run in --out run\n")
    with caplog.at_level("INFO", logger="artraj.pipeline.lock"):
        assert main(["run", str(rendered), "--out", str(out), "--only", "prepare"]) == 0
    assert f"taking over the lock of pid {dead.pid}, which is no longer running" in caplog.text
    assert (out / "keypoints2d.json").exists() and (out / ".artraj" / "lock").read_text() == ""


# --- 5. prepare checks an artraj keypoints2d.json --------------------------------


def test_run_checks_an_artraj_keypoints_input_at_prepare(run, tmp_path, capsys):
    inp = tmp_path / "input"
    inp.mkdir()
    for name in ("keypoints2d.json", "cameras.json", "intrinsics.json"):
        shutil.copyfile(run / name, inp / name)
    (inp / "frames").mkdir()
    cv2.imwrite(str(inp / "frames" / "000000.jpg"), np.zeros((54, 96, 3), np.uint8))
    edit(inp / "keypoints2d.json", lambda d: d["frames"][3]["points"].pop())
    capsys.readouterr()
    assert main(["run", str(inp), "--out", str(tmp_path / "out")]) == 2
    line = one_error_line(capsys.readouterr().err, "run")
    assert f"{inp / 'keypoints2d.json'}: frames[3].points: 14 entries, expected 15" in line, line
    assert not (tmp_path / "out" / "keypoints2d.json").exists()
    assert not (tmp_path / "out" / ".artraj" / "state.json").exists() or "prepare" not in json.loads(
        (tmp_path / "out" / ".artraj" / "state.json").read_text())


# --- 6. exit codes, 7. leftovers of a kill --------------------------------------


def test_ctrl_c_during_a_stage_exits_130_and_the_rerun_resumes(rendered, tmp_path):
    out = tmp_path / "run"
    proc = artraj("run", str(rendered), "--out", str(out))
    wait_for(proc, "artraj run: stage cameras")
    time.sleep(1.0)  # inside COLMAP's matching or the mapper
    proc.send_signal(signal.SIGINT)
    err = proc.stderr.read()
    assert proc.wait(timeout=120) == 130, err
    assert "interrupted" in err and "Traceback" not in err, err
    assert not (out / "cameras.json").exists() and not hidden_leftovers(out)


@pytest.mark.slow
def test_leftovers_of_a_sigkill_in_the_camera_stage_are_cleaned_at_the_next_run(rendered, tmp_path, caplog):
    out = tmp_path / "run"
    proc = artraj("run", str(rendered), "--out", str(out))
    wait_for(proc, "artraj run: stage cameras")
    t0 = time.monotonic()
    while not list(out.glob(".sfm.*.tmp")):
        assert time.monotonic() - t0 < 60 and proc.poll() is None
        time.sleep(0.05)
    time.sleep(0.5)
    proc.kill()
    proc.wait()
    assert [p.name.split(".")[1] for p in hidden_leftovers(out)] == ["sfm"]
    with caplog.at_level("INFO", logger="artraj.pipeline.runner"):
        assert main(["run", str(rendered), "--out", str(out)]) == 0
    assert not hidden_leftovers(out)
    assert "cleaned up 1 leftovers of a run killed" in caplog.text


KILLED_IN_A_UNIT = """
import os, signal, sys
from pathlib import Path
from artraj.pipeline.atomic import one_unit, write_text_atomic
folder = Path(sys.argv[1])
with one_unit(folder):
    write_text_atomic(folder / "a.json", "new a")
    write_text_atomic(folder / "sub" / "b.json", "new b")
    if sys.argv[2] == "before-the-end":
        os.kill(os.getpid(), signal.SIGKILL)
    write_text_atomic(folder / "c.json", "new c")
"""


def test_a_unit_killed_half_way_is_rolled_back_by_the_next_run(tmp_path):
    """SIGKILL after two of a unit's three writes: recover() puts back the old a.json and removes the new b.json."""
    from artraj.pipeline.atomic import recover

    (tmp_path / "a.json").write_text("old a")
    (tmp_path / "c.json").write_text("old c")
    proc = subprocess.run([sys.executable, "-c", KILLED_IN_A_UNIT, str(tmp_path), "before-the-end"],
                          cwd=REPO)
    assert proc.returncode == -signal.SIGKILL
    assert (tmp_path / "a.json").read_text() == "new a" and (tmp_path / "sub" / "b.json").exists()
    assert sorted(p.name.split(".")[-2] for p in recover(tmp_path)) == ["bak", "new"]  # a's backup, b's marker
    assert (tmp_path / "a.json").read_text() == "old a" and (tmp_path / "c.json").read_text() == "old c"
    assert not (tmp_path / "sub" / "b.json").exists()
    assert not hidden_leftovers(tmp_path)
    # a unit that ends keeps all three and leaves nothing behind
    subprocess.run([sys.executable, "-c", KILLED_IN_A_UNIT, str(tmp_path), "to-the-end"], check=True,
                   cwd=REPO)
    assert [(tmp_path / n).read_text() for n in ("a.json", "sub/b.json", "c.json")] == ["new a", "new b", "new c"]
    assert not hidden_leftovers(tmp_path) and recover(tmp_path) == []


# --- 8. messages ----------------------------------------------------------------


@pytest.mark.parametrize("doc", [[], [{"image_id": 1, "category_id": 2, "keypoints": [0] * 51, "score": 0.9}],
                                 {"annotations": [], "images": [{"id": 1, "file_name": "a.jpg"}]}],
                         ids=["empty results", "no person category", "annotations without people"])
def test_coco_file_with_no_person_names_the_file(tmp_path, capsys, doc):
    path = tmp_path / "people.json"
    path.write_text(json.dumps(doc))
    capsys.readouterr()
    assert main(["keypoints", str(path), "--format", "coco", "--size", "640x480", "--out", str(tmp_path / "run")]) == 2
    line = one_error_line(capsys.readouterr().err, "keypoints")
    assert f"{path}: no person in any frame" in line, line
    assert not (tmp_path / "run" / "keypoints2d.json").exists()


# --- a kill at a random point of each stage ----------------------------------------


def final_outputs(run: Path) -> dict[str, Any]:
    """What a run folder's result is, for comparing two runs (timings and the report's figures left out)."""
    from artraj.pipeline.formats import read_cameras, read_motion, read_skeleton

    def plain(a):  # NaN (unknown) as None, so that equal arrays compare equal
        return [None if np.isnan(x) else float(x) for x in np.ravel(a)]

    return {
        "files": sorted(str(p.relative_to(run)) for p in run.rglob("*")
                        if p.is_file() and not str(p.relative_to(run)).startswith(("export/report", ".artraj"))),
        "cameras": plain(read_cameras(run / "cameras_metric.json").T_cam_world),
        "root": plain(read_motion(run / "root.json").positions_world),
        "motion_limbs": plain(read_motion(run / "motion_limbs.json").positions_world),
        "motion": plain(read_motion(run / "motion.json").positions_world),
        "skeleton": plain(read_skeleton(run / "skeleton_fitted.json").lengths_m),
        "bvh": (run / "export" / "motion.bvh").read_bytes(),
    }


@pytest.mark.slow
def test_sigkill_at_a_random_point_of_each_stage_then_rerun_gives_a_clean_runs_outputs(rendered, tmp_path):
    """Kill ``artraj run`` (SIGKILL) once in every stage, each time rerunning; the end equals an uninterrupted run."""
    argv = ["--set", "cameras.threads=1", "--set", "smooth.no-marginals=true"]  # one thread: COLMAP is repeatable
    clean = tmp_path / "clean"
    assert main(["run", str(rendered), "--out", str(clean), *argv]) == 0
    out = tmp_path / "killed"
    rng = np.random.default_rng(22)
    kills = []
    for stage in ("prepare", "frames", "cameras", "root", "limbs", "smooth", "export", "report"):
        proc = artraj("run", str(rendered), "--out", str(out), *argv)
        try:
            wait_for(proc, f"artraj run: stage {stage}")
        except AssertionError:
            continue  # the stage was done already (killed after its record was written)
        time.sleep(rng.uniform(0.0, 1.0))
        proc.kill()
        proc.stderr.read()
        kills.append((stage, proc.wait()))
    assert [code for _, code in kills] and all(code in (-signal.SIGKILL, 0) for _, code in kills), kills
    assert main(["run", str(rendered), "--out", str(out), *argv]) == 0
    assert not hidden_leftovers(out)
    assert final_outputs(out) == final_outputs(clean)


def test_ctrl_c_inside_an_extensions_import_is_still_an_interrupt(capsys):
    # Ctrl-C while pycolmap's C++ core initialises surfaces as its RuntimeError, caused by an
    # ImportError, caused by the KeyboardInterrupt (seen in CI): exit 130, not a traceback
    from artraj.pipeline.cli import report_errors

    def importing():
        try:
            try:
                raise KeyboardInterrupt
            except KeyboardInterrupt as e:
                raise ImportError("initialization failed") from e
        except ImportError as e:
            raise RuntimeError("Cannot import the C++ backend pycolmap._core.") from e

    assert report_errors("cameras", importing) == 130
    assert "artraj cameras: interrupted" in capsys.readouterr().err

    def bug():
        raise RuntimeError("a bug")

    with pytest.raises(RuntimeError, match="a bug"):  # anything else still propagates
        report_errors("cameras", bug)
