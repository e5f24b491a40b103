"""``artraj run``: chaining, skipping unchanged stages, resuming, failing cleanly, configuration."""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path

import pytest

from artraj.pipeline.cli import main
from artraj.pipeline.errors import InputError
from artraj.pipeline.runner import StageFailed, resolve_config, run_pipeline, stage_options
from tests.paths import REPO

pytestmark = pytest.mark.slow  # whole pipeline runs



@pytest.fixture(scope="module")
def rendered(rendered_walk, tmp_path_factory) -> Path:
    """The session's rendered walk (tests/conftest.py) as this module's INPUT folder."""
    d = Path(shutil.copytree(rendered_walk, tmp_path_factory.mktemp("render") / "input"))
    shutil.copyfile(d / "truth" / "cameras.json", d / "cameras.json")
    return d


def _statuses(rows):
    return {r["name"]: r["status"] for r in rows}


def test_run_then_nothing_changed_skips_everything(rendered, tmp_path):
    before = {p: p.stat().st_mtime_ns for p in rendered.rglob("*")}
    out = tmp_path / "run"
    cfg = resolve_config(None, [])
    rows = run_pipeline(rendered, out, cfg)
    st = _statuses(rows)
    assert st["prepare"] == "ran" and st["root"] == "ran" and st["limbs"] == "ran"
    assert st["cameras"].startswith("left out") and st["frames"].startswith("left out")
    assert (out / "motion.json").exists() and (out / "timings.json").exists() and (out / "config.toml").exists()
    # the given cameras stay as given: the root stage's metric cameras and skeleton are files of its own
    assert (out / "cameras.json").read_bytes() == (rendered / "cameras.json").read_bytes()
    assert (out / "cameras_metric.json").is_file() and (out / "skeleton_fitted.json").is_file()
    t0 = time.perf_counter()
    rows = run_pipeline(rendered, out, cfg)
    assert time.perf_counter() - t0 < 5.0
    assert all(s in ("up to date",) or s.startswith("left out") for s in _statuses(rows).values())
    # the stages record their options as resolved (the tables of config.toml)
    diag = json.loads((out / "motion.json").read_text())["diagnostics"]
    assert diag["config"] == stage_options(cfg, "limbs") and diag["smoothing"]["config"] == stage_options(cfg, "smooth")
    assert json.loads((out / "root.json").read_text())["diagnostics"]["config"] == stage_options(cfg, "root")
    # a changed option re-runs that stage and the ones after it, not the ones before
    rows = run_pipeline(rendered, out, resolve_config(None, ["limbs.prior=none"]))
    st = _statuses(rows)
    assert st["root"] == "up to date" and st["limbs"] == "ran"
    assert {p: p.stat().st_mtime_ns for p in rendered.rglob("*")} == before  # INPUT never modified
    # a stage run by hand in between changes its outputs: the runner notices and runs it again
    assert main(["limbs", str(out)]) == 0
    st = _statuses(run_pipeline(rendered, out, resolve_config(None, ["limbs.prior=none"])))
    assert st["root"] == "up to date" and st["limbs"] == "ran"
    # each of the root stage's outputs is its own: one deleted, the root stage runs again
    (out / "cameras_metric.json").unlink()
    st = _statuses(run_pipeline(rendered, out, resolve_config(None, ["limbs.prior=none"])))
    assert st["root"] == "ran" and (out / "cameras_metric.json").is_file()


def test_killed_run_resumes_at_the_stage_it_was_in(rendered, tmp_path, monkeypatch):
    import artraj.pipeline.limbs

    out = tmp_path / "run"
    cfg = resolve_config(None, [])
    real = artraj.pipeline.limbs.run_stage

    def killed(config, run_dir):
        raise KeyboardInterrupt

    monkeypatch.setattr(artraj.pipeline.limbs, "run_stage", killed)
    with pytest.raises(StageFailed):
        run_pipeline(rendered, out, cfg)
    assert (out / "root.json").exists() and not (out / "motion.json").exists()
    monkeypatch.setattr(artraj.pipeline.limbs, "run_stage", real)
    st = _statuses(run_pipeline(rendered, out, cfg))
    assert st["prepare"] == "up to date" and st["root"] == "up to date" and st["limbs"] == "ran"


def test_failing_stage_names_itself_and_keeps_earlier_outputs(rendered, tmp_path, monkeypatch, capsys):
    import artraj.pipeline.limbs

    out = tmp_path / "run"
    assert main(["run", str(rendered), "--out", str(out)]) == 0
    root_before = (out / "root.json").read_bytes()
    motion_before = (out / "motion.json").read_bytes()

    def fails(config, run_dir):
        raise InputError("something is wrong with the limbs")

    monkeypatch.setattr(artraj.pipeline.limbs, "run_stage", fails)
    capsys.readouterr()
    assert main(["run", str(rendered), "--out", str(out), "--from", "limbs"]) == 2  # a stage's input error is the run's (exit 2)
    err = capsys.readouterr().err
    assert "stage limbs failed" in err and "something is wrong with the limbs" in err
    assert (out / "root.json").read_bytes() == root_before
    assert (out / "motion.json").read_bytes() == motion_before


def test_config_file_and_overrides(tmp_path, capsys):
    cfg_file = tmp_path / "artraj.toml"
    cfg_file.write_text('[limbs]\nprior = "none"\n[root]\nheight_m = 1.8\n')
    cfg = resolve_config(cfg_file, ["root.height-m=1.6"])
    assert cfg["limbs"].prior == "none"
    assert cfg["root"].height_m == 1.6
    assert main(["config", "--print", "--config", str(cfg_file)]) == 0
    printed = capsys.readouterr().out
    assert 'prior = "none"' in printed and "height-m = 1.8" in printed
    bad = tmp_path / "bad.toml"
    bad.write_text("[limbs]\npriors = 1\n")
    assert main(["config", "--config", str(bad)]) == 2
    assert "limbs.priors: unknown option" in capsys.readouterr().err
    with pytest.raises(InputError, match="unknown stage"):
        resolve_config(None, ["nosuch.x=1"])


def test_keypoints_of_another_format_are_converted_in_prepare(rendered, tmp_path, capsys):
    """INPUT's keypoints as CSV: prepare imports them (artraj.pipeline.keypoints.import_into) as keypoints2d.json."""
    doc = json.loads((rendered / "keypoints2d.json").read_text())
    rows = ["frame,joint,x,y,score"] + [f"{f['index']},{j},{p[0]},{p[1]},1" for f in doc["frames"]
                                        for j, p in zip(doc["joints"], f["points"]) if p is not None]
    d = tmp_path / "in"
    d.mkdir()
    for name in ("video.mp4", "intrinsics.json", "cameras.json"):
        if (rendered / name).exists():
            shutil.copyfile(rendered / name, d / name)
    shutil.copytree(rendered / "frames", d / "frames")
    (d / "keypoints.csv").write_text("\n".join(rows) + "\n")
    st = _statuses(run_pipeline(d, tmp_path / "run", resolve_config(None, []), only="prepare"))
    assert st["prepare"] == "ran"
    got = json.loads((tmp_path / "run" / "keypoints2d.json").read_text())
    assert got["detector"] == {"backend": "csv", "imported_from": "keypoints.csv"}
    assert len(got["frames"]) == len(doc["frames"])
    (d / "keypoints.csv").write_text("frame,joint,x,y,score\n0,pelvis,abc,1,1\n")
    assert main(["run", str(d), "--out", str(tmp_path / "run2"), "--only", "prepare"]) == 2
    err = capsys.readouterr().err
    assert "artraj keypoints: error:" in err and "line 2: x 'abc', expected a number" in err
    assert "stage prepare failed" in err


def test_input_without_keypoints_goes_to_the_detector(tmp_path, capsys):
    """No keypoint file: the detect stage runs on the frames; an unreadable frame is its clear error, exit 2."""
    d = tmp_path / "in"
    (d / "frames").mkdir(parents=True)
    (d / "frames" / "000000.jpg").write_bytes(b"")
    assert main(["run", str(d), "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err
    assert "000000.jpg: cannot read this image (frame 0)" in err and "stage detect failed" in err
    assert not (tmp_path / "run" / "keypoints2d.json").exists()


def test_stage_scripts_are_the_commands():
    import subprocess
    import sys

    scripts = REPO / "scripts"
    names = {"run_all": "run", **{p.stem: p.stem[4:] for p in scripts.glob("run_*.py") if p.stem != "run_all"}}
    assert {"run_cameras", "run_root", "run_limbs", "run_all"} <= set(names)
    for stem in ("run_root", "run_all"):
        out = subprocess.run([sys.executable, str(scripts / f"{stem}.py"), "--help"], capture_output=True,
                             text=True, check=True).stdout
        assert out.startswith(f"usage: artraj {names[stem]} ")
