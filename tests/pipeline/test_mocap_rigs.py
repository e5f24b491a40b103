"""Rigs read by their joint names, joint maps, units and bad rigs (artraj.pipeline.mocap.rigs, .checks).

Real files: two Bandai Namco BVHs (tests/data/mocap, CC BY-NC 4.0). The other families are
written here as hierarchies with each family's joint names and conventions (namespaces,
clavicles, roll and twist bones, fingers, toes, head ends) on one T-posed body whose joint
positions are known: Y up, facing +z, so the subject's left is +x. Lengths in cm.
"""

from __future__ import annotations

import dataclasses
import json
import logging
from pathlib import Path

import numpy as np
import pytest

from artraj.core.skeleton import JOINTS
from artraj.pipeline.cli import main
from artraj.pipeline.errors import InputError
from artraj.pipeline.mocap import load_mocap, parse_bvh, read_bvh, read_name
from tests.paths import TEST_DATA

DATA = TEST_DATA / "mocap"
BANDAI_WALK = DATA / "bandai_dataset-1_walk_normal_002.bvh"
BANDAI_BACK = DATA / "bandai_dataset-1_walk-back_normal_001.bvh"

#: slot -> (parent slot, OFFSET in cm): the body every constructed rig carries
BODY: dict[str, tuple[str | None, tuple[float, float, float]]] = {
    "hips": (None, (0, 95, 0)),
    "spine": ("hips", (0, 10, 0)), "spine1": ("spine", (0, 15, 0)), "spine2": ("spine1", (0, 15, 0)),
    "neck": ("spine2", (0, 12, 0)), "head": ("neck", (0, 10, 2)), "head_end": ("head", (0, 18, 0)),
    **{f"{s}_{k}": v for s, sx in (("l", 1), ("r", -1)) for k, v in {
        "upleg": ("hips", (9 * sx, -5, 0)), "leg": (f"{s}_upleg", (0, -43, 0)), "foot": (f"{s}_leg", (0, -42, 0)),
        "toe": (f"{s}_foot", (0, -8, 14)),
        "clav": ("spine2", (3 * sx, 8, 0)), "arm": (f"{s}_clav", (13 * sx, -2, 0)),
        "forearm": (f"{s}_arm", (28 * sx, 0, 0)), "hand": (f"{s}_forearm", (25 * sx, 0, 0)),
        "finger": (f"{s}_hand", (8 * sx, 0, 0)),
    }.items()},
}
#: artraj15 joint -> body slot it is at (metres below)
AT = {"l_hip": "l_upleg", "r_hip": "r_upleg", "l_knee": "l_leg", "r_knee": "r_leg", "l_ankle": "l_foot",
      "r_ankle": "r_foot", "l_shoulder": "l_arm", "r_shoulder": "r_arm", "l_elbow": "l_forearm",
      "r_elbow": "r_forearm", "l_wrist": "l_hand", "r_wrist": "r_hand"}
END = "<End Site>"


def slot_position_cm(slot: str) -> np.ndarray:
    p = np.zeros(3)
    while slot is not None:
        parent, off = BODY[slot]
        p += off
        slot = parent
    return p


def sided(template: dict[str, str]) -> dict[str, str]:
    """Expand ``{"upleg": "{S}UpLeg"}``-style templates: {S} Left/Right, {s} L/R, {c} l/r."""
    out = {}
    for slot, name in template.items():
        if "{" not in name:
            out[slot] = name
            continue
        for side, words in (("l", ("Left", "L", "l")), ("r", ("Right", "R", "r"))):
            out[f"{side}_{slot}"] = name.format(S=words[0], s=words[1], c=words[2])
    return out


def rig_bvh(names: dict[str, str], *, extras: tuple[tuple[str, str, tuple[float, float, float]], ...] = (),
            scale: float = 1.0, frames: int = 3, speed_cm: float = 4.0) -> str:
    """A BVH of BODY under ``names`` (slot -> joint name; a slot left out is skipped, its children
    moved up with its offset added; END writes an End Site). T-pose in every frame, the root
    walking along +z by ``speed_cm`` per frame. ``extras``: (name, parent slot, OFFSET cm) joints."""
    children: dict[str | None, list[tuple[str, np.ndarray]]] = {}

    def attach(slot: str, parent: str | None, off: np.ndarray) -> None:
        if slot in names:
            children.setdefault(parent, []).append((slot, off))
            parent, off = slot, np.zeros(3)
        for s, (p, o) in BODY.items():
            if p == slot:
                attach(s, parent, off + np.asarray(o, float))

    attach("hips", None, np.asarray(BODY["hips"][1], float))
    for name, parent, off in extras:
        children.setdefault(parent, []).append((name, np.asarray(off, float)))
    lines: list[str] = ["HIERARCHY"]

    def write(slot: str, off: np.ndarray, depth: int, root: bool) -> None:
        pad = "  " * depth
        name = names.get(slot, slot)
        offset = " ".join(f"{v * scale:.10g}" for v in off)
        if name == END:
            lines.extend([f"{pad}End Site", f"{pad}{{", f"{pad}  OFFSET {offset}", f"{pad}}}"])
            return
        lines.append(f"{pad}{'ROOT' if root else 'JOINT'} {name}")
        lines.extend([f"{pad}{{", f"{pad}  OFFSET {offset}"])
        chans = "Zrotation Xrotation Yrotation"
        if root:
            chans = "Xposition Yposition Zposition " + chans
        lines.append(f"{pad}  CHANNELS {len(chans.split())} {chans}")
        for child, coff in children.get(slot, []):
            write(child, coff, depth + 1, False)
        lines.append(f"{pad}}}")

    (root, root_off), = children[None]
    write(root, root_off * 0, 0, True)
    n_channels = 6 + 3 * (sum(1 for line in lines if line.strip().startswith("JOINT")))
    lines += ["MOTION", f"Frames: {frames}", "Frame Time: 0.0333333"]
    for f in range(frames):
        values = np.zeros(n_channels)
        values[:3] = np.array(root_off) * scale + np.array([0, 0, f * speed_cm * scale])
        lines.append(" ".join(f"{v:.10g}" for v in values))
    return "\n".join(lines) + "\n"


#: family -> (slot names, extra joints, head slot the artraj15 head sits at)
FAMILIES: dict[str, tuple[dict[str, str], tuple, str]] = {
    "mixamo": (
        {"hips": "mixamorig:Hips", "spine": "mixamorig:Spine", "spine1": "mixamorig:Spine1",
         "spine2": "mixamorig:Spine2", "neck": "mixamorig:Neck", "head": "mixamorig:Head",
         "head_end": "mixamorig:HeadTop_End",
         **sided({"upleg": "mixamorig:{S}UpLeg", "leg": "mixamorig:{S}Leg", "foot": "mixamorig:{S}Foot",
                  "toe": "mixamorig:{S}ToeBase", "clav": "mixamorig:{S}Shoulder", "arm": "mixamorig:{S}Arm",
                  "forearm": "mixamorig:{S}ForeArm", "hand": "mixamorig:{S}Hand",
                  "finger": "mixamorig:{S}HandIndex1"})},
        (), "head_end"),
    # LAFAN1 / Truebones: no namespace, no End Sites, the head is the Head joint
    "lafan1": (
        {"hips": "Hips", "spine": "Spine", "spine1": "Spine1", "spine2": "Spine2", "neck": "Neck", "head": "Head",
         **sided({"upleg": "{S}UpLeg", "leg": "{S}Leg", "foot": "{S}Foot", "toe": "{S}Toe", "clav": "{S}Shoulder",
                  "arm": "{S}Arm", "forearm": "{S}ForeArm", "hand": "{S}Hand"})},
        (), "head"),
    # HumanIK as MotionBuilder names a character: a prefix, roll bones inside the limbs
    "humanik": (
        {"hips": "Character1_Hips", "spine": "Character1_Spine", "spine1": "Character1_Spine1",
         "spine2": "Character1_Spine2", "neck": "Character1_Neck", "head": "Character1_Head", "head_end": END,
         **sided({"upleg": "Character1_{S}UpLeg", "leg": "Character1_{S}Leg", "foot": "Character1_{S}Foot",
                  "toe": "Character1_{S}ToeBase", "clav": "Character1_{S}Shoulder", "arm": "Character1_{S}Arm",
                  "forearm": "Character1_{S}ForeArm", "hand": "Character1_{S}Hand"})},
        tuple((f"Character1_{S}{b}Roll", f"{s}_{b.lower()}", (0, -20, 0) if "Leg" in b else (12 * x, 0, 0))
              for s, S, x in (("l", "Left", 1), ("r", "Right", -1)) for b in ("UpLeg", "Leg", "Arm", "ForeArm")),
        "head_end"),
    # the Bandai Namco names, as a T-posed rig (the real files are tested below)
    "bandai": (
        {"hips": "Hips", "spine": "Spine", "spine2": "Chest", "neck": "Neck", "head": "Head", "head_end": END,
         **sided({"upleg": "UpperLeg_{s}", "leg": "LowerLeg_{s}", "foot": "Foot_{s}", "toe": "Toes_{s}",
                  "clav": "Shoulder_{s}", "arm": "UpperArm_{s}", "forearm": "LowerArm_{s}", "hand": "Hand_{s}"})},
        (), "head_end"),
    # SMPL: L_Shoulder beside L_Collar is the shoulder, L_Foot the toes, L_Hand past L_Wrist; in metres
    "smpl": (
        {"hips": "Pelvis", "spine": "Spine1", "spine1": "Spine2", "spine2": "Spine3", "neck": "Neck",
         "head": "Head",
         **sided({"upleg": "{s}_Hip", "leg": "{s}_Knee", "foot": "{s}_Ankle", "toe": "{s}_Foot",
                  "clav": "{s}_Collar", "arm": "{s}_Shoulder", "forearm": "{s}_Elbow", "hand": "{s}_Wrist",
                  "finger": "{s}_Hand"})},
        (), "head"),
    # SMPL-X names; its eyes put the head at eye level
    "smplx": (
        {"hips": "pelvis", "spine": "spine1", "spine1": "spine2", "spine2": "spine3", "neck": "neck", "head": "head",
         **sided({"upleg": "{S}_hip", "leg": "{S}_knee", "foot": "{S}_ankle", "toe": "{S}_foot",
                  "clav": "{S}_collar", "arm": "{S}_shoulder", "forearm": "{S}_elbow", "hand": "{S}_wrist"})},
        (("jaw", "head", (0, 2, 3)), ("left_eye_smplhf", "head", (3, 8, 8)), ("right_eye_smplhf", "head", (-3, 8, 8))),
        "eyes"),
    # the Unreal mannequin (Rokoko's Unreal retarget names alike): twist bones inside the limbs
    "unreal": (
        {"hips": "pelvis", "spine": "spine_01", "spine1": "spine_02", "spine2": "spine_03", "neck": "neck_01",
         "head": "head",
         **sided({"upleg": "thigh_{c}", "leg": "calf_{c}", "foot": "foot_{c}", "toe": "ball_{c}",
                  "clav": "clavicle_{c}", "arm": "upperarm_{c}", "forearm": "lowerarm_{c}", "hand": "hand_{c}",
                  "finger": "index_01_{c}"})},
        tuple((f"{b}_twist_01_{c}", f"{s}_{slot}", (0, -20, 0) if slot == "upleg" else (12 * x, 0, 0))
              for s, c, x in (("l", "l", 1), ("r", "r", -1)) for b, slot in (("thigh", "upleg"), ("upperarm", "arm"))),
        "head"),
    # 3ds Max Biped and Blender's metarig, for the other side conventions
    "biped": (
        {"hips": "Bip01_Pelvis", "spine": "Bip01_Spine", "spine1": "Bip01_Spine1", "spine2": "Bip01_Spine2",
         "neck": "Bip01_Neck", "head": "Bip01_Head", "head_end": "Bip01_HeadNub",
         **sided({"upleg": "Bip01_{s}_Thigh", "leg": "Bip01_{s}_Calf", "foot": "Bip01_{s}_Foot",
                  "toe": "Bip01_{s}_Toe0", "clav": "Bip01_{s}_Clavicle", "arm": "Bip01_{s}_UpperArm",
                  "forearm": "Bip01_{s}_Forearm", "hand": "Bip01_{s}_Hand"})},
        (), "head_end"),
    "blender": (
        {"hips": "spine", "spine": "spine.001", "spine1": "spine.002", "spine2": "spine.003", "neck": "spine.004",
         "head": "head", "head_end": END,
         **sided({"upleg": "thigh.{s}", "leg": "shin.{s}", "foot": "foot.{s}", "toe": "toe.{s}",
                  "clav": "shoulder.{s}", "arm": "upper_arm.{s}", "forearm": "forearm.{s}", "hand": "hand.{s}"})},
        (), "head_end"),
}
#: family -> (unit written, metres per unit), one family per unit the detection must find
UNITS = {"mixamo": ("cm", 0.01), "lafan1": ("cm", 0.01), "humanik": ("cm", 0.01), "bandai": ("cm", 0.01),
         "smpl": ("m", 1.0), "smplx": ("m", 1.0), "unreal": ("mm", 0.001), "biped": ("inch", 0.0254),
         "blender": ("m", 1.0)}
#: family -> rig joint expected for three joints where the rigs disagree on words
EXPECTED_SOURCES = {
    "mixamo": {"l_shoulder": "mixamorig:LeftArm", "l_ankle": "mixamorig:LeftFoot", "head": "mixamorig:HeadTop_End"},
    "smpl": {"l_shoulder": "L_Shoulder", "l_ankle": "L_Ankle", "l_wrist": "L_Wrist"},
    "bandai": {"l_shoulder": "UpperArm_L", "l_elbow": "LowerArm_L", "head": "Head_end"},
    "unreal": {"l_hip": "thigh_l", "l_shoulder": "upperarm_l", "l_knee": "calf_l"},
    "humanik": {"l_hip": "Character1_LeftUpLeg", "l_knee": "Character1_LeftLeg", "l_elbow": "Character1_LeftForeArm"},
}


def write_rig(tmp_path: Path, family: str, **kw) -> Path:
    names, extras, _ = FAMILIES[family]
    unit = UNITS[family][1]
    text = rig_bvh(names, extras=extras, scale=0.01 / unit, **kw)
    path = tmp_path / f"{family}.bvh"
    path.write_text(text)
    return path


def expected_head_m(family: str) -> np.ndarray:
    where = FAMILIES[family][2]
    if where == "eyes":
        return (slot_position_cm("head") + np.array([0, 8, 8])) / 100
    return slot_position_cm(where) / 100


@pytest.mark.parametrize("family", FAMILIES)
def test_family_mapped_by_name(tmp_path: Path, family: str) -> None:
    """Every artraj15 joint where the body puts it (to 1e-6 m), in metres whatever the file's unit."""
    m = load_mocap(write_rig(tmp_path, family))
    d = m.diagnostics
    assert d["scheme"] == "by_name"
    assert d["unit"] == UNITS[family][0]
    assert not d["sides"]["swapped"] and d["sides"]["cue"] == "toes" and d["sides"]["mirrored_fraction"] == 0.0
    X0 = m.positions_world[0]
    for joint, slot in AT.items():
        np.testing.assert_allclose(X0[JOINTS.index(joint)], slot_position_cm(slot) / 100, atol=1e-6, err_msg=joint)
    np.testing.assert_allclose(X0[JOINTS.index("head")], expected_head_m(family), atol=1e-6)
    # pelvis and neck are the midpoints of the hips and of the shoulders
    np.testing.assert_allclose(X0[JOINTS.index("pelvis")], [0, 0.90, 0], atol=1e-6)
    np.testing.assert_allclose(X0[JOINTS.index("neck")], [0, 1.41, 0], atol=1e-6)
    # the root walked 4 cm a frame along +z
    np.testing.assert_allclose(m.positions_world[2, :, 2] - X0[:, 2], 0.08, atol=1e-9)
    for joint, rig_joint in EXPECTED_SOURCES.get(family, {}).items():
        assert d["joint_sources"][joint] == [rig_joint], joint


@pytest.mark.parametrize("family", FAMILIES)
def test_family_body_makes_sense(tmp_path: Path, family: str) -> None:
    """Left on the subject's left (+x facing +z), hips below shoulders, a plausible height."""
    m = load_mocap(write_rig(tmp_path, family))
    np.testing.assert_allclose(m.joint("l_hip")[:, 0] - m.joint("r_hip")[:, 0], 0.18, atol=1e-6)
    np.testing.assert_allclose(m.joint("l_shoulder")[:, 0] - m.joint("r_shoulder")[:, 0], 0.32, atol=1e-6)
    np.testing.assert_allclose(m.joint("l_shoulder")[:, 1] - m.joint("l_hip")[:, 1], 0.51, atol=1e-6)
    # Winter's height from the bone lengths: legs 0.85 m, spine 0.51, neck-head 0.16 to 0.34
    assert 1.6 < m.diagnostics["height_m"] < 2.1
    head_over_ankles = m.joint("head")[0, 1] - m.joint("l_ankle")[0, 1]
    assert 1.52 - 1e-6 <= head_over_ankles <= 1.70 + 1e-6


def test_side_conventions() -> None:
    """Side words before, after or glued, any case, any separator, with or without a namespace."""
    cases = {
        "LeftUpLeg": ("l", "upleg"), "RightForeArm": ("r", "forearm"), "UpperLeg_L": ("l", "upperleg"),
        "LowerArm_R": ("r", "lowerarm"), "L_Hip": ("l", "hip"), "R_Knee": ("r", "knee"),
        "left_hip": ("l", "hip"), "right_wrist": ("r", "wrist"), "thigh_l": ("l", "thigh"),
        "calf_r": ("r", "calf"), "thigh.L": ("l", "thigh"), "upper_arm.R": ("r", "upperarm"),
        "lThigh": ("l", "thigh"), "rShldr": ("r", "shldr"), "lfemur": ("l", "femur"), "rradius": ("r", "radius"),
        "Bip01_L_Calf": ("l", "calf"), "mixamorig7:LeftHand": ("l", "hand"), "Hand_l": ("l", "hand"),
        "Foot-R": ("r", "foot"), "LEFT_ELBOW": ("l", "elbow"), "grp|RightShoulder": ("r", "shoulder"),
        # not a limb joint: words after the part, no part, both sides
        "LeftArmRoll": ("l", None), "LeftHandIndex1": ("l", None), "upperarm_twist_01_l": ("l", None),
        "LHipJoint": ("l", None), "Hips": (None, None), "LeftRightThing": (None, None),
        "Head_end": (None, "headend"), "HeadTop_End": (None, "headtopend"), "radius": (None, "radius"),
    }
    for name, (side, part) in cases.items():
        got = read_name(name)
        assert (got.side, got.part) == (side, part), name


# ---- real files: Bandai Namco ---------------------------------------------------------------------


@pytest.mark.parametrize("path", [BANDAI_WALK, BANDAI_BACK])
def test_bandai_namco(path: Path) -> None:
    """The issue's example rig, refused before: every joint found, in cm, OFFSETs in the channels."""
    m = load_mocap(path)
    d = m.diagnostics
    assert d["scheme"] == "by_name" and d["unit"] == "cm" and d["position_channels"] == "replace OFFSET"
    assert m.n_frames == 31 and m.fps == pytest.approx(30.0, rel=1e-4)
    assert d["joint_sources"]["l_hip"] == ["UpperLeg_L"] and d["joint_sources"]["l_shoulder"] == ["UpperArm_L"]
    assert d["joint_sources"]["head"] == ["Head_end"]
    assert not d["sides"]["swapped"] and d["sides"]["mirrored_fraction"] == 0.0 and d["sides"]["frames"] == 31
    # the file's own bone lengths, in metres: thigh 39.08 cm, shank 40.99, forearm 22.29
    for a, b, cm in (("l_hip", "l_knee", 39.0811), ("r_knee", "r_ankle", 40.9854), ("l_elbow", "l_wrist", 22.2916)):
        length = np.linalg.norm(m.joint(a) - m.joint(b), axis=-1)
        np.testing.assert_allclose(length, cm / 100, atol=1e-5)
    # walking: the hips 0.70-0.78 m over the ankle joints (legs 0.80 m, knees bent), the head 1.33 m
    ankles_y = 0.5 * (m.joint("l_ankle")[:, 1] + m.joint("r_ankle")[:, 1])
    assert 0.70 < np.mean(m.joint("pelvis")[:, 1] - ankles_y) < 0.78
    assert 1.25 < np.mean(m.joint("head")[:, 1] - ankles_y) < 1.45
    assert 1.45 < d["height_m"] < 1.7
    assert np.all(m.joint("pelvis")[:, 1] < m.joint("neck")[:, 1] - 0.3)


def test_bandai_left_is_the_subjects_left() -> None:
    """Walking forward along +z the left hip is at +x; walking backwards along -z, facing +z, too."""
    for path, direction in ((BANDAI_WALK, 1.0), (BANDAI_BACK, -1.0)):
        m = load_mocap(path)
        travel = m.joint("pelvis")[-1] - m.joint("pelvis")[0]
        assert direction * travel[2] > 1.0 and abs(travel[0]) < 0.2  # metres in one second
        across = m.joint("l_hip") - m.joint("r_hip")
        assert np.all(across[:, 0] > 0.10) and np.all(np.abs(across[:, 2]) < 0.06)


def test_position_channels_repeating_offsets_replace_them() -> None:
    """Read by adding, the Bandai bones would be twice their OFFSET (hips 1.86 m high)."""
    b = read_bvh(BANDAI_WALK)
    assert b.positions_replace
    for replace, factor in ((True, 1.0), (False, 2.0)):
        P = dataclasses.replace(b, positions_replace=replace).positions()
        thigh = np.linalg.norm(P[:, b.index("LowerLeg_L")] - P[:, b.index("UpperLeg_L")], axis=-1)
        np.testing.assert_allclose(thigh, factor * 39.0811, atol=1e-3)
    hips_y = P[:, b.index("Hips"), 1]  # read by adding (the last P): the OFFSET's 94 cm on top of the channel's
    assert 180 < hips_y.mean() < 190
    # a file without position channels below the root reads as before (the root's are added)
    text = rig_bvh(FAMILIES["lafan1"][0])
    assert not parse_bvh(text).positions_replace


# ---- joint maps ----------------------------------------------------------------------------------


#: an unknown rig: Japanese body-part names, in cm
ODD_NAMES = {"hips": "Koshi", "spine": "Sebone1", "spine1": "Sebone2", "spine2": "Mune", "neck": "Kubi",
             "head": "Atama", "head_end": END,
             **sided({"upleg": "Momo{s}", "leg": "Sune{s}", "foot": "Ashikubi{s}", "toe": "Tsumasaki{s}",
                      "clav": "Sakotsu{s}", "arm": "Kata{s}", "forearm": "Hiji{s}", "hand": "Tekubi{s}"})}
ODD_MAP = {"l_hip": "MomoL", "r_hip": "MomoR", "l_knee": "SuneL", "r_knee": "SuneR", "l_ankle": "AshikubiL",
           "r_ankle": "AshikubiR", "l_shoulder": "KataL", "r_shoulder": "KataR", "l_elbow": "HijiL",
           "r_elbow": "HijiR", "l_wrist": "TekubiL", "r_wrist": "TekubiR", "head": "Atama_end"}


def write_json(path: Path, data: object) -> Path:
    path.write_text(json.dumps(data) if not isinstance(data, str) else data)
    return path


def test_unknown_rig_lists_its_joints_and_the_missing_ones(tmp_path: Path) -> None:
    path = tmp_path / "odd.bvh"
    path.write_text(rig_bvh(ODD_NAMES))
    with pytest.raises(InputError) as e:
        load_mocap(path)
    msg = str(e.value)
    assert msg.startswith("odd.bvh: cannot map the skeleton to artraj15: missing l_hip, r_hip, l_shoulder, "
                          "r_shoulder, head, l_elbow, r_elbow, l_wrist, r_wrist, l_knee, r_knee, l_ankle, r_ankle "
                          "(l_hip: no joint named like LeftUpLeg, UpperLeg_L, thigh_l, L_Hip; ")
    assert ("the skeleton's 23 joints: Koshi, Sebone1, Sebone2, Mune, Kubi, Atama, Atama_end, SakotsuL, KataL, "
            "HijiL, TekubiL, SakotsuR") in msg
    assert '--joint-map FILE.json with {"l_hip": "<joint>", ...}' in msg


def test_joint_map_maps_an_unknown_rig(tmp_path: Path) -> None:
    path = tmp_path / "odd.bvh"
    path.write_text(rig_bvh(ODD_NAMES))
    jmap = write_json(tmp_path / "odd.json", ODD_MAP)
    m = load_mocap(path, joint_map=jmap)
    assert m.diagnostics["scheme"] == "joint_map" and m.diagnostics["joint_map"] == str(jmap)
    X0 = m.positions_world[0]
    for joint, slot in AT.items():
        np.testing.assert_allclose(X0[JOINTS.index(joint)], slot_position_cm(slot) / 100, atol=1e-6, err_msg=joint)
    np.testing.assert_allclose(m.joint("head")[0], slot_position_cm("head_end") / 100, atol=1e-6)


def test_joint_map_overrides_and_completes_the_names(tmp_path: Path) -> None:
    """A partial map: its entries win (a list is averaged), the rest is found by name."""
    path = write_rig(tmp_path, "mixamo")
    jmap = write_json(tmp_path / "head.json", {"head": ["mixamorig:Head", "mixamorig:HeadTop_End"],
                                               "pelvis": "mixamorig:Hips"})
    m = load_mocap(path, joint_map=jmap)
    head = 0.5 * (slot_position_cm("head") + slot_position_cm("head_end")) / 100
    np.testing.assert_allclose(m.joint("head")[0], head, atol=1e-6)
    np.testing.assert_allclose(m.joint("pelvis")[0], [0, 0.95, 0], atol=1e-6)  # the Hips joint, not the midpoint
    np.testing.assert_allclose(m.joint("l_knee")[0], slot_position_cm("l_leg") / 100, atol=1e-6)
    assert m.diagnostics["joint_sources"]["l_knee"] == ["mixamorig:LeftLeg"]


def test_joint_map_leaving_joints_out_names_them(tmp_path: Path) -> None:
    path = tmp_path / "odd.bvh"
    path.write_text(rig_bvh(ODD_NAMES))
    partial = {k: v for k, v in ODD_MAP.items() if not k.startswith("r_")}
    jmap = write_json(tmp_path / "partial.json", partial)
    with pytest.raises(InputError, match=r"odd.bvh: cannot map the skeleton to artraj15 after the joint map "
                                         r".*partial.json: missing r_hip, r_shoulder, r_elbow, r_wrist, "
                                         r"r_knee, r_ankle \(.*joints: Koshi"):
        load_mocap(path, joint_map=jmap)


@pytest.mark.parametrize(("content", "message"), [
    ('{"l_hip": "MomoL",\n "l_knee" "SuneL"}', r"bad.json:2:11: not valid JSON: Expecting ':' delimiter"),
    ("[1, 2]", r"bad.json: a JSON list, expected an object"),
    ("{}", r"bad.json: empty"),
    ('{"l_knees": "SuneL"}', r"bad.json: key 'l_knees' is not an artraj15 joint; expected pelvis, l_hip"),
    ('{"l_knee": 3}', r"bad.json: key 'l_knee': 3, expected a rig joint name"),
    ('{"head": []}', r"bad.json: key 'head': \[\], expected a rig joint name or a non-empty list"),
    ('{"l_knee": "SuneLL"}', r"bad.json: key 'l_knee': no joint 'SuneLL' in odd.bvh \(did you mean 'SuneL'"),
])
def test_bad_joint_map(tmp_path: Path, content: str, message: str) -> None:
    path = tmp_path / "odd.bvh"
    path.write_text(rig_bvh(ODD_NAMES))
    with pytest.raises(InputError, match=r"--joint-map .*" + message):
        load_mocap(path, joint_map=write_json(tmp_path / "bad.json", content))


def test_missing_joint_map_file(tmp_path: Path) -> None:
    with pytest.raises(InputError, match=r"--joint-map .*nothere.json: cannot read"):
        load_mocap(write_rig(tmp_path, "mixamo"), joint_map=tmp_path / "nothere.json")


@pytest.mark.parametrize("command", ["synth", "render"])
def test_cli_joint_map_and_units(tmp_path: Path, capsys: pytest.CaptureFixture[str], command: str) -> None:
    """``--joint-map`` and ``--units`` on the commands that read motion capture; bad input exits 2."""
    path = tmp_path / "odd.bvh"
    path.write_text(rig_bvh(ODD_NAMES, frames=40))
    bad = write_json(tmp_path / "bad.json", '{"l_knee": "SuneLL"}')
    assert main([command, str(path), "--out", str(tmp_path / "run"), "--joint-map", str(bad)]) == 2
    err = capsys.readouterr().err
    assert f"artraj {command}: error: --joint-map {bad}: key 'l_knee': no joint 'SuneLL'" in err
    assert "Traceback" not in err
    with pytest.raises(SystemExit) as e:  # argparse's own exit for a unit it does not know
        main([command, str(path), "--out", str(tmp_path / "run"), "--units", "feet"])
    assert e.value.code == 2 and "invalid choice: 'feet'" in capsys.readouterr().err


def test_cli_synth_reads_a_mapped_rig(tmp_path: Path) -> None:
    """``artraj synth RIG --joint-map MAP --units cm``: the truth holds the rig's body in metres."""
    path = tmp_path / "odd.bvh"
    path.write_text(rig_bvh(ODD_NAMES, frames=40))
    good = write_json(tmp_path / "odd.json", ODD_MAP)
    out = tmp_path / "run"
    assert main(["synth", str(path), "--out", str(out), "--joint-map", str(good), "--units", "cm",
                 "--frames", "30", "--fps", "30", "--camera", "stationary_near", "--no-jitter"]) == 0
    truth = json.loads((out / "truth" / "motion.json").read_text())
    X = np.array([f["positions_world"] for f in truth["frames"]], dtype=float)
    assert X.shape == (30, 15, 3)
    index = truth["joints"].index
    np.testing.assert_allclose(np.linalg.norm(X[:, index("l_hip")] - X[:, index("r_hip")], axis=-1), 0.18, atol=1e-5)
    np.testing.assert_allclose(X[:, index("l_knee"), 1] - X[:, index("l_ankle"), 1], 0.42, atol=1e-5)
    assert truth["diagnostics"]["scheme"] == "joint_map" and truth["diagnostics"]["unit"] == "cm"


def test_units_override_and_mm(tmp_path: Path) -> None:
    """``units=`` overrides the detection; a file in mm is detected as mm."""
    path = write_rig(tmp_path, "unreal")  # written in mm
    auto = load_mocap(path)
    assert auto.diagnostics["unit"] == "mm" and auto.diagnostics["unit_rule"].startswith("auto: estimated height")
    assert auto.diagnostics["unit_scale_m"] == 0.001
    cm = load_mocap(path, units="cm")
    np.testing.assert_allclose(cm.positions_world, 10 * auto.positions_world, rtol=1e-12)
    assert cm.diagnostics["unit_rule"] == "given"
    with pytest.raises(InputError, match=r"units='feet' but expected 'auto' or one of m, cmu, inch, cm, mm"):
        load_mocap(path, units="feet")


@pytest.mark.parametrize(("scale", "unit"), [(1.0, "cm"), (10.0, "mm"), (0.01, "m"), (1 / 2.54, "inch")])
def test_unit_detected_from_height(tmp_path: Path, scale: float, unit: str) -> None:
    """One rig written in each unit: the same metres out."""
    path = tmp_path / "mixamo.bvh"
    path.write_text(rig_bvh(FAMILIES["mixamo"][0], scale=scale))
    m = load_mocap(path)
    assert m.diagnostics["unit"] == unit
    np.testing.assert_allclose(m.joint("l_knee")[0], slot_position_cm("l_leg") / 100, atol=1e-6)


# ---- bad rigs ------------------------------------------------------------------------------------


def test_missing_limb_chain_is_refused_naming_the_joints(tmp_path: Path) -> None:
    names = {k: v for k, v in FAMILIES["mixamo"][0].items() if k not in ("l_arm", "l_forearm", "l_hand", "l_finger")}
    path = tmp_path / "onearm.bvh"
    path.write_text(rig_bvh(names))
    with pytest.raises(InputError, match=r"onearm.bvh: cannot map the skeleton to artraj15: missing l_shoulder, "
                                         r"l_elbow, l_wrist \(l_elbow: no joint named like LeftForeArm, LowerArm_L, "
                                         r"lowerarm_l, L_Elbow; l_wrist: no joint named like LeftHand"):
        load_mocap(path)


def test_limb_chain_out_of_order_is_refused(tmp_path: Path) -> None:
    """A left forearm hanging off the right arm is not a left arm."""
    names = dict(FAMILIES["lafan1"][0])
    del names["l_forearm"], names["l_hand"]
    extras = (("LeftForeArm", "r_arm", (28, 0, 0)), ("LeftHand", "LeftForeArm", (25, 0, 0)))
    path = tmp_path / "crossed.bvh"
    path.write_text(rig_bvh(names, extras=extras))
    with pytest.raises(InputError, match=r"missing l_shoulder, l_elbow, l_wrist \(l_elbow 'LeftForeArm' is not "
                                         r"below l_shoulder 'LeftArm' in the hierarchy\)"):
        load_mocap(path)


def test_zero_length_bone_is_refused_naming_it(tmp_path: Path) -> None:
    text = rig_bvh(FAMILIES["mixamo"][0]).replace("JOINT mixamorig:LeftLeg\n    {\n      OFFSET 0 -43 0",
                                                  "JOINT mixamorig:LeftLeg\n    {\n      OFFSET 0 0 0")
    path = tmp_path / "zero.bvh"
    path.write_text(text)
    with pytest.raises(InputError, match=r"zero.bvh: bone l_hip -> l_knee \(mixamorig:LeftUpLeg -> "
                                         r"mixamorig:LeftLeg\) has zero length"):
        load_mocap(path)


def test_hips_at_one_point_are_refused(tmp_path: Path) -> None:
    text = rig_bvh(FAMILIES["smpl"][0])
    for side in ("9", "-9"):
        text = text.replace(f"OFFSET {side} -5 0", "OFFSET 0 -5 0")
    path = tmp_path / "onehip.bvh"
    path.write_text(text)
    with pytest.raises(InputError, match=r"bone pelvis -> l_hip \(midpoint of L_Hip, R_Hip -> L_Hip\) has zero"):
        load_mocap(path)


def mirrored_rig(tmp_path: Path, family: str = "mixamo") -> Path:
    """The rig with every OFFSET's x negated: "Left" joints on the subject's right, toes still forward."""
    names, extras, _ = FAMILIES[family]
    mirror = {s: (p, (-o[0], o[1], o[2])) for s, (p, o) in BODY.items()}
    saved = dict(BODY)
    BODY.update(mirror)
    try:
        text = rig_bvh(names, extras=extras)
    finally:
        BODY.update(saved)
    path = tmp_path / f"{family}_mirrored.bvh"
    path.write_text(text)
    return path


def test_mirrored_rig_is_swapped_with_a_warning(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    with caplog.at_level(logging.WARNING, logger="artraj.pipeline.mocap"):
        m = load_mocap(mirrored_rig(tmp_path))
    assert "the left joints lie on the subject's right in 100% of 3 frames (judged by the toes)" in caplog.text
    assert m.diagnostics["sides"]["swapped"] and m.diagnostics["sides"]["mirrored_fraction"] == 1.0
    assert m.diagnostics["joint_sources"]["l_hip"] == ["mixamorig:RightUpLeg"]
    # after the swap the left hip is on the subject's left again: +x, facing +z
    np.testing.assert_allclose(m.joint("l_hip")[0], [0.09, 0.90, 0], atol=1e-6)
    np.testing.assert_allclose(m.joint("l_wrist")[0], [0.69, 1.41, 0], atol=1e-6)


def test_mirrored_rig_judged_by_the_knees_without_toes(tmp_path: Path) -> None:
    """No joints below the ankles: the bent knees tell forward (here bent 20 degrees, knees forward)."""
    names = {k: v for k, v in FAMILIES["smpl"][0].items() if not k.endswith("toe")}
    text = rig_bvh(names, frames=2)
    b = parse_bvh(text)
    assert not any("Foot" in n for n in b.names)
    # bend both hips forward and the knees back by 20 degrees: Xrotation of L_Hip/R_Hip -20, knees +40
    cols = b.channel_columns()
    motion = b.motion.copy()
    for name, angle in (("L_Hip", -20), ("R_Hip", -20), ("L_Knee", 40), ("R_Knee", 40)):
        j = b.index(name)
        motion[:, cols[j][list(b.channels[j]).index("Xrotation")]] = angle
    body = "\n".join(" ".join(f"{v:.6g}" for v in row) for row in motion)
    head, _, _ = text.partition("Frame Time: 0.0333333\n")
    normal = tmp_path / "bent.bvh"
    normal.write_text(head + "Frame Time: 0.0333333\n" + body + "\n")
    m = load_mocap(normal, units="m")
    assert m.diagnostics["sides"]["cue"] == "knees" and not m.diagnostics["sides"]["swapped"]
    knee_forward = m.joint("l_knee")[0, 2] - 0.5 * (m.joint("l_hip")[0, 2] + m.joint("l_ankle")[0, 2])
    assert knee_forward > 0.05
    swapped = head.replace("L_", "TMP_").replace("R_", "L_").replace("TMP_", "R_")
    mirrored = tmp_path / "bent_mirrored.bvh"
    mirrored.write_text(swapped + "Frame Time: 0.0333333\n" + body + "\n")
    m2 = load_mocap(mirrored, units="m")
    assert m2.diagnostics["sides"]["swapped"] and m2.diagnostics["sides"]["cue"] == "knees"
    np.testing.assert_allclose(m2.positions_world, m.positions_world, atol=1e-9)


def test_mirrored_joint_map_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "odd.bvh"
    path.write_text(rig_bvh(ODD_NAMES))
    swapped = {("r_" + k[2:] if k.startswith("l_") else "l_" + k[2:] if k.startswith("r_") else k): v
               for k, v in ODD_MAP.items()}
    jmap = write_json(tmp_path / "swapped.json", swapped)
    with pytest.raises(InputError, match=r"--joint-map .*swapped.json: its left joints lie on the subject's right "
                                         r"in 100% of 3 frames \(judged by the toes\); swap the l_ and r_ entries"):
        load_mocap(path, joint_map=jmap)


def test_named_schemes_still_first(tmp_path: Path) -> None:
    """A LAFAN1-style rig with a Head End Site has the CMU MotionBuilder scheme's names: read by it,
    the same joints as by name."""
    names = dict(FAMILIES["lafan1"][0], head_end=END)
    path = tmp_path / "lafan_end.bvh"
    path.write_text(rig_bvh(names))
    m = load_mocap(path)
    assert m.diagnostics["scheme"] == "cmu_motionbuilder"
    np.testing.assert_allclose(m.joint("head")[0], slot_position_cm("head_end") / 100, atol=1e-6)
    np.testing.assert_allclose(m.joint("l_shoulder")[0], slot_position_cm("l_arm") / 100, atol=1e-6)


def test_corpus_and_prior_build_with_a_joint_map(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A corpus of an unknown rig: skipped without the map, read with it (and cached apart)."""
    from artraj.pipeline.corpus import load_corpus

    root = tmp_path / "corpus"
    root.mkdir()
    rig = rig_bvh(ODD_NAMES, frames=60)
    for trial in ("01", "02"):
        (root / f"odd_{trial}.bvh").write_text(rig)
    (root / "index.tsv").write_text(
        "subject\ttrial\tfile\tformat\tfps\tdescription\tfamily\tprimary\n"
        "90\t01\todd_01.bvh\tbvh\t30\twalk\tlocomotion\t1\n90\t02\todd_02.bvh\tbvh\t30\twalk\tlocomotion\t1\n")
    jmap = write_json(tmp_path / "odd.json", ODD_MAP)
    cache = tmp_path / "cache"
    without = load_corpus(root, cache_dir=cache)
    assert not without.clips and len(without.failures) == 2
    assert "cannot map the skeleton to artraj15" in without.failures[0][1]
    with_map = load_corpus(root, cache_dir=cache, joint_map=jmap)
    assert with_map.names() == ["90_01", "90_02"] and not with_map.failures and with_map.from_cache == 0
    X = with_map.clips[0].positions_world
    np.testing.assert_allclose(np.linalg.norm(X[:, JOINTS.index("l_hip")] - X[:, JOINTS.index("r_hip")], axis=-1),
                               0.18, atol=1e-6)
    assert load_corpus(root, cache_dir=cache, joint_map=jmap).from_cache == 2
    assert len(load_corpus(root, cache_dir=cache).failures) == 2  # the map's conversions are not the plain ones
    bad = write_json(tmp_path / "bad.json", '{"knee": "SuneL"}')
    with pytest.raises(InputError, match=r"--joint-map .*bad.json: key 'knee' is not an artraj15 joint"):
        load_corpus(root, cache_dir=cache, joint_map=bad)
    out = tmp_path / "prior.npz"
    assert main(["prior", "build", str(root), "--out", str(out), "--cache", str(cache), "--joint-map", str(bad)]) == 2
    assert "artraj prior: error: --joint-map" in capsys.readouterr().err
    assert main(["prior", "build", str(root), "--out", str(out), "--cache", str(cache),
                 "--joint-map", str(jmap), "--units", "cm"]) == 0
    assert out.is_file()


def test_root_offset_at_rest_height_is_replaced_by_its_channels(tmp_path: Path) -> None:
    """Mixamo exported by Blender: root OFFSET the rest hip height (99.79 cm), channels the hips'
    position (96.5 cm): the hips at 96.5 cm, not 196; a displacement far from the OFFSET is added."""
    names = FAMILIES["mixamo"][0]
    text = rig_bvh(names, frames=2)
    mixamo = text.replace("ROOT mixamorig:Hips\n{\n  OFFSET 0 0 0", "ROOT mixamorig:Hips\n{\n  OFFSET 0 99.79 0")
    mixamo = mixamo.replace("\n0 95 0 ", "\n0 96.5 0 ").replace("\n0 95 4 ", "\n0 96.5 4 ")
    assert mixamo.count("96.5") == 2
    b = parse_bvh(mixamo)
    assert b.positions_replace
    np.testing.assert_allclose(b.positions()[:, 0], [[0, 96.5, 0], [0, 96.5, 4]], atol=1e-9)
    shifted = parse_bvh(mixamo.replace("\n0 96.5 0 ", "\n0 0 0 ").replace("\n0 96.5 4 ", "\n0 0 4 "))
    assert not shifted.positions_replace  # channels 99.79 cm from the OFFSET: displacements
    np.testing.assert_allclose(shifted.positions()[:, 0], [[0, 99.79, 0], [0, 99.79, 4]], atol=1e-9)


def test_implausible_height_is_warned(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    """A rig twice human size (a Mixamo character seen at 3.8 m in cm) is read, with a warning."""
    path = tmp_path / "giant.bvh"
    path.write_text(rig_bvh(FAMILIES["mixamo"][0], scale=2.2))
    with caplog.at_level(logging.WARNING, logger="artraj.pipeline.mocap"):
        m = load_mocap(path)
    assert m.diagnostics["unit"] == "cm" and 3.7 < m.diagnostics["height_m"] < 4.4
    assert "giant.bvh: the skeleton is" in caplog.text and "give --units" in caplog.text
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="artraj.pipeline.mocap"):
        load_mocap(write_rig(tmp_path, "mixamo"))
    assert "give --units" not in caplog.text


def test_side_check_without_any_cue(tmp_path: Path) -> None:
    """No toes and straight knees: nothing tells forward; read as named, None in the JSON diagnostics."""
    names = {k: v for k, v in FAMILIES["smpl"][0].items() if not k.endswith("toe")}
    path = tmp_path / "straight.bvh"
    path.write_text(rig_bvh(names))
    m = load_mocap(path)
    assert m.diagnostics["sides"] == {"cue": None, "frames": 0, "swapped": False, "mirrored_fraction": None}
    np.testing.assert_allclose(m.joint("l_hip")[0], [0.09, 0.90, 0], atol=1e-6)
    json.dumps(m.diagnostics, allow_nan=False)
