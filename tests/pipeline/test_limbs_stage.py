"""The limb stage's command: outputs and bad input."""

import json

import numpy as np
import pytest

from artraj.pipeline.cli import main
from artraj.pipeline.formats import RunFolder, read_motion
from tests.pipeline.synth_sample import shorten


@pytest.fixture()
def run_dir(synth_run):
    return synth_run()


def test_stage_writes_all_joints_with_diagnostics(run_dir):
    shorten(run_dir, 40)
    assert main(["limbs", str(run_dir), "--basis-size", "6"]) == 0
    m = read_motion(RunFolder(run_dir).motion_limbs)
    truth = read_motion(RunFolder(run_dir).truth_motion)
    assert m.positions_world.shape == (40, 15, 3)
    assert np.all(np.isfinite(m.positions_world))
    limbs = m.diagnostics["limbs"]
    assert set(limbs) == {"head", "l_elbow", "r_elbow", "l_wrist", "r_wrist", "l_knee", "r_knee", "l_ankle", "r_ankle"}
    for d in limbs.values():
        assert d["basis_size"] == 6
        assert d["program_lower_bound"] <= d["program_value"] + 1e-12
        assert d["reprojection_rms_px"] < 30
    # the limb result only: motion.json is the smoothing stage's
    assert not RunFolder(run_dir).motion.exists()
    # the torso is passed through unchanged
    np.testing.assert_allclose(m.positions_world[:, :6], truth.positions_world[:, :6], atol=2e-6)


def test_missing_file_is_an_error_and_writes_nothing(run_dir, capsys):
    (run_dir / "root.json").unlink()
    assert main(["limbs", str(run_dir)]) == 2
    err = capsys.readouterr().err
    assert "root.json" in err and "missing" in err
    assert not (run_dir / "motion.json").exists()
    assert not (run_dir / "motion_limbs.json").exists()


def test_unknown_format_names_the_file(run_dir, capsys):
    p = run_dir / "cameras.json"
    doc = json.loads(p.read_text())
    doc["format"] = "artraj.cameras/9"
    p.write_text(json.dumps(doc))
    assert main(["limbs", str(run_dir)]) == 2
    err = capsys.readouterr().err
    assert "cameras.json" in err and "format" in err
    assert not (run_dir / "motion.json").exists()


def test_frames_that_disagree(run_dir, capsys):
    p = run_dir / "root.json"
    doc = json.loads(p.read_text())
    doc["frames"] = doc["frames"][:-3]
    p.write_text(json.dumps(doc))
    assert main(["limbs", str(run_dir)]) == 2
    err = capsys.readouterr().err
    assert "root.json" in err and "147" in err


def test_keypoints_where_the_camera_is_null(run_dir, capsys):
    p = run_dir / "cameras.json"
    doc = json.loads(p.read_text())
    doc["frames"][7]["T_cam_world"] = None
    p.write_text(json.dumps(doc))
    assert main(["limbs", str(run_dir)]) == 2
    assert "frames[7]" in capsys.readouterr().err


def test_root_lacking_a_parent_joint(run_dir, capsys):
    p = run_dir / "root.json"
    doc = json.loads(p.read_text())
    i = doc["joints"].index("l_hip")
    doc["joints"].pop(i)
    for f in doc["frames"]:
        f["positions_world"].pop(i)
    p.write_text(json.dumps(doc))
    assert main(["limbs", str(run_dir)]) == 2
    assert "l_hip" in capsys.readouterr().err


def test_every_subcommand_has_help(capsys):
    import importlib

    from artraj.pipeline.cli import available_commands, build_parser

    build_parser()  # a command whose module does not import fails here, naming it (BrokenCommand)
    names = available_commands()
    assert {"limbs", "synth", "demo", "root"} <= set(names) and "bench" not in names
    for name, (module, _) in names.items():
        mod = importlib.import_module(module)
        assert hasattr(mod, "add_arguments") and hasattr(mod, "run"), module
        with pytest.raises(SystemExit) as e:
            main([name, "--help"])
        assert e.value.code == 0
        assert "usage: artraj " + name in capsys.readouterr().out


def test_demo_refuses_to_replace_a_folder_it_did_not_make(tmp_path, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "precious.txt").write_text("keep me")
    assert main(["demo", "--out", str(out)]) == 2
    assert "not an earlier demo folder" in capsys.readouterr().err
    assert (out / "precious.txt").read_text() == "keep me"


def test_the_root_stages_cameras_and_skeleton_are_read_before_the_given_ones(run_dir, caplog):
    """The reading order (docs/formats.md): cameras_metric.json and skeleton_fitted.json, the root stage's,
    before cameras.json and skeleton.json; and a warning when the one read is older than its source."""
    import os
    import shutil

    shorten(run_dir, 30)
    run = RunFolder(run_dir)
    shutil.copyfile(run.cameras, run.cameras_metric)
    shutil.copyfile(run.skeleton, run.skeleton_fitted)
    for p in (run.cameras, run.skeleton):  # given files the limb stage could not use
        doc = json.loads(p.read_text())
        doc["format"] = "artraj.unusable/1"
        p.write_text(json.dumps(doc))
    assert main(["limbs", str(run_dir), "--basis-size", "4", "--prior", "none", "--no-refine"]) == 0
    assert run.motion_limbs.exists()
    assert "older than" not in caplog.text
    t = run.cameras_metric.stat().st_mtime
    os.utime(run.cameras, (t + 10, t + 10))  # cameras.json changed after the root stage ran
    with caplog.at_level("WARNING"):
        assert run.latest_cameras() == run.cameras_metric
    assert "cameras_metric.json is older than cameras.json" in caplog.text and "artraj root" in caplog.text


def test_bench_command_points_at_the_benchmarks_package(capsys):
    """The benchmarks left the installed package: ``artraj bench`` says where they went."""
    assert main(["bench", "limbs", "--quick"]) == 2
    assert "python -m benchmarks" in capsys.readouterr().err



def test_depth_hints_are_on_by_default_only_where_the_keypoints_carry_depths(run_dir, caplog):
    shorten(run_dir, 30)
    with caplog.at_level("WARNING"):
        assert main(["limbs", str(run_dir), "--basis-size", "6"]) == 0
    assert "has no depths" not in caplog.text
    assert read_motion(RunFolder(run_dir).motion_limbs).diagnostics["options"]["depth_weight"] == 0.0
    path = RunFolder(run_dir).keypoints2d
    doc = json.loads(path.read_text())
    for frame in doc["frames"]:
        frame["depth"] = [0.0] * len(doc["joints"])
    path.write_text(json.dumps(doc))
    assert main(["limbs", str(run_dir), "--basis-size", "6"]) == 0
    assert read_motion(RunFolder(run_dir).motion_limbs).diagnostics["options"]["depth_weight"] == 3.0
    assert main(["limbs", str(run_dir), "--basis-size", "6", "--depth-weight", "0"]) == 0
    assert read_motion(RunFolder(run_dir).motion_limbs).diagnostics["options"]["depth_weight"] == 0.0


def test_depth_weight_is_checked_and_warns_without_depths(run_dir, capsys, caplog):
    shorten(run_dir, 30)
    assert main(["limbs", str(run_dir), "--depth-weight", "-1"]) == 2
    err = capsys.readouterr().err
    assert "--depth-weight -1" in err and "Traceback" not in err
    assert not RunFolder(run_dir).motion_limbs.exists()
    with caplog.at_level("WARNING"):
        assert main(["limbs", str(run_dir), "--basis-size", "6", "--depth-weight", "3"]) == 0
    assert "has no depths" in caplog.text
    assert read_motion(RunFolder(run_dir).motion_limbs).diagnostics["options"]["depth_weight"] == 3.0
