"""COCO keypoint results: ``[{"image_id", "category_id", "keypoints": [51 numbers], "score"}, ...]``.

This is the detection-results format of the COCO keypoint challenge
(cocodataset.org, "Results Format"), which most 2D pose detectors can write
(Detectron2, MMPose, ...): one entry per detected person, any number per
image, 17 keypoints ``x, y, v`` in pixels where ``v`` is the keypoint's score.
A COCO *annotation* file (``{"images": [...], "annotations": [...]}``) is read
too, with ``v`` = 0 (not labelled) as not seen and ``v`` = 1 or 2 as score 1.

Frames from ``image_id``:

1. with an image list (``images`` of an annotation file, or ``--coco-images
   FILE`` giving one): images sorted by ``file_name`` (numbers in names
   compared as numbers) are frames 0, 1, 2, ...;
2. otherwise integer ids: frame = ``image_id - first_id``, where ``first_id``
   is ``--first-id`` or the smallest id in the file (an image where nobody was
   detected has no entry, so pass ``--first-id`` when the first frame may be
   empty);
3. otherwise (string ids): the ids sorted (numbers in them compared as
   numbers) are frames 0, 1, 2, ...
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from .. import _json as J
from ..errors import InputError
from .detections import Detections, natural_key, triples
from .layouts import COCO_17

PERSON_CATEGORY = 1


def looks_like_coco(doc: Any) -> bool:
    if isinstance(doc, dict):
        return isinstance(doc.get("annotations"), list)
    first = next((e for e in doc if e is not None), None) if isinstance(doc, list) else None
    return isinstance(first, dict) and "image_id" in first


def image_list(where: J.Where, doc: Any) -> dict[Any, int]:
    """image id -> frame, from a COCO ``images`` list sorted by file name."""
    images = J.json_list(where, J.member(where, J.json_object(where, doc, "(top level)"), "images", "images",
                                         "a list of {id, file_name}"), "images", what="images")
    named = []
    for i, im in enumerate(images):
        J.json_object(where, im, f"images[{i}]")
        image_id = J.member(where, im, "id", f"images[{i}].id", "the image id")
        name = J.member(where, im, "file_name", f"images[{i}].file_name", "the image file name")
        if not isinstance(name, str):
            raise where.error(f"images[{i}].file_name", f"{J.type_name(name)}, expected a string")
        named.append((natural_key(name), image_id))
    named.sort(key=lambda t: t[0])
    return {image_id: f for f, (_, image_id) in enumerate(named)}


def read_coco(path: str | os.PathLike[str], images: str | os.PathLike[str] | None = None,
              first_id: int | None = None) -> Detections:
    """Read COCO keypoint results (or annotations); see the module docstring for frame numbering."""
    where, doc = J.load_document(path)
    J.check_finite(where, doc, "")
    annotation_file = isinstance(doc, dict)
    if annotation_file:
        entries = J.json_list(where, J.member(where, doc, "annotations", "annotations", "a list of people"),
                              "annotations", what="people")
        key = "annotations"
    else:
        entries = J.json_list(where, doc, "(top level)", what="detections {image_id, keypoints, score}")
        key = ""
    frame_of: dict[Any, int] | None = None
    if images is not None:
        frame_of = image_list(*_load(images))
    elif annotation_file and "images" in doc:
        frame_of = image_list(where, doc)
    det = Detections(COCO_17, source=f"COCO keypoints {Path(path).name}")
    rows = []
    for n, entry in enumerate(entries):
        field = f"{key}[{n}]" if key else f"[{n}]"
        J.json_object(where, entry, field)
        cat = entry.get("category_id", PERSON_CATEGORY)
        if cat != PERSON_CATEGORY:
            continue
        image_id = J.member(where, entry, "image_id", f"{field}.image_id", "the image id")
        if not (isinstance(image_id, str) or (J.is_number(image_id) and float(image_id) == int(image_id))):
            raise where.error(f"{field}.image_id", f"{image_id!r}, expected an integer or a string")
        raw = triples(where, J.member(where, entry, "keypoints", f"{field}.keypoints", "51 numbers"),
                      f"{field}.keypoints", (COCO_17.size,))
        if annotation_file:
            raw[:, 2] = np.where(raw[:, 2] > 0, 1.0, 0.0)
        score = entry.get("score", np.nan)
        rows.append((field, image_id, raw, float(score) if J.is_number(score) else np.nan))
    if frame_of is None:
        frame_of = _frames_from_ids(where, [r[1] for r in rows], first_id)
    for field, image_id, raw, score in rows:
        if image_id not in frame_of:
            raise where.error(f"{field}.image_id", f"{image_id!r} is not in the image list")
        det.add(frame_of[image_id], raw, score)
    det.frames_listed = max(frame_of.values(), default=-1) + 1
    return det


def _load(images: str | os.PathLike[str]) -> tuple[J.Where, Any]:
    where, doc = J.load_document(images)
    J.check_finite(where, doc, "")
    return where, doc


def _frames_from_ids(where: J.Where, ids: list[Any], first_id: int | None) -> dict[Any, int]:
    unique = set(ids)
    if all(not isinstance(i, str) for i in unique):
        base = min(unique, default=0) if first_id is None else first_id
        out = {i: int(i) - base for i in unique}
        bad = [i for i, f in out.items() if f < 0]
        if bad:
            raise InputError(f"{where.file}: image_id {min(bad)} is below --first-id {first_id}, "
                             "expected image ids >= the first frame's id")
        return out
    return {i: f for f, i in enumerate(sorted(unique, key=lambda i: natural_key(str(i))))}
