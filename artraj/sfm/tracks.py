"""Feature tracks through a video: corners followed frame to frame by pyramidal Lucas-Kanade.

A video's neighbouring frames differ by a few pixels, so following corners
from one frame to the next (Shi-Tomasi corners, pyramidal Lucas-Kanade,
Bouguet 2000) gives the correspondences that structure from motion needs at
a few milliseconds a frame, where SIFT extraction and descriptor matching
cost a third of a second a frame on one core. Every track has an id; the
same id in two frames is a match, so keyframes far apart match without any
descriptor.

A track ends when the backward flow does not return within
``max_fb_error_px`` of where it started (occlusion, a sliding T-junction),
when it leaves the image, or when it enters the person mask (the moving
subject is not part of the static scene). After every frame new corners are
detected where the image has none, away from the person.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True, kw_only=True)
class TrackOptions:
    max_corners: int = 1000  # tracks alive at once, per frame
    replenish: float = 0.1  # new corners are detected once this share of max_corners is lost (detection is 1/3 of the cost)
    min_distance: float = 0.012  # between corners, fraction of the image diagonal (~13 px at 960x540)
    quality: float = 0.005  # Shi-Tomasi quality level, relative to the frame's strongest corner
    window_px: int = 21
    levels: int = 3
    max_fb_error_px: float = 0.5  # forward-backward disagreement that ends a track
    lk_iterations: int = 10  # Lucas-Kanade iterations per pyramid level, at most (30: 20% more time, same accuracy)
    lk_epsilon_px: float = 0.03  # ... or until the update is this small
    mask_margin_px: int = 4  # corners this close to the person mask are not started


@dataclass(frozen=True)
class Tracks:
    """Per frame: ids (n,) int64 of the tracks seen there and their positions xy_px (n, 2), OpenCV pixels.

    OpenCV pixels: the centre of the top-left pixel is (0, 0).
    """

    ids: list[np.ndarray]
    xy_px: list[np.ndarray]
    image_size: tuple[int, int]  # (width, height)

    def __post_init__(self) -> None:
        if len(self.ids) != len(self.xy_px):
            raise ValueError(f"{len(self.ids)=} but {len(self.xy_px)=}")
        for i, (a, b) in enumerate(zip(self.ids, self.xy_px)):
            if a.shape != (len(b),) or b.shape != (len(a), 2):
                raise ValueError(f"frame {i}: {a.shape=} {b.shape=}, expected (n,) and (n, 2)")

    @property
    def n_frames(self) -> int:
        return len(self.ids)

    def counts(self) -> np.ndarray:
        """(F,) tracks seen per frame."""
        return np.array([len(i) for i in self.ids])

    def common(self, a: int, b: int) -> tuple[np.ndarray, np.ndarray]:
        """Indices (k,) into frame a's and frame b's tracks of the tracks both frames see."""
        _, ia, ib = np.intersect1d(self.ids[a], self.ids[b], assume_unique=True, return_indices=True)
        return ia, ib


def track_video(
    n_frames: int,
    load: Callable[[int], tuple[np.ndarray, np.ndarray | None]],
    options: TrackOptions = TrackOptions(),
    progress: Callable[[int], None] | None = None,
) -> Tracks:
    """Follow corners through frames 0..n_frames-1.

    Args:
        load: frame index -> (grey image (H, W) uint8, mask (H, W) uint8 with 0 on the person, or None).
        progress: called with 1 after every frame.
    """
    grey, mask = load(0)
    H, W = grey.shape
    min_dist = max(3.0, options.min_distance * float(np.hypot(W, H)))
    win = (options.window_px, options.window_px)
    ids_all, xy_all = [], []
    next_id = 0
    ids, xy = np.zeros(0, np.int64), np.zeros((0, 2), np.float32)
    prev = None
    for f in range(n_frames):
        if f > 0:
            grey, mask = load(f)
            if grey.shape != (H, W):
                raise ValueError(f"frame {f}: {grey.shape[1]}x{grey.shape[0]} pixels, expected {W}x{H}")
        allowed = _allowed(mask, options.mask_margin_px)
        if len(xy) and prev is not None:
            ids, xy = _follow(prev, grey, ids, xy, allowed, win, options)
        ids, xy, next_id = _replenish(grey, allowed, ids, xy, next_id, min_dist, options)
        ids_all.append(ids.copy())
        xy_all.append(xy.astype(np.float64))
        prev = grey
        if progress is not None:
            progress(1)
    return Tracks(ids_all, xy_all, (W, H))


def _allowed(mask: np.ndarray | None, margin: int) -> np.ndarray | None:
    """Where tracks may be: the mask's background shrunk by ``margin`` pixels (None: everywhere)."""
    if mask is None:
        return None
    if margin <= 0:
        return mask
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * margin + 1, 2 * margin + 1))
    return cv2.erode(mask, kernel)


def _follow(prev, cur, ids, xy, allowed, win, options: TrackOptions):
    """The tracks that survive the step prev -> this frame, at their new positions."""
    p0 = xy.reshape(-1, 1, 2).astype(np.float32)
    crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, options.lk_iterations, options.lk_epsilon_px)
    p1, ok1, _ = cv2.calcOpticalFlowPyrLK(prev, cur, p0, None, winSize=win, maxLevel=options.levels, criteria=crit)
    back, ok2, _ = cv2.calcOpticalFlowPyrLK(cur, prev, p1, None, winSize=win, maxLevel=options.levels,
                                            criteria=crit)
    p1 = p1.reshape(-1, 2)
    H, W = cur.shape
    keep = (ok1.ravel() > 0) & (ok2.ravel() > 0) & (np.linalg.norm(back.reshape(-1, 2) - xy, axis=1)
                                                    < options.max_fb_error_px)
    keep &= (p1[:, 0] >= 0) & (p1[:, 1] >= 0) & (p1[:, 0] <= W - 1) & (p1[:, 1] <= H - 1)
    if allowed is not None:
        r = np.clip(np.round(p1).astype(int), 0, [W - 1, H - 1])
        keep &= allowed[r[:, 1], r[:, 0]] > 0
    return ids[keep], p1[keep]


def _replenish(grey, allowed, ids, xy, next_id: int, min_dist: float, options: TrackOptions):
    """New corners where the frame has none within ``min_dist``, up to ``max_corners`` tracks."""
    want = options.max_corners - len(xy)
    if len(xy) and want < options.replenish * options.max_corners:
        return ids, xy, next_id
    free = np.full(grey.shape, 255, np.uint8) if allowed is None else allowed.copy()
    r = int(round(min_dist))
    for x, y in np.round(xy).astype(int):
        cv2.circle(free, (int(x), int(y)), r, 0, -1)
    new = cv2.goodFeaturesToTrack(grey, want, options.quality, min_dist, mask=free, blockSize=7)
    if new is None:
        return ids, xy, next_id
    new = new.reshape(-1, 2)
    crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 20, 0.01)
    new = cv2.cornerSubPix(grey, new.reshape(-1, 1, 2).astype(np.float32), (5, 5), (-1, -1), crit).reshape(-1, 2)
    new_ids = np.arange(next_id, next_id + len(new), dtype=np.int64)
    return np.concatenate([ids, new_ids]), np.concatenate([xy, new]).astype(np.float32), next_id + len(new)


def refine_at_keyframes(tracks: Tracks, keys: np.ndarray, load_grey: Callable[[int], np.ndarray],
                        options: TrackOptions = TrackOptions(), max_shift_px: float = 1.0) -> Tracks:
    """Tracks whose positions in each keyframe are re-found from the previous keyframe directly.

    Frame-to-frame flow drifts like a random walk, a little every frame;
    flow from keyframe to keyframe, started at the chained position, takes
    one step per keyframe instead of one per frame. A refined position that
    moves by more than ``max_shift_px`` or fails the forward-backward check
    drops the track's observation in that keyframe (a track that slid).
    """
    ids, xy = list(tracks.ids), list(tracks.xy_px)
    win = (options.window_px, options.window_px)
    crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01)
    prev_img = load_grey(int(keys[0]))
    for a, b in zip(keys[:-1], keys[1:]):
        img = load_grey(int(b))
        _, ia, ib = np.intersect1d(ids[a], ids[b], assume_unique=True, return_indices=True)
        if len(ia):
            p0 = xy[a][ia].reshape(-1, 1, 2).astype(np.float32)
            guess = xy[b][ib].reshape(-1, 1, 2).astype(np.float32)
            p1, ok1, _ = cv2.calcOpticalFlowPyrLK(prev_img, img, p0, guess.copy(), winSize=win, maxLevel=1,
                                                  criteria=crit, flags=cv2.OPTFLOW_USE_INITIAL_FLOW)
            back, ok2, _ = cv2.calcOpticalFlowPyrLK(img, prev_img, p1, p0.copy(), winSize=win, maxLevel=1,
                                                    criteria=crit, flags=cv2.OPTFLOW_USE_INITIAL_FLOW)
            p1 = p1.reshape(-1, 2)
            good = ((ok1.ravel() > 0) & (ok2.ravel() > 0)
                    & (np.linalg.norm(back.reshape(-1, 2) - xy[a][ia], axis=1) < options.max_fb_error_px)
                    & (np.linalg.norm(p1 - xy[b][ib], axis=1) < max_shift_px))
            new_xy = xy[b].copy()
            new_xy[ib[good]] = p1[good]
            keep = np.ones(len(new_xy), bool)
            keep[ib[~good]] = False
            ids[b], xy[b] = ids[b][keep], new_xy[keep]
        prev_img = img
    return Tracks(ids, xy, tracks.image_size)
