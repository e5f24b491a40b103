"""A 2D keypoint detector's view of occlusion.

:func:`artraj.core.synthetic.observe` already gives the projected joints with
pixel noise, scores, random and burst gaps, and ``null`` outside the image.
On top of it, joints hidden by the body or the scene (found by the renderer,
:func:`artraj.pipeline.rendering.body.hidden_joints`) are dropped at a configurable
rate; the rest of them are kept as a detector's guess would be: with more
noise and a lower score.
"""

from __future__ import annotations

import numpy as np

from artraj.core.tracks import Keypoints2D


def apply_occlusion(
    kp: Keypoints2D,
    hidden: np.ndarray,
    rng: np.random.Generator,
    *,
    drop_rate: float = 0.8,
    guess_noise_px: float = 6.0,
) -> Keypoints2D:
    """Keypoints with hidden joints dropped (rate ``drop_rate``) or guessed.

    Args:
        kp: detections (F, J) from :func:`artraj.core.synthetic.observe`.
        hidden: (F, J) bool, True where the joint is occluded in the frame.
        drop_rate: share of hidden joints written as ``null``.
        guess_noise_px: extra Gaussian noise (std, pixels) on the hidden joints kept.
    """
    if hidden.shape != kp.scores.shape:
        raise ValueError(f"{hidden.shape=} but expected {kp.scores.shape}")
    uv, scores = kp.points_px.copy(), kp.scores.copy()
    drop = hidden & (rng.random(hidden.shape) < drop_rate)
    guess = hidden & ~drop
    uv[guess] += rng.normal(scale=guess_noise_px, size=(int(guess.sum()), 2))
    scores[guess] *= rng.uniform(0.2, 0.5, size=int(guess.sum()))
    W, H = kp.image_size
    outside = (uv[..., 0] < 0) | (uv[..., 0] > W - 1) | (uv[..., 1] < 0) | (uv[..., 1] > H - 1)
    drop |= outside
    uv[drop] = np.nan
    scores[drop] = np.nan
    return Keypoints2D(uv, scores, kp.image_size, kp.fps, kp.joints)
