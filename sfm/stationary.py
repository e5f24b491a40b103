"""Does the camera move? A tripod needs one constant pose, not a reconstruction.

Corners of the static background (person masked out) in the first frame are
tracked through every ``step``-th frame by pyramidal Lucas-Kanade (with a
forward-backward check), and a homography from the first frame to each is
fitted by RANSAC. The camera counts as stationary when every one of these
homographies stays near the identity: no image corner moves by more than
``max_motion`` of the image diagonal. A camera that barely moves against the
depth of the scene gives structure from motion no baseline to work with
either, so this is also the right test for "SfM would be meaningless".
The median residual of the homography (parallax, plus tracking noise) is
reported as well.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True, kw_only=True)
class StationaryOptions:
    max_motion: float = 0.02  # of the image diagonal, at any frame against the first
    step: int = 5  # check every step-th frame
    work_size: int = 640  # longer image side for the check, pixels
    max_corners: int = 600
    min_tracked: float = 0.3  # fraction of the first frame's corners that must survive


@dataclass(frozen=True)
class MotionCheck:
    """Result of :func:`check_stationary`; pixels at the frames' own resolution."""

    stationary: bool
    motion_px: float  # largest corner displacement of the homography first -> frame
    parallax_px: float  # median homography residual at the frame of largest motion
    threshold_px: float
    frames_checked: int
    reason: str


def check_stationary(
    n_frames: int,
    load: Callable[[int], tuple[np.ndarray, np.ndarray | None]],
    options: StationaryOptions = StationaryOptions(),
) -> MotionCheck:
    """Decide whether the camera is stationary.

    Args:
        n_frames: number of frames.
        load: frame index -> (grey image (H, W) uint8, mask (H, W) uint8 with 0 on the person, or None).
        options: thresholds.
    """
    grey, mask = load(0)
    H, W = grey.shape
    s = min(1.0, options.work_size / max(H, W))
    threshold = options.max_motion * float(np.hypot(W, H))

    def small(img: np.ndarray, interp: int = cv2.INTER_AREA) -> np.ndarray:
        return img if s == 1.0 else cv2.resize(img, (round(W * s), round(H * s)), interpolation=interp)

    prev = small(grey)
    m0 = None if mask is None else small(mask, cv2.INTER_NEAREST)
    p0 = cv2.goodFeaturesToTrack(prev, options.max_corners, 0.01, 8, mask=m0)
    if p0 is None or len(p0) < 20:
        return MotionCheck(False, float("nan"), float("nan"), threshold, 1,
                           "too few corners in the first frame to judge; assuming a moving camera")
    start = p0.reshape(-1, 2)
    pts, alive = start.copy(), np.ones(len(start), bool)
    corners = np.array([[0, 0], [W - 1, 0], [W - 1, H - 1], [0, H - 1]], np.float64) * s
    worst, parallax, checked = 0.0, 0.0, 1
    for f in _frames(n_frames, options.step):
        cur = small(load(f)[0])
        nxt, ok, _ = cv2.calcOpticalFlowPyrLK(prev, cur, pts.astype(np.float32), None, winSize=(21, 21), maxLevel=4)
        back, ok2, _ = cv2.calcOpticalFlowPyrLK(cur, prev, nxt, None, winSize=(21, 21), maxLevel=4)
        good = ok.ravel().astype(bool) & ok2.ravel().astype(bool) & (np.linalg.norm(back - pts, axis=1) < 1.0)
        alive &= good
        pts = nxt.reshape(-1, 2)
        prev = cur
        checked += 1
        if alive.sum() < max(20, options.min_tracked * len(start)):
            return MotionCheck(False, float("nan"), float("nan"), threshold, checked,
                               f"background tracks lost by frame {f}: the view changed")
        Hm, _ = cv2.findHomography(start[alive], pts[alive], cv2.RANSAC, 2.0)
        if Hm is None:
            return MotionCheck(False, float("nan"), float("nan"), threshold, checked,
                               f"no homography from frame 0 to frame {f}")
        moved = cv2.perspectiveTransform(corners[None], Hm)[0]
        motion = float(np.linalg.norm(moved - corners, axis=1).max()) / s
        if motion > worst:
            proj = cv2.perspectiveTransform(start[alive][None].astype(np.float64), Hm)[0]
            worst, parallax = motion, float(np.median(np.linalg.norm(proj - pts[alive], axis=1))) / s
        if worst > threshold:
            return MotionCheck(False, worst, parallax, threshold, checked,
                               f"frame {f}: the view moved {worst:.0f} px (> {threshold:.0f} px)")
    return MotionCheck(True, worst, parallax, threshold, checked,
                       f"the view moved at most {worst:.1f} px (<= {threshold:.0f} px) over {checked} frames")


def _frames(n_frames: int, step: int) -> Sequence[int]:
    frames = list(range(step, n_frames, step))
    if n_frames > 1 and (not frames or frames[-1] != n_frames - 1):
        frames.append(n_frames - 1)
    return frames
