"""The baselines of artraj.core.baselines: the linear trajectory basis (ECCV 2010) and nearest-previous."""

from __future__ import annotations

import numpy as np

from artraj.core.baselines import (
    nearest_previous_signs,
    trajectory_basis_cv,
    trajectory_basis_points,
)
from artraj.core.basis import dct_basis
from artraj.core.candidates import Candidates, ray_sphere_candidates


def _orbit_rays(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Camera centres on a 90-degree orbit 4 m from the origin and unit rays to the points X (F, 3)."""
    phi = np.linspace(-np.pi / 4, np.pi / 4, len(X))
    C = np.stack([4 * np.sin(phi), 1.5 + 0 * phi, 4 * np.cos(phi)], axis=1)
    v = X - C
    return C, v / np.linalg.norm(v, axis=1, keepdims=True)


def test_trajectory_basis_recovers_a_trajectory_in_the_basis_exactly():
    F, K = 80, 6
    rng = np.random.default_rng(3)
    X = dct_basis(F, K) @ rng.normal(scale=0.3, size=(K, 3))
    C, v = _orbit_rays(X)
    v[[5, 6, 7, 40]] = np.nan  # missing frames are filled by the basis
    est = trajectory_basis_points(C, v, K)
    assert np.max(np.linalg.norm(est - X, axis=1)) < 1e-8
    # cross-validation picks a basis at least as large as the truth's and still recovers it
    est_cv, k, scores = trajectory_basis_cv(C, v, [2, 4, 6, 10])
    assert k >= K and scores[2] > 1e-3 and scores[k] < 1e-8
    assert np.max(np.linalg.norm(est_cv - X, axis=1)) < 1e-6


def test_trajectory_basis_fails_with_a_still_camera():
    """No camera motion: depth along the rays is unobservable for a smooth trajectory (ECCV 2010's limit)."""
    F, K = 80, 6
    X = dct_basis(F, K) @ np.random.default_rng(4).normal(scale=0.3, size=(K, 3))
    C = np.tile([0.0, 1.5, 4.0], (F, 1))
    v = X - C
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    est = trajectory_basis_points(C, v, K)
    # X' = C + lambda (X - C) lies in the basis too (C is constant): the estimate fits every ray
    # but sits at the wrong depth
    d = est - C
    cos = np.einsum("fi,fi->f", d, v) / np.linalg.norm(d, axis=1)
    assert np.max(np.arccos(np.clip(cos, -1, 1))) < 1e-6
    assert np.mean(np.linalg.norm(est - X, axis=1)) > 0.02


def test_nearest_previous_follows_a_smooth_limb_and_jumps_at_a_crossing():
    F = 60
    t = np.linspace(0, 1, F)
    # limb of 0.3 m around a still parent at the origin, swinging in the x-z plane; camera on the -z side
    ang = 0.4 + 0.8 * t
    rel = 0.3 * np.stack([np.sin(ang), 0 * t, np.cos(ang)], axis=1)
    C = np.tile([0.2, 0.0, -4.0], (F, 1))
    v = rel - C
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    cand = ray_sphere_candidates(C, v, np.zeros((F, 3)), 0.3)
    truth = np.where(np.einsum("fi,fi->f", rel - cand.mid, cand.ray) >= 0, 1.0, -1.0)
    v_gap = v.copy()
    v_gap[10:14] = np.nan
    cand_gap = ray_sphere_candidates(C, v_gap, np.zeros((F, 3)), 0.3)
    sign = nearest_previous_signs(cand_gap)
    seen = cand_gap.observed
    assert np.all(sign[~seen] == 0)
    # both candidate chains are smooth here (the mirror image of a smooth swing is smooth), so the
    # greedy follows one of them through the gap without switching
    assert np.all(sign[seen] == truth[seen]) or np.all(sign[seen] == -truth[seen])
    # a limb passing through the grazing point (its two candidates meet, half = 0): greedy keeps the
    # side it was on, so after the crossing it is on the wrong branch, the baseline's known failure
    half = np.abs(np.linspace(-0.3, 0.3, 7))
    ray = np.tile([1.0, 0.0, 0.0], (7, 1))
    mid = np.tile([0.0, 0.1, 0.0], (7, 1))
    crossing = Candidates(mid, ray, half, np.ones(7, bool), np.zeros(7, bool), np.full(7, 0.1))
    assert list(nearest_previous_signs(crossing)) == [1, 1, 1, 1, 1, 1, 1]  # truth: +,+,+,., -,-,-
