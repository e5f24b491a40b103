"""``artraj synth``: a synthetic run folder with ground truth, from motion capture.

Writes keypoints2d.json, intrinsics.json, cameras.json (the true cameras, in
metres), root.json (the true torso joints), skeleton.json (the true bone
lengths) and ``truth/cameras.json`` + ``truth/motion.json`` (all 15 joints),
which no stage reads.
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

HELP = "write a synthetic run folder (with ground truth) from motion capture"
log = logging.getLogger(__name__)


def add_arguments(p: argparse.ArgumentParser) -> None:
    from artraj.core.synthetic import CameraKind

    from .mocap import add_mocap_arguments

    p.add_argument("mocap", type=Path, help="motion-capture file (.bvh, or .amc with its .asf)")
    p.add_argument("--out", type=Path, required=True, help="run folder to write")
    p.add_argument("--camera", choices=[c.value for c in CameraKind], default="orbit90")
    p.add_argument("--fps", type=float, default=30.0)
    p.add_argument("--frames", type=int, default=150, help="number of frames (at --fps)")
    p.add_argument("--start", type=int, default=0, help="first frame (at --fps)")
    p.add_argument("--size", default="960x540", help="image size WxH")
    p.add_argument("--noise-px", type=float, default=2.0, help="Gaussian pixel noise (std)")
    p.add_argument("--missing", type=float, default=0.05, help="fraction of keypoints dropped")
    p.add_argument("--no-jitter", action="store_true", help="no hand-held jitter")
    p.add_argument("--seed", type=int, default=0)
    add_mocap_arguments(p)


def parse_size(text: str) -> tuple[int, int]:
    from .errors import InputError

    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise InputError(f"--size {text!r}: expected WIDTHxHEIGHT, e.g. 960x540") from None
    if w <= 0 or h <= 0:
        raise InputError(f"--size {text!r}: width and height must be positive")
    return w, h


def write_scene(out: Path, scene) -> None:
    """Write a :class:`artraj.core.synthetic.Scene` as a run folder."""
    from artraj.core.skeleton import Skeleton, bone_lengths_from_positions
    from artraj.core.synthetic import root_motion

    from .formats import RunFolder, write_cameras, write_root, write_skeleton

    run = RunFolder(out)
    truth = scene.motion
    write_detections(out, scene)
    write_cameras(run.cameras, scene.cameras)
    write_root(run.root_json, root_motion(truth))
    write_skeleton(run.skeleton, Skeleton(lengths_m=bone_lengths_from_positions(truth.positions_world)))
    write_truth(out, scene)


def write_detections(out: Path, scene) -> None:
    """What a run starts from: keypoints2d.json and intrinsics.json of a scene (also used by ``artraj render``)."""
    from .formats import RunFolder, write_intrinsics, write_keypoints2d

    run = RunFolder(out)
    write_keypoints2d(run.keypoints2d, scene.keypoints)
    write_intrinsics(run.intrinsics, scene.cameras.intrinsics)


def write_truth(out: Path, scene) -> None:
    """truth/cameras.json and truth/motion.json (all 15 joints) of a scene (also used by ``artraj render``)."""
    from .formats import RunFolder, write_cameras, write_motion

    run = RunFolder(out)
    write_cameras(run.truth_cameras, scene.cameras)
    write_motion(run.truth_motion, scene.motion)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from artraj.core.synthetic import CameraKind, SceneOptions, make_scene

    from .errors import InputError
    from .mocap import load_mocap_from_args

    w, h = parse_size(args.size)
    if not 0 <= args.missing < 1:
        raise InputError(f"--missing {args.missing}: expected a fraction in [0, 1)")
    motion = load_mocap_from_args(args.mocap, args)
    opts = SceneOptions(
        camera=CameraKind(args.camera), fps=args.fps, n_frames=args.frames, start_frame=args.start,
        width=w, height=h, jitter=not args.no_jitter, noise_px=args.noise_px, missing=args.missing,
    )
    try:
        scene = make_scene(motion, np.random.default_rng(args.seed), opts)
    except ValueError as e:
        raise InputError(f"{args.mocap}: {e}") from None
    write_scene(args.out, scene)
    seen = scene.keypoints.seen.mean()
    log.info("wrote %s: %d frames, %s camera, %.0f%% keypoints seen", args.out, opts.n_frames, opts.camera, 100 * seen)
    return 0
