"""Motion-capture readers on every shipped clip, on constructed files, and on bad input.

Clips are read from data_samples/mocap (shipped with the repository). One CMU
length unit is 0.0254 / 0.45 m.
"""

from __future__ import annotations

import functools
import shutil
import time
from pathlib import Path

import numpy as np
import pytest

from artraj.core.skeleton import JOINTS, PARENTS
from artraj.core.tracks import Motion
from artraj.pipeline.errors import InputError
from artraj.pipeline.mocap import (
    UNIT_SCALES_M,
    find_asf,
    load_mocap,
    looks_like_added_tpose,
    parse_bvh,
    read_amc,
    read_asf,
    read_bvh,
)
from tests.paths import MOCAP_CLIPS, SHARED

DATA = MOCAP_CLIPS
SHARED = SHARED / "data" / "mocap"
CMU_M = 0.0254 / 0.45

#: file -> (frames in the file, fps, skeleton scheme), as in data_samples/mocap/README.md.
CLIPS: dict[str, tuple[int, float, str]] = {
    "cmu131_01_walk_bvh11.bvh": (994, 120.0, "cmu_bvh11"),
    "cmu131_03_hop_bvh11.bvh": (1102, 120.0, "cmu_bvh11"),
    "cmu01_01_playground_jumps_mb.bvh": (2752, 120.0, "cmu_motionbuilder"),
    "cmu01_01_playground_jumps.amc": (2751, 120.0, "cmu_asf"),
    "cmu02_01_walk_ccrig60.bvh": (171, 60.0, "cc_base"),
}
WALKS = ["cmu131_01_walk_bvh11.bvh", "cmu02_01_walk_ccrig60.bvh"]
#: bones that are one rigid segment (or two bones off one rigid segment) in every source skeleton.
RIGID = ("l_hip", "r_hip", "l_shoulder", "r_shoulder", "l_elbow", "r_elbow", "l_wrist", "r_wrist",
         "l_knee", "r_knee", "l_ankle", "r_ankle")
#: pelvis -> neck spans the spine joints, neck -> head the neck joints: these bend.
FLEXIBLE = ("neck", "head")


@functools.cache
def clip(name: str) -> Motion:
    return load_mocap(DATA / name)


def bone_lengths(m: Motion, joint: str) -> np.ndarray:
    return np.linalg.norm(m.joint(joint) - m.joint(PARENTS[joint]), axis=-1)


def test_all_shipped_clips_are_tested() -> None:
    shipped = {p.name for p in DATA.iterdir() if p.suffix in (".bvh", ".amc")}
    assert shipped == set(CLIPS)


@pytest.mark.parametrize("name", CLIPS)
def test_frames_fps_scheme_finite(name: str) -> None:
    frames, fps, scheme = CLIPS[name]
    m = clip(name)
    assert m.n_frames == frames
    assert m.fps == fps
    assert m.joints == JOINTS and m.units == "m"
    assert m.diagnostics["scheme"] == scheme
    assert m.diagnostics["source"] == str(DATA / name)
    assert np.isfinite(m.positions_world).all()


@pytest.mark.parametrize("name", CLIPS)
def test_bone_lengths_constant(name: str) -> None:
    m = clip(name)
    for j in RIGID:
        assert np.std(bone_lengths(m, j)) < 1e-3, j  # 1 mm
    for j in FLEXIBLE:  # measured: std 1 to 9 mm, from the spine and neck bending
        assert np.std(bone_lengths(m, j)) < 0.015, j


@pytest.mark.parametrize("name", CLIPS)
def test_height_and_y_up(name: str) -> None:
    m = clip(name)
    assert 1.4 < m.diagnostics["height_m"] < 2.0
    ankles_y = 0.5 * (m.joint("l_ankle")[:, 1] + m.joint("r_ankle")[:, 1])
    assert np.mean(m.joint("head")[:, 1] - ankles_y) > 1.0
    assert np.mean(m.joint("pelvis")[:, 1] - ankles_y) > 0.5


@pytest.mark.parametrize("name", WALKS)
def test_left_is_the_subjects_left(name: str) -> None:
    """While walking forward, l_hip and l_shoulder lie on the side of up x forward."""
    m = clip(name)
    k = int(m.fps / 2)  # velocity over one second, to average over steps
    pelvis = m.joint("pelvis")
    v = (pelvis[2 * k:] - pelvis[:-2 * k]) / (2 * k / m.fps)
    v[:, 1] = 0.0
    walking = np.linalg.norm(v, axis=1) > 0.9  # m/s
    assert walking.sum() > 50
    left_of_motion = np.cross([0.0, 1.0, 0.0], v)[walking]
    for a, b in (("l_hip", "r_hip"), ("l_shoulder", "r_shoulder")):
        across = (m.joint(a) - m.joint(b))[k:-k][walking]
        assert np.mean(np.einsum("fi,fi->f", across, left_of_motion) > 0) > 0.95, a


def test_01_01_bvh_and_amc_agree_on_legs() -> None:
    """BVH without its T-pose frame 0 vs the original ASF/AMC: hips, knees, ankles < 1 mm."""
    bvh = load_mocap(DATA / "cmu01_01_playground_jumps_mb.bvh", drop_tpose=True)
    amc = clip("cmu01_01_playground_jumps.amc")
    assert bvh.diagnostics["tpose_dropped"] and bvh.n_frames == amc.n_frames == 2751
    for j in ("pelvis", "l_hip", "r_hip", "l_knee", "r_knee", "l_ankle", "r_ankle"):
        err = np.linalg.norm(bvh.joint(j) - amc.joint(j), axis=-1)
        assert err.max() < 1e-3, (j, err.max())  # measured: 5e-6 m


def test_01_01_bvh_upper_body_lacks_the_thorax_bone() -> None:
    """The BVH conversion drops the ASF thorax length: its upper body is shifted by that vector."""
    asf = read_asf(DATA / "cmu01.asf")
    A = read_amc(DATA / "cmu01_01_playground_jumps.amc", asf).positions()
    bvh = read_bvh(DATA / "cmu01_01_playground_jumps_mb.bvh")
    B = bvh.positions()[1:]
    a, b = asf.joint_names.index, bvh.index
    thorax_vec = A[:, a("lowerneck")] - A[:, a("thorax")]  # end minus start of the thorax bone
    np.testing.assert_allclose(np.linalg.norm(thorax_vec, axis=-1), asf.bones[asf.bone_index("thorax")].length)
    for asf_joint, bvh_joint in (("lhumerus", "LeftArm"), ("rradius", "RightForeArm"),
                                 ("lwrist", "LeftHand"), ("head_end", "Head_end")):
        shift = A[:, a(asf_joint)] - B[:, b(bvh_joint)]
        assert np.abs(shift - thorax_vec).max() < 1e-3, asf_joint  # CMU units; measured 1e-4


def test_tpose_detection() -> None:
    assert looks_like_added_tpose(read_bvh(DATA / "cmu01_01_playground_jumps_mb.bvh"))
    for name in ("cmu131_01_walk_bvh11.bvh", "cmu02_01_walk_ccrig60.bvh"):
        assert not looks_like_added_tpose(read_bvh(DATA / name))
    m = load_mocap(DATA / "cmu131_01_walk_bvh11.bvh", drop_tpose=True)
    assert m.n_frames == 994 and not m.diagnostics["tpose_dropped"]


@pytest.mark.skipif(not (SHARED / "cmu131_01_walk_bvh11_meters.bvh").is_file(), reason="no ../shared data")
def test_131_01_raw_matches_metres_version() -> None:
    metres = load_mocap(SHARED / "cmu131_01_walk_bvh11_meters.bvh")
    assert metres.diagnostics["unit"] == "m" and metres.n_frames == 995
    raw = clip("cmu131_01_walk_bvh11.bvh")
    err = np.abs(raw.positions_world - metres.positions_world[:994]).max()
    assert err < 5e-5  # metres; the metres file is rounded to 1e-6 m, measured 1.6e-5


def test_matches_bvhio() -> None:
    """An independent reader (bvhio, float32 inside) gives the same joint positions."""
    bvhio = pytest.importorskip("bvhio")
    path = DATA / "cmu131_01_walk_bvh11.bvh"
    ours = read_bvh(path)
    P = ours.positions()
    size = np.ptp(P[0], axis=0).max()
    root = bvhio.readAsHierarchy(str(path))
    worst, compared = 0.0, 0
    for frame in (0, 1, 250, 600, 993):
        root.loadPose(frame)
        for joint, _, _ in root.layout():
            if joint.Name in ours.names:
                q = np.array(joint.PositionWorld, dtype=float)
                worst = max(worst, float(np.abs(q - P[frame, ours.index(joint.Name)]).max()))
                compared += 1
    assert compared >= 5 * 31
    assert worst / size < 1e-6


def test_units() -> None:
    name = "cmu131_01_walk_bvh11.bvh"
    auto = clip(name)
    assert auto.diagnostics["unit"] == "cmu" and auto.diagnostics["unit_scale_m"] == pytest.approx(CMU_M)
    given = load_mocap(DATA / name, units="cmu")
    np.testing.assert_array_equal(given.positions_world, auto.positions_world)
    inch = load_mocap(DATA / name, units="inch")
    np.testing.assert_allclose(inch.positions_world, auto.positions_world * 0.45)
    assert clip("cmu02_01_walk_ccrig60.bvh").diagnostics["unit"] == "cm"
    assert clip("cmu01_01_playground_jumps.amc").diagnostics["unit_rule"] == "ASF :units length 0.45"
    assert set(UNIT_SCALES_M) == {"m", "cm", "cmu", "inch"}
    with pytest.raises(InputError, match="units='feet'"):
        load_mocap(DATA / name, units="feet")


def test_fps_override() -> None:
    assert load_mocap(DATA / "cmu02_01_walk_ccrig60.bvh", fps=30).fps == 30.0


def test_read_speed() -> None:
    t0 = time.perf_counter()
    m = load_mocap(DATA / "cmu01_01_playground_jumps_mb.bvh")
    elapsed = time.perf_counter() - t0
    assert m.n_frames == 2752
    assert elapsed < 2.0  # measured ~0.17 s


# ---- finding the ASF of an AMC ------------------------------------------------------------------


def test_find_asf_by_prefix_and_by_stem(tmp_path: Path) -> None:
    assert find_asf(DATA / "cmu01_01_playground_jumps.amc") == DATA / "cmu01.asf"
    amc = tmp_path / "cmu01_01_playground_jumps.amc"
    shutil.copy(DATA / amc.name, amc)
    shutil.copy(DATA / "cmu01.asf", tmp_path / "cmu01.asf")
    shutil.copy(DATA / "cmu01.asf", tmp_path / "cmu01_01_playground_jumps.asf")
    assert find_asf(amc) == tmp_path / "cmu01_01_playground_jumps.asf"
    (tmp_path / "cmu01_01_playground_jumps.asf").unlink()
    assert find_asf(amc) == tmp_path / "cmu01.asf"
    m = load_mocap(amc, asf=DATA / "cmu01.asf")
    assert m.diagnostics["asf"] == str(DATA / "cmu01.asf")
    (tmp_path / "cmu01.asf").unlink()
    with pytest.raises(InputError, match="no skeleton found.*--asf"):
        load_mocap(amc)


# ---- constructed BVH: rotation orders, root without position channels --------------------------


def one_joint_bvh(channels: str, values: str, root_offset: str = "0 0 0") -> str:
    n = len(channels.split())
    return (f"HIERARCHY\nROOT A\n{{\n  OFFSET {root_offset}\n  CHANNELS {n} {channels}\n"
            f"  End Site\n  {{\n    OFFSET 1 0 0\n  }}\n}}\nMOTION\nFrames: 1\nFrame Time: 0.1\n{values}\n")


@pytest.mark.parametrize(("channels", "values", "expected"), [
    # R = Rx(90) Ry(90): x -> -z -> y
    ("Xrotation Yrotation Zrotation", "90 90 0", [0, 1, 0]),
    # R = Rz(0) Rx(90) Ry(90), the same angles per axis in ZXY order: also y
    ("Zrotation Xrotation Yrotation", "0 90 90", [0, 1, 0]),
    # R = Ry(90) Rx(90): x -> x -> -z
    ("Zrotation Yrotation Xrotation", "0 90 90", [0, 0, -1]),
    # R = Rz(90) Ry(90): x -> -z -> -z
    ("Zrotation Yrotation", "90 90", [0, 0, -1]),
    ("Yrotation", "-90", [0, 0, 1]),
])
def test_rotation_order_known_answers(channels: str, values: str, expected: list[float]) -> None:
    b = parse_bvh(one_joint_bvh(channels, values))
    assert b.names == ("A", "A_end") and b.end_site == (False, True)
    np.testing.assert_allclose(b.positions()[0, 1], expected, atol=1e-12)


def test_root_without_position_channels() -> None:
    text = ("HIERARCHY\nROOT R\n{\n OFFSET 1 2 3\n CHANNELS 3 Zrotation Xrotation Yrotation\n"
            " JOINT C\n {\n  OFFSET 0 1 0\n  CHANNELS 1 Zrotation\n  End Site\n  {\n   OFFSET 0 1 0\n  }\n }\n}\n"
            "MOTION\nFrames: 2\nFrame Time: 0.5\n0 0 0 0\n90 0 0 90\n")
    b = parse_bvh(text)
    P = b.positions()
    np.testing.assert_allclose(P[:, 0], [[1, 2, 3], [1, 2, 3]])
    np.testing.assert_allclose(P[0], [[1, 2, 3], [1, 3, 3], [1, 4, 3]], atol=1e-12)
    # frame 1: root turned 90 about z (y -> -x), C another 90 (y -> -y overall)
    np.testing.assert_allclose(P[1], [[1, 2, 3], [0, 2, 3], [0, 1, 3]], atol=1e-12)
    assert b.fps == 2.0


def test_position_channels_add_to_offset() -> None:
    b = parse_bvh(one_joint_bvh("Xposition Yposition Zposition Zrotation", "10 20 30 90", "1 1 1"))
    np.testing.assert_allclose(b.positions()[0], [[11, 21, 31], [11, 22, 31]], atol=1e-12)


# ---- malformed files -----------------------------------------------------------------------------


def write(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.parametrize(("text", "message"), [
    (one_joint_bvh("Xrotation Qrotation", "0 0"), r"bad.bvh:5: unknown channel 'Qrotation'"),
    (one_joint_bvh("Xrotation Yrotation", "0 0 0"), r"bad.bvh:14: motion line has 3 values, expected 2"),
    (one_joint_bvh("Xrotation", "abc"), r"bad.bvh:14: .*not a number"),
    (one_joint_bvh("Xrotation", "0").replace("MOTION\nFrames: 1\nFrame Time: 0.1\n0\n", ""),
     r"bad.bvh:\d+: no MOTION section"),
    (one_joint_bvh("Xrotation", "0").replace("Frames: 1", "Frames: 3"), r"header says Frames: 3 but 1"),
    (one_joint_bvh("Xrotation", "0").replace("OFFSET 0 0 0", "OFFSET 0 zero 0"), r"bad.bvh:4: found 'zero'"),
    (one_joint_bvh("Xrotation", "0").replace("End Site", "Edn Site"), r"bad.bvh:6: found 'Edn'"),
    (one_joint_bvh("Xrotation", "0").replace("Frame Time: 0.1", "Frame Time: 0"), r"Frame Time 0.0"),
])
def test_malformed_bvh(tmp_path: Path, text: str, message: str) -> None:
    with pytest.raises(InputError, match=message):
        read_bvh(write(tmp_path, "bad.bvh", text))


def test_unmappable_skeleton_names_missing_joints(tmp_path: Path) -> None:
    p = write(tmp_path, "one.bvh", one_joint_bvh("Xrotation", "0"))
    with pytest.raises(InputError, match=r"one.bvh: cannot map the skeleton to artraj15.*l_hip"):
        load_mocap(p)


def test_unknown_file_type(tmp_path: Path) -> None:
    with pytest.raises(InputError, match=r"expected .bvh or .amc"):
        load_mocap(write(tmp_path, "x.c3d", ""))


AMC_HEAD = ":FULLY-SPECIFIED\n:DEGREES\n1\nroot 0 0 0 0 0 0\n"


@pytest.mark.parametrize(("body", "message"), [
    ("lfemur 0 0 0\nnosuchbone 1 2 3\n", r"bad.amc:6: unknown bone 'nosuchbone'"),
    ("ltibia 1 2\n", r"bad.amc:5: bone 'ltibia' has 2 values, expected 1"),
    ("ltibia x\n", r"bad.amc:5: bone 'ltibia' has a value that is not a number"),
    ("3\nroot 0 0 0 0 0 0\n", r"bad.amc:5: frame 3 follows frame 1"),
    ("", r"frame 1 has no line for \['lowerback'"),
])
def test_malformed_amc(tmp_path: Path, body: str, message: str) -> None:
    with pytest.raises(InputError, match=message):
        read_amc(write(tmp_path, "bad.amc", AMC_HEAD + body), DATA / "cmu01.asf")


def test_malformed_asf(tmp_path: Path) -> None:
    text = (DATA / "cmu01.asf").read_text()
    with pytest.raises(InputError, match=r"bad.asf:\d+: no ':hierarchy' section"):
        read_asf(write(tmp_path, "bad.asf", text.split(":hierarchy")[0]))
    with pytest.raises(InputError, match=r"bad.asf:\d+: hierarchy names bone 'lfemurr'"):
        read_asf(write(tmp_path, "bad.asf", text.replace("lfemur ltibia", "lfemurr ltibia")))
    with pytest.raises(InputError, match=r"bad.asf:\d+: bone 'lfemur' dof \['rq'\]"):
        read_asf(write(tmp_path, "bad.asf", text.replace("dof rx ry rz\n    limits (-160.0 20.0)",
                                                          "dof rx ry rq\n    limits (-160.0 20.0)", 1)))
