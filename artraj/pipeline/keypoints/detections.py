"""What every importer returns: the people found in each frame, in the format's own layout."""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .. import _json as J
from .layouts import Layout


@dataclass
class Detections:
    """People per frame as read from a file, before mapping and tracking.

    Attributes:
        layout: the keypoint layout of every person.
        people: frame index -> list of (K, 3) ``[x, y, score]`` arrays, NaN where
            absent. Pixels, or normalised to [0, 1] when ``normalised``.
        person_scores: frame index -> a detector score per person (COCO's
            ``score``), used only to break ties when ranking people.
        normalised: coordinates are fractions of the image width and height.
        source: what was read, for the log.
        frames_listed: the number of frames the input itself implies (the
            highest frame it mentions, with or without people, plus one).
    """

    layout: Layout
    people: dict[int, list[np.ndarray]] = field(default_factory=dict)
    person_scores: dict[int, list[float]] = field(default_factory=dict)
    normalised: bool = False
    source: str = ""
    frames_listed: int = 0

    def add(self, frame: int, raw: np.ndarray, score: float = np.nan) -> None:
        self.people.setdefault(frame, []).append(raw)
        self.person_scores.setdefault(frame, []).append(score)



def numbers(where: J.Where, value: Any, field: str, what: str) -> np.ndarray:
    """(n,) floats from a JSON list of numbers, naming the first entry that is not one."""
    items = J.json_list(where, value, field, what=what)
    for i, x in enumerate(items):
        if not J.is_number(x):
            J.check_finite(where, x, f"{field}[{i}]")
            raise where.error(f"{field}[{i}]", f"{J.type_name(x)} {x!r}, expected a number")
    return np.array(items, dtype=float)


def triples(where: J.Where, value: Any, field: str, sizes: tuple[int, ...]) -> np.ndarray:
    """(K, 3) from a flat list ``x1, y1, c1, x2, ...`` of 3K numbers with K in ``sizes``."""
    flat = numbers(where, value, field, "numbers x1, y1, c1, x2, y2, c2, ...")
    allowed = " or ".join(f"{3 * k} ({k} keypoints x 3)" for k in sizes)
    if len(flat) % 3 or len(flat) // 3 not in sizes:
        raise where.error(field, f"{len(flat)} values, expected {allowed}")
    return flat.reshape(-1, 3)


_DIGITS = re.compile(r"(\d+)(?!.*\d)")


def natural_key(text: str) -> tuple:
    """Sort key that orders ``frame_2`` before ``frame_10``."""
    return tuple(int(t) if t.isdigit() else t for t in re.split(r"(\d+)", text))


def last_number(text: str) -> int | None:
    """The last run of digits in ``text`` as an int, or None."""
    m = _DIGITS.search(text)
    return int(m.group(1)) if m else None
