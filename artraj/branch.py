"""The branch choice of Park & Sheikh 2011 (eq. 10-12), solved exactly.

For one limb, frame t offers two relative vectors ``m_t + s_t l_t v_t`` with
``s_t`` in {-1, +1} (see :mod:`artraj.candidates`). The program picks the
signs whose trajectory is best spanned by the DCT basis:

    E(s) = min_beta  sum_t |m_t + s_t l_t v_t - G_t beta|^2  +  sum_t p_t(s_t)

with ``G_t = Theta_t (x) I_3`` (only frames with a keypoint count) and
optional per-frame prior costs ``p_t`` (the anatomical priors; linear in b).
Eliminating beta, ``E(s) = c - |r0 + W s|^2_{N^-1} + p(s)``: a diagonal minus a
matrix of rank 3K in s, as eq. 12 says.

Solver (written here because no library solves this structure exactly at this
speed; SCIP is the reference it is checked against):

* Incumbent: Viterbi over the chain surrogate ``sum |d_t - d_t'|^2`` (first
  differences: the DCT vectors are eigenvectors of the path Laplacian), then
  single-flip descent on the exact E.
* Bound: branch and bound over frames in a fixed order. A node fixes the signs
  of the first L frames; the free frames keep only the part of their residual
  perpendicular to their ray (m_t is perpendicular to v_t, so this drops
  exactly the one non-convex term), giving a linear least-squares lower bound.
  All nodes of a level share the matrix N_L, so a level costs one small
  Cholesky inverse plus one matrix product for all nodes. Tangent frames
  (l_t = 0) are fixed first: their along-ray term is sign-free and convex.
* Dominance cuts: some optimal pair (s, beta) has every s_t a best response to
  beta (flipping a non-best s_t at fixed beta cannot raise the energy), i.e.
  ``s_t (a_t^T beta - tau_t) >= 0`` with ``a_t = G_t^T v_t`` and
  ``tau_t = (p_t(+) - p_t(-)) / 4 l_t``. A node may therefore add that half
  space for each fixed frame; one half space at a time has a closed form
  (``lb + viol^2 / a^T N_L^-1 a``), applied for the newest few fixed frames,
  and children inherit their parent's bound (their region is a subset).
* Envelope bound (``bound="envelope"``, optional): the dropped along-ray term
  of a free frame, ``min_s (s l_t - y_t)^2`` with ``y_t = a_t^T beta``, is at
  least its convex envelope ``max(|y_t| - l_t, 0)^2``. The node's least-squares
  part is exactly ``lb + (beta - beta0)^T N_L (beta - beta0)`` and each hinge
  lies above its tangent at any ``beta1``, so
  ``lb + H(beta1) - g^T (beta1 - beta0) - g^T N_L^-1 g / 4`` (``H`` the hinges'
  sum at ``beta1``, ``g`` its gradient) bounds the node from below for *any*
  ``beta1``; a few majorise-minimise steps (Hessian ``N_L + A_f^T A_f``, shared
  by the level's nodes) move ``beta1`` towards the envelope's minimiser, and
  every iterate's bound is valid. Far stronger at depth than dropping the
  term, but it costs O(free frames x 3K) per node and step, so it is applied
  only on levels with many live nodes.
* Certificate: the returned value and the smallest bound of any pruned node;
  they agree within ``tol`` unless the node cap was hit (fast mode), in which
  case the gap is reported.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .candidates import Candidates


@dataclass(frozen=True)
class BranchSolution:
    """Result of the branch program.

    Attributes:
        sign: (F,) int8 in {-1, +1}; 0 for frames without a keypoint.
        value: E(sign), squared metres plus prior cost.
        lower_bound: certified lower bound on the optimum.
        nodes: branch-and-bound nodes evaluated.
        seconds: wall time.
        capped: True when the node cap cut the search (the gap may be > tol).
    """

    sign: np.ndarray
    value: float
    lower_bound: float
    nodes: int
    seconds: float
    capped: bool

    @property
    def gap(self) -> float:
        return max(self.value - self.lower_bound, 0.0)

    def certified(self, rel_tol: float = 1e-6) -> bool:
        return self.gap <= rel_tol * max(abs(self.value), 1e-12) + 1e-12


@dataclass(frozen=True)
class _Quadratic:
    """E(s) = c - (r0 + W s)^T N^-1 (r0 + W s) + p(s) over the observed frames."""

    G: np.ndarray  # (n, 3, 3K) rows of Theta (x) I3
    mid: np.ndarray  # (n, 3)
    ray: np.ndarray  # (n, 3)
    half: np.ndarray  # (n,)
    r0: np.ndarray  # (3K,)
    W: np.ndarray  # (3K, n)
    N: np.ndarray  # (3K, 3K)
    Ninv: np.ndarray
    c: float
    prior_plus: np.ndarray  # (n,)
    prior_minus: np.ndarray

    def energy(self, S: np.ndarray) -> np.ndarray:
        """E for a batch of sign vectors S (B, n)."""
        R = self.r0[None] + S @ self.W.T
        fit = _quad_rows(R, self.Ninv)
        prior = np.where(S > 0, self.prior_plus, self.prior_minus).sum(axis=1)
        return self.c - fit + prior


def _quad_rows(R: np.ndarray, M: np.ndarray) -> np.ndarray:
    """(B,) quadratic forms r_b^T M r_b of the rows of R (B, n), through one matrix product.

    (A three-operand ``einsum`` is not dispatched to BLAS and took 70% of the branch and
    bound's time at F = 300.)
    """
    return np.sum((R @ M) * R, axis=1)


def _kron_rows(theta: np.ndarray) -> np.ndarray:
    """(F, 3, 3K) G_t = Theta_t (x) I_3, with beta ordered (k, coordinate)."""
    F, K = theta.shape
    G = np.zeros((F, 3, 3 * K))
    for c in range(3):
        G[:, c, c::3] = theta
    return G


def _inv_psd(N: np.ndarray) -> np.ndarray:
    """Inverse of a PSD matrix through Cholesky; the eigen pseudo-inverse when near singular.

    (Threaded LAPACK ``eigh`` on a 30 x 30 matrix can cost milliseconds under
    load, so the common well-conditioned case avoids it.)
    """
    try:
        L = np.linalg.cholesky(N)
    except np.linalg.LinAlgError:
        return _pinv_psd(N)
    d = np.diag(L)
    if d.min() ** 2 <= d.max() ** 2 * 1e-10:
        return _pinv_psd(N)
    Li = np.linalg.inv(L)
    return Li.T @ Li


def _pinv_psd(N: np.ndarray) -> np.ndarray:
    w, V = np.linalg.eigh(N)
    keep = w > max(w.max(), 1e-300) * 1e-12
    return (V[:, keep] / w[keep]) @ V[:, keep].T


def build_quadratic(
    cand: Candidates,
    theta: np.ndarray,
    prior_plus: np.ndarray | None = None,
    prior_minus: np.ndarray | None = None,
) -> tuple[_Quadratic, np.ndarray]:
    """The program restricted to observed frames, and their indices."""
    obs = np.flatnonzero(cand.observed)
    if len(obs) < 1:
        raise ValueError("no frame has both a keypoint and a parent position")
    G = _kron_rows(theta[obs])
    mid, ray, half = cand.mid[obs], cand.ray[obs], cand.half[obs]
    N = np.einsum("nci,ncj->ij", G, G)
    r0 = np.einsum("nci,nc->i", G, mid)
    W = (np.einsum("nci,nc->ni", G, ray) * half[:, None]).T
    c = float(np.sum(mid * mid) + np.sum(half * half))
    F = cand.n_frames
    pp = np.zeros(F) if prior_plus is None else np.asarray(prior_plus, float)
    pm = np.zeros(F) if prior_minus is None else np.asarray(prior_minus, float)
    q = _Quadratic(G, mid, ray, half, r0, W, N, _pinv_psd(N), c, pp[obs], pm[obs])
    return q, obs


def viterbi_incumbent(q: _Quadratic) -> np.ndarray:
    """(n,) signs minimising the first-difference surrogate plus the priors.

    The surrogate ``sum |d_t(s_t) - d_t'(s_t')|^2 / gap`` over consecutive
    observed frames is the path-Laplacian energy that the DCT basis keeps low.
    """
    n = len(q.half)
    pts = np.stack([q.mid - q.half[:, None] * q.ray, q.mid + q.half[:, None] * q.ray], axis=1)  # (n, 2, 3)
    unary = np.stack([q.prior_minus, q.prior_plus], axis=1)
    cost = unary[0].copy()
    back = np.zeros((n, 2), np.int8)
    for t in range(1, n):
        diff = pts[t - 1][:, None, :] - pts[t][None, :, :]  # (prev, cur, 3)
        pair = np.einsum("pcx,pcx->pc", diff, diff)
        total = cost[:, None] + pair
        back[t] = np.argmin(total, axis=0)
        cost = total.min(axis=0) + unary[t]
    states = np.empty(n, np.int8)
    states[-1] = np.argmin(cost)
    for t in range(n - 1, 0, -1):
        states[t - 1] = back[t, states[t]]
    return np.where(states == 1, 1, -1).astype(float)


def flip_descent(q: _Quadratic, s: np.ndarray, max_iter: int = 10_000) -> np.ndarray:
    """Best-improvement single flips on the exact energy until none improves."""
    s = s.astype(float).copy()
    Mw = q.Ninv @ q.W  # (3K, n)
    wMw = np.einsum("in,in->n", q.W, Mw)
    for _ in range(max_iter):
        r = q.r0 + q.W @ s
        Mr = q.Ninv @ r
        d_fit = 4 * s * (q.W.T @ Mr) - 4 * wMw
        d_prior = np.where(s > 0, q.prior_minus - q.prior_plus, q.prior_plus - q.prior_minus)
        delta = d_fit + d_prior
        t = int(np.argmin(delta))
        if delta[t] >= -1e-15 * max(q.c, 1.0):
            break
        s[t] = -s[t]
    return s


def branch_order(q: _Quadratic) -> np.ndarray:
    """Order of branching: most informative along-ray frames first.

    Greedy: the next frame maximises ``l_t^2 q_t / (1 + q_t)``, where q_t is the
    variance of its along-ray coordinate under the current fit; decisive
    frames that pin the trajectory come first, grazing ones (l_t ~ 0) last.
    """
    n = len(q.half)
    A = np.einsum("nci,nc->ni", q.G, q.ray)  # along-ray rows a_t
    P = q.N - np.einsum("ni,nj->ij", A, A)  # perpendicular-only normal matrix
    scale = np.trace(q.N) / len(q.N)
    Minv = np.linalg.inv(P + 1e-6 * scale * np.eye(len(P)))
    order = np.empty(n, int)
    free = np.ones(n, bool)
    h2 = q.half**2
    for k in range(n):
        var = _quad_rows(A, Minv)
        score = np.where(free, h2 * var / (1 + var), -np.inf)
        t = int(np.argmax(score))
        order[k] = t
        free[t] = False
        u = Minv @ A[t]
        Minv -= np.outer(u, u) / (1 + A[t] @ u)
    return order


def _incumbent(q: _Quadratic) -> tuple[np.ndarray, float]:
    n = len(q.half)
    best_s, best_e = np.ones(n), np.inf
    for s0 in (viterbi_incumbent(q), np.ones(n), -np.ones(n)):
        s = flip_descent(q, s0)
        e = float(q.energy(s[None])[0])
        if e < best_e:
            best_s, best_e = s, e
    return best_s, best_e


#: the envelope bound is applied on levels with at least this many live nodes (below, least squares
#: prunes quickly enough and the envelope's cost per node would dominate)
ENVELOPE_MIN_NODES = 1000


def _branch_and_bound(
    q: _Quadratic, max_nodes: int, rel_tol: float, envelope_steps: int | None = None,
    envelope_min_nodes: int = ENVELOPE_MIN_NODES,
) -> tuple[np.ndarray, float, float, int, bool]:
    """Breadth-first branch and bound; returns (signs, value, lower bound, nodes, capped).

    A node fixes the signs of the first L frames of :func:`branch_order`; its
    bound fits all frames with the free frames' along-ray terms dropped.
    """
    n = len(q.half)
    best_s, best_e = _incumbent(q)

    def tol() -> float:
        return rel_tol * max(abs(best_e), 1e-12) + 1e-14 * max(q.c, 1.0)

    order = branch_order(q)
    # tangent frames (l_t = 0) do not branch; their along-ray term is convex, so fix them first
    order = np.concatenate([order[q.half[order] == 0], order[q.half[order] > 0]])
    A = np.einsum("nci,nc->ni", q.G, q.ray)
    N_level = q.N - np.einsum("ni,nj->ij", A, A)
    c_level = float(np.sum(q.mid * q.mid))
    prior_min = np.minimum(q.prior_plus, q.prior_minus)
    free_prior = float(prior_min.sum())
    with np.errstate(divide="ignore", invalid="ignore"):
        tau = np.where(q.half > 0, (q.prior_plus - q.prior_minus) / (4 * q.half), 0.0)
    R = q.r0[None].copy()  # (nodes, 3K)
    # The live nodes' signs are kept as a tree, not as an (nodes, n) array copied at every level
    # (that copy cost more than the bounds at F = 300): per finished level, each kept node's
    # parent index and its sign; the newest branched frames' signs also as columns, for the cuts.
    parent = np.zeros(1, np.int64)
    sgn = np.zeros(1, np.int8)
    hist: list[tuple[int, np.ndarray, np.ndarray]] = []
    s_recent = np.zeros((1, 0), np.int8)
    fixed_prior = np.zeros(1)
    lb_node = np.full(1, -np.inf)  # best bound known for each live node (children inherit it)
    lb_dropped = np.inf
    branched: list[int] = []
    n_cuts = 8
    nodes, capped = 1, False

    def signs_of(i: int, t: int) -> np.ndarray:
        """(n,) signs fixed so far at live node i of the current level (0 = free)."""
        out = np.zeros(n, np.int8)
        out[t] = sgn[i]
        j = parent[i]
        for tt, par, sg in reversed(hist):
            out[tt] = sg[j]
            j = par[j]
        return out

    for level, t in enumerate(order):
        N_level = N_level + np.outer(A[t], A[t])
        c_level += float(q.half[t] ** 2)
        free_prior -= float(prior_min[t])
        w = q.W[:, t]
        m = len(R)
        if q.half[t] > 0:
            R = np.concatenate([R + w, R - w])
            parent = np.concatenate([np.arange(m), np.arange(m)])
            sgn = np.concatenate([np.ones(m, np.int8), -np.ones(m, np.int8)])
            s_recent = np.concatenate([np.concatenate([s_recent, s_recent]), sgn[:, None]], axis=1)[:, -n_cuts:]
            fixed_prior = np.concatenate([fixed_prior + q.prior_plus[t], fixed_prior + q.prior_minus[t]])
            lb_node = np.concatenate([lb_node, lb_node])
        else:  # the ray touches the sphere: both signs give the same point
            parent = np.arange(m)
            sgn = np.full(m, 1 if q.prior_plus[t] <= q.prior_minus[t] else -1, np.int8)
            fixed_prior = fixed_prior + prior_min[t]
        last = level == n - 1
        Ninv_level = q.Ninv if last else _inv_psd(N_level)
        lb = c_level - _quad_rows(R, Ninv_level) + fixed_prior + free_prior
        lb_ls = lb
        nodes += len(lb)
        if last:
            i = int(np.argmin(lb))
            if lb[i] < best_e:
                best_e, best_s = float(lb[i]), signs_of(i, t).astype(float)
            break
        if q.half[t] > 0:
            branched.append(t)
        # dominance cuts: each fixed s_j must be the best response to beta (one cut at a time,
        # closed form; the newest frame and a few recent ones)
        recent = np.array(branched[-n_cuts:], int)
        if len(recent):
            NA = Ninv_level @ A[recent].T  # (3K, m)
            ana = np.einsum("im,mi->m", NA, A[recent])
            U = R @ NA - tau[recent]
            viol = np.maximum(0.0, -s_recent * U)
            cut = np.where(ana > 0, viol**2 / np.where(ana > 0, ana, 1.0), 0.0)
            lb = lb + cut.max(axis=1)
        lb = np.maximum(lb, lb_node)  # a child's region lies inside its parent's
        if envelope_steps is not None:
            work = np.flatnonzero(lb < best_e - tol())
            if len(work) >= envelope_min_nodes:
                lb[work] = np.maximum(lb[work], _envelope_bounds(
                    q, A, order[level + 1:], N_level, Ninv_level, R[work], lb_ls[work], envelope_steps,
                    best_e - tol()))
        # round the best node: free frames take the sign of their predicted along-ray coordinate
        i = int(np.argmin(lb))
        u = A @ (Ninv_level @ R[i])
        s_i = signs_of(i, t)
        s_try = np.where(s_i != 0, s_i, np.where(u >= 0, 1, -1)).astype(float)
        e_try = float(q.energy(s_try[None])[0])
        if e_try < best_e * (1 + 0.05):  # close to the incumbent: polish it
            s_try = flip_descent(q, s_try)
            e_try = float(q.energy(s_try[None])[0])
        if e_try < best_e:
            best_e, best_s = e_try, s_try
        keep = lb < best_e - tol()

        if np.any(~keep):
            lb_dropped = min(lb_dropped, float(lb[~keep].min()))
        if keep.sum() > max_nodes:
            capped = True
            idx = np.flatnonzero(keep)
            part = np.argpartition(lb[idx], max_nodes)
            lb_dropped = min(lb_dropped, float(lb[idx[part[max_nodes:]]].min()))
            keep = np.zeros_like(keep)
            keep[idx[part[:max_nodes]]] = True
        R, fixed_prior, lb_node = R[keep], fixed_prior[keep], lb[keep]
        parent, sgn, s_recent = parent[keep], sgn[keep], s_recent[keep]
        hist.append((int(t), parent, sgn))
        if len(R) == 0:
            break
    return best_s, best_e, min(best_e, lb_dropped), nodes, capped


def _envelope_bounds(
    q: _Quadratic, A: np.ndarray, free: np.ndarray, N_level: np.ndarray, Ninv_level: np.ndarray,
    R: np.ndarray, lb_ls: np.ndarray, steps: int, prune_at: float,
) -> np.ndarray:
    """(m,) lower bounds of m nodes with their free frames' along-ray terms replaced by the convex
    envelope ``max(|a_t^T beta| - l_t, 0)^2`` (see the module docstring): the best of the bounds at
    ``beta0`` (the least-squares fit) and at ``steps`` majorise-minimise iterates. A node stops
    iterating once its bound reaches ``prune_at``.
    """
    free = free[q.half[free] > 0]
    out = lb_ls.copy()
    if len(free) == 0:
        return out
    Af, lf = A[free], q.half[free]
    Hinv = _inv_psd(N_level + Af.T @ Af)  # the hinges' curvature is at most that of a full square
    idx = np.arange(len(R))
    B0 = R @ Ninv_level
    B = B0
    for step in range(steps + 1):
        # the signed excess beyond the chord, sign(y) max(|y| - l, 0) = y - clip(y, -l, l), in place:
        # these (nodes x free frames) passes are the envelope's cost
        Y = B @ Af.T
        Y -= np.clip(Y, -lf, lf)
        G = 2.0 * (Y @ Af)
        D = B - B0
        bound = (lb_ls[idx] + np.einsum("ij,ij->i", Y, Y) - np.einsum("ij,ij->i", G, D)
                 - 0.25 * _quad_rows(G, Ninv_level))
        out[idx] = np.maximum(out[idx], bound)
        go = out[idx] < prune_at
        if step == steps or not go.any():
            break
        idx, B, B0, D, G = idx[go], B[go], B0[go], D[go], G[go]
        B = B - 0.5 * (2 * D @ N_level + G) @ Hinv
    return out


def solve_branches(
    cand: Candidates,
    theta: np.ndarray,
    prior_plus: np.ndarray | None = None,
    prior_minus: np.ndarray | None = None,
    *,
    max_nodes: int = 1 << 14,
    rel_tol: float = 1e-7,
    bound: str = "least_squares",
    envelope_steps: int = 6,
    envelope_min_nodes: int = ENVELOPE_MIN_NODES,
) -> BranchSolution:
    """Solve eq. 10-12 (plus linear priors) to a certified optimum.

    Args:
        cand: candidates of one limb, F frames.
        theta: (F, K) trajectory basis.
        prior_plus, prior_minus: (F,) cost of picking the far (+) or near (-)
            candidate in each frame; zeros when None.
        max_nodes: live nodes kept per level; beyond it the worst-bounded are
            dropped and their bound caps the certificate (fast mode).
        rel_tol: relative tolerance of the certificate.
        bound: "least_squares" (the free frames' along-ray terms dropped) or "envelope" (also their
            convex envelope, on levels with at least ``envelope_min_nodes`` live nodes, by
            ``envelope_steps`` majorise-minimise steps): F = 300 benchmark instances certified 5 of
            6 against 2 of 6, at 0.26 to 57 s against 0.30 to 6 s.
    """
    if bound not in ("least_squares", "envelope"):
        raise ValueError(f"bound must be 'least_squares' or 'envelope', not {bound!r}")
    t0 = time.perf_counter()
    q, obs = build_quadratic(cand, theta, prior_plus, prior_minus)
    s, value, lower, nodes, capped = _branch_and_bound(
        q, max_nodes, rel_tol, envelope_steps if bound == "envelope" else None, envelope_min_nodes)
    sign = np.zeros(cand.n_frames, np.int8)
    sign[obs] = s.astype(np.int8)
    return BranchSolution(sign, value, lower, nodes, time.perf_counter() - t0, capped)


def energy(
    cand: Candidates,
    theta: np.ndarray,
    sign: np.ndarray,
    prior_plus: np.ndarray | None = None,
    prior_minus: np.ndarray | None = None,
) -> float:
    """E(sign) of eq. 10 plus priors, for checking any solver's answer."""
    q, obs = build_quadratic(cand, theta, prior_plus, prior_minus)
    return float(q.energy(np.asarray(sign, float)[obs][None])[0])


def solve_brute_force(
    cand: Candidates,
    theta: np.ndarray,
    prior_plus: np.ndarray | None = None,
    prior_minus: np.ndarray | None = None,
) -> tuple[np.ndarray, float]:
    """Enumerate all 2^n sign vectors (n observed frames <= 20); for tests."""
    q, obs = build_quadratic(cand, theta, prior_plus, prior_minus)
    n = len(obs)
    if n > 20:
        raise ValueError(f"brute force over {n} frames is too large (max 20)")
    codes = np.arange(1 << n)[:, None]
    S = np.where((codes >> np.arange(n)) & 1, 1.0, -1.0)
    e = q.energy(S)
    i = int(np.argmin(e))
    sign = np.zeros(cand.n_frames, np.int8)
    sign[obs] = S[i].astype(np.int8)
    return sign, float(e[i])
