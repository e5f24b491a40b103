"""The world's up for a stationary camera, from the scene's vertical lines.

A stationary camera sees no floor in structure from motion, and the subject's
spine leans (20 degrees and more on real video), so neither gives "up". The
scene's vertical edges (door frames, walls, furniture, poles) meet at the
vertical vanishing point, whose direction in the camera is the world's up
(Hartley & Zisserman, *Multiple View Geometry*, 2nd ed., sec. 8.6).

Line segments come from OpenCV's LSD detector on a few frames, with the
person's box left out. Each segment is a line ``l`` in undistorted normalised
coordinates; a direction ``v`` is their vanishing point when ``l . v = 0``.
RANSAC over pairs of segments near the rough up (the spine's) finds the
largest consistent set, which a total least-squares fit then refines: ``v`` is
the eigenvector of the smallest eigenvalue of ``sum w l l^T``. Written here
rather than taken from a library: OpenCV has the segment detector but no
vanishing-point estimator, and the rest is a few lines of linear algebra.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .camera import Intrinsics, undistort


@dataclass(frozen=True)
class VerticalEstimate:
    """Up in camera coordinates (x right, y down, z forward), with its support.

    Attributes:
        up: (3,) unit vector, or None when the lines do not agree on one.
        segments: segments consistent with it.
        candidates: segments near the rough up that were tried.
        spread_deg: RMS angle between the inlier segments and the lines
            through the vanishing point, degrees.
    """

    up: np.ndarray | None
    segments: int
    candidates: int
    spread_deg: float


def line_segments(gray: np.ndarray, min_length_px: float) -> np.ndarray:
    """(N, 4) segments x0, y0, x1, y1 in pixels of ``gray``, at least ``min_length_px`` long (LSD)."""
    lsd = cv2.createLineSegmentDetector()
    lines = lsd.detect(gray)[0]
    if lines is None:
        return np.zeros((0, 4))
    seg = lines.reshape(-1, 4).astype(float)
    length = np.hypot(seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1])
    return seg[length >= min_length_px]


def vertical_from_segments(segments_px: np.ndarray, intrinsics: Intrinsics, rough_up: np.ndarray, *,
                           max_angle_deg: float = 30.0, inlier_deg: float = 1.5, min_segments: int = 12,
                           iterations: int = 500, seed: int = 0) -> VerticalEstimate:
    """The vertical vanishing direction of (N, 4) pixel segments, near ``rough_up`` (camera frame).

    Segments whose image direction is more than ``max_angle_deg`` from the
    rough up's image direction at their midpoint are not considered; a
    segment is an inlier when the line from its midpoint to the vanishing
    point is within ``inlier_deg`` of it. Fewer than ``min_segments`` inliers
    give no estimate.
    """
    rough = np.asarray(rough_up, dtype=float)
    rough = rough / np.linalg.norm(rough)
    if len(segments_px) == 0:
        return VerticalEstimate(None, 0, 0, float("nan"))
    K = intrinsics.K
    Kinv = np.linalg.inv(K)
    ends = segments_px.reshape(-1, 2, 2)
    xn = np.einsum("ij,nkj->nki", Kinv[:2, :2], ends) + Kinv[:2, 2]
    xn = undistort(xn, intrinsics.dist)
    p0 = np.concatenate([xn[:, 0], np.ones((len(xn), 1))], axis=1)
    p1 = np.concatenate([xn[:, 1], np.ones((len(xn), 1))], axis=1)
    mid = 0.5 * (p0 + p1)
    d = xn[:, 1] - xn[:, 0]
    length = np.linalg.norm(d, axis=1)
    d = d / length[:, None]
    lines = np.cross(p0, p1)
    lines = lines / np.linalg.norm(lines[:, :2], axis=1, keepdims=True)  # l . x is then a distance in the image

    def towards(v: np.ndarray) -> np.ndarray:
        """Unit image directions from every midpoint towards the vanishing point of direction v."""
        t = v[:2][None, :] - mid[:, :2] * v[2]  # direction of (v / v_z - mid) times v_z, valid for v_z = 0 too
        return t / np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-12)

    cos_near = np.abs(np.sum(d * towards(rough), axis=1))
    cand = np.flatnonzero(cos_near > np.cos(np.radians(max_angle_deg)))
    if len(cand) < min_segments:
        return VerticalEstimate(None, 0, len(cand), float("nan"))
    rng = np.random.default_rng(seed)
    w = length[cand]
    cos_in = np.cos(np.radians(inlier_deg))
    best, best_score = None, 0.0
    for _ in range(iterations):
        i, j = rng.choice(len(cand), 2, replace=False, p=w / w.sum())
        v = np.cross(lines[cand[i]], lines[cand[j]])
        n = np.linalg.norm(v)
        if n < 1e-12:
            continue
        v = v / n
        if v @ rough < 0:
            v = -v
        if v @ rough < np.cos(np.radians(max_angle_deg)):
            continue
        inl = np.abs(np.sum(d[cand] * towards(v)[cand], axis=1)) > cos_in
        score = float(w[inl].sum())
        if score > best_score:
            best, best_score = inl, score
    if best is None or best.sum() < min_segments:
        return VerticalEstimate(None, 0 if best is None else int(best.sum()), len(cand), float("nan"))
    for _ in range(3):  # total least squares on the inliers, then re-select them
        L = lines[cand[best]] * np.sqrt(w[best])[:, None]
        v = np.linalg.eigh(L.T @ L)[1][:, 0]
        if v @ rough < 0:
            v = -v
        best = np.abs(np.sum(d[cand] * towards(v)[cand], axis=1)) > cos_in
        if best.sum() < min_segments:
            return VerticalEstimate(None, int(best.sum()), len(cand), float("nan"))
    cosines = np.clip(np.abs(np.sum(d[cand[best]] * towards(v)[cand[best]], axis=1)), -1, 1)
    spread = float(np.degrees(np.sqrt(np.mean(np.arccos(cosines) ** 2))))
    return VerticalEstimate(v, int(best.sum()), len(cand), spread)


def vertical_from_images(images: list[np.ndarray], intrinsics: Intrinsics, rough_up: np.ndarray,
                         exclude_px: list[tuple[float, float, float, float] | None] | None = None,
                         **kwargs) -> VerticalEstimate:
    """:func:`vertical_from_segments` on the segments of several frames of one stationary camera.

    ``images`` are BGR or grey frames of any size (scaled to the intrinsics'
    image size); ``exclude_px`` gives per image a box (x0, y0, x1, y1) in the
    intrinsics' pixels whose segments are left out (the person).
    """
    segs = []
    for k, img in enumerate(images):
        gray = img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        s = intrinsics.width / gray.shape[1]
        seg = line_segments(gray, min_length_px=0.04 * max(gray.shape) ) * s
        box = None if exclude_px is None else exclude_px[k]
        if box is not None and len(seg):
            x0, y0, x1, y1 = box
            mx, my = 0.5 * (seg[:, 0] + seg[:, 2]), 0.5 * (seg[:, 1] + seg[:, 3])
            seg = seg[~((mx > x0) & (mx < x1) & (my > y0) & (my < y1))]
        segs.append(seg)
    allseg = np.concatenate(segs) if segs else np.zeros((0, 4))
    return vertical_from_segments(allseg, intrinsics, rough_up, **kwargs)
