"""``artraj frames RUN``: extract a video's frames into ``RUN/frames/``.

Frames are written as ``frames/000000.jpg, 000001.jpg, ...``, each named by
its index in the video, so with ``--stride 3`` the names are 000000, 000003,
... and every later stage still knows which video frame an image is.
``--max-size`` shrinks frames whose longer side is larger (the aspect ratio
is kept). The folder is written beside ``frames/`` under a hidden name and
renamed into place when complete, replacing an older ``frames/``: a failure
leaves the run folder as it was. The camera stage calls
:func:`extract_frames` itself when a run folder has a video but no frames.
"""

from __future__ import annotations

import argparse
import logging
import re
import shutil
from dataclasses import dataclass
from pathlib import Path

from .options import add_dataclass_arguments, config_from_args, option

HELP = "extract video frames into RUN/frames"
log = logging.getLogger(__name__)

VIDEO_SUFFIXES = (".mp4", ".mov", ".avi", ".mkv", ".webm", ".m4v", ".mpg", ".mpeg")
IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png")
_FRAME_NAME = re.compile(r"^(\d+)$")


@dataclass(frozen=True, kw_only=True)
class Config:
    """The frames stage's options: ``artraj frames``'s flags, the ``[frames]`` table of a configuration."""

    video: Path | None = option(None, "video to read (default: the one RUN/video.* file)")
    stride: int = option(1, "keep every N-th frame (default 1: all)")
    max_size: int | None = option(None, "shrink frames to at most this many pixels on the longer side")
    jpeg_quality: int = option(95)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("run", type=Path, help="run folder")
    add_dataclass_arguments(p, Config)


def find_video(run_dir: Path) -> Path:
    """The one ``RUN/video.*`` file; InputError if there is none or more than one."""
    from .errors import InputError

    found = sorted(p for p in Path(run_dir).glob("video.*") if p.suffix.lower() in VIDEO_SUFFIXES)
    if not found:
        raise InputError(f"{run_dir}: no frames/ folder and no video.* ({', '.join(VIDEO_SUFFIXES)}) to read frames from")
    if len(found) > 1:
        raise InputError(f"{run_dir}: several videos ({', '.join(p.name for p in found)}); give one with --video")
    return found[0]


def list_frames(frames_dir: Path) -> list[tuple[int, Path]]:
    """(video frame index, path) of the images in ``frames_dir`` named by their index, in order."""
    from .errors import InputError

    out = []
    for p in Path(frames_dir).iterdir():
        m = _FRAME_NAME.match(p.stem)
        if p.suffix.lower() in IMAGE_SUFFIXES and m:
            out.append((int(m.group(1)), p))
    out.sort()
    for (a, pa), (b, pb) in zip(out, out[1:]):
        if a == b:
            raise InputError(f"{frames_dir}: {pa.name} and {pb.name} are both frame {a}")
    return out


#: a container's frame count can exceed what decodes by a frame or two at the very end
COUNT_SLACK = 2


def iter_video(video: Path, *, desc: str = "frames", progress: bool | None = None):
    """Yield ``(index, BGR image)`` for every frame of ``video``, with a progress bar.

    Raises InputError when OpenCV cannot open the video, reads no frame, a
    frame changes size, or decoding stops more than ``COUNT_SLACK`` frames
    before the count the container states (naming the frame where it broke):
    a video is never silently cut short.
    """
    import cv2
    from tqdm import tqdm

    from .errors import InputError

    if not Path(video).is_file():
        raise InputError(f"{video}: no such video file")
    cap = cv2.VideoCapture(str(video))
    if not cap.isOpened():
        raise InputError(f"{video}: OpenCV cannot open it as a video")
    total = max(int(cap.get(cv2.CAP_PROP_FRAME_COUNT)), 0) or None
    size = None
    index = 0
    try:
        with tqdm(total=total, desc=desc, unit="frame", disable=None if progress is None else not progress) as bar:
            while True:
                ok, image = cap.read()
                if not ok:
                    break
                h, w = image.shape[:2]
                if size is None:
                    size = (w, h)
                elif size != (w, h):
                    raise InputError(f"{video}: frame {index} is {w}x{h}, frame 0 was {size[0]}x{size[1]}")
                yield index, image
                index += 1
                bar.update(1)
    finally:
        cap.release()
    if index == 0:
        raise InputError(f"{video}: OpenCV read no frames from it (unreadable or empty video)")
    if total is not None and index < total - COUNT_SLACK:
        raise InputError(f"{video}: decoding stopped at frame {index} of the {total} the video states "
                         f"(frame {index} is damaged or missing); re-encode the video, or cut it before "
                         f"frame {index}")


def extract_frames(video: Path, frames_dir: Path, *, stride: int = 1, max_size: int | None = None,
                   jpeg_quality: int = 95, progress: bool | None = None) -> list[tuple[int, Path]]:
    """Decode ``video`` with OpenCV (:func:`iter_video`) and write every ``stride``-th frame into ``frames_dir`` (replaced whole).

    Returns (video frame index, path) of the frames written. Raises
    InputError for an unreadable or damaged video, no frames, or bad arguments.
    """
    import cv2

    from .atomic import temp_path_for
    from .errors import InputError

    if stride < 1:
        raise InputError(f"--stride {stride}: expected a positive integer")
    if max_size is not None and max_size < 16:
        raise InputError(f"--max-size {max_size}: expected at least 16 pixels")
    tmp = temp_path_for(frames_dir)
    tmp.mkdir(parents=True)
    written: list[tuple[int, str]] = []
    index = -1
    try:
        for index, image in iter_video(video, progress=progress):
            if index % stride:
                continue
            h, w = image.shape[:2]
            s = 1.0 if max_size is None else min(1.0, max_size / max(w, h))
            if s < 1.0:
                image = cv2.resize(image, (round(w * s), round(h * s)), interpolation=cv2.INTER_AREA)
            name = f"{index:06d}.jpg"
            if not cv2.imwrite(str(tmp / name), image, [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)]):
                raise OSError(f"could not write {tmp / name}")
            written.append((index, name))
        _replace_dir(tmp, Path(frames_dir))
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    log.info("frames: wrote %d of %d frames (stride %d%s) to %s", len(written), index + 1, stride,
             "" if max_size is None else f", at most {max_size} px", frames_dir)
    return [(i, Path(frames_dir) / name) for i, name in written]


def _replace_dir(new: Path, target: Path) -> None:
    """Rename the complete folder ``new`` onto ``target``, removing an older ``target`` (:func:`artraj.pipeline.atomic.replace_dir`)."""
    from .atomic import replace_dir

    replace_dir(new, target)


def run_stage(config: Config, run_dir: Path) -> Path:
    """Extract RUN's video (or ``config.video``) into RUN/frames; returns that folder."""
    from .formats import RunFolder

    run_ = RunFolder(run_dir)
    video = config.video if config.video is not None else find_video(run_dir)
    extract_frames(video, run_.frames_dir, stride=config.stride, max_size=config.max_size,
                   jpeg_quality=config.jpeg_quality)
    return run_.frames_dir


def run(args: argparse.Namespace) -> int:
    run_stage(config_from_args(Config, args), args.run)
    return 0
