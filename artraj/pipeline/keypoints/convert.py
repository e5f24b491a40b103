"""Detecting a keypoint file's format and turning it into artraj15 :class:`Keypoints2D`.

``import_keypoints`` reads the file in its own layout (:mod:`.openpose`,
:mod:`.coco`, :mod:`.mediapipe`, :mod:`.csvfile`), converts normalised
coordinates to pixels, follows one person (:mod:`.tracking`) and maps that
person's keypoints to artraj15 with a confidence threshold (:mod:`.mapping`).
The image size, frame rate and frame count come from the arguments or the
folders around the input (:mod:`.context`).
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

import numpy as np

from artraj.core.tracks import Keypoints2D

from .. import _json as J
from ..errors import InputError
from . import FORMATS, context
from .detections import Detections
from .mapping import DEFAULT_THRESHOLD, seen_mask, to_artraj15
from .tracking import Candidate, follow, keypoint_box

log = logging.getLogger(__name__)

PathLike = str | os.PathLike[str]

#: More frames than this (over 9 hours at 30 fps) means the numbers are not frame numbers.
MAX_FRAMES = 1_000_000


def detect_format(path: PathLike) -> str:
    """The format of a keypoint file or folder: one of :data:`FORMATS`.

    A folder holding ``*_keypoints.json`` files is OpenPose, a folder holding
    ``keypoints2d.json`` is artraj; a ``.csv`` file with the header
    ``frame,joint,x,y[,score]`` is CSV; a JSON file is told apart by its
    contents. Raises InputError saying what was found otherwise.
    """
    from .coco import looks_like_coco
    from .csvfile import REQUIRED, looks_like_csv
    from .mediapipe import looks_like_mediapipe
    from .openpose import SUFFIX, looks_like_openpose

    p = Path(path)
    if p.is_dir():
        if any(q.name.endswith(SUFFIX) for q in p.iterdir()):
            return "openpose"
        if (p / "keypoints2d.json").is_file():
            return "artraj"
        raise InputError(f"{p}: a folder without OpenPose files (*{SUFFIX}) or keypoints2d.json; "
                         "give the keypoint file itself")
    if not p.exists():
        raise InputError(f"{p}: file not found")
    if p.suffix.lower() == ".csv":
        if looks_like_csv(p):
            return "csv"
        raise InputError(f"{p}: a .csv file without the header {','.join(REQUIRED)},score")
    where, doc = J.load_document(p)
    if isinstance(doc, dict) and isinstance(doc.get("format"), str):
        if doc["format"].startswith("artraj.keypoints2d"):
            return "artraj"
        raise where.error("format", f"{doc['format']!r} is not a keypoint file, expected 'artraj.keypoints2d/1'")
    for name, test in (("openpose", looks_like_openpose), ("coco", looks_like_coco),
                       ("mediapipe", looks_like_mediapipe)):
        if test(doc):
            return name
    raise InputError(f"{p}: cannot tell the keypoint format (not OpenPose {{people: [...]}}, COCO "
                     "[{image_id, keypoints, ...}], MediaPipe [[{x, y, visibility} x 33], ...] nor artraj); "
                     "pass --format")


def find_keypoints(folder: PathLike) -> tuple[Path, str] | None:
    """The one keypoint input in a folder (for ``artraj run INPUT``), with its format; None if there is none.

    Looked at: ``keypoints2d.json``; the folder itself and its subfolders
    when they hold OpenPose ``*_keypoints.json`` files; ``*.csv`` files with
    the CSV header; other ``*.json`` files that :func:`detect_format` recognises.
    Raises InputError listing the candidates when there is more than one.
    """
    from .csvfile import looks_like_csv
    from .openpose import SUFFIX

    root = Path(folder)
    if not root.is_dir():
        raise InputError(f"{root}: not a folder")
    if (root / "keypoints2d.json").is_file():
        return root / "keypoints2d.json", "artraj"
    found: list[tuple[Path, str]] = []
    for d in [root, *sorted(p for p in root.iterdir() if p.is_dir())]:
        if any(q.name.endswith(SUFFIX) for q in d.iterdir()):
            found.append((d, "openpose"))
    for p in sorted(root.iterdir()):
        if not p.is_file() or p.name.endswith(SUFFIX):
            continue
        if p.suffix.lower() == ".csv" and looks_like_csv(p):
            found.append((p, "csv"))
        elif p.suffix.lower() == ".json":
            try:
                fmt = detect_format(p)
            except InputError:
                continue  # another run-folder file (intrinsics.json, ...) or not keypoints
            found.append((p, fmt))
    if len(found) > 1:
        raise InputError(f"{root}: several keypoint inputs ({', '.join(f'{p.name} ({f})' for p, f in found)}); "
                         "expected one, or convert one with `artraj keypoints`")
    return found[0] if found else None


def context_folders(path: PathLike, run_dir: PathLike | None) -> list[Path]:
    """Folders searched for intrinsics.json, frames/ and a video: the run, the input's folder, the input."""
    p = Path(path)
    out = [Path(run_dir)] if run_dir is not None else []
    out.append(p.parent if p.parent != Path("") else Path("."))
    if p.is_dir():
        out.append(p)
    seen: list[Path] = []
    for d in out:
        if d.resolve() not in [s.resolve() for s in seen]:
            seen.append(d)
    return seen


def import_keypoints(
    path: PathLike,
    format: str = "auto",
    *,
    run_dir: PathLike | None = None,
    image_size: tuple[int, int] | None = None,
    fps: float | None = None,
    n_frames: int | None = None,
    threshold: float = DEFAULT_THRESHOLD,
    person: int = 0,
    first_id: int | None = None,
    coco_images: PathLike | None = None,
    min_iou: float = 0.1,
    max_gap: int = 30,
) -> Keypoints2D:
    """Read keypoints in any supported format as artraj15 :class:`Keypoints2D`.

    Args:
        path: the keypoint file, or OpenPose's folder of per-frame files.
        format: one of :data:`FORMATS`, or "auto" (:func:`detect_format`).
        run_dir: the run folder (searched first for intrinsics.json, frames/, video).
        image_size, fps, n_frames: override what the folders say (:mod:`.context`).
        threshold: keypoints scoring below it are null.
        person: which person to follow, by box size in the first frame with
            people (0: the largest).
        first_id, coco_images: COCO frame numbering (:mod:`.coco`).
        min_iou, max_gap: linking boxes across frames (:mod:`.tracking`).
    Returns:
        Keypoints2D with every frame 0..N-1; frames without keypoints are all NaN.
    """
    if format == "auto":
        format = detect_format(path)
    if format not in FORMATS:
        raise InputError(f"--format {format!r}: unknown, expected one of auto, {', '.join(FORMATS)}")
    if not 0.0 <= threshold <= 1.0:
        raise InputError(f"--threshold {threshold}: expected a score in [0, 1]")
    folders = context_folders(path, run_dir)
    if format == "artraj":
        return _read_artraj(Path(path), image_size, fps, n_frames)
    det = _read(Path(path), format, folders, first_id, coco_images)
    if not any(det.people.values()):  # all-null keypoints are nothing to reconstruct from
        raise InputError(f"{path}: no person in any frame ({det.source}); expected the keypoints of one "
                         "person in at least one frame")
    n, n_from = context.frame_count(n_frames, folders, det.frames_listed)
    if n > MAX_FRAMES:
        raise InputError(f"{path}: {n} frames (from {n_from}), expected at most {MAX_FRAMES}: are the numbers "
                         "in the file names (or image ids) frame numbers? see --first-id, --frames")
    if det.frames_listed > n:
        raise InputError(f"{path}: keypoints for frame {det.frames_listed - 1}, but there are {n} frames "
                         f"(from {n_from}); expected frames 0..{n - 1}")
    size, size_from = context.image_size(image_size, folders)
    rate, fps_from = context.frame_rate(fps, folders)
    if det.normalised:
        for people in det.people.values():
            for raw in people:
                raw[:, 0] = raw[:, 0] * size[0] - 0.5
                raw[:, 1] = raw[:, 1] * size[1] - 0.5
    chosen = _choose(det, n, threshold, person, min_iou, max_gap)
    points = to_artraj15(det.layout, chosen, threshold)
    kp = Keypoints2D(points[..., :2], points[..., 2], size, rate)
    _report(kp, det, n_from, size_from, fps_from)
    return kp


def _read(path: Path, format: str, folders: list[Path], first_id: int | None,
          coco_images: PathLike | None) -> Detections:
    if format == "openpose":
        from .openpose import read_openpose

        return read_openpose(path)
    if path.is_dir():
        raise InputError(f"{path}: a folder, expected a {format} file")
    if format == "coco":
        from .coco import read_coco

        return read_coco(path, coco_images, first_id)
    if format == "mediapipe":
        from .mediapipe import read_mediapipe

        return read_mediapipe(path)
    from .csvfile import read_csv

    return read_csv(path)


def _read_artraj(path: Path, image_size: tuple[int, int] | None, fps: float | None,
                 n_frames: int | None) -> Keypoints2D:
    from ..formats import read_keypoints2d

    path = path / "keypoints2d.json" if path.is_dir() else path
    kp = read_keypoints2d(path)
    log.info("%s: %d frames, %dx%d px, %g fps", path, kp.n_frames, *kp.image_size, kp.fps)
    if n_frames is not None and n_frames != kp.n_frames:
        raise InputError(f"{path}: {kp.n_frames} frames, but --frames {n_frames}")
    if image_size is None and fps is None:
        return kp
    return Keypoints2D(kp.points_px, kp.scores, image_size or kp.image_size, fps or kp.fps, kp.joints, kp.depth_px)


def _choose(det: Detections, n: int, threshold: float, person: int, min_iou: float,
            max_gap: int) -> np.ndarray:
    """(N, K, 3): the followed person's keypoints per frame, NaN where absent."""
    out = np.full((n, det.layout.size, 3), np.nan)
    crowded = max((len(p) for p in det.people.values()), default=0) > 1
    if not crowded:
        if person != 0:
            raise InputError(f"--person {person}: at most one person per frame in this input, expected --person 0")
        for f, people in det.people.items():
            out[f] = people[0]
        return out
    candidates: list[list[Candidate]] = [[] for _ in range(n)]
    for f, people in det.people.items():
        for i, raw in enumerate(people):
            seen = seen_mask(raw, threshold)
            box = keypoint_box(raw[:, :2], seen)
            if box is not None:
                candidates[f].append(Candidate(i, box, float(raw[seen, 2].mean())))
    picked, summary = follow(candidates, person, min_iou, max_gap)
    log.info("%s", summary)
    for f, i in enumerate(picked):
        if i is not None:
            out[f] = det.people[f][i]
    return out


def _report(kp: Keypoints2D, det: Detections, n_from: str, size_from: str, fps_from: str) -> None:
    seen = kp.seen
    w, h = kp.image_size
    pts = kp.points_px[seen]
    outside = int(np.sum((pts[:, 0] < -0.5) | (pts[:, 0] > w - 0.5) | (pts[:, 1] < -0.5) | (pts[:, 1] > h - 0.5)))
    log.info("%s: %d frames (from %s), %dx%d px (from %s), %g fps (from %s); %d frames with keypoints, "
             "%.0f%% of joints seen", det.source, kp.n_frames, n_from, w, h, size_from, kp.fps, fps_from,
             int(seen.any(axis=1).sum()), 100 * seen.mean() if seen.size else 0)
    if not len(pts):
        log.warning("no keypoints in any frame of %s (threshold too high, or the wrong person?)", det.source)
    elif np.abs(pts).max() <= 1.0 and min(w, h) > 10:
        log.warning("every keypoint lies within 1 px of the image corner: were the coordinates normalised "
                    "(OpenPose --keypoint_scale)? artraj expects pixels")
    elif outside:
        log.warning("%d of %d keypoints lie outside the %dx%d image: is the image size right "
                    "(or were the coordinates normalised)?", outside, len(pts), w, h)
