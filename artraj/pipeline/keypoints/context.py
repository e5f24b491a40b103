"""Where the image size, frame rate and frame count come from when the keypoints do not say.

Searched in order, first found wins (``folders`` are the run folder, then the
folder holding the import and the import itself if it is a folder):

- image size: ``--size WxH``; ``intrinsics.json`` in a folder; a folder's
  video (``video.*``, or any .mp4/.mov/.avi/.mkv/.webm/.m4v); the first image
  of a folder's ``frames/``; otherwise an error. The video comes before the
  frames because ``artraj frames --max-size`` may have shrunk the frames,
  while keypoints are in the video's pixels (the camera stage rescales).
- frame rate: ``--fps``; a folder's video; otherwise 30 with a warning.
- frame count: ``--frames N``; otherwise the most of: the frame count a
  folder's video states, the highest frame number of the images in
  ``frames/`` plus one (``artraj frames`` names images by their frame in the
  video, so ``--stride 3`` gives 000000, 000003, ...; images not named by a
  number count one each), and the highest frame the keypoints mention plus
  one. A keypoint's frame is always its frame in the video.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

from ..errors import InputError
from .detections import natural_key

log = logging.getLogger(__name__)

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")
VIDEO_SUFFIXES = (".mp4", ".mov", ".avi", ".mkv", ".webm", ".m4v")
DEFAULT_FPS = 30.0


def frame_images(folders: list[Path]) -> list[Path]:
    """The images of the first ``frames/`` folder that has any, in natural name order."""
    for d in folders:
        frames = d / "frames"
        if frames.is_dir():
            images = [p for p in frames.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file()]
            if images:
                return sorted(images, key=lambda p: natural_key(p.name))
    return []


def frames_in_images(images: list[Path]) -> int:
    """Frames the images of ``frames/`` cover: the highest number naming one, plus one (else their count)."""
    if images and all(p.stem.isdigit() for p in images):
        return max(int(p.stem) for p in images) + 1
    return len(images)


def find_video(folders: list[Path]) -> Path | None:
    for d in folders:
        if not d.is_dir():
            continue
        videos = sorted(p for p in d.iterdir() if p.suffix.lower() in VIDEO_SUFFIXES and p.is_file())
        preferred = [p for p in videos if p.stem == "video"]
        if preferred or videos:
            return (preferred or videos)[0]
    return None


@dataclass(frozen=True)
class VideoInfo:
    width: int
    height: int
    fps: float
    n_frames: int  # as the container states it; 0 when it does not


def video_info(path: Path) -> VideoInfo | None:
    import cv2

    cap = cv2.VideoCapture(str(path))
    try:
        if not cap.isOpened():
            return None
        info = VideoInfo(int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT)),
                         float(cap.get(cv2.CAP_PROP_FPS)), max(int(cap.get(cv2.CAP_PROP_FRAME_COUNT)), 0))
    finally:
        cap.release()
    return info if info.width > 0 and info.height > 0 else None


def image_size(explicit: tuple[int, int] | None, folders: list[Path]) -> tuple[tuple[int, int], str]:
    """(width, height) and where it came from."""
    if explicit is not None:
        return (int(explicit[0]), int(explicit[1])), "--size"
    from ..formats import read_intrinsics

    for d in folders:
        p = d / "intrinsics.json"
        if p.is_file():
            intr = read_intrinsics(p)
            return (int(intr.width), int(intr.height)), str(p)
    video = find_video(folders)
    info = video_info(video) if video else None
    if info:
        return (info.width, info.height), str(video)
    images = frame_images(folders)
    if images:
        import cv2

        img = cv2.imread(str(images[0]), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise InputError(f"{images[0]}: cannot read this image (to get the image size); pass --size WxH")
        return (int(img.shape[1]), int(img.shape[0])), str(images[0])
    where = ", ".join(str(d) for d in folders) or "(no folder)"
    raise InputError(f"image size unknown: no intrinsics.json, frames/ or video in {where}; "
                     "pass --size WIDTHxHEIGHT")


def frame_rate(explicit: float | None, folders: list[Path]) -> tuple[float, str]:
    if explicit is not None:
        if not explicit > 0:
            raise InputError(f"--fps {explicit}: expected a positive number of frames per second")
        return float(explicit), "--fps"
    video = find_video(folders)
    info = video_info(video) if video else None
    if info and info.fps > 0:
        return info.fps, str(video)
    log.warning("frame rate unknown (no --fps and no video): using %g fps", DEFAULT_FPS)
    return DEFAULT_FPS, "default"


def frame_count(explicit: int | None, folders: list[Path], listed: int) -> tuple[int, str]:
    if explicit is not None:
        if explicit <= 0:
            raise InputError(f"--frames {explicit}: expected a positive number of frames")
        return int(explicit), "--frames"
    counts = {"the highest frame in the keypoints + 1": listed}
    images = frame_images(folders)
    if images:
        counts[str(images[0].parent)] = frames_in_images(images)
    video = find_video(folders)
    info = video_info(video) if video else None
    if info:
        counts[str(video)] = info.n_frames  # as the container states it, which can be a frame or two off
    source = max(counts, key=counts.get)
    if counts[source] <= 0:
        raise InputError("no frames: the keypoints mention none; pass --frames N")
    return counts[source], source
