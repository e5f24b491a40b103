"""The paper's Figure 3 (a)-(d), on synthetic scenes from the shipped CMU clips.

Figure 3 of Park & Sheikh (ICCV 2011), reproduced with :mod:`artraj.core.synthetic`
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
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import time  # noqa: E402
from dataclasses import dataclass  # noqa: E402

import numpy as np  # noqa: E402

from artraj.core.basis import dct_basis  # noqa: E402
from artraj.core.limbs import LimbOptions, reconstruct_limbs, reconstructibility  # noqa: E402
from artraj.core.metrics import LIMB_IDX, PARENT_IDX, limb_relative_errors, mpjpe  # noqa: E402
from artraj.core.priors import PriorKind  # noqa: E402
from artraj.core.skeleton import LENGTH_FRACTION_OF_HEIGHT, LIMB_JOINTS, Skeleton  # noqa: E402
from artraj.core.synthetic import CameraKind  # noqa: E402

from .limbs import DEFAULT_CLIPS  # noqa: E402
from .output import Output  # noqa: E402
from .pool import pool_map  # noqa: E402
from .registry import Settings  # noqa: E402
from .scenes import (  # noqa: E402
    PAPER_REL_ERROR_AT_5PCT,
    SceneSpec,
    build,
    cam_group,
    clips,
    jobs_clause,
    kinds,
    torso,
    true_lengths,
)

#: the discrete stage alone (candidates, branch program, spherical fit): what Figure 3 (a), (b), (d) sweep
DISCRETE = LimbOptions(prior=PriorKind.NONE, refine=False)


# --- Figure 3 -----------------------------------------------------------------------------------
#
# Every point of the four panels is one task: a scene spec carrying its own seed, and the swept
# value. The tasks run on ``jobs`` processes (benchmarks.pool) and their records come back in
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
        out.append({"clip": spec.clip, "camera": spec.camera.value, "group": cam_group(spec.camera),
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
            "mm": 1000 * mpjpe(X, T, LIMB_IDX)}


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
    rec.update({"clip": task.spec.clip, "camera": task.spec.camera.value, "group": cam_group(task.spec.camera),
                "x": task.x})
    return rec


def task_cost(task: Fig3Task) -> float:
    """Rough CPU cost, for longest-first scheduling: the refinement costs several discrete stages."""
    return task.spec.frames * (4.0 if task.panel == "c_refined" else 1.0)


FIXED_SCALES = list(np.geomspace(1e-2, 1e2, 9))


def figure3_tasks(quick: bool, seed: int) -> dict[str, list[Fig3Task]]:
    """Every point of the four panels, panel by panel, in the order of the records."""
    frames = 60 if quick else 150
    scenes = [(clip, start, kind) for clip, start in clips(quick) for kind in kinds(quick)]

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


def compute(settings: Settings, out: Output) -> dict:
    """Every record of the four panels (JSON-serialisable), with the settings; points on
    ``settings.jobs`` processes."""
    quick, seed, jobs = settings.quick, settings.seed, settings.jobs
    t0 = time.perf_counter()
    tasks = figure3_tasks(quick, seed)
    results = iter(pool_map(run_figure3_task, [t for panel in tasks.values() for t in panel], jobs,
                            cost=task_cost))
    got = {panel: [next(results) for _ in panel_tasks] for panel, panel_tasks in tasks.items()}
    a = [rec for scene_recs in got["a"] for rec in scene_recs]
    return {"quick": quick, "seed": seed, "a": a, "b": got["b"], "c_fixed": got["c_fixed"],
            "c_refined": got["c_refined"], "d": got["d"], "seconds": time.perf_counter() - t0, "jobs": jobs}


def render(data: dict, command: str, out: Output) -> str:
    """Markdown of Figure 3 from :func:`compute`'s records; the PNGs into ``out``. Section (d) quotes
    the refined method from the baselines' stored records when ``out`` has them."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    quick, seed, seconds = data["quick"], data["seed"], data["seconds"]
    a, b, c_fixed, c_refined, d = data["a"], data["b"], data["c_fixed"], data["c_refined"], data["d"]
    frames = 60 if quick else 150
    clip_list = ", ".join(f"{c} from frame {s}" for c, s in clips(quick))
    kind_list = ", ".join(k.value for k in kinds(quick))
    lines = [
        "## 1. The paper's Figure 3",
        "",
        f"Command: `{command}`. Scenes: `artraj.core.synthetic.make_scene` on {clip_list} ({frames} frames at 30 fps), "
        f"cameras {kind_list} (stationary = stationary_*, moving = orbit90/walkby), true cameras and true torso, "
        "2 px Gaussian noise, 5% of the keypoints missing (half in bursts) unless swept; scene seed "
        f"`numpy.random.default_rng({seed})` (panel (a) also {seed + 1}, {seed + 2}; panel (d) also {seed + 1}"
        f"{'; quick: only ' + str(seed) if quick else ''}). Method, panels (a), (b), (d) and the fixed curve of "
        "(c): the paper's discrete stage alone, `LimbOptions(prior=none, refine=False)` (ray-sphere candidates, "
        "branch program, spherical fit; true bone lengths): the refinement costs about 25 s CPU per 150-frame "
        "scene, too much for hundreds of sweep points in the time budget. The refined curve of (c) uses "
        "`LimbOptions(prior=none)` (with refinement) on 60 frames of the first clip. Error: the paper's "
        "relative error ||X - X_hat|| / ||X|| of each limb's parent-relative trajectory, mean over the 9 "
        f"limbs unless per limb. Section time {seconds:.0f} s{jobs_clause(data)}.",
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
    pa = out.save_png(fig, "fig3a_reconstructibility.png")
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
    pb = out.save_png(fig, "fig3b_root_error.png")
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
    pc = out.save_png(fig, "fig3c_radius_scale.png")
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
    pd = out.save_png(fig, "fig3d_missing.png")
    plt.close(fig)
    lines += ["### (d) Error against missing keypoints", "", f"![Figure 3 (d)]({pd})", "",
              "Missing: the requested fraction of joint observations dropped, half at random and half in "
              "bursts (mean 6 frames); points outside the image are dropped as well (column seen).", "",
              _sweep_table(d, "missing", extra="seen"), "", _discussion_d(d, _full_method_at_5pct(out)), ""]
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
             "fixed (the oracle's floor), the root stage's accuracy (`benchmarks.root`) bounds what "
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


def _full_method_at_5pct(out: Output) -> str:
    """The refined method's relative error from the stored baselines records, as a clause (or '')."""
    stored = out.read_records("baselines")
    if stored is None or "records" not in stored:
        return ""
    data = stored["records"]
    rows = [r for _, _, r in data["per_scene"]]
    none = np.mean([r["none"]["rel"] for r in rows])
    default = np.mean([r["default"]["rel"] for r in rows])
    return (f"; the full method with refinement on the baselines scenes (section 2, "
            f"{'--quick, ' if data['quick'] else ''}{data.get('frames') or (60 if data['quick'] else 150)} "
            f"frames, 5% missing) gives {none:.3f} (`--prior none`) and "
            f"{default:.3f} (default)")
