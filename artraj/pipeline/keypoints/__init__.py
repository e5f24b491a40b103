"""``artraj keypoints``: import 2D keypoints from other tools as ``RUN/keypoints2d.json``.

Formats (``docs/keypoints.md``): OpenPose JSON (BODY_25 or COCO-18, one file
per frame), COCO keypoint results (17 keypoints, several people per image),
MediaPipe Pose (33 landmarks, normalised), artraj's plain CSV, and
keypoints2d.json itself. For code, :func:`find_keypoints`, :func:`detect_format`
and :func:`import_keypoints` (in :mod:`.convert`) are what ``artraj run`` calls;
they are importable from here without loading numpy for ``artraj --help``.
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path
from typing import Any

HELP = "import 2D keypoints (OpenPose, COCO, MediaPipe, CSV) as keypoints2d.json"
log = logging.getLogger(__name__)

#: Formats ``import_keypoints`` reads; "artraj" is this project's own keypoints2d.json.
FORMATS: tuple[str, ...] = ("openpose", "coco", "mediapipe", "csv", "artraj")

_LAZY = ("detect_format", "import_keypoints", "find_keypoints")


def __getattr__(name: str) -> Any:
    # PEP 562: the API without importing numpy when only the CLI parser is built.
    if name in _LAZY:
        from . import convert

        return getattr(convert, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("input", type=Path, metavar="IMPORT",
                   help="keypoint file, or OpenPose's folder of *_keypoints.json files")
    p.add_argument("--format", default="auto", choices=["auto", *FORMATS],
                   help="input format (default: detected from the file)")
    p.add_argument("--out", type=Path, required=True, metavar="RUN", help="run folder to write keypoints2d.json in")
    p.add_argument("--size", help="image size WxH (default: intrinsics.json, frames/ or the video in RUN or "
                   "beside IMPORT)")
    p.add_argument("--fps", type=float, help="frames per second (default: the video's, else 30)")
    p.add_argument("--frames", type=int, help="number of frames (default: images in frames/, else the highest "
                   "frame in the keypoints + 1)")
    p.add_argument("--threshold", type=float, default=0.3,
                   help="confidence below which a keypoint is null (default 0.3)")
    p.add_argument("--person", type=int, default=0,
                   help="person to follow: 0 = largest in the first frame with people, 1 = next, ...")
    p.add_argument("--first-id", type=int, help="COCO: the image_id of frame 0 (default: the smallest id)")
    p.add_argument("--coco-images", type=Path, metavar="FILE",
                   help="COCO: a file with an 'images' list [{id, file_name}]; frames in file-name order")
    p.add_argument("--min-iou", type=float, default=0.1, help="least box overlap that links a person across frames")
    p.add_argument("--max-gap", type=int, default=30, help="frames a followed person may be missing and be found again")


def import_into(path: Path, run_dir: Path, format: str = "auto", **options: Any) -> Path:
    """Import a keypoint file as RUN/keypoints2d.json; returns the file written.

    ``options``: those of :func:`import_keypoints` (image size, fps, person, ...).
    The source format is recorded as the file's ``detector.backend``: the root
    stage places the torso by the detector's own keypoint definitions
    (MediaPipe's and COCO's hips are not joint centres).
    """
    from ..formats import RunFolder, write_keypoints2d
    from .convert import detect_format, import_keypoints

    kp = import_keypoints(path, format, run_dir=run_dir, **options)
    fmt = detect_format(path) if format == "auto" else format
    out = write_keypoints2d(RunFolder(run_dir).keypoints2d, kp,
                            detector={"backend": fmt, "imported_from": Path(path).name})
    log.info("wrote %s", out)
    return out


def run(args: argparse.Namespace) -> int:
    from ..synth import parse_size

    import_into(args.input, args.out, args.format, image_size=parse_size(args.size) if args.size else None,
                fps=args.fps, n_frames=args.frames, threshold=args.threshold, person=args.person,
                first_id=args.first_id, coco_images=args.coco_images, min_iou=args.min_iou, max_gap=args.max_gap)
    return 0
