"""The paper's Figure 3 and the baselines table, on synthetic scenes from the shipped CMU clips.

Figure 3 of Park & Sheikh (ICCV 2011), reproduced with :mod:`artraj.synthetic`
scenes (true cameras, true torso, 2 px noise, 5% missing unless swept):

(a) the relative error ``||X - X_hat|| / ||X||`` of each limb's parent-relative
    trajectory against its reconstructibility eta_a (eq. 13, computed on the
    truth), one point per limb and scene;
(b) against the ratio of root error to limb length (the true torso displaced
    in every frame by an isotropic Gaussian translation of RMS norm
    ``ratio x mean limb length``);
(c) against the scale of the initial bone lengths, 1e-2 to 1e2, held fixed
    (no refinement) and refined (the limb stage's length refinement);
(d) against the fraction of missing keypoints, 0 to 30%.

The baselines table compares, on the limb benchmark's scenes
(:mod:`pipeline.bench_limbs`), the paper's method (``prior none``), the
default, the smoothed default, a linear trajectory-basis reconstruction of
each joint with no articulation (Park et al., ECCV 2010), the candidate
nearest the previous frame's, and the per-frame oracle.

Two of the pieces are written here because no library offers them: the
ECCV 2010 linear trajectory basis (:func:`trajectory_basis_points`) and the
nearest-previous chooser (:func:`nearest_previous_signs`).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import time  # noqa: E402
from dataclasses import dataclass  # noqa: E402

import numpy as np  # noqa: E402

from artraj.basis import dct_basis  # noqa: E402
from artraj.candidates import Candidates, ray_sphere_candidates  # noqa: E402
from artraj.limbs import LimbOptions, reconstruct_limbs, reconstructibility  # noqa: E402
from artraj.priors import PriorKind  # noqa: E402
from artraj.skeleton import (  # noqa: E402
    JOINTS, LENGTH_FRACTION_OF_HEIGHT, LIMB_JOINTS, PARENTS, TORSO, Skeleton, bone_lengths_from_positions,
)
from artraj.smoothing import jitter  # noqa: E402
from artraj.synthetic import CameraKind, Scene, SceneOptions, make_scene  # noqa: E402
from artraj.tracks import Motion  # noqa: E402

from .bench_limbs import CLIPS, DEFAULT_CLIPS, oracle  # noqa: E402
from .mocap import load_mocap  # noqa: E402

LIMB_IDX = [JOINTS.index(j) for j in LIMB_JOINTS]
PARENT_IDX = [JOINTS.index(PARENTS[j]) for j in LIMB_JOINTS]
#: frames whose two candidates are closer than this are not counted for "right branch" (either is right)
DECISIVE_M = 0.05
PAPER_REL_ERROR_AT_5PCT = 0.13
#: the discrete stage alone (candidates, branch program, spherical fit): what Figure 3 (a), (b), (d) sweep
DISCRETE = LimbOptions(prior=PriorKind.NONE, refine=False)


# --- metrics ------------------------------------------------------------------------------------


def limb_relative_errors(est: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """(9,) ``||X - X_hat|| / ||X||`` of each limb's parent-relative trajectory (frames finite in both).

    Equal to :func:`pipeline.bench_limbs.relative_error`'s terms when nothing is NaN.
    """
    out = []
    for i, p in zip(LIMB_IDX, PARENT_IDX):
        x = truth[:, i] - truth[:, p]
        xh = est[:, i] - est[:, p]
        ok = np.all(np.isfinite(x), axis=1) & np.all(np.isfinite(xh), axis=1)
        out.append(np.linalg.norm(x[ok] - xh[ok]) / np.linalg.norm(x[ok]) if ok.any() else np.nan)
    return np.array(out)


def limb_jitter(X: np.ndarray, fps: float) -> float:
    """Jitter of the articulated joints: mean |third difference| x fps^3 (m/s^3), NaN-aware."""
    return jitter(X[:, LIMB_IDX], fps)


def branch_sides(X: np.ndarray, scene: Scene, lengths: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(F, 9) side (+1 far, -1 near, 0 not decisive) of X's limb joints and of the truth.

    The candidates are those of the true parent and true length; a joint is on the "+" branch when it
    lies beyond the foot of the perpendicular from the parent to its ray. Frames whose candidates are
    less than ``DECISIVE_M`` apart, and unseen frames, are 0 in both.
    """
    T = scene.motion.positions_world
    C, rays = scene.cameras.rays_world(scene.keypoints.points_px)
    est_side = np.zeros((len(T), len(LIMB_IDX)))
    true_side = np.zeros_like(est_side)
    for n, (i, p) in enumerate(zip(LIMB_IDX, PARENT_IDX)):
        cand = ray_sphere_candidates(C, rays[:, i], T[:, p], lengths[i])
        decisive = cand.observed & (2 * np.nan_to_num(cand.half) > DECISIVE_M)
        for out, P in ((est_side, X), (true_side, T)):
            s = np.einsum("fi,fi->f", P[:, i] - T[:, p] - cand.mid, cand.ray)
            out[:, n] = np.where(decisive & np.isfinite(s), np.where(s >= 0, 1.0, -1.0), 0.0)
    return est_side, true_side


def metrics(X: np.ndarray, scene: Scene, lengths: np.ndarray) -> dict[str, float]:
    """Mean limb-joint error (mm), relative error, right-branch share, bone length error (mm), jitter."""
    T = scene.motion.positions_world
    err = np.linalg.norm(X[:, LIMB_IDX] - T[:, LIMB_IDX], axis=-1)
    bone = np.linalg.norm(X[:, LIMB_IDX] - X[:, PARENT_IDX], axis=-1) - lengths[LIMB_IDX]
    es, ts = branch_sides(X, scene, lengths)
    counted = ts != 0
    return {
        "mm": 1000 * float(np.nanmean(err)),
        "rel": float(np.nanmean(limb_relative_errors(X, T))),
        "right": float(np.mean(es[counted] == ts[counted])) if counted.any() else float("nan"),
        "bone_mm": 1000 * float(np.nanmean(np.abs(bone))),
        "jitter": limb_jitter(X, scene.motion.fps),
    }


# --- baselines written here ---------------------------------------------------------------------


def trajectory_basis_points(centers_world: np.ndarray, rays_world: np.ndarray, k: int) -> np.ndarray:
    """(F, 3) one point's trajectory ``X_t = Theta_t a`` from its rays alone (Park et al., ECCV 2010).

    Linear least squares on the ray constraints ``(I - v_t v_t^T)(Theta_t a - C_t) = 0`` (the point's
    perpendicular offset from each observed ray, metres) for the (K, 3) DCT coefficients ``a``. No
    articulation: each joint is solved alone. Unobserved frames are given by the basis.
    """
    F = len(centers_world)
    obs = np.flatnonzero(np.all(np.isfinite(rays_world), axis=1) & np.all(np.isfinite(centers_world), axis=1))
    theta = dct_basis(F, k)
    v = rays_world[obs]
    P = np.eye(3)[None] - v[:, :, None] * v[:, None, :]  # (n, 3, 3) projector orthogonal to each ray
    # X_t[c] = sum_k theta[t, k] a[k, c]: the (3, 3K) row block of frame t is P_t (I_3 kron theta_t)
    A = np.einsum("nij,nk->nijk", P, theta[obs]).reshape(3 * len(obs), 3 * k)
    b = np.einsum("nij,nj->ni", P, centers_world[obs]).reshape(-1)
    a, *_ = np.linalg.lstsq(A, b, rcond=None)
    return theta @ a.reshape(3, k).T


def trajectory_basis_cv(
    centers_world: np.ndarray, rays_world: np.ndarray, ks: list[int], folds: int = 5
) -> tuple[np.ndarray, int, dict[int, float]]:
    """:func:`trajectory_basis_points` with K chosen by cross-validation.

    Each fold hides every ``folds``-th observed frame; the score is the mean angle (radians) between a
    held-out ray and the direction from its camera centre to the predicted point.
    """
    obs = np.flatnonzero(np.all(np.isfinite(rays_world), axis=1))
    scores: dict[int, float] = {}
    for k in ks:
        if 3 * k > 2 * len(obs) * (folds - 1) / folds:  # fewer constraints than unknowns
            continue
        angles = []
        for fold in range(folds):
            held = obs[fold::folds]
            train = rays_world.copy()
            train[held] = np.nan
            X = trajectory_basis_points(centers_world, train, k)
            d = X[held] - centers_world[held]
            cos = np.einsum("fi,fi->f", d, rays_world[held]) / np.maximum(np.linalg.norm(d, axis=1), 1e-12)
            angles.append(np.arccos(np.clip(cos, -1, 1)))
        scores[k] = float(np.mean(np.concatenate(angles)))
    best = min(scores, key=lambda k: (scores[k], k))
    return trajectory_basis_points(centers_world, rays_world, best), best, scores


def nearest_previous_signs(cand: Candidates) -> np.ndarray:
    """(F,) sign in {-1, 0, +1}: in each observed frame the candidate nearest the previous frame's choice.

    Greedy, frame by frame; both choices of the first observed frame are tried and the chain whose
    summed squared jumps are smaller is kept. Unobserved frames get 0.
    """
    obs = np.flatnonzero(cand.observed)
    best, best_cost = np.zeros(cand.n_frames), np.inf
    if len(obs) == 0:
        return best
    plus, minus = cand.points(np.ones(cand.n_frames)), cand.points(-np.ones(cand.n_frames))
    for start in (1.0, -1.0):
        sign = np.zeros(cand.n_frames)
        sign[obs[0]] = start
        prev = plus[obs[0]] if start > 0 else minus[obs[0]]
        cost = 0.0
        for t in obs[1:]:
            dp, dm = np.sum((plus[t] - prev) ** 2), np.sum((minus[t] - prev) ** 2)
            sign[t] = 1.0 if dp <= dm else -1.0
            cost += min(dp, dm)
            prev = plus[t] if dp <= dm else minus[t]
        if cost < best_cost:
            best, best_cost = sign, cost
    return best


def _fill_relative(rel: np.ndarray, radius: float) -> np.ndarray:
    """(F, 3) relative vectors with NaN frames linearly interpolated (held at the ends), rescaled to radius."""
    out = rel.copy()
    known = np.all(np.isfinite(rel), axis=1)
    if not known.any():
        return out
    t = np.arange(len(rel))
    for c in range(3):
        out[:, c] = np.interp(t, t[known], rel[known, c])
    out *= radius / np.maximum(np.linalg.norm(out, axis=1, keepdims=True), 1e-12)
    return out


def nearest_previous_motion(scene: Scene, root: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """(F, J, 3): torso from ``root`` (F, J, 3 with the torso filled), each limb by nearest-previous."""
    X = np.full_like(scene.motion.positions_world, np.nan)
    ti = [JOINTS.index(j) for j in TORSO]
    X[:, ti] = root[:, ti]
    C, rays = scene.cameras.rays_world(scene.keypoints.points_px)
    for i, p in zip(LIMB_IDX, PARENT_IDX):  # parents come before children
        cand = ray_sphere_candidates(C, rays[:, i], X[:, p], lengths[i])
        rel = np.where(cand.observed[:, None], cand.points(nearest_previous_signs(cand)), np.nan)
        X[:, i] = X[:, p] + _fill_relative(rel, lengths[i])
    return X


def trajectory_basis_motion(scene: Scene, root: np.ndarray, k_max_fraction: float = 0.25) -> tuple[np.ndarray, list[int]]:
    """(F, J, 3): torso from ``root``, each limb joint by the cross-validated linear trajectory basis."""
    F = scene.motion.n_frames
    X = root.copy()
    C, rays = scene.cameras.rays_world(scene.keypoints.points_px)
    ks = sorted(set(np.geomspace(2, max(3, k_max_fraction * F), 8).round().astype(int)))
    chosen = []
    for i in LIMB_IDX:
        X[:, i], k, _ = trajectory_basis_cv(C, rays[:, i], ks)
        chosen.append(k)
    return X, chosen


def oracle_motion(scene: Scene, lengths: np.ndarray) -> np.ndarray:
    """(F, J, 3): the per-frame oracle: the candidate nearest the truth, around the true parent (NaN unseen)."""
    T = scene.motion.positions_world
    X = T.copy()
    C, rays = scene.cameras.rays_world(scene.keypoints.points_px)
    for i, p in zip(LIMB_IDX, PARENT_IDX):
        cand = ray_sphere_candidates(C, rays[:, i], T[:, p], lengths[i])
        plus, minus = cand.points(np.ones(len(T))), cand.points(-np.ones(len(T)))
        d = T[:, i] - T[:, p]
        pick = np.linalg.norm(plus - d, axis=1) <= np.linalg.norm(minus - d, axis=1)
        X[:, i] = T[:, p] + np.where(pick[:, None], plus, minus)
    return X


# --- scenes -------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SceneSpec:
    clip: str
    start: int
    camera: CameraKind
    seed: int
    frames: int
    missing: float = 0.05
    noise_px: float = 2.0


_MOCAP: dict[str, Motion] = {}


def build(spec: SceneSpec) -> Scene:
    if spec.clip not in _MOCAP:
        _MOCAP[spec.clip] = load_mocap(CLIPS / spec.clip)
    rng = np.random.default_rng(spec.seed)
    opts = SceneOptions(camera=spec.camera, n_frames=spec.frames, start_frame=spec.start, missing=spec.missing,
                        noise_px=spec.noise_px)
    return make_scene(_MOCAP[spec.clip], rng, opts)


def true_lengths(scene: Scene) -> np.ndarray:
    return bone_lengths_from_positions(scene.motion.positions_world)


def torso(scene: Scene, positions: np.ndarray | None = None) -> Motion:
    X = scene.motion.positions_world if positions is None else positions
    return Motion(X, scene.motion.fps, JOINTS).subset(TORSO)


def _kinds(quick: bool) -> list[CameraKind]:
    return [CameraKind.STATIONARY_FAR, CameraKind.ORBIT90] if quick else list(CameraKind)


def _clips(quick: bool):
    return DEFAULT_CLIPS[:1] if quick else DEFAULT_CLIPS


def _cam_group(kind: CameraKind) -> str:
    return "moving" if kind.moving else "stationary"


# --- Figure 3 -----------------------------------------------------------------------------------
#
# Every point of the four panels is one task: a scene spec carrying its own seed, and the swept
# value. The tasks run on ``jobs`` processes (pipeline.bench_pool) and their records come back in
# the order the tasks are listed, so a parallel run writes the same records as a serial one.


@dataclass(frozen=True)
class Fig3Task:
    """One point of Figure 3: ``panel`` in a, b, c_fixed, c_refined, d; ``x`` the swept value."""

    panel: str
    spec: SceneSpec
    x: float = 0.0


def _fig3_a(spec: SceneSpec) -> list[dict]:
    """One record per limb of one scene: eta_a on the truth, relative error of the discrete stage."""
    scene = build(spec)
    T = scene.motion.positions_world
    est, results = reconstruct_limbs(scene.cameras, scene.keypoints, torso(scene),
                                     Skeleton(lengths_m=true_lengths(scene)), DISCRETE)
    rel = limb_relative_errors(est.positions_world, T)
    C = scene.cameras.centers_world()
    seen = scene.keypoints.seen
    out = []
    for n, (r, i, p) in enumerate(zip(results, LIMB_IDX, PARENT_IDX)):
        eta = reconstructibility(C, T[:, p], T[:, i], dct_basis(len(T), r.k), seen[:, i])
        out.append({"clip": spec.clip, "camera": spec.camera.value, "group": _cam_group(spec.camera),
                    "seed": spec.seed, "joint": r.joint, "eta": eta, "rel": float(rel[n])})
    return out


def _fig3_b(spec: SceneSpec, ratio: float) -> dict:
    """The true torso displaced every frame by a Gaussian translation of RMS ``ratio`` x mean limb length."""
    scene = build(spec)
    T = scene.motion.positions_world
    L = true_lengths(scene)
    mean_len = float(np.mean(L[LIMB_IDX]))
    rng = np.random.default_rng([spec.seed, 7])
    shift = rng.normal(scale=ratio * mean_len / np.sqrt(3), size=(len(T), 1, 3))
    est, _ = reconstruct_limbs(scene.cameras, scene.keypoints, torso(scene, T + shift), Skeleton(lengths_m=L),
                               DISCRETE)
    X = est.positions_world
    return {"rel": float(np.nanmean(limb_relative_errors(X, T))),
            "mm": 1000 * float(np.nanmean(np.linalg.norm(X[:, LIMB_IDX] - T[:, LIMB_IDX], axis=-1)))}


def best_height(lengths: np.ndarray) -> float:
    """Height whose anthropometric limb lengths best fit ``lengths`` (least squares)."""
    frac = np.array([LENGTH_FRACTION_OF_HEIGHT[j] for j in LIMB_JOINTS])
    L = lengths[LIMB_IDX]
    return float(frac @ L / (frac @ frac))


def _fig3_c_fixed(spec: SceneSpec, scale: float) -> dict:
    """True limb lengths times ``scale``, held fixed (discrete stage)."""
    scene = build(spec)
    T = scene.motion.positions_world
    Ls = true_lengths(scene).copy()
    Ls[LIMB_IDX] *= scale
    est, _ = reconstruct_limbs(scene.cameras, scene.keypoints, torso(scene), Skeleton(lengths_m=Ls), DISCRETE)
    return {"rel": float(np.nanmean(limb_relative_errors(est.positions_world, T)))}


def _fig3_c_refined(spec: SceneSpec, scale: float) -> dict:
    """Limb lengths unknown, initialised from the height that fits the truth times ``scale``, then refined."""
    scene = build(spec)
    T = scene.motion.positions_world
    L = true_lengths(scene)
    unknown = L.copy()
    unknown[LIMB_IDX] = np.nan  # limb lengths unknown: initial guess from the height, then refined
    h = best_height(L) * scale
    est, res = reconstruct_limbs(scene.cameras, scene.keypoints, torso(scene), Skeleton(lengths_m=unknown),
                                 LimbOptions(prior=PriorKind.NONE), height_m=h)
    ratio = np.array([r.radius_m for r in res]) / L[LIMB_IDX]
    return {"rel": float(np.nanmean(limb_relative_errors(est.positions_world, T))),
            "length_ratio": float(np.median(ratio))}


def _fig3_d(spec: SceneSpec, frac: float) -> dict:
    """``spec`` already has ``missing=frac``."""
    scene = build(spec)
    T = scene.motion.positions_world
    est, _ = reconstruct_limbs(scene.cameras, scene.keypoints, torso(scene),
                               Skeleton(lengths_m=true_lengths(scene)), DISCRETE)
    return {"rel": float(np.nanmean(limb_relative_errors(est.positions_world, T))),
            "seen": float(scene.keypoints.seen[:, LIMB_IDX].mean()), "seed": spec.seed}


_FIG3_POINT = {"b": _fig3_b, "c_fixed": _fig3_c_fixed, "c_refined": _fig3_c_refined, "d": _fig3_d}


def run_figure3_task(task: Fig3Task) -> list[dict] | dict:
    """Panel (a): the scene's 9 limb records; the sweeps: one record with its scene and x."""
    if task.panel == "a":
        return _fig3_a(task.spec)
    rec = _FIG3_POINT[task.panel](task.spec, task.x)
    rec.update({"clip": task.spec.clip, "camera": task.spec.camera.value, "group": _cam_group(task.spec.camera),
                "x": task.x})
    return rec


def _fig3_cost(task: Fig3Task) -> float:
    """Rough CPU cost, for longest-first scheduling: the refinement costs several discrete stages."""
    return task.spec.frames * (4.0 if task.panel == "c_refined" else 1.0)


FIXED_SCALES = list(np.geomspace(1e-2, 1e2, 9))


def figure3_tasks(quick: bool, seed: int) -> dict[str, list[Fig3Task]]:
    """Every point of the four panels, panel by panel, in the order of the records."""
    frames = 60 if quick else 150
    scenes = [(clip, start, kind) for clip, start in _clips(quick) for kind in _kinds(quick)]

    def sweep(panel: str, values, s: int = seed, missing: bool = False) -> list[Fig3Task]:
        return [Fig3Task(panel, SceneSpec(clip, start, kind, s, frames, **({"missing": v} if missing else {})), v)
                for clip, start, kind in scenes for v in values]

    seeds_a = [seed] if quick else [seed, seed + 1, seed + 2]
    ratios = [0.0, 0.1, 0.3] if quick else [0.0, 0.05, 0.1, 0.2, 0.3, 0.5]
    refined_scales = [1e-2, 1.0, 1e2] if quick else [1e-2, 1e-1, 1.0, 1e1, 1e2]
    kinds_refined = [CameraKind.ORBIT90] if quick else [CameraKind.STATIONARY_FAR, CameraKind.ORBIT90]
    fractions = [0.0, 0.05, 0.2] if quick else [0.0, 0.05, 0.1, 0.15, 0.2, 0.3]
    seeds_d = [seed] if quick else [seed, seed + 1]
    clip, start = DEFAULT_CLIPS[0]
    return {
        "a": [Fig3Task("a", SceneSpec(clip_, start_, kind, s, frames)) for clip_, start_, kind in scenes
              for s in seeds_a],
        "b": sweep("b", ratios),
        "c_fixed": sweep("c_fixed", FIXED_SCALES),
        # the refined curve: 60 frames of the first clip (the refinement is the expensive part)
        "c_refined": [Fig3Task("c_refined", SceneSpec(clip, start, kind, seed, 60), s)
                      for kind in kinds_refined for s in refined_scales],
        "d": [t for s in seeds_d for t in sweep("d", fractions, s, missing=True)],
    }


def _group_stats(records: list[dict], key: str = "rel") -> dict[tuple[str, float], tuple[float, float, int]]:
    """(group, x) -> (median, mean, count) of ``key``."""
    groups: dict[tuple[str, float], list[float]] = {}
    for r in records:
        groups.setdefault((r["group"], r["x"]), []).append(r[key])
    return {g: (float(np.median(v)), float(np.mean(v)), len(v)) for g, v in sorted(groups.items())}


def _plot_sweep(ax, records, xlabel, logx=False, label_suffix=""):
    st = _group_stats(records)
    for group, marker in (("stationary", "s"), ("moving", "o")):
        pts = [(x, med) for (g, x), (med, _, _) in st.items() if g == group]
        if pts:
            xs, ys = zip(*sorted(pts))
            ax.plot(xs, ys, marker + "-", label=f"{group} cameras{label_suffix}")
    if logx:
        ax.set_xscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("relative error (median over scenes)")
    ax.grid(True, which="both", alpha=0.3)


def compute_figure3(quick: bool, seed: int, command: str, jobs: int = 1) -> dict:
    """Every record of the four panels (JSON-serialisable), with the settings; points on ``jobs`` processes."""
    from .bench_pool import pool_map

    t0 = time.perf_counter()
    tasks = figure3_tasks(quick, seed)
    results = iter(pool_map(run_figure3_task, [t for panel in tasks.values() for t in panel], jobs,
                            cost=_fig3_cost))
    out = {panel: [next(results) for _ in panel_tasks] for panel, panel_tasks in tasks.items()}
    a = [rec for scene_recs in out["a"] for rec in scene_recs]
    return {"quick": quick, "seed": seed, "command": command, "a": a, "b": out["b"], "c_fixed": out["c_fixed"],
            "c_refined": out["c_refined"], "d": out["d"], "seconds": time.perf_counter() - t0, "jobs": jobs}


def render_figure3(data: dict) -> str:
    """Markdown and PNGs of Figure 3 from :func:`compute_figure3`'s records."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .bench_all import save_png

    quick, seed, command, seconds = data["quick"], data["seed"], data["command"], data["seconds"]
    a, b, c_fixed, c_refined, d = data["a"], data["b"], data["c_fixed"], data["c_refined"], data["d"]
    frames = 60 if quick else 150
    clips = ", ".join(f"{c} from frame {s}" for c, s in _clips(quick))
    kinds = ", ".join(k.value for k in _kinds(quick))
    lines = [
        "## 1. The paper's Figure 3",
        "",
        f"Command: `{command}`. Scenes: `artraj.synthetic.make_scene` on {clips} ({frames} frames at 30 fps), "
        f"cameras {kinds} (stationary = stationary_*, moving = orbit90/walkby), true cameras and true torso, "
        "2 px Gaussian noise, 5% of the keypoints missing (half in bursts) unless swept; scene seed "
        f"`numpy.random.default_rng({seed})` (panel (a) also {seed + 1}, {seed + 2}; panel (d) also {seed + 1}"
        f"{'; quick: only ' + str(seed) if quick else ''}). Method, panels (a), (b), (d) and the fixed curve of "
        "(c): the paper's discrete stage alone, `LimbOptions(prior=none, refine=False)` (ray-sphere candidates, "
        "branch program, spherical fit; true bone lengths): the refinement costs about 25 s CPU per 150-frame "
        "scene, too much for hundreds of sweep points in the time budget. The refined curve of (c) uses "
        "`LimbOptions(prior=none)` (with refinement) on 60 frames of the first clip. Error: the paper's "
        "relative error ||X - X_hat|| / ||X|| of each limb's parent-relative trajectory, mean over the 9 "
        f"limbs unless per limb. Section time {seconds:.0f} s{_jobs_clause(data)}.",
        "",
    ]
    # (a)
    fig, ax = plt.subplots(figsize=(6, 4))
    for group, marker in (("stationary", "s"), ("moving", "o")):
        pts = [(r["eta"], r["rel"]) for r in a if r["group"] == group]
        if pts:
            ax.scatter(*zip(*pts), marker=marker, s=14, alpha=0.6, label=f"{group} cameras")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("reconstructibility eta_a (eq. 13, on the truth)")
    ax.set_ylabel("relative error of the limb")
    ax.set_title("Figure 3 (a): error against reconstructibility")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    pa = save_png(fig, "fig3a_reconstructibility.png")
    plt.close(fig)
    etas = np.array([r["eta"] for r in a])
    rels = np.array([r["rel"] for r in a])
    edges = [0, 0.5, 1, 2, 5, np.inf]
    lines += ["### (a) Error against reconstructibility", "", f"![Figure 3 (a)]({pa})", "",
              "| eta_a | limbs x scenes | median rel. error | mean rel. error | share with rel. error > 0.5 |",
              "|---|---|---|---|---|"]
    for lo, hi in zip(edges[:-1], edges[1:]):
        m = (etas >= lo) & (etas < hi)
        if m.any():
            lines.append(f"| {lo:g} - {hi:g} | {m.sum()} | {np.median(rels[m]):.3f} | {np.mean(rels[m]):.3f} | "
                         f"{np.mean(rels[m] > 0.5):.2f} |")
    rho = _spearman(etas, rels)
    by_joint = {}
    for r in a:
        by_joint.setdefault(r["joint"], []).append(r["rel"])
    worst = max(by_joint, key=lambda j: np.median(by_joint[j]))
    best = min(by_joint, key=lambda j: np.median(by_joint[j]))
    lines += ["", f"**What it shows.** {len(a)} limb reconstructions; Spearman rank correlation of eta_a and error "
              f"{rho:+.2f} ({'the error falls as eta_a grows' if rho < -0.3 else 'only a weak trend' if rho < 0 else 'no falling trend'}). Best limb {best} (median "
              f"{np.median(by_joint[best]):.3f}), worst {worst} (median {np.median(by_joint[worst]):.3f}). "
              "**Where it fails.** At low eta_a the camera's motion relative to the parent is itself smooth "
              "(inside the basis), so the branch program cannot tell a limb swinging towards the camera from "
              "its mirror image: whole stretches land on the wrong branch and the error approaches the "
              "limb's own size (relative error near 1 and above). Median eta_a: "
              + ", ".join(f"{g} cameras {np.median([r['eta'] for r in a if r['group'] == g]):.2f}"
                          for g in ("stationary", "moving") if any(r["group"] == g for r in a)) + ".", ""]
    # (b)
    fig, ax = plt.subplots(figsize=(6, 4))
    _plot_sweep(ax, b, "root error / mean limb length")
    ax.set_title("Figure 3 (b): error against root error")
    ax.legend()
    pb = save_png(fig, "fig3b_root_error.png")
    plt.close(fig)
    lines += ["### (b) Error against root error", "", f"![Figure 3 (b)]({pb})", "",
              "The true torso is displaced, every frame, by one Gaussian translation whose RMS norm is the "
              "ratio times the scene's mean limb length (about 0.2 m); cameras and bone lengths are true.", "",
              _sweep_table(b, "root error / limb length", extra="mm"), "",
              _sweep_discussion_b(b), ""]
    # (c)
    fig, ax = plt.subplots(figsize=(6, 4))
    _plot_sweep(ax, c_fixed, "initial bone-length scale", logx=True, label_suffix=", fixed lengths")
    _plot_sweep(ax, c_refined, "initial bone-length scale", logx=True, label_suffix=", refined (60 frames)")
    ax.set_yscale("log")
    ax.set_title("Figure 3 (c): error against the initial radius")
    ax.legend(fontsize=8)
    pc = save_png(fig, "fig3c_radius_scale.png")
    plt.close(fig)
    lines += ["### (c) Error against the initial radius", "", f"![Figure 3 (c)]({pc})", "",
              "Fixed: the true limb lengths times the scale, kept (no refinement). Refined: the limb lengths "
              "unknown to the limb stage, initialised from the anthropometric table for the height that best "
              "fits the true lengths, times the scale, then refined by the limb stage "
              "(`Skeleton` with NaN limb lengths, `height_m` scaled; log-length prior of sigma 0.15 on the "
              "initial guess).", "",
              _sweep_table(c_fixed, "scale (fixed)", fmt="{:.3g}"), "",
              _sweep_table(c_refined, "scale (refined)", extra="length_ratio", fmt="{:.3g}"), "",
              _discussion_c(c_fixed, c_refined), ""]
    # (d)
    fig, ax = plt.subplots(figsize=(6, 4))
    _plot_sweep(ax, d, "fraction of missing keypoints")
    ax.axhline(PAPER_REL_ERROR_AT_5PCT, color="grey", ls=":", label="paper: ~0.13 at 5% missing")
    ax.set_title("Figure 3 (d): error against missing data")
    ax.legend()
    pd = save_png(fig, "fig3d_missing.png")
    plt.close(fig)
    lines += ["### (d) Error against missing keypoints", "", f"![Figure 3 (d)]({pd})", "",
              "Missing: the requested fraction of joint observations dropped, half at random and half in "
              "bursts (mean 6 frames); points outside the image are dropped as well (column seen).", "",
              _sweep_table(d, "missing", extra="seen"), "", _discussion_d(d, _full_method_at_5pct()), ""]
    return "\n".join(lines)


def _spearman(x: np.ndarray, y: np.ndarray) -> float:
    from scipy.stats import spearmanr

    return float(spearmanr(x, y).statistic)


def _sweep_table(records: list[dict], xname: str, extra: str | None = None, fmt: str = "{:g}") -> str:
    st = _group_stats(records)
    ex = _group_stats(records, extra) if extra else {}
    head = f"| {xname} | cameras | scenes | median rel. error | mean rel. error |" + (f" mean {extra} |" if extra else "")
    rows = [head, "|" + "---|" * (5 + bool(extra))]
    for (g, x), (med, mean, n) in st.items():
        row = f"| {fmt.format(x)} | {g} | {n} | {med:.3f} | {mean:.3f} |"
        if extra:
            v = ex[(g, x)][1]
            row += f" {v:.1f} |" if extra == "mm" else f" {v:.3f} |"
        rows.append(row)
    return "\n".join(rows)


def _at(records, group, x, key="rel"):
    v = [r[key] for r in records if r["group"] == group and np.isclose(r["x"], x)]
    return float(np.median(v)) if v else float("nan")


def _trend(first: float, last: float) -> str:
    if last > 1.1 * first:
        return "rises"
    if last < 0.9 * first:
        return "falls"
    return "stays flat"


def _sweep_discussion_b(b: list[dict]) -> str:
    xs = sorted({r["x"] for r in b})
    parts, trends = [], []
    for g in ("stationary", "moving"):
        e0, e1 = _at(b, g, xs[0]), _at(b, g, xs[-1])
        parts.append(f"{g}: {e0:.3f} with the true root, {e1:.3f} at ratio {xs[-1]:g}")
        trends.append(_trend(e0, e1))
    text = "**What it shows.** " + "; ".join(parts) + f". The error {trends[0]} (stationary) and {trends[1]} (moving). "
    if "rises" in trends:
        text += ("The candidates are built around the given parent, so root error passes into the limbs, and "
                 "a large one moves the sphere so far that rays miss it or choose the wrong branch. ")
    text += ("The error with the true root is already dominated by whole stretches on the wrong branch "
             "(section 2: the paper's method puts about half of the decisive frames on the wrong side), so a "
             "root error of a fraction of a limb length changes it less than one would expect: a displaced "
             "sphere picks wrong branches about as often as the true one. **Where it fails.** The method has no way to correct the root; once the branch choice is "
             "fixed (the oracle's floor), the root stage's accuracy (`pipeline.bench_root`) bounds what "
             "the limbs can reach.")
    return text


def _discussion_c(fixed: list[dict], refined: list[dict]) -> str:
    parts = []
    for g in ("stationary", "moving"):
        parts.append(f"fixed lengths, {g}: {_at(fixed, g, 1.0):.3f} at scale 1, {_at(fixed, g, 1e-2):.3f} at 0.01, "
                     f"{_at(fixed, g, 1e2):.3f} at 100")
    recovered = []
    for g in ("stationary", "moving"):
        if any(r["group"] == g for r in refined):
            lo, hi = _at(refined, g, 1e-2, "length_ratio"), _at(refined, g, 1e2, "length_ratio")
            parts.append(f"refined, {g}: {_at(refined, g, 1.0):.3f} at 1, {_at(refined, g, 1e-2):.3f} at 0.01 "
                         f"(lengths end at {lo:.2f}x the truth), {_at(refined, g, 1e2):.3f} at 100 ({hi:.2f}x)")
            recovered += [0.5 < lo < 2, 0.5 < hi < 2]
    text = ("**What it shows.** " + "; ".join(parts) + ". With the radius held fixed the relative error is "
            "about |scale - 1| away from scale 1: too short and every ray misses the sphere (the tangent "
            "point, at the parent's distance from the ray, is taken), too long and the candidates run far "
            "along the ray. ")
    if recovered and all(recovered):
        text += "The length refinement recovers the true lengths from both extremes. "
    else:
        text += ("The length refinement does not recover a guess 100x off: its log-length prior (sigma 0.15 "
                 "around the initial guess) holds the length near the guess, and the reprojection error "
                 "constrains a limb's length only through its depth, weakly. ")
    g = "moving"
    text += ("**Where it fails.** Any initial length far from the truth: the bone lengths must come from the "
             "anthropometric table (the default, from the subject's height) or be measured; with fixed lengths, "
             f"{g} cameras, the error is {_at(fixed, g, 10 ** -0.5):.2f} at 0.32x and {_at(fixed, g, 10 ** 0.5):.2f} "
             f"at 3.2x, against {_at(fixed, g, 1.0):.2f} at 1x.")
    return text


def _discussion_d(d: list[dict], full_method: str = "") -> str:
    xs = sorted({r["x"] for r in d})
    parts = [f"{g}: " + ", ".join(f"{_at(d, g, x):.3f} at {100 * x:.0f}%" for x in xs) for g in ("stationary", "moving")]
    trends = [_trend(_at(d, g, xs[0]), _at(d, g, xs[-1])) for g in ("stationary", "moving")]
    s5, m5 = _at(d, "stationary", 0.05), _at(d, "moving", 0.05)
    return ("**What it shows.** " + "; ".join(parts) + f". From {100 * xs[0]:.0f}% to {100 * xs[-1]:.0f}% missing "
            f"the error {trends[0]} (stationary) and {trends[1]} (moving): the basis carries a limb through "
            "gaps, and the branch errors present at any missing rate dominate. **Against the paper** (about "
            f"{PAPER_REL_ERROR_AT_5PCT:.2f} at 5% missing): the discrete stage alone gives {m5:.3f} with moving "
            f"and {s5:.3f} with stationary cameras at 5%{full_method}. Our scenes are not the paper's (its "
            "sequences and cameras are not published in full): comparable in noise (2 px) and missing rate. "
            "We are several times worse, and the per-frame oracle (section 2), whose relative error is close "
            "to the paper's figure, shows why: the gap is the branch choice, not noise. **Where it fails.** "
            f"Past {100 * xs[-2]:.0f}% missing, when bursts of missing frames cover the frames that decide a "
            "branch" + ("; and stationary cameras throughout." if s5 > 1.1 * m5 else "."))


def _full_method_at_5pct() -> str:
    """The refined method's relative error from the stored baselines records, as a clause (or '')."""
    import json

    from .bench_all import SECTION_DIR

    path = SECTION_DIR / "baselines.json"
    if not path.exists():
        return ""
    data = json.loads(path.read_text())
    rows = [r for _, _, r in data["per_scene"]]
    none = np.mean([r["none"]["rel"] for r in rows])
    default = np.mean([r["default"]["rel"] for r in rows])
    return (f"; the full method with refinement on the baselines scenes (section 2, "
            f"{'--quick, ' if data['quick'] else ''}{data.get('frames') or (60 if data['quick'] else 150)} "
            f"frames, 5% missing) gives {none:.3f} (`--prior none`) and "
            f"{default:.3f} (default)")


# --- baselines table ----------------------------------------------------------------------------


METHODS = (
    ("none", "paper's method (`--prior none`)"),
    ("default", "default (anatomical priors)"),
    ("smoothed", "default + smoothing (GTSAM)"),
    ("dct", "linear trajectory basis per joint, no articulation (ECCV 2010), K by CV"),
    ("nearest", "candidate nearest the previous frame's"),
    ("oracle", "per-frame oracle (candidate nearest the truth)"),
    ("truth", "truth (reference jitter)"),
)


def baseline_scene(scene: Scene) -> dict[str, dict[str, float]]:
    """Every method's metrics on one scene, plus seconds."""
    from artraj.smoothing import SmoothingOptions, smooth_motion

    T = scene.motion.positions_world
    L = true_lengths(scene)
    skel = Skeleton(lengths_m=L)
    out: dict[str, dict[str, float]] = {}
    t = time.perf_counter()
    none, _ = reconstruct_limbs(scene.cameras, scene.keypoints, torso(scene), skel, LimbOptions(prior=PriorKind.NONE))
    out["none"] = metrics(none.positions_world, scene, L) | {"s": time.perf_counter() - t}
    t = time.perf_counter()
    default, _ = reconstruct_limbs(scene.cameras, scene.keypoints, torso(scene), skel, LimbOptions())
    out["default"] = metrics(default.positions_world, scene, L) | {"s": time.perf_counter() - t}
    t = time.perf_counter()
    # marginals only add sigma_m; the estimate is the same without them
    sm = smooth_motion(default, scene.cameras, scene.keypoints, L, SmoothingOptions(marginals=False))
    out["smoothed"] = metrics(sm.motion.positions_world, scene, L) | {"s": time.perf_counter() - t}
    t = time.perf_counter()
    X, ks = trajectory_basis_motion(scene, T)
    out["dct"] = metrics(X, scene, L) | {"s": time.perf_counter() - t, "k": float(np.median(ks))}
    t = time.perf_counter()
    out["nearest"] = metrics(nearest_previous_motion(scene, T, L), scene, L) | {"s": time.perf_counter() - t}
    t = time.perf_counter()
    orc = oracle_motion(scene, L)
    out["oracle"] = metrics(orc, scene, L) | {"s": time.perf_counter() - t}
    # the oracle's error over observed frames, as pipeline.bench_limbs reports it (a cross-check)
    out["oracle"]["mm_bench_limbs"] = 1000 * float(np.nanmean(oracle(scene, L)[:, LIMB_IDX]))
    out["truth"] = metrics(T, scene, L) | {"s": 0.0}
    return out


def _baseline_task(spec: SceneSpec) -> dict[str, dict[str, float]]:
    return baseline_scene(build(spec))


def compute_baselines(quick: bool, seed: int, command: str, frames: int | None = None, jobs: int = 1) -> dict:
    """Every method on every scene, scenes on ``jobs`` processes; ``frames`` overrides the scene length
    (default 60 quick, 150 full)."""
    from .bench_pool import pool_map

    t0 = time.perf_counter()
    frames = frames or (60 if quick else 150)
    specs = [SceneSpec(clip, start, kind, seed, frames) for clip, start in _clips(quick) for kind in _kinds(quick)]
    per_scene = [[spec.clip, spec.camera.value, r] for spec, r in zip(specs, pool_map(_baseline_task, specs, jobs))]
    return {"quick": quick, "seed": seed, "command": command, "per_scene": per_scene, "frames": frames,
            "seconds": time.perf_counter() - t0, "jobs": jobs}


def _jobs_clause(data: dict) -> str:
    """How the section's points were scheduled (records stored before ``jobs`` existed: one process)."""
    jobs = data.get("jobs", 1)
    if jobs == 1:
        return ", one process"
    return (f" on {jobs} worker processes (`--jobs {jobs}`; every point carries its own seed, so the records "
            "are those of a serial run and only the times differ)")


def render_baselines(data: dict) -> str:
    quick, seed, command, seconds = data["quick"], data["seed"], data["command"], data["seconds"]
    frames = data.get("frames") or (60 if quick else 150)
    per_scene = [(clip, CameraKind(kind), r) for clip, kind, r in data["per_scene"]]
    keys = ("mm", "rel", "right", "bone_mm", "jitter")
    lines = [
        "## 2. Baselines",
        "",
        f"Command: `{command}`. The limb benchmark's scenes (`pipeline.bench_limbs`: "
        + ", ".join(f"{c} from frame {s}" for c, s in _clips(quick))
        + f"; cameras {', '.join(k.value for k in _kinds(quick))}; {frames} frames at 30 fps; 2 px noise, 5% "
        f"missing; scene seed `default_rng({seed})`), true cameras, true torso and true bone lengths for every "
        "method. Limb stage with its defaults (refinement on) except the prior; smoothing: "
        "`artraj.smoothing.smooth_motion` defaults (without marginals, which do not change the estimate). "
        "Linear trajectory basis: each limb joint alone, `X_t = Theta_t a` fitted to its rays by linear least "
        "squares, K from 2 to F/4 by 5-fold cross-validation of held-out ray angles. Nearest previous: in "
        "recursion order, around its own parent estimate, greedy from both first choices, gaps interpolated. "
        "Oracle: around the true parent, the candidate nearest the truth (unseen frames excluded).",
        "",
        "Columns (means over the scenes): error = mean 3D distance of the 9 articulated joints to the truth "
        "(mm); rel. error = the paper's ||X - X_hat|| / ||X|| of each parent-relative limb trajectory, mean "
        f"over limbs; right branch = share of seen frames whose candidates are more than {100 * DECISIVE_M:.0f} "
        "cm apart in which the joint lies on the true candidate's side (of the true parent's sphere); bone "
        "error = mean | |X_j - X_parent| - L_j | (mm); jitter = mean norm of the third difference x fps^3 "
        f"of the articulated joints (m/s^3). Section time {seconds:.0f} s{_jobs_clause(data)}; wall s per "
        "scene is each method's own time inside its process.",
        "",
        "| method | error mm | rel. error | right branch | bone error mm | jitter m/s^3 | wall s per scene |",
        "|---|---|---|---|---|---|---|",
    ]
    mean = {m: {k: float(np.nanmean([r[m][k] for _, _, r in per_scene])) for k in keys + ("s",)} for m, _ in METHODS}
    for m, label in METHODS:
        v = mean[m]
        lines.append(f"| {label} | {v['mm']:.1f} | {v['rel']:.3f} | {v['right']:.3f} | {v['bone_mm']:.1f} | "
                     f"{v['jitter']:.0f} | {v['s']:.1f} |")
    lines += ["", "Per scene, error mm (rel. error):", "",
              "| clip | camera | " + " | ".join(m for m, _ in METHODS[:-1]) + " |",
              "|---|---|" + "---|" * (len(METHODS) - 1)]
    for clip, kind, r in per_scene:
        lines.append(f"| {clip} | {kind.value} | " + " | ".join(f"{r[m]['mm']:.0f} ({r[m]['rel']:.2f})"
                                                          for m, _ in METHODS[:-1]) + " |")
    orc_check = np.mean([r["oracle"]["mm_bench_limbs"] for _, _, r in per_scene])
    lines += ["", f"The oracle's error agrees with `pipeline.bench_limbs.oracle` ({orc_check:.1f} mm over seen "
              f"frames). The trajectory basis chose a median K of "
              f"{np.median([r['dct']['k'] for _, _, r in per_scene]):.0f}.", "",
              _discussion_baselines(mean, per_scene), ""]
    return "\n".join(lines)


def _discussion_baselines(mean: dict, per_scene: list) -> str:
    stat = [r for _, k, r in per_scene if not k.moving]
    mov = [r for _, k, r in per_scene if k.moving]

    def m(rows, method, key="mm"):
        return float(np.mean([r[method][key] for r in rows])) if rows else float("nan")

    dct_s, dct_m = m(stat, "dct"), m(mov, "dct")
    none_s, none_m = m(stat, "none"), m(mov, "none")
    best = min(("none", "default", "smoothed", "dct", "nearest"), key=lambda k: mean[k]["mm"])
    label = dict(METHODS)[best]
    text = (
        f"**What it shows.** The paper's method gives {mean['none']['mm']:.0f} mm "
        f"(relative error {mean['none']['rel']:.3f}, against the paper's ~{PAPER_REL_ERROR_AT_5PCT:.2f} at 5% "
        f"missing), the anatomical priors {mean['default']['mm']:.0f} mm ({mean['default']['rel']:.3f}), "
        f"smoothing {mean['smoothed']['mm']:.0f} mm with jitter {mean['default']['jitter']:.0f} -> "
        f"{mean['smoothed']['jitter']:.0f} m/s^3 (truth {mean['truth']['jitter']:.0f}). Best of the "
        f"non-oracle methods: {label}. The oracle floor ({mean['oracle']['mm']:.0f} mm, relative error "
        f"{mean['oracle']['rel']:.3f}) is what the 2 px noise leaves once every branch is right"
        + (": the paper's ~13% is close to this floor, which suggests that its scenes had nearly every branch right; ours do not. "
           if abs(mean["oracle"]["rel"] - PAPER_REL_ERROR_AT_5PCT) < 0.05 else ". ")
        + f"The gap to the floor is the branch choice: right-branch share {mean['none']['right']:.2f} for the paper's method, "
        f"{mean['default']['right']:.2f} with priors, {mean['nearest']['right']:.2f} for nearest-previous "
        "(0.5 = a coin toss). "
    )
    text += (f"The linear trajectory basis, with no articulation, gives {mean['dct']['mm']:.0f} mm "
             f"({dct_m:.0f} mm with moving cameras, {dct_s:.0f} mm with stationary ones) and does not keep bone "
             f"lengths (bone error {mean['dct']['bone_mm']:.0f} mm)")
    text += (". It fails with every camera here, by the reconstructibility limit Park et al. (2010) "
             "describe: the camera centres' own path is smooth (still, orbiting or walking by), so it lies in "
             "the basis, and then X + lambda (X - C) fits every ray equally well for any lambda; only the "
             "hand-held jitter (0.4 deg, 1 cm) separates the solutions, and least squares picks one metres "
             "off in depth. ")
    text += ("Nearest-previous keeps the lengths and is cheap, but follows whichever chain it starts on and "
             "keeps its side through every grazing frame (where the two candidates meet), so a limb that "
             "crosses to the other branch is lost until it crosses back. ")
    text += "**Where the method fails.** "
    if none_s > 1.1 * none_m:
        text += (f"Stationary cameras ({none_s:.0f} mm for the paper's method, against {none_m:.0f} mm "
                 "moving): with low reconstructibility the branch program's energy barely separates a limb "
                 "from its mirror image. ")
    else:
        text += (f"Stationary and moving cameras alike ({none_s:.0f} against {none_m:.0f} mm for the paper's "
                 "method): even with the orbit, the camera's motion relative to the limbs over 5 s is smooth "
                 "enough that the mirror image fits the basis almost as well. ")
    text += "The errors are whole mirrored stretches of a limb, not noise: the right-branch column shows it."
    return text
