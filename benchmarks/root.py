"""The root benchmark: the torso on synthetic scenes from the shipped CMU clips (a walk, a hop, jumps).

Every camera kind, 150 frames at 30 fps, 2 px noise, 5% missing. Prints per
scene the median torso-joint error as a fraction of the camera distance with
the true cameras in metres, (a) with the true bone lengths and (b) from the
subject's height alone (the standing chain ankle-knee-hip-neck-head over its
fraction of the height in ``artraj.core.skeleton``'s table; the head's height in the
clip misleads on jumps); the
torso's orientation error and its planar flips (frames over 45 degrees off);
and, with the cameras put in unknown units (1 unit = 0.37 m), the error of the recovered scale by
the floor plane (the true floor given) and by the trajectory-basis search.

    python -m benchmarks root [--quick]
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from artraj.core.camera import CameraTrack
from artraj.core.root import RootOptions, reconstruct_root
from artraj.core.skeleton import (
    JOINTS,
    LENGTH_FRACTION_OF_HEIGHT,
    TORSO,
    Skeleton,
    bone_lengths_from_positions,
)
from artraj.core.synthetic import UP_WORLD, CameraKind, SceneOptions, make_scene
from artraj.pipeline.mocap import load_mocap

from .output import Output
from .registry import Settings

CLIPS = Path(__file__).resolve().parent.parent / "data_samples" / "mocap"
DEFAULT_CLIPS = (("cmu131_01_walk_bvh11.bvh", 60), ("cmu131_03_hop_bvh11.bvh", 90),
                 ("cmu01_01_playground_jumps_mb.bvh", 0))
UNIT_M = 0.37


def _orientation_error_deg(est: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Per frame, the angle between the torso frames (hips, shoulders, spine) of (F, 6, 3) torsos."""
    from .real import torso_axes

    cos = (np.trace(np.einsum("fji,fjk->fik", torso_axes(est, TORSO), torso_axes(truth, TORSO)), axis1=1,
                    axis2=2) - 1) / 2
    return np.degrees(np.arccos(np.clip(cos, -1, 1)))


def compute(settings: Settings, out: Output) -> dict:
    """One record per clip and camera kind, the medians over all scenes, and the stage's CPU time."""
    quick, seed = settings.quick, settings.seed
    clips = DEFAULT_CLIPS[:1] if quick else DEFAULT_CLIPS
    kinds = [CameraKind.STATIONARY_FAR, CameraKind.ORBIT90] if quick else list(CameraKind)
    frames = 60 if quick else 150
    from artraj.pipeline.prior import load_prior

    prior = load_prior()  # the stage's default: the learned prior on the torso's lean, where the up is known
    rows = []
    given_all, height_all, floor_all, basis_all, orient_all, flips = [], [], [], [], [], [0, 0]
    for clip, start in clips:
        motion = load_mocap(CLIPS / clip)
        for kind in kinds:
            scene = make_scene(motion, np.random.default_rng(seed),
                               SceneOptions(camera=kind, n_frames=frames, start_frame=start))
            X = scene.motion.positions_world
            truth = scene.motion.subset(TORSO).positions_world
            L = bone_lengths_from_positions(X)
            chain = ("l_knee", "l_ankle", "neck", "head")  # ankle to head, standing: 0.874 H in the table
            height = float(sum(L[JOINTS.index(j)] for j in chain) / sum(LENGTH_FRACTION_OF_HEIGHT[j] for j in chain))
            dist = np.median(np.linalg.norm(truth[:, 0] - scene.cameras.centers_world(), axis=1))
            t0 = time.perf_counter()
            rel = []
            for skel in (Skeleton(lengths_m=bone_lengths_from_positions(X)), None):
                r = reconstruct_root(scene.cameras, scene.keypoints, skel, RootOptions(height_m=height),
                                     pose_prior=prior)
                rel.append(np.linalg.norm(r.motion.positions_world - truth, axis=-1).ravel() / dist)
            ang = _orientation_error_deg(r.motion.positions_world, truth)
            orient_all.append(ang)
            flips[0] += int(np.sum(ang > 45))
            flips[1] += len(ang)
            given_all.append(rel[0])
            height_all.append(rel[1])
            T = scene.cameras.T_cam_world.copy()
            T[:, :3, 3] /= UNIT_M
            cams = CameraTrack(scene.cameras.intrinsics, T, "unknown")
            r = reconstruct_root(cams, scene.keypoints, None, RootOptions(height_m=height), floor=(UP_WORLD, 0.0),
                                 pose_prior=prior)
            fl = r.diagnostics["floor_scale"]["value"] / UNIT_M - 1
            bs = r.diagnostics["trajectory_basis_scale"]["value"]
            bs = np.nan if bs is None else bs / UNIT_M - 1
            floor_all.append(abs(fl))
            basis_all.append(abs(bs))
            rows.append({"clip": clip, "camera": kind.value, "given_rel": float(np.median(rel[0])),
                         "height_rel": float(np.median(rel[1])), "orientation_deg": float(np.median(ang)),
                         "orientation_p90_deg": float(np.percentile(ang, 90)), "flipped": int(np.sum(ang > 45)),
                         "frames": len(ang), "floor_scale_err": float(fl), "basis_scale_err": float(bs),
                         "s": time.perf_counter() - t0})
    # the stage's own cost, 300 frames (the unit): CPU time of this process, so a shared machine's
    # other jobs do not count
    long = make_scene(load_mocap(CLIPS / clips[0][0]), np.random.default_rng(seed),
                      SceneOptions(camera=CameraKind.STATIONARY_FAR, n_frames=300, fps=60.0, start_frame=0))
    cpu = {}
    for name, opts in (("with_proportions", RootOptions(fit_proportions=True)),
                       ("without", RootOptions(fit_proportions=False))):
        c0 = time.process_time()
        reconstruct_root(long.cameras, long.keypoints, None, opts, pose_prior=prior)
        cpu[name] = time.process_time() - c0
    summary = {"given_rel": float(np.median(np.concatenate(given_all))),
               "height_rel": float(np.median(np.concatenate(height_all))),
               "floor_scale_err": float(np.median(floor_all)), "basis_scale_err": float(np.nanmedian(basis_all)),
               "orientation_deg": float(np.median(np.concatenate(orient_all))), "flipped": flips[0],
               "frames": flips[1]}
    return {"quick": quick, "seed": seed, "frames": frames, "rows": rows, "cpu_300_s": cpu, "summary": summary}


def render(data: dict, command: str, out: Output | None = None) -> str:
    lines = [f"# Root benchmark (`{command}`, seed {data['seed']})", "",
             f"{data['frames']} frames at 30 fps, 2 px noise, 5% missing. Torso error: median over joints and frames, "
             "% of the camera distance. Scale error: cameras in unknown units (1 unit = 0.37 m).", "",
             "| clip | camera | lengths given | height only | orientation median / p90 deg | flipped frames "
             "| scale err, floor | scale err, basis search | s |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in data["rows"]:
        lines.append(f"| {r['clip']} | {r['camera']} | {r['given_rel'] * 100:.2f}% | {r['height_rel'] * 100:.2f}% "
                     f"| {r['orientation_deg']:.1f} / {r['orientation_p90_deg']:.1f} | {r['flipped']} of "
                     f"{r['frames']} | {r['floor_scale_err'] * 100:+.1f}% | {r['basis_scale_err'] * 100:+.1f}% "
                     f"| {r['s']:.1f} |")
    cpu, sm = data["cpu_300_s"], data["summary"]
    lines += ["", f"Root stage on 300 frames (a still camera, CPU s): {cpu['with_proportions']:.2f} with the torso's "
              f"proportions fitted (a given height), {cpu['without']:.2f} without."]
    lines += ["", f"Median torso error over all scenes: {sm['given_rel'] * 100:.2f}% with the "
              f"lengths, {sm['height_rel'] * 100:.2f}% from the height alone. "
              f"Median |scale error|: floor {sm['floor_scale_err'] * 100:.1f}%, "
              f"trajectory-basis search {sm['basis_scale_err'] * 100:.1f}%. Torso orientation (height only): "
              f"median {sm['orientation_deg']:.1f} deg; planar flips (over 45 deg off) in "
              f"{sm['flipped']} of {sm['frames']} frames."]
    return "\n".join(lines)
