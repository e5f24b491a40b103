"""BVH writer for an :class:`artraj.core.retarget.Animation`.

Layout (read the same by our reader, ``bvhio``, Blender and three.js):

- ``ROOT pelvis`` with ``OFFSET 0 0 0`` and ``CHANNELS 6 Xposition
  Yposition Zposition Zrotation Xrotation Yrotation``: the position channels
  are the pelvis' position;
- every other joint ``CHANNELS 3 Zrotation Xrotation Yrotation`` (intrinsic
  Z, then X, then Y: ``R = Rz Rx Ry``), OFFSET its rest offset; the leaves
  (head, wrists, ankles) end in an ``End Site``;
- a *stretch* joint (its distance to its parent varies in the input, see
  :mod:`artraj.core.retarget`) has 6 channels, its position channels holding its
  whole offset from its parent, and ``OFFSET 0 0 0``. Readers disagree on
  position channels with a non-zero OFFSET (Blender and bvhio replace the
  OFFSET with them, three.js and ``artraj.pipeline.mocap.bvh`` add them to it); with
  a zero OFFSET every reader gives the same positions.

Euler angles are made continuous over frames: of the two angle triples of
each rotation, and their 360-degree turns, the one nearest the previous
frame's is written, so tools that interpolate the channels never swing the
long way round.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from artraj.core.retarget import Animation

from ..atomic import write_text_atomic

#: Rotation channel order of every joint (intrinsic, as in the BVH file).
ROTATION_ORDER = "ZXY"


def continuous_euler_deg(R: np.ndarray, order: str = ROTATION_ORDER) -> np.ndarray:
    """(F, J, 3) intrinsic Euler angles in degrees of (F, J, 3, 3) rotations, continuous over F.

    For a Tait-Bryan order, (a, b, c) and (a + 180, 180 - b, c + 180) are the
    same rotation; per frame the triple (with 360-degree turns) closest to the
    previous frame's is kept.
    """
    f, J = R.shape[:2]
    e1 = Rotation.from_matrix(R.reshape(-1, 3, 3)).as_euler(order.upper(), degrees=True).reshape(f, J, 3)
    e2 = e1 + np.array([180.0, 0.0, 180.0])
    e2[..., 1] = 180.0 - e1[..., 1]
    out = np.empty_like(e1)
    out[0] = np.where(np.abs(e1[0]).sum(-1, keepdims=True) <= np.abs(_wrap(e2[0])).sum(-1, keepdims=True),
                      e1[0], _wrap(e2[0]))
    # Sequential over frames (each choice depends on the previous), vectorised over joints.
    for t in range(1, f):
        prev = out[t - 1]
        c1 = prev + _wrap(e1[t] - prev)
        c2 = prev + _wrap(e2[t] - prev)
        d1 = np.abs(c1 - prev).sum(-1, keepdims=True)
        d2 = np.abs(c2 - prev).sum(-1, keepdims=True)
        out[t] = np.where(d1 <= d2, c1, c2)
    return out


def _wrap(a: np.ndarray) -> np.ndarray:
    """Angles in degrees wrapped to [-180, 180)."""
    return (a + 180.0) % 360.0 - 180.0


def _depth_first(parents: np.ndarray) -> list[int]:
    children: dict[int, list[int]] = {}
    for j, p in enumerate(parents):
        children.setdefault(int(p), []).append(j)
    order: list[int] = []
    stack = list(reversed(children[-1]))
    while stack:
        j = stack.pop()
        order.append(j)
        stack.extend(reversed(children.get(j, [])))
    return order


def bvh_text(anim: Animation, fps: float, decimals: int = 6) -> str:
    """The BVH file of an animation (lengths in the animation's file units)."""
    rest = anim.rest
    par = rest.parents
    order = _depth_first(par)
    children = {int(p) for p in par if p >= 0}
    fmt = f"{{:.{decimals}f}}"
    rot_channels = " ".join(f"{a}rotation" for a in ROTATION_ORDER)
    has_pos = [j == 0 or bool(anim.stretch[j]) for j in range(len(rest.joints))]

    lines = ["HIERARCHY"]
    depth: dict[int, int] = {}
    open_levels: list[int] = []  # depths of the joints whose '{' is still open

    def close_to(level: int) -> None:
        while open_levels and open_levels[-1] >= level:
            lines.append("  " * open_levels.pop() + "}")

    for j in order:
        d = 0 if par[j] < 0 else depth[int(par[j])] + 1
        depth[j] = d
        close_to(d)
        ind = "  " * d
        lines.append(f"{ind}{'ROOT' if d == 0 else 'JOINT'} {rest.joints[j]}")
        lines.append(f"{ind}{{")
        off = np.zeros(3) if has_pos[j] else rest.offsets[j]
        lines.append(f"{ind}  OFFSET " + " ".join(fmt.format(v) for v in off))
        if has_pos[j]:
            lines.append(f"{ind}  CHANNELS 6 Xposition Yposition Zposition {rot_channels}")
        else:
            lines.append(f"{ind}  CHANNELS 3 {rot_channels}")
        if j not in children:
            end = rest.end_offsets.get(j, 0.25 * rest.offsets[j])
            lines += [f"{ind}  End Site", f"{ind}  {{",
                      f"{ind}    OFFSET " + " ".join(fmt.format(v) for v in end), f"{ind}  }}"]
        open_levels.append(d)
    close_to(0)

    angles = continuous_euler_deg(anim.local_rotations)
    cols = []
    for j in order:
        if has_pos[j]:
            cols.append(anim.translations[:, j])
        cols.append(angles[:, j])
    motion = np.concatenate(cols, axis=1)
    lines += ["MOTION", f"Frames: {anim.n_frames}", f"Frame Time: {1.0 / fps:.8f}"]
    # Values near zero print as "-0.000000" otherwise.
    motion = np.where(np.abs(motion) < 0.5 * 10.0 ** -decimals, 0.0, motion)
    lines += [" ".join(fmt.format(v) for v in row) for row in motion]
    return "\n".join(lines) + "\n"


def write_bvh(path: str | Path, anim: Animation, fps: float) -> Path:
    """Write the animation as BVH, atomically; returns the path."""
    if not fps > 0:
        raise ValueError(f"{fps=} but expected frames per second > 0")
    return write_text_atomic(path, bvh_text(anim, fps))
