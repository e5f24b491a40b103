"""Branch program (eq. 10-12): exact against brute force and SCIP, certificate, fast mode, tangent frames."""

from __future__ import annotations

import numpy as np
import pytest

from artraj.core import branch
from artraj.core.basis import dct_basis
from artraj.core.branch import energy, solve_branches, solve_brute_force
from artraj.core.candidates import Candidates, ray_sphere_candidates

LENGTH_M = 0.3


def limb_candidates(
    n_frames: int, rng: np.random.Generator, *, moving: bool, noise_rad: float = 0.003, n_missing: int = 0
) -> Candidates:
    """A 0.3 m limb swinging around a walking parent, seen from 4 m; missing frames are NaN rays."""
    t = np.linspace(0.0, 1.0, n_frames)
    parent_world = np.stack([1.5 * t, 1.0 + 0.05 * np.sin(6 * t), 0.3 * t], axis=1)
    a, b = 0.8 * np.sin(2 * np.pi * 1.3 * t + rng.uniform(0, 6)) + 0.3, 0.5 * np.cos(2 * np.pi * 0.7 * t)
    rel = LENGTH_M * np.stack([np.sin(a) * np.cos(b), -np.cos(a) * np.cos(b), np.sin(b)], axis=1)
    phi = np.pi / 2 * t - np.pi / 4 if moving else np.zeros(n_frames)
    centers_world = np.stack([0.75 + 4 * np.sin(phi), 1.5 * np.ones(n_frames), 4 * np.cos(phi)], axis=1)
    rays = parent_world + rel - centers_world + noise_rad * 4.0 * rng.normal(size=(n_frames, 3))
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    rays[rng.choice(n_frames, n_missing, replace=False)] = np.nan
    return ray_sphere_candidates(centers_world, rays, parent_world, LENGTH_M)


def random_priors(n_frames: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    return rng.uniform(0, 2e-3, n_frames), rng.uniform(0, 2e-3, n_frames)


CASES = [(seed, moving, priors, missing) for seed in range(3) for moving in (True, False) for priors in (False, True) for missing in (0, 3)]


@pytest.fixture(params=["default", "small"])
def solver_knobs(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> str:
    """The solver as shipped, and with knobs so small that at F = 16 every path runs: the capped
    first pass and the second from its incumbent, exact refreshes between rank-one updates, the
    cut window sliding, rounding at every level."""
    if request.param == "small":
        monkeypatch.setattr(branch, "BEAM", 2)
        monkeypatch.setattr(branch, "REFRESH_LEVELS", 3)
        monkeypatch.setattr(branch, "N_CUTS", 2)
        monkeypatch.setattr(branch, "ROUND_EVERY", 1)
        monkeypatch.setattr(branch, "CHOICE_SAMPLE", 3)
    return request.param


@pytest.mark.parametrize(("seed", "moving", "with_priors", "n_missing"), CASES)
@pytest.mark.parametrize("bound", ["least_squares", "envelope"])
def test_matches_brute_force(
    seed: int, moving: bool, with_priors: bool, n_missing: int, bound: str, solver_knobs: str
) -> None:
    # with the envelope bound on every level (envelope_min_nodes=1): a bound above some node's
    # true minimum would prune the optimum, and the value would exceed the brute force's
    rng = np.random.default_rng(seed)
    n_frames = 16
    cand = limb_candidates(n_frames, rng, moving=moving, n_missing=n_missing)
    theta = dct_basis(n_frames, 4)
    pp, pm = random_priors(n_frames, rng) if with_priors else (None, None)
    sign_bf, e_bf = solve_brute_force(cand, theta, pp, pm)
    sol = solve_branches(cand, theta, pp, pm, bound=bound, envelope_min_nodes=1)
    assert sol.value == pytest.approx(e_bf, rel=1e-9, abs=1e-15)
    assert energy(cand, theta, sol.sign, pp, pm) == pytest.approx(sol.value, rel=1e-12, abs=1e-15)
    assert sol.lower_bound <= sol.value + 1e-15
    assert sol.certified() and not sol.capped
    assert np.all(sol.sign[~cand.observed] == 0)


def test_f300_certified_with_either_bound() -> None:
    # the branch benchmark's F = 300, K = 5 stationary-camera instance: the solver of 2026-12-13
    # (a fixed branching order, one pass) hit the node cap there with a gap of 5%; the level-wise
    # strong branching certifies it with the least-squares bound, and the envelope bound agrees
    from benchmarks.branch import limb_scene, ours_sizes, scip_sizes

    rng = np.random.default_rng(2011)
    for n in scip_sizes(False):  # draw the instances in the benchmark's order
        for mv in (True, False):
            limb_scene(n, rng, moving=mv)
    for n, _ in ours_sizes(False)[:2]:
        for mv in (True, False):
            limb_scene(n, rng, moving=mv)
    limb_scene(300, rng, moving=True)
    cand, _ = limb_scene(300, rng, moving=False)
    theta = dct_basis(300, 5)
    ls = solve_branches(cand, theta)
    env = solve_branches(cand, theta, bound="envelope")
    assert ls.certified() and not ls.capped
    assert env.certified() and not env.capped
    assert env.value == pytest.approx(ls.value, rel=1e-7)
    # fast mode on the same instance: a gap, reported, around the certified optimum
    fast = solve_branches(cand, theta, max_nodes=256)
    assert fast.capped and fast.gap > 1e-4 * fast.value
    assert fast.lower_bound <= ls.value * (1 + 1e-7) <= fast.value * (1 + 1e-7)
    with pytest.raises(ValueError, match="bound must be"):
        solve_branches(cand, theta, bound="sdp")


@pytest.mark.parametrize(("n_frames", "moving", "with_priors"), [(20, True, False), (30, False, True), (40, True, True)])
def test_matches_scip(n_frames: int, moving: bool, with_priors: bool) -> None:
    pytest.importorskip("pyscipopt")
    from artraj.core.branch_scip import solve_branches_scip

    rng = np.random.default_rng(10 + n_frames)
    cand = limb_candidates(n_frames, rng, moving=moving, n_missing=2)
    theta = dct_basis(n_frames, 4)
    pp, pm = random_priors(n_frames, rng) if with_priors else (None, None)
    ours = solve_branches(cand, theta, pp, pm)
    scip = solve_branches_scip(cand, theta, pp, pm)
    assert ours.value == pytest.approx(scip.value, rel=1e-6)
    assert ours.certified()
    # SCIP's own dual bound must not exceed our certified optimum (up to its tolerances)
    assert scip.dual_bound <= ours.value * (1 + 1e-4)


@pytest.mark.parametrize("moving", [True, False])
def test_certificate_long_sequence(moving: bool) -> None:
    rng = np.random.default_rng(7)
    n_frames = 150
    cand = limb_candidates(n_frames, rng, moving=moving, noise_rad=0.002)
    theta = dct_basis(n_frames, 6)
    sol = solve_branches(cand, theta)
    assert sol.lower_bound <= sol.value
    assert sol.certified(1e-6)
    assert not sol.capped


def test_fast_mode_reports_gap() -> None:
    rng = np.random.default_rng(3)
    n_frames = 150
    cand = limb_candidates(n_frames, rng, moving=True, noise_rad=0.002)
    theta = dct_basis(n_frames, 8)
    full = solve_branches(cand, theta)
    assert full.certified()
    sol = solve_branches(cand, theta, max_nodes=2)
    assert sol.capped
    assert sol.gap > 0
    # a valid bound below the optimum, and a feasible value above it
    assert sol.lower_bound <= full.value * (1 + 1e-9) <= sol.value * (1 + 2e-9)
    assert sol.gap == pytest.approx(max(sol.value - sol.lower_bound, 0.0))
    assert energy(cand, theta, sol.sign) == pytest.approx(sol.value, rel=1e-12)


def test_tangent_frame() -> None:
    """A ray that misses the sphere gives l = 0: either sign is the same point, the cheaper prior wins."""
    rng = np.random.default_rng(5)
    n_frames = 12
    cand = limb_candidates(n_frames, rng, moving=True)
    half = cand.half.copy()
    half[4] = 0.0
    cand = Candidates(cand.mid, cand.ray, half, cand.observed, cand.missed, cand.radius_needed)
    theta = dct_basis(n_frames, 4)
    pp, pm = np.zeros(n_frames), np.zeros(n_frames)
    pp[4] = 1e-3  # the far candidate costs more: the near one (-1) must be picked
    sign_bf, e_bf = solve_brute_force(cand, theta, pp, pm)
    sol = solve_branches(cand, theta, pp, pm)
    assert sol.value == pytest.approx(e_bf, rel=1e-9)
    assert sol.sign[4] == -1
    assert sol.certified()
