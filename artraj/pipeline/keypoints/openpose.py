"""OpenPose ``--write_json`` output: one ``<image>_keypoints.json`` per frame.

Each file is ``{"version": ..., "people": [{"pose_keypoints_2d": [x1, y1, c1, ...]}, ...]}``
(``pose_keypoints`` in OpenPose before 1.2)
with 25 keypoints per person (BODY_25) or 18 (COCO-18), in pixels of the
input image (OpenPose's default ``--keypoint_scale 0``). The frame of a file:
the last number in ``<image>``: OpenPose names a video's frames
``<video>_000000000123``, and run on ``frames/`` (images named by their
frame in the video, ``000123.jpg``) it writes ``000123_keypoints.json``.
"""

from __future__ import annotations

import os
from pathlib import Path

from .. import _json as J
from ..errors import InputError
from .detections import Detections, last_number, triples
from .layouts import OPENPOSE_BY_SIZE

SUFFIX = "_keypoints.json"
_SIZES = tuple(sorted(OPENPOSE_BY_SIZE))


def openpose_files(path: Path) -> list[Path]:
    """The ``*_keypoints.json`` files of a folder (or the one file given)."""
    if path.is_dir():
        return sorted(p for p in path.iterdir() if p.name.endswith(SUFFIX) and p.is_file())
    return [path]


def frame_indices(files: list[Path]) -> dict[Path, int]:
    """Frame index of each file: the last number in its name before ``_keypoints.json``."""
    stems = [f.name[: -len(SUFFIX)] if f.name.endswith(SUFFIX) else f.stem for f in files]
    out: dict[Path, int] = {}
    for f, s in zip(files, stems):
        n = last_number(s)
        if n is None:
            raise InputError(f"{f}: no frame number in the file name, expected <name>_<number>{SUFFIX}")
        out[f] = n
    return out


def read_openpose(path: str | os.PathLike[str]) -> Detections:
    """Read a folder of OpenPose JSON files (or one file); frames without a file have no people."""
    path = Path(path)
    files = openpose_files(path)
    if not files:
        raise InputError(f"{path}: no OpenPose files (*{SUFFIX}) in this folder")
    index = frame_indices(files)
    by_frame: dict[int, Path] = {}
    layout = None
    det: Detections | None = None
    for f in files:
        i = index[f]
        if i in by_frame:
            raise InputError(f"{f}: frame {i} again (already read from {by_frame[i].name}), expected one file per frame")
        by_frame[i] = f
        where, doc = J.load_document(f)
        J.check_finite(where, doc, "")
        J.json_object(where, doc, "(top level)")
        people = J.json_list(where, J.member(where, doc, "people", "people", "a list of people"), "people",
                             what="people")
        for p, person in enumerate(people):
            field = f"people[{p}].pose_keypoints_2d"
            J.json_object(where, person, f"people[{p}]")
            if "pose_keypoints_2d" not in person and "pose_keypoints" in person:
                field = f"people[{p}].pose_keypoints"  # OpenPose before 1.2 wrote this name
            flat = J.member(where, person, field.split(".")[-1], field, "a list x1, y1, c1, ...")
            if flat == []:
                continue  # OpenPose writes an empty list for a person without body keypoints
            raw = triples(where, flat, field, _SIZES)
            this = OPENPOSE_BY_SIZE[len(raw)]
            if layout is None:
                layout, first = this, f"{f.name} {field}"
                det = Detections(layout, source=f"OpenPose JSON {path.name} ({layout.name})")
            elif this is not layout:
                raise where.error(field, f"{len(raw)} keypoints ({this.name}), expected {layout.size} "
                                  f"({layout.name}) like {first}")
            det.add(i, raw)
    if det is None:  # no one detected anywhere: the layout does not matter
        det = Detections(OPENPOSE_BY_SIZE[25], source=f"OpenPose JSON {path.name} (no people)")
    det.source += f", {len(files)} files"
    det.frames_listed = max(by_frame) + 1
    return det


def looks_like_openpose(doc: object) -> bool:
    return isinstance(doc, dict) and isinstance(doc.get("people"), list) and "format" not in doc

