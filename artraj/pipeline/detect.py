"""``artraj detect RUN``: the person's 2D keypoints from RUN's video (or frames), on the CPU.

Writes ``RUN/keypoints2d.json`` (docs/formats.md) in the video's pixels, one
entry per video frame, with the detector's own scores (MediaPipe's
``visibility``; RTMPose's keypoint score) and a ``detector`` object saying
what ran and what it found. Then, unless ``--no-repair-swaps``, left/right
swaps of the detector are undone (:mod:`artraj.pipeline.keypoints.swaps`).

Which person (``--person``):

- ``auto`` (default): MediaPipe's own choice on whole frames, the most
  prominent person, tracked as MediaPipe tracks; the keypoints are then
  MediaPipe's, exactly. With RTMPose: the largest person in the first frame
  with anyone, followed by box overlap (as ``artraj keypoints`` does).
- ``X,Y``: the person under the pixel (X, Y) of the first frame where
  someone covers it, e.g. a point on their belly read off the first frame in
  any image viewer. MediaPipe then runs on a crop that follows them
  (:class:`~artraj.pipeline.keypoints.detectors.MediaPipeFollower`).

Nothing is written when no frame has the person: that is an error (exit 2).
"""

from __future__ import annotations

import argparse
import logging
import time
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path

from .options import add_dataclass_arguments, config_from_args, config_to_dict, option

HELP = "detect the person's 2D keypoints in RUN's video or frames (MediaPipe Pose, CPU)"
log = logging.getLogger(__name__)


class Backend(StrEnum):
    MEDIAPIPE = "mediapipe"  # ships its model, runs offline
    RTMPOSE = "rtmpose"  # rtmlib; downloads its models on first use


class Model(StrEnum):
    FULL = "full"
    LITE = "lite"
    HEAVY = "heavy"



@dataclass(frozen=True, kw_only=True)
class Config:
    """The detect stage's options: ``artraj detect``'s flags, the ``[detect]`` table of a configuration."""

    backend: Backend = option(Backend.MEDIAPIPE, "mediapipe (default: ships its model, runs offline) or rtmpose "
                                                 "(rtmlib; downloads its models on first use)")
    model: Model = option(Model.FULL, "model size (default full; MediaPipe's wheel ships only full)")
    person: str = option("auto", "who to follow: auto (the detector's most prominent person), or X,Y: a pixel on "
                                 "the person in the first frame", metavar="auto|X,Y")
    threshold: float = option(0.3, "keypoints scoring below this are null (default %(default)s)")
    no_repair_swaps: bool = option(False, "keep the detector's left/right labels as they are")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("run", type=Path, help="run folder with video.* or frames/")
    add_dataclass_arguments(p, Config)


def parse_person(text: str) -> tuple[float, float] | None:
    """None for ``auto``, else the pixel ``(x, y)`` of ``X,Y``; InputError otherwise."""
    from .errors import InputError

    if text == "auto":
        return None
    parts = text.split(",")
    try:
        x, y = (float(v) for v in parts)
    except ValueError:
        raise InputError(f"--person {text!r}: expected auto, or X,Y (a pixel on the person in the first frame)")\
            from None
    return x, y


def _source(run_dir: Path):
    """(description, frame count or None, image size or None, fps, iterator of (index, image))."""
    import cv2

    from .errors import InputError
    from .frames import VIDEO_SUFFIXES, find_video, iter_video, list_frames
    from .keypoints.context import DEFAULT_FPS, video_info

    if any(p.suffix.lower() in VIDEO_SUFFIXES for p in run_dir.glob("video.*")):
        video = find_video(run_dir)
        info = video_info(video)
        if info is None:
            raise InputError(f"{video}: OpenCV cannot open it as a video")
        fps = info.fps if info.fps > 0 else DEFAULT_FPS
        return str(video), info.n_frames or None, (info.width, info.height), fps, iter_video(video, desc="detect")
    frames_dir = run_dir / "frames"
    if not frames_dir.is_dir():
        raise InputError(f"{run_dir}: no video.* and no frames/ folder to detect the person in")
    frames = list_frames(frames_dir)
    if not frames:
        raise InputError(f"{frames_dir}: no images named by their frame number (000000.jpg, ...)")

    def images():
        from tqdm import tqdm

        for index, path in tqdm(frames, desc="detect", unit="frame"):
            image = cv2.imread(str(path))
            if image is None:
                raise InputError(f"{path}: cannot read this image (frame {index})")
            yield index, image

    log.warning("%s: no video, so the frame rate is unknown: using %g fps", frames_dir, DEFAULT_FPS)
    return str(frames_dir), frames[-1][0] + 1, None, DEFAULT_FPS, images()


def detect(run_dir: Path, *, backend: str = Config.backend, model: str = Config.model, person: str = Config.person,
           threshold: float = Config.threshold, repair: bool = not Config.no_repair_swaps):
    """Detect and follow one person in RUN's video or frames.

    Returns:
        (Keypoints2D in artraj15, the ``detector`` record for keypoints2d.json).
    """
    import numpy as np

    from artraj.core.tracks import Keypoints2D

    from .errors import InputError
    from .keypoints import detectors as D
    from .keypoints.mapping import to_artraj15
    from .keypoints.swaps import repair_swaps

    if not 0.0 <= threshold <= 1.0:
        raise InputError(f"--threshold {threshold}: expected a score in [0, 1]")
    point = parse_person(person)
    what, n_stated, size, fps, frames = _source(Path(run_dir))
    if backend == "mediapipe":
        layout = D.MEDIAPIPE_33
        net = D.MediaPipeFollower(model, point, threshold) if point else D.MediaPipePose(model)
    else:
        layout = D.COCO_17
        net = D.RTMPose(model)
    people: dict[int, list[np.ndarray]] = {}
    depths: dict[int, np.ndarray] = {}  # the followed person's depth per frame, where the detector gives one
    n = 0
    t0 = time.perf_counter()
    try:
        for index, image in frames:
            if size is None:
                size = (image.shape[1], image.shape[0])
            found = net(image)
            if found:
                people[index] = [p.raw for p in found]
                if len(found) == 1 and found[0].depth is not None:
                    depths[index] = found[0].depth
            n = index + 1
    finally:
        net.close()
    seconds = time.perf_counter() - t0
    n = max(n, n_stated or 0)
    chosen, summary = _choose(people, n, layout, backend, point, threshold)
    points = to_artraj15(layout, chosen, threshold)
    depth = None
    if depths and backend == "mediapipe":  # one person a frame: the depths are the chosen one's
        z = np.full(chosen.shape[:2], np.nan)
        for f, d in depths.items():
            z[f] = d
        # mapped as the points are (a joint made of several keypoints: their mean), seen where they are
        depth = to_artraj15(layout, np.stack([z, z, chosen[..., 2]], axis=-1), threshold)[..., 0]
        depth = np.where(np.isfinite(points[..., 0]), depth, np.nan)
    kp = Keypoints2D(points[..., :2], points[..., 2], size, fps, depth_px=depth)
    found = kp.seen.any(axis=1)
    if not found.any():
        raise InputError(f"{what}: no person found in any of its {n} frames"
                         + ("" if point is None else f" at --person {person}"))
    report = None
    if repair:
        kp, report = repair_swaps(kp)
    missing = np.flatnonzero(~found)
    record = {
        "backend": backend, "model": model, "person": person, "threshold": threshold,
        "source": Path(what).name, "frames": n, "frames_with_person": int(found.sum()),
        "frames_without_person": _ranges(missing),
        "swaps_repaired": None if report is None else report.repaired,
        "swapped_frames": None if report is None else _ranges(np.flatnonzero(report.labelling)),
        "jump_frames": None if report is None else _ranges(np.array(report.jumps, dtype=int)),
        "seconds": round(seconds, 2),
    }
    log.info("detect: %s (%s %s) on %s: the person in %d of %d frames (%.1f frames/s)%s", backend, model,
             summary, record["source"], found.sum(), n, n / max(seconds, 1e-9),
             "" if report is None else f"; left/right swaps repaired in {report.repaired} frames")
    if len(missing):
        log.warning("detect: no person in %d frames: %s", len(missing), record["frames_without_person"])
    if report is not None and report.jumps:
        log.warning("detect: the detector disagrees with itself in %d frames (a joint jumps more than half a "
                    "torso from one frame to the next): %s", len(report.jumps), record["jump_frames"])
    return kp, record


def _choose(people, n, layout, backend, point, threshold):
    """(N, K, 3) the followed person's raw keypoints per frame (NaN where absent), and a summary."""
    import numpy as np

    out = np.full((n, layout.size, 3), np.nan)
    if backend == "mediapipe":  # one person a frame, already the one followed
        for f, found in people.items():
            out[f] = found[0]
        return out, "auto" if point is None else f"following the person at {point[0]:g},{point[1]:g}"
    # several people a frame: follow one as `artraj keypoints` does (largest first, or the one under the point)
    from .keypoints.convert import _choose as follow_one
    from .keypoints.detections import Detections
    from .keypoints.mapping import seen_mask
    from .keypoints.tracking import keypoint_box

    det = Detections(layout)
    for f, found in people.items():
        for raw in found:
            det.add(f, raw)
    rank = 0
    if point is not None and people:
        boxes = [b for b in (keypoint_box(r[:, :2], seen_mask(r, threshold)) for r in people[min(people)])
                 if b is not None]
        boxes.sort(key=lambda b: -float(np.prod(b[2:] - b[:2])))
        inside = [r for r, b in enumerate(boxes) if np.all(point >= b[:2]) and np.all(point <= b[2:])]
        rank = inside[0] if inside else 0
    return follow_one(det, n, threshold, rank, min_iou=0.1, max_gap=30), "following by box overlap"


def _ranges(frames) -> str:
    """Frame numbers as ``"3-7, 12"``; ``""`` for none."""
    out, start = [], None
    frames = [int(f) for f in frames]
    for k, f in enumerate(frames):
        if start is None:
            start = f
        if k + 1 == len(frames) or frames[k + 1] != f + 1:
            out.append(str(start) if start == f else f"{start}-{f}")
            start = None
    return ", ".join(out)


def run_stage(config: Config, run_dir: Path) -> Path:
    """Detect the person in RUN's video or frames; returns the keypoints2d.json written."""
    from .formats import RunFolder, write_keypoints2d

    kp, record = detect(run_dir, backend=config.backend, model=config.model, person=config.person,
                        threshold=config.threshold, repair=not config.no_repair_swaps)
    record["config"] = config_to_dict(config)  # the [detect] options as given
    out = write_keypoints2d(RunFolder(run_dir).keypoints2d, kp, detector=record)
    log.info("wrote %s", out)
    return out


def run(args: argparse.Namespace) -> int:
    run_stage(config_from_args(Config, args), args.run)
    return 0
