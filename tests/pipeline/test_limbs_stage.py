"""The limb stage's command: outputs and bad input."""

import json

import numpy as np
import pytest

from pipeline.cli import main
from pipeline.formats import RunFolder, read_motion
from tests.pipeline.synth_sample import copy_sample, shorten


@pytest.fixture()
def run_dir(tmp_path):
    return copy_sample(tmp_path / "run")


def test_stage_writes_all_joints_with_diagnostics(run_dir):
    shorten(run_dir, 40)
    assert main(["limbs", str(run_dir), "--basis-size", "6"]) == 0
    m = read_motion(RunFolder(run_dir).motion)
    truth = read_motion(RunFolder(run_dir).truth_motion)
    assert m.positions_world.shape == (40, 15, 3)
    assert np.all(np.isfinite(m.positions_world))
    limbs = m.diagnostics["limbs"]
    assert set(limbs) == {"head", "l_elbow", "r_elbow", "l_wrist", "r_wrist", "l_knee", "r_knee", "l_ankle", "r_ankle"}
    for d in limbs.values():
        assert d["basis_size"] == 6
        assert d["program_lower_bound"] <= d["program_value"] + 1e-12
        assert d["reprojection_rms_px"] < 30
    # the smoothing stage's input is the same file
    assert RunFolder(run_dir).motion_limbs.read_bytes() == RunFolder(run_dir).motion.read_bytes()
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
    from pipeline.cli import available_commands, build_parser

    import importlib

    build_parser()  # a command whose module does not import fails here, naming it (BrokenCommand)
    names = available_commands()
    assert {"limbs", "synth", "demo", "bench", "root"} <= set(names)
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
