"""The person mask: where the moving subject is, so SfM sees only the static scene.

Built from the 2D keypoints alone: joints missing in a frame (a detector
misses hidden limbs, which are still drawn in the image) are first filled by
linear interpolation in time over gaps of up to ``max_gap`` frames; then a
capsule along every bone whose two joints are known, the filled convex hull of the torso joints, a disc at the
head and at the hands and feet (which lie beyond the wrists and ankles), then
a dilation. Every size is a fraction of the person's torso length in pixels
(neck to pelvis, or an estimate from the other frames), so the mask follows
the person's size in the image.

Masks use COLMAP's convention: 0 (black) where features must not be taken,
255 elsewhere.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from artraj.core.skeleton import PARENTS, TORSO
from artraj.core.tracks import Keypoints2D

PERSON, BACKGROUND = 0, 255


@dataclass(frozen=True, kw_only=True)
class MaskOptions:
    """Mask sizes as fractions of the torso length in pixels (neck to pelvis)."""

    limb_radius: float = 0.28
    head_radius: float = 0.5
    end_radius: float = 0.4  # hands and feet, around wrists and ankles
    dilate: float = 0.15
    min_torso_px: float = 8.0
    max_gap: int = 30  # frames; longer gaps in a joint's track are left unknown


def fill_gaps(kp: Keypoints2D, max_gap: int) -> Keypoints2D:
    """Keypoints with gaps of at most ``max_gap`` frames filled by linear interpolation in time, per joint."""
    pts = kp.points_px.copy()
    frames = np.arange(kp.n_frames)
    for j in range(len(kp.joints)):
        seen = np.all(np.isfinite(pts[:, j]), axis=1)
        if seen.sum() < 2 or seen.all():
            continue
        idx = np.flatnonzero(seen)
        nxt = np.searchsorted(idx, frames)
        prev_i, next_i = idx[np.clip(nxt - 1, 0, len(idx) - 1)], idx[np.clip(nxt, 0, len(idx) - 1)]
        inside = ~seen & (nxt > 0) & (nxt < len(idx)) & (next_i - prev_i <= max_gap + 1)
        for k in range(2):
            pts[inside, j, k] = np.interp(frames[inside], idx, pts[idx, j, k])
    return Keypoints2D(pts, kp.scores, kp.image_size, kp.fps, kp.joints)


def torso_lengths_px(kp: Keypoints2D) -> np.ndarray:
    """(F,) neck-to-pelvis length in pixels; where unseen, the median of the other frames (NaN if none)."""
    if "neck" not in kp.joints or "pelvis" not in kp.joints:
        return np.full(kp.n_frames, np.nan)
    length = np.linalg.norm(kp.joint("neck") - kp.joint("pelvis"), axis=1)
    if np.isfinite(length).any():
        length = np.where(np.isfinite(length), length, np.nanmedian(length))
    return length


def person_mask(kp: Keypoints2D, frame: int, size: tuple[int, int], options: MaskOptions = MaskOptions()) -> np.ndarray:
    """(H, W) uint8 mask of one frame at image ``size`` = (width, height): 0 on the person, 255 elsewhere.

    Keypoints are scaled from ``kp.image_size`` to ``size``. A frame without
    keypoints masks nothing.
    """
    W, H = size
    scale = np.array([W / kp.image_size[0], H / kp.image_size[1]])
    seen = np.all(np.isfinite(kp.points_px[frame]), axis=1)
    mask = np.full((H, W), BACKGROUND, np.uint8)
    if not seen.any():
        return mask
    L = torso_lengths_px(kp)[frame]
    if not np.isfinite(L):  # no torso ever seen: size from the spread of this frame's joints
        L = 0.3 * float(np.ptp(kp.points_px[frame][seen], axis=0).max())
    L = max(float(L) * float(scale.mean()), options.min_torso_px)
    pts = kp.points_px[frame] * scale
    # cv2 draws at integer pixels; 4 bits of sub-pixel precision keep the shapes where the keypoints are
    shift = 4

    def p(j: int) -> tuple[int, int]:
        return tuple(int(round(v * (1 << shift))) for v in pts[j])

    index = {name: i for i, name in enumerate(kp.joints)}
    limb_r = max(1, int(round(options.limb_radius * L)))
    for child, parent in PARENTS.items():
        if parent is None or child not in index or parent not in index:
            continue
        a, b = index[child], index[parent]
        if seen[a] and seen[b]:
            cv2.line(mask, p(a), p(b), PERSON, thickness=2 * limb_r, lineType=cv2.LINE_8, shift=shift)
    torso = [index[j] for j in TORSO if j in index and seen[index[j]]]
    if len(torso) >= 3:
        hull = cv2.convexHull(np.array([p(j) for j in torso], np.int32))
        cv2.fillConvexPoly(mask, hull, PERSON, shift=shift)
    for j, name in enumerate(kp.joints):
        if not seen[j]:
            continue
        r = options.head_radius if name == "head" else (
            options.end_radius if name.endswith(("wrist", "ankle")) else options.limb_radius)
        cv2.circle(mask, p(j), int(round(r * L * (1 << shift))), PERSON, -1, shift=shift)
    d = int(round(options.dilate * L))
    if d > 0:
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * d + 1, 2 * d + 1))
        mask = cv2.erode(mask, kernel)  # growing the person (0) = eroding the background (255)
    return mask


def person_masks(kp: Keypoints2D, frames: list[int], size: tuple[int, int],
                 options: MaskOptions = MaskOptions()):
    """Yield the mask (see :func:`person_mask`) of each frame in ``frames``, after :func:`fill_gaps`."""
    filled = fill_gaps(kp, options.max_gap)
    for f in frames:
        yield person_mask(filled, f, size, options)
