"""The artraj15 skeleton, defined once as data, and anthropometric bone lengths.

Joint names, parents and the rigid root part follow ``docs/formats.md``. Bone
lengths default to fractions of body height from the segment-length table in
D. A. Winter, *Biomechanics and Motor Control of Human Movement*, 4th ed.
(Wiley, 2009), figure 4.1 (after Drillis and Contini, 1966):

===================  ==============================  ===========
bone                 Winter's landmark               fraction H
===================  ==============================  ===========
pelvis -> hip        hip joint centres 0.10 H apart
                     (not Winter's hip width 0.191 H,
                     which is the outer breadth; Bell
                     et al. 1990 place the centres 14%
                     of the ASIS width inside each
                     ASIS), halved                   0.050
pelvis -> neck       shoulder joint centre height
                     (Winter's shoulder height 0.818 H
                     is the acromion; the joint
                     centre lies about 0.023 H, 4 cm,
                     below it) minus hip height
                     0.530 H                         0.265
neck -> shoulder     shoulder joint centres: Winter's
                     shoulder width 0.259 H (outer,
                     acromion to acromion) less the
                     joint's inset, about 0.03 H
                     each side; halved               0.100
neck -> head         shoulder height 0.818 H to eye
                     level 0.936 H (nose, head end)  0.118
shoulder -> elbow    upper arm 0.186 H               0.186
elbow -> wrist       forearm 0.146 H                 0.146
hip -> knee          hip 0.530 H minus knee 0.285 H  0.245
knee -> ankle        knee 0.285 H minus ankle 0.039  0.246
===================  ==============================  ===========

The joint-centre rows (hip, spine, shoulder) agree with the CMU subjects of
``data_samples/mocap`` to within about 10% (their spines 0.255 to 0.268 H,
shoulders 0.094 to 0.104 H); Winter's bony landmarks are 5 to 25% larger.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

SKELETON_NAME = "artraj15"
#: the subject's height when it is not given, metres: an adult's (every stage's --height-m default)
DEFAULT_HEIGHT_M = 1.70

JOINTS: tuple[str, ...] = (
    "pelvis",
    "l_hip",
    "r_hip",
    "neck",
    "l_shoulder",
    "r_shoulder",
    "head",
    "l_elbow",
    "r_elbow",
    "l_wrist",
    "r_wrist",
    "l_knee",
    "r_knee",
    "l_ankle",
    "r_ankle",
)

PARENTS: dict[str, str | None] = {
    "pelvis": None,
    "l_hip": "pelvis",
    "r_hip": "pelvis",
    "neck": "pelvis",
    "l_shoulder": "neck",
    "r_shoulder": "neck",
    "head": "neck",
    "l_elbow": "l_shoulder",
    "r_elbow": "r_shoulder",
    "l_wrist": "l_elbow",
    "r_wrist": "r_elbow",
    "l_knee": "l_hip",
    "r_knee": "r_hip",
    "l_ankle": "l_knee",
    "r_ankle": "r_knee",
}

#: The rigid root part (the torso), reconstructed as one body by the root stage.
TORSO: tuple[str, ...] = ("pelvis", "l_hip", "r_hip", "neck", "l_shoulder", "r_shoulder")

#: Articulated joints in an order where every parent comes before its child.
LIMB_JOINTS: tuple[str, ...] = tuple(j for j in JOINTS if j not in TORSO)

#: Bone length (joint to parent) as a fraction of body height (Winter, fig. 4.1).
LENGTH_FRACTION_OF_HEIGHT: dict[str, float] = {
    "l_hip": 0.050,
    "r_hip": 0.050,
    "neck": 0.265,
    "l_shoulder": 0.100,
    "r_shoulder": 0.100,
    "head": 0.118,
    "l_elbow": 0.186,
    "r_elbow": 0.186,
    "l_wrist": 0.146,
    "r_wrist": 0.146,
    "l_knee": 0.245,
    "r_knee": 0.245,
    "l_ankle": 0.246,
    "r_ankle": 0.246,
}

#: Left/right pairs, used for symmetric-length priors and mirroring.
MIRROR: dict[str, str] = {
    j: (("r_" + j[2:]) if j.startswith("l_") else ("l_" + j[2:]) if j.startswith("r_") else j)
    for j in JOINTS
}


def joint_index(name: str) -> int:
    """Index of an artraj15 joint; raises ValueError naming the joint."""
    try:
        return JOINTS.index(name)
    except ValueError:
        raise ValueError(f"unknown joint {name!r}; expected one of {', '.join(JOINTS)}") from None


def parent_indices() -> np.ndarray:
    """(15,) int array: parent index of each artraj15 joint, -1 for the root."""
    return np.array([-1 if PARENTS[j] is None else JOINTS.index(PARENTS[j]) for j in JOINTS])


@dataclass(frozen=True)
class Skeleton:
    """A joint tree with bone lengths.

    Attributes:
        joints: joint names, parents before children.
        parents: parent name of each joint, None for the root.
        lengths_m: (J,) distance joint-to-parent in metres; NaN where unknown
            (to be estimated) and for the root.
    """

    joints: tuple[str, ...] = JOINTS
    parents: tuple[str | None, ...] = tuple(PARENTS[j] for j in JOINTS)
    lengths_m: np.ndarray = field(default_factory=lambda: np.full(len(JOINTS), np.nan))

    def __post_init__(self) -> None:
        lengths = np.asarray(self.lengths_m, dtype=float)
        if len(self.parents) != len(self.joints) or lengths.shape != (len(self.joints),):
            raise ValueError(
                f"{len(self.joints)=}, {len(self.parents)=}, {lengths.shape=}: expected equal lengths"
            )
        roots = [j for j, p in zip(self.joints, self.parents) if p is None]
        if len(roots) != 1:
            raise ValueError(f"a skeleton needs exactly one root joint, got {roots}")
        seen: set[str] = set()
        for j, p in zip(self.joints, self.parents):
            if p is not None and p not in seen:
                raise ValueError(f"joint {j!r} has parent {p!r}, which is unknown or listed after it")
            seen.add(j)
        if np.any(lengths[np.isfinite(lengths)] <= 0):
            raise ValueError(f"bone lengths must be positive, got {lengths}")
        object.__setattr__(self, "lengths_m", lengths)

    @property
    def root(self) -> str:
        return next(j for j, p in zip(self.joints, self.parents) if p is None)

    def length(self, joint: str) -> float:
        return float(self.lengths_m[self.joints.index(joint)])

    def with_lengths(self, lengths_m: np.ndarray) -> Skeleton:
        return Skeleton(self.joints, self.parents, np.asarray(lengths_m, dtype=float))

    def filled(self, height_m: float = DEFAULT_HEIGHT_M) -> Skeleton:
        """Copy with unknown lengths taken from the anthropometric table."""
        return self.with_lengths(
            np.where(np.isfinite(self.lengths_m), self.lengths_m, anthropometric_lengths(height_m, self.joints))
        )


def anthropometric_lengths(height_m: float = DEFAULT_HEIGHT_M, joints: tuple[str, ...] = JOINTS) -> np.ndarray:
    """(J,) bone lengths in metres for a subject of the given height; NaN for the root."""
    if not np.isfinite(height_m) or height_m <= 0:
        raise ValueError(f"{height_m=} but expected a positive height in metres")
    return np.array([LENGTH_FRACTION_OF_HEIGHT.get(j, np.nan) * height_m for j in joints])


def bone_lengths_from_positions(positions: np.ndarray, joints: tuple[str, ...] = JOINTS) -> np.ndarray:
    """(J,) median distance joint-to-parent over frames, from (F, J, 3) positions (NaN allowed)."""
    parents = [PARENTS[j] for j in joints]
    out = np.full(len(joints), np.nan)
    for i, p in enumerate(parents):
        if p is None:
            continue
        d = np.linalg.norm(positions[:, i] - positions[:, joints.index(p)], axis=-1)
        if np.any(np.isfinite(d)):
            out[i] = float(np.nanmedian(d))
    return out
