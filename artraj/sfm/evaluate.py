"""Camera poses against a truth: similarity alignment, rotation and centre errors.

Structure from motion knows the world only up to a similarity (rotation,
translation, scale), so estimated poses are compared after aligning them to
the truth. The alignment's rotation is the chordal mean of the per-frame
rotation differences (an SVD), its scale and translation then the least
squares fit of the camera centres. Fitting the rotation to the centres
alone (Umeyama) is degenerate for a straight camera path such as a walk-by,
where any rotation about the path fits; the orientations fix it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from artraj.core.camera import CameraTrack


@dataclass(frozen=True)
class PoseErrors:
    """Per-frame errors of the frames both tracks place (NaN elsewhere).

    rotation_deg: angle of R_true R_aligned^T in degrees.
    center_rel: centre error after alignment, as a fraction of the true path length.
    path_length: length of the true camera path (the truth's units).
    scale: the similarity's scale, truth units per estimated unit (NaN if the estimate does not move).
    """

    rotation_deg: np.ndarray
    center_rel: np.ndarray
    path_length: float
    scale: float

    @property
    def median_rotation_deg(self) -> float:
        return float(np.nanmedian(self.rotation_deg))

    @property
    def median_center_rel(self) -> float:
        return float(np.nanmedian(self.center_rel)) if np.isfinite(self.center_rel).any() else float("nan")


def align_rotation(R_true: np.ndarray, R_est: np.ndarray) -> np.ndarray:
    """(3, 3) R_a minimising sum ||R_true - R_est R_a^T||_F over (F, 3, 3) camera rotations (world->camera)."""
    M = np.einsum("fji,fjk->ik", R_true, R_est)  # sum_f R_true^T R_est, and R_a^T ~ R_est^T R_true
    U, _, Vt = np.linalg.svd(M)
    return U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt


def pose_errors(estimate: CameraTrack, truth: CameraTrack) -> PoseErrors:
    """Align ``estimate`` to ``truth`` by a similarity, then compare every frame both place.

    An estimate whose centres do not move (a stationary camera's one pose) is
    aligned by rotation only; its centre errors are NaN.
    """
    if estimate.n_frames != truth.n_frames:
        raise ValueError(f"{estimate.n_frames=} but {truth.n_frames=}")
    both = estimate.valid & truth.valid
    if not both.any():
        raise ValueError("no frame is placed by both the estimate and the truth")
    R_est, R_true = estimate.T_cam_world[both, :3, :3], truth.T_cam_world[both, :3, :3]
    R_a = align_rotation(R_true, R_est)  # X_true = s R_a X_est + t
    rot = np.full(estimate.n_frames, np.nan)
    rel = np.full(estimate.n_frames, np.nan)
    D = np.einsum("fij,jk,flk->fil", R_true, R_a, R_est)  # R_true (R_est R_a^T)^T
    rot[both] = np.degrees(Rotation.from_matrix(D).magnitude())  # precise near 0, unlike arccos of the trace
    path = float(np.linalg.norm(np.diff(truth.centers_world()[truth.valid], axis=0), axis=1).sum())
    y = estimate.centers_world()[both] @ R_a.T
    c = truth.centers_world()[both]
    dy, dc = y - y.mean(0), c - c.mean(0)
    scale = float("nan")
    if (dy**2).sum() > 1e-18 and path > 0:
        scale = float((dy * dc).sum() / (dy**2).sum())
        rel[both] = np.linalg.norm(scale * dy - dc, axis=1) / path
    return PoseErrors(rot, rel, path, scale)
