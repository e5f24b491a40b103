"""Readers and writers for the files of a run folder (``docs/formats.md``).

Each ``read_*`` returns one of the project's types and each ``write_*`` takes
one; both check the whole document the same way and raise
:class:`~artraj.pipeline.errors.InputError` naming the file, the field and the frame,
e.g. ``cameras.json: frames[12].T_cam_world: rotation part not orthonormal (...)``.
A writer checks before it writes, so it never leaves an invalid file, and
writes atomically (:mod:`artraj.pipeline.atomic`), so it never leaves half a file.

Missing values are ``null`` in files and NaN in arrays. Written numbers are
rounded: positions and lengths to 1e-6 m, pixels to 1e-3 px, scores to 1e-4,
transforms, intrinsics and directions to 12 significant digits (and 12
decimals, so round-off such as 1e-17 is written as 0).
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from artraj.core.camera import CameraTrack, Intrinsics, check_rigid
from artraj.core.rig import Rig
from artraj.core.skeleton import JOINTS, Skeleton
from artraj.core.tracks import Keypoints2D, Motion

from . import _json as J
from . import ranges as R
from .atomic import write_text_atomic
from .errors import InputError

KEYPOINTS2D_FORMAT = "artraj.keypoints2d/1"
INTRINSICS_FORMAT = "artraj.intrinsics/1"
CAMERAS_FORMAT = "artraj.cameras/1"
SKELETON_FORMAT = "artraj.skeleton/1"
MOTION_FORMAT = "artraj.motion/1"

#: kind of file -> the one ``format`` value this version reads and writes.
FORMAT_IDS: dict[str, str] = {
    "keypoints2d": KEYPOINTS2D_FORMAT,
    "intrinsics": INTRINSICS_FORMAT,
    "cameras": CAMERAS_FORMAT,
    "skeleton": SKELETON_FORMAT,
    "motion": MOTION_FORMAT,
}

UNITS: tuple[str, ...] = ("m", "unknown")

PathLike = str | os.PathLike[str]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class RunFolder:
    """The standard paths of a run folder; ``RunFolder("runs/demo").cameras`` etc.

    Every file has one writer (docs/formats.md). A reader that wants "the
    cameras", "the skeleton" or "the motion" asks for ``latest_cameras()``,
    ``latest_skeleton()`` or ``latest_motion()``: the output of the latest
    stage that wrote one, in the one order documented there.
    """

    root: Path
    frames_dir: Path = field(init=False)
    keypoints2d: Path = field(init=False)
    intrinsics: Path = field(init=False)
    cameras: Path = field(init=False)
    cameras_metric: Path = field(init=False)
    cameras_sfm: Path = field(init=False)
    skeleton: Path = field(init=False)
    skeleton_fitted: Path = field(init=False)
    root_json: Path = field(init=False)
    motion: Path = field(init=False)
    motion_limbs: Path = field(init=False)
    export_dir: Path = field(init=False)
    truth_dir: Path = field(init=False)
    truth_cameras: Path = field(init=False)
    truth_motion: Path = field(init=False)

    def __post_init__(self) -> None:
        root = Path(self.root)
        paths = {
            "root": root,
            "frames_dir": root / "frames",
            "keypoints2d": root / "keypoints2d.json",
            "intrinsics": root / "intrinsics.json",
            "cameras": root / "cameras.json",  # the camera stage's, or the user's
            "cameras_metric": root / "cameras_metric.json",  # the root stage's, in metres
            "cameras_sfm": root / "cameras_sfm.json",  # old layout only: the old root stage's backup
            "skeleton": root / "skeleton.json",  # the user's
            "skeleton_fitted": root / "skeleton_fitted.json",  # the root stage's
            "root_json": root / "root.json",
            "motion": root / "motion.json",  # the smoothing stage's
            "motion_limbs": root / "motion_limbs.json",  # the limb stage's
            "export_dir": root / "export",
            "truth_dir": root / "truth",
            "truth_cameras": root / "truth" / "cameras.json",
            "truth_motion": root / "truth" / "motion.json",
        }
        for name, path in paths.items():
            object.__setattr__(self, name, path)

    # --- which file a reader takes (docs/formats.md, "Reading order") ---

    def latest_cameras(self) -> Path:
        """The cameras to reconstruct with: ``cameras_metric.json`` (root), else ``cameras.json``.

        In a run folder of the old layout there is no cameras_metric.json and
        cameras.json is already the old root stage's rewrite in metres.
        """
        return _latest(self.cameras_metric, "root", self.cameras)

    def latest_skeleton(self) -> Path:
        """The bone lengths: ``skeleton_fitted.json`` (root), else ``skeleton.json``."""
        return _latest(self.skeleton_fitted, "root", self.skeleton)

    def latest_motion(self) -> Path:
        """The final motion: ``motion.json`` (smooth), else ``motion_limbs.json`` (limbs)."""
        return _latest(self.motion, "smooth", self.motion_limbs)

    def limb_result(self) -> Path:
        """The limb stage's result: ``motion_limbs.json``; in an old-layout folder without one, ``motion.json``
        (which the old limb stage wrote; the caller checks it is not smoothed)."""
        return self.motion if self.motion.exists() and not self.motion_limbs.exists() else self.motion_limbs

    def given_cameras(self) -> Path:
        """The cameras the root stage starts from: ``cameras.json``; in an old-layout folder whose
        cameras.json the old root stage rewrote in metres, its backup ``cameras_sfm.json``."""
        if self.cameras_sfm.exists() and self.cameras.exists():
            written = self.old_root_record().get("cameras_written_sha256")
            if written is not None and written == sha256_of(self.cameras):
                return self.cameras_sfm
        return self.cameras

    def old_root_record(self) -> dict[str, Any]:
        """The old root stage's bookkeeping in root.json's diagnostics (``cameras_written_sha256``,
        ``skeleton_written_sha256``, ``skeleton_given_m``), {} when there is none or root.json is unreadable:
        it only serves to recognise the files that stage rewrote in an old-layout folder."""
        try:
            diag = json.loads(self.root_json.read_text()).get("diagnostics")
        except (OSError, ValueError, AttributeError):
            return {}
        if not isinstance(diag, dict):
            return {}
        keys = ("cameras_written_sha256", "skeleton_written_sha256", "skeleton_given_m")
        return {k: diag[k] for k in keys if k in diag}


def sha256_of(path: PathLike) -> str:
    """The hex SHA-256 of a file's bytes, read in chunks (a video may be large)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


#: a file more than this much older than the one it was made from is reported as out of date
STALE_S = 1.0


def _latest(made: Path, stage: str, source: Path) -> Path:
    """``made`` (``stage``'s output from ``source``) when it exists, else ``source``; warns when ``made`` is
    older than ``source`` (``source`` changed since ``stage`` ran: its output is out of date)."""
    if not made.exists():
        return source
    try:
        if source.stat().st_mtime > made.stat().st_mtime + STALE_S:
            log.warning("%s is older than %s, which it was made from: re-run `artraj %s %s` to bring it up to "
                        "date (reading %s)", made.name, source.name, stage, made.parent, made.name)
    except OSError:
        pass
    return made


def check_same_frames(name_a: str, n_a: int, name_b: str, n_b: int) -> None:
    """Raise InputError if two files of one run list different numbers of frames."""
    if n_a != n_b:
        raise InputError(
            f"{name_a} has {n_a} frames but {name_b} has {n_b}: "
            "expected both to list every frame 0..N-1 of the same video"
        )


def _write(
    where: J.Where, doc: dict[str, Any], parse: Callable[[J.Where, Any], object], listed: tuple[str, ...] = ("frames",)
) -> Path:
    parse(where, doc)  # the reader's checks, so a written file always reads back
    return write_text_atomic(where.file, J.dumps_document(doc, listed))


# --- keypoints2d.json -----------------------------------------------------


def _parse_keypoints2d(where: J.Where, doc: Any) -> Keypoints2D:
    J.check_format(where, doc, KEYPOINTS2D_FORMAT)
    size = J.member(where, doc, "image_size", "image_size", "[width, height] in pixels")
    size = J.json_list(where, size, "image_size", 2, "[width, height] in pixels")
    width = _image_side(where, size[0], "image_size[0]")
    height = _image_side(where, size[1], "image_size[1]")
    fps = _fps(where, J.member(where, doc, "fps", "fps", "frames per second"), "fps")
    joints = J.joint_names(where, J.member(where, doc, "joints", "joints", "a list of joint names"), "joints", JOINTS)
    frames = J.frame_list(where, doc)
    points = np.full((len(frames), len(joints), 3), np.nan)
    # a keypoint may be a detector's guess outside the image, but not further than the margin
    margin = R.KEYPOINT_MARGIN * max(width, height)
    box = ((-margin, width + margin), (-margin, height + margin))
    depth = None
    for f, frame in enumerate(frames):
        name = f"frames[{f}].points"
        entries = J.json_list(where, J.member(where, frame, "points", name, "one entry per joint"), name,
                              len(joints), "one [x_px, y_px, score] or null per joint in `joints`")
        for j, entry in enumerate(entries):
            if entry is not None:
                points[f, j] = _keypoint(where, entry, f"{name}[{j}]", joints[j], box)
        if isinstance(frame, dict) and "depth" in frame:
            if depth is None:
                depth = np.full((len(frames), len(joints)), np.nan)
            depth[f] = _depths(where, frame["depth"], f"frames[{f}].depth", joints, margin + max(width, height))
    return Keypoints2D(points[..., :2], points[..., 2], (width, height), fps, joints, depth)


def _depths(where: J.Where, value: Any, field_: str, joints: tuple[str, ...], bound: float) -> np.ndarray:
    """One frame's optional detector depths: a number (px) or null per joint, within ``bound`` px."""
    entries = J.json_list(where, value, field_, len(joints), "one depth in pixels or null per joint in `joints`")
    out = np.full(len(joints), np.nan)
    for j, entry in enumerate(entries):
        if entry is None:
            continue
        out[j] = J.number(where, entry, J.named(f"{field_}[{j}]", joints[j]))
        if not abs(out[j]) <= bound:
            raise where.error(J.named(f"{field_}[{j}]", joints[j]),
                              f"{entry:g} px, expected a depth within {bound:g} px of the hips' (the image's "
                              f"size and margin)")
    return out


def _keypoint(where: J.Where, entry: Any, field_: str, joint: str, box: tuple) -> np.ndarray:
    xys = J.vector(where, entry, field_, 3, "numbers [x_px, y_px, score], or null", joint)
    if not 0.0 <= xys[2] <= 1.0:
        raise where.error(J.named(f"{field_}[2]", joint), f"score {xys[2]:g}, expected a score in [0, 1]")
    for axis, (lo, hi) in enumerate(box):
        if not lo <= xys[axis] <= hi:
            raise where.error(J.named(f"{field_}[{axis}]", joint),
                              f"{'xy'[axis]} = {xys[axis]:g} px, expected {lo:g} to {hi:g} px (the image, "
                              f"{R.KEYPOINT_MARGIN:g} x its longer side beyond each edge)")
    return xys


def _image_side(where: J.Where, value: Any, field_: str) -> int:
    return int(R.in_range(where, J.positive_int(where, value, field_), field_, *R.IMAGE_SIDE_PX, " px"))


def _fps(where: J.Where, value: Any, field_: str) -> float:
    return R.in_range(where, J.positive_number(where, value, field_), field_, *R.FPS, " fps")


def read_keypoints2d(path: PathLike) -> Keypoints2D:
    """Read ``keypoints2d.json``: (F, J, 2) pixels and (F, J) scores, NaN where not seen."""
    return _parse_keypoints2d(*J.load_document(path))


def write_keypoints2d(path: PathLike, kp: Keypoints2D, detector: dict[str, Any] | None = None) -> Path:
    """Write ``keypoints2d.json``; a joint with a NaN coordinate is written as null.

    ``detector``, when given, is written as the file's ``detector`` object
    (what ``artraj detect`` ran and found; readers ignore it).
    """
    where = J.Where(os.fspath(path))
    px = J.rounded(kp.points_px, decimals=3)
    scores = J.rounded(kp.scores, decimals=4)
    depth = None if kp.depth_px is None else J.rounded(kp.depth_px, decimals=2)
    # NaN anywhere means "not seen"; an infinity is kept for the checks to report.
    seen = ~np.isnan(kp.points_px).any(axis=-1)
    frames = []
    for f in range(kp.n_frames):
        entries = []
        for j in range(len(kp.joints)):
            if seen[f, j] and scores[f][j] is None:
                raise where.error(f"frames[{f}].points[{j}] ({kp.joints[j]})",
                                  "score is NaN for a seen joint, expected a score in [0, 1]")
            entries.append([*px[f][j], scores[f][j]] if seen[f, j] else None)
        frames.append({"index": f, "points": entries})
        if depth is not None:
            frames[-1]["depth"] = [d if s else None for d, s in zip(depth[f], seen[f])]
    doc = {"format": KEYPOINTS2D_FORMAT, "image_size": list(kp.image_size), "fps": float(kp.fps),
           "joints": list(kp.joints)}
    if detector is not None:
        doc["detector"] = J.plain(where, detector, "detector")
    doc["frames"] = frames
    return _write(where, doc, _parse_keypoints2d)


# --- intrinsics.json and the intrinsics of cameras.json --------------------


def _intrinsics(where: J.Where, value: Any, field_: str) -> Intrinsics:
    obj = J.json_object(where, value, field_)
    width = _image_side(where, J.member(where, obj, "width", f"{field_}.width", "pixels"), f"{field_}.width")
    height = _image_side(where, J.member(where, obj, "height", f"{field_}.height", "pixels"), f"{field_}.height")
    K = _K(where, J.member(where, obj, "K", f"{field_}.K", "a 3x3 matrix"), f"{field_}.K", (width, height))
    dist = obj.get("dist", [0, 0, 0, 0, 0])
    dist = J.vector(where, dist, f"{field_}.dist", 5, "numbers (k1, k2, p1, p2, k3)")
    for i, d in enumerate(dist):
        R.in_range(where, d, f"{field_}.dist[{i}]", -R.DISTORTION_ABS, R.DISTORTION_ABS)
    return Intrinsics(width, height, K, dist)


def _K(where: J.Where, value: Any, field_: str, size: tuple[int, int]) -> np.ndarray:
    """A 3x3 camera matrix whose focal lengths and principal point are plausible for an image of ``size``."""
    K = J.matrix(where, value, field_, 3, 3)
    if not np.allclose(K[2], [0, 0, 1], atol=1e-9):
        raise where.error(field_, f"last row {K[2].tolist()}, expected [0, 0, 1]")
    if not (K[0, 0] > 0 and K[1, 1] > 0):
        raise where.error(field_, f"focal lengths fx={K[0, 0]:g}, fy={K[1, 1]:g}, expected positive pixels")
    if K[1, 0] != 0 or not abs(K[0, 1]) <= 0.1 * K[0, 0]:  # no camera has more skew than this
        raise where.error(field_, f"K[1][0] = {K[1, 0]:g}, skew K[0][1] = {K[0, 1]:g}, expected 0 and at most "
                          "a tenth of fx (an upper-triangular camera matrix)")
    side = max(size)
    lo, hi = (r * side for r in R.FOCAL_PER_SIDE)
    for name, f in (("fx", K[0, 0]), ("fy", K[1, 1])):
        if not lo <= f <= hi:
            raise where.error(field_, f"{name} = {f:g} px, expected {lo:g} to {hi:g} px for a {size[0]}x{size[1]} "
                              f"image ({R.FOCAL_PER_SIDE[0]:g} to {R.FOCAL_PER_SIDE[1]:g} x its longer side)")
    for name, c, n in (("cx", K[0, 2], size[0]), ("cy", K[1, 2], size[1])):
        lo, hi = (r * n for r in R.PRINCIPAL_PER_SIDE)
        if not lo <= c <= hi:
            raise where.error(field_, f"{name} = {c:g} px, expected {lo:g} to {hi:g} px for a {size[0]}x{size[1]} "
                              "image (the principal point near the image)")
    return K


def _intrinsics_doc(intr: Intrinsics) -> dict[str, Any]:
    return {"width": int(intr.width), "height": int(intr.height),
            "K": J.rounded(intr.K, sig=12, decimals=12), "dist": J.rounded(intr.dist, sig=12)}


def _parse_intrinsics(where: J.Where, doc: Any) -> Intrinsics:
    J.check_format(where, doc, INTRINSICS_FORMAT)
    return _intrinsics(where, J.member(where, doc, "intrinsics", "intrinsics", "an object"), "intrinsics")


def read_intrinsics(path: PathLike) -> Intrinsics:
    """Read ``intrinsics.json``: image size in pixels, K (3, 3) in pixels, OpenCV dist (5,)."""
    return _parse_intrinsics(*J.load_document(path))


def write_intrinsics(path: PathLike, intr: Intrinsics) -> Path:
    """Write ``intrinsics.json``."""
    doc = {"format": INTRINSICS_FORMAT, "intrinsics": _intrinsics_doc(intr)}
    return _write(J.Where(os.fspath(path)), doc, _parse_intrinsics)


# --- cameras.json ---------------------------------------------------------


def _parse_cameras(where: J.Where, doc: Any) -> CameraTrack:
    J.check_format(where, doc, CAMERAS_FORMAT)
    units = J.choice(where, J.member(where, doc, "units", "units", "'m' or 'unknown'"), "units", UNITS)
    intr = _intrinsics(where, J.member(where, doc, "intrinsics", "intrinsics", "an object"), "intrinsics")
    up = None
    if doc.get("up_world") is not None:
        up = J.vector(where, doc["up_world"], "up_world", 3)
        with np.errstate(over="ignore"):  # a norm of 1e300 entries is inf: refused all the same
            norm = np.linalg.norm(up)
        if abs(norm - 1.0) > 1e-3:
            raise where.error("up_world", f"norm {norm:.6g}, expected a unit vector")
        up = up / np.linalg.norm(up)
    frames = J.frame_list(where, doc)
    T = np.full((len(frames), 4, 4), np.nan)
    K = np.broadcast_to(intr.K, (len(frames), 3, 3)).copy()
    own_K = False
    for f, frame in enumerate(frames):
        name = f"frames[{f}].T_cam_world"
        value = J.member(where, frame, "T_cam_world", name, "a 4x4 rigid transform or null")
        if value is not None:
            T[f] = J.matrix(where, value, name, 4, 4)
            with np.errstate(over="ignore", invalid="ignore"):  # 1e300 entries: not rigid, said below
                why = check_rigid(T[f])
            if why is not None:
                raise where.error(name, f"{why} (not a rigid transform [[R, t], [0, 0, 0, 1]])")
            for i in range(3):
                R.in_range(where, T[f, i, 3], f"{name}[{i}][3]", -R.POSITION_ABS, R.POSITION_ABS,
                           f" {units}" if units == "m" else "")
        if frame.get("K") is not None:
            K[f] = _K(where, frame["K"], f"frames[{f}].K", (intr.width, intr.height))
            own_K = True
    return CameraTrack(intr, T, units, K if own_K else None, up)


def read_cameras(path: PathLike) -> CameraTrack:
    """Read ``cameras.json``: (F, 4, 4) ``T_cam_world``, NaN for an unplaced frame.

    ``K_per_frame`` is (F, 3, 3) if any frame carries its own ``K`` (the others
    get the shared K), else None.
    """
    return _parse_cameras(*J.load_document(path))


def write_cameras(path: PathLike, cams: CameraTrack, diagnostics: dict[str, Any] | None = None) -> Path:
    """Write ``cameras.json``; an all-NaN pose is written as null.

    A frame gets its own ``K`` only where ``K_per_frame`` differs from the
    shared K (and is not all NaN). ``diagnostics`` (free-form, documented by
    the stage that writes it) is written after the frames when given.
    """
    where = J.Where(os.fspath(path))
    frames = []
    for f in range(cams.n_frames):
        T = cams.T_cam_world[f]
        name = f"frames[{f}].T_cam_world"
        if np.isnan(T).all():
            frame: dict[str, Any] = {"index": f, "T_cam_world": None}
        elif np.isnan(T).any():
            raise where.error(name, "partly NaN, expected a full pose or all NaN for an unplaced frame")
        else:
            frame = {"index": f, "T_cam_world": J.rounded(T, sig=12, decimals=12)}
        if cams.K_per_frame is not None:
            K = np.asarray(cams.K_per_frame[f], dtype=float)
            if not (np.isnan(K).all() or np.array_equal(K, cams.intrinsics.K)):
                frame["K"] = J.rounded(K, sig=12, decimals=12)
        frames.append(frame)
    doc: dict[str, Any] = {
        "format": CAMERAS_FORMAT, "units": cams.units, "intrinsics": _intrinsics_doc(cams.intrinsics)}
    if cams.up_world is not None:
        doc["up_world"] = J.rounded(cams.up_world, sig=12, decimals=12)
    doc["frames"] = frames
    if diagnostics is not None:
        doc["diagnostics"] = J.plain(where, diagnostics, "diagnostics")
    return _write(where, doc, _parse_cameras)


# --- skeleton.json --------------------------------------------------------


def _parse_skeleton(where: J.Where, doc: Any) -> Skeleton:
    J.check_format(where, doc, SKELETON_FORMAT)
    entries = J.json_list(where, J.member(where, doc, "joints", "joints", "a list of joints"), "joints", what="joints")
    parent: dict[str, str | None] = {}
    length: dict[str, float] = {}
    for i, entry in enumerate(entries):
        obj = J.json_object(where, entry, f"joints[{i}]")
        name = J.joint_name(where, J.member(where, obj, "name", f"joints[{i}].name", "a joint name"),
                            f"joints[{i}].name", JOINTS)
        if name in parent:
            raise where.error(f"joints[{i}].name", f"joint {name!r} listed twice, expected each joint once")
        parent[name] = obj.get("parent")
        length[name] = _length(where, obj.get("length_m"), f"joints[{i}].length_m ({name})")
    for i, (name, p) in enumerate(parent.items()):
        if p is not None and (not isinstance(p, str) or p not in parent):
            raise where.error(f"joints[{i}].parent ({name})", f"{p!r} is not a joint of this file, expected one of "
                              f"{', '.join(parent)} or null for the root")
    roots = [j for j, p in parent.items() if p is None]
    if len(roots) != 1:
        raise where.error("joints", f"roots {roots} (parent null), expected exactly one")
    declared = J.member(where, doc, "root", "root", f"the root joint {roots[0]!r}")
    if declared != roots[0]:
        raise where.error("root", f"{declared!r}, expected {roots[0]!r}, the joint whose parent is null")
    if np.isfinite(length[roots[0]]):
        raise where.error(f"joints[{list(parent).index(roots[0])}].length_m ({roots[0]})",
                          f"{length[roots[0]]:g}, expected null or absent for the root (it has no parent)")
    order = _topological(where, parent)
    return Skeleton(order, tuple(parent[j] for j in order), np.array([length[j] for j in order]))


def _length(where: J.Where, value: Any, field_: str) -> float:
    if value is None:
        return float("nan")
    return R.in_range(where, J.positive_number(where, value, field_), field_, *R.BONE_LENGTH_M, " m")


def _topological(where: J.Where, parent: dict[str, str | None]) -> tuple[str, ...]:
    """Joints with parents before children; ties in artraj15 order, so the result is canonical."""
    order: list[str] = []
    placed: set[str] = set()
    remaining = sorted(parent, key=JOINTS.index)
    while remaining:
        ready = [j for j in remaining if parent[j] is None or parent[j] in placed]
        if not ready:
            raise where.error("joints", f"parents of {', '.join(remaining)} form a cycle, expected a tree")
        order.append(ready[0])
        placed.add(ready[0])
        remaining.remove(ready[0])
    return tuple(order)


def read_skeleton(path: PathLike) -> Skeleton:
    """Read ``skeleton.json`` (joints in any order) as a Skeleton with parents before children."""
    return _parse_skeleton(*J.load_document(path))


def write_skeleton(path: PathLike, skel: Skeleton) -> Path:
    """Write ``skeleton.json``; an unknown (NaN) length is written as null."""
    lengths = J.rounded(skel.lengths_m, decimals=6)
    joints = [{"name": j, "parent": p, "length_m": length}
              for j, p, length in zip(skel.joints, skel.parents, lengths)]
    doc = {"format": SKELETON_FORMAT, "root": skel.root, "joints": joints}
    return _write(J.Where(os.fspath(path)), doc, _parse_skeleton, listed=("joints",))


# --- root.json, motion.json, motion_limbs.json ----------------------------


def _parse_motion(where: J.Where, doc: Any) -> Motion:
    J.check_format(where, doc, MOTION_FORMAT)
    units = J.choice(where, J.member(where, doc, "units", "units", "'m' or 'unknown'"), "units", UNITS)
    fps = _fps(where, J.member(where, doc, "fps", "fps", "frames per second"), "fps")
    joints = J.joint_names(where, J.member(where, doc, "joints", "joints", "a list of joint names"), "joints", JOINTS)
    diagnostics = J.json_object(where, doc.get("diagnostics") or {}, "diagnostics")
    frames = J.frame_list(where, doc)
    X = np.full((len(frames), len(joints), 3), np.nan)
    sigma = np.full((len(frames), len(joints)), np.nan)
    for f, frame in enumerate(frames):
        name = f"frames[{f}].positions_world"
        entries = J.json_list(where, J.member(where, frame, "positions_world", name, "one entry per joint"), name,
                              len(joints), "one [x, y, z] or null per joint in `joints`")
        for j, entry in enumerate(entries):
            if entry is not None:
                X[f, j] = J.vector(where, entry, f"{name}[{j}]", 3, "numbers [x, y, z], or null", joints[j])
                for i in range(3):
                    R.in_range(where, X[f, j, i], J.named(f"{name}[{j}][{i}]", joints[j]), -R.POSITION_ABS,
                               R.POSITION_ABS, f" {units}" if units == "m" else "")
        if frame.get("sigma_m") is not None:
            sigma[f] = _sigmas(where, frame["sigma_m"], f"frames[{f}].sigma_m", joints)
    has_sigma = any(frame.get("sigma_m") is not None for frame in frames)
    return Motion(X, fps, joints, units, diagnostics, sigma if has_sigma else None)


def _sigmas(where: J.Where, value: Any, field_: str, joints: tuple[str, ...]) -> np.ndarray:
    entries = J.json_list(where, value, field_, len(joints), "one standard deviation in metres or null per joint")
    out = np.full(len(joints), np.nan)
    for j, s in enumerate(entries):
        if s is not None:
            out[j] = J.number(where, s, f"{field_}[{j}] ({joints[j]})")
            if not 0 <= out[j] <= R.SIGMA_M_MAX:
                raise where.error(f"{field_}[{j}] ({joints[j]})",
                                  f"{s!r}, expected a standard deviation >= 0 and at most {R.SIGMA_M_MAX:g} m")
    return out


def read_motion(path: PathLike) -> Motion:
    """Read ``motion.json`` / ``root.json``: (F, J, 3) world positions, NaN where unknown.

    ``sigma_m`` is (F, J) if any frame carries ``sigma_m`` (NaN elsewhere), else None.
    """
    return _parse_motion(*J.load_document(path))


def write_motion(path: PathLike, motion: Motion, rig: Rig | None = None) -> Path:
    """Write ``motion.json`` / ``root.json``; a joint with a NaN coordinate is written as null.

    With a ``rig`` (the smoothing stage's rigid skeleton, artraj15 joints), also ``skeleton`` (rest
    offsets and length sigmas) and each frame's ``rotations_world`` (FORMATS: docs/formats.md).
    """
    where = J.Where(os.fspath(path))
    X = J.rounded(motion.positions_world, decimals=6)
    known = ~np.isnan(motion.positions_world).any(axis=-1)
    sigma = None if motion.sigma_m is None else J.rounded(motion.sigma_m, decimals=6)
    if rig is not None and (rig.n_frames != motion.n_frames or rig.joints != motion.joints):
        raise ValueError(f"rig of {rig.n_frames} frames x {rig.joints} but motion of {motion.n_frames} x {motion.joints}")
    quats = None if rig is None else J.rounded(_quaternions_xyzw(rig.rotations_world), decimals=9)
    frames = []
    for f in range(motion.n_frames):
        frame: dict[str, Any] = {"index": f, "positions_world": [
            X[f][j] if known[f, j] else None for j in range(len(motion.joints))]}
        if sigma is not None:
            frame["sigma_m"] = sigma[f]
        if quats is not None:
            frame["rotations_world"] = quats[f]
        frames.append(frame)
    doc = {"format": MOTION_FORMAT, "units": motion.units, "fps": float(motion.fps), "joints": list(motion.joints),
           "frames": frames}
    if rig is not None:
        sig = [None if not np.isfinite(v) else round(float(v), 9) for v in rig.length_sigma_m]
        doc["skeleton"] = {"rest_frame": RIG_REST_FRAME, "offsets_m": J.rounded(rig.offsets_m, decimals=9),
                           "length_sigma_m": sig}
    doc["diagnostics"] = J.plain(where, motion.diagnostics, "diagnostics")
    return _write(where, doc, _parse_motion_and_rig)


#: What the rig's rest frames are (motion.json ``skeleton.rest_frame``).
RIG_REST_FRAME = "x left, y up, z forward of the subject"


def _quaternions_xyzw(R: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    F, n = R.shape[:2]
    return Rotation.from_matrix(R.reshape(-1, 3, 3)).as_quat().reshape(F, n, 4)


def _parse_rig(where: J.Where, doc: Any, motion: Motion) -> Rig | None:
    """The rig of a motion.json (``skeleton`` and every frame's ``rotations_world``), None if it has none."""
    from scipy.spatial.transform import Rotation

    skel = doc.get("skeleton")
    if skel is None:
        return None
    if motion.joints != JOINTS:
        raise where.error("skeleton", f"given for joints {list(motion.joints)}; expected the artraj15 joints")
    skel = J.json_object(where, skel, "skeleton")
    if skel.get("rest_frame") != RIG_REST_FRAME:
        raise where.error("skeleton.rest_frame", f"{skel.get('rest_frame')!r}, expected {RIG_REST_FRAME!r}")
    n = len(JOINTS)
    rows = J.json_list(where, J.member(where, skel, "offsets_m", "skeleton.offsets_m", "one [x, y, z] per joint"),
                       "skeleton.offsets_m", n, "one [x, y, z] per joint in `joints`")
    offsets = np.array([J.vector(where, r, f"skeleton.offsets_m[{j}]", 3, "numbers [x, y, z]", JOINTS[j])
                        for j, r in enumerate(rows)])
    lengths = np.linalg.norm(offsets, axis=1)
    for j in np.flatnonzero(~np.all(np.isfinite(offsets), axis=1)):
        raise where.error(f"skeleton.offsets_m[{j}] ({JOINTS[j]})", "null or non-finite, expected numbers [x, y, z]")
    if np.any(offsets[0] != 0):
        raise where.error("skeleton.offsets_m[0] (pelvis)", f"{offsets[0].tolist()}, expected [0, 0, 0] for the root")
    for j in range(1, n):
        if not 0.001 <= lengths[j] <= 2.0:
            raise where.error(f"skeleton.offsets_m[{j}] ({JOINTS[j]})",
                              f"a bone of {lengths[j]:.6g} m, expected 0.001 to 2 m")
    sigma = _sigmas(where, J.member(where, skel, "length_sigma_m", "skeleton.length_sigma_m", "one per joint"),
                    "skeleton.length_sigma_m", JOINTS)
    frames = J.frame_list(where, doc)
    q = np.empty((len(frames), n, 4))
    for f, frame in enumerate(frames):
        name = f"frames[{f}].rotations_world"
        entries = J.json_list(where, J.member(where, frame, "rotations_world", name, "one [x, y, z, w] per joint"),
                              name, n, "one unit quaternion [x, y, z, w] per joint in `joints`")
        for j, e in enumerate(entries):
            q[f, j] = J.vector(where, e, f"{name}[{j}]", 4, "a unit quaternion [x, y, z, w]", JOINTS[j])
            if not abs(np.linalg.norm(q[f, j]) - 1.0) <= 1e-6:  # NaN (a null) fails too
                raise where.error(J.named(f"{name}[{j}]", JOINTS[j]),
                                  f"norm {np.linalg.norm(q[f, j]):.9g}, expected a unit quaternion (norm 1)")
    R = Rotation.from_quat(q.reshape(-1, 4)).as_matrix().reshape(len(frames), n, 3, 3)
    return Rig(offsets, sigma, R)


def _parse_motion_and_rig(where: J.Where, doc: Any) -> tuple[Motion, Rig | None]:
    motion = _parse_motion(where, doc)
    return motion, _parse_rig(where, doc, motion)


def read_motion_rig(path: PathLike) -> Rig | None:
    """The rigid skeleton of a ``motion.json`` (rest offsets, length sigmas, per-frame world rotations).

    None for a motion.json without one (older files, motion capture, root.json, the limb result).
    """
    return _parse_motion_and_rig(*J.load_document(path))[1]


#: root.json has the motion schema, holding the root part's joints only.
read_root = read_motion
write_root = write_motion
