"""Acclaim ASF (skeleton) and AMC (motion) reader with vectorised forward kinematics.

The Acclaim model, as used by the CMU database: every bone has a rest
direction (unit vector, world frame), a length, and a local frame ``C`` given
by ``axis a b c XYZ`` (Euler angles about fixed axes in the listed order, so
``XYZ`` means ``C = Rz(c) @ Ry(b) @ Rx(a)``). An AMC line gives the bone's
rotation ``M`` in that local frame, its ``dof`` in order, again about fixed
axes (``dof rx ry rz`` is ``Rz @ Ry @ Rx``). Written in world-aligned frames,
the bone turns by ``C @ M @ C^-1`` relative to its parent, and

    ``end_b = start_b + Q_world_b @ (direction_b * length_b)``,
    ``Q_world_b = Q_world_parent @ C_b @ M_b @ C_b^-1``.

The root is the same with ``orientation`` (in ``axis`` order) as ``C``, its
``order`` channels as ``M`` and translation, and ``position`` as rest offset.
This reading reproduces the CMU BVH conversion of the same clip to 1e-4 of a
length unit (see the tests).

Joint positions are named after the bone that *starts* there (``lfemur`` is
the hip, ``ltibia`` the knee), plus ``root`` and ``<bone>_end`` for the end of
each bone without children (``head_end`` is the top of the head).
Lengths stay in ASF units; ``:units length L`` declares that one ASF unit is
``1/L`` inch (CMU: ``L = 0.45``, 1 unit = 0.0254 / 0.45 m).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from artraj.core.kinematics import euler_to_matrix, extrinsic_to_intrinsic, forward_kinematics

from ..errors import InputError

_ROT_DOF = ("rx", "ry", "rz")
_ROOT_DOF = ("tx", "ty", "tz", "rx", "ry", "rz")


@dataclass(frozen=True)
class ASFBone:
    """One ASF bone.

    Attributes:
        name: bone name.
        direction: (3,) unit vector, world frame at rest.
        length: ASF length units.
        axis_deg: (3,) Euler angles of the local frame C, degrees.
        axis_order: fixed-axis order of ``axis_deg``, e.g. "XYZ".
        dof: rotation channels in AMC order, e.g. ("rx", "ry", "rz").
    """

    name: str
    direction: np.ndarray
    length: float
    axis_deg: np.ndarray
    axis_order: str
    dof: tuple[str, ...]


@dataclass(frozen=True)
class ASF:
    """A parsed ASF skeleton.

    Attributes:
        path: file read.
        bones: bones, parents before children.
        parents: per bone, the index of its parent bone, -1 for the root.
        root_order: root AMC channels, e.g. ("tx", "ty", "tz", "rx", "ry", "rz").
        root_axis_order: fixed-axis order of ``root_orientation_deg``.
        root_position: (3,) rest position of the root, ASF units.
        root_orientation_deg: (3,) rest orientation of the root, degrees.
        length_unit_inv_inch: the ``:units length`` value L (1 unit = 1/L inch), or None.
        angles_in_degrees: the ``:units angle`` (True for deg).
    """

    path: str
    bones: tuple[ASFBone, ...]
    parents: tuple[int, ...]
    root_order: tuple[str, ...]
    root_axis_order: str
    root_position: np.ndarray
    root_orientation_deg: np.ndarray
    length_unit_inv_inch: float | None
    angles_in_degrees: bool

    def bone_index(self, name: str) -> int:
        for i, b in enumerate(self.bones):
            if b.name == name:
                return i
        raise KeyError(f"no bone {name!r} in {self.path}")

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Names of the FK joints: root, each bone's start, each leaf bone's end."""
        leaves = [b.name + "_end" for i, b in enumerate(self.bones) if i not in self.parents]
        return ("root",) + tuple(b.name for b in self.bones) + tuple(leaves)

    def joint_parents(self) -> np.ndarray:
        """(N,) parent indices of :attr:`joint_names` (node of the parent bone's start)."""
        nb = len(self.bones)
        par = [-1] + [0 if p < 0 else p + 1 for p in self.parents]
        par += [i + 1 for i in range(nb) if i not in self.parents]
        return np.array(par)

    def joint_offsets(self) -> np.ndarray:
        """(N, 3) offset of each FK joint from its parent joint, world-aligned, ASF units."""
        vec = np.array([b.direction * b.length for b in self.bones]).reshape(-1, 3)
        off = [self.root_position] + [np.zeros(3) if p < 0 else vec[p] for p in self.parents]
        off += [vec[i] for i in range(len(self.bones)) if i not in self.parents]
        return np.array(off, dtype=float)


@dataclass(frozen=True)
class AMC:
    """AMC motion of an ASF skeleton.

    Attributes:
        path: file read.
        asf: the skeleton.
        frame_numbers: (F,) frame numbers as written (1-based in CMU files).
        root: (F, len(asf.root_order)) root channel values; ASF units, AMC angle unit.
        bones: per ASF bone, (F, len(dof)) channel values (angle unit of the file).
        angles_in_degrees: from the ``:DEGREES`` / ``:RADIANS`` header.
    """

    path: str
    asf: ASF
    frame_numbers: np.ndarray
    root: np.ndarray
    bones: tuple[np.ndarray, ...]
    angles_in_degrees: bool

    @property
    def n_frames(self) -> int:
        return int(self.frame_numbers.shape[0])

    def positions(self) -> np.ndarray:
        """(F, N, 3) world positions of :attr:`ASF.joint_names`, ASF length units."""
        asf, f = self.asf, self.n_frames
        k = 1.0 if self.angles_in_degrees else 180.0 / np.pi
        ka = 1.0 if asf.angles_in_degrees else 180.0 / np.pi
        names = asf.joint_names
        rot = np.broadcast_to(np.eye(3), (f, len(names), 3, 3)).copy()
        rdof = [d for d in asf.root_order if d in _ROT_DOF]
        if rdof:
            cols = [asf.root_order.index(d) for d in rdof]
            M = _fixed_axes(self.root[:, cols] * k, rdof)
            C = _fixed_axes(asf.root_orientation_deg * ka, asf.root_axis_order)
            rot[:, 0] = C @ M @ C.T
        t = np.zeros((f, 3))
        for i, d in enumerate(("tx", "ty", "tz")):
            if d in asf.root_order:
                t[:, i] = self.root[:, asf.root_order.index(d)]
        for i, (bone, vals) in enumerate(zip(asf.bones, self.bones)):
            if bone.dof:
                M = _fixed_axes(vals * k, bone.dof)
                C = _fixed_axes(bone.axis_deg * ka, bone.axis_order)
                rot[:, i + 1] = C @ M @ C.T
        pos, _ = forward_kinematics(asf.joint_parents(), asf.joint_offsets(), rot, t)
        return pos


def _fixed_axes(angles_deg: np.ndarray, axes: tuple[str, ...] | str) -> np.ndarray:
    """Rotation about fixed axes applied in the listed order (extrinsic), degrees."""
    order = "".join(a[-1] for a in axes).upper()
    return euler_to_matrix(np.asarray(angles_deg, dtype=float)[..., ::-1], extrinsic_to_intrinsic(order))


def _floats(words: list[str], n: int, what: str, where: str) -> np.ndarray:
    try:
        vals = [float(w) for w in words]
    except ValueError:
        raise InputError(f"{where}: {what} {' '.join(words)!r}, expected {n} numbers") from None
    if len(vals) != n:
        raise InputError(f"{where}: {what} has {len(vals)} values, expected {n}")
    return np.array(vals)


def _sections(lines: list[str]) -> dict[str, list[tuple[int, list[str]]]]:
    """':keyword' sections of an ASF, each a list of (line number, words)."""
    out: dict[str, list[tuple[int, list[str]]]] = {}
    current = ""
    for i, raw in enumerate(lines, start=1):
        words = raw.split("#", 1)[0].split()
        if not words:
            continue
        if words[0].startswith(":"):
            current = words[0][1:].lower()
            out.setdefault(current, [])
            if len(words) > 1:
                out[current].append((i, words[1:]))
        else:
            out.setdefault(current, []).append((i, words))
    return out


def _parse_bone(block: list[tuple[int, list[str]]], name_: str) -> ASFBone:
    fields: dict[str, tuple[int, list[str]]] = {}
    for line, words in block:
        if words[0].startswith("("):  # continuation of limits
            continue
        fields[words[0].lower()] = (line, words[1:])
    where0 = f"{name_}:{block[0][0]}"
    for key in ("name", "direction", "length"):
        if key not in fields:
            raise InputError(f"{where0}: bone block without '{key}', expected name, direction, length")
    name = fields["name"][1][0]
    line, w = fields["direction"]
    direction = _floats(w, 3, "direction", f"{name_}:{line}")
    line, w = fields["length"]
    length = float(_floats(w, 1, "length", f"{name_}:{line}")[0])
    axis, order = np.zeros(3), "XYZ"
    if "axis" in fields:
        line, w = fields["axis"]
        axis = _floats(w[:3], 3, "axis", f"{name_}:{line}")
        order = (w[3] if len(w) > 3 else "XYZ").upper()
    dof: tuple[str, ...] = ()
    if "dof" in fields:
        line, w = fields["dof"]
        dof = tuple(d.lower() for d in w)
        bad = [d for d in dof if d not in _ROT_DOF]
        if bad:
            raise InputError(f"{name_}:{line}: bone {name!r} dof {bad} not supported, expected rx, ry, rz")
    norm = float(np.linalg.norm(direction))
    if not norm > 0:
        raise InputError(f"{name_}:{fields['direction'][0]}: bone {name!r} has a zero direction")
    return ASFBone(name, direction / norm, length, axis, order, dof)


def _read_lines(p: Path, kind: str) -> list[str]:
    """The lines of a text file; InputError naming the file (an ASF or AMC: ``kind``) if unreadable."""
    try:
        return p.read_text(encoding="utf-8", errors="replace").splitlines()
    except OSError as e:
        raise InputError(f"cannot read {kind} file {p}: {e.strerror}") from None


def read_asf(path: str | Path) -> ASF:
    """Read an ASF skeleton; InputError with file and line for a malformed one."""
    p = Path(path)
    lines = _read_lines(p, "ASF")
    nm = p.name
    sec = _sections(lines)
    for key in ("root", "bonedata", "hierarchy"):
        if key not in sec:
            raise InputError(f"{nm}:{len(lines)}: no ':{key}' section, expected one in an ASF file")
    length_unit, degrees = None, True
    for line, words in sec.get("units", []):
        if len(words) >= 2 and words[0].lower() == "length":
            length_unit = float(_floats(words[1:2], 1, "units length", f"{nm}:{line}")[0])
        elif len(words) >= 2 and words[0].lower() == "angle":
            degrees = words[1].lower().startswith("deg")
    root = {w[0].lower(): (line, w[1:]) for line, w in sec["root"] if w}
    order = tuple(d.lower() for d in root.get("order", (0, list(_ROOT_DOF)))[1])
    bad = [d for d in order if d not in _ROOT_DOF]
    if bad:
        raise InputError(f"{nm}:{root['order'][0]}: root order {bad} unknown, expected TX TY TZ RX RY RZ")
    axis_order = root.get("axis", (0, ["XYZ"]))[1][0].upper()
    position = _floats(root.get("position", (0, ["0", "0", "0"]))[1], 3, "root position", f"{nm}:{root.get('position', (0,))[0]}")
    orient = _floats(root.get("orientation", (0, ["0", "0", "0"]))[1], 3, "root orientation", f"{nm}:{root.get('orientation', (0,))[0]}")

    bones: dict[str, ASFBone] = {}
    block: list[tuple[int, list[str]]] | None = None
    for line, words in sec["bonedata"]:
        key = words[0].lower()
        if key == "begin":
            block = []
        elif key == "end":
            if not block:
                raise InputError(f"{nm}:{line}: 'end' without a bone block, expected 'begin' first")
            bone = _parse_bone(block, nm)
            bones[bone.name] = bone
            block = None
        elif block is not None:
            block.append((line, words))
    children: dict[str, list[str]] = {}
    for line, words in sec["hierarchy"]:
        if words[0].lower() in ("begin", "end"):
            continue
        for w in words:
            if w != "root" and w not in bones:
                raise InputError(f"{nm}:{line}: hierarchy names bone {w!r}, which :bonedata does not define")
        children.setdefault(words[0], []).extend(words[1:])
    ordered: list[str] = []
    parents: list[int] = []
    queue = [("root", -1)]
    while queue:
        name, parent = queue.pop(0)
        if name != "root":
            if name in ordered:
                raise InputError(f"{nm}: bone {name!r} has two parents in :hierarchy, expected a tree")
            ordered.append(name)
            parents.append(parent)
        here = -1 if name == "root" else len(ordered) - 1
        queue.extend((c, here) for c in children.get(name, []))
    missing = sorted(set(bones) - set(ordered))
    if missing:
        raise InputError(f"{nm}: bones {missing} are not reachable from root in :hierarchy")
    return ASF(str(p), tuple(bones[n] for n in ordered), tuple(parents), order, axis_order,
               position, orient, length_unit, degrees)


def read_amc(path: str | Path, asf: ASF | str | Path) -> AMC:
    """Read AMC motion for a skeleton (an ASF or its path).

    Raises InputError (file and line) for an unknown bone, a wrong number of
    values, a bone missing from a frame, or non-consecutive frame numbers.
    """
    skel = asf if isinstance(asf, ASF) else read_asf(asf)
    p = Path(path)
    lines = _read_lines(p, "AMC")
    nm = p.name
    width = {"root": len(skel.root_order)} | {b.name: len(b.dof) for b in skel.bones}
    slot = {"root": 0} | {b.name: i + 1 for i, b in enumerate(skel.bones)}
    degrees = True
    frames: list[int] = []
    rows: list[list[list[float] | None]] = []
    current: list[list[float] | None] = []
    for i, raw in enumerate(lines, start=1):
        words = raw.split()
        if not words or words[0].startswith("#"):
            continue
        if words[0].startswith(":"):
            if words[0].upper() == ":RADIANS":
                degrees = False
            continue
        if len(words) == 1 and words[0].isdigit():
            n = int(words[0])
            if frames and n != frames[-1] + 1:
                raise InputError(f"{nm}:{i}: frame {n} follows frame {frames[-1]}, expected {frames[-1] + 1}")
            frames.append(n)
            current = [None] * len(slot)
            rows.append(current)
            continue
        name = words[0]
        if not frames:
            raise InputError(f"{nm}:{i}: {name!r} before the first frame number, expected a frame number")
        if name not in slot:
            raise InputError(f"{nm}:{i}: unknown bone {name!r}, expected a bone of {Path(skel.path).name}")
        if len(words) - 1 != width[name]:
            raise InputError(f"{nm}:{i}: bone {name!r} has {len(words) - 1} values, expected {width[name]} (its dof)")
        try:
            current[slot[name]] = [float(w) for w in words[1:]]
        except ValueError:
            raise InputError(f"{nm}:{i}: bone {name!r} has a value that is not a number") from None
    if not frames:
        raise InputError(f"{nm}: no frames, expected frame numbers followed by bone lines")
    names = ["root"] + [b.name for b in skel.bones]
    for k, row in enumerate(rows):
        gaps = [names[s] for s, v in enumerate(row) if v is None and width[names[s]] > 0]
        if gaps:
            raise InputError(f"{nm}: frame {frames[k]} has no line for {gaps}, expected every bone with dof")
    cols = [np.array([row[s] or [] for row in rows], dtype=float).reshape(len(rows), width[n])
            for s, n in enumerate(names)]
    return AMC(str(p), skel, np.array(frames), cols[0], tuple(cols[1:]), degrees)
