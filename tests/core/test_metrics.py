"""artraj.core.metrics: the similarity alignment, W-/PA-MPJPE and the paper's relative error."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from artraj.core.metrics import (
    LIMB_IDX,
    PARENT_IDX,
    aligned_distances,
    limb_relative_errors,
    mpjpe,
    pa_mpjpe,
    relative_error,
    umeyama,
    w_mpjpe,
)
from artraj.core.skeleton import JOINTS, LIMB_JOINTS, PARENTS


def _similar(X: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, float, np.ndarray, np.ndarray]:
    """``s R X + t`` for a random similarity, and that similarity."""
    s, R, t = 2.5, Rotation.random(random_state=rng.integers(1 << 31)).as_matrix(), rng.normal(size=3)
    return s * X @ R.T + t, s, R, t


def test_umeyama_recovers_a_similarity_exactly():
    rng = np.random.default_rng(0)
    A = rng.normal(size=(20, 3))
    B, s, R, t = _similar(A, rng)
    s_hat, R_hat, t_hat = umeyama(A, B)
    assert s_hat == pytest.approx(s, rel=1e-12)
    assert np.allclose(R_hat, R, atol=1e-12) and np.allclose(t_hat, t, atol=1e-12)
    assert np.allclose(R_hat @ R_hat.T, np.eye(3), atol=1e-12) and np.linalg.det(R_hat) == pytest.approx(1.0)
    assert np.max(aligned_distances(A, B)) < 1e-12


def test_umeyama_never_returns_a_reflection():
    rng = np.random.default_rng(1)
    A = rng.normal(size=(30, 3))
    B = A * np.array([1.0, 1.0, -1.0])  # a mirror image: the best rotation leaves a residual
    _, R, _ = umeyama(A, B)
    assert np.linalg.det(R) == pytest.approx(1.0)
    assert aligned_distances(A, B).mean() > 0.1


def test_bad_shapes_are_refused():
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        umeyama(np.zeros((5, 2)), np.zeros((5, 2)))
    with pytest.raises(ValueError, match="at least 3"):
        umeyama(np.zeros((2, 3)), np.zeros((2, 3)))
    with pytest.raises(ValueError, match=r"\(F, J, 3\)"):
        w_mpjpe(np.zeros((4, 15, 3)), np.zeros((4, 14, 3)))
    with pytest.raises(ValueError, match="at least 3 joints"):
        pa_mpjpe(np.zeros((4, 15, 3)), np.zeros((4, 15, 3)), min_joints=2)


def test_mpjpe_of_a_similar_copy_is_zero_and_per_frame_alignment_only_lowers_it():
    rng = np.random.default_rng(2)
    T = rng.normal(scale=0.3, size=(10, 15, 3))
    E, *_ = _similar(T, rng)
    assert w_mpjpe(E, T) < 1e-12 and pa_mpjpe(E, T)[0] < 1e-12
    noisy = T + rng.normal(scale=0.02, size=T.shape)
    w, (pa, frames) = w_mpjpe(noisy, T), pa_mpjpe(noisy, T)
    assert frames == 10 and 0 < pa <= w < 0.04  # about the noise's mean norm, 0.02 * 1.6
    # NaN joints are left out; a frame with fewer than min_joints scored joints is not counted
    noisy[3, :13] = np.nan
    pa2, frames2 = pa_mpjpe(noisy, T)
    assert frames2 == 9 and np.isfinite(pa2) and np.isfinite(w_mpjpe(noisy, T))
    mask = np.zeros((10, 15), bool)
    assert np.isnan(w_mpjpe(noisy, T, mask)) and pa_mpjpe(noisy, T, mask) == (pytest.approx(np.nan, nan_ok=True), 0)


def test_relative_error_of_the_limbs():
    assert [JOINTS[i] for i in LIMB_IDX] == list(LIMB_JOINTS)
    assert [JOINTS[p] for p in PARENT_IDX] == [PARENTS[j] for j in LIMB_JOINTS]
    rng = np.random.default_rng(3)
    T = rng.normal(scale=0.3, size=(40, 15, 3))
    assert limb_relative_errors(T + 0.0, T) == pytest.approx(np.zeros(len(LIMB_JOINTS)))
    # every parent-relative vector twice as long: relative error 1 for every limb
    E = T.copy()
    for i, p in zip(LIMB_IDX, PARENT_IDX):
        E[:, i] = E[:, p] + 2 * (T[:, i] - T[:, p])
    rel = limb_relative_errors(E, T)
    assert rel == pytest.approx(np.ones(len(LIMB_JOINTS)))
    # by hand for one limb, over the frames finite in both
    noisy = T + rng.normal(scale=0.02, size=T.shape)
    noisy[5] = np.nan
    i, p = LIMB_IDX[3], PARENT_IDX[3]
    keep = np.arange(40) != 5
    x, xh = T[keep, i] - T[keep, p], noisy[keep, i] - noisy[keep, p]
    assert limb_relative_errors(noisy, T)[3] == pytest.approx(np.linalg.norm(x - xh) / np.linalg.norm(x))
    assert relative_error(noisy, T) == pytest.approx(np.mean(limb_relative_errors(noisy, T)))
    with pytest.raises(ValueError, match="expected"):
        limb_relative_errors(T[:, :14], T[:, :14])


def test_mpjpe_without_alignment_scores_the_joints_given():
    rng = np.random.default_rng(4)
    T = rng.normal(size=(6, 15, 3))
    E = T.copy()
    E[:, LIMB_IDX, 0] += 0.05  # every limb joint 5 cm off along x, the torso exact
    assert mpjpe(E, T, LIMB_IDX) == pytest.approx(0.05)
    assert mpjpe(E, T) == pytest.approx(0.05 * len(LIMB_IDX) / 15)
    E[0, LIMB_IDX[0]] = np.nan  # left out, not counted as zero
    assert mpjpe(E, T, LIMB_IDX) == pytest.approx(0.05)
    assert np.isnan(mpjpe(np.full_like(T, np.nan), T))
