"""The smoothing benchmark: the limb benchmark's scenes, before and after smoothing.

For every scene of :mod:`benchmarks.limbs` (its clips, camera kinds,
frame counts and seed; true cameras, torso and bone lengths, 2 px noise, 5%
missing), runs the limb stage (default options) and then the smoothing graph,
and prints the mean joint error of the articulated joints and the jitter
(mean norm of the third difference times fps^3, all joints) of both, with
the two targets: smoothed error never worse than the limb stage's, jitter at
least halved. Then times the smoothing of 300 frames x 15 joints (a
300-frame scene of the longest shipped clip, whose limb input is the truth
plus 3 cm Gaussian noise: the graph and the solver are the same whatever the
input's error), best of 3 runs, wall clock and process CPU time.

Run: ``python -m benchmarks smooth [--quick]``.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # as the CLI does: small matrices

import time  # noqa: E402

import numpy as np  # noqa: E402

from artraj.core.limbs import LimbOptions, reconstruct_limbs  # noqa: E402
from artraj.core.metrics import mpjpe  # noqa: E402
from artraj.core.skeleton import (  # noqa: E402
    JOINTS,
    LIMB_JOINTS,
    TORSO,
    Skeleton,
    bone_lengths_from_positions,
)
from artraj.core.smoothing import SmoothingOptions, jitter, smooth_motion  # noqa: E402
from artraj.core.synthetic import CameraKind, SceneOptions, make_scene  # noqa: E402
from artraj.core.tracks import Motion  # noqa: E402
from artraj.pipeline.mocap import load_mocap  # noqa: E402

from .limbs import CLIPS, DEFAULT_CLIPS, HELDOUT_CLIPS  # noqa: E402
from .output import Output  # noqa: E402
from .registry import Settings  # noqa: E402

TIMING_CLIP = "cmu01_01_playground_jumps_mb.bvh"  # the one shipped clip with 300 frames at 30 fps
TIMING_FRAMES = 300
TIMING_TARGET_S = 5.0


def _mean_error_mm(X: np.ndarray, truth: np.ndarray) -> float:
    li = [JOINTS.index(j) for j in LIMB_JOINTS]
    return 1000 * mpjpe(X, truth, li)


def scenes(quick: bool, seed: int, heldout: bool = False):
    """The limb benchmark's scenes (same clips, kinds, frames and seed as :func:`benchmarks.limbs.run`);
    ``heldout``: its held-out windows of the playground jumps instead (``HELDOUT_CLIPS``)."""
    pool = HELDOUT_CLIPS if heldout else DEFAULT_CLIPS
    clips = pool[:1] if quick else pool
    kinds = [CameraKind.STATIONARY_FAR, CameraKind.ORBIT90] if quick else list(CameraKind)
    frames = 60 if quick else 150
    for clip, start in clips:
        motion = load_mocap(CLIPS / clip)
        for kind in kinds:
            rng = np.random.default_rng(seed)
            yield (f"{clip} from {start}" if heldout else clip), kind, make_scene(motion, rng, SceneOptions(camera=kind, n_frames=frames, start_frame=start))


def time_300(options: SmoothingOptions, repeats: int = 3, seed: int = 0) -> tuple[float, float]:
    """Best-of-``repeats`` (wall s, CPU s) to smooth 300 frames x 15 joints with marginals."""
    rng = np.random.default_rng(seed)
    scene = make_scene(load_mocap(CLIPS / TIMING_CLIP), rng, SceneOptions(n_frames=TIMING_FRAMES))
    truth = scene.motion
    noisy = Motion(truth.positions_world + rng.normal(0, 0.03, truth.positions_world.shape), truth.fps, truth.joints)
    lengths = bone_lengths_from_positions(truth.positions_world)
    best_wall = best_cpu = float("inf")
    for _ in range(repeats):
        wall, cpu = time.perf_counter(), time.process_time()
        smooth_motion(noisy, scene.cameras, scene.keypoints, lengths, options)
        best_wall = min(best_wall, time.perf_counter() - wall)
        best_cpu = min(best_cpu, time.process_time() - cpu)
    return best_wall, best_cpu


def measure(quick: bool = False, seed: int = 0, options: SmoothingOptions | None = None,
            heldout: bool = False) -> dict:
    """One record per scene (limb stage, then smoothing with ``options``) and the 300-frame timing."""
    options = options or SmoothingOptions()
    ti = [JOINTS.index(j) for j in TORSO]
    rows = []
    for clip, kind, scene in scenes(quick, seed, heldout):
        truth = scene.motion.positions_world
        skel = Skeleton(lengths_m=bone_lengths_from_positions(truth))
        limbs, _ = reconstruct_limbs(scene.cameras, scene.keypoints, scene.motion.subset(TORSO), skel, LimbOptions())
        t0 = time.perf_counter()
        res = smooth_motion(limbs, scene.cameras, scene.keypoints, skel.lengths_m, options)
        seconds = time.perf_counter() - t0
        X = res.motion.positions_world
        d = res.diagnostics
        rows.append({"clip": clip, "camera": kind.value,
                     "limbs_mm": _mean_error_mm(limbs.positions_world, truth), "smoothed_mm": _mean_error_mm(X, truth),
                     "limbs_jitter": jitter(limbs.positions_world, limbs.fps), "smoothed_jitter": jitter(X, limbs.fps),
                     "truth_jitter": jitter(truth, limbs.fps),
                     "reprojection_px": [d["reprojection_rms_px_before"], d["reprojection_rms_px_after"]],
                     "torso_moved_mm": 1000 * float(np.mean(np.linalg.norm(X[:, ti] - limbs.positions_world[:, ti],
                                                                           axis=-1))),
                     "s": seconds})
    wall, cpu = time_300(options)
    return {"quick": quick, "seed": seed, "heldout": heldout, "rows": rows, "time_300": {"wall_s": wall, "cpu_s": cpu}}


def add_arguments(p) -> None:
    p.add_argument("--heldout", action="store_true",
                   help="the limb benchmark's held-out windows (playground jumps, 4 x 4 scenes) instead of its clips: "
                        "a check of the smoothing defaults on motion they were not chosen on")


def command_options(settings: Settings) -> list[str]:
    return ["--heldout"] if settings.options.get("heldout") else []


def compute(settings: Settings, out: Output) -> dict:
    return measure(settings.quick, settings.seed, heldout=bool(settings.options.get("heldout")))


def render(data: dict, command: str, out: Output | None = None) -> str:
    lines = [
        f"# Smoothing benchmark (`{command}`, seed {data['seed']})",
        "",
        ("The limb benchmark's held-out windows (playground jumps)" if data.get("heldout") else
         "The limb benchmark's scenes") + "; limb stage with default options, then `artraj smooth` defaults.",
        "Error: mean over the articulated joints (mm). Jitter: mean |third difference| x fps^3 (m/s^3), all joints.",
        "",
        "| clip | camera | limbs mm | smoothed mm | limbs jitter | smoothed jitter | jitter ratio | truth jitter "
        "| reproj px before/after | torso moved mm | smooth s |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in data["rows"]:
        j0, j1 = r["limbs_jitter"], r["smoothed_jitter"]
        lines.append(f"| {r['clip']} | {r['camera']} | {r['limbs_mm']:.1f} | {r['smoothed_mm']:.1f} | {j0:.0f} | "
                     f"{j1:.0f} | {j1 / j0:.2f} | {r['truth_jitter']:.0f} | {r['reprojection_px'][0]:.1f} / "
                     f"{r['reprojection_px'][1]:.1f} | {r['torso_moved_mm']:.1f} | {r['s']:.1f} |")
    ok_err = all(r["smoothed_mm"] <= r["limbs_mm"] for r in data["rows"])
    ok_jit = all(r["smoothed_jitter"] <= 0.5 * r["limbs_jitter"] for r in data["rows"])
    wall, cpu = data["time_300"]["wall_s"], data["time_300"]["cpu_s"]
    lines += [
        "",
        f"Smoothed error never worse than the limb stage's: {'yes' if ok_err else 'NO'}. "
        f"Jitter at least halved in every scene: {'yes' if ok_jit else 'NO'}.",
        "The torso is the truth in these scenes and is not counted in the error (the limb stage does not "
        "reconstruct it); the smoother moves it too (column 'torso moved'), as it does the root stage's torso "
        "in a real run.",
        f"{TIMING_FRAMES} frames x 15 joints (with marginals), best of 3: {wall:.2f} s wall, {cpu:.2f} s CPU "
        f"(target {TIMING_TARGET_S:g} s: {'met' if wall < TIMING_TARGET_S else 'NOT met'} on the wall clock, "
        f"{'met' if cpu < TIMING_TARGET_S else 'NOT met'} in CPU time; the machine is shared, so the wall clock "
        "includes waiting for the CPU).",
    ]
    return "\n".join(lines)
