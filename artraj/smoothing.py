"""Smoothing factor graph over the 3D joints of every frame (GTSAM).

One ``Point3`` variable per joint and frame, ``X(f J + j)`` in metres, world
frame. The factors, with the sigmas of :class:`SmoothingOptions`:

======================  ==========================================  =====================
factor                  residual                                    sigma (units)
======================  ==========================================  =====================
reprojection            pi(K, T_cam_world_f, X_fj) - u_fj           ``sigma_px`` (px), Huber
bone length             ||X_fj - X_fp|| - L_j                       ``sigma_bone_m`` (m)
smoothness              X_{f+2,j} - 3 X_{f+1,j} + 3 X_fj - X_{f-1,j}  ``sigma_jerk_mps3`` dt^3 / s (m), Huber
prior to limb result    X_fj - X^limbs_fj                           ``sigma_prior_m`` (m)
======================  ==========================================  =====================

The smoothness factor is the constant-acceleration model: the third
difference is the jerk times dt^3, zero-mean with ``sigma_jerk_mps3``
divided by the user's smoothing factor ``s`` (``s = 0``: no smoothness
factors). It penalises exactly what the jitter figure measures and, unlike a
constant-velocity model, does not pull real accelerations (foot strikes)
toward zero. It is robust: Huber's loss on the norm of each third difference
(threshold ``jerk_huber_k`` sigmas), by iteratively reweighted least squares
(an unweighted solve, then ``jerk_reweights`` re-solves with the weights from
the previous solution). Human jerk is concentrated in a few frames (foot
strikes, hand reversals); a quadratic penalty strong enough to smooth the rest
rounds those off, the robust one lets them through. The prior is 5 mm by
default, not weak: see ``docs/smoothing.md`` for the benchmark that chose
these settings.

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
    # Huber threshold on the norm of the 2-D pixel residual, in multiples of sigma_px: a Gaussian residual's
    # norm exceeds 4 sigma with probability exp(-8) = 0.03%, so only outliers (wrong detections) lose weight;
    # 1.345 (the 1-D textbook value) down-weights a third of good 2-D residuals and cost accuracy here.
    huber_k: float = 4.0
    sigma_bone_m: float = 0.005  # bone-length constancy, metres
    sigma_jerk_mps3: float = 12.5  # joint jerk (third derivative) at smoothing 1, m/s^3
    smoothing: float = 1.0  # user factor: divides sigma_jerk_mps3; 0 = no smoothness factors
    # Robust jerk: Huber on the norm of each third difference, threshold in multiples of the jerk sigma
    # (0 = plain least squares), solved by reweighting (``jerk_reweights`` re-solves after the first).
    jerk_huber_k: float = 1.0
    jerk_reweights: int = 3
    # Prior to the limb result, metres (used where it has no sigma_m). Not weak: on the limb benchmark a
    # 10 cm prior raises the mean error by up to 6 mm (the limb errors are mirror flips that smoothing
    # cannot undo, and the jerk prior bends correct stretches); with 5 mm the error improves a little while
    # the jitter is halved (docs/smoothing.md).
    sigma_prior_m: float = 0.005
    # ... or this multiple of the input's own frame-to-frame noise (frame_noise_m) where that is larger: the
    # root stage's torso on real video jitters by centimetres in depth, and a 5 mm prior would keep it.
    prior_noise_factor: float = 2.0
    min_score: float = 0.05  # keypoints with a lower score are ignored
    max_iterations: int = 100
    # stop when the graph error falls by less than this fraction; 1e-3 stopped 2 of 3 rounds early on the
    # rendered tripod sample (limb input at 178 px RMS: reprojection 28 px after, against 4.6 px at 1e-4)
    relative_error_tol: float = 1e-4
    marginals: bool = True

    def __post_init__(self) -> None:
        if not (np.isfinite(self.prior_noise_factor) and self.prior_noise_factor >= 0):
            raise ValueError(f"prior_noise_factor={self.prior_noise_factor} but expected a number >= 0 (0 = off)")
        for name in ("sigma_px", "huber_k", "sigma_bone_m", "sigma_jerk_mps3", "sigma_prior_m"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name}={value} but expected a positive number")
        if not (np.isfinite(self.jerk_huber_k) and self.jerk_huber_k >= 0):
            raise ValueError(f"jerk_huber_k={self.jerk_huber_k} but expected a number >= 0 (0 = least squares)")
        if not (isinstance(self.jerk_reweights, int) and self.jerk_reweights >= 0):
            raise ValueError(f"jerk_reweights={self.jerk_reweights} but expected an integer >= 0")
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


#: Median norm of a 3-D standard normal vector (chi with 3 degrees of freedom).
_CHI3_MEDIAN = 1.5382


def frame_noise_m(positions: np.ndarray) -> float:
    """Robust estimate (metres, per coordinate) of the frame-to-frame white noise in (F, J, 3) positions.

    The third difference of white noise of standard deviation s per coordinate
    has s sqrt(20) per coordinate, so its 3-D norm has median 1.538 sqrt(20) s;
    a smooth motion contributes little at video rates (a walk's median jerk is
    about 50 m/s^3: 0.3 mm at 30 fps). The median over all joints and frames,
    so a few sharp moves do not count. NaN with fewer than 4 frames.
    """
    d3 = np.diff(np.asarray(positions, dtype=float), n=3, axis=0)
    n = np.linalg.norm(d3, axis=-1)
    n = n[np.isfinite(n)]
    return float(np.median(n) / (_CHI3_MEDIAN * np.sqrt(20.0))) if len(n) else float("nan")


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


#: The third difference's coefficients and the 3x3 blocks of its unit-weight Hessian, v v^T (x) I3.
_D3 = np.array([-1.0, 3.0, -3.0, 1.0])
_D3_BLOCKS = [[_D3[a] * _D3[b] * np.eye(3) for b in range(4)] for a in range(4)]


def _third_difference_factor(keys: list[int], information: float, zero):
    """GTSAM factor 0.5 * information * ||X3 - 3 X2 + 3 X1 - X0||^2 on four Point3 keys.

    ``information`` is 1 / sigma^2 (sigma in metres) times any robust weight.
    The Python wrapper builds Jacobian and Hessian factors of at most three
    keys, so the 4-key quadratic is assembled from three (indefinite) Hessian
    pieces that together hold every block of its Hessian, summed into one
    HessianFactor by GTSAM, and wrapped as a nonlinear factor around a zero
    linearisation point (exact, since the residual is linear).
    """
    import gtsam

    M, s = _D3_BLOCKS, information
    Z3, z = np.zeros((3, 3)), np.zeros(3)
    k0, k1, k2, k3 = keys
    pieces = gtsam.GaussianFactorGraph()
    pieces.add(gtsam.HessianFactor(k0, k1, k2, M[0][0] * s, M[0][1] * s, M[0][2] * s, z, M[1][1] * s, M[1][2] * s, z,
                                   M[2][2] * s, z, 0.0))
    pieces.add(gtsam.HessianFactor(k1, k2, k3, Z3, Z3, M[1][3] * s, z, Z3, M[2][3] * s, z, M[3][3] * s, z, 0.0))
    pieces.add(gtsam.HessianFactor(k0, k3, Z3, M[0][3] * s, z, Z3, z, 0.0))
    return gtsam.LinearContainerFactor(gtsam.HessianFactor(pieces), zero)


def huber_weights(d3: np.ndarray, sigma_m: float, k: float) -> np.ndarray:
    """IRLS weights of Huber's loss on the norm of each (..., 3) residual: min(1, k sigma / |r|).

    Reweighting is done here rather than with ``gtsam.noiseModel.Robust``
    because the jerk factor is a linear container (no noise model to wrap),
    and a ``CustomFactor`` would call back into Python for each of the F x J
    factors at every linearisation (measured slower).
    """
    n = np.linalg.norm(d3, axis=-1)
    return np.minimum(1.0, k * sigma_m / np.maximum(n, 1e-300))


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

    # Prior to the limb result: its sigma_m where given, else sigma_prior_m or, when the
    # input is noisier than that, a multiple of its measured frame-to-frame noise.
    noise_m = frame_noise_m(limbs.positions_world)
    prior_m = max(options.sigma_prior_m, options.prior_noise_factor * noise_m) if np.isfinite(noise_m) \
        else options.sigma_prior_m
    sig = limbs.sigma_m if limbs.sigma_m is not None else np.full((F, J), np.nan)
    sig = np.where(np.isfinite(sig) & (sig > 0), sig, prior_m)
    for f, j in zip(*np.nonzero(has_limb)):
        noise = gtsam.noiseModel.Isotropic.Sigma(3, float(sig[f, j]))
        graph.add(gtsam.PriorFactorPoint3(key(f, j), gtsam.Point3(*limbs.positions_world[f, j]), noise))

    # Constant acceleration: the third difference, linear in the variables, is an
    # exact quadratic factor (see _third_difference_factor), made robust (Huber on
    # its norm) by iteratively reweighted least squares: solved unweighted first,
    # then reweighted from the solution and re-solved ``jerk_reweights`` times.
    smooth = options.smoothing > 0 and F >= 4
    jerk_sigma = options.sigma_jerk_mps3 / limbs.fps**3 / options.smoothing if smooth else np.inf
    robust = smooth and options.jerk_huber_k > 0
    base = graph
    zero = gtsam.Values()
    if smooth:
        for f in range(F):
            for j in range(J):
                zero.insert(key(f, j), gtsam.Point3(0, 0, 0))

    def with_jerk(X: np.ndarray | None):
        """The base graph plus the jerk factors, Huber-weighted at the positions X (None: unweighted)."""
        g = gtsam.NonlinearFactorGraph(base)
        if not smooth:
            return g
        w = np.ones((F - 3, J)) if X is None else \
            huber_weights(np.diff(X, n=3, axis=0), jerk_sigma, options.jerk_huber_k)
        for j in range(J):
            for f in range(F - 3):
                info = w[f, j] / jerk_sigma**2
                g.add(_third_difference_factor([key(f + i, j) for i in range(4)], info, zero))
        return g

    def positions(vals) -> np.ndarray:
        """(F, J, 3) from the values (keys x(f J + j) in order, so frame-major)."""
        return gtsam.utilities.extractPoint3(vals).reshape(F, J, 3)

    graph = with_jerk(None)
    n_smooth = J * (F - 3) if smooth else 0
    t_build = time.perf_counter() - t0

    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(options.max_iterations)
    params.setRelativeErrorTol(options.relative_error_tol)
    initial_error = graph.error(values)
    result, iterations = values, 0
    for r in range(1 + (options.jerk_reweights if robust else 0)):
        if r:
            graph = with_jerk(positions(result))
        optimizer = gtsam.LevenbergMarquardtOptimizer(graph, result, params)
        result = optimizer.optimize()
        iterations += int(optimizer.iterations())
    t_solve = time.perf_counter() - t0 - t_build

    X = positions(result)
    sigma = None
    if options.marginals:
        sigma = marginal_sigma_m(graph, result, F, J)
    seconds = time.perf_counter() - t0
    diagnostics = {
        "factors": {"reprojection": int(use.sum()), "bone_length": len(bones) * F, "smoothness": n_smooth,
                    "prior": int(has_limb.sum())},
        "graph_error_initial": float(initial_error),
        "graph_error_final": float(graph.error(result)),
        "iterations": iterations,
        "reprojection_rms_px_before": _number(_reprojection_rms_px(cameras, keypoints, limbs.positions_world, use)),
        "reprojection_rms_px_after": _number(_reprojection_rms_px(cameras, keypoints, X, use)),
        "jitter_mps3_before": _number(jitter(limbs.positions_world, limbs.fps)),
        "jitter_mps3_after": _number(jitter(X, limbs.fps)),
        "bridged_frames": int((~use.any(axis=1)).sum()),
        "input_noise_m": _number(noise_m),
        "prior_sigma_m": float(prior_m),
        "seconds": {"build": round(t_build, 3), "solve": round(t_solve, 3),
                    "marginals": round(seconds - t_build - t_solve, 3), "total": round(seconds, 3)},
        "options": asdict(options),
    }
    diag = dict(limbs.diagnostics)
    diag["smoothing"] = diagnostics
    motion = Motion(X, limbs.fps, limbs.joints, limbs.units, diag, sigma)
    return SmoothingResult(motion, diagnostics)
