"""BVH (Biovision hierarchy) reader with vectorised forward kinematics.

Supported: any rotation channel order per joint (``Zrotation Xrotation
Yrotation``, two or one rotation channels, or none), position channels on any
joint (the root with or without them), ``End Site`` blocks, CRLF or LF line
ends. Semantics, as in the common readers (Blender, bvhio):

- A joint's local frame is ``T = Trans(OFFSET + position channels) @ Rot``,
  with ``Rot`` the product of its rotation channels in the order listed
  (intrinsic; see :mod:`artraj.core.kinematics`). Angles are degrees.
- Readers disagree on position channels beside a non-zero OFFSET: three.js
  adds them to it (as above), Blender and bvhio replace it with them. A file
  whose joints below the root repeat their OFFSET in their position channels
  (the Bandai Namco dataset: six channels on every joint) means the second:
  read by adding, every bone would be twice its length. So does a root whose
  channels start near its non-zero OFFSET (Mixamo exported by Blender). Then
  (:func:`position_channels_replace_offset`) ``T = Trans(position channels)
  @ Rot`` for every joint with position channels (``BVH.positions_replace``).
- An end site has its OFFSET and no channels; it is named
  ``"<parent>_end"`` (``_end2``, ... if a joint has several).

Positions are in the file's own length unit and world frame; conversion to
metres and to artraj15 happens in :mod:`artraj.pipeline.mocap` (``load_mocap``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from artraj.core.kinematics import euler_to_matrix, forward_kinematics

from ..errors import InputError

#: Recognised channel names (case-insensitive in files) -> canonical spelling.
CHANNEL_NAMES: dict[str, str] = {
    n.lower(): n
    for n in ("Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation")
}


@dataclass(frozen=True)
class BVH:
    """A parsed BVH file.

    Attributes:
        path: the file read.
        names: (N,) joint names, parents before children, end sites included.
        parents: (N,) parent index, -1 for the root.
        offsets: (N, 3) OFFSET of each joint in its parent's frame, file units.
        channels: per joint, its channel names in file order (() for end sites).
        end_site: per joint, True for an End Site.
        positions_replace: position channels replace the joint's OFFSET
            instead of adding to it (see the module docstring).
        frame_time_s: seconds per frame.
        motion: (F, C) channel values in file order; degrees and file units.
    """

    path: str
    names: tuple[str, ...]
    parents: tuple[int, ...]
    offsets: np.ndarray
    channels: tuple[tuple[str, ...], ...]
    frame_time_s: float
    motion: np.ndarray
    end_site: tuple[bool, ...]
    positions_replace: bool = False

    @property
    def n_frames(self) -> int:
        return int(self.motion.shape[0])

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time_s

    def index(self, name: str) -> int:
        """Index of a joint; KeyError naming the joint if absent."""
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"no joint {name!r} in {self.path}") from None

    def channel_columns(self) -> list[np.ndarray]:
        """Per joint, the (k,) column indices of its channels in ``motion``."""
        cols, start = [], 0
        for ch in self.channels:
            cols.append(np.arange(start, start + len(ch)))
            start += len(ch)
        return cols

    def local_transforms(self) -> tuple[np.ndarray, np.ndarray]:
        """Per-frame local offsets (F, N, 3) in file units and rotations (F, N, 3, 3)."""
        f, n = self.n_frames, len(self.names)
        rot = np.broadcast_to(np.eye(3), (f, n, 3, 3)).copy()
        off = np.broadcast_to(self.offsets, (f, n, 3)).copy()
        by_order: dict[str, list[tuple[int, np.ndarray]]] = {}
        for j, (ch, cols) in enumerate(zip(self.channels, self.channel_columns())):
            rcols = [c for name, c in zip(ch, cols) if name.endswith("rotation")]
            order = "".join(name[0] for name in ch if name.endswith("rotation"))
            if rcols:
                by_order.setdefault(order, []).append((j, np.asarray(rcols)))
            for name, c in zip(ch, cols):
                if name.endswith("position"):
                    axis = "XYZ".index(name[0])
                    if self.positions_replace:
                        off[:, j, axis] = self.motion[:, c]
                    else:
                        off[:, j, axis] += self.motion[:, c]
        # One scipy call per distinct channel order, over all frames and joints.
        for order, items in by_order.items():
            joints = [j for j, _ in items]
            angles = np.stack([self.motion[:, c] for _, c in items], axis=1)
            rot[:, joints] = euler_to_matrix(angles, order)
        return off, rot

    def positions(self) -> np.ndarray:
        """(F, N, 3) world positions of all joints incl. end sites, file units."""
        off, rot = self.local_transforms()
        pos, _ = forward_kinematics(self.parents, off, rot)
        return pos


class _Tokens:
    """Whitespace tokens of the HIERARCHY section, each with its 1-based line number."""

    def __init__(self, lines: list[str], path: str) -> None:
        self.items: list[tuple[str, int]] = []
        self.path = path
        self.pos = 0
        self.motion_line = -1
        for i, line in enumerate(lines):
            words = line.split()
            if words and words[0].upper() == "MOTION":
                self.motion_line = i
                break
            self.items.extend((w, i + 1) for w in words)
        self.last_line = len(lines)

    def error(self, msg: str, line: int | None = None) -> InputError:
        where = line if line is not None else self.peek_line()
        return InputError(f"{Path(self.path).name}:{where}: {msg}")

    def peek_line(self) -> int:
        return self.items[self.pos][1] if self.pos < len(self.items) else self.last_line

    def next(self, what: str) -> tuple[str, int]:
        if self.pos >= len(self.items):
            raise self.error(f"file ended inside HIERARCHY, expected {what}")
        tok = self.items[self.pos]
        self.pos += 1
        return tok

    def expect(self, word: str) -> int:
        tok, line = self.next(repr(word))
        if tok.upper() != word.upper():
            raise self.error(f"found {tok!r}, expected {word!r}", line)
        return line

    def number(self, what: str) -> float:
        tok, line = self.next(what)
        try:
            return float(tok)
        except ValueError:
            raise self.error(f"found {tok!r}, expected a number ({what})", line) from None


def _parse_hierarchy(tk: _Tokens) -> tuple[list[str], list[int], list[list[float]], list[tuple[str, ...]], list[bool]]:
    names: list[str] = []
    ends: list[bool] = []
    parents: list[int] = []
    offsets: list[list[float]] = []
    channels: list[tuple[str, ...]] = []
    tk.expect("HIERARCHY")
    tok, line = tk.next("ROOT")
    if tok.upper() != "ROOT":
        raise tk.error(f"found {tok!r}, expected ROOT", line)
    stack: list[int] = []  # open joints
    kind, parent = "ROOT", -1
    while True:
        if kind in ("ROOT", "JOINT"):
            name, name_line = tk.next("a joint name")
            if name in names:
                raise tk.error(f"joint name {name!r} used twice, expected unique names", name_line)
        else:  # End Site
            n_end = sum(1 for p, e in zip(parents, ends) if p == parent and e)
            name = f"{names[parent]}_end" + (str(n_end + 1) if n_end else "")
        tk.expect("{")
        tk.expect("OFFSET")
        off = [tk.number("OFFSET x"), tk.number("OFFSET y"), tk.number("OFFSET z")]
        chans: tuple[str, ...] = ()
        if kind != "End":
            tk.expect("CHANNELS")
            count_tok, count_line = tk.next("channel count")
            if not count_tok.isdigit():
                raise tk.error(f"found {count_tok!r}, expected the number of channels", count_line)
            got = []
            for _ in range(int(count_tok)):
                c, cl = tk.next("a channel name")
                if c.lower() not in CHANNEL_NAMES:
                    raise tk.error(
                        f"unknown channel {c!r} of joint {name!r}, expected one of "
                        f"{', '.join(CHANNEL_NAMES.values())}", cl)
                got.append(CHANNEL_NAMES[c.lower()])
            chans = tuple(got)
        names.append(name)
        parents.append(parent)
        offsets.append(off)
        channels.append(chans)
        ends.append(kind == "End")
        if kind == "End":
            tk.expect("}")
        else:
            stack.append(len(names) - 1)
        # Children of the open joint, or closing braces.
        while True:
            tok, line = tk.next("JOINT, End Site or '}'")
            up = tok.upper()
            if up == "}":
                stack.pop()
                if not stack:
                    return names, parents, offsets, channels, ends
                continue
            if up == "JOINT":
                kind, parent = "JOINT", stack[-1]
                break
            if up == "END":
                site, sl = tk.next("Site")
                if site.upper() != "SITE":
                    raise tk.error(f"found 'End {site}', expected 'End Site'", sl)
                kind, parent = "End", stack[-1]
                break
            raise tk.error(f"found {tok!r}, expected JOINT, End Site or '}}'", line)


def _parse_motion(lines: list[str], start: int, n_channels: int, path: str) -> tuple[float, np.ndarray]:
    name = Path(path).name
    i = start + 1
    header: dict[str, str] = {}
    for key in ("frames:", "frame time:"):
        while i < len(lines) and not lines[i].strip():
            i += 1
        if i >= len(lines) or not lines[i].strip().lower().startswith(key):
            raise InputError(f"{name}:{i + 1}: expected '{key.capitalize()} ...' after MOTION")
        header[key] = lines[i].split(":", 1)[1].strip()
        i += 1
    try:
        n_frames = int(header["frames:"])
        frame_time = float(header["frame time:"])
    except ValueError:
        raise InputError(f"{name}:{start + 2}: bad Frames / Frame Time values {header}, expected an integer and seconds") from None
    if n_frames < 0 or not frame_time > 0:
        raise InputError(f"{name}:{start + 2}: Frames {n_frames}, Frame Time {frame_time}: expected >= 0 and > 0")
    body = lines[i:]
    while body and not body[-1].strip():
        body.pop()
    if len(body) != n_frames:
        raise InputError(f"{name}:{i + 1}: header says Frames: {n_frames} but {len(body)} motion lines follow")
    counts = np.fromiter((len(b.split()) for b in body), dtype=int, count=len(body))
    bad = np.flatnonzero(counts != n_channels)
    if bad.size:
        k = int(bad[0])
        raise InputError(f"{name}:{i + k + 1}: motion line has {counts[k]} values, expected {n_channels} (one per channel)")
    try:
        values = np.array(" ".join(body).split(), dtype=float)
    except ValueError:
        for k, b in enumerate(body):
            try:
                np.array(b.split(), dtype=float)
            except ValueError:
                raise InputError(f"{name}:{i + k + 1}: motion line holds a value that is not a number") from None
        raise
    return frame_time, values.reshape(n_frames, n_channels)


def position_channels_replace_offset(parents: tuple[int, ...] | list[int], offsets: np.ndarray,
                                     channels: tuple[tuple[str, ...], ...] | list[tuple[str, ...]],
                                     motion: np.ndarray) -> bool:
    """True when the position channels hold whole positions, not displacements added to the OFFSET.

    - Most non-root joints with three position channels hold their OFFSET in frame 0: such a
      file stores each joint's whole offset in its channels (Blender and bvhio read every file
      that way); a joint that really moves (the Bandai ``Hips`` under ``joint_Root``) is
      outvoted by the bones that do not. Tolerance: 1e-4 of the longest OFFSET.
    - Without position channels below the root: the root's OFFSET is not zero and its channels
      start within a quarter of its length from it (Mixamo exported by Blender: OFFSET the rest
      hip height, the channels the hips' position). Added, the motion would start at twice the
      rest position.
    """
    if motion.shape[0] == 0:
        return False
    size = float(np.abs(offsets).max()) if offsets.size else 0.0
    votes, root, start = [], None, 0
    for j, ch in enumerate(channels):
        cols = {name[0]: start + k for k, name in enumerate(ch) if name.endswith("position")}
        start += len(ch)
        if len(cols) != 3:
            continue
        values = motion[0, [cols["X"], cols["Y"], cols["Z"]]]
        if parents[j] >= 0:
            votes.append(bool(np.abs(values - offsets[j]).max() <= 1e-4 * size))
        else:
            root = (np.linalg.norm(offsets[j]), np.linalg.norm(values - offsets[j]))
    if votes:
        return 2 * sum(votes) > len(votes) and size > 0
    return root is not None and root[0] > 0 and root[1] <= 0.25 * root[0]


def parse_bvh(text: str, path: str = "<string>") -> BVH:
    """Parse BVH text; raises InputError naming the file and line of any fault."""
    lines = text.splitlines()
    tk = _Tokens(lines, path)
    names, parents, offsets, channels, ends = _parse_hierarchy(tk)
    if tk.pos != len(tk.items):
        tok, line = tk.items[tk.pos]
        raise tk.error(f"found {tok!r} after the hierarchy, expected MOTION", line)
    if tk.motion_line < 0:
        raise InputError(f"{Path(path).name}:{len(lines)}: no MOTION section, expected 'MOTION' after the hierarchy")
    n_channels = sum(len(c) for c in channels)
    frame_time, motion = _parse_motion(lines, tk.motion_line, n_channels, path)
    offsets_arr = np.array(offsets, dtype=float)
    replace = position_channels_replace_offset(parents, offsets_arr, channels, motion)
    return BVH(str(path), tuple(names), tuple(parents), offsets_arr,
               tuple(channels), frame_time, motion, tuple(ends), replace)


def read_bvh(path: str | Path) -> BVH:
    """Read a BVH file (see :class:`BVH`); InputError for a malformed file."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8", errors="replace")
    except OSError as e:
        raise InputError(f"cannot read BVH file {p}: {e.strerror}") from None
    return parse_bvh(text, str(p))


def looks_like_added_tpose(bvh: BVH) -> bool:
    """True when frame 0 looks like a rest pose added by a converter.

    Two kinds, both from the cgspeed conversions of CMU clips (the original AMC has one frame
    fewer):

    - MotionBuilder-friendly (01_01 here, every clip of that release): frame 0's root
      position equals frame 1's and its rotations are all whole degrees (mostly 0, a few
      +-5 or +-17).
    - Daz-friendly (10_04, 13_11, ...): frame 0's root rotation is exactly zero (frame 1's
      is not), the figure's rest pose, with every rotation within 15 degrees (measured at
      most 10.3); the root stands elsewhere than in frame 1.
    """
    if bvh.n_frames < 2:
        return False
    is_rot = [np.asarray([n.endswith("rotation") for n in ch], dtype=bool) for ch in bvh.channels]
    cols = bvh.channel_columns()
    rot_cols = np.concatenate([c[r] for c, r in zip(cols, is_rot) if r.size])
    pos_cols = np.setdiff1d(np.arange(bvh.motion.shape[1]), rot_cols)
    r0 = bvh.motion[0, rot_cols]
    same_place = np.allclose(bvh.motion[0, pos_cols], bvh.motion[1, pos_cols], atol=1e-3)
    if same_place and np.all(r0 == np.round(r0)) and np.count_nonzero(r0) <= 0.2 * r0.size:
        return True
    root_rot = cols[0][is_rot[0]] if is_rot[0].size else np.array([], dtype=int)
    return bool(root_rot.size and np.all(bvh.motion[0, root_rot] == 0) and np.any(bvh.motion[1, root_rot] != 0)
                and np.abs(r0).max() <= 15.0)
