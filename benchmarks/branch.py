"""Benchmark of the branch program (eq. 10-12): artraj's solver against SCIP.

Instances are synthetic limbs at 30 fps: a parent joint walking at ~0.5 m/s,
a 0.3 m limb swinging smoothly (sums of sines at 0.1-0.5 Hz), seen by a
camera 4 m away that is stationary or orbits 90 degrees over the sequence,
with ray noise of ``noise_px`` pixels at a 1000 px focal length.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from artraj.basis import dct_basis
from artraj.branch import ENVELOPE_MIN_NODES, energy, solve_branches
from artraj.candidates import Candidates, ray_sphere_candidates

FPS = 30.0
FOCAL_PX = 1000.0


@dataclass(frozen=True)
class Instance:
    cand: Candidates
    theta: np.ndarray
    rel_true_m: np.ndarray  # (F, 3) true limb vector
    label: str


def limb_scene(
    n_frames: int,
    rng: np.random.Generator,
    *,
    moving: bool = True,
    noise_px: float = 2.0,
    length_m: float = 0.3,
) -> tuple[Candidates, np.ndarray]:
    """Candidates of one synthetic limb and its true parent-relative vector (F, 3)."""
    t_s = np.arange(n_frames) / FPS
    freq = rng.uniform(0.1, 0.5, 3)
    phase = rng.uniform(0, 2 * np.pi, 3)
    parent_world = np.stack(
        [0.5 * t_s - 0.25 * t_s.mean(), 1.0 + 0.03 * np.sin(2 * np.pi * 1.8 * t_s), 0.1 * np.sin(0.3 * t_s)], axis=1
    )
    yaw = 0.9 * np.sin(2 * np.pi * freq[0] * t_s + phase[0]) + 0.4 * np.sin(2 * np.pi * freq[1] * t_s + phase[1])
    pitch = 0.6 * np.sin(2 * np.pi * freq[2] * t_s + phase[2]) - 0.3
    rel = length_m * np.stack([np.sin(yaw) * np.cos(pitch), np.sin(pitch), np.cos(yaw) * np.cos(pitch)], axis=1)
    point_world = parent_world + rel
    if moving:
        phi = np.linspace(-np.pi / 4, np.pi / 4, n_frames)
    else:
        phi = np.zeros(n_frames)
    centre = parent_world.mean(axis=0)
    centers_world = centre + np.stack([4 * np.sin(phi), 0.5 * np.ones(n_frames), 4 * np.cos(phi)], axis=1)
    rays = point_world - centers_world
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    rays += (noise_px / FOCAL_PX) * rng.normal(size=rays.shape)
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    return ray_sphere_candidates(centers_world, rays, parent_world, length_m), rel


def _k_for(n_frames: int) -> int:
    return max(4, n_frames // 20)


def _row_vs_scip(task: tuple[Candidates, np.ndarray, bool]) -> str:
    from artraj.branch_scip import solve_branches_scip

    cand, _, moving = task
    n_frames = cand.n_frames
    theta = dct_basis(n_frames, _k_for(n_frames))
    ours = solve_branches(cand, theta)
    scip = solve_branches_scip(cand, theta)
    same = abs(ours.value - scip.value) <= 1e-6 * abs(scip.value)
    return (
        f"| {n_frames} | {theta.shape[1]} | {'orbit' if moving else 'fixed'} | {ours.value:.9g} | {scip.value:.9g} "
        f"| {scip.dual_bound:.9g} | {'yes' if same else 'NO'} | {ours.certified()} | {ours.seconds:.4f} "
        f"| {scip.seconds:.3f} | {scip.seconds / ours.seconds:.0f}x |"
    )


def _row_ours(task: tuple[Candidates, np.ndarray, bool, int, int], bound: str = "least_squares") -> str:
    cand, rel, moving, k, max_nodes = task
    n_frames = cand.n_frames
    theta = dct_basis(n_frames, k)
    sol = solve_branches(cand, theta, max_nodes=max_nodes, bound=bound)
    truth = np.where(np.einsum("fi,fi->f", rel - cand.mid, cand.ray) >= 0, 1, -1)
    agree = float(np.mean(sol.sign[cand.observed] == truth[cand.observed]))
    return (
        f"| {n_frames} | {k} | {'orbit' if moving else 'fixed'} | {sol.seconds:.3f} | {sol.gap / sol.value:.2e} "
        f"| {sol.nodes} | {sol.certified()} | {agree:.2f} | {energy(cand, theta, truth) / sol.value:.4f} "
        f"| {max_nodes} |"
    )


#: live nodes per level: the solver's default; the quick report uses a sixteenth throughout
MAX_NODES, MAX_NODES_QUICK = 1 << 16, 1 << 12
#: F >= LONG_F keeps MAX_NODES_LONG live nodes per level: a cap on time. Every such instance hit the
#: default cap of the time, 16384, too (gap 0.3-0.6 after 20-140 s each, 480 s in all); a quarter of
#: those nodes bounds each at about a quarter of the time, and its gap and time are reported as they come out
LONG_F, MAX_NODES_LONG = 600, 1 << 12
#: the envelope-bound table covers the instances up to this F (beyond it each costs minutes)
ENVELOPE_MAX_F = 300


def _scip_sizes(quick: bool) -> tuple[int, ...]:
    return (20,) if quick else (20, 30, 40, 50, 60)


def _ours_sizes(quick: bool) -> list[tuple[int, int]]:
    if quick:
        return [(100, 5), (150, 7), (300, 10)]
    return [(100, 5), (150, 7), (300, 5), (300, 10), (300, 15), (600, 20), (600, 30), (1000, 33), (1000, 50)]


def _node_cap(n_frames: int, quick: bool) -> int:
    if quick:
        return MAX_NODES_QUICK
    return MAX_NODES_LONG if n_frames >= LONG_F else MAX_NODES


def run(quick: bool, jobs: int = 1) -> str:
    """Markdown report: ours against SCIP (F = 20..60) and ours alone (F = 100..1000).

    The instances are drawn from one generator in table order, here, before any is solved; the
    solves then run on ``jobs`` processes (pipeline.bench_pool), so the rows are those of a serial
    run except for the times.
    """
    from .bench_pool import pool_map

    seed = 2011
    rng = np.random.default_rng(seed)
    t0 = time.perf_counter()
    scip_tasks = []
    for n_frames in _scip_sizes(quick):
        for moving in (True, False):
            cand, rel = limb_scene(n_frames, rng, moving=moving)
            scip_tasks.append((cand, rel, moving))
    ours_tasks = []
    for n_frames, k in _ours_sizes(quick):
        for moving in (True, False):
            cand, rel = limb_scene(n_frames, rng, moving=moving)
            ours_tasks.append((cand, rel, moving, k, _node_cap(n_frames, quick)))
    # one pool for both tables, the long sequences first (their cost grows with F and the node cap)
    env_of = [i for i, t in enumerate(ours_tasks) if t[0].n_frames <= ENVELOPE_MAX_F]
    tasks = ([("scip", t) for t in scip_tasks] + [("ours", t) for t in ours_tasks]
             + [("envelope", ours_tasks[i]) for i in env_of])
    rows = pool_map(_row, tasks, jobs, cost=_row_cost)
    n_ours = len(scip_tasks) + len(ours_tasks)
    env_rows = rows[n_ours:]
    env_cert = sum("| True |" in r for r in env_rows)
    ls_cert = sum("| True |" in rows[len(scip_tasks) + i] for i in env_of)
    caps = (f"{MAX_NODES_QUICK} throughout in this quick report" if quick else
            f"{MAX_NODES} up to F = {LONG_F - 1}, {MAX_NODES_LONG} from F = {LONG_F} (a cap on time: see below)")
    lines = [
        "# Branch program (eq. 10-12): artraj B&B vs SCIP",
        "",
        f"Seed {seed} (numpy default_rng, instances drawn in table order); {FPS:.0f} fps, limb 0.3 m, "
        f"parent walking 0.5 m/s, limb swing 0.1-0.5 Hz, camera 4 m away (fixed, or orbiting 90 deg), "
        f"ray noise 2 px at f = {FOCAL_PX:.0f} px, no priors. Default solver settings "
        f"(rel_tol = 1e-7; max_nodes = {MAX_NODES} live nodes per level against SCIP; in the long-sequence "
        f"table the node cap column says which: {caps}). "
        f"Solves on {jobs} worker process{'es' if jobs > 1 else ''} (`--jobs`), each instance on one core; "
        "times are each solve's own wall clock.",
        "",
        "## Against SCIP (K = max(4, F/20))",
        "",
        "| F | K | camera | ours E | SCIP E | SCIP dual bound | equal | ours certified | ours s | SCIP s | ratio |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
        *rows[:len(scip_tasks)],
        "",
        "## Ours alone",
        "",
        "gap = (value - lower bound) / value; agree = fraction of frames whose sign matches the ground truth; "
        "E(truth)/E* >= 1 when the optimum is certified (gap 0); node cap = live nodes kept per level "
        "(`max_nodes`; the worst-bounded beyond it are dropped and their bound caps the certificate).",
        "",
        "| F | K | camera | s | gap | nodes | certified | agree | E(truth)/E* | node cap |",
        "|---|---|---|---|---|---|---|---|---|---|",
        *rows[len(scip_tasks):n_ours],
        "",
        f"## Envelope bound (F <= {ENVELOPE_MAX_F})",
        "",
        "The same instances with `solve_branches(..., bound=\"envelope\")`: the free frames' along-ray terms "
        f"enter the bound as their convex envelope (`artraj/branch.py`), on levels with at least {ENVELOPE_MIN_NODES} "
        "live nodes.",
        "",
        "| F | K | camera | s | gap | nodes | certified | agree | E(truth)/E* | node cap |",
        "|---|---|---|---|---|---|---|---|---|---|",
        *env_rows,
        "",
        f"Certified: {env_cert} of {len(env_rows)} with the envelope bound, {ls_cert} of {len(env_rows)} with "
        "least squares alone (the default).",
    ]
    if not quick:
        lines += ["", f"Node cap for F >= {LONG_F}: {MAX_NODES_LONG} instead of {MAX_NODES}, to bound the time. "
                  f"With 16384 (the default then; the full run of 2026-12-13 at commit 24caba7) every one of these instances hit "
                  "the cap as well, with gaps of 0.3 to 0.6, after 20 to 140 s each: 480 s of that section's 545 s. With a quarter of the nodes the time per "
                  "instance falls about fourfold and the gap is what this cap leaves, reported as is."]
    lines += ["", f"Total wall time {time.perf_counter() - t0:.1f} s."]
    return "\n".join(lines)


def _row(task: tuple[str, tuple]) -> str:
    kind, args = task
    if kind == "scip":
        return _row_vs_scip(args)
    return _row_ours(args, "envelope" if kind == "envelope" else "least_squares")


def _row_cost(task: tuple[str, tuple]) -> float:
    kind, args = task
    # the B&B's time grows about as F x K x node cap (1 s per ~8e6 of it here); SCIP's about as F^2
    if kind == "scip":
        return 1e4 * args[0].n_frames ** 2
    cand, _, _, k, max_nodes = args
    # the envelope bound costs about another F per node on its levels
    return float(cand.n_frames * k * max_nodes) * (cand.n_frames / 30 if kind == "envelope" else 1.0)


if __name__ == "__main__":
    import sys

    from .bench_pool import default_jobs

    print(run(quick="--quick" in sys.argv, jobs=default_jobs()))
