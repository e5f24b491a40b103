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
from artraj.branch import energy, solve_branches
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


def _row_vs_scip(n_frames: int, moving: bool, rng: np.random.Generator) -> str:
    from artraj.branch_scip import solve_branches_scip

    cand, _ = limb_scene(n_frames, rng, moving=moving)
    theta = dct_basis(n_frames, _k_for(n_frames))
    ours = solve_branches(cand, theta)
    scip = solve_branches_scip(cand, theta)
    same = abs(ours.value - scip.value) <= 1e-6 * abs(scip.value)
    return (
        f"| {n_frames} | {theta.shape[1]} | {'orbit' if moving else 'fixed'} | {ours.value:.9g} | {scip.value:.9g} "
        f"| {scip.dual_bound:.9g} | {'yes' if same else 'NO'} | {ours.certified()} | {ours.seconds:.4f} "
        f"| {scip.seconds:.3f} | {scip.seconds / ours.seconds:.0f}x |"
    )


def _row_ours(n_frames: int, k: int, moving: bool, rng: np.random.Generator, max_nodes: int) -> str:
    cand, rel = limb_scene(n_frames, rng, moving=moving)
    theta = dct_basis(n_frames, k)
    sol = solve_branches(cand, theta, max_nodes=max_nodes)
    truth = np.where(np.einsum("fi,fi->f", rel - cand.mid, cand.ray) >= 0, 1, -1)
    agree = float(np.mean(sol.sign[cand.observed] == truth[cand.observed]))
    return (
        f"| {n_frames} | {k} | {'orbit' if moving else 'fixed'} | {sol.seconds:.3f} | {sol.gap / sol.value:.2e} "
        f"| {sol.nodes} | {sol.certified()} | {agree:.2f} | {energy(cand, theta, truth) / sol.value:.4f} |"
    )


def run(quick: bool) -> str:
    """Markdown report: ours against SCIP (F = 20..60) and ours alone (F = 100..1000)."""
    seed = 2011
    rng = np.random.default_rng(seed)
    t0 = time.perf_counter()
    lines = [
        "# Branch program (eq. 10-12): artraj B&B vs SCIP",
        "",
        f"Seed {seed} (numpy default_rng, instances drawn in table order); {FPS:.0f} fps, limb 0.3 m, "
        f"parent walking 0.5 m/s, limb swing 0.1-0.5 Hz, camera 4 m away (fixed, or orbiting 90 deg), "
        f"ray noise 2 px at f = {FOCAL_PX:.0f} px, no priors. Default solver settings "
        "(rel_tol = 1e-7; max_nodes = 16384 live nodes per level, 4096 in the long-sequence table "
        f"of the quick report){' [quick report]' if quick else ''}.",
        "",
        "## Against SCIP (K = max(4, F/20))",
        "",
        "| F | K | camera | ours E | SCIP E | SCIP dual bound | equal | ours certified | ours s | SCIP s | ratio |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for n_frames in (20,) if quick else (20, 30, 40, 50, 60):
        for moving in (True, False):
            lines.append(_row_vs_scip(n_frames, moving, rng))
    lines += [
        "",
        "## Ours alone",
        "",
        "gap = (value - lower bound) / value; agree = fraction of frames whose sign matches the ground truth; "
        "E(truth)/E* >= 1 because the optimum is exact.",
        "",
        "| F | K | camera | s | gap | nodes | certified | agree | E(truth)/E* |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    max_nodes = 1 << 12 if quick else 1 << 14
    sizes = [(100, 5), (150, 7), (300, 10)] if quick else [
        (100, 5), (150, 7), (300, 5), (300, 10), (300, 15), (600, 20), (600, 30), (1000, 33), (1000, 50)
    ]
    for n_frames, k in sizes:
        for moving in (True, False):
            lines.append(_row_ours(n_frames, k, moving, rng, max_nodes))
    lines += ["", f"Total wall time {time.perf_counter() - t0:.1f} s."]
    return "\n".join(lines)


if __name__ == "__main__":
    import sys

    print(run(quick="--quick" in sys.argv))
