"""Any humanoid rig to artraj15 by its joint names, or by a joint map file.

The named schemes of :mod:`artraj.pipeline.mocap.artraj15` list exact joint names. This module reads
the names the way a person would, so that one matcher covers the rigs people have: Mixamo
(``mixamorig:LeftUpLeg``), LAFAN1 / Truebones / HumanIK / MotionBuilder (``LeftUpLeg``,
``LeftForeArm``, ``Character1_LeftArm``), the Bandai Namco dataset (``UpperLeg_L``,
``LowerArm_R``), SMPL (``L_Hip``, ``left_hip``), Unreal mannequin and Rokoko's retargets
(``thigh_l``, ``calf_l``, ``upperarm_l``), 3ds Max Biped (``Bip01_L_Thigh``), Blender
(``thigh.L``), Daz (``lThigh``), CMU's ASF (``lfemur``).

A name is read in three steps (:func:`read_name`):

1. A namespace up to the last ``:`` or ``|`` goes (``mixamorig7:``, a Maya group path).
2. It is split into lower-case words at ``_ . -``, at lower-to-upper case changes and at
   digits: ``Character1_LeftUpLeg`` -> ``character 1 left up leg``.
3. A side word (``left``/``l``, ``right``/``r``, anywhere; or a leading ``l``/``r`` glued to a
   body part, ``lfemur``) gives the side. The body part is the longest run of final words
   that spells one of :data:`PART_WORDS` (``up leg`` -> ``upleg``, not ``leg``); any other
   word before it (a rig prefix such as ``character 1`` or ``bip 01``) is ignored, and words
   after it make it another joint (``LeftArmRoll``, ``LeftHandIndex1``, ``upperarm_twist_01_l``
   are not the arm or the hand).

Where a rig has several joints for one role, :data:`PART_WORDS` ranks them: the shoulder
is ``UpperArm`` or ``Arm`` before ``Shoulder`` (Mixamo's and HumanIK's ``LeftShoulder`` is
the clavicle; CMU's and SMPL's, beside ``LeftCollar`` / ``L_Collar``, is the shoulder joint),
the ankle ``Ankle`` before ``Foot`` (SMPL's ``L_Foot`` is the toes), the wrist ``Wrist``
before ``Hand``. Each limb is then taken as a chain: the knee must lie below the hip and
the ankle below the knee in the hierarchy (elbow below shoulder, wrist below elbow); the
best-ranked chain that does wins. The head is a head end (``HeadTop_End``, the End Site of
``Head``) unless it coincides with its parent, else the midpoint of the eyes, else the head
joint itself (``pelvis`` and ``neck`` are derived, as for every scheme).

A joint map (``--joint-map FILE.json``) names rig joints explicitly, an object from artraj15
joint names to a rig joint name or a list of them (their mean):
``{"l_hip": "Koshi_L", "head": ["Me_L", "Me_R"]}``. Its entries override the matcher's;
the joints it leaves out are found by name.
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from artraj.core.skeleton import JOINTS

from ..errors import InputError

#: artraj15 limb role -> body-part words, best first (see the module docstring)
PART_WORDS: dict[str, tuple[str, ...]] = {
    "hip": ("upleg", "upperleg", "thigh", "legupper", "femur", "hip"),
    "knee": ("knee", "lowerleg", "lowleg", "leglower", "calf", "shin", "tibia", "leg"),
    "ankle": ("ankle", "foot"),
    "shoulder": ("upperarm", "uparm", "armupper", "arm", "humerus", "shldr", "shoulder"),
    "elbow": ("elbow", "forearm", "lowerarm", "lowarm", "armlower", "radius"),
    "wrist": ("wrist", "hand"),
}
#: words of a joint at the top of the head, best first (``Head_end`` is this reader's
#: name for the End Site of ``Head``)
HEAD_END_WORDS = ("headtopend", "headtop", "headend", "headnub", "headtip", "headsite")
HEAD_WORDS = ("head",)
EYE_WORDS = ("eye",)
#: limb chains, proximal first
CHAINS = (("hip", "knee", "ankle"), ("shoulder", "elbow", "wrist"))
#: words that say nothing about the joint (SMPL-X's ``left_eye_smplhf``)
NOISE_WORDS = frozenset({"smplhf"})

_SIDE_WORDS = {"left": "l", "l": "l", "right": "r", "r": "r"}
_ALL_PARTS = frozenset(w for ws in PART_WORDS.values() for w in ws) | set(HEAD_END_WORDS) | set(HEAD_WORDS) \
    | set(EYE_WORDS)
_TOKEN = re.compile(r"[A-Z]+(?=[A-Z][a-z])|[A-Z]?[a-z]+|[A-Z]+|\d+")


@dataclass(frozen=True)
class NameParts:
    """A joint name read as a side and a body part (:func:`read_name`)."""

    side: str | None  # "l", "r" or None
    part: str | None  # a word of PART_WORDS, HEAD_END_WORDS, HEAD_WORDS, EYE_WORDS, or None


def words(name: str) -> list[str]:
    """Lower-case words of a joint name without its namespace: ``mixamorig:LeftUpLeg`` -> left up leg."""
    bare = re.split(r"[:|]", name)[-1]
    return [w.lower() for w in _TOKEN.findall(bare)]


def read_name(name: str) -> NameParts:
    """Side and body part of a joint name (see the module docstring)."""
    ws = [w for w in words(name) if w not in NOISE_WORDS]
    sides = {_SIDE_WORDS[w] for w in ws if w in _SIDE_WORDS}
    side = sides.pop() if len(sides) == 1 else None
    rest = [w for w in ws if w not in _SIDE_WORDS] if side else list(ws)
    if side is None and len(sides) == 0 and rest:
        first = rest[0]  # a side glued to the part: lfemur, rhand, leftarm
        for glued, s in (("left", "l"), ("right", "r"), ("l", "l"), ("r", "r")):
            if first.startswith(glued) and first not in _ALL_PARTS and first[len(glued):] in _ALL_PARTS:
                side, rest = s, [first[len(glued):], *rest[1:]]
                break
    for k in range(len(rest)):  # the longest run of final words that is a part
        joined = "".join(rest[k:])
        if joined in _ALL_PARTS:
            return NameParts(side, joined)
    return NameParts(side, None)


def _descends(parents: Sequence[int], child: int, ancestor: int) -> bool:
    j = parents[child]
    while j >= 0:
        if j == ancestor:
            return True
        j = parents[j]
    return False


def _depth(parents: Sequence[int], j: int) -> int:
    d = 0
    while parents[j] >= 0:
        j, d = parents[j], d + 1
    return d


@dataclass(frozen=True)
class NameMatch:
    """What :func:`match_by_name` found.

    Attributes:
        sources: artraj15 joint (not pelvis, neck) -> rig joint names averaged.
        missing: artraj15 joint -> why it was not found.
    """

    sources: dict[str, tuple[str, ...]]
    missing: dict[str, str]


def _candidates(parsed: list[NameParts], parents: Sequence[int], side: str, role: str) -> list[int]:
    rank = {w: i for i, w in enumerate(PART_WORDS[role])}
    found = [j for j, p in enumerate(parsed) if p.side == side and p.part in rank]
    return sorted(found, key=lambda j: (rank[parsed[j].part], _depth(parents, j), j))


def _chain(names: Sequence[str], parsed: list[NameParts], parents: Sequence[int], side: str,
           roles: tuple[str, ...]) -> tuple[dict[str, int], dict[str, str]]:
    """The best-ranked chain of ``roles`` on one side whose joints descend one from the other."""
    cands = {r: _candidates(parsed, parents, side, r) for r in roles}
    absent = {f"{side}_{r}": f"no joint named like {_hint(side, r)}" for r in roles if not cands[r]}
    if absent:  # a part of a chain is not trusted: Mixamo's clavicle would pass for an armless shoulder
        lacks = f"the rest of its chain ({', '.join(absent)}) is missing"
        return {}, {f"{side}_{r}": absent.get(f"{side}_{r}", lacks) for r in roles}
    a, b, c = roles
    for i in cands[a]:
        for j in cands[b]:
            if not _descends(parents, j, i):
                continue
            for k in cands[c]:
                if _descends(parents, k, j):
                    return {a: i, b: j, c: k}, {}
    i, j, k = (cands[r][0] for r in roles)
    bad = (b, names[j], a, names[i]) if not _descends(parents, j, i) else (c, names[k], b, names[j])
    why = f"{side}_{bad[0]} {bad[1]!r} is not below {side}_{bad[2]} {bad[3]!r} in the hierarchy"
    return {}, {f"{side}_{r}": why for r in roles}


#: examples of each role's names, for the error messages (left side)
_EXAMPLES = {"hip": "LeftUpLeg, UpperLeg_L, thigh_l, L_Hip", "knee": "LeftLeg, LowerLeg_L, calf_l, L_Knee",
             "ankle": "LeftFoot, Foot_L, foot_l, L_Ankle", "shoulder": "LeftArm, UpperArm_L, upperarm_l, L_Shoulder",
             "elbow": "LeftForeArm, LowerArm_L, lowerarm_l, L_Elbow", "wrist": "LeftHand, Hand_L, hand_l, L_Wrist"}


def _hint(side: str, role: str) -> str:
    text = _EXAMPLES[role]
    if side == "r":
        text = text.replace("Left", "Right").replace("_L", "_R").replace("_l", "_r").replace("L_", "R_")
    return text


def match_by_name(names: Sequence[str], parents: Sequence[int], positions: np.ndarray) -> NameMatch:
    """artraj15 joints of a rig from its joint names (see the module docstring).

    Args:
        names: (N,) rig joint names, parents before children.
        parents: (N,) parent index of each joint, -1 for the root.
        positions: (F, N, 3) joint positions of a few frames, any unit (to skip a head end
            that coincides with its parent).

    Returns:
        The sources found and, for each artraj15 joint not found, why.
    """
    parsed = [read_name(n) for n in names]
    sources: dict[str, tuple[str, ...]] = {}
    missing: dict[str, str] = {}
    for side in ("l", "r"):
        for roles in CHAINS:
            got, why = _chain(names, parsed, parents, side, roles)
            sources |= {f"{side}_{r}": (names[j],) for r, j in got.items()}
            missing |= why
    head, why = _head(names, parsed, parents, positions)
    if head:
        sources["head"] = head
    else:
        missing["head"] = why
    return NameMatch({j: sources[j] for j in JOINTS if j in sources}, {j: missing[j] for j in JOINTS if j in missing})


def _head(names: Sequence[str], parsed: list[NameParts], parents: Sequence[int],
          positions: np.ndarray) -> tuple[tuple[str, ...], str]:
    P = np.asarray(positions, dtype=float)
    size = float(np.linalg.norm(np.ptp(P[0], axis=0))) if P.size else 0.0
    heads = [j for j, p in enumerate(parsed) if p.side is None and p.part in HEAD_WORDS]
    rank = {w: i for i, w in enumerate(HEAD_END_WORDS)}
    ends = sorted((j for j, p in enumerate(parsed) if p.side is None and p.part in rank),
                  key=lambda j: (rank[parsed[j].part], j))
    for j in ends:
        i = parents[j]
        if i >= 0 and np.median(np.linalg.norm(P[:, j] - P[:, i], axis=-1)) > 1e-3 * size:
            return (names[j],), ""
    eyes = {p.side: j for j, p in reversed(list(enumerate(parsed))) if p.side and p.part in EYE_WORDS}
    if len(eyes) == 2:
        return (names[eyes["l"]], names[eyes["r"]]), ""
    if heads:
        return (names[min(heads, key=lambda j: (_depth(parents, j), j))],), ""
    return (), "no joint named like Head, HeadTop_End or head"


# ---- joint map files -----------------------------------------------------------------------------


def read_joint_map(path: str | Path) -> dict[str, tuple[str, ...]]:
    """A joint map file: artraj15 joint -> rig joint names; InputError naming the file and key."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as e:
        raise InputError(f"--joint-map {p}: cannot read: {e.strerror}") from None
    except UnicodeDecodeError:
        raise InputError(f"--joint-map {p}: not UTF-8 text, expected a JSON object") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as e:
        raise InputError(f"--joint-map {p}:{e.lineno}:{e.colno}: not valid JSON: {e.msg}") from None
    return check_joint_map(data, str(p))


def check_joint_map(data: object, where: str = "joint map") -> dict[str, tuple[str, ...]]:
    """Validate a joint map's keys and value types (not yet against a rig)."""
    if not isinstance(data, dict):
        raise InputError(f"--joint-map {where}: a JSON {type(data).__name__}, expected an object "
                         f'{{"l_hip": "<rig joint>", ...}}')
    if not data:
        raise InputError(f"--joint-map {where}: empty, expected artraj15 joints as keys")
    out: dict[str, tuple[str, ...]] = {}
    for key, value in data.items():
        if key not in JOINTS:
            raise InputError(f"--joint-map {where}: key {key!r} is not an artraj15 joint; expected "
                             f"{', '.join(JOINTS)}")
        vals = [value] if isinstance(value, str) else value
        if not isinstance(vals, list) or not vals or not all(isinstance(v, str) and v for v in vals):
            raise InputError(f"--joint-map {where}: key {key!r}: {json.dumps(value)}, expected a rig joint "
                             "name or a non-empty list of them")
        out[key] = tuple(vals)
    return out


def joint_map_against_rig(joint_map: Mapping[str, Sequence[str]], names: Sequence[str], where: str,
                          source: str) -> None:
    """InputError naming the key whose rig joint is not in ``names``."""
    import difflib

    have = set(names)
    for key, vals in joint_map.items():
        for v in vals:
            if v not in have:
                close = difflib.get_close_matches(v, list(names), n=3)
                raise InputError(f"--joint-map {where}: key {key!r}: no joint {v!r} in {source}"
                                 + (f" (did you mean {', '.join(map(repr, close))}?)" if close else "")
                                 + f"; its joints: {', '.join(names)}")
