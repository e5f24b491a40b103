"""Simpler reconstructions to compare the paper's method with, from the same rays.

- :func:`trajectory_basis_points` / :func:`trajectory_basis_cv`: each joint alone as a
  linear combination of DCT trajectories fitted to its rays (Park, Shiratori, Matthews &
  Sheikh, ECCV 2010), with no articulation;
- :func:`nearest_previous_signs`: in each frame, the ray-sphere candidate nearest the
  previous frame's choice (a greedy stand-in for the branch program, eq. 10-12);
- :func:`oracle_motion`: the per-frame oracle, the candidate nearest the truth, which
  bounds what any branch choice can reach under the rays' noise.

No library offers these, so they are written here. Inputs are rays as
:meth:`artraj.core.camera.CameraTrack.rays_world` gives them: camera centres (F, 3) and unit
directions, NaN where a keypoint is missing. Joints are :data:`artraj.core.skeleton.JOINTS`;
positions (F, 15, 3) in metres, world frame.
"""

from __future__ import annotations

import numpy as np

from .basis import dct_basis
from .candidates import Candidates, ray_sphere_candidates
from .metrics import LIMB_IDX, PARENT_IDX
from .skeleton import JOINTS, TORSO


def trajectory_basis_points(centers_world: np.ndarray, rays_world: np.ndarray, k: int) -> np.ndarray:
    """(F, 3) one point's trajectory ``X_t = Theta_t a`` from its rays alone (ECCV 2010).

    Linear least squares on the ray constraints ``(I - v_t v_t^T)(Theta_t a - C_t) = 0`` (the
    point's perpendicular offset from each observed ray, metres) for the (K, 3) DCT coefficients
    ``a``. Unobserved frames are given by the basis.

    Args:
        centers_world: (F, 3) camera centres C_t.
        rays_world: (F, 3) unit rays v_t (NaN where unobserved).
        k: number of DCT trajectories K.
    """
    F = len(centers_world)
    obs = np.flatnonzero(np.all(np.isfinite(rays_world), axis=1) & np.all(np.isfinite(centers_world), axis=1))
    theta = dct_basis(F, k)
    v = rays_world[obs]
    P = np.eye(3)[None] - v[:, :, None] * v[:, None, :]  # (n, 3, 3) projector orthogonal to each ray
    # X_t[c] = sum_k theta[t, k] a[k, c]: the (3, 3K) row block of frame t is P_t (I_3 kron theta_t)
    A = np.einsum("nij,nk->nijk", P, theta[obs]).reshape(3 * len(obs), 3 * k)
    b = np.einsum("nij,nj->ni", P, centers_world[obs]).reshape(-1)
    a, *_ = np.linalg.lstsq(A, b, rcond=None)
    return theta @ a.reshape(3, k).T


def trajectory_basis_cv(
    centers_world: np.ndarray, rays_world: np.ndarray, ks: list[int], folds: int = 5
) -> tuple[np.ndarray, int, dict[int, float]]:
    """:func:`trajectory_basis_points` with K chosen by cross-validation.

    Each fold hides every ``folds``-th observed frame; the score is the mean angle (radians)
    between a held-out ray and the direction from its camera centre to the predicted point.
    Sizes with fewer constraints than unknowns are skipped.

    Returns:
        The (F, 3) trajectory with the best K, that K, and the score of every K tried.
    """
    obs = np.flatnonzero(np.all(np.isfinite(rays_world), axis=1))
    scores: dict[int, float] = {}
    for k in ks:
        if 3 * k > 2 * len(obs) * (folds - 1) / folds:  # fewer constraints than unknowns
            continue
        angles = []
        for fold in range(folds):
            held = obs[fold::folds]
            train = rays_world.copy()
            train[held] = np.nan
            X = trajectory_basis_points(centers_world, train, k)
            d = X[held] - centers_world[held]
            cos = np.einsum("fi,fi->f", d, rays_world[held]) / np.maximum(np.linalg.norm(d, axis=1), 1e-12)
            angles.append(np.arccos(np.clip(cos, -1, 1)))
        scores[k] = float(np.mean(np.concatenate(angles)))
    if not scores:
        raise ValueError(f"{len(obs)} observed frames: too few for any K in {ks}")
    best = min(scores, key=lambda k: (scores[k], k))
    return trajectory_basis_points(centers_world, rays_world, best), best, scores


def nearest_previous_signs(cand: Candidates) -> np.ndarray:
    """(F,) sign in {-1, 0, +1}: in each observed frame the candidate nearest the previous frame's choice.

    Greedy, frame by frame; both choices of the first observed frame are tried and the chain
    whose summed squared jumps are smaller is kept. Unobserved frames get 0.
    """
    obs = np.flatnonzero(cand.observed)
    best, best_cost = np.zeros(cand.n_frames), np.inf
    if len(obs) == 0:
        return best
    plus, minus = cand.points(np.ones(cand.n_frames)), cand.points(-np.ones(cand.n_frames))
    for start in (1.0, -1.0):
        sign = np.zeros(cand.n_frames)
        sign[obs[0]] = start
        prev = plus[obs[0]] if start > 0 else minus[obs[0]]
        cost = 0.0
        for t in obs[1:]:
            dp, dm = np.sum((plus[t] - prev) ** 2), np.sum((minus[t] - prev) ** 2)
            sign[t] = 1.0 if dp <= dm else -1.0
            cost += min(dp, dm)
            prev = plus[t] if dp <= dm else minus[t]
        if cost < best_cost:
            best, best_cost = sign, cost
    return best


def fill_relative(rel: np.ndarray, radius_m: float) -> np.ndarray:
    """(F, 3) relative vectors (F, 3) with NaN frames linearly interpolated (held at the ends),
    rescaled to ``radius_m``; all-NaN input comes back unchanged."""
    out = rel.copy()
    known = np.all(np.isfinite(rel), axis=1)
    if not known.any():
        return out
    t = np.arange(len(rel))
    for c in range(3):
        out[:, c] = np.interp(t, t[known], rel[known, c])
    out *= radius_m / np.maximum(np.linalg.norm(out, axis=1, keepdims=True), 1e-12)
    return out


def _check_rays(centers_world: np.ndarray, rays_world: np.ndarray, positions: np.ndarray) -> None:
    F, J = positions.shape[:2]
    if centers_world.shape != (F, 3) or rays_world.shape != (F, J, 3) or J != len(JOINTS):
        raise ValueError(f"{centers_world.shape=}, {rays_world.shape=}, {positions.shape=} but expected "
                         f"(F, 3), (F, {len(JOINTS)}, 3), (F, {len(JOINTS)}, 3)")


def nearest_previous_motion(centers_world: np.ndarray, rays_world: np.ndarray, root_world: np.ndarray,
                            lengths_m: np.ndarray) -> np.ndarray:
    """(F, J, 3): the torso of ``root_world`` (F, J, 3), each limb by :func:`nearest_previous_signs`
    around its own parent's estimate (parents first), gaps filled by :func:`fill_relative`.

    Args:
        centers_world: (F, 3); rays_world: (F, J, 3) per joint.
        root_world: (F, J, 3) with the torso joints filled (the rest is ignored).
        lengths_m: (J,) bone lengths (joint to parent).
    """
    _check_rays(centers_world, rays_world, root_world)
    X = np.full_like(root_world, np.nan)
    ti = [JOINTS.index(j) for j in TORSO]
    X[:, ti] = root_world[:, ti]
    for i, p in zip(LIMB_IDX, PARENT_IDX):  # parents come before children
        cand = ray_sphere_candidates(centers_world, rays_world[:, i], X[:, p], lengths_m[i])
        rel = np.where(cand.observed[:, None], cand.points(nearest_previous_signs(cand)), np.nan)
        X[:, i] = X[:, p] + fill_relative(rel, lengths_m[i])
    return X


def trajectory_basis_motion(centers_world: np.ndarray, rays_world: np.ndarray, root_world: np.ndarray,
                            k_max_fraction: float = 0.25) -> tuple[np.ndarray, list[int]]:
    """(F, J, 3): the joints of ``root_world`` (F, J, 3), each limb joint replaced by the
    cross-validated linear trajectory basis (K from 2 to ``k_max_fraction`` x F, 8 sizes);
    and the K chosen for each limb."""
    _check_rays(centers_world, rays_world, root_world)
    F = len(root_world)
    X = root_world.copy()
    ks = sorted(set(np.geomspace(2, max(3, k_max_fraction * F), 8).round().astype(int)))
    chosen = []
    for i in LIMB_IDX:
        X[:, i], k, _ = trajectory_basis_cv(centers_world, rays_world[:, i], ks)
        chosen.append(k)
    return X, chosen


def oracle_motion(centers_world: np.ndarray, rays_world: np.ndarray, truth_world: np.ndarray,
                  lengths_m: np.ndarray) -> np.ndarray:
    """(F, J, 3): the per-frame oracle: around the true parent, the candidate nearest the truth.

    Torso joints are the truth's; a limb joint in a frame without a ray is NaN.
    """
    _check_rays(centers_world, rays_world, truth_world)
    X = truth_world.copy()
    for i, p in zip(LIMB_IDX, PARENT_IDX):
        cand = ray_sphere_candidates(centers_world, rays_world[:, i], truth_world[:, p], lengths_m[i])
        F = len(truth_world)
        plus, minus = cand.points(np.ones(F)), cand.points(-np.ones(F))
        d = truth_world[:, i] - truth_world[:, p]
        pick = np.linalg.norm(plus - d, axis=1) <= np.linalg.norm(minus - d, axis=1)
        X[:, i] = truth_world[:, p] + np.where(pick[:, None], plus, minus)
    return X
