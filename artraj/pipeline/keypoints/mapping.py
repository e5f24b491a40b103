"""From a format's keypoints to artraj15: confidence threshold, copies and midpoints."""

from __future__ import annotations

import numpy as np

from .layouts import Layout

#: Default confidence below which a keypoint counts as not seen.
DEFAULT_THRESHOLD = 0.3


def seen_mask(raw: np.ndarray, threshold: float) -> np.ndarray:
    """(..., K) bool: finite keypoints whose score is at least ``threshold`` and above 0.

    A score of 0 always means "not detected" (OpenPose writes 0, 0, 0 there),
    whatever the threshold.
    """
    c = raw[..., 2]
    return np.isfinite(raw).all(axis=-1) & (c > 0) & (c >= threshold)


def to_artraj15(layout: Layout, raw: np.ndarray, threshold: float = DEFAULT_THRESHOLD,
                joints: tuple[str, ...] | None = None) -> np.ndarray:
    """artraj15 joints from one or more people in ``layout``.

    Args:
        raw: (..., K, 3) ``[x_px, y_px, score]`` in the layout's order (NaN where absent).
        threshold: keypoints scoring below it are not seen.
    Returns:
        (..., 15, 3) ``[x_px, y_px, score]``, NaN where the joint is not seen. A
        joint made from several keypoints is their mean, scored by the lowest
        of their scores; scores are clipped to [0, 1] (some detectors' scores
        are heatmap values slightly above 1).
    """
    from artraj.core.skeleton import JOINTS

    joints = joints or JOINTS
    raw = np.asarray(raw, dtype=float)
    if raw.shape[-2:] != (layout.size, 3):
        raise ValueError(f"{raw.shape=} but expected (..., {layout.size}, 3) for {layout.name}")
    seen = seen_mask(raw, threshold)
    out = np.full(raw.shape[:-2] + (len(joints), 3), np.nan)
    for j, joint in enumerate(joints):
        todo = np.ones(raw.shape[:-2], dtype=bool)
        for alt in layout.to_artraj15[joint]:
            idx = [layout.index(n) for n in alt]
            ok = todo & seen[..., idx].all(axis=-1)
            out[ok, j, :2] = raw[..., idx, :2][ok].mean(axis=-2)
            out[ok, j, 2] = np.clip(raw[..., idx, 2][ok].min(axis=-1), 0.0, 1.0)
            todo &= ~ok
    return out
