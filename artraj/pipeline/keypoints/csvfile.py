"""artraj's plain CSV layout for 2D keypoints: one row per seen joint.

::

    frame,joint,x,y,score
    0,pelvis,312.4,200.1,0.93
    0,l_hip,296.2,199.0,0.88
    1,pelvis,313.0,200.5,0.91

- A header row naming the columns ``frame``, ``joint``, ``x``, ``y`` and
  optionally ``score`` (any order; other columns are ignored). Without
  ``score`` every row scores 1.
- ``frame``: the frame index, an integer from 0. ``joint``: an artraj15 name.
  ``x``, ``y``: pixels, OpenCV convention (centre of the top-left pixel at 0, 0).
  ``score`` in [0, 1].
- A joint that was not seen has no row (or empty ``x`` and ``y``). Each
  (frame, joint) at most once. A missing ``pelvis`` or ``neck`` is made from
  the hips or shoulders. One person per file.
"""

from __future__ import annotations

import csv
import os
from pathlib import Path

import numpy as np

from artraj.core.skeleton import JOINTS

from ..errors import InputError
from .detections import Detections
from .layouts import ARTRAJ15

REQUIRED = ("frame", "joint", "x", "y")


def looks_like_csv(path: Path) -> bool:
    try:
        with open(path, newline="", encoding="utf-8-sig") as f:
            header = next(csv.reader(f), [])
    except (OSError, UnicodeDecodeError):
        return False
    return all(c in [h.strip() for h in header] for c in REQUIRED)


def _float(path: Path, line: int, column: str, text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise InputError(f"{path}: line {line}: {column} {text!r}, expected a number") from None
    if not np.isfinite(value):
        raise InputError(f"{path}: line {line}: {column} {text!r}, expected a finite number")
    return value


def read_csv(path: str | os.PathLike[str]) -> Detections:
    """Read the CSV layout above into one person per frame (artraj15 layout)."""
    path = Path(path)
    try:
        with open(path, newline="", encoding="utf-8-sig") as f:
            rows = list(csv.reader(f))
    except FileNotFoundError:
        raise InputError(f"{path}: file not found") from None
    except UnicodeDecodeError as e:
        raise InputError(f"{path}: not UTF-8 text ({e.reason} at byte {e.start})") from None
    if not rows:
        raise InputError(f"{path}: empty, expected a header row {','.join(REQUIRED)},score")
    header = [h.strip() for h in rows[0]]
    missing = [c for c in REQUIRED if c not in header]
    if missing:
        raise InputError(f"{path}: line 1: header {rows[0]} has no column {', '.join(missing)}, "
                         f"expected {','.join(REQUIRED)},score")
    col = {c: header.index(c) for c in (*REQUIRED, "score") if c in header}
    people: dict[int, np.ndarray] = {}
    for line, row in enumerate(rows[1:], start=2):
        if not any(cell.strip() for cell in row):
            continue
        if len(row) < len(header):
            raise InputError(f"{path}: line {line}: {len(row)} values, expected {len(header)} ({','.join(header)})")
        cell = {c: row[i].strip() for c, i in col.items()}
        try:
            frame = int(cell["frame"])
        except ValueError:
            raise InputError(f"{path}: line {line}: frame {cell['frame']!r}, expected an integer >= 0") from None
        if frame < 0:
            raise InputError(f"{path}: line {line}: frame {frame}, expected an integer >= 0")
        joint = cell["joint"]
        if joint not in JOINTS:
            raise InputError(f"{path}: line {line}: unknown joint {joint!r}, expected one of {', '.join(JOINTS)}")
        raw = people.setdefault(frame, np.full((len(JOINTS), 3), np.nan))
        j = JOINTS.index(joint)
        if not np.isnan(raw[j, 2]):
            raise InputError(f"{path}: line {line}: frame {frame} {joint} listed again, expected each once")
        if cell["x"] == "" and cell["y"] == "":
            raw[j, 2] = 0.0  # listed as not seen
            continue
        x = _float(path, line, "x", cell["x"])
        y = _float(path, line, "y", cell["y"])
        score = _float(path, line, "score", cell["score"]) if cell.get("score", "") != "" else 1.0
        if not 0.0 <= score <= 1.0:
            raise InputError(f"{path}: line {line}: score {score:g}, expected a score in [0, 1]")
        raw[j] = (x, y, score)
    det = Detections(ARTRAJ15, source=f"CSV {path.name}")
    for frame in sorted(people):
        det.add(frame, people[frame])
    det.frames_listed = max(people, default=-1) + 1
    return det
