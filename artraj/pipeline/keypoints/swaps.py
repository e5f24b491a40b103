"""Undoing the detector's left/right swaps by temporal consistency.

2D detectors sometimes label a whole body mirrored for a stretch of frames
(they mistake a back view for a front view) or swap the legs alone. In the
image the keypoints then jump: the left wrist is suddenly where the right
wrist was. A real turn moves the keypoints continuously instead, so the
labelling that moves least from frame to frame is the right one, up to one
choice for the whole sequence, which follows the detector's own labels in
most frames.

:func:`repair_swaps` finds that labelling by dynamic programming (Viterbi)
over two states per frame, labelled as detected or swapped. A transition
costs the keypoints' squared displacement in units of the torso's length
(capped per joint, so one wild keypoint cannot force a swap), divided by the
number of frames between the two; a swapped frame costs a little, which
breaks ties toward the detector. Four labellings are searched jointly: as
detected, the whole body swapped, the legs alone swapped (knees and ankles;
the hips go with the torso), and all but the legs swapped.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from artraj.core.tracks import Keypoints2D

#: left/right pairs of artraj15 joint names, by group
BODY_PAIRS = (("l_hip", "r_hip"), ("l_shoulder", "r_shoulder"), ("l_elbow", "r_elbow"),
              ("l_wrist", "r_wrist"), ("l_knee", "r_knee"), ("l_ankle", "r_ankle"))
LEG_PAIRS = (("l_knee", "r_knee"), ("l_ankle", "r_ankle"))

#: a joint's squared step, in torso lengths, is capped here: beyond it the step is
#: no more evidence than a wild detection, whichever labelling is right.
STEP_CAP = 1.0
#: the cost of a frame labelled against the detector, in the same units (a
#: tie-breaker: far below the cost of one real swap of the shoulders, about 2 x 0.6)
SWAP_COST = 0.02
#: a step larger than this many torso lengths in one frame, left after the repair,
#: is reported as the detector disagreeing with itself
JUMP_TORSO = 0.5


@dataclass(frozen=True)
class SwapReport:
    """What :func:`repair_swaps` changed and noticed.

    Attributes:
        labelling: (F,) int, each frame's labelling: 0 as detected, 1 whole
            body swapped, 2 legs swapped, 3 all but the legs swapped.
        jumps: frames where a joint still moves more than ``JUMP_TORSO`` torso
            lengths from its previous sighting (the detector disagreeing with itself).
        torso_px: the torso length used as the unit, pixels.
    """

    labelling: np.ndarray
    jumps: tuple[int, ...]
    torso_px: float

    @property
    def repaired(self) -> int:
        """Frames with any relabelling."""
        return int((self.labelling != 0).sum())

    @property
    def legs_swapped(self) -> np.ndarray:
        """(F,) bool: frames whose knees and ankles were swapped."""
        return np.isin(self.labelling, (1, 2))

    @property
    def upper_swapped(self) -> np.ndarray:
        """(F,) bool: frames whose hips, shoulders and arms were swapped."""
        return np.isin(self.labelling, (1, 3))


def torso_length_px(kp: Keypoints2D) -> float:
    """Median distance between the hips' and the shoulders' midpoints; a tenth of the image diagonal if unseen."""
    idx = {j: i for i, j in enumerate(kp.joints)}
    p = kp.points_px
    hips = (p[:, idx["l_hip"]] + p[:, idx["r_hip"]]) / 2
    shoulders = (p[:, idx["l_shoulder"]] + p[:, idx["r_shoulder"]]) / 2
    d = np.linalg.norm(shoulders - hips, axis=-1)
    d = d[np.isfinite(d) & (d > 0)]
    return float(np.median(d)) if len(d) else float(np.hypot(*kp.image_size) / 10)


def labellings(joints: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
    """The relabellings searched: as detected, whole body swapped, legs swapped, all but the legs swapped.

    Returns:
        perms: (4, J) joint index arrays; ``points[:, perms[s]]`` is labelling s.
        pairs: (P, 2) the left/right joint pairs (the units of evidence).
    """
    idx = {j: i for i, j in enumerate(joints)}
    pairs = np.array([(idx[a], idx[b]) for a, b in BODY_PAIRS if a in idx and b in idx], dtype=int).reshape(-1, 2)
    legs = {idx[j] for pair in LEG_PAIRS for j in pair if j in idx}
    perms = np.tile(np.arange(len(joints)), (4, 1))
    for a, b in pairs:
        for s, swapped in ((1, True), (2, a in legs), (3, a not in legs)):
            if swapped:
                perms[s, a], perms[s, b] = b, a
    return perms, pairs


def swap_states(points: np.ndarray, perms: np.ndarray, pairs: np.ndarray, scale: float) -> np.ndarray:
    """(F,) int: the labelling of each frame (an index into ``perms``) that moves least, by Viterbi.

    Args:
        points: (F, J, 2) pixels, NaN where not seen.
        perms: (S, J) relabellings, the first the identity (:func:`labellings`).
        pairs: (P, 2) joint indices of the left/right pairs; each relabelling swaps whole pairs.
        scale: the unit of displacement, pixels.
    """
    n, n_states = points.shape[0], len(perms)
    versions = points[:, perms].transpose(1, 0, 2, 3)  # (S, F, J, 2)
    # a pair is evidence only where both of its joints are seen, so every labelling sees the same points
    seen = np.isfinite(points[:, pairs]).all(axis=(-1, -2))  # (F, P)
    frames = np.flatnonzero(seen.any(axis=1))
    state = np.zeros(n, dtype=int)
    if len(frames) < 2:
        return state
    unary = np.full(n_states, SWAP_COST)
    unary[0] = 0.0
    cost = unary.copy()
    back = np.zeros((len(frames), n_states), dtype=int)
    last_seen: list[int | None] = [int(frames[0]) if seen[frames[0], k] else None for k in range(len(pairs))]
    for i, f in enumerate(frames[1:], start=1):
        trans = np.zeros((n_states, n_states))  # [previous labelling, this labelling]
        for k in np.flatnonzero(seen[f]):
            g = last_seen[k]
            # the pair's last sighting, in the labelling the path has at the frame before this one
            # (a first-order approximation where the pair was unseen in between)
            if g is not None:
                step = versions[None, :, f, pairs[k]] - versions[:, None, g, pairs[k]]  # (S, S, 2, 2)
                trans += np.minimum((step * step).sum(axis=-1) / (scale * scale * (f - g)), STEP_CAP).sum(axis=-1)
            last_seen[k] = int(f)
        total = cost[:, None] + trans
        back[i] = np.argmin(total, axis=0)
        cost = total[back[i], np.arange(n_states)] + unary
    s = int(np.argmin(cost))
    for i in range(len(frames) - 1, -1, -1):
        state[frames[i]] = s
        s = back[i, s]
    return state


def _jumps(points: np.ndarray, scale: float) -> tuple[int, ...]:
    out = []
    last = np.full(points.shape[1:], np.nan)
    for f in range(points.shape[0]):
        step = np.linalg.norm(points[f] - last, axis=-1)
        if np.nanmax(step, initial=0.0) > JUMP_TORSO * scale:
            out.append(f)
        seen = np.isfinite(points[f]).all(axis=-1)
        last[seen] = points[f, seen]
    return tuple(out)


def repair_swaps(kp: Keypoints2D) -> tuple[Keypoints2D, SwapReport]:
    """``kp`` with its left/right swaps undone, and what was changed (:class:`SwapReport`)."""
    perms, pairs = labellings(kp.joints)
    scale = torso_length_px(kp)
    state = swap_states(kp.points_px, perms, pairs, scale)
    rows = np.arange(kp.n_frames)[:, None]
    points, scores = kp.points_px[rows, perms[state]], kp.scores[rows, perms[state]]
    depth = None if kp.depth_px is None else kp.depth_px[rows, perms[state]]
    fixed = Keypoints2D(points, scores, kp.image_size, kp.fps, kp.joints, depth)
    return fixed, SwapReport(state, _jumps(points, scale), scale)
