"""Export of the smoothing stage's rigid skeleton (motion.json with ``skeleton`` and ``rotations_world``).

The rig is fitted to the synthetic sample's truth (:mod:`artraj.core.rig`), and its
forward kinematics is the motion: the files must reproduce it with fixed
offsets and rotation channels only below the root, in our reader, Blender and
the Khronos validator; ``--stretch`` goes back to solving from positions.
"""

import json
import subprocess

import numpy as np
import pytest

from artraj.core.rig import Rig, fit_rotations, parent_indices, rest_offsets, rig_positions
from artraj.core.skeleton import JOINTS, PARENTS, bone_lengths_from_positions
from artraj.core.tracks import Motion
from artraj.pipeline.cli import main
from artraj.pipeline.formats import read_motion, read_motion_rig, write_motion
from tests.pipeline.test_export import (
    BLENDER,
    NODE,
    ROOT,
    TOL_M,
    VALIDATOR,
    _blender_heads,
    _bvh_positions,
    _err,
    _in_blender_axes,
    _run,
    _truth,
)


def _rigid(n: int = 40) -> tuple[Motion, Rig]:
    truth = _truth(n)
    X = truth.positions_world
    off = rest_offsets(X, bone_lengths_from_positions(X))
    R = fit_rotations(X, off)
    rig = Rig(off, np.full(15, 0.002), R)
    return Motion(rig_positions(X[:, 0], R, off, parent_indices()), truth.fps, truth.joints, truth.units), rig


def _rig_run(tmp_path, n: int = 40):
    motion, rig = _rigid(n)
    run = _run(tmp_path, motion)
    write_motion(run / "motion.json", motion, rig)
    return run, motion, rig


def test_motion_json_round_trips_the_rig_and_old_files_have_none(tmp_path):
    run, motion, rig = _rig_run(tmp_path)
    back = read_motion_rig(run / "motion.json")
    assert np.abs(back.offsets_m - rig.offsets_m).max() < 1e-8
    assert np.abs(back.rotations_world - rig.rotations_world).max() < 1e-7
    assert np.abs(back.positions(motion.positions_world[:, 0]) - motion.positions_world).max() < 1e-5
    write_motion(run / "old.json", motion)
    assert read_motion_rig(run / "old.json") is None
    assert read_motion(run / "motion.json").positions_world.shape == (40, 15, 3)


def test_bvh_from_the_rig_has_rotations_only_below_the_root_and_reproduces_the_motion(tmp_path):
    run, motion, _ = _rig_run(tmp_path)
    assert main(["export", str(run), "--format", "bvh"]) == 0
    text = (run / "export" / "motion.bvh").read_text()
    assert text.count("CHANNELS 6") == 1 and text.count("CHANNELS 3") == 14
    assert _err(_bvh_positions(run / "export" / "motion.bvh"), motion.positions_world).max() < TOL_M
    # offsets are the rig's bone lengths
    assert "OFFSET 0.000000 0.000000 0.000000" in text
    d = np.linalg.norm(motion.positions_world[:, 1:] - motion.positions_world[:, [JOINTS.index(PARENTS[j])
                                                                               for j in JOINTS[1:]]], axis=-1)
    assert d.std(axis=0).max() < 1e-5


def test_stretch_goes_back_to_solving_from_positions(tmp_path):
    truth = _truth(40)
    run, _, rig = _rig_run(tmp_path)
    # a motion.json whose positions are not the rig's (mocap, non-rigid spine): the default writes
    # the rig; --stretch the positions with stretch channels
    write_motion(run / "motion.json", truth, rig)
    assert main(["export", str(run), "--format", "bvh", "--stretch"]) == 0
    text = (run / "export" / "motion.bvh").read_text()
    assert text.count("CHANNELS 6") == 3  # pelvis, and the stretching neck and head
    assert _err(_bvh_positions(run / "export" / "motion.bvh"), truth.positions_world).max() < TOL_M


def test_rigid_and_stretch_together_are_refused(tmp_path, capsys):
    run, _, _ = _rig_run(tmp_path, 5)
    assert main(["export", str(run), "--rigid", "--stretch"]) == 2
    assert "--rigid and --stretch" in capsys.readouterr().err


@pytest.mark.skipif(BLENDER is None, reason="blender not installed (scripts/install_system_tools.sh)")
@pytest.mark.parametrize("kind", ["bvh", "glb"])
def test_blender_reproduces_the_rig_within_a_millimetre(kind, tmp_path):
    run, motion, _ = _rig_run(tmp_path)
    assert main(["export", str(run), "--format", kind]) == 0
    H, _ = _blender_heads(kind, run / "export" / f"motion.{kind}", 40, motion.fps, tmp_path)
    assert _err(H, _in_blender_axes(motion.positions_world)).max() < TOL_M


@pytest.mark.skipif(NODE is None or not VALIDATOR.exists(), reason="node or gltf-validator missing")
def test_khronos_validator_accepts_the_rig_glb(tmp_path):
    run, _, _ = _rig_run(tmp_path)
    assert main(["export", str(run), "--format", "glb"]) == 0
    out = subprocess.run([NODE, str(ROOT / "tests" / "js" / "validate_gltf.cjs"), str(run / "export" / "motion.glb"),
                          str(VALIDATOR)], capture_output=True, text=True, timeout=120, check=True)
    issues = json.loads(out.stdout)["issues"]
    assert (issues["numErrors"], issues["numWarnings"]) == (0, 0), issues["messages"]


def test_a_bad_rotation_in_motion_json_is_one_line_exit_2(tmp_path, capsys):
    run, _, _ = _rig_run(tmp_path, 5)
    doc = json.loads((run / "motion.json").read_text())
    doc["frames"][2]["rotations_world"][7] = [0, 0, 0, 2]
    (run / "motion.json").write_text(json.dumps(doc))
    assert main(["export", str(run)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "frames[2].rotations_world[7] (l_elbow)" in err[0] and "unit quaternion" in err[0]
