"""Does the camera move? A tripod needs one constant pose, not a reconstruction.

Corners of the static background (person masked out) in the first frame are
tracked through every ``step``-th frame by pyramidal Lucas-Kanade (with a
forward-backward check), and a homography from the first frame to each is
fitted by RANSAC. A camera that only turns (a hand-held camera held still
wobbles by a degree or two) moves the image by a homography exactly; a
camera that travels adds parallax, which no homography explains. So the
camera counts as stationary when, at every checked frame,

- the parallax, the 90th percentile of the background points' distances to
  the fitted homography, stays under ``max_parallax`` of the image diagonal
  (a high percentile, because RANSAC fits the dominant plane of the scene
  and the median would then hide the parallax of everything else), and
- the homography stays near the identity: no image corner moves by more
  than ``max_motion`` of the diagonal (a turning tripod is not stationary).

A camera that barely moves against the depth of the scene gives structure
from motion no baseline to work with either, so this is also the test for
"SfM would be meaningless".
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True, kw_only=True)
class StationaryOptions:
    max_parallax: float = 0.015  # of the image diagonal, at any frame against the first (2 cm of wobble at 2.5 m: ~0.6%)
    max_motion: float = 0.15  # of the image diagonal: ~8 degrees of turn at 60 degrees field of view (hand-held: up to 3)
    step: int = 5  # check every step-th frame
    work_size: int = 640  # longer image side for the check, pixels
    max_corners: int = 600
    min_tracked: float = 0.15  # fraction of the first frame's corners that must survive


@dataclass(frozen=True)
class MotionCheck:
    """Result of :func:`check_stationary`; pixels at the frames' own resolution."""

    stationary: bool
    motion_px: float  # largest corner displacement of the homographies first -> frame
    parallax_px: float  # largest 90th percentile of the homography residuals
    threshold_px: float  # for the motion
    parallax_threshold_px: float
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
    diag = float(np.hypot(W, H))
    max_motion, max_parallax = options.max_motion * diag, options.max_parallax * diag

    def small(img: np.ndarray, interp: int = cv2.INTER_AREA) -> np.ndarray:
        return img if s == 1.0 else cv2.resize(img, (round(W * s), round(H * s)), interpolation=interp)

    def result(stationary: bool, motion: float, parallax: float, checked: int, reason: str) -> MotionCheck:
        return MotionCheck(stationary, motion, parallax, max_motion, max_parallax, checked, reason)

    nan = float("nan")
    prev = small(grey)
    p0 = cv2.goodFeaturesToTrack(prev, options.max_corners, 0.01, 8, mask=None if mask is None else small(mask, cv2.INTER_NEAREST))
    if p0 is None or len(p0) < 20:
        return result(False, nan, nan, 1, "too few corners in the first frame to judge; assuming a moving camera")
    start = p0.reshape(-1, 2)
    pts, alive = start.copy(), np.ones(len(start), bool)
    corners = np.array([[0, 0], [W - 1, 0], [W - 1, H - 1], [0, H - 1]], np.float64) * s
    motion, parallax, checked = 0.0, 0.0, 1
    for f in _frames(n_frames, options.step):
        grey, mask = load(f)
        cur = small(grey)
        nxt, ok, _ = cv2.calcOpticalFlowPyrLK(prev, cur, pts.astype(np.float32), None, winSize=(21, 21), maxLevel=4)
        back, ok2, _ = cv2.calcOpticalFlowPyrLK(cur, prev, nxt, None, winSize=(21, 21), maxLevel=4)
        alive &= ok.ravel().astype(bool) & ok2.ravel().astype(bool) & (np.linalg.norm(back - pts, axis=1) < 1.0)
        pts, prev = nxt.reshape(-1, 2), cur
        checked += 1
        use = alive.copy()
        if mask is not None:  # the person walks over background points: leave those out of this frame's fit
            m = small(mask, cv2.INTER_NEAREST)
            xy = np.clip(np.round(pts).astype(int), 0, [m.shape[1] - 1, m.shape[0] - 1])
            use &= m[xy[:, 1], xy[:, 0]] > 0
        if use.sum() < max(20, options.min_tracked * len(start)):
            return result(False, nan, nan, checked, f"background tracks lost by frame {f}: the view changed")
        Hm, _ = cv2.findHomography(start[use], pts[use], cv2.RANSAC, 2.0)
        if Hm is None:
            return result(False, nan, nan, checked, f"no homography from frame 0 to frame {f}")
        moved = cv2.perspectiveTransform(corners[None], Hm)[0]
        motion = max(motion, float(np.linalg.norm(moved - corners, axis=1).max()) / s)
        residual = np.linalg.norm(cv2.perspectiveTransform(start[use][None].astype(np.float64), Hm)[0] - pts[use], axis=1)
        parallax = max(parallax, float(np.percentile(residual, 90)) / s)
        if parallax > max_parallax:
            return result(False, motion, parallax, checked,
                          f"frame {f}: parallax {parallax:.1f} px (> {max_parallax:.1f} px): the camera travels")
        if motion > max_motion:
            return result(False, motion, parallax, checked,
                          f"frame {f}: the view turned by {motion:.0f} px (> {max_motion:.0f} px)")
    return result(True, motion, parallax, checked,
                  f"parallax at most {parallax:.1f} px (<= {max_parallax:.1f} px), view motion at most "
                  f"{motion:.1f} px (<= {max_motion:.0f} px) over {checked} frames")


def _frames(n_frames: int, step: int) -> Sequence[int]:
    frames = list(range(step, n_frames, step))
    if n_frames > 1 and (not frames or frames[-1] != n_frames - 1):
        frames.append(n_frames - 1)
    return frames
