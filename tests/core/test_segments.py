"""The segment program: segmentation at grazes, exact chain optimum, priors decide a mirrored limb."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from artraj.core.basis import dct_basis
from artraj.core.branch import BranchSolution, certified, solve_branches
from artraj.core.candidates import Candidates, ray_sphere_candidates
from artraj.core.segments import _chain_viterbi, decisive_segments, solve_segments

LENGTH_M = 0.3


def swing(n_frames: int, rng: np.random.Generator, noise_rad: float = 0.0):
    """A limb swinging in the plane facing a camera 4 m away: it crosses the camera ray twice."""
    t = np.linspace(0.0, 1.0, n_frames)
    parent = np.zeros((n_frames, 3))
    a = 1.2 * np.sin(2 * np.pi * 1.0 * t + 0.3)  # swing towards and away from the camera
    rel = LENGTH_M * np.stack([0.2 * np.ones(n_frames), -np.cos(a), np.sin(a)], axis=1)
    rel *= LENGTH_M / np.linalg.norm(rel, axis=1, keepdims=True)
    centers = np.tile([0.0, 0.0, 4.0], (n_frames, 1))
    rays = rel - centers + noise_rad * 4.0 * rng.normal(size=(n_frames, 3))
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    cand = ray_sphere_candidates(centers, rays, parent, LENGTH_M)
    truth = np.where(np.einsum("fi,fi->f", rel - cand.mid, cand.ray) >= 0, 1, -1)
    return cand, rel, truth


@pytest.mark.parametrize("seed", range(5))
def test_chain_viterbi_is_exact(seed):
    rng = np.random.default_rng(seed)
    S = 9
    U, P = rng.normal(size=(S, 2)), rng.normal(size=(S - 1, 2, 2))
    x, value, margin = _chain_viterbi(U, P)
    best = min(
        (sum(U[g, c[g]] for g in range(S)) + sum(P[g, c[g], c[g + 1]] for g in range(S - 1)), c)
        for c in itertools.product((0, 1), repeat=S)
    )
    assert value == pytest.approx(best[0], abs=1e-12)
    assert tuple(x) == best[1]
    # the min-marginal gap of each node is the cost of forcing it to the other state
    for g in range(S):
        forced = min(
            sum(U[h, c[h]] for h in range(S)) + sum(P[h, c[h], c[h + 1]] for h in range(S - 1))
            for c in itertools.product((0, 1), repeat=S) if c[g] != x[g]
        )
        assert margin[g] == pytest.approx(forced - value, abs=1e-12)


def test_segments_break_only_at_grazes():
    cand, _, truth = swing(120, np.random.default_rng(0))
    segs = decisive_segments(cand, 0.2 * LENGTH_M)
    assert 2 <= len(segs) <= 4
    for a, b in segs:  # the true sign is constant inside every segment
        assert len(set(truth[a:b].tolist())) == 1
    # an unseen frame may hide a graze: it splits its segment, and the chain links the halves
    rays = cand.ray.copy()
    a, b = max(segs, key=lambda s: s[1] - s[0])
    rays[(a + b) // 2] = np.nan
    cand2 = ray_sphere_candidates(np.tile([0.0, 0.0, 4.0], (len(rays), 1)), rays, np.zeros_like(rays), LENGTH_M)
    assert len(decisive_segments(cand2, 0.2 * LENGTH_M)) == len(segs) + 1
    sol = solve_segments(cand2, 12, radius_m=LENGTH_M)
    seen = cand2.observed
    agree = np.mean(sol.sign[seen] == truth[seen])
    assert max(agree, 1 - agree) > 0.95  # right up to the global mirror, which no prior fixes here


def test_prior_on_one_segment_decides_and_noise_free_recovers_truth():
    cand, rel, truth = swing(120, np.random.default_rng(1), noise_rad=0.0)
    # the wrong candidate pays in a few frames of the first segment only
    pp, pm = np.zeros(120), np.zeros(120)
    seg0 = decisive_segments(cand, 0.2 * LENGTH_M)[0]
    frames = np.arange(seg0[0], seg0[0] + 3)
    wrong_plus = truth[frames] < 0
    pp[frames[wrong_plus]] = 1.0
    pm[frames[~wrong_plus]] = 1.0
    sol = solve_segments(cand, 12, pp, pm, radius_m=LENGTH_M)
    assert sol.certified() and sol.lower_bound == sol.value
    decided = np.zeros(120, bool)
    for a, b in sol.segments:
        decided[a:b] = True
    assert np.all(sol.sign[decided] == truth[decided])
    err = np.linalg.norm(cand.points(sol.sign) - rel, axis=1)
    assert err[decided].max() < 1e-6
    # grazing frames between segments follow the smooth fit: nearly all on the right side
    rest = ~decided
    assert np.mean(sol.sign[rest] == truth[rest]) >= 0.8


def test_a_segment_whose_priors_want_two_signs_is_split_at_its_dip():
    """A crossing that does not graze (l_t dips to 0.25 r, as around a parent a few cm off) leaves
    one segment holding both signs; the priors on each part split it at the dip, and the chain
    then follows them on both sides."""
    F = 40
    t = np.arange(F)
    half = LENGTH_M * (0.25 + 0.6 * np.abs(t - 20) / 20)  # one dip at frame 20, never below tau
    ray = np.tile([0.0, 0.0, -1.0], (F, 1))
    mid = np.tile([0.0, -np.sqrt(LENGTH_M**2 - half.min() ** 2), 0.0], (F, 1))
    truth = np.where(t < 20, 1, -1)
    cand = Candidates(
        mid=mid, ray=ray, half=half, observed=np.ones(F, bool), missed=np.zeros(F, bool),
        radius_needed=np.linalg.norm(mid, axis=1))
    assert decisive_segments(cand, 0.2 * LENGTH_M) == [(0, F)]
    pp, pm = np.zeros(F), np.zeros(F)
    pp[25:30], pm[8:13] = 1.0, 1.0  # the wrong sign pays in a few frames on each side
    split = solve_segments(cand, 4, pp, pm, radius_m=LENGTH_M)
    assert split.segments == [(0, 20), (21, F)]
    assert np.all(split.sign[:20] == truth[:20]) and np.all(split.sign[21:] == truth[21:])
    whole = solve_segments(cand, 4, pp, pm, radius_m=LENGTH_M, conflict_gain=None)
    assert whole.segments == [(0, F)] and np.mean(whole.sign == truth) < 0.6
    # priors that agree on one sign leave the segment whole
    agree = solve_segments(cand, 4, pp, np.zeros(F), radius_m=LENGTH_M)
    assert agree.segments == [(0, F)]


def test_both_programs_return_a_branch_solution_with_one_certificate():
    """The limb stage reads either program's answer the same way: sign, value, bound, certificate."""
    cand, _, _ = swing(40, np.random.default_rng(0), noise_rad=0.002)
    seg = solve_segments(cand, 4, radius_m=LENGTH_M)
    frames = solve_branches(cand, dct_basis(40, 4))
    for sol in (seg, frames):
        assert isinstance(sol, BranchSolution)
        assert sol.sign.shape == (40,) and sol.certified() == certified(sol.value, sol.lower_bound)
        assert sol.certified() and sol.gap == pytest.approx(0.0, abs=1e-9 * max(sol.value, 1.0))
    assert seg.nodes == len(seg.segments) and not seg.capped
    assert not certified(1.0, 1.0 - 1e-5) and certified(1.0, 1.0 - 1e-7)
