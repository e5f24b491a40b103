"""The synthetic scenes of the paper benchmarks (figure3, baselines) and what they score.

A scene is :func:`artraj.core.synthetic.make_scene` on a shipped CMU clip (:data:`benchmarks.limbs.CLIPS`)
described by a :class:`SceneSpec` that carries its own seed, so a scene does not depend on which
worker process builds it. :func:`metrics` scores a reconstruction of it: the limb joints' error,
the paper's relative error (:func:`artraj.core.metrics.limb_relative_errors`), the share of decisive
frames on the right branch, the bone length error and the jitter.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from artraj.core.candidates import ray_sphere_candidates
from artraj.core.metrics import LIMB_IDX, PARENT_IDX, limb_relative_errors, mpjpe
from artraj.core.skeleton import JOINTS, TORSO, bone_lengths_from_positions
from artraj.core.smoothing import jitter
from artraj.core.synthetic import CameraKind, Scene, SceneOptions, make_scene
from artraj.core.tracks import Motion
from artraj.pipeline.mocap import load_mocap

from .limbs import CLIPS, DEFAULT_CLIPS

#: frames whose two candidates are closer than this are not counted for "right branch" (either is right)
DECISIVE_M = 0.05
#: the paper's relative error at 5% missing keypoints (Figure 3 (d), read off the plot)
PAPER_REL_ERROR_AT_5PCT = 0.13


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
    bone = np.linalg.norm(X[:, LIMB_IDX] - X[:, PARENT_IDX], axis=-1) - lengths[LIMB_IDX]
    es, ts = branch_sides(X, scene, lengths)
    counted = ts != 0
    return {
        "mm": 1000 * mpjpe(X, T, LIMB_IDX),
        "rel": float(np.nanmean(limb_relative_errors(X, T))),
        "right": float(np.mean(es[counted] == ts[counted])) if counted.any() else float("nan"),
        "bone_mm": 1000 * float(np.nanmean(np.abs(bone))),
        "jitter": limb_jitter(X, scene.motion.fps),
    }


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


def kinds(quick: bool) -> list[CameraKind]:
    return [CameraKind.STATIONARY_FAR, CameraKind.ORBIT90] if quick else list(CameraKind)


def clips(quick: bool):
    return DEFAULT_CLIPS[:1] if quick else DEFAULT_CLIPS


def cam_group(kind: CameraKind) -> str:
    return "moving" if kind.moving else "stationary"


def jobs_clause(data: dict) -> str:
    """How the section's points were scheduled (records stored before ``jobs`` existed: one process)."""
    jobs = data.get("jobs", 1)
    if jobs == 1:
        return ", one process"
    return (f" on {jobs} worker processes (`--jobs {jobs}`; every point carries its own seed, so the records "
            "are those of a serial run and only the times differ)")
