"""The baselines table: the paper's method, the default, smoothing and four alternatives, one table.

On the limb benchmark's scenes (:mod:`benchmarks.limbs`, built by :mod:`benchmarks.scenes`): the
paper's method (``prior none``), the default, the smoothed default, a linear trajectory-basis
reconstruction of each joint with no articulation (Park et al., ECCV 2010), the candidate nearest
the previous frame's, and the per-frame oracle (:mod:`artraj.core.baselines`).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import time  # noqa: E402

import numpy as np  # noqa: E402

from artraj.core.baselines import (  # noqa: E402
    nearest_previous_motion,
    oracle_motion,
    trajectory_basis_motion,
)
from artraj.core.limbs import LimbOptions, reconstruct_limbs  # noqa: E402
from artraj.core.metrics import LIMB_IDX  # noqa: E402
from artraj.core.priors import PriorKind  # noqa: E402
from artraj.core.skeleton import Skeleton  # noqa: E402
from artraj.core.synthetic import CameraKind, Scene  # noqa: E402

from .limbs import oracle  # noqa: E402
from .output import Output  # noqa: E402
from .pool import pool_map  # noqa: E402
from .registry import Settings  # noqa: E402
from .scenes import (  # noqa: E402
    DECISIVE_M,
    PAPER_REL_ERROR_AT_5PCT,
    SceneSpec,
    build,
    clips,
    jobs_clause,
    kinds,
    metrics,
    torso,
    true_lengths,
)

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
    from artraj.core.smoothing import SmoothingOptions, smooth_motion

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
    C, rays = scene.cameras.rays_world(scene.keypoints.points_px)
    X, ks = trajectory_basis_motion(C, rays, T)
    out["dct"] = metrics(X, scene, L) | {"s": time.perf_counter() - t, "k": float(np.median(ks))}
    t = time.perf_counter()
    out["nearest"] = metrics(nearest_previous_motion(C, rays, T, L), scene, L) | {"s": time.perf_counter() - t}
    t = time.perf_counter()
    orc = oracle_motion(C, rays, T, L)
    out["oracle"] = metrics(orc, scene, L) | {"s": time.perf_counter() - t}
    # the oracle's error over observed frames, as benchmarks.limbs reports it (a cross-check)
    out["oracle"]["mm_bench_limbs"] = 1000 * float(np.nanmean(oracle(scene, L)[:, LIMB_IDX]))
    out["truth"] = metrics(T, scene, L) | {"s": 0.0}
    return out


def _baseline_task(spec: SceneSpec) -> dict[str, dict[str, float]]:
    return baseline_scene(build(spec))


def add_arguments(p) -> None:
    p.add_argument("--frames", type=int, default=None, help="frames per scene (default 60 with --quick, else 150)")


def command_options(settings: Settings) -> list[str]:
    frames = settings.options.get("frames")
    return [f"--frames {frames}"] if frames else []


def compute(settings: Settings, out: Output) -> dict:
    """Every method on every scene, scenes on ``settings.jobs`` processes; the option ``frames``
    overrides the scene length (default 60 quick, 150 full)."""
    quick, seed, jobs = settings.quick, settings.seed, settings.jobs
    t0 = time.perf_counter()
    frames = settings.options.get("frames") or (60 if quick else 150)
    specs = [SceneSpec(clip, start, kind, seed, frames) for clip, start in clips(quick) for kind in kinds(quick)]
    per_scene = [[spec.clip, spec.camera.value, r] for spec, r in zip(specs, pool_map(_baseline_task, specs, jobs))]
    return {"quick": quick, "seed": seed, "per_scene": per_scene, "frames": frames,
            "seconds": time.perf_counter() - t0, "jobs": jobs}


def render(data: dict, command: str, out: Output) -> str:
    """The section's Markdown from :func:`compute`'s records."""
    quick, seed, seconds = data["quick"], data["seed"], data["seconds"]
    frames = data.get("frames") or (60 if quick else 150)
    per_scene = [(clip, CameraKind(kind), r) for clip, kind, r in data["per_scene"]]
    keys = ("mm", "rel", "right", "bone_mm", "jitter")
    lines = [
        "## 2. Baselines",
        "",
        f"Command: `{command}`. The limb benchmark's scenes (`benchmarks.limbs`: "
        + ", ".join(f"{c} from frame {s}" for c, s in clips(quick))
        + f"; cameras {', '.join(k.value for k in kinds(quick))}; {frames} frames at 30 fps; 2 px noise, 5% "
        f"missing; scene seed `default_rng({seed})`), true cameras, true torso and true bone lengths for every "
        "method. Limb stage with its defaults (refinement on) except the prior; smoothing: "
        "`artraj.core.smoothing.smooth_motion` defaults (without marginals, which do not change the estimate). "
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
        f"of the articulated joints (m/s^3). Section time {seconds:.0f} s{jobs_clause(data)}; wall s per "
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
    lines += ["", f"The oracle's error agrees with `benchmarks.limbs.oracle` ({orc_check:.1f} mm over seen "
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
