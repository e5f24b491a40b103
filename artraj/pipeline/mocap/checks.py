"""Checks of a rig mapped to artraj15: zero-length bones, and left and right the wrong way round.

Both look at up to :data:`SAMPLE_FRAMES` frames spread over the clip (the first, the last and
evenly between), so that a converter's rest frame 0 or a few odd frames do not decide.

Mirrored sides: the subject's left is ``up x forward`` (``up`` from the pelvis to the neck,
``forward`` the way the feet point: from each ankle to the mean of the rig joints below it,
the toes; without toes, the way the knees bend out of the hip-ankle line). Both are
measured without the left/right labels, so ``(l_hip - r_hip) + (l_shoulder - r_shoulder)``
along that left tells whether the labels are the right way round. A frame counts when the
three vectors are far from degenerate (|cosine| > :data:`MIN_COSINE`); the sides are swapped
when at least :data:`MIRRORED_FRACTION` of the counted frames say so. Over the 239 CMU clips
of the prior's corpus (all named the right way round) at most 21% of the frames say so
(01_12, climbing and hanging, feet dangling), 0-5% in most; so a mirrored rig gives 79% or
more, and a share between 30% and 70% is reported as unclear.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from artraj.core.skeleton import JOINTS, PARENTS

from ..errors import InputError

SAMPLE_FRAMES = 100
MIN_COSINE = 0.3
MIRRORED_FRACTION = 0.7
#: a bone shorter than this fraction of the skeleton's size has zero length
ZERO_LENGTH_FRACTION = 1e-3


def sample_frames(n_frames: int) -> np.ndarray:
    """Indices of up to :data:`SAMPLE_FRAMES` frames from first to last."""
    return np.unique(np.linspace(0, max(n_frames - 1, 0), min(n_frames, SAMPLE_FRAMES)).round().astype(int))


def _describe(joint: str, sources: Mapping[str, Sequence[str]]) -> str:
    if joint in sources:
        return " + ".join(sources[joint]) if len(sources[joint]) > 1 else sources[joint][0]
    if joint == "pelvis":
        return f"midpoint of {_describe('l_hip', sources)}, {_describe('r_hip', sources)}"
    if joint == "neck":
        return f"midpoint of {_describe('l_shoulder', sources)}, {_describe('r_shoulder', sources)}"
    return "?"


def check_bone_lengths(X: np.ndarray, sources: Mapping[str, Sequence[str]], source: str) -> None:
    """InputError naming the first artraj15 bone of zero length (and its rig joints).

    Args:
        X: (F, 15, 3) artraj15 positions of the sampled frames, file units.
        sources: artraj15 joint -> rig joints, for the message.
        source: the file, for the message.
    """
    size = float(np.median(np.linalg.norm(np.ptp(X, axis=1), axis=-1)))
    if not np.isfinite(size) or size <= 0:
        raise InputError(f"{source}: every artraj15 joint at one point (or not finite); expected a skeleton")
    for j in JOINTS:
        p = PARENTS[j]
        if p is None:
            continue
        length = float(np.median(np.linalg.norm(X[:, JOINTS.index(j)] - X[:, JOINTS.index(p)], axis=-1)))
        if not length > ZERO_LENGTH_FRACTION * size:
            raise InputError(
                f"{source}: bone {p} -> {j} ({_describe(p, sources)} -> {_describe(j, sources)}) has zero length "
                f"({length:.3g} file units, the skeleton spans {size:.3g}); expected distinct joints")


@dataclass(frozen=True)
class SideCheck:
    """Result of :func:`check_sides`: ``cue`` "toes", "knees" or None (nothing to tell forward by)."""

    cue: str | None
    frames: int  # frames that counted
    mirrored_fraction: float  # of those, the share with left on the subject's right (NaN if none)

    @property
    def mirrored(self) -> bool:
        return self.frames > 0 and self.mirrored_fraction >= MIRRORED_FRACTION

    @property
    def unclear(self) -> bool:
        return self.frames > 0 and 1 - MIRRORED_FRACTION < self.mirrored_fraction < MIRRORED_FRACTION


def _below(parents: Sequence[int], j: int) -> list[int]:
    """All joints below joint ``j`` in the hierarchy (parents come before children)."""
    inside = {j}
    out = []
    for k in range(j + 1, len(parents)):
        if parents[k] in inside:
            inside.add(k)
            out.append(k)
    return out


def check_sides(X: np.ndarray, P: np.ndarray, names: Sequence[str], parents: Sequence[int],
                sources: Mapping[str, Sequence[str]]) -> SideCheck:
    """Whether the mapped left side lies on the subject's left (see the module docstring).

    Args:
        X: (F, 15, 3) artraj15 positions of the sampled frames.
        P: (F, N, 3) the rig's joint positions of the same frames.
        names, parents: the rig's joints.
        sources: artraj15 joint -> rig joints (for the ankles' toes).
    """
    def at(j: str) -> np.ndarray:
        return X[:, JOINTS.index(j)]

    index = {n: i for i, n in enumerate(names)}
    toes = []
    for side in "lr":
        ankle = sources.get(f"{side}_ankle", ())
        below = _below(parents, index[ankle[0]]) if len(ankle) == 1 and ankle[0] in index else []
        if below:
            toes.append(P[:, below].mean(axis=1) - at(f"{side}_ankle"))
    if len(toes) == 2:
        forward, cue = toes[0] + toes[1], "toes"
    else:
        forward = sum(at(f"{s}_knee") - 0.5 * (at(f"{s}_hip") + at(f"{s}_ankle")) for s in "lr")
        cue = "knees"
    up = at("neck") - at("pelvis")
    across = at("l_hip") - at("r_hip") + at("l_shoulder") - at("r_shoulder")
    up_n = up / np.maximum(np.linalg.norm(up, axis=-1, keepdims=True), 1e-300)
    forward = forward - np.sum(forward * up_n, axis=-1, keepdims=True) * up_n
    left = np.cross(up_n, forward)
    denom = np.linalg.norm(left, axis=-1) * np.linalg.norm(across, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        cos = np.sum(left * across, axis=-1) / denom
    counted = np.isfinite(cos) & (np.abs(cos) > MIN_COSINE)
    n = int(counted.sum())
    if n == 0:
        return SideCheck(None, 0, float("nan"))
    return SideCheck(cue, n, float(np.mean(cos[counted] < 0)))


def swap_sides(sources: Mapping[str, tuple[str, ...]]) -> dict[str, tuple[str, ...]]:
    """The mapping with every ``l_`` and ``r_`` joint's rig joints exchanged."""
    def other(j: str) -> str:
        return {"l_": "r_", "r_": "l_"}.get(j[:2], j[:2]) + j[2:] if j[:2] in ("l_", "r_") else j

    return {other(j): v for j, v in sources.items()}
