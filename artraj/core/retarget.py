"""Joint rotations from 3D joint positions, for animation files (BVH, glTF).

A skeleton animation is a rest pose (every joint's offset from its parent)
plus, per frame, a rotation of every joint's frame relative to its parent's
and the root's translation. This module solves those rotations from the 3D
positions of motion.json and runs forward kinematics back to positions.

Rest pose (``rest_pose``): a T-pose in the file's axes, facing *forward*,
with the subject's left along +X: legs straight down, spine and head
straight up, hips and shoulders along the left-right axis, arms horizontal.
With Y up, forward is +Z (glTF's convention); with Z up, forward is -Y
(Blender's). Every joint's rest frame is aligned with the file's axes, as in
BVH, so a joint's world rotation maps rest directions to posed directions.

Rotation of joint j (``R_world_j``, all frames), as swing and twist:

- torso joints (pelvis, neck): the rest up axis goes onto the spine
  (pelvis -> neck) or the neck (neck -> head), with the twist about it set by
  the hips or the shoulders. The shoulder line is matched exactly and the
  neck -> head direction made orthogonal to it (the head is a leaf: any
  rest of its direction goes into its stretch translation). The same for
  the hip line and the spine when stretch is allowed (the default); with
  rotations only (``stretch_tol=None``) the spine's direction is matched
  exactly and the hip line made orthogonal to it instead, so that a spine
  that bends sideways misplaces the hips by millimetres rather than the
  whole upper body;
- limb joints (hip, knee, shoulder, elbow): the swing takes the rest bone
  direction onto the bone; the twist puts the limb's rest hinge axis onto
  the normal of the limb's plane (hip-knee-ankle, shoulder-elbow-wrist), so
  a knee or elbow bends about its local hinge axis only. Where the limb is
  nearly straight (bend below 20 degrees, plane ill-defined) the previous
  frame's hinge axis, carried along by the smallest rotation, is blended in
  (alone below 5 degrees); the normal's sign is chosen to agree with the
  previous frame, so the twist never flips by 180 degrees between frames;
- end joints (head, wrists, ankles): the parent's frame (local identity).

Missing positions (NaN): a joint rotation that cannot be solved in a frame
is interpolated in the world frame by slerp between the nearest frames that
have it, and held before the first and after the last; a joint never solved
keeps its rest pose relative to its parent. A torso joint whose hips or
shoulders are known but not its middle child (neck, head) takes the
interpolated rotation turned by the smallest rotation that puts the hip or
shoulder line where it is, so the legs and arms stay exact. The root's translation is
interpolated linearly (held at the ends). So missing joints move smoothly,
and every bone keeps its length.

Stretch: a rotation cannot change a bone's length. Where the input is not a
rigid skeleton (motion capture's spine shortens as it bends, so pelvis ->
neck varies by centimetres), a joint whose offset in its parent's frame
differs from the rest offset by more than ``stretch_tol`` in some frame gets
a per-frame translation (``stretch``), which reproduces it exactly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from .kinematics import forward_kinematics

#: Bend (angle between the two bones of a limb) below which the limb plane
#: is not trusted at all, and above which it is trusted fully (degrees).
PLANE_BLEND_DEG: tuple[float, float] = (5.0, 20.0)

#: limb: (upper joint, lower joint, end joint, rest hinge axis in body axes).
#: Body axes: "left", "up", "forward". The hinge is the normal
#: ``(lower - upper) x (end - lower)`` of a knee bent with the foot going
#: back, or an elbow bent with the hand going forward, in the T-pose.
LIMBS: dict[str, tuple[str, str, str, tuple[float, float, float]]] = {
    "l_leg": ("l_hip", "l_knee", "l_ankle", (1.0, 0.0, 0.0)),
    "r_leg": ("r_hip", "r_knee", "r_ankle", (1.0, 0.0, 0.0)),
    "l_arm": ("l_shoulder", "l_elbow", "l_wrist", (0.0, -1.0, 0.0)),
    "r_arm": ("r_shoulder", "r_elbow", "r_wrist", (0.0, 1.0, 0.0)),
}

#: Rest direction of each bone (joint relative to its parent), body axes.
REST_DIRECTION: dict[str, tuple[float, float, float]] = {
    "l_hip": (1, 0, 0), "r_hip": (-1, 0, 0), "neck": (0, 1, 0),
    "l_shoulder": (1, 0, 0), "r_shoulder": (-1, 0, 0), "head": (0, 1, 0),
    "l_elbow": (1, 0, 0), "r_elbow": (-1, 0, 0), "l_wrist": (1, 0, 0), "r_wrist": (-1, 0, 0),
    "l_knee": (0, -1, 0), "r_knee": (0, -1, 0), "l_ankle": (0, -1, 0), "r_ankle": (0, -1, 0),
}

#: End sites (for BVH, and the bone tails tools draw): leaf joint -> (body
#: direction, length in metres): a hand along the forearm, a foot forward,
#: the top of the head.
END_SITES: dict[str, tuple[tuple[float, float, float], float]] = {
    "head": ((0, 1, 0), 0.12),
    "l_wrist": ((1, 0, 0), 0.08), "r_wrist": ((-1, 0, 0), 0.08),
    "l_ankle": ((0, 0, 1), 0.12), "r_ankle": ((0, 0, 1), 0.12),
}

#: Torso joint -> (left child, right child, middle child).
TORSO_FRAMES: dict[str, tuple[str, str, str]] = {
    "pelvis": ("l_hip", "r_hip", "neck"),
    "neck": ("l_shoulder", "r_shoulder", "head"),
}


def body_axes(up: str = "y") -> np.ndarray:
    """(3, 3) columns: the file's left, up and forward unit vectors for a Y-up or Z-up file."""
    if up == "y":
        return np.array([[1.0, 0, 0], [0, 1, 0], [0, 0, 1]]).T
    if up == "z":
        return np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]]).T
    raise ValueError(f"{up=} but expected 'y' or 'z'")


@dataclass(frozen=True)
class RestPose:
    """The rest pose of a joint tree, in the file's axes and length unit.

    Attributes:
        joints: (J,) names, parents first; the root first.
        parents: (J,) parent index, -1 for the root.
        offsets: (J, 3) rest offset of each joint from its parent (zeros for the root).
        end_offsets: leaf joint index -> (3,) end-site offset in its frame.
        axes: (3, 3) columns left, up, forward.
    """

    joints: tuple[str, ...]
    parents: np.ndarray
    offsets: np.ndarray
    end_offsets: dict[int, np.ndarray]
    axes: np.ndarray

    def body(self, v) -> np.ndarray:
        """A body-axes vector (left, up, forward) in file axes."""
        return self.axes @ np.asarray(v, dtype=float)

    def direction(self, j: int) -> np.ndarray:
        return self.offsets[j] / np.linalg.norm(self.offsets[j])

    @property
    def world_positions(self) -> np.ndarray:
        """(J, 3) joint positions of the rest pose (root at the origin)."""
        out = np.zeros_like(self.offsets)
        for j, p in enumerate(self.parents):
            if p >= 0:
                out[j] = out[p] + self.offsets[j]
        return out


def rest_pose(joints: tuple[str, ...], parents: tuple[str | None, ...], lengths: np.ndarray,
              up: str = "y", unit_scale: float = 1.0) -> RestPose:
    """The documented T-pose for an artraj15 tree.

    Args:
        joints, parents: the tree (parents first), artraj15 names.
        lengths: (J,) bone lengths in file units (NaN only for the root).
        up: "y" or "z", the file's up axis.
        unit_scale: file units per metre, for the end sites.
    """
    axes = body_axes(up)
    par = np.array([-1 if p is None else joints.index(p) for p in parents])
    if par[0] != -1 or np.count_nonzero(par == -1) != 1:
        raise ValueError(f"expected the root first and one root, got parents {list(parents)}")
    offsets = np.zeros((len(joints), 3))
    for j, name in enumerate(joints):
        if par[j] < 0:
            continue
        if name not in REST_DIRECTION:
            raise ValueError(f"joint {name!r} has no rest direction; expected artraj15 joints")
        if not np.isfinite(lengths[j]) or lengths[j] <= 0:
            raise ValueError(f"joint {name!r}: bone length {lengths[j]}, expected a positive number")
        offsets[j] = lengths[j] * (axes @ np.array(REST_DIRECTION[name], dtype=float))
    children = {p for p in par if p >= 0}
    ends = {j: unit_scale * END_SITES[n][1] * (axes @ np.array(END_SITES[n][0], dtype=float))
            for j, n in enumerate(joints) if j not in children and n in END_SITES}
    return RestPose(tuple(joints), par, offsets, ends, axes)


@dataclass(frozen=True)
class Animation:
    """A joint tree's animation: what BVH and glTF store.

    Attributes:
        rest: the rest pose.
        local_rotations: (F, J, 3, 3) ``R_parent_joint`` (the root's: ``R_world_root``).
        translations: (F, J, 3) each joint's position in its parent's frame:
            the rest offset, except for the root (its world position) and
            stretch joints (their actual offset).
        stretch: (J,) bool: joints whose translation varies (never the root).
        solved: (F, J) bool: the joint's world rotation came from the
            positions in that frame (else interpolated or rest).
        max_rigid_error: (J,) largest distance of the joint's offset from
            its rest offset over frames (file units): the position error a
            rotation-only animation would make at that joint.
    """

    rest: RestPose
    local_rotations: np.ndarray
    translations: np.ndarray
    stretch: np.ndarray
    solved: np.ndarray
    max_rigid_error: np.ndarray

    @property
    def n_frames(self) -> int:
        return int(self.local_rotations.shape[0])

    def positions(self) -> np.ndarray:
        """(F, J, 3) joint positions by forward kinematics, file axes and units."""
        pos, _ = forward_kinematics(self.rest.parents, self.translations, self.local_rotations)
        return pos


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _frame(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(..., 3, 3) orthonormal columns [a, b', a x b'] from a primary and a secondary direction."""
    a = _unit(a)
    b = _unit(b - np.sum(b * a, axis=-1, keepdims=True) * a)
    return np.stack([a, b, np.cross(a, b)], axis=-1)


def _swing(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(F, 3, 3) the smallest rotations taking unit vectors u onto unit vectors v (F, 3) (Rodrigues).

    Written out because scipy's ``Rotation.align_vectors`` solves one pair per call.
    """
    k = np.cross(u, v)
    c = np.sum(u * v, axis=-1)
    K = np.zeros(u.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -k[..., 2], k[..., 1], -k[..., 0]
    K = K - np.swapaxes(K, -1, -2)
    # 1 / (1 + c) blows up for opposite vectors, which a hip line half a turn
    # from its interpolation would need; keep the interpolation there.
    scale = np.where(c > -0.999, 1.0 / np.maximum(1.0 + c, 1e-3), 0.0)
    R = np.eye(3) + K + (K @ K) * scale[..., None, None]
    R[c <= -0.999] = np.eye(3)
    return R


def _rotation_between_frames(a, b, a_rest, b_rest) -> np.ndarray:
    """R with R a_rest = a exactly and R b_rest as close to b as possible (about a)."""
    return _frame(a, b) @ np.swapaxes(_frame(a_rest, b_rest), -1, -2)


def _torso_rotations(X: np.ndarray, rest: RestPose, name: str, primary: str = "sides") -> np.ndarray:
    """(F, 3, 3) world rotation of a torso joint, NaN where a needed joint is missing.

    ``primary="sides"``: the left-right line is matched exactly, the middle
    child's direction made orthogonal to it; ``"middle"``: the swing to the
    middle child's direction is exact and the left-right line sets the twist.
    """
    idx = rest.joints.index
    j = idx(name)
    left, right, mid = (idx(n) for n in TORSO_FRAMES[name])
    a, a_rest = X[:, left] - X[:, right], rest.offsets[left] - rest.offsets[right]
    b, b_rest = X[:, mid] - X[:, j], rest.offsets[mid]
    if primary == "middle":
        return _rotation_between_frames(b, a, b_rest, a_rest)
    return _rotation_between_frames(a, b, a_rest, b_rest)


def _limb_rotations(X: np.ndarray, rest: RestPose, limb: str, R_parent: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(F, 3, 3) world rotations of a limb's upper and lower joints (NaN where unknown).

    The hinge axis is carried over frames (see the module docstring); this loop
    over frames is sequential by nature (each frame's sign and fallback
    depend on the previous frame's axis).
    """
    upper, lower, end, hinge_body = LIMBS[limb]
    u, l, e = (rest.joints.index(n) for n in (upper, lower, end))
    hinge_rest = rest.body(hinge_body)
    s0, s1 = np.sin(np.deg2rad(PLANE_BLEND_DEG))
    f = X.shape[0]
    D1 = X[:, l] - X[:, u]
    D2 = X[:, e] - X[:, l]
    ok1 = np.all(np.isfinite(D1), axis=1) & (np.linalg.norm(D1, axis=1) > 0)
    ok2 = np.all(np.isfinite(D2), axis=1) & (np.linalg.norm(D2, axis=1) > 0)
    with np.errstate(invalid="ignore", divide="ignore"):
        N = np.cross(D1, D2)
        sin_bend = np.linalg.norm(N, axis=1) / (np.linalg.norm(D1, axis=1) * np.linalg.norm(D2, axis=1))
        W = np.where(ok1 & ok2, np.clip((sin_bend - s0) / (s1 - s0), 0.0, 1.0), 0.0)
        N = N / np.linalg.norm(N, axis=1, keepdims=True)
        A = np.where(ok1[:, None], D1, D2)
        A = A / np.linalg.norm(A, axis=1, keepdims=True)
    hinges = np.full((f, 3), np.nan)
    prev = None
    for t in np.flatnonzero(ok1 | ok2):
        if prev is None:
            ref = R_parent[t] @ hinge_rest if np.all(np.isfinite(R_parent[t])) else hinge_rest
        else:
            ref = prev
        axis = A[t]
        ref_perp = ref - np.dot(ref, axis) * axis
        if np.linalg.norm(ref_perp) < 1e-9:  # the old axis along the bone: any perpendicular will do
            ref_perp = np.cross(axis, [1.0, 0, 0] if abs(axis[0]) < 0.9 else [0, 1.0, 0])
        hinge = ref_perp / np.linalg.norm(ref_perp)
        w = W[t]
        if w > 0:
            n = N[t] if np.dot(N[t], hinge) >= 0 else -N[t]
            hinge = w * n + (1 - w) * hinge
            hinge /= np.linalg.norm(hinge)
        hinges[t] = hinge
        prev = hinge
    R_u = _rotation_between_frames(D1, hinges, rest.offsets[l], hinge_rest)
    R_l = _rotation_between_frames(D2, hinges, rest.offsets[e], hinge_rest)
    R_u[~ok1] = np.nan
    R_l[~ok2] = np.nan
    return R_u, R_l


def _fill_rotations(R: np.ndarray) -> np.ndarray | None:
    """Slerp a (F, 3, 3) track over its NaN frames, holding the ends; None if never known."""
    known = np.flatnonzero(np.all(np.isfinite(R), axis=(1, 2)))
    if known.size == 0:
        return None
    if known.size == R.shape[0]:
        return R
    t = np.clip(np.arange(R.shape[0]), known[0], known[-1])
    if known.size == 1:
        return np.broadcast_to(R[known[0]], R.shape).copy()
    return Slerp(known, Rotation.from_matrix(R[known]))(t).as_matrix()


def _fill_linear(v: np.ndarray) -> np.ndarray | None:
    """Linear interpolation of a (F, 3) track over NaN frames, ends held; None if never known."""
    known = np.flatnonzero(np.all(np.isfinite(v), axis=1))
    if known.size == 0:
        return None
    t = np.arange(v.shape[0])
    return np.stack([np.interp(t, known, v[known, k]) for k in range(3)], axis=1)


def world_rotations(X: np.ndarray, rest: RestPose, spine_primary: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """World rotation of every joint per frame, solved where the positions allow.

    Args:
        X: (F, J, 3) joint positions in file axes and units, NaN where missing;
            joints in ``rest.joints`` order.
        rest: the rest pose (artraj15).
        spine_primary: False: the hip line is matched exactly, True: the
            spine's direction (see ``_torso_rotations``). The shoulder line
            is always matched exactly (the arms hang off it; the head is a
            leaf).

    Returns:
        R_world: (F, J, 3, 3), gaps filled (slerp, ends held; a joint never
            solved takes its parent's rotation).
        solved: (F, J) bool, where R_world came from that frame's positions.
    """
    f, J = X.shape[0], len(rest.joints)
    raw = np.full((f, J, 3, 3), np.nan)
    idx = rest.joints.index
    torso_filled: dict[str, np.ndarray] = {}
    for name in TORSO_FRAMES:  # pelvis before neck
        if name not in rest.joints:
            continue
        j = idx(name)
        primary = "middle" if spine_primary and name == "pelvis" else "sides"
        raw[:, j] = _torso_rotations(X, rest, name, primary)
        # Where the side children are known but not the middle one (a missing
        # head), the interpolated rotation (or the parent's, or the rest) is
        # turned by the smallest rotation that puts the hip or shoulder line
        # back where it is: the shoulders and arms stay exact.
        base = _fill_rotations(raw[:, j])
        if base is None:
            p = rest.parents[j]
            parent = torso_filled.get(rest.joints[p]) if p >= 0 else None
            base = np.broadcast_to(np.eye(3), (f, 3, 3)) if parent is None else parent
        left, right, _ = (idx(n) for n in TORSO_FRAMES[name])
        a = X[:, left] - X[:, right]
        partial = ~np.all(np.isfinite(raw[:, j]), axis=(1, 2)) & np.all(np.isfinite(a), axis=1)
        if partial.any():
            a_rest = _unit(rest.offsets[left] - rest.offsets[right])
            raw[partial, j] = _swing(base[partial] @ a_rest, _unit(a[partial])) @ base[partial]
        filled = _fill_rotations(raw[:, j])
        if filled is not None:
            torso_filled[name] = filled
    for limb, (upper, lower, _, _) in LIMBS.items():
        parent = rest.joints[rest.parents[idx(upper)]]
        Rp = torso_filled.get(parent)
        Rp = np.full((f, 3, 3), np.nan) if Rp is None else Rp
        raw[:, idx(upper)], raw[:, idx(lower)] = _limb_rotations(X, rest, limb, Rp)
    solved = np.all(np.isfinite(raw), axis=(2, 3))
    out = np.empty_like(raw)
    children = {int(p) for p in rest.parents if p >= 0}
    for j in range(J):
        filled = _fill_rotations(raw[:, j]) if j in children else None
        if filled is None:  # a leaf, or never solved: the parent's frame
            p = rest.parents[j]
            filled = np.broadcast_to(np.eye(3), (f, 3, 3)) if p < 0 else out[:, p]
            if p >= 0 and j not in children:
                solved[:, j] = solved[:, p]
        out[:, j] = filled
    return out, solved


def solve_animation(X: np.ndarray, rest: RestPose, stretch_tol: float | None = 5e-4) -> Animation:
    """Rotations, root translation and (optionally) stretch translations from positions.

    Args:
        X: (F, J, 3) joint positions in file axes and units, NaN where missing,
            joints in ``rest.joints`` order; the root must be known in at
            least one frame.
        rest: the rest pose.
        stretch_tol: joints whose offset in the parent's frame departs from
            the rest offset by more than this (file units) in some frame get
            per-frame translations; None: never (rotations only).

    Returns:
        the Animation; ``Animation.positions()`` reproduces X where X is
        known and the joint's chain was solved (to rounding, or to within
        ``max_rigid_error`` at joints left rigid).
    """
    X = np.asarray(X, dtype=float)
    f, J = X.shape[0], len(rest.joints)
    if X.ndim != 3 or X.shape[1:] != (J, 3):
        raise ValueError(f"{X.shape=} but expected (F, {J}, 3)")
    # Rigid (no stretch): make the spine's direction exact so that a bending
    # spine's error goes to the short hip offsets, not to the whole upper body.
    R_world, solved = world_rotations(X, rest, spine_primary=stretch_tol is None)
    par = rest.parents
    local = np.empty_like(R_world)
    local[:, 0] = R_world[:, 0]
    for j in range(1, J):
        local[:, j] = np.swapaxes(R_world[:, par[j]], -1, -2) @ R_world[:, j]
    root = _fill_linear(X[:, 0])
    if root is None:
        raise ValueError(f"the root joint {rest.joints[0]!r} is missing in every frame")
    trans = np.broadcast_to(rest.offsets, (f, J, 3)).copy()
    trans[:, 0] = root
    stretch = np.zeros(J, dtype=bool)
    err = np.zeros(J)
    for j in range(1, J):
        p = par[j]
        # offset of j in the parent's frame, where both positions are known
        # (only where the parent's rotation was solved: an interpolated one
        # would make every child of a gap look stretched)
        o = (np.swapaxes(R_world[:, p], -1, -2) @ (X[:, j] - X[:, p])[..., None])[..., 0]
        o[~solved[:, p]] = np.nan
        dev = np.linalg.norm(o - rest.offsets[j], axis=-1)
        if np.any(np.isfinite(dev)):
            err[j] = float(np.nanmax(dev))
        if stretch_tol is not None and err[j] > stretch_tol:
            filled = _fill_linear(o)
            if filled is not None:
                trans[:, j] = filled
                stretch[j] = True
    return Animation(rest, local, trans, stretch, solved, err)


def exact_mask(known: np.ndarray, solved: np.ndarray, parents: np.ndarray) -> np.ndarray:
    """(F, J) bool: where an animation reproduces the positions exactly.

    A joint is placed exactly where it is known and so are all its
    ancestors, with their rotations solved from that frame (not
    interpolated). ``known``: (F, J) positions given; ``solved``: (F, J)
    from :attr:`Animation.solved`; ``parents``: (J,), root first.
    """
    out = np.array(known, dtype=bool)
    for j in range(1, out.shape[1]):
        p = parents[j]
        out[:, j] &= out[:, p] & solved[:, p]
    return out
