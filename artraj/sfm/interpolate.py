"""Poses for the frames structure from motion did not place.

Between two placed frames the rotation is interpolated by SLERP and the
camera centre linearly (interpolating ``t`` itself would mix in the
rotation); before the first and after the last placed frame the nearest
pose is held.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation, Slerp


def fill_poses(T_cam_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Fill the NaN poses of (F, 4, 4) ``T_cam_world`` from their placed neighbours.

    Returns:
        (F, 4, 4) poses, all finite, and (F,) bool: True where a pose was filled in.

    Raises:
        ValueError: if no frame has a pose.
    """
    T = np.asarray(T_cam_world, dtype=float)
    if T.ndim != 3 or T.shape[1:] != (4, 4):
        raise ValueError(f"{T.shape=} but expected (F, 4, 4)")
    known = np.all(np.isfinite(T.reshape(len(T), -1)), axis=1)
    if not known.any():
        raise ValueError("no frame has a pose to interpolate from")
    frames = np.arange(len(T))
    idx = np.flatnonzero(known)
    R = T[idx, :3, :3]
    centers = -np.einsum("fji,fj->fi", R, T[idx, :3, 3])
    # Slerp needs two key times; np.clip holds the end poses outside the placed range
    times = np.clip(frames, idx[0], idx[-1]).astype(float)
    if len(idx) == 1:
        R_all = np.repeat(R, len(T), axis=0)
    else:
        R_all = Slerp(idx.astype(float), Rotation.from_matrix(R))(times).as_matrix()
    c_all = np.stack([np.interp(times, idx, centers[:, k]) for k in range(3)], axis=1)
    out = np.zeros_like(T)
    out[:, :3, :3] = R_all
    out[:, :3, 3] = -np.einsum("fij,fj->fi", R_all, c_all)
    out[:, 3, 3] = 1.0
    out[known] = T[known]
    return out, ~known
