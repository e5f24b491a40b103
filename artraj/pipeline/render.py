"""``artraj render``: a rendered video with ground truth, from motion capture.

Writes, into the run folder:

- ``frames/000000.jpg ...`` and ``video.mp4`` (mp4v): the subject as shaded
  capsules in a textured room with boxes, seen by the chosen camera path
  (hand-held jitter unless ``--no-jitter``);
- ``keypoints2d.json``: the projected joints as a detector gives them (pixel
  noise, scores, random and burst gaps, ``null`` out of the image, hidden
  joints dropped at ``--hidden-drop`` or kept as noisy low-score guesses);
- ``intrinsics.json``;
- ``truth/``, which no stage reads: ``cameras.json`` (metres),
  ``motion.json`` (all 15 joints), ``skeleton.json`` (true bone lengths),
  ``masks/000000.png ...`` (the visible person, 0/255) and ``hidden.json``
  (per frame and joint: 0 seen, 1 hidden by the body, 2 hidden by the scene).

Everything is rendered into a hidden folder beside ``--out`` and moved into
place at the end, so a failure leaves no partial run folder. Re-rendering
into an existing folder replaces exactly these outputs.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import secrets
import shutil
from pathlib import Path

HELP = "render a synthetic video with ground truth from motion capture"
log = logging.getLogger(__name__)

#: What ``artraj render`` writes at the top of a run folder (replaced on re-rendering).
OUTPUTS = ("frames", "video.mp4", "keypoints2d.json", "intrinsics.json", "truth")


def add_arguments(p: argparse.ArgumentParser) -> None:
    from artraj.core.synthetic import CameraKind

    from .mocap import add_mocap_arguments

    p.add_argument("mocap", type=Path, help="motion-capture file (.bvh, or .amc with its .asf)")
    p.add_argument("--out", type=Path, required=True, help="run folder to write")
    p.add_argument("--camera", choices=[c.value for c in CameraKind], default="orbit90", help="camera path")
    p.add_argument("--fps", type=float, default=30.0)
    p.add_argument("--frames", type=int, default=150, help="number of frames (at --fps)")
    p.add_argument("--start", type=int, default=0, help="first frame (at --fps)")
    p.add_argument("--size", default="960x540", help="image size WxH")
    p.add_argument("--hfov", type=float, default=None,
                   help="horizontal field of view, degrees (default: the narrowest of 40-100 that keeps the subject in view)")
    p.add_argument("--noise-px", type=float, default=2.0, help="keypoint pixel noise (std)")
    p.add_argument("--missing", type=float, default=0.03, help="fraction of keypoints dropped at random and in bursts")
    p.add_argument("--hidden-drop", type=float, default=0.8,
                   help="fraction of occluded joints (by the body or the scene) written as null; the rest are guesses")
    p.add_argument("--hidden-noise-px", type=float, default=6.0, help="extra noise (std) on the occluded joints kept")
    p.add_argument("--boxes", type=int, default=14, help="number of textured boxes in the room")
    p.add_argument("--occluder", action="store_true",
                   help="one more low box about 1 m in front of the subject in some frames' line of sight, "
                        "so the scene hides the feet now and then")
    p.add_argument("--no-jitter", action="store_true", help="no hand-held jitter")
    p.add_argument("--no-frames", action="store_true", help="write video.mp4 only, not frames/ (`artraj frames` extracts them)")
    p.add_argument("--jpeg-quality", type=int, default=92)
    p.add_argument("--video-bitrate", type=int, default=None, metavar="KBPS",
                   help="video.mp4 bit rate in kbit/s (default: OpenCV's, about 9,000 at 960x540)")
    p.add_argument("--seed", type=int, default=0)
    add_mocap_arguments(p)


def _check_args(args: argparse.Namespace) -> tuple[int, int]:
    from .errors import InputError
    from .synth import parse_size

    w, h = parse_size(args.size)
    if w < 64 or h < 64:
        raise InputError(f"--size {args.size!r}: expected at least 64x64 pixels")
    for name in ("missing", "hidden_drop"):
        value = getattr(args, name)
        if not 0 <= value <= 1:
            raise InputError(f"--{name.replace('_', '-')} {value}: expected a fraction in [0, 1]")
    if not args.fps > 0:
        raise InputError(f"--fps {args.fps}: expected a positive frame rate")
    if args.start < 0:
        raise InputError(f"--start {args.start}: expected a frame number >= 0")
    if args.frames < 2:
        raise InputError(f"--frames {args.frames}: expected at least 2")
    if args.hfov is not None and not 10 <= args.hfov <= 150:
        raise InputError(f"--hfov {args.hfov}: expected degrees in [10, 150]")
    if not 1 <= args.jpeg_quality <= 100:
        raise InputError(f"--jpeg-quality {args.jpeg_quality}: expected 1-100")
    if args.video_bitrate is not None and args.video_bitrate < 100:
        raise InputError(f"--video-bitrate {args.video_bitrate}: expected at least 100 kbit/s")
    if args.noise_px < 0 or args.hidden_noise_px < 0 or args.boxes < 0:
        raise InputError("--noise-px, --hidden-noise-px and --boxes must not be negative")
    if not args.mocap.is_file():
        raise InputError(f"{args.mocap}: no such motion-capture file")
    if args.out.exists() and not args.out.is_dir():
        raise InputError(f"--out {args.out}: exists and is not a folder")
    return w, h


def _move_into_place(tmp: Path, out: Path) -> None:
    """Move the rendered outputs from ``tmp`` into ``out`` (replacing earlier renders) and remove ``tmp``."""
    if not out.exists():
        os.replace(tmp, out)
        return
    for name in OUTPUTS:  # every earlier output goes, also one this render does not write (stale frames/)
        src, dst = tmp / name, out / name
        if dst.is_dir() and not dst.is_symlink():
            shutil.rmtree(dst)
        elif dst.exists() or dst.is_symlink():
            dst.unlink()
        if src.exists():
            os.replace(src, dst)
    shutil.rmtree(tmp)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from artraj.core.skeleton import Skeleton, bone_lengths_from_positions
    from artraj.core.synthetic import CameraKind, SceneOptions
    from artraj.core.synthetic import Scene as SyntheticScene

    from .atomic import write_text_atomic
    from .errors import InputError
    from .formats import write_skeleton
    from .mocap import load_mocap_from_args
    from .rendering.detector import apply_occlusion
    from .rendering.renderer import make_rendered_scene, room_for, write_frames
    from .synth import write_detections, write_truth

    w, h = _check_args(args)
    motion = load_mocap_from_args(args.mocap, args)
    opts = SceneOptions(
        camera=CameraKind(args.camera), fps=args.fps, n_frames=args.frames, start_frame=args.start,
        width=w, height=h, hfov_deg=args.hfov, jitter=not args.no_jitter, noise_px=args.noise_px,
        missing=args.missing,
    )
    rng_scene, rng_room, rng_detector = (np.random.default_rng(s) for s in np.random.SeedSequence(args.seed).spawn(3))
    try:
        scene = make_rendered_scene(motion, rng_scene, opts)
    except ValueError as e:
        raise InputError(f"{args.mocap}: {e}") from None
    room = room_for(scene, rng_room, n_boxes=args.boxes, occluder=args.occluder)

    out = args.out
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.parent / f".{out.name}.render-{os.getpid()}-{secrets.token_hex(4)}"
    tmp.mkdir()
    from tqdm import tqdm

    bar = tqdm(total=args.frames, desc="render", unit="frame", disable=None, leave=False)
    try:
        stats = write_frames(
            out, scene, room,
            frames_dir=None if args.no_frames else tmp / "frames",
            video_path=tmp / "video.mp4", masks_dir=tmp / "truth" / "masks",
            jpeg_quality=args.jpeg_quality, video_bitrate_kbps=args.video_bitrate,
            progress=lambda f: bar.update(1),
        )
        bar.close()
        kp = apply_occlusion(scene.keypoints, stats.hidden > 0, rng_detector,
                             drop_rate=args.hidden_drop, guess_noise_px=args.hidden_noise_px)
        observed = SyntheticScene(scene.motion, scene.cameras, kp, opts)
        write_detections(tmp, observed)
        write_truth(tmp, observed)
        lengths = bone_lengths_from_positions(scene.motion.positions_world)
        write_skeleton(tmp / "truth" / "skeleton.json", Skeleton(lengths_m=lengths))
        hidden_doc = {"format": "artraj.render_hidden/1", "joints": list(scene.motion.joints),
                      "codes": {"0": "seen", "1": "hidden by the body", "2": "hidden by the scene"},
                      "frames": [{"index": f, "hidden": stats.hidden[f].astype(int).tolist()}
                                 for f in range(stats.n_frames)]}
        write_text_atomic(tmp / "truth" / "hidden.json", json.dumps(hidden_doc, separators=(",", ":")) + "\n")
        _move_into_place(tmp, out)
    except BaseException:
        bar.close()
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    F = stats.n_frames
    log.info("rendered %s: %d frames %dx%d, %s camera, %.0f%% keypoints seen, %.1f%% joints occluded",
             out, F, w, h, opts.camera, 100 * kp.seen.mean(), 100 * (stats.hidden > 0).mean())
    log.info("speed: %.1f frames/s drawing, %.1f frames/s with encoding (%.1f s; CPU time: %.1f and %.1f frames/s)",
             F / stats.render_s, F / stats.total_s, stats.total_s, F / stats.render_cpu_s, F / stats.total_cpu_s)
    return 0
