"""Refinement by reprojection error (Park & Sheikh 2011, eq. 5-7).

The limbs of one recursion level are refined together: each limb's angle
coefficients (and, when its length is unknown, its log length) are moved to
minimise the robust reprojection error of its endpoint. Limbs of a level do
not share parameters, so each is solved as its own small problem with
``scipy.optimize.least_squares`` (the level's Jacobian would be block
diagonal); the Jacobian is built per frame (pixels by angles) and chained
through the basis. Frames without a keypoint add no residual and the basis
fills them in.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.optimize import least_squares

from .basis import GAP_FACTOR, gap_rows, laplacian_eigenvalues
from .camera import CameraTrack, distort
from .spherical import SphericalTrajectory, from_angles


@dataclass(frozen=True)
class LimbTerm:
    """One limb in the refinement.

    Attributes:
        parent_world: (F, 3) parent positions (fixed).
        keypoints_px: (F, 2) observed endpoint, NaN where unseen.
        basis: (F, K) angle basis.
        init: initial spherical trajectory.
        refine_radius: also refine the bone length.
        radius_prior_m: length prior (used when refine_radius).
        free_k: leading coefficients left out of the smoothness term.
    """

    parent_world: np.ndarray
    keypoints_px: np.ndarray
    basis: np.ndarray
    init: SphericalTrajectory
    refine_radius: bool = False
    radius_prior_m: float = np.nan
    free_k: int = 0  # the first free_k coefficients pay no smoothness (the paper's basis)


def project_points(cams: CameraTrack, X_world: np.ndarray) -> np.ndarray:
    """(F, 2) pixels of one point per frame (F, 3)."""
    R = cams.T_cam_world[:, :3, :3]
    t = cams.T_cam_world[:, :3, 3]
    Xc = np.einsum("fij,fj->fi", R, X_world) + t
    xn = distort(Xc[:, :2] / Xc[:, 2:3], cams.intrinsics.dist)
    K = cams.K()
    return np.einsum("fij,fj->fi", K[:, :2, :2], xn) + K[:, :2, 2]


def _unpack(term: LimbTerm, p: np.ndarray) -> SphericalTrajectory:
    k = term.basis.shape[1]
    r = float(np.exp(p[2 * k])) if term.refine_radius else term.init.radius_m
    return replace(term.init, a_theta=p[:k], a_phi=p[k : 2 * k], radius_m=r)


def refine_level(
    cams: CameraTrack,
    terms: list[LimbTerm],
    *,
    loss: str = "huber",
    f_scale_px: float = 3.0,
    radius_sigma_log: float = 0.15,
    max_nfev: int = 30,
    accel_weight_px: float = 0.0,
    gap_factor: float = GAP_FACTOR,
) -> tuple[list[SphericalTrajectory], list[float]]:
    """Refine the limbs of one level; returns their trajectories and RMS reprojection error (px).

    ``accel_weight_px`` adds a smoothness term: the endpoint's acceleration along the sphere,
    ``r * lambda_k * a_k`` per angle coefficient (DCT vectors are eigenvectors of the path
    Laplacian, so this is ``r |D^2 angle|`` summed over frames), in pixels per metre per frame^2.
    It lets a large basis fill gaps in the keypoints without swinging through them. A term's
    first ``free_k`` coefficients (the paper's basis of the branch choice) are not penalised,
    so a trajectory inside that basis is recovered without bias; at the frames without a
    keypoint the angles' second differences (and, across a long gap, first differences) pay
    ``gap_factor`` times that weight (``r |D angle|``, :func:`artraj.core.basis.gap_rows`), so a gap
    is bridged with the least motion.
    """
    seen_masks = [np.all(np.isfinite(t.keypoints_px), axis=1) for t in terms]
    gaps = [gap_rows(t.basis, m) for t, m in zip(terms, seen_masks)]
    sizes, x0, rows = [], [], []
    for term, seen, gap in zip(terms, seen_masks, gaps):
        k = term.basis.shape[1]
        p = [term.init.a_theta, term.init.a_phi]
        if term.refine_radius:
            p.append([np.log(term.init.radius_m)])
        x0.append(np.concatenate(p))
        sizes.append(len(x0[-1]))
        rows.append(2 * int(seen.sum()) + (1 if term.refine_radius else 0) + (2 * (k + len(gap)) if accel_weight_px > 0 else 0))
    offs = np.concatenate([[0], np.cumsum(sizes)])
    roffs = np.concatenate([[0], np.cumsum(rows)])
    lams = [laplacian_eigenvalues(t.basis.shape[0], t.basis.shape[1]) for t in terms]
    for lam, t in zip(lams, terms):
        lam[: t.free_k] = 0.0

    def residuals(x: np.ndarray) -> np.ndarray:
        return np.concatenate([residuals_one(i, x[offs[i] : offs[i + 1]]) for i in range(len(terms))])

    def residuals_one(i: int, p: np.ndarray) -> np.ndarray:
        out = []
        for term in terms[i : i + 1]:
            traj = _unpack(term, p)
            X = term.parent_world + traj.relative(term.basis)
            uv = project_points(cams, X)
            m = seen_masks[i]
            out.append((uv[m] - term.keypoints_px[m]).ravel())
            if term.refine_radius:
                scale_px = f_scale_px / radius_sigma_log
                out.append([scale_px * (np.log(traj.radius_m) - np.log(term.radius_prior_m))])
            if accel_weight_px > 0:
                w = accel_weight_px * term.init.radius_m * lams[i]
                out.append(w * traj.a_theta)
                out.append(w * traj.a_phi)
                wg = gap_factor * accel_weight_px * term.init.radius_m
                out.append(wg * (gaps[i] @ traj.a_theta))
                out.append(wg * (gaps[i] @ traj.a_phi))
        return np.concatenate(out)

    def jacobian_one(i: int, p: np.ndarray) -> np.ndarray:
        """Jacobian of one limb: per frame, d(pixels)/d(angles) by a small step, times the
        basis rows (the chain rule through theta = Theta a): three projections instead of one
        residual evaluation per column, which dominated the stage's time."""
        for term in terms[i : i + 1]:
            traj = _unpack(term, p)
            B = term.basis
            m = seen_masks[i]
            th, ph = B @ traj.a_theta, B @ traj.a_phi
            uv = project_points(cams, term.parent_world + from_angles(th, ph, traj.radius_m, traj.R_pole_world))
            h = 1e-6
            d_th = (project_points(cams, term.parent_world + from_angles(th + h, ph, traj.radius_m, traj.R_pole_world)) - uv) / h
            d_ph = (project_points(cams, term.parent_world + from_angles(th, ph + h, traj.radius_m, traj.R_pole_world)) - uv) / h
            Bm = B[m]
            k = B.shape[1]
            J = np.zeros((rows[i], sizes[i]))
            n2 = 2 * int(m.sum())
            J[:n2, :k] = (d_th[m][:, :, None] * Bm[:, None, :]).reshape(n2, k)
            J[:n2, k : 2 * k] = (d_ph[m][:, :, None] * Bm[:, None, :]).reshape(n2, k)
            row = n2
            if term.refine_radius:
                r_h = traj.radius_m * np.exp(h)
                d_r = (project_points(cams, term.parent_world + from_angles(th, ph, r_h, traj.R_pole_world)) - uv) / h
                J[:n2, 2 * k] = d_r[m].ravel()
                J[row, 2 * k] = f_scale_px / radius_sigma_log
                row += 1
            if accel_weight_px > 0:
                w = accel_weight_px * term.init.radius_m * lams[i]
                J[row + np.arange(k), np.arange(k)] = w
                J[row + k + np.arange(k), k + np.arange(k)] = w
                row += 2 * k
                g = len(gaps[i])
                wg = gap_factor * accel_weight_px * term.init.radius_m
                J[row : row + g, :k] = wg * gaps[i]
                J[row + g : row + 2 * g, k : 2 * k] = wg * gaps[i]
        return J

    # Limbs of a level share no parameter: each is its own small problem (dense Jacobian,
    # exact trust-region steps), which converges in fewer steps than the joint sparse one.
    x = np.concatenate(x0)
    for i in range(len(terms)):
        sl = slice(offs[i], offs[i + 1])

        def fun(p: np.ndarray, i: int = i) -> np.ndarray:
            return residuals_one(i, p)

        def jac(p: np.ndarray, i: int = i) -> np.ndarray:
            return jacobian_one(i, p)

        p0 = x[sl].copy()
        r0 = fun(p0)
        if not np.all(np.isfinite(r0)):  # an endpoint behind a camera: keep the initial trajectory
            continue
        sol = least_squares(fun, p0, jac=jac, method="trf", tr_solver="lsmr", loss=loss, f_scale=f_scale_px,
                            x_scale="jac", max_nfev=max_nfev)
        if np.all(np.isfinite(fun(sol.x))):
            x[sl] = sol.x
    trajs = [_unpack(t, x[offs[i] : offs[i + 1]]) for i, t in enumerate(terms)]
    res = residuals(x)
    rms = []
    for i in range(len(terms)):
        r = res[roffs[i] : roffs[i] + 2 * int(seen_masks[i].sum())].reshape(-1, 2)
        rms.append(float(np.sqrt(np.mean(np.sum(r * r, axis=1)))) if len(r) else float("nan"))
    return trajs, rms
