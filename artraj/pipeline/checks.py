"""Checks across a stage's input files, before any reconstruction (``docs/reliability.md``).

Each file is checked on its own by its reader (:mod:`artraj.pipeline.formats`,
with the ranges of :mod:`artraj.pipeline.ranges`); what no single reader can see is
checked here: files that disagree with each other (image sizes, units, frame
counts) and inputs too empty to reconstruct anything from. Every check raises
:class:`~artraj.pipeline.errors.InputError` naming the file, the field and the frame.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from artraj.core.camera import CameraTrack, Intrinsics
from artraj.core.tracks import Keypoints2D, Motion

from .errors import InputError

log = logging.getLogger(__name__)

#: joints seen in fewer than this share of the frames are reported (the rest come from the trajectory basis)
SEEN_WARNING = 0.5


def same_image(kp_path: Path | str, kp: Keypoints2D, cams_path: Path | str, intr: Intrinsics) -> None:
    """The keypoints' ``image_size`` must be the cameras' image: the pixels of one are projected with the other."""
    if tuple(kp.image_size) != (intr.width, intr.height):
        raise InputError(f"{kp_path}: image_size {kp.image_size[0]}x{kp.image_size[1]}, but {cams_path}: "
                         f"intrinsics are for a {intr.width}x{intr.height} image; expected the same image size "
                         "(re-run the camera stage, or give intrinsics of the keypoints' images)")


def metric(path: Path | str, units: str, what: str) -> None:
    """``units`` must be metres (after the root stage everything is)."""
    if units != "m":
        raise InputError(f"{path}: units: {units!r}, expected 'm' ({what}; the root stage writes metres)")


def root_stage(run_dir: Path | str, height_m: float) -> None:
    """The root stage's inputs: a plausible height, keypoints and cameras of one image.

    Files that are missing are left for the stage to report.
    """
    from .formats import RunFolder, read_cameras, read_keypoints2d
    from .ranges import check_height_m

    check_height_m(height_m)
    run = RunFolder(run_dir)
    cams_path = run.given_cameras()
    if run.keypoints2d.exists() and cams_path.exists():
        same_image(run.keypoints2d, read_keypoints2d(run.keypoints2d), cams_path, read_cameras(cams_path).intrinsics)


def posed_where_seen(cams_path: Path | str, cams: CameraTrack, kp_path: Path | str, kp: Keypoints2D) -> None:
    """Every frame with a keypoint must have a camera pose; one rule, applied by the root, limb and
    smoothing stages alike.

    A frame the camera stage could not place (``T_cam_world`` null) must carry
    no keypoints: they would be rays from an unknown camera. It is refused,
    not bridged: the root and limb stages cannot place such a frame, and the
    smoothing stage's input comes from the limb stage, which needs every frame
    posed.
    """
    clash = np.flatnonzero(~cams.valid & kp.seen.any(axis=1))
    if len(clash):
        raise InputError(f"{cams_path}: frames[{clash[0]}].T_cam_world: null but {kp_path} has keypoints there "
                         f"({len(clash)} such frames); expected no keypoints in a frame the camera stage could "
                         "not place")


def limb_inputs(run, kp: Keypoints2D, cams: CameraTrack, root: Motion, limb_joints: tuple[str, ...],
                cams_path: Path | str) -> None:
    """The limb stage: metric cameras and root, one image, and every limb joint seen at least once.

    A joint never seen would be its trajectory basis fitted to nothing, a
    motion made up: it is refused. A joint seen in fewer than half the frames
    is reported, since the others are filled by its trajectory basis. ``cams_path``: the file ``cams`` was
    read from (``RunFolder.latest_cameras``).
    """
    metric(cams_path, cams.units, "the limb stage places bones of metric length")
    metric(run.root_json, root.units, "the limb stage places bones of metric length")
    same_image(run.keypoints2d, kp, cams_path, cams.intrinsics)
    seen = {j: int(kp.seen[:, kp.joints.index(j)].sum()) for j in limb_joints if j in kp.joints}
    never = [j for j, n in seen.items() if n == 0]
    if never:
        raise InputError(f"{run.keypoints2d}: joints {never} are seen in none of the {kp.n_frames} frames; "
                         "the limb stage cannot reconstruct a joint it never sees (expected each limb joint "
                         "in at least one frame)")
    few = {j: n for j, n in seen.items() if n < SEEN_WARNING * kp.n_frames}
    if few:
        log.warning("limbs: %s seen in fewer than half of the %d frames (%s); the other frames come from "
                    "each joint's trajectory basis", ", ".join(few), kp.n_frames,
                    ", ".join(f"{j} {n}" for j, n in few.items()))


def smooth_inputs(run, kp: Keypoints2D, cams: CameraTrack, cams_path: Path | str) -> None:
    """The smoothing stage: keypoints and cameras of one image, a pose wherever there are keypoints."""
    same_image(run.keypoints2d, kp, cams_path, cams.intrinsics)
    posed_where_seen(cams_path, cams, run.keypoints2d, kp)


def frames_cover(frames_dir: Path, indices: list[int], kp_path: Path, n_frames: int) -> None:
    """The images must span the keypoints' frames, so that no camera pose is made up beyond them.

    Frames between images (a ``--stride``, or frames/ written with one) are
    interpolated by the camera stage; frames after the last image or before
    the first are not: their poses would be extrapolated from nothing. A
    video that decodes only partly ends in such a gap.
    """
    if not indices:
        return
    step = max(np.diff(indices).max(initial=1), 1)
    first, last = indices[0], indices[-1]
    if first >= step or n_frames - 1 - last >= step:
        raise InputError(f"{frames_dir}: images of frames {first}..{last} ({len(indices)} images), but {kp_path} "
                         f"has {n_frames} frames (0..{n_frames - 1}); expected images up to the last frame "
                         "(a video that decodes only partly? re-encode it, or cut the keypoints to the frames "
                         "that decode)")


def intrinsics_image(intr_path: Path, intr: Intrinsics, kp_path: Path, size: tuple[int, int]) -> None:
    """intrinsics.json may be for another resolution of the same images (it is rescaled), not another shape."""
    w, h = size
    if abs(intr.width * h - intr.height * w) > 0.01 * intr.width * h:
        raise InputError(f"{intr_path}: intrinsics for a {intr.width}x{intr.height} image, but {kp_path}: "
                         f"image_size {w}x{h} has another aspect ratio; expected intrinsics of the keypoints' "
                         "images")
    if (intr.width, intr.height) != (w, h):
        log.warning("%s: intrinsics for %dx%d, rescaled to the keypoints' %dx%d", intr_path, intr.width,
                    intr.height, w, h)
