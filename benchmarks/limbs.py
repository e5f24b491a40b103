"""The limb benchmark: synthetic scenes from the shipped CMU clips.

Every camera kind, 150 frames at 30 fps, 2 px noise, 5% missing, true cameras,
true torso and true bone lengths. Prints, per camera kind, the mean 3D error of
the reconstructed joints (mm) and the paper's relative error
||X - X_hat|| / ||X|| of each relative trajectory, for ``--prior none`` and the
default, next to the per-frame oracle (the candidate nearest the truth).
``--prior none`` runs the paper's pure method (frame-wise program eq. 10-12, no
priors, refinement in the program's basis); the default runs the segment program
with the anatomical priors and the larger penalised refinement basis.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from artraj.core.baselines import oracle_motion
from artraj.core.limbs import default_options, reconstruct_limbs
from artraj.core.metrics import mpjpe, relative_error
from artraj.core.priors import PriorKind
from artraj.core.skeleton import (
    JOINTS,
    LIMB_JOINTS,
    TORSO,
    Skeleton,
    bone_lengths_from_positions,
)
from artraj.core.synthetic import CameraKind, SceneOptions, make_scene
from artraj.pipeline.mocap import load_mocap

from .output import Output
from .registry import Settings

CLIPS = Path(__file__).resolve().parent.parent / "data_samples" / "mocap"
DEFAULT_CLIPS = (("cmu131_01_walk_bvh11.bvh", 60), ("cmu131_03_hop_bvh11.bvh", 90))
SPEED_CLIP, SPEED_FRAMES, SPEED_TARGET_S = "cmu01_01_playground_jumps_mb.bvh", 300, 2.0


def stage_cpu_seconds(repeats: int = 3, seed: int = 0, prior: PriorKind = PriorKind.LEARNED) -> float:
    """Best-of-``repeats`` CPU seconds of the default limb stage on 300 frames x 15 joints
    (the one shipped clip with 300 frames, orbiting camera, true torso; bone lengths from the
    height, so the lengths are measured from the rays as for a user). Process time, so a
    loaded machine hardly changes it; run under ``OPENBLAS_NUM_THREADS=1`` for one core."""
    rng = np.random.default_rng(seed)
    scene = make_scene(load_mocap(CLIPS / SPEED_CLIP), rng,
                       SceneOptions(camera=CameraKind.ORBIT90, n_frames=SPEED_FRAMES))
    root = scene.motion.subset(TORSO)
    extra = {}
    if prior is PriorKind.LEARNED:  # the stage's default, with the shipped prior
        from artraj.pipeline.prior import load_prior

        extra["pose_prior"] = load_prior()
    best = float("inf")
    for _ in range(repeats):
        cpu = time.process_time()
        reconstruct_limbs(scene.cameras, scene.keypoints, root, Skeleton(), default_options(prior, **extra))
        best = min(best, time.process_time() - cpu)
    return best


def oracle(scene, lengths: np.ndarray) -> np.ndarray:
    """(F, J) error of the per-frame candidate nearest the truth (:func:`artraj.core.baselines.oracle_motion`;
    NaN for torso and unseen)."""
    X = scene.motion.positions_world
    C, rays = scene.cameras.rays_world(scene.keypoints.points_px)
    err = np.full(X.shape[:2], np.nan)
    li = [JOINTS.index(j) for j in LIMB_JOINTS]
    err[:, li] = np.linalg.norm(oracle_motion(C, rays, X, lengths)[:, li] - X[:, li], axis=-1)
    return err


#: windows of a clip that the limb stage's defaults were not tuned on (another subject, another
#: activity): ``python -m benchmarks limbs-heldout``, a check that the benchmark's figures carry over
HELDOUT_CLIPS = tuple(("cmu01_01_playground_jumps_mb.bvh", start) for start in (10, 180, 350, 520))


def measure(quick: bool = False, seed: int = 0, *, clips: tuple[tuple[str, int], ...] = DEFAULT_CLIPS,
            speed: bool = True) -> dict:
    """One record per clip and camera kind: each prior's mean limb error (mm), relative error
    (:func:`artraj.core.metrics.relative_error`) and seconds, the oracle's error, branches certified;
    and, when ``speed`` and not ``quick``, the stage's CPU seconds on 300 frames."""
    clips = clips[:1] if quick else clips
    kinds = [CameraKind.STATIONARY_FAR, CameraKind.ORBIT90] if quick else list(CameraKind)
    frames = 60 if quick else 150
    li = [JOINTS.index(j) for j in LIMB_JOINTS]
    rows = []
    for clip, start in clips:
        motion = load_mocap(CLIPS / clip)
        for kind in kinds:
            rng = np.random.default_rng(seed)
            scene = make_scene(motion, rng, SceneOptions(camera=kind, n_frames=frames, start_frame=start))
            truth = scene.motion.positions_world
            lengths = bone_lengths_from_positions(truth)
            skel = Skeleton(lengths_m=lengths)
            root = scene.motion.subset(TORSO)
            row = {"clip": clip, "start": start, "camera": kind.value, "mm": {}, "rel": {}, "s": {}}
            for prior in (PriorKind.NONE, PriorKind.ANATOMICAL):
                t0 = time.perf_counter()
                est, results = reconstruct_limbs(scene.cameras, scene.keypoints, root, skel, default_options(prior))
                row["s"][prior.value] = time.perf_counter() - t0
                row["mm"][prior.value] = 1000 * mpjpe(est.positions_world, truth, li)
                row["rel"][prior.value] = relative_error(est.positions_world, truth)
                if prior is PriorKind.ANATOMICAL:
                    row["certified"] = int(sum(r.diagnostics()["certified"] for r in results))
            row["oracle_mm"] = 1000 * float(np.nanmean(oracle(scene, lengths)[:, li]))
            rows.append(row)
    data = {"quick": quick, "seed": seed, "frames": frames, "rows": rows}
    if speed and not quick:
        data["speed_s"] = {"learned": stage_cpu_seconds(), "anatomical": stage_cpu_seconds(prior=PriorKind.ANATOMICAL)}
    return data


def compute(settings: Settings, out: Output) -> dict:
    return measure(settings.quick, settings.seed)


def render(data: dict, command: str, out: Output | None = None) -> str:
    rows = data["rows"]
    lines = [
        f"# Limb benchmark (`{command}`, seed {data['seed']})",
        "",
        f"{data['frames']} frames at 30 fps, 2 px noise, 5% missing, true cameras, torso and bone lengths.",
        "",
        "| clip | camera | prior none mm | default mm | oracle mm | rel. err none | rel. err default | certified | s default |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    windows = len({r["clip"] for r in rows}) < len({(r["clip"], r["start"]) for r in rows})  # name the start
    for r in rows:
        label = f"{r['clip']} from {r['start']}" if windows else r["clip"]
        lines.append(
            f"| {label} | {r['camera']} | {r['mm']['none']:.1f} | {r['mm']['anatomical']:.1f} | {r['oracle_mm']:.1f} | "
            f"{r['rel']['none']:.3f} | {r['rel']['anatomical']:.3f} | {r['certified']}/{len(LIMB_JOINTS)} | "
            f"{r['s']['anatomical']:.1f} |")
    lines += [
        "",
        f"Mean over scenes: prior none {np.mean([r['mm']['none'] for r in rows]):.1f} mm, "
        f"default {np.mean([r['mm']['anatomical'] for r in rows]):.1f} mm, "
        f"oracle {np.mean([r['oracle_mm'] for r in rows]):.1f} mm.",
    ]
    if "speed_s" in data:
        sp = data["speed_s"]
        lines += ["", f"Stage speed: {SPEED_FRAMES} frames x 15 joints ({SPEED_CLIP}, orbit90) in {sp['learned']:.2f} s "
                      f"of CPU with the learned prior (the stage's default), {sp['anatomical']:.2f} s "
                      f"with the hand-set rules (best of 3, process time; target {SPEED_TARGET_S:.0f} s on one core)."]
    return "\n".join(lines)
