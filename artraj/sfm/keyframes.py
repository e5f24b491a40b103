"""Keyframes: the frames worth mapping, chosen from the tracks.

Consecutive video frames are nearly the same view; mapping all of them
costs bundle adjustment time and adds no geometry. A frame becomes the next
keyframe when, since the last keyframe,

- the tracks have moved by ``max_flow`` of the image diagonal (median; the
  view has changed enough to give parallax), or
- fewer than ``min_shared`` of the last keyframe's tracks are still seen
  (the view is being lost: a fast turn, an occluding subject), or
- ``max_gap`` frames have passed (a nearly still camera still gets keyframes).

The other frames are registered against the keyframes' map afterwards.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .tracks import Tracks


@dataclass(frozen=True, kw_only=True)
class KeyframeOptions:
    max_flow: float = 0.02  # median track motion since the last keyframe, fraction of the image diagonal
    min_shared: float = 0.7  # of the last keyframe's tracks
    max_gap: int = 30  # frames; denser keyframes of one view slow the mapper and do not make it more accurate
    min_keyframes: int = 8  # short clips: at least this many (evenly spread) when they have the frames


def select_keyframes(tracks: Tracks, options: KeyframeOptions = KeyframeOptions()) -> np.ndarray:
    """Sorted frame indices of the keyframes; the first and the last frame are always among them."""
    n = tracks.n_frames
    if n <= options.min_keyframes:
        return np.arange(n)
    diag = float(np.hypot(*tracks.image_size))
    keys = [0]
    for f in range(1, n):
        k = keys[-1]
        ia, ib = tracks.common(k, f)
        shared = len(ia) / max(len(tracks.ids[k]), 1)
        flow = float(np.median(np.linalg.norm(tracks.xy_px[f][ib] - tracks.xy_px[k][ia], axis=1))) if len(ia) else np.inf
        if flow >= options.max_flow * diag or shared < options.min_shared or f - k >= options.max_gap:
            # the frame before the one that crosses a threshold keeps the view connected
            keys.append(f if f - k == 1 or f - k >= options.max_gap else f - 1)
    if keys[-1] != n - 1:
        keys.append(n - 1)
    keys = np.unique(keys)
    if len(keys) < options.min_keyframes:
        keys = np.unique(np.concatenate([keys, np.round(np.linspace(0, n - 1, options.min_keyframes)).astype(int)]))
    return keys
