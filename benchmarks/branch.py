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

from artraj.core.basis import dct_basis
from artraj.core.branch import ENVELOPE_MIN_NODES, energy, solve_branches
from artraj.core.candidates import Candidates, ray_sphere_candidates

from .output import Output
from .pool import pool_map
from .registry import Settings

FPS = 30.0
#: the instances' generator seed (fixed: the tables are comparable from run to run)
SEED = 2011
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


def _record_vs_scip(task: tuple[Candidates, np.ndarray, bool]) -> dict:
    from artraj.core.branch_scip import solve_branches_scip

    cand, _, moving = task
    n_frames = cand.n_frames
    theta = dct_basis(n_frames, _k_for(n_frames))
    ours = solve_branches(cand, theta)
    scip = solve_branches_scip(cand, theta)
    return {"F": n_frames, "K": theta.shape[1], "camera": "orbit" if moving else "fixed",
            "ours_e": float(ours.value), "scip_e": float(scip.value), "scip_dual": float(scip.dual_bound),
            "equal": bool(abs(ours.value - scip.value) <= 1e-6 * abs(scip.value)),
            "certified": bool(ours.certified()), "ours_s": ours.seconds, "scip_s": scip.seconds}


def _record_ours(task: tuple[Candidates, np.ndarray, bool, int, int], bound: str = "least_squares") -> dict:
    cand, rel, moving, k, max_nodes = task
    n_frames = cand.n_frames
    theta = dct_basis(n_frames, k)
    sol = solve_branches(cand, theta, max_nodes=max_nodes, bound=bound)
    truth = np.where(np.einsum("fi,fi->f", rel - cand.mid, cand.ray) >= 0, 1, -1)
    return {"F": n_frames, "K": k, "camera": "orbit" if moving else "fixed", "s": sol.seconds,
            "gap": float(sol.gap / sol.value), "nodes": int(sol.nodes), "certified": bool(sol.certified()),
            "agree": float(np.mean(sol.sign[cand.observed] == truth[cand.observed])),
            "e_truth_ratio": float(energy(cand, theta, truth) / sol.value), "cap": max_nodes}


#: live nodes per level: the solver's default; the quick report uses a sixteenth throughout
MAX_NODES, MAX_NODES_QUICK = 1 << 16, 1 << 12
#: F >= LONG_F keeps MAX_NODES_LONG live nodes per level: a cap on time. Every such instance hit the
#: default cap of the time, 16384, too (gap 0.3-0.6 after 20-140 s each, 480 s in all); a quarter of
#: those nodes bounds each at about a quarter of the time, and its gap and time are reported as they come out
LONG_F, MAX_NODES_LONG = 600, 1 << 12
#: the envelope-bound table covers the instances up to this F (beyond it each costs minutes)
ENVELOPE_MAX_F = 300


def scip_sizes(quick: bool) -> tuple[int, ...]:
    return (20,) if quick else (20, 30, 40, 50, 60)


def ours_sizes(quick: bool) -> list[tuple[int, int]]:
    if quick:
        return [(100, 5), (150, 7), (300, 10)]
    return [(100, 5), (150, 7), (300, 5), (300, 10), (300, 15), (600, 20), (600, 30), (1000, 33), (1000, 50)]


def _node_cap(n_frames: int, quick: bool) -> int:
    if quick:
        return MAX_NODES_QUICK
    return MAX_NODES_LONG if n_frames >= LONG_F else MAX_NODES


def compute(settings: Settings, out: Output) -> dict:
    """Both tables' records: ours against SCIP (F = 20..60), ours alone (F = 100..1000) and with the
    envelope bound (F <= 300).

    The instances are drawn from one generator in table order, here, before any is solved; the
    solves then run on ``settings.jobs`` processes (benchmarks.pool), so the records are those of a
    serial run except for the times. The scene seed is fixed (:data:`SEED`), not ``settings.seed``.
    """
    quick, jobs = settings.quick, settings.jobs
    rng = np.random.default_rng(SEED)
    t0 = time.perf_counter()
    scip_tasks = []
    for n_frames in scip_sizes(quick):
        for moving in (True, False):
            cand, rel = limb_scene(n_frames, rng, moving=moving)
            scip_tasks.append((cand, rel, moving))
    ours_tasks = []
    for n_frames, k in ours_sizes(quick):
        for moving in (True, False):
            cand, rel = limb_scene(n_frames, rng, moving=moving)
            ours_tasks.append((cand, rel, moving, k, _node_cap(n_frames, quick)))
    # one pool for both tables, the long sequences first (their cost grows with F and the node cap)
    env_of = [i for i, t in enumerate(ours_tasks) if t[0].n_frames <= ENVELOPE_MAX_F]
    tasks = ([("scip", t) for t in scip_tasks] + [("ours", t) for t in ours_tasks]
             + [("envelope", ours_tasks[i]) for i in env_of])
    records = pool_map(_record, tasks, jobs, cost=_record_cost)
    n_ours = len(scip_tasks) + len(ours_tasks)
    return {"quick": quick, "jobs": jobs, "seed": SEED, "scip": records[:len(scip_tasks)],
            "ours": records[len(scip_tasks):n_ours], "envelope": records[n_ours:], "envelope_of": env_of,
            "seconds": time.perf_counter() - t0}


def _scip_row(r: dict) -> str:
    return (f"| {r['F']} | {r['K']} | {r['camera']} | {r['ours_e']:.9g} | {r['scip_e']:.9g} "
            f"| {r['scip_dual']:.9g} | {'yes' if r['equal'] else 'NO'} | {r['certified']} | {r['ours_s']:.4f} "
            f"| {r['scip_s']:.3f} | {r['scip_s'] / r['ours_s']:.0f}x |")


def _ours_row(r: dict) -> str:
    return (f"| {r['F']} | {r['K']} | {r['camera']} | {r['s']:.3f} | {r['gap']:.2e} "
            f"| {r['nodes']} | {r['certified']} | {r['agree']:.2f} | {r['e_truth_ratio']:.4f} | {r['cap']} |")


def render(data: dict, command: str, out: Output) -> str:
    quick, jobs, scip, ours, env = data["quick"], data["jobs"], data["scip"], data["ours"], data["envelope"]
    env_cert = sum(r["certified"] for r in env)
    ls_cert = sum(ours[i]["certified"] for i in data["envelope_of"])
    caps = (f"{MAX_NODES_QUICK} throughout in this quick report" if quick else
            f"{MAX_NODES} up to F = {LONG_F - 1}, {MAX_NODES_LONG} from F = {LONG_F} (a cap on time: see below)")
    lines = [
        "## 3. The binary program (eq. 10-12): artraj B&B vs SCIP",
        "",
        f"Seed {data['seed']} (numpy default_rng, instances drawn in table order); {FPS:.0f} fps, limb 0.3 m, "
        f"parent walking 0.5 m/s, limb swing 0.1-0.5 Hz, camera 4 m away (fixed, or orbiting 90 deg), "
        f"ray noise 2 px at f = {FOCAL_PX:.0f} px, no priors. Default solver settings "
        f"(rel_tol = 1e-7; max_nodes = {MAX_NODES} live nodes per level against SCIP; in the long-sequence "
        f"table the node cap column says which: {caps}). "
        f"Solves on {jobs} worker process{'es' if jobs > 1 else ''} (`--jobs`), each instance on one core; "
        "times are each solve's own wall clock.",
        "",
        "### Against SCIP (K = max(4, F/20))",
        "",
        "| F | K | camera | ours E | SCIP E | SCIP dual bound | equal | ours certified | ours s | SCIP s | ratio |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
        *map(_scip_row, scip),
        "",
        "### Ours alone",
        "",
        "gap = (value - lower bound) / value; agree = fraction of frames whose sign matches the ground truth; "
        "E(truth)/E* >= 1 when the optimum is certified (gap 0); node cap = live nodes kept per level "
        "(`max_nodes`; the worst-bounded beyond it are dropped and their bound caps the certificate).",
        "",
        "| F | K | camera | s | gap | nodes | certified | agree | E(truth)/E* | node cap |",
        "|---|---|---|---|---|---|---|---|---|---|",
        *map(_ours_row, ours),
        "",
        f"### Envelope bound (F <= {ENVELOPE_MAX_F})",
        "",
        "The same instances with `solve_branches(..., bound=\"envelope\")`: the free frames' along-ray terms "
        f"enter the bound as their convex envelope (`artraj/core/branch.py`), on levels with at least {ENVELOPE_MIN_NODES} "
        "live nodes.",
        "",
        "| F | K | camera | s | gap | nodes | certified | agree | E(truth)/E* | node cap |",
        "|---|---|---|---|---|---|---|---|---|---|",
        *map(_ours_row, env),
        "",
        f"Certified: {env_cert} of {len(env)} with the envelope bound, {ls_cert} of {len(env)} with "
        "least squares alone (the default).",
    ]
    if not quick:
        lines += ["", f"Node cap for F >= {LONG_F}: {MAX_NODES_LONG} instead of {MAX_NODES}, to bound the time. "
                  f"With 16384 (the default then; the full run of 2026-12-13 at commit 24caba7) every one of these instances hit "
                  "the cap as well, with gaps of 0.3 to 0.6, after 20 to 140 s each: 480 s of that section's 545 s. With a quarter of the nodes the time per "
                  "instance falls about fourfold and the gap is what this cap leaves, reported as is."]
    lines += ["", f"Total wall time {data['seconds']:.1f} s.", "",
              f"Command: `{command}` (its instances use their own fixed seed, stated above). Times are wall clock "
              "on the shared machine.", ""]
    plot = _plot(scip, ours, out)
    if plot:
        lines += [f"![time against F]({plot})", ""]
    lines += [_discussion(scip, ours), ""]
    return "\n".join(lines)


def _plot(scip: list[dict], ours: list[dict], out: Output) -> str | None:
    """Time against F of both solvers, from the records; the image's link, or None without records."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not ours:
        return None
    fig, ax = plt.subplots(figsize=(6, 4))
    for cam, marker in (("orbit", "o"), ("fixed", "s")):
        pts = sorted((r["F"], r["s"]) for r in ours if r["camera"] == cam)
        if pts:
            ax.plot(*zip(*pts), marker + "-", label=f"ours, {cam} camera")
        unc = [(r["F"], r["s"]) for r in ours if r["camera"] == cam and not r["certified"]]
        if unc:
            ax.plot(*zip(*unc), "x", color="red", ms=10, label=f"ours, {cam}: node cap hit (gap reported)")
        sp = sorted((r["F"], r["scip_s"]) for r in scip if r["camera"] == cam)
        if sp:
            ax.plot(*zip(*sp), marker + "--", label=f"SCIP, {cam} camera")
        op = sorted((r["F"], r["ours_s"]) for r in scip if r["camera"] == cam)
        if op:
            ax.plot(*zip(*op), marker + ":", color="grey", label=f"ours (SCIP instances), {cam}")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("frames F")
    ax.set_ylabel("wall time (s)")
    caps = sorted({r["cap"] for r in ours if r["cap"]})
    title = "Branch program (eq. 10-12): time against F"
    if len(caps) > 1:
        lows = [r["F"] for r in ours if r["cap"] == caps[0]]
        title += f"\n(ours: node cap {caps[0]} for F >= {min(lows)}, {caps[-1]} below)"
    ax.set_title(title, fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    path = out.save_png(fig, "branch_time.png")
    plt.close(fig)
    return path


def _discussion(scip: list[dict], ours: list[dict]) -> str:
    parts = ["**What it shows.**"]
    if scip:
        ratios = [r["scip_s"] / max(r["ours_s"], 1e-9) for r in scip]
        n_eq = sum(r["equal"] for r in scip)
        parts.append(f"Against SCIP, {n_eq} of {len(scip)} instances reach the same optimum"
                     f"{'' if n_eq == len(scip) else ' (the others differ: see the table)'}; SCIP takes "
                     f"{min(ratios):.0f}x to {max(ratios):.0f}x longer (F = "
                     + " to ".join(str(f) for f in sorted({min(r['F'] for r in scip), max(r['F'] for r in scip)}))
                     + ").")
    if ours:
        cert = [r for r in ours if r["certified"]]
        unc = [r for r in ours if not r["certified"]]
        if cert:
            f_big = max(r["F"] for r in cert)
            at_big = [r for r in ours if r["F"] == f_big]
            ok = [r for r in at_big if r["certified"]]
            parts.append(f"Alone, ours certifies up to F = {f_big}: {len(ok)} of {len(at_big)} instances there, in "
                         f"{min(r['s'] for r in ok):.2f} to {max(r['s'] for r in ok):.2f} s "
                         f"({sum(r['s'] < 1.0 for r in ok)} under 1 s).")
        by_f = sorted(cert, key=lambda r: r["F"])
        if len(by_f) >= 2 and by_f[-1]["F"] > by_f[0]["F"]:
            slope = np.polyfit(np.log([r["F"] for r in by_f]), np.log([max(r["s"], 1e-6) for r in by_f]), 1)[0]
            parts.append(f"Over the certified instances the time grows about as F^{slope:.1f} (K grows with F "
                         "too, and the bound weakens with K).")
        if unc:
            parts.append("**Where it fails.** The node cap is hit (gap reported, not hidden) on "
                         + ", ".join(f"F = {r['F']}, K = {r['K']}, {r['camera']} (gap {r['gap']:.1e}, "
                                     f"{r['s']:.0f} s" + (f", cap {r['cap']}" if r["cap"] else "") + ")"
                                     for r in unc) + ".")
        else:
            parts.append("**Where it fails.** No instance hit the node cap here; the cost still grows quickly "
                         "with K.")
        wrong = [r for r in ours if r["agree"] < 0.9 and r["certified"]]
        if wrong:
            parts.append("The exact optimum is not the true branch sequence on "
                         + ", ".join(f"F = {r['F']}, K = {r['K']} {r['camera']} (agree {r['agree']:.2f})"
                                     for r in wrong)
                         + ": the energy is minimised exactly, but the mirror image of the limb fits the "
                         "basis about as well (low reconstructibility), which no solver can fix.")
        below = [r for r in ours if r["agree"] < 0.9 and not r["certified"] and r["e_truth_ratio"] > 1]
        if below:
            parts.append("Where the cap was hit, the best sequence found still has a lower energy than the "
                         "truth's and differs from it: "
                         + ", ".join(f"F = {r['F']}, K = {r['K']} {r['camera']} (agree {r['agree']:.2f}, "
                                     f"E(truth)/E {r['e_truth_ratio']:.2f})" for r in below)
                         + "; the exact optimum is at most that energy, so it is not the truth either: the "
                         "cap is not what puts those frames on the wrong branch.")
    return " ".join(parts)



def _record(task: tuple[str, tuple]) -> dict:
    kind, args = task
    if kind == "scip":
        return _record_vs_scip(args)
    return _record_ours(args, "envelope" if kind == "envelope" else "least_squares")


def _record_cost(task: tuple[str, tuple]) -> float:
    kind, args = task
    # the B&B's time grows about as F x K x node cap (1 s per ~8e6 of it here); SCIP's about as F^2
    if kind == "scip":
        return 1e4 * args[0].n_frames ** 2
    cand, _, _, k, max_nodes = args
    # the envelope bound costs about another F per node on its levels
    return float(cand.n_frames * k * max_nodes) * (cand.n_frames / 30 if kind == "envelope" else 1.0)


