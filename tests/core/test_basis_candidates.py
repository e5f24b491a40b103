"""DCT basis (eq. 2) and ray-sphere candidates (eq. 8-9) on constructed cases."""

from __future__ import annotations

import numpy as np
import pytest

from artraj.core.basis import (
    dct_basis,
    laplacian_eigenvalues,
    outside_projector,
    residual_outside_basis,
)
from artraj.core.candidates import ray_sphere_candidates


@pytest.mark.parametrize(("n_frames", "k"), [(1, 1), (7, 3), (50, 50), (300, 15)])
def test_dct_orthonormal(n_frames: int, k: int) -> None:
    theta = dct_basis(n_frames, k)
    assert theta.shape == (n_frames, k)
    np.testing.assert_allclose(theta.T @ theta, np.eye(k), atol=1e-12)


@pytest.mark.parametrize(("n_frames", "k"), [(10, 10), (120, 12)])
def test_dct_laplacian_eigenvectors(n_frames: int, k: int) -> None:
    """Path-graph Laplacian with Neumann ends: L theta_k = 4 sin^2(pi k / 2F) theta_k."""
    lap = 2 * np.eye(n_frames) - np.eye(n_frames, k=1) - np.eye(n_frames, k=-1)
    lap[0, 0] = lap[-1, -1] = 1
    theta = dct_basis(n_frames, k)
    np.testing.assert_allclose(lap @ theta, theta * laplacian_eigenvalues(n_frames, k), atol=1e-12)


def test_dct_rejects_bad_k() -> None:
    with pytest.raises(ValueError, match="expected 1 <= K <= F"):
        dct_basis(5, 6)


def test_residual_outside_basis_zero_for_spanned() -> None:
    theta = dct_basis(40, 5)
    x = theta @ np.arange(15.0).reshape(5, 3)
    assert residual_outside_basis(x, theta) == pytest.approx(0.0, abs=1e-20)
    observed = np.ones(40, bool)
    observed[::3] = False
    assert residual_outside_basis(x, theta, observed) == pytest.approx(0.0, abs=1e-20)


def test_outside_projector_is_the_least_squares_residual_maker() -> None:
    """P = I - Q Q^T on the observed rows: idempotent, symmetric, and P x the lstsq residual."""
    rng = np.random.default_rng(0)
    theta = dct_basis(60, 8)
    observed = rng.random(60) > 0.3
    P = outside_projector(theta, observed)
    n = int(observed.sum())
    assert P.shape == (n, n)
    np.testing.assert_allclose(P @ P, P, atol=1e-12)
    np.testing.assert_allclose(P, P.T, atol=1e-12)
    x = rng.normal(size=(60, 3))
    coef, *_ = np.linalg.lstsq(theta[observed], x[observed], rcond=None)
    np.testing.assert_allclose(P @ x[observed], x[observed] - theta[observed] @ coef, atol=1e-12)
    assert residual_outside_basis(x, theta, observed) == pytest.approx(float(np.sum((P @ x[observed]) ** 2)))


def _ray_through(center: np.ndarray, point: np.ndarray) -> np.ndarray:
    v = point - center
    return v / np.linalg.norm(v)


def test_candidates_recover_point_and_both_intersections() -> None:
    rng = np.random.default_rng(0)
    n = 50
    radius_m = 0.35
    parent = rng.normal(size=(n, 3))
    direction = rng.normal(size=(n, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    point = parent + radius_m * direction
    center = parent + rng.normal(size=(n, 3)) * 3 + np.array([0, 0, 5.0])
    ray = np.stack([_ray_through(c, p) for c, p in zip(center, point)])
    cand = ray_sphere_candidates(center, ray, parent, radius_m)
    assert cand.observed.all() and not cand.missed.any()
    np.testing.assert_allclose(np.einsum("fi,fi->f", cand.mid, cand.ray), 0.0, atol=1e-12)
    for sign in (-1, 1):
        rel = cand.points(np.full(n, sign))
        np.testing.assert_allclose(np.linalg.norm(rel, axis=1), radius_m, rtol=1e-12)  # on the sphere
        off_ray = np.cross(parent + rel - center, ray)
        np.testing.assert_allclose(off_ray, 0.0, atol=1e-12)  # on the ray
    # the true point is one of the two candidates
    err = np.minimum(
        np.linalg.norm(cand.points(np.ones(n)) - (point - parent), axis=1),
        np.linalg.norm(cand.points(-np.ones(n)) - (point - parent), axis=1),
    )
    np.testing.assert_allclose(err, 0.0, atol=1e-12)


def test_candidates_known_answer() -> None:
    """Camera at the origin looking down +z, parent at z = 5 on the axis: candidates z = 5 -+ r."""
    cand = ray_sphere_candidates(np.zeros((1, 3)), np.array([[0, 0, 1.0]]), np.array([[0, 0, 5.0]]), 0.3)
    np.testing.assert_allclose(cand.mid, 0.0, atol=1e-15)
    assert cand.half[0] == pytest.approx(0.3)
    np.testing.assert_allclose(cand.points(np.array([1])), [[0, 0, 0.3]], atol=1e-15)  # far
    np.testing.assert_allclose(cand.points(np.array([-1])), [[0, 0, -0.3]], atol=1e-15)  # near


def test_missed_ray_gives_tangent_and_flag() -> None:
    """A ray passing 0.4 m from the parent misses a 0.3 m sphere: l = 0 at the closest point."""
    center = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    ray = np.array([[0.0, 0.0, 1.0], [np.nan, np.nan, np.nan]])
    parent = np.array([[0.4, 0.0, 5.0], [0.0, 0.0, 5.0]])
    cand = ray_sphere_candidates(center, ray, parent, 0.3)
    assert cand.observed.tolist() == [True, False]
    assert cand.missed.tolist() == [True, False]
    assert cand.half[0] == 0.0
    np.testing.assert_allclose(cand.mid[0], [-0.4, 0.0, 0.0], atol=1e-15)
    assert cand.radius_needed[0] == pytest.approx(0.4)
    assert np.isnan(cand.half[1]) and np.isnan(cand.radius_needed[1])
