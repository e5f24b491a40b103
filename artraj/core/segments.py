"""The branch choice by segments: one binary per stretch between grazing frames.

The true limb can only pass from one intersection to the other where the ray
grazes the sphere (``l_t = 0``): ``l_t`` is continuous in time, so between two
grazes the sign is constant. Frames whose half chord is large (``l_t >= tau``)
therefore split into *decisive segments*, each carrying one binary; frames in
between (grazing, missed or unseen) hardly depend on the sign (both candidates
lie within ``tau`` of each other) and are filled in afterwards. A segment whose
priors want both signs in two parts is split at the dip of ``l_t`` between them
(:func:`split_conflicts`): around a reconstructed parent a true crossing need
not graze.

The program over the segment signs ``sigma_g`` is a chain:

    E(sigma) = sum_g U_g(sigma_g) + sum_g P_g(sigma_g, sigma_g+1)

* ``U_g``: the segment's prior costs (see :mod:`artraj.core.priors`), in m^2, plus
  optionally (``smooth_weight``) the part of its trajectory outside a DCT basis
  of the global basis' cut-off frequency (eq. 10 restricted to the segment).
  Off by default: inside one segment both mirror images are about equally
  smooth, and the term lowered the share of frames on the right branch
  (docs/tuning-log.md).
* ``P_g``: how smoothly the trajectory crosses the graze between g and g+1:
  the residual of a low-order polynomial in time fitted to the last and first
  frames of the two segments, for each of the four sign pairs, in m^2. A sign
  that should switch at a graze but does not leaves a kink in the along-ray
  coordinate (``|t - t0|`` instead of ``t - t0``).

A chain is solved exactly by dynamic programming (Viterbi), so the returned
value is also the lower bound: the certificate is exact. Compared with the
frame-wise program of :mod:`artraj.core.branch` (2^F sign vectors, a global basis),
this program has 2^S (S segments, typically 3 to 20) and local smoothness,
which follows walking or hopping limbs that a small global basis cannot fit.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .basis import dct_basis, residual_outside_basis
from .branch import BranchSolution
from .candidates import Candidates

#: a frame is decisive when its half chord is at least this fraction of the bone length
TAU_FRACTION = 0.2
#: two runs of decisive frames are one segment across a gap of at most this many frames, all seen
#: with half chords above this fraction of the threshold (a dip of l_t from noise, not a graze)
MERGE_MAX_GAP_FRAMES = 4
MERGE_TAU_LOW_FRACTION = 0.4
#: a segment is split at an interior dip of l_t when its two halves, each on its better sign,
#: pay this much less prior cost (m^2, weighted) than the whole on one sign (None: never split)
CONFLICT_GAIN = 0.01
#: ... and only at a dip below this fraction of the bone length, leaving at least CONFLICT_MIN_FRAMES
#: frames on each side
CONFLICT_MAX_HALF_FRACTION = 0.5
CONFLICT_MIN_FRAMES = 3


@dataclass(frozen=True, kw_only=True)
class SegmentSolution(BranchSolution):
    """Result of the segment program: a :class:`artraj.core.branch.BranchSolution` (``nodes`` = segments;
    ``lower_bound`` equals ``value``, dynamic programming being exact) and the segments.

    Attributes:
        segments: list of (start, stop) frame ranges of the decisive segments.
        segment_sign: (S,) signs chosen per segment.
        margin: (S,) energy increase when segment g alone is flipped and the rest re-optimised
            (min-marginal gap, m^2): how decided each segment is.
    """

    segments: list[tuple[int, int]]
    segment_sign: np.ndarray
    margin: np.ndarray


def decisive_segments(
    cand: Candidates, tau_m: float, tau_low_m: float | None = None, max_gap: int = MERGE_MAX_GAP_FRAMES
) -> list[tuple[int, int]]:
    """Runs [start, stop) of frames that share one sign.

    A run starts as consecutive observed frames with half chord >= tau_m. Two runs are merged
    (with the frames between them) when the gap is at most ``max_gap`` frames, all seen, with
    half chords above ``tau_low_m``: a dip of ``l_t`` from noise, not a graze. A gap with an
    unseen frame always splits (the limb may have crossed the ray there: merging across
    missing frames put true crossings inside segments).
    """
    half = np.nan_to_num(cand.half, nan=0.0)
    tau_low_m = MERGE_TAU_LOW_FRACTION * tau_m if tau_low_m is None else tau_low_m
    ok = cand.observed & (half >= tau_m)
    edges = np.diff(np.concatenate([[0], ok.astype(np.int8), [0]]))
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    runs: list[list[int]] = []
    for a, b in zip(starts.tolist(), stops.tolist()):
        if runs:
            gap = slice(runs[-1][1], a)
            # a dip of l_t that stays above tau_low is noise; an unseen frame may hide a graze
            unsure = ~cand.observed[gap] | (half[gap] < tau_low_m)
            if a - runs[-1][1] <= max_gap and not unsure.any():
                runs[-1][1] = b
                continue
        runs.append([a, b])
    return [(a, b) for a, b in runs]


def split_conflicts(
    cand: Candidates,
    segs: list[tuple[int, int]],
    prior_plus: np.ndarray,
    prior_minus: np.ndarray,
    *,
    min_gain: float = CONFLICT_GAIN,
    max_half_m: float,
    min_frames: int = CONFLICT_MIN_FRAMES,
) -> list[tuple[int, int]]:
    """Split segments whose priors want two signs, at the dip of ``l_t`` that separates them.

    The sign can only change where the ray grazes the sphere of the *true* parent; around a
    reconstructed parent, off by a few centimetres, a true crossing may leave ``l_t`` dipping to
    only 0.1-0.3 of the bone length, above the segments' threshold, so one segment holds both
    signs and pays prior costs on either. Such a segment is split at the interior local minimum
    of ``l_t`` (below ``max_half_m``) that most lowers the priors' cost when each part takes its
    better sign, if by more than ``min_gain``; the parts are split again the same way. The split
    does not choose the signs: the chain does, with the crossing term across the dip (a
    split only lets the chain switch there).
    """
    half = np.nan_to_num(cand.half, nan=0.0)
    seen = cand.observed
    # cumulative prior costs over seen frames: any stretch's cost in O(1)
    cp = np.concatenate([[0.0], np.cumsum(np.where(seen, prior_plus, 0.0))])
    cm = np.concatenate([[0.0], np.cumsum(np.where(seen, prior_minus, 0.0))])

    def cost(a: int, b: int) -> float:
        return min(cp[b] - cp[a], cm[b] - cm[a])

    out: list[tuple[int, int]] = []
    work = list(segs)
    while work:
        a, b = work.pop(0)
        best, cut = cost(a, b) - min_gain, None
        if best > 0:
            inner = np.arange(a + min_frames, b - min_frames)
            h = half[inner]
            dip = seen[inner] & (h <= max_half_m) & (h <= half[inner - 1]) & (h <= half[inner + 1])
            for m in inner[dip].tolist():
                split = cost(a, m) + cost(m + 1, b)
                if split < best:
                    best, cut = split, m
        if cut is None:
            out.append((a, b))
        else:  # the dip frame itself is left between the parts, as a grazing frame is
            work[:0] = [(a, cut), (cut + 1, b)]
    return sorted(out)


def _outside_basis_seen(x: np.ndarray, seen: np.ndarray, k: int) -> float:
    """Squared norm of the part of x (n, 3) outside a k-vector DCT basis over its n frames, fitted
    on the seen rows only."""
    k = min(max(k, 1), int(seen.sum()))
    return residual_outside_basis(x, dct_basis(len(x), k), seen)


def _poly_residual(t: np.ndarray, x: np.ndarray, degree: int) -> float:
    """Squared residual of a least-squares polynomial (per coordinate) through x (n, 3) at times t."""
    degree = min(degree, len(t) - 1)
    tt = (t - t.mean()) / max(np.ptp(t), 1.0)
    V = np.vander(tt, degree + 1)
    coef, *_ = np.linalg.lstsq(V, x, rcond=None)
    r = x - V @ coef
    return float(np.sum(r * r))


def solve_segments(
    cand: Candidates,
    k_global: int,
    prior_plus: np.ndarray | None = None,
    prior_minus: np.ndarray | None = None,
    *,
    tau_fraction: float = TAU_FRACTION,
    radius_m: float | None = None,
    window: int = 6,
    smooth_weight: float = 0.0,
    link_weight: float = 1.0,
    segment_cost: Callable[[np.ndarray, int], float] | None = None,
    conflict_gain: float | None = CONFLICT_GAIN,
) -> SegmentSolution:
    """Choose the branch of every frame through the exact segment chain.

    Args:
        cand: candidates of one limb, F frames.
        k_global: basis size of the whole sequence; segments use the same cut-off frequency.
        prior_plus, prior_minus: (F,) prior costs of each candidate (m^2), zeros when None.
        tau_fraction: a frame is decisive when its half chord is at least this fraction of
            the bone length (``radius_m``; by default the largest distance seen).
        window: frames of each segment used for the crossing term.
        segment_cost: optional ``(frames, sign) -> m^2``, a cost of a whole segment (``frames``
            (F,) bool, its seen frames) on one sign, added to its prior costs: for a cost that is
            not a sum over frames (the child's hinge with one child sign per stretch).
        conflict_gain: see :func:`split_conflicts` (None: segments only at grazes).
    """
    t0 = time.perf_counter()
    F = cand.n_frames
    pp = np.zeros(F) if prior_plus is None else np.asarray(prior_plus, float)
    pm = np.zeros(F) if prior_minus is None else np.asarray(prior_minus, float)
    if radius_m is None:
        radius_m = float(np.nanmax(np.hypot(cand.radius_needed, cand.half)))
    segs = decisive_segments(cand, tau_fraction * radius_m)
    if conflict_gain is not None:
        segs = split_conflicts(cand, segs, pp, pm, min_gain=conflict_gain,
                               max_half_m=CONFLICT_MAX_HALF_FRACTION * radius_m)
    pts = {1: cand.points(np.ones(F)), -1: cand.points(-np.ones(F))}
    signs = (1, -1)
    S = len(segs)
    U = np.zeros((S, 2))
    for g, (a, b) in enumerate(segs):
        kg = int(np.ceil(k_global * (b - a) / F))
        seen = cand.observed[a:b]
        for i, s in enumerate(signs):
            prior = pp[a:b] if s > 0 else pm[a:b]
            U[g, i] = float(np.sum(prior[seen]))
            if segment_cost is not None:
                frames = np.zeros(F, bool)
                frames[a:b] = seen
                U[g, i] += segment_cost(frames, s)
            if smooth_weight > 0:
                U[g, i] += smooth_weight * _outside_basis_seen(pts[s][a:b], seen, kg)
    P = np.zeros((max(S - 1, 0), 2, 2))
    for g in range(S - 1):
        (a0, b0), (a1, b1) = segs[g], segs[g + 1]
        left = np.arange(max(a0, b0 - window), b0)
        right = np.arange(a1, min(b1, a1 + window))
        left, right = left[cand.observed[left]], right[cand.observed[right]]
        t = np.concatenate([left, right]).astype(float)
        degree = 2 if a1 - b0 <= window else 3
        for i, s0 in enumerate(signs):
            for j, s1 in enumerate(signs):
                x = np.concatenate([pts[s0][left], pts[s1][right]])
                P[g, i, j] = link_weight * _poly_residual(t, x, degree)
    sigma, value, margin = _chain_viterbi(U, P)
    seg_sign = np.array([signs[i] for i in sigma], np.int8)
    sign = _fill_frames(cand, segs, seg_sign, pts, k_global)
    return SegmentSolution(sign=sign, value=value, lower_bound=value, nodes=len(segs),
                           seconds=time.perf_counter() - t0, segments=segs, segment_sign=seg_sign, margin=margin)


def _chain_viterbi(U: np.ndarray, P: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
    """Exact minimiser of sum U[g, x_g] + sum P[g, x_g, x_g+1]; also each node's min-marginal gap."""
    S = len(U)
    if S == 0:
        return np.zeros(0, int), 0.0, np.zeros(0)
    fwd = np.zeros((S, 2))
    fwd[0] = U[0]
    back = np.zeros((S, 2), int)
    for g in range(1, S):
        tot = fwd[g - 1][:, None] + P[g - 1]
        back[g] = np.argmin(tot, axis=0)
        fwd[g] = tot.min(axis=0) + U[g]
    bwd = np.zeros((S, 2))
    for g in range(S - 2, -1, -1):
        bwd[g] = (P[g] + (bwd[g + 1] + U[g + 1])[None, :]).min(axis=1)
    x = np.zeros(S, int)
    x[-1] = int(np.argmin(fwd[-1]))
    for g in range(S - 1, 0, -1):
        x[g - 1] = back[g, x[g]]
    value = float(fwd[-1].min())
    marg = fwd + bwd  # min-marginals: best energy with x_g fixed
    margin = np.abs(marg[:, 0] - marg[:, 1])
    return x, value, margin


def _fill_frames(
    cand: Candidates, segs: list[tuple[int, int]], seg_sign: np.ndarray, pts: dict[int, np.ndarray], k_global: int
) -> np.ndarray:
    """Signs of every frame: the segment's inside segments; elsewhere the candidate nearest a
    smooth fit (DCT, ``k_global`` vectors) of the decided frames."""
    F = cand.n_frames
    sign = np.zeros(F, np.int8)
    decided = np.zeros(F, bool)
    for (a, b), s in zip(segs, seg_sign):
        sign[a:b] = np.where(cand.observed[a:b], s, 0)
        decided[a:b] = cand.observed[a:b]
    rest = cand.observed & ~decided
    if not rest.any():
        return sign
    if decided.sum() >= 2:
        rel = np.where(sign[:, None] > 0, pts[1], pts[-1])
        B = dct_basis(F, min(k_global, int(decided.sum())))
        coef, *_ = np.linalg.lstsq(B[decided], rel[decided], rcond=None)
        pred = B @ coef
        dp = np.linalg.norm(pts[1] - pred, axis=1)
        dm = np.linalg.norm(pts[-1] - pred, axis=1)
        sign[rest] = np.where(dp[rest] <= dm[rest], 1, -1)
    else:
        sign[rest] = 1
    return sign
