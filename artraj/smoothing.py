"""Smoothing factor graph over the 3D joints of every frame (GTSAM).

One ``Point3`` variable per joint and frame, ``X(f J + j)`` in metres, world
frame. The factors, with the sigmas of :class:`SmoothingOptions`:

======================  ==========================================  =====================
factor                  residual                                    sigma (units)
======================  ==========================================  =====================
reprojection            pi(K, T_cam_world_f, X_fj) - u_fj           ``sigma_px`` (px), Huber
bone length             ||X_fj - X_fp|| - L_j                       ``sigma_bone_m`` (m)
smoothness              X_{f+2,j} - 3 X_{f+1,j} + 3 X_fj - X_{f-1,j}  ``sigma_jerk_mps3`` dt^3 / s (m)
prior to limb result    X_fj - X^limbs_fj                           ``sigma_prior_m`` (m)
======================  ==========================================  =====================

The smoothness factor is the constant-acceleration model: the third
difference is the jerk times dt^3, zero-mean with ``sigma_jerk_mps3``
divided by the user's smoothing factor ``s`` (``s = 0``: no smoothness
factors). It penalises exactly what the jitter figure measures and, unlike a
constant-velocity model, does not pull real accelerations (foot strikes)
toward zero. The prior is 5 mm by default, not weak: see
``docs/smoothing.md`` for the benchmark that chose it.

Frames with no keypoint keep their bone-length, smoothness and prior
factors, so they are bridged; frames with no limb result either start from linear
interpolation and have no prior. The graph is solved by Levenberg-Marquardt,
and the marginal covariance of every variable gives ``sigma_m``: the standard
deviation in metres along the variable's least certain direction (the square
root of the largest eigenvalue of its 3x3 marginal covariance).

Keypoints are undistorted to ideal pinhole pixels first, so the reprojection
factor is GTSAM's ``TriangulationFactorCal3_S2`` (a known camera, one
``Point3``), implemented in C++ rather than a Python callback.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass

import numpy as np

from .camera import CameraTrack, undistort
from .skeleton import PARENTS
from .tracks import Keypoints2D, Motion


@dataclass(frozen=True, kw_only=True)
class SmoothingOptions:
    """Every noise sigma of the graph, with its unit, and the solver settings."""

    sigma_px: float = 2.0  # reprojection noise, pixels
    huber_k: float = 1.345  # Huber threshold, in multiples of sigma_px
    sigma_bone_m: float = 0.005  # bone-length constancy, metres
    sigma_jerk_mps3: float = 30.0  # joint jerk (third derivative) at smoothing 1, m/s^3
    smoothing: float = 1.0  # user factor: divides sigma_jerk_mps3; 0 = no smoothness factors
    # Prior to the limb result, metres (used where it has no sigma_m). Not weak: on the limb benchmark a
    # 10 cm prior raises the mean error by up to 6 mm (the limb errors are mirror flips that smoothing
    # cannot undo, and the jerk prior bends correct stretches); 5 mm keeps it within +1 mm while the
    # jitter is still halved (docs/smoothing.md).
    sigma_prior_m: float = 0.005
    min_score: float = 0.05  # keypoints with a lower score are ignored
    max_iterations: int = 100
    relative_error_tol: float = 1e-3  # stop when the graph error falls by less than this fraction
    marginals: bool = True

    def __post_init__(self) -> None:
        for name in ("sigma_px", "huber_k", "sigma_bone_m", "sigma_jerk_mps3", "sigma_prior_m"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name}={value} but expected a positive number")
        if not (np.isfinite(self.smoothing) and self.smoothing >= 0):
            raise ValueError(f"smoothing={self.smoothing} but expected a number >= 0 (0 = no smoothing)")


@dataclass(frozen=True)
class SmoothingResult:
    """Smoothed motion (with ``sigma_m`` when marginals were computed) and what the solver did."""

    motion: Motion
    diagnostics: dict


def variable_key(f: int, j: int, n_joints: int) -> int:
    """GTSAM key of joint ``j`` in frame ``f``: ``X(f * n_joints + j)``."""
    import gtsam

    return gtsam.symbol("x", f * n_joints + j)


def jitter(positions: np.ndarray, fps: float) -> float:
    """Mean norm of the third difference of (F, J, 3) positions times fps^3 (m/s^3), NaN-aware."""
    d3 = np.diff(np.asarray(positions, dtype=float), n=3, axis=0)
    return float(np.nanmean(np.linalg.norm(d3, axis=-1)) * fps**3)


def interpolate_gaps(positions: np.ndarray) -> np.ndarray:
    """(F, J, 3) with each joint's NaN frames filled by linear interpolation (held at the ends).

    Raises ValueError naming the joint index if a joint is never known.
    """
    X = np.array(positions, dtype=float)
    t = np.arange(X.shape[0])
    for j in range(X.shape[1]):
        known = np.all(np.isfinite(X[:, j]), axis=1)
        if not known.any():
            raise ValueError(f"joint {j} has no position in any frame")
        for c in range(3):
            X[:, j, c] = np.interp(t, t[known], X[known, j, c])
    return X


def _third_difference_factor(keys: list[int], sigma_m: float, zero):
    """GTSAM factor 0.5 ||X3 - 3 X2 + 3 X1 - X0||^2 / sigma_m^2 on four Point3 keys.

    The Python wrapper builds Jacobian and Hessian factors of at most three
    keys, so the 4-key quadratic is assembled from three (indefinite) Hessian
    pieces that together hold every block of its Hessian, summed into one
    HessianFactor by GTSAM, and wrapped as a nonlinear factor around a zero
    linearisation point (exact, since the residual is linear).
    """
    import gtsam

    v = np.array([-1.0, 3.0, -3.0, 1.0])
    G = np.outer(v, v) / sigma_m**2
    I3, Z3, z = np.eye(3), np.zeros((3, 3)), np.zeros(3)
    B = lambda a, b: G[a, b] * I3  # noqa: E731
    k0, k1, k2, k3 = keys
    pieces = gtsam.GaussianFactorGraph()
    pieces.add(gtsam.HessianFactor(k0, k1, k2, B(0, 0), B(0, 1), B(0, 2), z, B(1, 1), B(1, 2), z, B(2, 2), z, 0.0))
    pieces.add(gtsam.HessianFactor(k1, k2, k3, Z3, Z3, B(1, 3), z, Z3, B(2, 3), z, B(3, 3), z, 0.0))
    pieces.add(gtsam.HessianFactor(k0, k3, Z3, B(0, 3), z, Z3, z, 0.0))
    return gtsam.LinearContainerFactor(gtsam.HessianFactor(pieces), zero)


#: Frames per block of the marginal recursion: the widest factor (the third
#: difference) spans 4 frames, so blocks of 3 frames only touch their neighbours.
_FRAMES_PER_BLOCK = 3


def marginal_sigma_m(graph, values, n_frames: int, n_joints: int) -> np.ndarray:
    """(F, J) marginal standard deviation in metres of every ``X(f J + j)``.

    The square root of the largest eigenvalue of each 3x3 marginal
    covariance, from the graph linearised at ``values`` (robust weights
    included), the same quantity as ``gtsam.Marginals(graph,
    values).marginalCovariance(key)``. Hand-written because that call costs
    milliseconds per key (tens of seconds for 300 x 15 joints, measured):
    the information matrix ordered by frame is block tridiagonal in blocks of
    ``_FRAMES_PER_BLOCK`` frames, so a forward Schur pass and a backward
    (Rauch-Tung-Striebel) pass give every diagonal block of its inverse in
    O(F) dense steps.
    """
    import gtsam

    lin = graph.linearize(values)
    F, J = n_frames, n_joints
    n = _FRAMES_PER_BLOCK * J * 3
    nb = -(-F // _FRAMES_PER_BLOCK)
    D = np.zeros((nb, n, n))
    B = np.zeros((max(nb - 1, 0), n, n))  # B[s] = H[block s, block s + 1]
    base = gtsam.symbol("x", 0)
    for i in range(lin.size()):
        factor = lin.at(i)
        ks = [int(k - base) for k in factor.keys()]
        info = factor.information()
        for a, ka in enumerate(ks):
            sa, oa = divmod(3 * ka, n)
            for b, kb in enumerate(ks):
                sb, ob = divmod(3 * kb, n)
                block = info[3 * a:3 * a + 3, 3 * b:3 * b + 3]
                if sa == sb:
                    D[sa, oa:oa + 3, ob:ob + 3] += block
                elif sb == sa + 1:
                    B[sa, oa:oa + 3, ob:ob + 3] += block
    pad = nb * n - 3 * F * J  # variables past the last frame: independent, unit information
    if pad:
        D[-1, n - pad:, n - pad:] += np.eye(pad)
    G = np.zeros_like(D)  # G[s] = inverse of the Schur complement of block s given blocks < s
    G[0] = np.linalg.inv(D[0])
    for s in range(1, nb):
        G[s] = np.linalg.inv(D[s] - B[s - 1].T @ G[s - 1] @ B[s - 1])
    cov = G[-1]
    blocks = [cov]
    for s in range(nb - 2, -1, -1):
        GB = G[s] @ B[s]
        cov = G[s] + GB @ cov @ GB.T
        blocks.append(cov)
    blocks.reverse()
    diag = np.stack([[c[3 * v:3 * v + 3, 3 * v:3 * v + 3] for v in range(n // 3)] for c in blocks])
    diag = diag.reshape(nb * _FRAMES_PER_BLOCK, J, 3, 3)[:F]
    return np.sqrt(np.maximum(np.linalg.eigvalsh(diag)[..., -1], 0.0))


def _pinhole_keypoints(cameras: CameraTrack, kp: Keypoints2D) -> np.ndarray:
    """(F, J, 2) keypoints with lens distortion removed, in pixels of the same K."""
    if not np.any(cameras.intrinsics.dist):
        return kp.points_px
    K = np.asarray(cameras.K())
    Kinv = np.linalg.inv(K)
    xn = np.einsum("fij,fnj->fni", Kinv[:, :2, :2], kp.points_px) + Kinv[:, None, :2, 2]
    xn = undistort(xn, cameras.intrinsics.dist)
    return np.einsum("fij,fnj->fni", K[:, :2, :2], xn) + K[:, None, :2, 2]


def _number(x: float) -> float | None:
    """A float for JSON diagnostics: None instead of NaN."""
    return float(x) if np.isfinite(x) else None


def _reprojection_rms_px(cameras: CameraTrack, kp: Keypoints2D, X: np.ndarray, use: np.ndarray) -> float:
    uv = cameras.project(X)
    err = np.linalg.norm(uv - kp.points_px, axis=-1)[use]
    err = err[np.isfinite(err)]
    return float(np.sqrt(np.mean(err**2))) if len(err) else float("nan")


def smooth_motion(
    limbs: Motion,
    cameras: CameraTrack,
    keypoints: Keypoints2D,
    lengths_m: np.ndarray,
    options: SmoothingOptions = SmoothingOptions(),
) -> SmoothingResult:
    """Smooth the limb stage's motion with the factor graph of this module.

    Args:
        limbs: (F, J, 3) limb-stage motion in metres (NaN where unknown; its
            ``sigma_m``, when given, sets the prior's sigma per joint and frame).
        cameras: F camera poses (NaN frames have no reprojection factor).
        keypoints: (F, J, 2) pixels with the same joints in the same order as ``limbs``.
        lengths_m: (J,) bone length of each joint to its artraj15 parent; NaN
            (and the root) get no bone-length factor.
        options: sigmas and solver settings.

    Returns:
        The smoothed motion (``sigma_m`` (F, J) in metres when
        ``options.marginals``) and diagnostics (errors before and after,
        iterations, seconds, the options).
    """
    import gtsam

    t0 = time.perf_counter()
    if keypoints.joints != limbs.joints:
        raise ValueError(f"keypoint joints {keypoints.joints} differ from motion joints {limbs.joints}")
    F, J = limbs.n_frames, len(limbs.joints)
    if keypoints.n_frames != F or cameras.n_frames != F:
        raise ValueError(f"{F} motion frames, {keypoints.n_frames} keypoint frames, {cameras.n_frames} camera frames")
    lengths_m = np.asarray(lengths_m, dtype=float)
    if lengths_m.shape != (J,):
        raise ValueError(f"{lengths_m.shape=} but expected ({J},)")
    X0 = interpolate_gaps(limbs.positions_world)
    has_limb = np.all(np.isfinite(limbs.positions_world), axis=-1)
    key = lambda f, j: variable_key(f, j, J)  # noqa: E731

    graph = gtsam.NonlinearFactorGraph()
    values = gtsam.Values()
    for f in range(F):
        for j in range(J):
            values.insert(key(f, j), gtsam.Point3(*X0[f, j]))

    # Reprojection: known camera per frame, robust (Huber) pixel noise.
    uv = _pinhole_keypoints(cameras, keypoints)
    with np.errstate(invalid="ignore"):
        use = keypoints.seen & (np.nan_to_num(keypoints.scores, nan=1.0) >= options.min_score)
    use &= cameras.valid[:, None]
    pixel_noise = gtsam.noiseModel.Robust.Create(
        gtsam.noiseModel.mEstimator.Huber.Create(options.huber_k),
        gtsam.noiseModel.Isotropic.Sigma(2, options.sigma_px),
    )
    K = np.asarray(cameras.K())
    T_world_cam = np.linalg.inv(np.where(cameras.valid[:, None, None], cameras.T_cam_world, np.eye(4)))
    for f in np.flatnonzero(use.any(axis=1)):
        cal = gtsam.Cal3_S2(K[f, 0, 0], K[f, 1, 1], K[f, 0, 1], K[f, 0, 2], K[f, 1, 2])
        camera = gtsam.PinholeCameraCal3_S2(gtsam.Pose3(T_world_cam[f]), cal)
        for j in np.flatnonzero(use[f]):
            graph.add(gtsam.TriangulationFactorCal3_S2(camera, uv[f, j], pixel_noise, key(f, j)))

    # Bone-length constancy between each joint and its parent.
    bone_noise = gtsam.noiseModel.Isotropic.Sigma(1, options.sigma_bone_m)
    bones = [(j, limbs.joints.index(PARENTS[name])) for j, name in enumerate(limbs.joints)
             if PARENTS[name] in limbs.joints and np.isfinite(lengths_m[j])]
    for f in range(F):
        for j, p in bones:
            graph.add(gtsam.RangeFactor3(key(f, j), key(f, p), float(lengths_m[j]), bone_noise))

    # Constant acceleration: the third difference, linear in the variables, is
    # an exact quadratic factor (see _third_difference_factor).
    n_smooth = 0
    if options.smoothing > 0 and F >= 4:
        sigma_m = options.sigma_jerk_mps3 / limbs.fps**3 / options.smoothing
        zero = gtsam.Values()
        for f in range(F):
            for j in range(J):
                zero.insert(key(f, j), gtsam.Point3(0, 0, 0))
        for j in range(J):
            for f in range(F - 3):
                graph.add(_third_difference_factor([key(f + i, j) for i in range(4)], sigma_m, zero))
                n_smooth += 1

    # Weak prior to the limb result.
    sig = limbs.sigma_m if limbs.sigma_m is not None else np.full((F, J), np.nan)
    sig = np.where(np.isfinite(sig) & (sig > 0), sig, options.sigma_prior_m)
    for f, j in zip(*np.nonzero(has_limb)):
        noise = gtsam.noiseModel.Isotropic.Sigma(3, float(sig[f, j]))
        graph.add(gtsam.PriorFactorPoint3(key(f, j), gtsam.Point3(*limbs.positions_world[f, j]), noise))
    t_build = time.perf_counter() - t0

    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(options.max_iterations)
    params.setRelativeErrorTol(options.relative_error_tol)
    optimizer = gtsam.LevenbergMarquardtOptimizer(graph, values, params)
    initial_error = graph.error(values)
    result = optimizer.optimize()
    t_solve = time.perf_counter() - t0 - t_build

    X = np.array([[result.atPoint3(key(f, j)) for j in range(J)] for f in range(F)])
    sigma = None
    if options.marginals:
        sigma = marginal_sigma_m(graph, result, F, J)
    seconds = time.perf_counter() - t0
    diagnostics = {
        "factors": {"reprojection": int(use.sum()), "bone_length": len(bones) * F, "smoothness": n_smooth,
                    "prior": int(has_limb.sum())},
        "graph_error_initial": float(initial_error),
        "graph_error_final": float(graph.error(result)),
        "iterations": int(optimizer.iterations()),
        "reprojection_rms_px_before": _number(_reprojection_rms_px(cameras, keypoints, limbs.positions_world, use)),
        "reprojection_rms_px_after": _number(_reprojection_rms_px(cameras, keypoints, X, use)),
        "jitter_mps3_before": _number(jitter(limbs.positions_world, limbs.fps)),
        "jitter_mps3_after": _number(jitter(X, limbs.fps)),
        "bridged_frames": int((~use.any(axis=1)).sum()),
        "seconds": {"build": round(t_build, 3), "solve": round(t_solve, 3),
                    "marginals": round(seconds - t_build - t_solve, 3), "total": round(seconds, 3)},
        "options": asdict(options),
    }
    diag = dict(limbs.diagnostics)
    diag["smoothing"] = diagnostics
    motion = Motion(X, limbs.fps, limbs.joints, limbs.units, diag, sigma)
    return SmoothingResult(motion, diagnostics)
