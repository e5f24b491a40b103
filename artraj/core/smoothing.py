"""Smoothing factor graph over the 3D joints of every frame (GTSAM).

By default (``SmoothingOptions.rigid``) the graph is over a rigid skeleton
(:mod:`artraj.core.rig`): the root's pose, a ``Rot3`` per joint with children and
one length per bone, the left and right bones of a pair sharing one
(``symmetric_lengths``; a shared vector, ``L(0)``), with the joint points
below kept as auxiliary variables tied to the forward kinematics
(:class:`_Kinematics`), solved by Gauss-Newton steps each followed by a
retraction onto the skeleton (:func:`_solve_on_skeleton`); see
``docs/smoothing.md``. With ``rigid=False``, the free-point graph described here:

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

import logging
import time
from contextlib import contextmanager, nullcontext
from dataclasses import asdict, dataclass

import numpy as np

from .camera import CameraTrack
from .rig import HINGES, ROTATED, Rig, fit_rotations, parent_indices, rest_offsets, rig_positions
from .skeleton import JOINTS, MIRROR, PARENTS
from .tracks import Keypoints2D, Motion, json_number

log = logging.getLogger(__name__)


#: The jerk sigma's defaults (m/s^3). Free points: chosen on the limb benchmark's scenes; the rigid skeleton:
#: the largest that brings its mean jitter ratio on the held-out scenes down to the free points' (docs/smoothing.md).
FREE_JERK_MPS3 = 12.5
RIGID_JERK_MPS3 = 10.5


@dataclass(frozen=True, kw_only=True)
class SmoothingOptions:
    """Every noise sigma of the graph, with its unit, and the solver settings."""

    sigma_px: float = 2.0  # reprojection noise, pixels
    # Huber threshold on the norm of the 2-D pixel residual, in multiples of sigma_px: a Gaussian residual's
    # norm exceeds 4 sigma with probability exp(-8) = 0.03%, so only outliers (wrong detections) lose weight;
    # 1.345 (the 1-D textbook value) down-weights a third of good 2-D residuals and cost accuracy here.
    huber_k: float = 4.0
    sigma_bone_m: float = 0.005  # bone-length constancy, metres
    # joint jerk (third derivative) at smoothing 1, m/s^3; None: the graph's default, RIGID_JERK_MPS3 on the
    # rigid skeleton (whose chains come out jerkier at the same sigma), FREE_JERK_MPS3 on free points
    sigma_jerk_mps3: float | None = None
    smoothing: float = 1.0  # user factor: divides sigma_jerk_mps3; 0 = no smoothness factors
    # Robust jerk: Huber on the norm of each third difference, threshold in multiples of the jerk sigma
    # (0 = plain least squares), solved by reweighting (``jerk_reweights`` re-solves after the first).
    jerk_huber_k: float = 1.0
    jerk_reweights: int = 3
    # Prior to the limb result, metres (used where it has no sigma_m). Not weak: the limb errors are mirror
    # flips that smoothing cannot undo, and with a loose prior the jerk term bends correct stretches
    # (docs/smoothing.md, docs/tuning-log.md).
    sigma_prior_m: float = 0.005
    # ... or this multiple of the input's own frame-to-frame noise (frame_noise_m) where that is larger: the
    # root stage's torso on real video jitters by centimetres in depth, and a 5 mm prior would keep it.
    prior_noise_factor: float = 2.0
    min_score: float = 0.05  # keypoints with a lower score are ignored
    max_iterations: int = 100
    # stop when the graph error falls by less than this fraction (a looser one stopped rounds early on a
    # bad limb input: docs/tuning-log.md)
    relative_error_tol: float = 1e-4
    marginals: bool = True
    # Rigid skeleton (the default): the graph is over the root's pose and the joint rotations with one
    # length per bone or bone pair (see the module docstring); False: free 3-D points with soft bone lengths.
    rigid: bool = True
    sigma_link_m: float = 5e-5  # tie of the auxiliary joint points to the forward kinematics, metres
    sigma_hinge_rad: float = 0.05  # knee and elbow: off-hinge part of their rotation, radians
    sigma_length_m: float = 0.01  # prior of each bone length to its estimate from the input, metres
    # rigid: one length for each left-right pair of bones (hips, shoulders, upper arms, forearms, thighs,
    # shanks), as in a body, 8 unknowns; False: 14, one per bone (a side seen worse then drifts from the other
    # by centimetres, docs/smoothing.md)
    symmetric_lengths: bool = True
    # rigid: the torso's rest offsets (hips, spine, shoulders, head in their parent's body axes) estimated as
    # vectors, a pair's right one the left's mirror, instead of lengths along the input's median directions;
    # off: on the held-out scenes 15 of 16 errors fall (up to 1.1 mm) but one rises by 0.14 mm
    # (docs/smoothing.md)
    torso_shape: bool = False
    sigma_rotation_rad: float = 1.0  # weak prior of each rotation to its start (fixes a straight limb's twist)
    # rigid: Gauss-Newton steps after each reweighting of the jerk, at most (one gives the same result as
    # converging each re-solve, in fewer steps)
    reweight_steps: int = 1

    def __post_init__(self) -> None:
        if self.sigma_jerk_mps3 is None:
            object.__setattr__(self, "sigma_jerk_mps3", RIGID_JERK_MPS3 if self.rigid else FREE_JERK_MPS3)
        if not (np.isfinite(self.prior_noise_factor) and self.prior_noise_factor >= 0):
            raise ValueError(f"prior_noise_factor={self.prior_noise_factor} but expected a number >= 0 (0 = off)")
        for name in ("sigma_px", "huber_k", "sigma_bone_m", "sigma_jerk_mps3", "sigma_prior_m", "sigma_link_m",
                     "sigma_hinge_rad", "sigma_length_m", "sigma_rotation_rad"):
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
    """Smoothed motion (with ``sigma_m`` when marginals were computed), its rig (rigid mode) and what the
    solver did."""

    motion: Motion
    diagnostics: dict
    rig: Rig | None = None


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


def _third_difference_unit(keys: list[int]):
    """Unit-weight GTSAM ``JacobianFactor`` with residual X3 - 3 X2 + 3 X1 - X0 on four Point3 keys.

    The Python wrapper builds Jacobian and Hessian factors of at most three
    keys, so the 4-key quadratic is assembled from three (indefinite) Hessian
    pieces that together hold every block of its Hessian, summed into one
    HessianFactor by GTSAM and converted to a Jacobian (exactly: the rank-3
    Cholesky factor of that Hessian is the third difference's own matrix).
    Built once per window and joint; :func:`_third_difference_factor` weights
    it, instead of assembling the pieces again at every reweighting.
    """
    import gtsam

    M = _D3_BLOCKS
    Z3, z = np.zeros((3, 3)), np.zeros(3)
    k0, k1, k2, k3 = keys
    pieces = gtsam.GaussianFactorGraph()
    pieces.add(gtsam.HessianFactor(k0, k1, k2, M[0][0], M[0][1], M[0][2], z, M[1][1], M[1][2], z, M[2][2], z, 0.0))
    pieces.add(gtsam.HessianFactor(k1, k2, k3, Z3, Z3, M[1][3], z, Z3, M[2][3], z, M[3][3], z, 0.0))
    pieces.add(gtsam.HessianFactor(k0, k3, Z3, M[0][3], z, Z3, z, 0.0))
    return gtsam.JacobianFactor(gtsam.HessianFactor(pieces))


def _third_difference_factor(unit, information: float, zero):
    """GTSAM factor 0.5 * information * ||X3 - 3 X2 + 3 X1 - X0||^2 from its unit-weight Jacobian.

    ``information`` is 1 / sigma^2 (sigma in metres) times any robust weight,
    given as the noise model of a copy of ``unit``. The factor is a
    HessianFactor (eliminated by Cholesky with the others) wrapped as a
    nonlinear factor around a zero linearisation point (exact, since the
    residual is linear).
    """
    import gtsam

    weighted = gtsam.JacobianFactor(unit)
    weighted.setModel(False, np.full(3, 1.0 / np.sqrt(information)))
    return gtsam.LinearContainerFactor(gtsam.HessianFactor(weighted), zero)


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


def marginal_sigma_m(graph, values, n_frames: int, n_joints: int, slots: dict | None = None,
                     slots_per_frame: int | None = None, other_dims: dict | None = None) -> np.ndarray:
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

    ``slots`` (rigid graph): key -> (frame, slot) for every 3-dof per-frame
    variable, the joint points first (slot j for ``X(f J + j)``), then the
    rotations, ``slots_per_frame`` of them; a key not in it (the bone
    lengths, of dimension ``other_dims[key]``) is held fixed, so the figure
    is conditional on it. None: the free-point graph, ``X(f J + j)`` only.
    """
    return _marginals(graph, values, n_frames, n_joints, slots, slots_per_frame, other_dims)[0]


def _marginals(graph, values, n_frames: int, n_joints: int, slots: dict | None = None,
               slots_per_frame: int | None = None, other_dims: dict | None = None):
    """:func:`marginal_sigma_m` and the joint marginal covariance of the keys not in ``slots`` (in key
    order; None if there are none): with those keys eliminated last, the same forward pass gives their
    Schur complement, whose inverse is their marginal covariance (what ``gtsam.Marginals`` gives)."""
    import gtsam

    lin = graph.linearize(values)
    F, J = n_frames, n_joints
    S = J if slots_per_frame is None else slots_per_frame
    if slots is None:
        base = gtsam.symbol("x", 0)
        slots = {base + f * J + j: (f, j) for f in range(F) for j in range(J)}
    other_dims = other_dims or {}
    n = _FRAMES_PER_BLOCK * S * 3
    nb = -(-F // _FRAMES_PER_BLOCK)
    B = np.zeros((max(nb - 1, 0), n, n))  # B[s] = H[block s, block s + 1]
    # The information matrix A^T A from GTSAM's whitened sparse Jacobian A (its columns in key order; the
    # lengths' columns dropped, so they are held fixed), each entry placed by (block, offset) and summed
    # with one bincount each for the diagonal and the super-diagonal blocks.
    import scipy.sparse

    rows, cols, vals = lin.sparseJacobian_()  # 1-based (i, j, value) triplets; the last column is b
    keys = sorted(lin.keys())
    dims = np.array([3 if k in slots else other_dims[k] for k in keys])
    n_cols = int(dims.sum())
    glob = np.full(n_cols, -1)  # column -> index in the frame-major order of the slots, -1: another key
    for k, c in zip(keys, np.cumsum(dims) - dims):
        if k in slots:
            f, slot = slots[k]
            glob[c:c + 3] = 3 * (f * S + slot) + np.arange(3)
    keep = cols <= n_cols
    A = scipy.sparse.csc_matrix((vals[keep], (rows[keep].astype(int) - 1, cols[keep].astype(int) - 1)),
                                shape=(int(rows.max()), n_cols))
    kept, others = np.flatnonzero(glob >= 0), np.flatnonzero(glob < 0)
    m = len(others)
    # the other keys' information (M) and their coupling to each block (C[s], n x m)
    M = (A[:, others].T @ A[:, others]).toarray()
    Hxo = (A[:, kept].T @ A[:, others]).tocoo()
    go = glob[kept][Hxo.row]
    C = np.bincount((go // n * n + go % n) * m + Hxo.col, Hxo.data, minlength=nb * n * m).reshape(nb, n, m)
    H = (A[:, kept].T @ A[:, kept]).tocoo()
    gi, gj = glob[kept][H.row], glob[kept][H.col]
    bi, bj = gi // n, gj // n
    flat = (bi * n + gi % n) * n + gj % n
    same, nxt = bi == bj, bj == bi + 1
    D = np.bincount(flat[same], H.data[same], minlength=nb * n * n).reshape(nb, n, n)
    if nb > 1:
        B = np.bincount(flat[nxt], H.data[nxt], minlength=(nb - 1) * n * n)
        B = B[:(nb - 1) * n * n].reshape(nb - 1, n, n)
    pad = nb * n - 3 * F * S  # variables past the last frame: independent, unit information
    if pad:
        D[-1, n - pad:, n - pad:] += np.eye(pad)
    if S > J:
        # The rotations only meet their own frame's points: Schur them out of each diagonal block (the
        # points' marginal information), so the recursion runs on blocks of points alone.
        slot = (np.arange(n) // 3) % S
        xs, rs = np.flatnonzero(slot < J), np.flatnonzero(slot >= J)
        Dxr, Cr = D[:, xs][:, :, rs], C[:, rs]
        W = np.linalg.solve(D[:, rs][:, :, rs], np.concatenate([np.swapaxes(Dxr, 1, 2), Cr], axis=2))
        D = D[:, xs][:, :, xs] - Dxr @ W[:, :, :len(xs)]
        M = M - np.einsum("sia,sib->ab", Cr, W[:, :, len(xs):])
        C = C[:, xs] - Dxr @ W[:, :, len(xs):]
        B = B[:, xs][:, :, xs]
        n, S = len(xs), J
    G = np.zeros_like(D)  # G[s] = inverse of the Schur complement of block s given blocks < s
    G[0] = np.linalg.inv(D[0])
    T = C[0]  # coupling of block s to the other keys, given blocks < s
    for s in range(1, nb):
        GT, BG = G[s - 1] @ T, B[s - 1].T @ G[s - 1]
        M = M - T.T @ GT
        T = C[s] - BG @ T
        G[s] = np.linalg.inv(D[s] - BG @ B[s - 1])
    M = M - T.T @ G[-1] @ T
    cov = G[-1]
    blocks = [cov]
    for s in range(nb - 2, -1, -1):
        GB = G[s] @ B[s]
        cov = G[s] + GB @ cov @ GB.T
        blocks.append(cov)
    blocks.reverse()
    diag = np.stack([[c[3 * v:3 * v + 3, 3 * v:3 * v + 3] for v in range(n // 3)] for c in blocks])
    diag = diag.reshape(nb * _FRAMES_PER_BLOCK, S, 3, 3)[:F, :J]
    return np.sqrt(np.maximum(np.linalg.eigvalsh(diag)[..., -1], 0.0)), (np.linalg.inv(M) if m else None)


def _skew(v: np.ndarray) -> np.ndarray:
    """(..., 3, 3) cross-product matrices [v]x of (..., 3) vectors."""
    K = np.zeros(v.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    return K - np.swapaxes(K, -1, -2)


class _Kinematics:
    """The per-frame kinematic factor of the rigid graph (a GTSAM ``CustomFactor``).

    Keys: the frame's 15 joint points ``X``, the rotations ``R_world_j`` of
    the joints in :data:`artraj.core.rig.ROTATED` (GTSAM ``Rot3``, retracted as
    ``R Exp(w)``), and the one vector ``L`` (metres) of shape unknowns shared
    by all frames, bone j's rest offset being ``M_j L`` (:func:`offset_map`:
    its length along a fixed rest direction, or a torso vector). Residual,
    whitened by ``sigma_link_m`` and ``sigma_hinge_rad``:

    - per bone j with parent p: ``X_j - X_p - R_p M_j L`` (3 rows each): the
      points are the forward kinematics;
    - per knee and elbow with rest hinge axis h: ``R_lower h - R_upper h``
      (3 rows): zero when the lower joint turns about the hinge only.

    One factor per frame (not per bone) so that GTSAM calls back into
    Python F times per linearisation, not 18 F. The residuals and Jacobians
    are computed for all frames at once (:meth:`residuals`): the solver
    evaluates the kinematic error from them without GTSAM
    (:meth:`error`), and linearises inside :meth:`linearizing_at`, where each
    frame's callback only hands over its precomputed rows.
    """

    def __init__(self, offsets_m: np.ndarray, sigma_link_m: float, sigma_hinge_rad: float,
                 tie: np.ndarray | None = None, torso_vectors: bool = False) -> None:
        par = parent_indices()
        # (14, g): the tied groups of bones (identity: one per bone); the rest offsets from the unknowns
        self.tie = np.eye(len(JOINTS) - 1) if tie is None else np.asarray(tie, dtype=float)
        self.M, self.l0, self.columns = offset_map(offsets_m, self.tie, torso_vectors)
        self.bones = np.arange(1, len(JOINTS))
        self.parent = par[1:]
        self.slot = np.array([ROTATED.index(JOINTS[p]) for p in self.parent])  # rotation of each bone's parent
        self.hinge_up = np.array([ROTATED.index(u) for u, _, _ in HINGES])
        self.hinge_lo = np.array([ROTATED.index(lo) for _, lo, _ in HINGES])
        self.hinge_axis = np.array([h for _, _, h in HINGES], dtype=float)
        nb, nh = len(self.bones), len(HINGES)
        self.n_rows = 3 * nb + 3 * nh
        self.sigmas = np.r_[np.full(3 * nb, sigma_link_m), np.full(3 * nh, sigma_hinge_rad)]
        self.HX = []  # constant Jacobians of the residual in each joint point
        for j in range(len(JOINTS)):
            H = np.zeros((self.n_rows, 3))
            for b, (c, p) in enumerate(zip(self.bones, self.parent)):
                if c == j:
                    H[3 * b:3 * b + 3] += np.eye(3)
                if p == j:
                    H[3 * b:3 * b + 3] -= np.eye(3)
            self.HX.append(H)
        self._HX = None  # HX as a GTSAM vector, made on first use
        self._at = None  # (residuals, Jacobians) of every frame while linearizing_at is active

    def noise(self):
        import gtsam

        return gtsam.noiseModel.Diagonal.Sigmas(self.sigmas)

    def residuals(self, X: np.ndarray, R: np.ndarray, L: np.ndarray, want_jacobians: bool):
        """Residuals (F, n_rows) and, if asked, the Jacobians in R (F, 10, n_rows, 3) and L (F, n_rows, 14),
        from the points (F, 15, 3), the rotations (F, 10, 3, 3) and the shape unknowns (n,), the rest
        offsets being ``M @ L`` (the Jacobian in L is (F, n_rows, n)); the Jacobians in the points
        are the constant ``HX``."""
        F, nb = len(X), len(self.bones)
        o = self.M @ L  # (14, 3) offsets in the parent's frame
        Rp = R[:, self.slot]  # (F, 14, 3, 3)
        Ro = np.einsum("fbij,bj->fbi", Rp, o)
        Rl, Ru = R[:, self.hinge_lo], R[:, self.hinge_up]
        e = np.concatenate([(X[:, self.bones] - X[:, self.parent] - Ro).reshape(F, -1),
                            (np.einsum("fhij,hj->fhi", Rl, self.hinge_axis)
                             - np.einsum("fhij,hj->fhi", Ru, self.hinge_axis)).reshape(F, -1)], axis=1)
        if not want_jacobians:
            return e, None, None
        HR = np.zeros((F, len(ROTATED), self.n_rows, 3))
        # d(R Exp(w) o)/dw = -R [o]x, and the residual has -R o
        blocks = Rp @ _skew(o)
        for b in range(nb):
            HR[:, self.slot[b], 3 * b:3 * b + 3] += blocks[:, b]
        hx = _skew(self.hinge_axis)
        for i in range(len(HINGES)):
            rows = slice(3 * nb + 3 * i, 3 * nb + 3 * i + 3)
            HR[:, self.hinge_lo[i], rows] -= Rl[:, i] @ hx[i]
            HR[:, self.hinge_up[i], rows] += Ru[:, i] @ hx[i]
        HL = np.zeros((F, self.n_rows, self.M.shape[2]))
        HL[:, :3 * nb] = -np.einsum("fbij,bjn->fbin", Rp, self.M).reshape(F, 3 * nb, -1)
        return e, HR, HL

    def error(self, X: np.ndarray, R: np.ndarray, L: np.ndarray) -> float:
        """The kinematic factors' total error (what GTSAM's graph error adds for them) at these arrays."""
        e, _, _ = self.residuals(X, R, L, False)
        return 0.5 * float(np.sum((e / self.sigmas) ** 2))

    @contextmanager
    def linearizing_at(self, X: np.ndarray, R: np.ndarray, L: np.ndarray):
        """Within it, the factors hand GTSAM the rows computed here at once for all frames: linearise only
        at the Values these arrays were read from. Each frame's Jacobians are handed over as one GTSAM
        vector (a slice assignment in the callback, not an array conversion per Jacobian)."""
        import gtsam

        e, HR, HL = self.residuals(X, R, L, True)
        if self._HX is None:
            self._HX = gtsam.JacobianVector(self.HX)
        jacobians = []
        for f in range(len(X)):
            H = gtsam.JacobianVector(self._HX)
            H.extend(list(HR[f]) + [HL[f]])
            jacobians.append(H)
        self._at = e, jacobians
        try:
            yield
        finally:
            self._at = None

    def factor(self, f: int, keys_x: list[int], keys_r: list[int], key_l: int, noise):
        import gtsam

        kx, kr = list(keys_x), list(keys_r)

        def error(this, values, H):
            if self._at is not None:
                if H is not None:
                    H[:] = self._at[1][f]
                return self._at[0][f]
            X = np.array([values.atPoint3(k) for k in kx])
            R = np.array([values.atRot3(k).matrix() for k in kr])
            e, HR, HL = (None if a is None else a[0]
                         for a in self.residuals(X[None], R[None], values.atVector(key_l), H is not None))
            if H is not None:
                for i, h in enumerate(self.HX + list(HR) + [HL]):
                    H[i] = h
            return e

        return gtsam.CustomFactor(noise, kx + kr + [key_l], error)


def _pinhole_keypoints(cameras: CameraTrack, kp: Keypoints2D) -> np.ndarray:
    """(F, J, 2) keypoints with lens distortion removed, in pixels of the same K."""
    if not np.any(cameras.intrinsics.dist):
        return kp.points_px
    K = np.asarray(cameras.K())
    xn = cameras.normalized(kp.points_px)
    return np.einsum("fij,fnj->fni", K[:, :2, :2], xn) + K[:, None, :2, 2]


def _reprojection_rms_px(cameras: CameraTrack, kp: Keypoints2D, X: np.ndarray, use: np.ndarray) -> float:
    uv = cameras.project(X)
    err = np.linalg.norm(uv - kp.points_px, axis=-1)[use]
    err = err[np.isfinite(err)]
    return float(np.sqrt(np.mean(err**2))) if len(err) else float("nan")


#: a rigid graph's bone length that ends outside this range of its start (the input's estimate) is one the
#: images cannot support (a torso seen edge-on lets a width shrink to nothing): it is held at its start
#: and the graph solved again. No adult's bone is half or twice the length its height gives.
LENGTH_RANGE = (0.5, 2.0)


def smooth_motion(
    limbs: Motion,
    cameras: CameraTrack,
    keypoints: Keypoints2D,
    lengths_m: np.ndarray,
    options: SmoothingOptions = SmoothingOptions(),
) -> SmoothingResult:
    """Smooth the limb stage's motion with the factor graph of this module.

    On the rigid skeleton, a length unknown that ends outside :data:`LENGTH_RANGE` of its start is held
    there and the graph solved once more; ``diagnostics["lengths_held"]`` names those bones.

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
    result = _smooth(limbs, cameras, keypoints, lengths_m, options, None)
    if not options.rigid:
        return result
    tie = length_tie(options.symmetric_lengths)
    start = _group_means(np.linalg.norm(rest_offsets(limbs.positions_world, np.asarray(lengths_m, dtype=float))[1:],
                                        axis=1), tie)  # as _rigid_start makes them
    end = _group_means(np.array([result.diagnostics["bone_lengths_m"][n] for n in JOINTS[1:]]), tie)
    hold = (end < LENGTH_RANGE[0] * start) | (end > LENGTH_RANGE[1] * start)
    if not hold.any():
        result.diagnostics["lengths_held"] = []
        return result
    held = [n for n, g in zip(JOINTS[1:], tie.argmax(axis=1)) if hold[g]]
    log.warning("smooth: %s left %.1f-%.1f times the input's length; held there and solved again",
                ", ".join(held), *LENGTH_RANGE)
    result = _smooth(limbs, cameras, keypoints, lengths_m, options, hold)
    result.diagnostics["lengths_held"] = held
    return result


def _group_means(bone_lengths: np.ndarray, tie: np.ndarray) -> np.ndarray:
    """(n,) the mean of each tied group's bone lengths (14,) (``tie``: :func:`length_tie`)."""
    return tie.T @ bone_lengths / tie.sum(axis=0)


def _smooth(limbs: Motion, cameras: CameraTrack, keypoints: Keypoints2D, lengths_m: np.ndarray,
            options: SmoothingOptions, hold: np.ndarray | None) -> SmoothingResult:
    """:func:`smooth_motion`'s graph and solve; ``hold``: (n,) length unknowns held at their start."""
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
    kin_graph = gtsam.NonlinearFactorGraph()  # rigid: the kinematic factors, kept apart for the solver
    values = gtsam.Values()
    # Prior to the limb result: its sigma_m where given, else sigma_prior_m or, when the
    # input is noisier than that, a multiple of its measured frame-to-frame noise.
    noise_m = frame_noise_m(limbs.positions_world)
    prior_m = max(options.sigma_prior_m, options.prior_noise_factor * noise_m) if np.isfinite(noise_m) \
        else options.sigma_prior_m
    sig = limbs.sigma_m if limbs.sigma_m is not None else np.full((F, J), np.nan)
    sig = np.where(np.isfinite(sig) & (sig > 0), sig, prior_m)
    smooth = options.smoothing > 0 and F >= 4
    jerk_sigma = options.sigma_jerk_mps3 / limbs.fps**3 / options.smoothing if smooth else np.inf
    if options.rigid:
        if limbs.joints != JOINTS:
            raise ValueError(f"the rigid graph needs the artraj15 joints {JOINTS} in that order, got {limbs.joints} "
                             "(rigid=False smooths any joint set)")
        tie = length_tie(options.symmetric_lengths)
        # The start: the rotations fitted to the input smoothed by the graph's own prior and jerk (linear, so
        # solved at once): from the noisy input itself the solve took twice the Gauss-Newton steps
        # (docs/smoothing.md).
        start = _presmoothed(X0, np.where(has_limb, sig, np.inf), jerk_sigma) if smooth else X0
        offsets, R0 = _rigid_start(limbs.positions_world, start, lengths_m, tie, smooth, options.torso_shape)
        kin = _Kinematics(offsets, options.sigma_link_m, options.sigma_hinge_rad, tie, options.torso_shape)
        X0 = rig_positions(start[:, 0], R0, offsets, parent_indices())
        _add_rigid(graph, kin_graph, values, kin, offsets, R0, F, options, hold)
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
    bones = [] if options.rigid else [(j, limbs.joints.index(PARENTS[name])) for j, name in enumerate(limbs.joints)
                                      if PARENTS[name] in limbs.joints and np.isfinite(lengths_m[j])]
    for f in range(F):
        for j, p in bones:
            graph.add(gtsam.RangeFactor3(key(f, j), key(f, p), float(lengths_m[j]), bone_noise))

    for f, j in zip(*np.nonzero(has_limb)):
        noise = gtsam.noiseModel.Isotropic.Sigma(3, float(sig[f, j]))
        graph.add(gtsam.PriorFactorPoint3(key(f, j), gtsam.Point3(*limbs.positions_world[f, j]), noise))

    # Constant acceleration: the third difference, linear in the variables, is an
    # exact quadratic factor (see _third_difference_factor), made robust (Huber on
    # its norm) by iteratively reweighted least squares: solved unweighted first,
    # then reweighted from the solution and re-solved ``jerk_reweights`` times.
    robust = smooth and options.jerk_huber_k > 0
    base = graph
    zero = gtsam.Values()
    if smooth:
        for f in range(F):
            for j in range(J):
                zero.insert(key(f, j), gtsam.Point3(0, 0, 0))
        units = [[_third_difference_unit([key(f + i, j) for i in range(4)]) for f in range(F - 3)]
                 for j in range(J)]

    def with_jerk(X: np.ndarray | None):
        """The base graph plus the jerk factors, Huber-weighted at the positions X (None: unweighted), and
        their information (F - 3, J) (None without smoothing)."""
        g = gtsam.NonlinearFactorGraph(base)
        if not smooth:
            return g, None
        w = np.ones((F - 3, J)) if X is None else \
            huber_weights(np.diff(X, n=3, axis=0), jerk_sigma, options.jerk_huber_k)
        for j in range(J):
            for f in range(F - 3):
                info = w[f, j] / jerk_sigma**2
                g.add(_third_difference_factor(units[j][f], info, zero))
        return g, w / jerk_sigma**2

    def positions(vals) -> np.ndarray:
        """(F, J, 3) from the values (keys x(f J + j) in order, so frame-major)."""
        if options.rigid:  # extractPoint3 would take the length vector's first three numbers too
            return np.array([vals.atPoint3(k) for ks in _rig_keys(F)[0] for k in ks]).reshape(F, J, 3)
        return gtsam.utilities.extractPoint3(vals).reshape(F, J, 3)

    def _at(arrays):
        """Rigid: the kinematic factors evaluated for all frames at once at these arrays (see _Kinematics)."""
        return kin.linearizing_at(*arrays) if options.rigid else nullcontext()

    def whole(g):
        """The graph g with the kinematic factors (rigid), for everything but the solver's steps."""
        out = gtsam.NonlinearFactorGraph(g)
        out.push_back(kin_graph)
        return out

    graph, jerk_info = with_jerk(None)
    n_smooth = J * (F - 3) if smooth else 0
    t_build = time.perf_counter() - t0

    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(options.max_iterations)
    params.setRelativeErrorTol(options.relative_error_tol)
    if options.rigid:
        # COLAMD's ordering, computed once for all the Gauss-Newton steps (the fastest of the orderings
        # tried, docs/smoothing.md)
        ordering = gtsam.Ordering.ColamdNonlinearFactorGraph(whole(graph))
    arrays = _rig_arrays(values, F) if options.rigid else None  # the iterate's (X, R, L)
    with _at(arrays):
        initial_error = whole(graph).error(values)
    result, iterations = values, 0
    for r in range(1 + (options.jerk_reweights if robust else 0)):
        if r:
            graph, jerk_info = with_jerk(positions(result))
        if options.rigid:
            steps = options.max_iterations if r == 0 else options.reweight_steps
            result, n, arrays = _solve_on_skeleton(graph, kin_graph, kin, result, arrays, ordering, offsets, F,
                                                   options, steps, base, jerk_info)
            iterations += n
        else:
            optimizer = gtsam.LevenbergMarquardtOptimizer(graph, result, params)
            result = optimizer.optimize()
            iterations += int(optimizer.iterations())
    t_solve = time.perf_counter() - t0 - t_build

    with _at(arrays):  # every use of the kinematic factors from here on is at the result
        graph = whole(graph)
        X = positions(result)
        sigma, cov_L, rig, rigid_diag = None, None, None, {}
        if options.marginals:
            if options.rigid:
                slots = {key(f, j): (f, j) for f in range(F) for j in range(J)}
                slots.update({_rotation_key(f, k): (f, J + k) for f in range(F) for k in range(len(ROTATED))})
                sigma, cov_L = _marginals(graph, result, F, J, slots, J + len(ROTATED), {_LENGTH_KEY(): kin.M.shape[2]})
            else:
                sigma = marginal_sigma_m(graph, result, F, J)
        if options.rigid:
            rig, X, rigid_diag = _rigid_result(result, X, offsets, F, cov_L, kin.M)
        error_final = graph.error(result)
    seconds = time.perf_counter() - t0
    diagnostics = {
        "factors": {"reprojection": int(use.sum()), "bone_length": len(bones) * F, "smoothness": n_smooth,
                    "prior": int(has_limb.sum()), "kinematic": F if options.rigid else 0},
        **rigid_diag,
        "graph_error_initial": float(initial_error),
        "graph_error_final": float(error_final),
        "iterations": iterations,
        "reprojection_rms_px_before": json_number(_reprojection_rms_px(cameras, keypoints, limbs.positions_world, use)),
        "reprojection_rms_px_after": json_number(_reprojection_rms_px(cameras, keypoints, X, use)),
        "jitter_mps3_before": json_number(jitter(limbs.positions_world, limbs.fps)),
        "jitter_mps3_after": json_number(jitter(X, limbs.fps)),
        "bridged_frames": int((~use.any(axis=1)).sum()),
        "input_noise_m": json_number(noise_m),
        "prior_sigma_m": float(prior_m),
        "seconds": {"build": round(t_build, 3), "solve": round(t_solve, 3),
                    "marginals": round(seconds - t_build - t_solve, 3), "total": round(seconds, 3)},
        "options": asdict(options),
    }
    diag = dict(limbs.diagnostics)
    diag["smoothing"] = diagnostics
    motion = Motion(X, limbs.fps, limbs.joints, limbs.units, diag, sigma)
    return SmoothingResult(motion, diagnostics, rig)


def _rotation_key(f: int, k: int) -> int:
    """GTSAM key of the world rotation of joint ``ROTATED[k]`` in frame f: ``R(f * 10 + k)``."""
    import gtsam

    return gtsam.symbol("r", f * len(ROTATED) + k)


def _rig_keys(F: int) -> tuple[list, list]:
    """The keys of the joint points (F lists of 15) and of the rotations (F lists of 10), frame by frame."""
    import gtsam

    J, K = len(JOINTS), len(ROTATED)
    x, r = gtsam.symbol("x", 0), gtsam.symbol("r", 0)
    return ([[x + f * J + j for j in range(J)] for f in range(F)],
            [[r + f * K + k for k in range(K)] for f in range(F)])


def _LENGTH_KEY() -> int:  # noqa: N802
    """GTSAM key of the shape vector (metres; the rest offsets are ``M @`` it, :func:`offset_map`): ``L(0)``."""
    import gtsam

    return gtsam.symbol("l", 0)


def length_tie(symmetric: bool) -> np.ndarray:
    """(14, n) 0/1 matrix from the n length unknowns of the rigid graph to the bones of JOINTS[1:]: one
    unknown per left-right pair of bones (and per middle bone) when ``symmetric``, else the identity."""
    bones = JOINTS[1:]
    if not symmetric:
        return np.eye(len(bones))
    groups = list(dict.fromkeys(min(b, MIRROR[b]) for b in bones))
    tie = np.zeros((len(bones), len(groups)))
    for i, b in enumerate(bones):
        tie[i, groups.index(min(b, MIRROR[b]))] = 1.0
    return tie


def _presmoothed(X: np.ndarray, sigma: np.ndarray, jerk_sigma: float) -> np.ndarray:
    """(F, J, 3) the least-squares positions under the graph's prior (to X, per joint and frame ``sigma``
    in metres, inf: none) and its unit-weight jerk (``jerk_sigma``, metres), ignoring the images and the
    skeleton: the rigid graph's start.

    Linear, and separate per joint and coordinate: one banded (bandwidth 3) F x F solve per joint.
    """
    import scipy.linalg

    F, J = X.shape[:2]
    ab = np.zeros((4, F))  # D^T D / jerk_sigma^2 in upper banded form (D: the third difference)
    for i in range(4):
        for k in range(4 - i):  # entry (r + i, r + i + k) for every row r of D
            ab[3 - k, i + k:i + k + F - 3] += _D3[i] * _D3[i + k] / jerk_sigma**2
    out = np.empty_like(X)
    for j in range(J):
        p = 1.0 / sigma[:, j] ** 2
        p = np.maximum(p, 1e-9 * p.max())  # frames without a prior: a trace of their interpolated start
        a = ab.copy()
        a[3] += p
        out[:, j] = scipy.linalg.solveh_banded(a, p[:, None] * X[:, j])
    return out


#: Joints whose children's rest offsets are estimated as vectors when ``torso_vectors`` (offset_map).
_VECTOR_PARENTS = ("pelvis", "neck")
#: A right bone's rest offset from its left twin's, in the parent's body axes (x to the subject's left).
_MIRROR_X = np.diag([-1.0, 1.0, 1.0])


def _is_right(bone: str) -> bool:
    return MIRROR[bone] != bone and bone.startswith("r_")


def offset_map(offsets_m: np.ndarray, tie: np.ndarray, torso_vectors: bool):
    """The rigid graph's shape unknowns: ``M`` (14, 3, n) with the rest offset of bone b (JOINTS[1:]) =
    ``M[b] @ l``, the start ``l0`` (n,) and each tied group's (``tie``) columns of l.

    A group of limb bones: one length along its fixed rest direction. With ``torso_vectors``, a group of
    the torso's children (hips, spine, shoulders, head): one 3-vector in the parent's body axes, the right
    bone of a pair its mirror, so the graph moves the torso's shape, not only its lengths. ``offsets_m``
    (15, 3): the start, each group's offsets already equal (up to the mirror).
    """
    bones = JOINTS[1:]
    cols, l0, blocks = [], [], []
    for g in range(tie.shape[1]):
        members = np.flatnonzero(tie[:, g])
        start = sum(len(c) for c in cols)
        if torso_vectors and all(PARENTS[bones[i]] in _VECTOR_PARENTS for i in members):
            cols.append(np.arange(start, start + 3))
            ref = members[0]
            l0.extend((_MIRROR_X if _is_right(bones[ref]) else np.eye(3)) @ offsets_m[1 + ref])
            blocks.append([(i, _MIRROR_X if _is_right(bones[i]) else np.eye(3)) for i in members])
        else:
            cols.append(np.array([start]))
            l0.append(np.linalg.norm(offsets_m[1 + members[0]]))
            blocks.append([(i, (offsets_m[1 + i] / np.linalg.norm(offsets_m[1 + i]))[:, None]) for i in members])
    M = np.zeros((len(bones), 3, len(l0)))
    for c, block in zip(cols, blocks):
        for i, A in block:
            M[i][:, c] = A
    return M, np.array(l0), cols


def _rigid_start(positions: np.ndarray, start: np.ndarray, lengths_m: np.ndarray, tie: np.ndarray,
                 fit_start: bool, torso_vectors: bool = False):
    """The (15, 3) rest offsets and (F, 15, 3, 3) start rotations.

    Offsets from ``lengths_m`` where given, else the input's median bone
    lengths (:func:`artraj.core.rig.rest_offsets`), each tied group of bones
    (``tie``, :func:`length_tie`) then scaled to its group's mean length.
    Rotations fitted to ``start`` (F, 15, 3) if ``fit_start`` (the smoothed
    input, :func:`_presmoothed`), else to the input positions (gaps slerped)
    with the root where ``start`` puts it.
    """
    offsets = rest_offsets(positions, lengths_m)
    L = np.linalg.norm(offsets[1:], axis=1)
    offsets[1:] *= (tie @ _group_means(L, tie) / L)[:, None]
    if torso_vectors:  # a torso pair's two offsets: their mean, one the other's mirror (offset_map)
        bones = JOINTS[1:]
        for g in range(tie.shape[1]):
            members = np.flatnonzero(tie[:, g])
            if len(members) > 1 and all(PARENTS[bones[i]] in _VECTOR_PARENTS for i in members):
                S = [_MIRROR_X if _is_right(bones[i]) else np.eye(3) for i in members]
                v = np.mean([A @ offsets[1 + i] for A, i in zip(S, members)], axis=0)
                for A, i in zip(S, members):
                    offsets[1 + i] = A @ v
    if fit_start:
        known = start
    else:
        known = np.where(np.all(np.isfinite(positions), axis=-1, keepdims=True), positions, np.nan)
        known[:, 0] = start[:, 0]
    R0 = fit_rotations(known, offsets)
    return offsets, R0


def _add_rigid(graph, kin_graph, values, kin: _Kinematics, offsets: np.ndarray, R0: np.ndarray, F: int,
               options: SmoothingOptions, hold: np.ndarray | None = None) -> None:
    """Rotation and length variables with their weak priors (to graph), the per-frame kinematic factors (to
    kin_graph)."""
    import gtsam

    J = len(JOINTS)
    # the tied groups' unknowns (offsets are already equal within a group, up to the mirror); a group of n
    # bones has n estimates, so its prior is theirs combined: sigma_length_m / sqrt(n) (per coordinate
    # for a torso vector)
    count = kin.tie.sum(axis=0)
    L0 = kin.l0
    values.insert(_LENGTH_KEY(), L0)
    sigmas = np.zeros(len(L0))
    for g, c in enumerate(kin.columns):
        sigmas[c] = options.sigma_length_m / np.sqrt(count[g])
        if hold is not None and hold[g]:  # held: a tenth of a millimetre
            sigmas[c] = 1e-4
    graph.add(gtsam.PriorFactorVector(_LENGTH_KEY(), L0, gtsam.noiseModel.Diagonal.Sigmas(sigmas)))
    rot_noise = gtsam.noiseModel.Isotropic.Sigma(3, options.sigma_rotation_rad)
    kin_noise = kin.noise()
    cols = [JOINTS.index(n) for n in ROTATED]
    for f in range(F):
        keys_r = [_rotation_key(f, k) for k in range(len(ROTATED))]
        for k, c in zip(keys_r, cols):
            R = gtsam.Rot3(R0[f, c])
            values.insert(k, R)
            graph.add(gtsam.PriorFactorRot3(k, R, rot_noise))
        kin_graph.add(kin.factor(f, [variable_key(f, j, J) for j in range(J)], keys_r, _LENGTH_KEY(), kin_noise))


def _rig_arrays(values, F: int):
    """The points (F, 15, 3), the rotations of ROTATED (F, 10, 3, 3) and the length unknowns in the values."""
    keys_x, keys_r = _rig_keys(F)
    X = np.array([[values.atPoint3(k) for k in ks] for ks in keys_x])
    R = np.array([[values.atRot3(k).matrix() for k in ks] for ks in keys_r])
    return X, R, values.atVector(_LENGTH_KEY())


def _exp_so3(w: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation matrices Exp(w) of (..., 3) rotation vectors (Rodrigues, as GTSAM's Expmap)."""
    theta = np.linalg.norm(w, axis=-1)[..., None, None]
    K = _skew(w)
    small = theta < 1e-5  # Taylor series there: sin(t)/t and (1 - cos(t))/t^2 lose digits
    t = np.where(small, 1.0, theta)
    a = np.where(small, 1.0 - theta**2 / 6.0, np.sin(t) / t)
    b = np.where(small, 0.5 - theta**2 / 24.0, (1.0 - np.cos(t)) / t**2)
    return np.eye(3) + a * K + b * K @ K


def _retract_onto_skeleton(values, arrays, delta, offsets: np.ndarray, F: int, M: np.ndarray):
    """``values.retract(delta)`` with every joint point then reset to the forward kinematics of the new
    root, rotations and shape (rest offsets ``M @`` the shape unknowns), and its arrays (as
    :func:`_rig_arrays`, from the values' ``arrays``).

    The rotations' matrices are retracted here as GTSAM does (R Exp(w), to rounding) rather than read
    back from the values, which costs more than the rest.
    """
    J, K = len(JOINTS), len(ROTATED)
    out = values.retract(delta)
    nl = M.shape[2]
    d = delta.vector()  # in key order: the shape unknowns l0 (nl), the rotations r (frame-major), the points x
    w = d[nl:nl + 3 * F * K].reshape(F, K, 3)
    R = np.zeros((F, J, 3, 3))
    cols = [JOINTS.index(n) for n in ROTATED]
    R[:, cols] = arrays[1] @ _exp_so3(w)
    lv = out.atVector(_LENGTH_KEY())
    off = np.zeros_like(offsets)
    off[1:] = M @ lv
    keys_x, _ = _rig_keys(F)
    root = np.array([out.atPoint3(ks[0]) for ks in keys_x])
    X = rig_positions(root, R, off, parent_indices())
    for f, ks in enumerate(keys_x):
        for j in range(1, J):
            out.update(ks[j], X[f, j])
    return out, (X, R[:, cols], lv)


#: a rigid Gauss-Newton step that raises the error is halved at most this many times, then the solve stops
_STEP_HALVINGS = 6


def _solve_on_skeleton(graph, kin_graph, kin: _Kinematics, values, arrays, ordering, offsets: np.ndarray, F: int,
                       options: SmoothingOptions, max_steps: int, base=None, jerk_info: np.ndarray | None = None):
    """Gauss-Newton on the rigid graph (graph and the kinematic kin_graph), each step followed by a
    retraction onto the skeleton.

    The joint points are tied to the forward kinematics by a stiff factor
    (``sigma_link_m``); GTSAM's Levenberg-Marquardt cannot move along it (a
    rotation step that the linearisation keeps on the skeleton leaves it at
    second order, which the stiff tie punishes, so every step was refused,
    measured). So each Gauss-Newton step (GTSAM linearises and solves) is
    followed by resetting the points to the forward kinematics of the new
    rotations, lengths and root: the iterate is always a rigid skeleton and
    the step is the Gauss-Newton step over the rotations, root and lengths.
    A step that raises the error is halved (up to ``_STEP_HALVINGS`` times). Stops when the
    error falls by less than ``relative_error_tol`` or after
    ``max_iterations``. Returns the values, the number of steps taken and the values' arrays (``arrays``:
    those of the start, as :func:`_rig_arrays`).

    The kinematic factors' error and linearisation are computed from the
    iterate's arrays for all frames at once (:class:`_Kinematics`) rather
    than by a Python callback per frame; GTSAM does the rest. ``base``: the
    graph without its jerk factors, whose error is then computed from the
    points as 0.5 * ``jerk_info`` * |third difference|^2 (cheaper than GTSAM
    evaluating the F J linear factors).
    """
    def total_error(vals, arrs) -> float:
        if base is None:
            return graph.error(vals) + kin.error(*arrs)
        e = base.error(vals) + kin.error(*arrs)
        if jerk_info is not None:
            e += 0.5 * float(np.sum(jerk_info * np.sum(np.diff(arrs[0], n=3, axis=0) ** 2, axis=-1)))
        return e

    error = total_error(values, arrays)
    n = 0
    for n in range(1, max_steps + 1):
        lin = graph.linearize(values)
        with kin.linearizing_at(*arrays):
            lin.push_back(kin_graph.linearize(values))
        delta = lin.optimize(ordering)
        for _ in range(_STEP_HALVINGS + 1):
            trial, trial_arrays = _retract_onto_skeleton(values, arrays, delta, offsets, F, kin.M)
            new_error = total_error(trial, trial_arrays)
            if new_error <= error:
                break
            delta = delta.scale(0.5)
        else:
            return values, n, arrays
        values, arrays, old = trial, trial_arrays, error
        error = new_error
        if old - error <= options.relative_error_tol * old:
            break
    return values, n, arrays


def _rigid_result(result, X_points: np.ndarray, offsets: np.ndarray, F: int, cov_L: np.ndarray | None,
                  M: np.ndarray):
    """The solved rig, its forward-kinematics positions (F, 15, 3) and the rigid diagnostics; ``cov_L``: the
    shape unknowns' marginal covariance (None: no length sigmas), ``M``: the rest offsets from them
    (:func:`offset_map`)."""
    off = np.zeros_like(offsets)
    off[1:] = M @ result.atVector(_LENGTH_KEY())
    L = np.linalg.norm(off[1:], axis=1)
    if cov_L is not None:  # each length's gradient in the unknowns: its direction through M
        G = np.einsum("bk,bkn->bn", off[1:] / L[:, None], M)
        cov_L = G @ cov_L @ G.T
    par = parent_indices()
    R = np.empty((F, len(JOINTS), 3, 3))
    for j, name in enumerate(JOINTS):  # parents first: a leaf takes its parent's frame
        if name in ROTATED:
            k = ROTATED.index(name)
            R[:, j] = [result.atRot3(_rotation_key(f, k)).matrix() for f in range(F)]
        else:
            R[:, j] = R[:, par[j]]
    X = rig_positions(X_points[:, 0], R, off, par)
    sigma_L = np.full(len(JOINTS), np.nan)
    if cov_L is not None:
        sigma_L[1:] = np.sqrt(np.maximum(np.diag(cov_L), 0.0))
    rig = Rig(off, sigma_L, R)
    gap = np.linalg.norm(X - X_points, axis=-1)
    diag = {"bone_lengths_m": {n: round(float(v), 6) for n, v in zip(JOINTS[1:], L)},
            "bone_length_sigma_m": {n: json_number(v) for n, v in zip(JOINTS[1:], sigma_L[1:])},
            "kinematic_gap_m": float(gap.max())}
    return rig, X, diag
