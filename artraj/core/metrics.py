"""Errors of a reconstructed motion against a truth: similarity alignment, MPJPE, relative error.

A monocular reconstruction is known only up to a similarity when its cameras
come from structure from motion, so the pose errors here align first:

- :func:`umeyama`: the similarity ``(s, R, t)`` minimising
  ``sum_n |s R a_n + t - b_n|^2`` (Umeyama, PAMI 1991, eq. 40-42);
- :func:`mpjpe`: the mean joint distance as it stands (the benchmarks with true cameras,
  where estimate and truth share the world frame and its scale);
- :func:`w_mpjpe`: one similarity for the whole sequence, then the mean joint
  distance (where the body is, how big, and its pose);
- :func:`pa_mpjpe`: one similarity per frame (Procrustes-aligned MPJPE: the pose
  alone);
- :func:`limb_relative_errors`: the relative error of Park & Sheikh (ICCV 2011,
  Section 5) ``||X - X_hat|| / ||X||`` of each limb's parent-relative
  trajectory, which needs no alignment (the benchmarks give the true cameras).

Missing joints are NaN and are left out; every function says how.
"""

from __future__ import annotations

import numpy as np

from .skeleton import JOINTS, LIMB_JOINTS, PARENTS

#: (9,) indices into JOINTS of the articulated limbs' joints and of their parents, in ``LIMB_JOINTS``
#: order; integer arrays (read-only) so that ``X[:, LIMB_IDX]`` selects joints
LIMB_IDX = np.array([JOINTS.index(j) for j in LIMB_JOINTS])
PARENT_IDX = np.array([JOINTS.index(PARENTS[j]) for j in LIMB_JOINTS])
LIMB_IDX.setflags(write=False)
PARENT_IDX.setflags(write=False)


def _check_points(a: np.ndarray, b: np.ndarray) -> None:
    if a.ndim != 2 or a.shape[1] != 3 or a.shape != b.shape:
        raise ValueError(f"{a.shape=} and {b.shape=} but expected two (N, 3) arrays of the same N")
    if len(a) < 3:
        raise ValueError(f"{len(a)} points but a similarity needs at least 3")


def umeyama(source: np.ndarray, target: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """The similarity ``(s, R, t)`` minimising ``sum_n |s R source_n + t - target_n|^2``.

    Umeyama (1991): ``R = U diag(1, 1, d) V^T`` from the SVD of the cross-covariance
    ``Sigma = (1/N) sum (target_n - mu_t)(source_n - mu_s)^T = U D V^T`` with ``d = det(U V^T)``
    (a rotation, never a reflection), ``s = tr(D diag(1, 1, d)) / sigma_s^2`` and
    ``t = mu_t - s R mu_s``.

    Args:
        source: (N, 3) points, N >= 3, finite.
        target: (N, 3) points, matched to ``source`` row by row.

    Returns:
        ``s`` (target units per source unit), ``R`` (3, 3), ``t`` (3,).
    """
    _check_points(source, target)
    mu_s, mu_t = source.mean(0), target.mean(0)
    a0, b0 = source - mu_s, target - mu_t
    U, D, Vt = np.linalg.svd(b0.T @ a0 / len(source))
    d = np.ones(3)
    if np.linalg.det(U @ Vt) < 0:
        d[-1] = -1
    R = U @ np.diag(d) @ Vt
    s = float((D * d).sum() / a0.var(0).sum())
    return s, R, mu_t - s * R @ mu_s


def aligned_distances(source: np.ndarray, target: np.ndarray) -> np.ndarray:
    """(N,) distance of each point of ``source`` (N, 3) to its match in ``target`` (N, 3) after the
    :func:`umeyama` similarity that maps ``source`` onto ``target`` (target units)."""
    s, R, t = umeyama(source, target)
    return np.linalg.norm(s * source @ R.T + t - target, axis=-1)


def _finite_joints(est: np.ndarray, truth: np.ndarray, mask: np.ndarray | None) -> np.ndarray:
    if est.ndim != 3 or est.shape[-1] != 3 or est.shape != truth.shape:
        raise ValueError(f"{est.shape=} and {truth.shape=} but expected two (F, J, 3) arrays of one shape")
    ok = np.isfinite(est).all(-1) & np.isfinite(truth).all(-1)
    if mask is not None:
        if mask.shape != ok.shape:
            raise ValueError(f"{mask.shape=} but expected {ok.shape} (F, J)")
        ok &= mask
    return ok


def mpjpe(est: np.ndarray, truth: np.ndarray, joints: np.ndarray | None = None) -> float:
    """Mean joint distance without alignment (truth units): estimate and truth in one world frame.

    Args:
        est, truth: (F, J, 3) joint positions.
        joints: indices of the joints to score (e.g. :data:`LIMB_IDX`); default all.

    Returns:
        The mean over frames and joints finite in both; NaN when none is.
    """
    if est.ndim != 3 or est.shape[-1] != 3 or est.shape != truth.shape:
        raise ValueError(f"{est.shape=} and {truth.shape=} but expected two (F, J, 3) arrays of one shape")
    if joints is not None:
        est, truth = est[:, joints], truth[:, joints]
    d = np.linalg.norm(est - truth, axis=-1)
    d = d[np.isfinite(d)]
    return float(d.mean()) if d.size else float("nan")


def w_mpjpe(est: np.ndarray, truth: np.ndarray, mask: np.ndarray | None = None) -> float:
    """Mean joint distance after one similarity for the whole sequence (truth units).

    Args:
        est, truth: (F, J, 3) joint positions; any world frames and scales (the similarity maps
            ``est`` onto ``truth``).
        mask: (F, J) joints to score; default every joint finite in both.

    Returns:
        The mean over the scored joints; NaN when fewer than 3 are scored.
    """
    ok = _finite_joints(est, truth, mask)
    if ok.sum() < 3:
        return float("nan")
    return float(aligned_distances(est[ok], truth[ok]).mean())


def pa_mpjpe(est: np.ndarray, truth: np.ndarray, mask: np.ndarray | None = None,
             min_joints: int = 3) -> tuple[float, int]:
    """Mean joint distance after one similarity per frame (Procrustes-aligned MPJPE, truth units).

    Args:
        est, truth: (F, J, 3) joint positions.
        mask: (F, J) joints to score; default every joint finite in both.
        min_joints: frames with fewer scored joints than this are left out (3 at least: a
            similarity of fewer points is not determined).

    Returns:
        The mean over the scored frames of each frame's mean distance (NaN if none is scored), and
        the number of frames scored.
    """
    if min_joints < 3:
        raise ValueError(f"{min_joints=} but a similarity needs at least 3 joints")
    ok = _finite_joints(est, truth, mask)
    per_frame = [aligned_distances(est[f, ok[f]], truth[f, ok[f]]).mean()
                 for f in range(len(est)) if ok[f].sum() >= min_joints]
    return (float(np.mean(per_frame)) if per_frame else float("nan")), len(per_frame)


def limb_relative_errors(est: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """(9,) ``||X - X_hat|| / ||X||`` of each limb's parent-relative trajectory (Park & Sheikh 2011).

    ``X`` is the (F', 3) stack of a limb joint's position minus its parent's in the truth, ``X_hat``
    the same in the estimate, over the F' frames where both are finite; NaN for a limb with none.

    Args:
        est, truth: (F, 15, 3) positions of :data:`artraj.core.skeleton.JOINTS`, one world frame.

    Returns:
        One relative error per limb, in :data:`artraj.core.skeleton.LIMB_JOINTS` order.
    """
    if est.shape != truth.shape or est.shape[1:] != (len(JOINTS), 3):
        raise ValueError(f"{est.shape=} and {truth.shape=} but expected (F, {len(JOINTS)}, 3) each")
    out = []
    for i, p in zip(LIMB_IDX, PARENT_IDX):
        x = truth[:, i] - truth[:, p]
        xh = est[:, i] - est[:, p]
        ok = np.all(np.isfinite(x), axis=1) & np.all(np.isfinite(xh), axis=1)
        out.append(np.linalg.norm(x[ok] - xh[ok]) / np.linalg.norm(x[ok]) if ok.any() else np.nan)
    return np.array(out)


def relative_error(est: np.ndarray, truth: np.ndarray) -> float:
    """The mean over limbs of :func:`limb_relative_errors` (limbs with no finite frame left out)."""
    return float(np.nanmean(limb_relative_errors(est, truth)))
