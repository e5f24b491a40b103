"""MediaPipe Pose landmarks, exported as one JSON list with an entry per frame.

MediaPipe has no file format of its own; this reads the landmark objects of
its Python API (``results.pose_landmarks.landmark`` of the Pose solution, or
``result.pose_landmarks`` of the Pose Landmarker task) written out with
their field names::

    [
      [{"x": 0.51, "y": 0.22, "z": -0.3, "visibility": 0.99}, ... 33 landmarks],   # frame 0, one person
      null,                                                                    # frame 1, nobody
      [[{...} x 33], [{...} x 33]],                                            # frame 2, two people
      ...
    ]

Entry i is frame i: ``null`` or ``[]`` (nobody), a list of 33 landmarks (one
person), or a list of such lists (several people, the task API with
``num_poses`` > 1). ``{"frames": [...]}`` around the list is accepted too.
``x`` and ``y`` are fractions of the image width and height; the pixel is
``x * width - 0.5`` (MediaPipe measures from the image's edge, artraj from
the centre of the first pixel). The score is ``visibility``, or ``presence``
when there is no visibility, or 1 when there is neither. ``z`` is ignored.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from .. import _json as J
from .detections import Detections
from .layouts import MEDIAPIPE_33


def frame_list(doc: Any) -> list[Any] | None:
    """The per-frame list of a MediaPipe export, or None if ``doc`` is not one."""
    if isinstance(doc, dict) and isinstance(doc.get("frames"), list) and "format" not in doc:
        doc = doc["frames"]
    return doc if isinstance(doc, list) else None


def looks_like_mediapipe(doc: Any) -> bool:
    frames = frame_list(doc)
    if frames is None:
        return False
    first = next((e for e in frames if e), None)
    while isinstance(first, list) and first:
        first = first[0]
    return isinstance(first, dict) and "x" in first and "y" in first


def _landmark(where: J.Where, value: Any, field: str) -> np.ndarray:
    lm = J.json_object(where, value, field)
    x = J.number(where, J.member(where, lm, "x", f"{field}.x", "a fraction of the image width"), f"{field}.x")
    y = J.number(where, J.member(where, lm, "y", f"{field}.y", "a fraction of the image height"), f"{field}.y")
    key = "visibility" if "visibility" in lm else "presence" if "presence" in lm else None
    score = 1.0 if key is None else J.number(where, lm[key], f"{field}.{key}")
    return np.array([x, y, score])


def _person(where: J.Where, value: Any, field: str) -> np.ndarray:
    items = J.json_list(where, value, field, what="landmarks")
    if len(items) != MEDIAPIPE_33.size:
        raise where.error(field, f"{len(items)} landmarks, expected {MEDIAPIPE_33.size} (MediaPipe Pose)")
    return np.stack([_landmark(where, lm, f"{field}[{k}]") for k, lm in enumerate(items)])


def read_mediapipe(path: str | os.PathLike[str]) -> Detections:
    """Read a MediaPipe Pose export (normalised coordinates; see the module docstring)."""
    where, doc = J.load_document(path)
    J.check_finite(where, doc, "")
    frames = frame_list(doc)
    if frames is None:
        raise where.error("(top level)", f"{J.type_name(doc)}, expected a list with one entry per frame")
    det = Detections(MEDIAPIPE_33, normalised=True, source=f"MediaPipe Pose {Path(path).name}")
    for f, entry in enumerate(frames):
        field = f"[{f}]"
        if entry is None or entry == []:
            continue
        J.json_list(where, entry, field, what="33 landmarks, or a list of people")
        if isinstance(entry[0], list):
            for p, person in enumerate(entry):
                det.add(f, _person(where, person, f"{field}[{p}]"))
        else:
            det.add(f, _person(where, entry, field))
    det.frames_listed = len(frames)
    return det
