"""The Daz-friendly BVH (scheme ``daz``) on a small hand-written Daz hierarchy.

The hierarchy has the joints of the cgspeed Daz figure (no fingers), with the figure's own
offsets (artraj.pipeline.mocap.daz.CGSPEED_FIGURE_CM), a rest frame 0 as the cgspeed files have, and
a frame with known rotations. Nothing here needs the corpus.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from artraj.pipeline.errors import InputError
from artraj.pipeline.mocap import SCHEMES, detect_scheme, load_mocap, looks_like_added_tpose, read_bvh
from artraj.pipeline.mocap.daz import (
    ARM_DIRECTION_L,
    CGSPEED_FIGURE_CM,
    HEAD_END_ABOVE_HEAD_CM,
    HEAD_END_EYE_HEIGHTS,
    LEG_DIRECTION_L,
)

#: (joint, parent, has an End Site); offsets from the figure (the right side mirrors x)
HIERARCHY = (
    ("hip", None, False), ("abdomen", "hip", False), ("chest", "abdomen", False), ("neck", "chest", False),
    ("head", "neck", False), ("leftEye", "head", True), ("rightEye", "head", True),
    *((f"{s}{n}", p, n == "Hand") for s in "lr" for n, p in
      (("Collar", "chest"), ("Shldr", f"{s}Collar"), ("ForeArm", f"{s}Shldr"), ("Hand", f"{s}ForeArm"))),
    *((f"{s}{n}", p, n == "Foot") for s in "lr" for n, p in
      (("Buttock", "hip"), ("Thigh", f"{s}Buttock"), ("Shin", f"{s}Thigh"), ("Foot", f"{s}Shin"))),
)
JOINT_CHANNELS = "Zrotation Xrotation Yrotation"
ROOT_CHANNELS = "Xposition Yposition Zposition Zrotation Yrotation Xrotation"


def figure_offset(name: str) -> np.ndarray:
    if name == "hip":
        return np.zeros(3)
    if name in CGSPEED_FIGURE_CM:
        return np.array(CGSPEED_FIGURE_CM[name])
    return np.array(CGSPEED_FIGURE_CM["l" + name[1:]]) * (-1.0, 1.0, 1.0)


def daz_bvh(offsets: dict[str, np.ndarray], frames: list[dict[str, tuple[float, float, float]]],
            root_positions: list[tuple[float, float, float]]) -> str:
    """BVH text; ``frames[k][joint]`` = (Z, X, Y) degrees for joints, (Z, Y, X) for the root."""
    children: dict[str | None, list[tuple[str, bool]]] = {}
    for name, parent, end in HIERARCHY:
        children.setdefault(parent, []).append((name, end))

    def block(name: str, end: bool, depth: int) -> list[str]:
        pad = "  " * depth
        kind = "ROOT" if depth == 0 else "JOINT"
        o = offsets[name]
        lines = [f"{pad}{kind} {name}", f"{pad}{{", f"{pad}  OFFSET {float(o[0])!r} {float(o[1])!r} {float(o[2])!r}",
                 f"{pad}  CHANNELS {'6 ' + ROOT_CHANNELS if depth == 0 else '3 ' + JOINT_CHANNELS}"]
        for child, child_end in children.get(name, []):
            lines += block(child, child_end, depth + 1)
        if end:
            lines += [f"{pad}  End Site", f"{pad}  {{", f"{pad}    OFFSET 0 -1 1", f"{pad}  }}"]
        return lines + [f"{pad}}}"]

    def walk(name: str) -> list[str]:
        return [name] + [n for c, _ in children.get(name, []) for n in walk(c)]

    order = walk("hip")
    rows = []
    for angles, pos in zip(frames, root_positions):
        values = list(pos)
        for name in order:
            values += list(angles.get(name, (0.0, 0.0, 0.0)))
        rows.append(" ".join(repr(float(v)) for v in values))
    return "\n".join(["HIERARCHY", *block("hip", False, 0), "MOTION", f"Frames: {len(rows)}",
                      "Frame Time: 0.0083333", *rows]) + "\n"


#: frame 0: the rest pose (root rotation exactly zero); frame 1: root turned 90 degrees about Y
#: (channel order Z Y X), the left thigh 90 about X (Z X Y), the left upper arm 90 about Z
MOTION = [{}, {"hip": (0.0, 90.0, 0.0), "lThigh": (0.0, 90.0, 0.0), "lShldr": (90.0, 0.0, 0.0)}]
ROOT_POS = [(0.0, 95.0, 0.0), (3.0, 94.0, 2.0)]


def write_daz(tmp_path: Path, name: str, scale: float = 1.0, change: dict | None = None) -> Path:
    offsets = {n: figure_offset(n) * scale for n, _, _ in HIERARCHY} | (change or {})
    p = tmp_path / name
    p.write_text(daz_bvh(offsets, MOTION, [tuple(scale * np.array(r)) for r in ROOT_POS]))
    return p


def unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


def test_cgspeed_figure_loads_in_cm_with_limbs_reaimed(tmp_path: Path) -> None:
    path = write_daz(tmp_path, "60_01.bvh")
    bvh = read_bvh(path)
    with pytest.raises(InputError, match=r"closest scheme 'daz' misses head \(head_end\)"):
        detect_scheme(bvh.names)  # the raw file: head_end is added by load_mocap's preparation
    assert looks_like_added_tpose(bvh)
    m = load_mocap(path)
    d = m.diagnostics
    assert d["scheme"] == "daz" and d["daz_figure"] == "cgspeed" and d["daz_reaimed"]
    assert d["unit"] == "cm" and d["unit_scale_m"] == pytest.approx(0.01)
    assert d["tpose_frame0"] and not d["tpose_dropped"] and m.n_frames == 2
    J = {j: m.joint(j) for j in m.joints}
    thigh_m = 0.01 * np.linalg.norm(CGSPEED_FIGURE_CM["lShin"])
    forearm_m = 0.01 * np.linalg.norm(CGSPEED_FIGURE_CM["lHand"])
    # rest frame: the limbs point along the chain's measured direction, at the figure's lengths
    np.testing.assert_allclose(J["l_knee"][0] - J["l_hip"][0], thigh_m * unit(LEG_DIRECTION_L), atol=1e-9)
    np.testing.assert_allclose(J["r_knee"][0] - J["r_hip"][0],
                               thigh_m * unit(LEG_DIRECTION_L) * (-1, 1, 1), atol=1e-9)
    np.testing.assert_allclose(J["l_wrist"][0] - J["l_elbow"][0], forearm_m * unit(ARM_DIRECTION_L), atol=1e-9)
    # the hip joint is lThigh: root + lButtock + lThigh
    hip_cm = np.array(ROOT_POS[0]) + figure_offset("lButtock") + figure_offset("lThigh")
    np.testing.assert_allclose(J["l_hip"][0], 0.01 * hip_cm, atol=1e-9)
    head_joint_cm = np.array(ROOT_POS[0]) + sum(figure_offset(n) for n in ("abdomen", "chest", "neck", "head"))
    np.testing.assert_allclose(J["head"][0], 0.01 * (head_joint_cm + [0, HEAD_END_ABOVE_HEAD_CM, 0]), atol=1e-9)
    assert J["l_hip"][0][0] > J["r_hip"][0][0] and J["l_shoulder"][0][0] > J["r_shoulder"][0][0]
    # frame 1: the thigh's direction turns with its parent joint's rotation Ry(90) Rx(90)
    dx, dy, dz = thigh_m * unit(LEG_DIRECTION_L)
    np.testing.assert_allclose(J["l_knee"][1] - J["l_hip"][1], [dy, -dz, -dx], atol=1e-9)
    # the upper arm: Ry(90) Rz(90) applied to the arm direction
    ax, ay, az = unit(ARM_DIRECTION_L)
    upper_m = 0.01 * np.linalg.norm(CGSPEED_FIGURE_CM["lForeArm"])
    np.testing.assert_allclose(J["l_elbow"][1] - J["l_shoulder"][1], upper_m * np.array([az, ax, ay]), atol=1e-9)
    for j, length in (("l_knee", thigh_m), ("l_wrist", forearm_m)):
        parent = {"l_knee": "l_hip", "l_wrist": "l_elbow"}[j]
        np.testing.assert_allclose(np.linalg.norm(J[j] - J[parent], axis=1), length, atol=1e-9)


def test_rest_frame_dropped(tmp_path: Path) -> None:
    m = load_mocap(write_daz(tmp_path, "a.bvh"), drop_tpose=True)
    assert m.diagnostics["tpose_dropped"] and m.n_frames == 1
    full = load_mocap(write_daz(tmp_path, "b.bvh"))
    np.testing.assert_allclose(m.positions_world, full.positions_world[1:])


def test_rescaled_copy_reads_the_same(tmp_path: Path) -> None:
    """The salsa clips' redistributor divided the files by 128; they are read back in cm."""
    full = load_mocap(write_daz(tmp_path, "a.bvh"))
    small = load_mocap(write_daz(tmp_path, "b.bvh", scale=1 / 128))
    assert small.diagnostics["daz_figure"] == "cgspeed"
    assert small.diagnostics["unit"] == "1.28 m"
    np.testing.assert_allclose(small.positions_world, full.positions_world, atol=1e-9)


def test_other_daz_figure_is_mapped_as_it_stands(tmp_path: Path) -> None:
    shin = figure_offset("lShin") * 1.1
    path = write_daz(tmp_path, "other.bvh", change={"lShin": shin, "rShin": shin * (-1, 1, 1)})
    m = load_mocap(path)
    d = m.diagnostics
    assert d["scheme"] == "daz" and d["daz_figure"] == "other" and not d["daz_reaimed"]
    assert d["unit"] == "cm"  # from the estimated height, as for any file
    np.testing.assert_allclose(m.joint("l_knee")[0] - m.joint("l_hip")[0], 0.01 * shin, atol=1e-9)
    eye_y = CGSPEED_FIGURE_CM["leftEye"][1]
    neck = sum(figure_offset(n) for n in ("abdomen", "chest", "neck", "head")) + ROOT_POS[0]
    np.testing.assert_allclose(m.joint("head")[0], 0.01 * (neck + [0, HEAD_END_EYE_HEIGHTS * eye_y, 0]), atol=1e-9)


def test_scheme_is_registered() -> None:
    assert SCHEMES["daz"]["l_knee"] == ("lShin",) and SCHEMES["daz"]["head"] == ("head_end",)
