"""Spherical parameterisation of a relative trajectory (Park & Sheikh 2011, sec. 3.2).

A limb's relative vector is ``r (sin th cos ph, sin th sin ph, cos th)`` in a
parent-centred frame whose pole is rotated away from the trajectory, so the
angles stay well defined; both angle trajectories are unwrapped to stay
continuous and then written in the DCT basis: ``th = Theta a_th``,
``ph = Theta a_ph``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def pole_rotation(rel: np.ndarray) -> np.ndarray:
    """(3, 3) rotation R_pole_world whose z axis is farthest from the directions rel (F, 3).

    The pole is the eigenvector of the directions' scatter with the smallest
    eigenvalue: the trajectory then stays near the equator.
    """
    d = rel[np.all(np.isfinite(rel), axis=1)]
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    w, V = np.linalg.eigh(d.T @ d)
    z = V[:, 0]
    x = V[:, 2]  # main direction of the trajectory: longitude 0
    y = np.cross(z, x)
    return np.stack([x, y, z])


def to_angles(rel: np.ndarray, R_pole_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(F,) polar and azimuth angles of rel (F, 3) in the pole frame, azimuth unwrapped.

    NaN rows stay NaN; unwrapping runs over the finite frames in order.
    """
    p = rel @ R_pole_world.T
    r = np.linalg.norm(p, axis=1)
    with np.errstate(invalid="ignore"):
        theta = np.arccos(np.clip(p[:, 2] / r, -1.0, 1.0))
    phi = np.arctan2(p[:, 1], p[:, 0])
    ok = np.isfinite(phi)
    phi[ok] = np.unwrap(phi[ok])
    return theta, phi


def from_angles(theta: np.ndarray, phi: np.ndarray, radius: np.ndarray | float, R_pole_world: np.ndarray) -> np.ndarray:
    """(F, 3) relative vectors in world axes from angles (F,) and radius."""
    st = np.sin(theta)
    p = np.stack([st * np.cos(phi), st * np.sin(phi), np.cos(theta)], axis=-1)
    return (np.asarray(radius, float)[..., None] * p) @ R_pole_world


@dataclass(frozen=True)
class SphericalTrajectory:
    """Angles of one limb in the DCT basis.

    Attributes:
        R_pole_world: (3, 3) rotation of the parameterisation frame.
        a_theta, a_phi: (K,) basis coefficients of the two angles.
        radius_m: bone length.
    """

    R_pole_world: np.ndarray
    a_theta: np.ndarray
    a_phi: np.ndarray
    radius_m: float

    def relative(self, theta_basis: np.ndarray) -> np.ndarray:
        """(F, 3) relative trajectory for the basis (F, K)."""
        return from_angles(theta_basis @ self.a_theta, theta_basis @ self.a_phi, self.radius_m, self.R_pole_world)


def fit_spherical(
    rel: np.ndarray, theta_basis: np.ndarray, radius_m: float, *, accel_ridge: float = 0.0, free_k: int = 0,
    gap_factor: float | None = None,
) -> SphericalTrajectory:
    """Project a relative trajectory (F, 3; NaN allowed) onto angle coefficients by least squares
    (:func:`fit_angles` on its angles in the pole frame farthest from it)."""
    R = pole_rotation(rel)
    th, ph = to_angles(rel, R)
    ok = np.isfinite(th) & np.isfinite(ph)
    a_th, a_ph = fit_angles(theta_basis, th, ph, ok, accel_ridge=accel_ridge, free_k=free_k, gap_factor=gap_factor)
    return SphericalTrajectory(R, a_th, a_ph, float(radius_m))


def fit_angles(
    theta_basis: np.ndarray, th: np.ndarray, ph: np.ndarray, ok: np.ndarray, *, accel_ridge: float = 0.0,
    free_k: int = 0, gap_factor: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Basis coefficients of the angles ``th``, ``ph`` (F,) fitted on the frames ``ok`` (F,) bool.

    ``accel_ridge`` > 0 adds ``accel_ridge * sum_k lambda_k^2 a_k^2`` (the angles' squared second
    differences, lambda_k the path-Laplacian eigenvalues), so a large basis bridges gaps smoothly;
    the first ``free_k`` coefficients are left unpenalised, and the frames outside ``ok`` pay
    ``gap_factor`` times it for their second differences, across long gaps also their first
    (:func:`artraj.core.basis.gap_rows`; default factor :data:`artraj.core.basis.GAP_FACTOR`).
    """
    from .basis import GAP_FACTOR, gap_rows, laplacian_eigenvalues

    gap_factor = GAP_FACTOR if gap_factor is None else gap_factor
    A = theta_basis[ok]
    th_ok, ph_ok = th[ok], ph[ok]
    if accel_ridge > 0:
        lam = laplacian_eigenvalues(*theta_basis.shape)
        lam[:free_k] = 0.0
        # every coefficient beyond free_k pays its acceleration; every frame without data does too
        reg = np.vstack([np.diag(lam), gap_factor * gap_rows(theta_basis, ok)]) * np.sqrt(accel_ridge)
        A = np.vstack([A, reg])
        zeros = np.zeros(len(reg))
        th_ok, ph_ok = np.concatenate([th_ok, zeros]), np.concatenate([ph_ok, zeros])
    a_th, *_ = np.linalg.lstsq(A, th_ok, rcond=None)
    a_ph, *_ = np.linalg.lstsq(A, ph_ok, rcond=None)
    return a_th, a_ph
