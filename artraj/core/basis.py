"""The DCT trajectory basis (Park & Sheikh 2011, eq. 2).

A trajectory of F frames in one coordinate is approximated as ``Theta a`` with
``Theta`` the first K columns of the orthonormal DCT-II basis (F x K). These
vectors are the eigenvectors of the path-graph Laplacian (Neumann ends) with
eigenvalues ``4 sin^2(pi k / 2F)``, the fact the branch solver's Viterbi
surrogate leans on.
"""

from __future__ import annotations

import numpy as np


def dct_basis(n_frames: int, k: int) -> np.ndarray:
    """(F, K) orthonormal DCT-II basis, column k = c_k cos(pi (2t + 1) k / 2F).

    Written from the closed form rather than through ``scipy.fft.dct`` of an
    identity, which would build an F x F matrix only to keep K columns.
    """
    if not 1 <= k <= n_frames:
        raise ValueError(f"{k=} basis vectors for {n_frames=}: expected 1 <= K <= F")
    t = np.arange(n_frames)[:, None]
    kk = np.arange(k)[None, :]
    theta = np.cos(np.pi * (2 * t + 1) * kk / (2 * n_frames))
    theta *= np.sqrt(2.0 / n_frames)
    theta[:, 0] = np.sqrt(1.0 / n_frames)
    return theta


def laplacian_eigenvalues(n_frames: int, k: int) -> np.ndarray:
    """(K,) path-Laplacian eigenvalues of the first K DCT-II vectors."""
    return 4.0 * np.sin(np.pi * np.arange(k) / (2 * n_frames)) ** 2


#: weight of the acceleration at frames without a keypoint, relative to ``accel_weight_px``: with
#: nothing else there, the basis alone bridges a gap (a foot swung far off); a stronger term starts
#: to bend the frames beside a gap (docs/tuning-log.md)
GAP_FACTOR = 3.0


#: a run of at least this many frames without a keypoint also pays its velocity (below)
GAP_VELOCITY_MIN_FRAMES = 6
#: weight of those velocity rows relative to the acceleration rows
GAP_VELOCITY_FACTOR = 1.0


def gap_rows(theta: np.ndarray, seen: np.ndarray) -> np.ndarray:
    """(G, K) smoothness rows of the basis at the frames without a keypoint.

    ``rows @ a`` holds, for the coefficient vector a's trajectory, the second difference
    (per frame^2) at every unseen frame (at the sequence's ends, at the nearest frame with two
    neighbours) and, across every run of at least ``GAP_VELOCITY_MIN_FRAMES`` unseen frames,
    ``GAP_VELOCITY_FACTOR`` times the first differences into, through and out of it. A term on
    them lets the basis bridge a gap with the least motion: without one, the unpenalised
    low-frequency coefficients swung a foot by up to 0.6 m through a 25-frame gap.

    The acceleration alone bridges a short gap as the motion goes on (a dropped frame in a
    swing), but across a long one it carries the end velocities on, so a limb that turned back
    unseen is swung out the other way. What a limb does through a long gap is unknown; the
    velocity rows bring it there by the shortest way. They are not used for short gaps, where
    they would stop the motion through a single dropped frame (docs/tuning-log.md).
    """
    n = len(theta)
    if n < 3:
        return np.zeros((0, theta.shape[1]))
    unseen = ~np.asarray(seen, bool)
    centres = np.unique(np.clip(np.flatnonzero(unseen), 1, n - 2))
    rows = [theta[centres - 1] - 2.0 * theta[centres] + theta[centres + 1]]
    edges = np.diff(np.concatenate([[0], unseen.astype(np.int8), [0]]))
    for a, b in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)):
        if b - a >= GAP_VELOCITY_MIN_FRAMES:
            c = np.arange(max(a, 1), min(b + 1, n))  # differences c-1 -> c into, across and out of the run
            rows.append(GAP_VELOCITY_FACTOR * (theta[c] - theta[c - 1]))
    return np.vstack(rows)


def outside_projector(theta: np.ndarray, observed: np.ndarray | None = None) -> np.ndarray:
    """(n, n) residual maker ``I - Q Q^T`` of the basis restricted to the ``observed`` frames.

    Q is an orthonormal basis (QR) of the columns of ``theta`` (F, K) on the n rows where
    ``observed`` (F,) bool is set (all when None), so ``P @ x[observed]`` is the least-squares
    residual of x on those rows. The one projector behind eq. 10 (the segment program's
    smoothness term), eq. 13 (reconstructibility) and the root stage's scale search.
    """
    A = theta if observed is None else theta[observed]
    Q, _ = np.linalg.qr(A)
    return np.eye(len(A)) - Q @ Q.T


def residual_outside_basis(x: np.ndarray, theta: np.ndarray, observed: np.ndarray | None = None) -> float:
    """Squared norm of the part of trajectory x (F, D) that the basis cannot fit.

    With ``observed`` (F,) bool, the fit uses only those frames (least squares
    on the rows of Theta): the cost of eq. 10 when keypoints are missing.
    """
    y = np.asarray(x, dtype=float)
    r = outside_projector(theta, observed) @ (y if observed is None else y[observed])
    return float(np.sum(r * r))
