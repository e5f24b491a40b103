"""The branch choice of Park & Sheikh 2011 (eq. 10-12), solved exactly.

For one limb, frame t offers two relative vectors ``m_t + s_t l_t v_t`` with
``s_t`` in {-1, +1} (see :mod:`artraj.core.candidates`). The program picks the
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
  single-flip descent on the exact E. That can start well above the
  optimum, so a first pass of the branch
  and bound below keeps only ``BEAM`` live nodes per level (a beam search);
  its best leaf is the incumbent of the second, full pass (if the first was
  not already exact).
* Bound: breadth-first branch and bound over frames. A node fixes the signs
  of some frames; the free frames keep only the part of their residual
  perpendicular to their ray (m_t is perpendicular to v_t, so this drops
  exactly the one non-convex term), giving a linear least-squares lower bound.
  All nodes of a level branch on the same frame, so they share the matrix
  N_L; fixing frame t to sign s raises a node's bound by exactly
  ``(y_t - s l_t)^2 / (1 + q_t)`` (``y_t = a_t^T N_L^-1 R``,
  ``q_t = a_t^T N_L^-1 a_t``), so a node costs O(3K), not O(9K^2): its fit
  and the slacks of its dominance cuts are updated by rank one and recomputed
  exactly every ``REFRESH_LEVELS`` levels. Tangent frames (l_t = 0) are fixed
  first: their along-ray term is sign-free and convex.
* Branching frame: strong branching per level (:func:`_choose_frame`): the
  free frame whose children leave the fewest sampled live nodes under the
  incumbent; it certifies instances that a greedy fixed order (most
  informative along-ray frame first) leaves uncertified.
* Dominance cuts: some optimal pair (s, beta) has every s_t a best response to
  beta (flipping a non-best s_t at fixed beta cannot raise the energy), i.e.
  ``s_t (a_t^T beta - tau_t) >= 0`` with ``a_t = G_t^T v_t`` and
  ``tau_t = (p_t(+) - p_t(-)) / 4 l_t``. A node may therefore add that half
  space for each fixed frame; one half space at a time has a closed form
  (``lb + viol^2 / a^T N_L^-1 a``), applied for the newest ``N_CUTS`` fixed frames,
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

#: a program's value and lower bound certify the optimum when they agree within this fraction of the
#: value (plus ``CERTIFICATE_ABS_M2``): the one tolerance of every branch program's certificate
CERTIFICATE_REL_TOL = 1e-6
CERTIFICATE_ABS_M2 = 1e-12


def certified(value: float, lower_bound: float, rel_tol: float = CERTIFICATE_REL_TOL) -> bool:
    """Whether ``lower_bound`` proves ``value`` optimal within ``rel_tol`` (see ``CERTIFICATE_REL_TOL``)."""
    gap = max(value - lower_bound, 0.0)
    return gap <= rel_tol * max(abs(value), CERTIFICATE_ABS_M2) + CERTIFICATE_ABS_M2


@dataclass(frozen=True, kw_only=True)
class BranchSolution:
    """Result of a branch program: this one, the segment program's (:class:`artraj.core.segments.SegmentSolution`)
    and SCIP's (:class:`artraj.core.branch_scip.ScipSolution`) are all of this type.

    Attributes:
        sign: (F,) int8 in {-1, +1}; 0 for frames without a keypoint.
        value: E(sign), squared metres plus prior cost.
        lower_bound: certified lower bound on the optimum.
        nodes: nodes evaluated (branch and bound), or segments chained (segment program).
        seconds: wall time.
        capped: True when the node cap cut the search (the gap may be > tol).
    """

    sign: np.ndarray
    value: float
    lower_bound: float
    nodes: int
    seconds: float
    capped: bool = False

    @property
    def gap(self) -> float:
        return max(self.value - self.lower_bound, 0.0)

    def certified(self, rel_tol: float = CERTIFICATE_REL_TOL) -> bool:
        return certified(self.value, self.lower_bound, rel_tol)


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

    (A three-operand ``einsum`` is not dispatched to BLAS, and was most of the branch and
    bound's time.)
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
    return _inv_psd_checked(N)[0]


def _inv_psd_checked(N: np.ndarray) -> tuple[np.ndarray, bool]:
    """(inverse, well conditioned): :func:`_inv_psd`, and whether Cholesky took it (no pseudo-inverse)."""
    try:
        L = np.linalg.cholesky(N)
    except np.linalg.LinAlgError:
        return _pinv_psd(N), False
    d = np.diag(L)
    if d.min() ** 2 <= d.max() ** 2 * 1e-10:
        return _pinv_psd(N), False
    Li = np.linalg.inv(L)
    return Li.T @ Li, True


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


#: levels between exact recomputations of the nodes' fits (between them a fit is updated by the
#: rank-one formula, which accumulates rounding)
REFRESH_LEVELS = 16
#: live nodes sampled to choose a level's branching frame
CHOICE_SAMPLE = 128
#: live nodes per level of the first, capped pass, whose best leaf is the second pass's incumbent
BEAM = 64
#: newest branched frames whose dominance cuts a node keeps
N_CUTS = 24
#: levels between roundings of the best node into a candidate incumbent, in the full pass (the
#: beam pass does not round: its leaves are its incumbent, and rounding there cost more than it
#: found)
ROUND_EVERY = 4
#: a rounded node within this fraction above the incumbent is polished by single flips
ROUND_POLISH_FRACTION = 0.05


def _choose_frame(
    R: np.ndarray, base: np.ndarray, ub: float, NA: np.ndarray, qv: np.ndarray, free: np.ndarray,
    q: _Quadratic, excess: tuple[np.ndarray, np.ndarray],
) -> int:
    """The frame all live nodes of a level branch on: strong branching on a sample of them.

    A child fixing frame t to sign s raises its parent's least-squares bound by
    ``(y_t - s l_t)^2 / (1 + q_t)`` (y_t = a_t^T N_L^-1 R, q_t = a_t^T N_L^-1 a_t). The chosen
    frame leaves the fewest sampled children under ``ub``; ties go to the larger sum of the
    smaller raises.
    """
    if len(R) > CHOICE_SAMPLE:
        sel = np.random.default_rng(len(R)).choice(len(R), CHOICE_SAMPLE, replace=False)
        R, base = R[sel], base[sel]
    Yf = R @ NA[:, free]
    qf, l = qv[free], q.half[free]
    inc_p = (Yf - l) ** 2 / (1 + qf) + excess[0][free]
    inc_m = (Yf + l) ** 2 / (1 + qf) + excess[1][free]
    surv = (base[:, None] + inc_p < ub).sum(0) + (base[:, None] + inc_m < ub).sum(0)
    gain = np.minimum(inc_p, inc_m).sum(0)
    key = surv - 0.5 * gain / max(float(gain.max()), 1e-300)
    return int(free[np.argmin(key)])


def _branch_and_bound(
    q: _Quadratic, max_nodes: int, rel_tol: float, envelope_steps: int | None = None,
    envelope_min_nodes: int = ENVELOPE_MIN_NODES, incumbent: tuple[np.ndarray, float] | None = None,
    round_every: int = 0,
) -> tuple[np.ndarray, float, float, int, bool]:
    """Breadth-first branch and bound; returns (signs, value, lower bound, nodes, capped).

    All live nodes of a level branch on the same frame (chosen by :func:`_choose_frame`), so they
    share N_L; a node carries R = r0 + W s over its fixed frames, its fit c_L - R^T N_L^-1 R and
    the slacks of the dominance cuts of the newest branched frames, all updated by rank one per
    level and recomputed exactly every ``REFRESH_LEVELS`` levels.
    Every ``round_every`` levels (0: never) the best node is rounded into a candidate incumbent.
    """
    n = len(q.half)
    best_s, best_e = _incumbent(q) if incumbent is None else incumbent

    def tol() -> float:
        return rel_tol * max(abs(best_e), 1e-12) + 1e-14 * max(q.c, 1.0)

    A = np.einsum("nci,nc->ni", q.G, q.ray)  # along-ray rows a_t; W[:, t] = l_t a_t
    N_level = q.N - np.einsum("ni,nj->ij", A, A)
    Ninv, exact = _inv_psd_checked(N_level)
    c_level = float(np.sum(q.mid * q.mid))
    prior_min = np.minimum(q.prior_plus, q.prior_minus)
    excess = (q.prior_plus - prior_min, q.prior_minus - prior_min)  # each sign's prior above the cheaper
    free_prior = float(prior_min.sum())
    with np.errstate(divide="ignore", invalid="ignore"):
        tau = np.where(q.half > 0, (q.prior_plus - q.prior_minus) / (4 * q.half), 0.0)
    R = q.r0[None].copy()
    fit = c_level - _quad_rows(R, Ninv)
    NA = Ninv @ A.T  # N_L^-1 a_t of every frame, and a_t^T N_L^-1 a_t, for the branching choice
    qv_all = np.einsum("in,ni->n", NA, A)
    # the newest N_CUTS branched frames, whose dominance cuts are kept, as a ring of slots (an empty
    # slot has sign 0 and cuts nothing): per node their signs s_j and slacks
    # Z_j = s_j (tau_j - a_j^T N_L^-1 R), positive where the cut bites
    ring = np.zeros(N_CUTS, int)
    n_branched = 0
    Z = np.zeros((1, N_CUTS))
    S = np.zeros((1, N_CUTS))
    fixed_prior = np.zeros(1)
    lb_node = np.full(1, -np.inf)  # best bound known for each live node (children inherit it)
    # the live nodes' signs as a tree, not an (nodes, n) array copied every level (that copy cost
    # more than the bounds at F = 300): per finished level, (frame, each node's parent, its sign)
    hist: list[tuple[int, np.ndarray, np.ndarray]] = []
    lb_dropped = np.inf
    nodes, capped = 1, False
    free_mask = np.ones(n, bool)
    tangent = [int(t) for t in np.flatnonzero(q.half == 0)]
    since_refresh = 0

    def signs_of(t: int, par_i: int, sg_i: int) -> np.ndarray:
        """(n,) signs of a child (parent par_i, sign sg_i at frame t); 0 = free."""
        out = np.zeros(n, np.int8)
        out[t] = sg_i
        j = par_i
        for tt, par, sg in reversed(hist):
            out[tt] = sg[j]
            j = par[j]
        return out

    for level in range(n):
        ub = best_e - tol()
        if tangent:  # the ray touches the sphere (l_t = 0): no branch, its along-ray term is convex
            t = tangent.pop()
        elif len(R) >= 2 and exact:
            base = np.maximum(fit + fixed_prior + free_prior, lb_node)
            t = _choose_frame(R, base, ub, NA, qv_all, np.flatnonzero(free_mask), q, excess)
        else:  # one live node, or N_L near singular: the widest pair of candidates
            free = np.flatnonzero(free_mask)
            t = int(free[np.argmax(q.half[free])])
        free_mask[t] = False
        a, l = A[t], float(q.half[t])
        u = NA[:, t].copy()  # N_L^-1 a_t
        qv = float(a @ u)
        y = R @ u
        Au = A[ring] @ u
        free_prior -= float(prior_min[t])
        c_level += l**2
        N_level = N_level + np.outer(a, a)
        last = level == n - 1
        m = len(R)
        # children: sign +1 then -1 (one child, the cheaper prior, at a tangent frame)
        signs = (1, -1) if l > 0 else (1 if q.prior_plus[t] <= q.prior_minus[t] else -1,)
        par = np.tile(np.arange(m), len(signs))
        sg = np.repeat(np.array(signs, np.int8), m)
        w_t = q.W[:, t]  # l_t a_t: zero at a tangent frame
        # rank-one update: R' = R + s w, N' = N + a a^T, fit' = fit + (y - s l)^2 / (1 + q)
        coef = np.concatenate([(sgn * l - y) / (1 + qv) for sgn in signs])
        fit_c = np.tile(fit, len(signs)) + coef**2 * (1 + qv)
        prior_c = np.concatenate([fixed_prior + (q.prior_plus[t] if sgn > 0 else q.prior_minus[t]) for sgn in signs])
        exact_before = exact
        if last:
            Ninv, exact = q.Ninv, True
        elif exact and since_refresh + 1 < REFRESH_LEVELS:
            Ninv = Ninv - np.outer(u, u) / (1 + qv)
            Au_all = A @ u
            NA -= np.outer(u, Au_all / (1 + qv))
            qv_all -= Au_all**2 / (1 + qv)
            since_refresh += 1
        else:  # exactly, now and then: the rank-one updates accumulate rounding
            Ninv, exact = _inv_psd_checked(N_level)
            NA = Ninv @ A.T
            qv_all = np.einsum("in,ni->n", NA, A)
            since_refresh = 0
        R_all = None
        if not exact_before or since_refresh == 0:
            R_all = R[par] + sg[:, None] * w_t
            fit_c = c_level - _quad_rows(R_all, Ninv)
        lb = fit_c + prior_c + free_prior
        nodes += len(lb)
        if last:
            i = int(np.argmin(lb))
            s_i = signs_of(t, int(par[i]), int(sg[i])).astype(float)
            e_i = float(q.energy(s_i[None])[0])
            if e_i < best_e:
                best_e, best_s = e_i, s_i
            break
        lb_ls = lb
        lb = np.maximum(lb, lb_node[par])  # a child's region lies inside its parent's
        # only the children the least-squares bound keeps get cuts, state and R
        c = np.flatnonzero(lb < ub)
        if len(c) < len(lb):
            lb_dropped = min(lb_dropped, float(np.delete(lb, c).min()))
        par, sg, coef, fit_c, prior_c, lb, lb_ls = par[c], sg[c], coef[c], fit_c[c], prior_c[c], lb[c], lb_ls[c]
        if R_all is not None:
            R_all = R_all[c]
        S_c = S[par]
        step = S_c * Au  # a_j^T N^-1 R moves by coef a_j^T N^-1 a_t
        step *= coef[:, None]
        Z_c = Z[par]
        Z_c -= step
        if l > 0:  # the new frame takes the oldest slot
            pos = n_branched % N_CUTS
            ring[pos] = t
            n_branched += 1
            S_c[:, pos] = sg
            Z_c[:, pos] = sg * (tau[t] - (y[par] + coef * qv))
        if R_all is not None:
            Z_c = S_c * (tau[ring] - R_all @ (Ninv @ A[ring].T))
        if n_branched and len(c):  # dominance cuts: each fixed s_j is the best response to beta
            ana = qv_all[ring]  # a_j^T N_L^-1 a_j
            root_inv = np.sqrt(np.where(ana > 0, 1.0 / np.where(ana > 0, ana, 1.0), 0.0))
            worst = np.maximum((Z_c * root_inv).max(axis=1), 0.0)  # the largest slack^2 / a^T N^-1 a
            lb = np.maximum(lb, lb_ls + worst * worst)

        def child_R(ix: np.ndarray, R_all=R_all, R=R, par=par, sg=sg, w_t=w_t) -> np.ndarray:
            """R of the children ix (sorted, so the + children come first); this level's arrays bound."""
            if R_all is not None:
                return R_all[ix]
            out = R[par[ix]]
            n_plus = int(np.searchsorted(-sg[ix], 0))  # sg[ix] is +1 ... +1, -1 ... -1
            out[:n_plus] += w_t
            out[n_plus:] -= w_t
            return out

        keep = lb < ub
        if envelope_steps is not None:
            work = np.flatnonzero(keep)
            if len(work) >= envelope_min_nodes:
                lb[work] = np.maximum(lb[work], _envelope_bounds(
                    q, A, np.flatnonzero(free_mask), N_level, Ninv, child_R(work), lb_ls[work], envelope_steps, ub))
                keep = lb < ub
        if keep.any() and round_every and level % round_every == 0:
            # round the best node: free frames take the sign of their predicted along-ray coordinate
            i = int(np.argmin(np.where(keep, lb, np.inf)))
            s_i = signs_of(t, int(par[i]), int(sg[i]))
            u_i = A @ (Ninv @ child_R(np.array([i]))[0])
            s_try = np.where(s_i != 0, s_i, np.where(u_i >= 0, 1, -1)).astype(float)
            e_try = float(q.energy(s_try[None])[0])
            if e_try < best_e * (1 + ROUND_POLISH_FRACTION):  # close to the incumbent: polish it
                s_try = flip_descent(q, s_try)
                e_try = float(q.energy(s_try[None])[0])
            if e_try < best_e:
                best_e, best_s = e_try, s_try
                keep = lb < best_e - tol()
        if not keep.all():
            lb_dropped = min(lb_dropped, float(lb[~keep].min()))
        k = np.flatnonzero(keep)
        if len(k) > max_nodes:
            capped = True
            part = np.argpartition(lb[k], max_nodes)
            lb_dropped = min(lb_dropped, float(lb[k[part[max_nodes:]]].min()))
            k = np.sort(k[part[:max_nodes]])
        R = child_R(k)
        fit, Z, S, fixed_prior, lb_node = fit_c[k], Z_c[k], S_c[k], prior_c[k], lb[k]
        hist.append((int(t), par[k], sg[k]))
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
    max_nodes: int = 1 << 16,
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
            ``envelope_steps`` majorise-minimise steps): stronger at depth but dearer per node, so
            least squares is the default.
    """
    if bound not in ("least_squares", "envelope"):
        raise ValueError(f"bound must be 'least_squares' or 'envelope', not {bound!r}")
    t0 = time.perf_counter()
    q, obs = build_quadratic(cand, theta, prior_plus, prior_minus)
    steps = envelope_steps if bound == "envelope" else None
    s, value, lower, nodes, capped = _branch_and_bound(q, min(BEAM, max_nodes), rel_tol, steps, envelope_min_nodes)
    if capped and BEAM < max_nodes:
        s, value, lower, more, capped = _branch_and_bound(
            q, max_nodes, rel_tol, steps, envelope_min_nodes, incumbent=(s, value), round_every=ROUND_EVERY)
        nodes += more
    sign = np.zeros(cand.n_frames, np.int8)
    sign[obs] = s.astype(np.int8)
    return BranchSolution(sign=sign, value=value, lower_bound=lower, nodes=nodes,
                          seconds=time.perf_counter() - t0, capped=capped)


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
