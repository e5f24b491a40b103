"""The rigid artraj15 skeleton: fixed rest offsets, joint rotations, forward kinematics.

A *rig* is what the smoothing stage solves for and what ``motion.json``
carries next to the positions:

- one rest offset per bone, ``offsets_m[j]``, the position of joint j in its
  parent's rest frame, fixed for the whole sequence (its norm is the bone
  length). Rest frames are the subject's body axes: x to the subject's left,
  y up, z forward (the T-pose of :mod:`artraj.core.retarget`): limbs point along
  their T-pose direction (arms out, legs down); the torso's offsets (hips,
  spine, shoulders, head) are estimated from the motion, so a hip line that
  is not square to the spine, or a head that leans, is kept;
- per frame, the world rotation of every joint's frame, ``R_world_j``
  (``rotations_world``): a rest direction v of joint j's frame points along
  ``R_world_j v`` in the world. Leaves (head, wrists, ankles) have no
  children, so nothing determines their rotation: they take their parent's.

Positions are the forward kinematics (:func:`rig_positions`):
``x_j = x_parent + R_world_parent @ offsets_m[j]``, with the pelvis' world
position as the root translation; every bone keeps its length exactly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .retarget import LIMBS, REST_DIRECTION, RestPose, world_rotations
from .skeleton import JOINTS, PARENTS

#: Joints whose frame moves a child: the ones the smoothing graph has a rotation for.
ROTATED: tuple[str, ...] = tuple(j for j in JOINTS if j in set(p for p in PARENTS.values() if p))

#: Torso joint -> (left child, right child, middle child), as in :mod:`artraj.core.retarget`.
_TORSO_CHILDREN: dict[str, tuple[str, str, str]] = {
    "pelvis": ("l_hip", "r_hip", "neck"),
    "neck": ("l_shoulder", "r_shoulder", "head"),
}


def parent_indices(joints: tuple[str, ...] = JOINTS) -> np.ndarray:
    """(J,) parent index per joint, -1 for the root."""
    return np.array([-1 if PARENTS[j] is None else joints.index(PARENTS[j]) for j in joints])


@dataclass(frozen=True)
class Rig:
    """A rigid skeleton and its rotations over F frames (artraj15, metres).

    Attributes:
        offsets_m: (J, 3) rest offset of each joint in its parent's rest frame
            (zeros for the root).
        length_sigma_m: (J,) standard deviation of each bone length (NaN for
            the root, and where unknown).
        rotations_world: (F, J, 3, 3) ``R_world_j``.
        joints: the artraj15 joints, parents first.
    """

    offsets_m: np.ndarray
    length_sigma_m: np.ndarray
    rotations_world: np.ndarray
    joints: tuple[str, ...] = JOINTS

    def __post_init__(self) -> None:
        J = len(self.joints)
        off = np.asarray(self.offsets_m, dtype=float)
        sig = np.asarray(self.length_sigma_m, dtype=float)
        R = np.asarray(self.rotations_world, dtype=float)
        if self.joints != JOINTS:
            raise ValueError(f"joints {self.joints} but expected the artraj15 joints {JOINTS}")
        if off.shape != (J, 3) or sig.shape != (J,) or R.ndim != 4 or R.shape[1:] != (J, 3, 3):
            raise ValueError(f"{off.shape=}, {sig.shape=}, {R.shape=} but expected ({J}, 3), ({J},), (F, {J}, 3, 3)")
        object.__setattr__(self, "offsets_m", off)
        object.__setattr__(self, "length_sigma_m", sig)
        object.__setattr__(self, "rotations_world", R)

    @property
    def n_frames(self) -> int:
        return int(self.rotations_world.shape[0])

    @property
    def lengths_m(self) -> np.ndarray:
        """(J,) bone lengths (NaN for the root)."""
        out = np.linalg.norm(self.offsets_m, axis=1)
        out[0] = np.nan
        return out

    def local_rotations(self) -> np.ndarray:
        """(F, J, 3, 3) ``R_parent_j`` (the root's: ``R_world_root``)."""
        R = self.rotations_world
        par = parent_indices(self.joints)
        out = R.copy()
        out[:, 1:] = np.swapaxes(R[:, par[1:]], -1, -2) @ R[:, 1:]
        return out

    def positions(self, root_world: np.ndarray) -> np.ndarray:
        """(F, J, 3) world positions by forward kinematics from the (F, 3) pelvis positions."""
        return rig_positions(root_world, self.rotations_world, self.offsets_m, parent_indices(self.joints))


def rig_positions(root_world: np.ndarray, rotations_world: np.ndarray, offsets_m: np.ndarray,
                  parents: np.ndarray) -> np.ndarray:
    """(F, J, 3) ``x_j = x_parent + R_world_parent @ offset_j`` from (F, 3) root positions."""
    F, J = rotations_world.shape[:2]
    X = np.empty((F, J, 3))
    X[:, 0] = root_world
    for j in range(1, J):  # parents come first
        p = parents[j]
        X[:, j] = X[:, p] + rotations_world[:, p] @ offsets_m[j]
    return X


def _frames(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotations with columns [a, b', a x b']: a primary, b made orthogonal to it."""
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b - np.sum(a * b, axis=-1, keepdims=True) * a
    b = b / np.linalg.norm(b, axis=-1, keepdims=True)
    return np.stack([a, b, np.cross(a, b)], axis=-1)


def rest_offsets(positions: np.ndarray, lengths_m: np.ndarray) -> np.ndarray:
    """(15, 3) rest offsets for a rig fitted to (F, 15, 3) artraj15 positions (metres, NaN allowed).

    Limbs point along their T-pose direction. A torso joint's children (the
    hips and the spine for the pelvis, the shoulders and the head for the
    neck) are taken in the frame whose x is the left-right line and whose y
    is the middle child's direction made orthogonal to it; the offset is the
    per-coordinate median over frames (robust to a few bad frames). Every
    offset is then scaled to ``lengths_m`` where that is finite (the median
    distance where not).
    """
    X = np.asarray(positions, dtype=float)
    idx = JOINTS.index
    off = np.zeros((len(JOINTS), 3))
    for j, name in enumerate(JOINTS[1:], start=1):
        off[j] = REST_DIRECTION[name]
    for name, (left, right, mid) in _TORSO_CHILDREN.items():
        j = idx(name)
        a = X[:, idx(left)] - X[:, idx(right)]
        b = X[:, idx(mid)] - X[:, j]
        ok = np.all(np.isfinite(a) & np.isfinite(b), axis=1)
        if not ok.any():
            continue
        R = _frames(a[ok], b[ok])  # (n, 3, 3) world from this torso frame
        for child in (left, right, mid):
            d = X[ok, idx(child)] - X[ok, j]
            local = np.einsum("nji,nj->ni", R, d)  # R^T d
            off[idx(child)] = np.median(local, axis=0)
    lengths = np.asarray(lengths_m, dtype=float)
    par = parent_indices()
    for j in range(1, len(JOINTS)):
        n = np.linalg.norm(off[j])
        L = lengths[j]
        if not np.isfinite(L):
            d = np.linalg.norm(X[:, j] - X[:, par[j]], axis=-1)
            L = float(np.nanmedian(d)) if np.isfinite(d).any() else np.nan
        if not (np.isfinite(L) and L > 0):
            raise ValueError(f"bone {JOINTS[j]}: no length (not given and the joint or its parent never placed)")
        off[j] *= L / n
    return off


def fit_rotations(positions: np.ndarray, offsets_m: np.ndarray) -> np.ndarray:
    """(F, 15, 3, 3) world rotations of a rig whose positions come closest to (F, 15, 3) ``positions``.

    By :func:`artraj.core.retarget.world_rotations` on a rest pose with these
    offsets in body axes: the torso frames from the hip and shoulder lines
    (exact) and the middle child, the limbs by swing and twist with the knee
    and elbow hinges on the limb's plane (carried over frames where the limb
    is straight), gaps slerped, leaves in their parent's frame.
    """
    par = parent_indices()
    rest = RestPose(JOINTS, par, np.asarray(offsets_m, dtype=float), {}, np.eye(3))
    R, _ = world_rotations(np.asarray(positions, dtype=float), rest)
    return R


#: Knee and elbow hinges: (upper joint, lower joint, hinge axis in the rest frame).
HINGES: tuple[tuple[str, str, tuple[float, float, float]], ...] = tuple(
    (upper, lower, axis) for upper, lower, _, axis in LIMBS.values())
