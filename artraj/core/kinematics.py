"""Euler angles and forward kinematics over a joint tree, vectorised over frames.

Conventions:

- Rotation matrices act on column vectors: ``v_parent = R_parent_joint @ v_joint``.
- An Euler *channel order* such as ``"ZYX"`` lists the axes in the order the
  angles are given, and the rotation is the product in that order,
  ``R = R_Z(a0) @ R_Y(a1) @ R_X(a2)``: rotations about the axes of the
  successively rotated frame (intrinsic). This is the BVH convention, where
  ``CHANNELS 3 Zrotation Yrotation Xrotation`` means ``Rz @ Ry @ Rx``.
  An Acclaim AMC ``dof rx ry rz`` is the extrinsic reading of the same axes,
  ``Rz @ Ry @ Rx`` too, i.e. the intrinsic order reversed (see
  :func:`extrinsic_to_intrinsic`).
- Angles are in degrees (as in BVH and AMC files); lengths are in whatever
  unit the offsets are in: forward kinematics does not scale.

The Euler conversion is written out (one elementary rotation per axis,
multiplied as stacked 3x3 arrays) rather than calling
:class:`scipy.spatial.transform.Rotation`: scipy gives the same matrices
(upper-case sequences are these intrinsic products; the tests compare the
two) but takes ~2 us per rotation, 0.19 s for the 100k rotations of a
2,752-frame CMU clip, against ~0.02 s here.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

_AXES = frozenset("XYZ")


def _check_order(order: str) -> str:
    upper = order.upper()
    if not 1 <= len(upper) <= 3 or any(a not in _AXES for a in upper):
        raise ValueError(f"{order=} but expected 1 to 3 of the axes X, Y, Z, e.g. 'ZYX'")
    return upper


def euler_to_matrix(angles_deg: np.ndarray, order: str) -> np.ndarray:
    """Rotation matrices from Euler angles in degrees, intrinsic channel order.

    Args:
        angles_deg: (..., K) angles in degrees, K = len(order), in channel order.
        order: K axis letters, e.g. "ZYX", "ZXY", "XZ", "Y"; the result is
            ``R_order[0](a0) @ R_order[1](a1) @ ...`` (intrinsic rotations).

    Returns:
        (..., 3, 3) rotation matrices.
    """
    upper = _check_order(order)
    a = np.asarray(angles_deg, dtype=float)
    if a.ndim == 0 or a.shape[-1] != len(upper):
        raise ValueError(f"{a.shape=} but expected (..., {len(upper)}) for {order=}")
    out = axis_rotation(a[..., 0], upper[0])
    for k in range(1, len(upper)):
        out = out @ axis_rotation(a[..., k], upper[k])
    return out


def axis_rotation(angle_deg: np.ndarray, axis: str) -> np.ndarray:
    """(..., 3, 3) rotations by (...,) angles in degrees about the X, Y or Z axis (right-handed)."""
    t = np.deg2rad(np.asarray(angle_deg, dtype=float))
    c, s = np.cos(t), np.sin(t)
    i = "XYZ".index(axis.upper())
    j, k = (i + 1) % 3, (i + 2) % 3
    R = np.zeros(t.shape + (3, 3))
    R[..., i, i] = 1.0
    R[..., j, j] = c
    R[..., k, k] = c
    R[..., j, k] = -s
    R[..., k, j] = s
    return R


def rotation_onto(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(3, 3) the smallest rotation taking the direction of a (3,) onto that of b (3,).

    Opposite directions have no smallest rotation: half a turn about an axis perpendicular to a
    (a x X, or a x Y when a is near X). The export and the report both turn the world's up onto
    the file's with this, so the viewer shows what the files hold.
    """
    from scipy.spatial.transform import Rotation

    a = np.asarray(a, dtype=float) / np.linalg.norm(a)
    b = np.asarray(b, dtype=float) / np.linalg.norm(b)
    axis = np.cross(a, b)
    s, c = np.linalg.norm(axis), float(np.dot(a, b))
    if s < 1e-12:
        if c > 0:
            return np.eye(3)
        perp = np.cross(a, [1.0, 0, 0] if abs(a[0]) < 0.9 else [0, 1.0, 0])
        return Rotation.from_rotvec(np.pi * perp / np.linalg.norm(perp)).as_matrix()
    return Rotation.from_rotvec(axis / s * np.arctan2(s, c)).as_matrix()


def extrinsic_to_intrinsic(order: str) -> str:
    """The intrinsic order equal to an extrinsic one (the axes reversed).

    Extrinsic rotations about fixed axes ``x`` then ``y`` then ``z`` give
    ``Rz @ Ry @ Rx``, which is intrinsic "ZYX" with the angles reversed.
    """
    return _check_order(order)[::-1]


def topological_order_ok(parents: Sequence[int]) -> bool:
    """True when every joint's parent comes before it (root = -1 first)."""
    return all(p < i for i, p in enumerate(parents))


def forward_kinematics(
    parents: Sequence[int] | np.ndarray,
    offsets: np.ndarray,
    local_rotations: np.ndarray,
    root_translation: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """World positions and orientations of every joint of a tree, all frames at once.

    For joint j with parent p:
        ``R_world_j = R_world_p @ R_p_j``  and
        ``x_world_j = x_world_p + R_world_p @ offset_j``;
    for the root: ``R_world_root = R_root``, ``x_world_root = offset_root + t_root``.

    Args:
        parents: (N,) parent index of each joint, -1 for the single root, with
            every parent listed before its children.
        offsets: (N, 3) or (F, N, 3) position of each joint in its parent's
            frame (the BVH OFFSET, plus any per-frame position channels), any
            length unit.
        local_rotations: (F, N, 3, 3) rotation of each joint's frame relative
            to its parent's frame (``R_p_j``), or to the world for the root.
        root_translation: optional (F, 3) world translation of the root, in
            the offsets' unit, added to the root's offset.

    Returns:
        positions_world: (F, N, 3) joint positions, the offsets' unit.
        rotations_world: (F, N, 3, 3) joint orientations ``R_world_j``.
    """
    par = np.asarray(parents, dtype=int)
    n = par.shape[0]
    if par.ndim != 1 or not topological_order_ok(par.tolist()) or (n and par[0] != -1):
        raise ValueError(f"parents={par.tolist()} but expected a root (-1) first and parents before children")
    if np.count_nonzero(par == -1) != 1:
        raise ValueError(f"parents={par.tolist()} has {np.count_nonzero(par == -1)} roots, expected 1")
    R = np.asarray(local_rotations, dtype=float)
    if R.ndim != 4 or R.shape[1:] != (n, 3, 3):
        raise ValueError(f"local_rotations.shape={R.shape} but expected (F, {n}, 3, 3)")
    f = R.shape[0]
    off = np.asarray(offsets, dtype=float)
    if off.shape == (n, 3):
        off = np.broadcast_to(off, (f, n, 3))
    elif off.shape != (f, n, 3):
        raise ValueError(f"offsets.shape={off.shape} but expected ({n}, 3) or ({f}, {n}, 3)")
    t = np.zeros((f, 3)) if root_translation is None else np.asarray(root_translation, dtype=float)
    if t.shape != (f, 3):
        raise ValueError(f"root_translation shape {t.shape} but expected ({f}, 3)")

    pos = np.empty((f, n, 3))
    rot = np.empty((f, n, 3, 3))
    pos[:, 0] = off[:, 0] + t
    rot[:, 0] = R[:, 0]
    # The loop is over joints (tens), each step vectorised over all frames.
    for j in range(1, n):
        p = par[j]
        rot[:, j] = rot[:, p] @ R[:, j]
        pos[:, j] = pos[:, p] + (rot[:, p] @ off[:, j, :, None])[..., 0]
    return pos, rot
