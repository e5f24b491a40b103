"""Mapping of motion-capture skeletons to the artraj15 joints (docs/formats.md).

Each scheme names, per artraj15 joint, the source joint(s) whose mean is that
joint; ``pelvis`` is always the midpoint of the hips and ``neck`` the midpoint
of the shoulders, as docs/formats.md defines them. ``l_`` is the subject's own
left: in all these skeletons the "Left"/``l``/``L_`` chain is the subject's
left (checked on the walking clips by the tests).

Schemes, checked against each other on clip 01_01 (BVH and ASF/AMC):

- ``cmu_bvh11``: the CMU "3dsMax-friendly" BVH (cgspeed), e.g. 131_*:
  LeftHip, LeftKnee, LeftAnkle, LeftShoulder (the humerus start; the clavicle
  is LeftCollar), LeftElbow, LeftWrist, head = the End Site of Head.
- ``cmu_motionbuilder``: the "MotionBuilder-friendly" BVH, e.g. 01_01:
  LeftUpLeg, LeftLeg, LeftFoot, LeftArm, LeftForeArm, LeftHand, Head's end.
- ``cc_base``: the CC_Base game rig of the cmu02_* clips: *_Thigh, *_Calf,
  *_Foot, *_Upperarm, *_Forearm, *_Hand; it has no head end joint, so head
  is the midpoint of the two eye joints (a point fixed on the head, near the
  nose that the 2D detectors report).
- ``daz``: the "Daz-friendly" BVH (cgspeed), e.g. 60_*, 94_*, 135_*: lThigh, lShin,
  lFoot, lShldr (the humerus start; the clavicle is lCollar), lForeArm, lHand; head =
  ``head_end``, which :func:`artraj.pipeline.mocap.daz.prepare_daz` adds above the head joint
  (and it re-aims the limbs of the cgspeed figure; see that module).
- ``cmu_asf``: the CMU ASF bones, a joint named after the bone starting
  there: lfemur (hip), ltibia (knee), lfoot (ankle), lhumerus (shoulder),
  lradius (elbow), lwrist (wrist); head = end of the head bone.

A rig that has all of no scheme's joints is read by its joint names
(:mod:`artraj.pipeline.mocap.rigs`) or a joint map; :func:`map_positions` applies
either kind of mapping.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from artraj.core.skeleton import JOINTS

from ..errors import InputError

_DERIVED = {"pelvis": ("l_hip", "r_hip"), "neck": ("l_shoulder", "r_shoulder")}


def _sided(left: dict[str, tuple[str, ...]], right: dict[str, tuple[str, ...]],
           head: tuple[str, ...]) -> dict[str, tuple[str, ...]]:
    out = {f"l_{k}": v for k, v in left.items()} | {f"r_{k}": v for k, v in right.items()}
    return out | {"head": head}


def _cmu(prefix_l: str, prefix_r: str, names: dict[str, str], head: str) -> dict[str, tuple[str, ...]]:
    return _sided({k: (prefix_l + v,) for k, v in names.items()},
                  {k: (prefix_r + v,) for k, v in names.items()}, (head,))


#: scheme name -> artraj15 joint (except pelvis, neck) -> source joints averaged.
SCHEMES: dict[str, dict[str, tuple[str, ...]]] = {
    "cmu_bvh11": _cmu("Left", "Right", {"hip": "Hip", "knee": "Knee", "ankle": "Ankle", "shoulder": "Shoulder",
                                        "elbow": "Elbow", "wrist": "Wrist"}, "Head_end"),
    "cmu_motionbuilder": _cmu("Left", "Right", {"hip": "UpLeg", "knee": "Leg", "ankle": "Foot", "shoulder": "Arm",
                                                "elbow": "ForeArm", "wrist": "Hand"}, "Head_end"),
    "cc_base": _sided(
        {k: (f"CC_Base_L_{v}",) for k, v in {"hip": "Thigh", "knee": "Calf", "ankle": "Foot", "shoulder": "Upperarm",
                                             "elbow": "Forearm", "wrist": "Hand"}.items()},
        {k: (f"CC_Base_R_{v}",) for k, v in {"hip": "Thigh", "knee": "Calf", "ankle": "Foot", "shoulder": "Upperarm",
                                             "elbow": "Forearm", "wrist": "Hand"}.items()},
        ("CC_Base_L_Eye", "CC_Base_R_Eye")),
    "daz": _cmu("l", "r", {"hip": "Thigh", "knee": "Shin", "ankle": "Foot", "shoulder": "Shldr", "elbow": "ForeArm",
                           "wrist": "Hand"}, "head_end"),
    "cmu_asf": _cmu("l", "r", {"hip": "femur", "knee": "tibia", "ankle": "foot", "shoulder": "humerus",
                               "elbow": "radius", "wrist": "wrist"}, "head_end"),
}


def _missing(scheme: dict[str, tuple[str, ...]], names: set[str]) -> list[str]:
    return [f"{j} ({s})" for j, src in scheme.items() for s in src if s not in names]


def find_scheme(names: Sequence[str]) -> str | None:
    """The first scheme whose source joints are all present in ``names``, else None."""
    have = set(names)
    return next((k for k, v in SCHEMES.items() if not _missing(v, have)), None)


def detect_scheme(names: Sequence[str], source: str = "skeleton") -> str:
    """The scheme whose source joints are all present in ``names``.

    Raises InputError naming, for the closest scheme, the artraj15 joints
    whose source joints are missing.
    """
    found = find_scheme(names)
    if found is not None:
        return found
    have = set(names)
    misses = {k: _missing(v, have) for k, v in SCHEMES.items()}
    best = min(misses, key=lambda k: len(misses[k]))
    raise InputError(
        f"{source}: cannot map the skeleton to artraj15; closest scheme {best!r} misses "
        f"{', '.join(misses[best])}; known schemes: {', '.join(SCHEMES)}")


def to_artraj15(positions: np.ndarray, names: Sequence[str], scheme: str) -> np.ndarray:
    """artraj15 joint positions from a skeleton's joint positions.

    Args:
        positions: (F, N, 3) positions of the source joints ``names``, any unit.
        names: (N,) source joint names.
        scheme: a key of :data:`SCHEMES`.

    Returns:
        (F, 15, 3) positions in :data:`artraj.core.skeleton.JOINTS` order, same unit.
    """
    if scheme not in SCHEMES:
        raise ValueError(f"{scheme=} but expected one of {', '.join(SCHEMES)}")
    missing = _missing(SCHEMES[scheme], set(names))
    if missing:
        raise InputError(f"skeleton lacks joints of scheme {scheme!r}: {', '.join(missing)}")
    return map_positions(positions, names, SCHEMES[scheme])


def map_positions(positions: np.ndarray, names: Sequence[str], sources: Mapping[str, Sequence[str]]) -> np.ndarray:
    """artraj15 positions from a rig's, given each artraj15 joint's source joints (their mean).

    Args:
        positions: (F, N, 3) positions of the rig joints ``names``, any unit.
        names: (N,) rig joint names.
        sources: artraj15 joint -> rig joint names, for all of JOINTS except perhaps
            ``pelvis`` and ``neck``, which default to the hips' and shoulders' midpoints.

    Returns:
        (F, 15, 3) positions in :data:`artraj.core.skeleton.JOINTS` order, same unit.
    """
    X = np.asarray(positions, dtype=float)
    if X.ndim != 3 or X.shape[1:] != (len(names), 3):
        raise ValueError(f"{X.shape=} but expected (F, {len(names)}, 3)")
    index = {n: i for i, n in enumerate(names)}
    out: dict[str, np.ndarray] = {j: X[:, [index[s] for s in src]].mean(axis=1) for j, src in sources.items()}
    for j, (a, b) in _DERIVED.items():
        if j not in out:
            out[j] = 0.5 * (out[a] + out[b])
    return np.stack([out[j] for j in JOINTS], axis=1)
