"""Following one person across frames when a detector reports several.

Every person detected in a frame is summarised by the box around their seen
keypoints. Boxes are linked frame to frame into tracks by the Hungarian
assignment (``scipy.optimize.linear_sum_assignment``) on 1 - IoU between each
track's *predicted* box (its last box moved on at its velocity, an average
of its recent steps, so two people who cross are told apart by where they
were heading) and the new
boxes; a pair overlapping less than ``min_iou``, or whose size (square root
of the area) differs by more than a factor ``max_scale``, is not linked. A
track not matched for more than ``max_gap`` frames ends.

The person followed is the track that starts with the ``person``-th largest
box (0: the largest; ties broken by the mean keypoint score) in the first
frame where anyone is detected.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError


def keypoint_box(raw_xy: np.ndarray, seen: np.ndarray) -> np.ndarray | None:
    """(4,) ``[x0, y0, x1, y1]`` around the seen keypoints, or None with fewer than two."""
    pts = raw_xy[seen]
    if len(pts) < 2:
        return None
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    return np.concatenate([lo, hi])


def iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(A, B) intersection over union of boxes a (A, 4) and b (B, 4)."""
    a, b = a[:, None, :], b[None, :, :]
    w = np.clip(np.minimum(a[..., 2], b[..., 2]) - np.maximum(a[..., 0], b[..., 0]), 0, None)
    h = np.clip(np.minimum(a[..., 3], b[..., 3]) - np.maximum(a[..., 1], b[..., 1]), 0, None)
    inter = w * h
    area_a = (a[..., 2] - a[..., 0]) * (a[..., 3] - a[..., 1])
    area_b = (b[..., 2] - b[..., 0]) * (b[..., 3] - b[..., 1])
    union = area_a + area_b - inter
    return np.where(union > 0, inter / np.where(union > 0, union, 1.0), 0.0)


#: Weight of the newest step in the track's velocity (an exponential average:
#: single steps are noisy, since a swinging arm moves a box's edge as much as walking does).
VELOCITY_GAIN = 0.5


@dataclass
class _Track:
    box: np.ndarray
    frame: int
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(2))  # of the box centre, px per frame
    members: dict[int, int] = field(default_factory=dict)  # frame -> person index in that frame

    def predicted(self, frame: int) -> np.ndarray:
        """The last box, its centre moved on at the track's velocity (its size kept)."""
        return self.box + np.tile(self.velocity * (frame - self.frame), 2)

    def add(self, frame: int, box: np.ndarray, person: int) -> None:
        if self.members:
            step = (_centre(box) - _centre(self.box)) / (frame - self.frame)
            seen_once = len(self.members) == 1
            self.velocity = step if seen_once else VELOCITY_GAIN * step + (1 - VELOCITY_GAIN) * self.velocity
        self.box, self.frame = box, frame
        self.members[frame] = person


def _centre(box: np.ndarray) -> np.ndarray:
    return (box[:2] + box[2:]) / 2


@dataclass(frozen=True)
class Candidate:
    """One detected person in one frame: index in the frame's list, box, mean score."""

    person: int
    box: np.ndarray
    score: float


def follow(candidates: list[list[Candidate]], person: int = 0, min_iou: float = 0.1,
           max_gap: int = 30, max_scale: float = 1.5) -> tuple[list[int | None], str]:
    """The chosen person's index in each frame's detections (None where absent).

    Args:
        candidates: per frame 0..N-1, the people detected there (with a box).
        person: rank by box size, in the first frame with anyone, of the person to follow.
        min_iou: least overlap that links a box to a track.
        max_gap: frames a track may go unmatched before it ends.
        max_scale: most a box's size (square root of its area) may change from the track's last box.
    Returns:
        (per-frame index or None, a one-line summary for the log).
    """
    from scipy.optimize import linear_sum_assignment

    first = next((f for f, c in enumerate(candidates) if c), None)
    if first is None:
        return [None] * len(candidates), "no person detected in any frame"
    ranked = sorted(candidates[first], key=lambda c: (-_area(c.box), -c.score))
    if not 0 <= person < len(ranked):
        raise InputError(f"--person {person}: the first frame with people (frame {first}) has "
                         f"{len(ranked)} of them, expected 0 <= --person < {len(ranked)}")
    tracks: list[_Track] = []
    chosen: _Track | None = None
    for f in range(first, len(candidates)):
        dets = candidates[f]
        live = [t for t in tracks if f - t.frame <= max_gap]
        matched: set[int] = set()
        if live and dets:
            predicted = np.stack([t.predicted(f) for t in live])
            boxes = np.stack([d.box for d in dets])
            overlap = iou(predicted, boxes)
            # A small box inside a large one overlaps by their area ratio: without
            # this gate a child walking past an adult (or a far person behind a
            # near one) would take over the adult's track while the adult is missed.
            ratio = np.sqrt(_areas(boxes)[None, :] / np.maximum(_areas(predicted)[:, None], 1e-9))
            overlap[(ratio > max_scale) | (ratio < 1 / max_scale)] = 0.0
            for ti, di in zip(*linear_sum_assignment(-overlap)):
                if overlap[ti, di] >= min_iou:
                    live[ti].add(f, dets[di].box, dets[di].person)
                    matched.add(int(di))
        for di, d in enumerate(dets):
            if di not in matched:
                t = _Track(d.box, f)
                t.add(f, d.box, d.person)
                tracks.append(t)
                if f == first and d is ranked[person]:
                    chosen = t
    assert chosen is not None  # ranked[person] is one of the first frame's detections
    out: list[int | None] = [chosen.members.get(f) for f in range(len(candidates))]
    others = len(tracks) - 1
    summary = (f"followed person {person} of {len(ranked)} in frame {first} (by box size) through "
               f"{len(chosen.members)} frames; {others} other track(s)")
    return out, summary


def _areas(boxes: np.ndarray) -> np.ndarray:
    return (boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1])


def _area(box: np.ndarray) -> float:
    return float((box[2] - box[0]) * (box[3] - box[1]))
