"""``artraj root RUN``: the torso as a rigid body, aligned to the world, in metres.

Reads keypoints2d.json, cameras.json and skeleton.json (optional; lengths
optional), and never rewrites them. Writes:

- ``root.json``: the torso joints (pelvis, hips, neck, shoulders) in world
  coordinates, metres, every frame;
- ``cameras_metric.json``: the cameras in metres (``units`` "m",
  translations times the scale, ``up_world`` from the torso when it was not
  given), which the later stages read instead of cameras.json;
- ``skeleton_fitted.json``: skeleton.json's lengths with the torso lengths of
  the fitted shape where none were given (the limb lengths are left to the
  limb stage), which the later stages read instead of skeleton.json.

Re-running starts from the same inputs, since they are never rewritten. In a
run folder of the old layout (before issue 23), where the old root stage had
rewritten cameras.json and skeleton.json, their originals are recognised
(:meth:`artraj.pipeline.formats.RunFolder.given_cameras`, docs/formats.md).

The method is in :mod:`artraj.core.root`. ``diagnostics`` of root.json:
``scale`` (value in metres per camera unit, ``sigma``, ``method``: given,
stationary, static-torso, floor or trajectory-basis; ``basis_size``,
``by_basis_size``), ``trajectory_basis_scale`` (the 1-D search's estimate,
always reported as the cross-check), ``floor_scale`` and ``floor_world`` (when
a floor plane was found among the structure-from-motion points in
``RUN/sfm/``), ``reprojection_rms_px`` and ``reprojection_inlier_rms_px``,
``posed_frames``, ``filled_frames`` (frames filled from the trajectory basis),
``shape_m`` (the fitted torso in its body frame), ``torso_lengths_m``,
``up_world``, ``lean_prior_up`` (where the up that the learned prior on the
torso's lean used came from: cameras, hint (the scene's vertical lines) or
floor; null when it was off or no up was known), ``cameras_source`` (the
cameras file read), ``seconds``,
``skeleton_given_m`` (the lengths skeleton.json gave), and in an old-layout
folder only, the old stage's ``cameras_written_sha256`` and
``skeleton_written_sha256``, kept so that its files stay recognised.
"""

from __future__ import annotations

import argparse
import logging
import math
import time
from dataclasses import dataclass, replace
from enum import StrEnum
from pathlib import Path

from artraj.core.skeleton import DEFAULT_HEIGHT_M

from .options import add_dataclass_arguments, config_from_args, config_to_dict, option

HELP = "reconstruct the torso and align it to the world, in metres"
log = logging.getLogger(__name__)


class Floor(StrEnum):
    """Whether the scale may come from a floor plane."""

    AUTO = "auto"  # a floor plane among the SfM points in RUN/sfm, when there is one
    NONE = "none"


class Up(StrEnum):
    """The world's up for a stationary camera without one."""

    AUTO = "auto"  # the scene's vertical lines in RUN/frames, else the spine
    LINES = "lines"
    SPINE = "spine"


class KeypointDefinition(StrEnum):
    """Where the keypoints sit on the body."""

    AUTO = "auto"  # from keypoints2d.json's detector record; joint-centres when there is none
    JOINT_CENTRES = "joint-centres"
    MEDIAPIPE = "mediapipe"
    COCO = "coco"


@dataclass(frozen=True, kw_only=True)
class Config:
    """The root stage's options: ``artraj root``'s flags, the ``[root]`` table of a configuration."""

    height_m: float | None = option(None, "subject height in metres, for lengths not in skeleton.json "
                                          f"(default {DEFAULT_HEIGHT_M:.2f})")
    floor: Floor = option(Floor.AUTO, "look for a floor plane among the SfM points in RUN/sfm (default) or not")
    up: Up = option(Up.AUTO, "the world's up for a stationary camera without one: auto (the scene's vertical lines "
                             "in RUN/frames, else the spine), lines, or spine (default auto)")
    keypoints: KeypointDefinition = option(KeypointDefinition.AUTO,
                                           "where the keypoints sit on the body: auto (from keypoints2d.json's "
                                           "detector record; joint-centres when there is none), or as named "
                                           "(default auto)")
    lean_weight: float = option(1.0, "weight of the learned prior on the torso's tilt from the world's up, used "
                                     "where the up is known (docs/root.md); 0 turns it off (default 1)")
    no_depth_turn: bool = option(False, "do not read the detector's depths (MediaPipe's z, in keypoints2d.json) "
                                        "for the torso's turn where it faces the camera (docs/root.md)")
    prior_file: Path | None = option(None, "the learned prior with the torso's tilt (default: the one shipped, "
                                           "artraj/core/data/pose_prior.npz)", metavar="FILE")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("run", type=Path, help="run folder")
    add_dataclass_arguments(p, Config)


def scene_points(run_dir: Path):
    """(N, 3) points of the largest COLMAP model under RUN/sfm, or None; read by :mod:`artraj.sfm.colmap`."""
    from artraj.sfm.colmap import scene_points as model_points

    return model_points(Path(run_dir) / "sfm")


def keypoint_definition(path: Path, choice: str = "auto") -> str:
    """The keypoints' definition for the root stage: ``choice``, or for "auto" the detector named in
    keypoints2d.json's ``detector`` record (MediaPipe or a COCO-layout model), else joint centres."""
    import json

    if choice != "auto":
        return choice
    try:
        backend = str((json.loads(path.read_text()).get("detector") or {}).get("backend", "")).lower()
    except (OSError, ValueError, AttributeError):
        backend = ""
    if "mediapipe" in backend:
        return "mediapipe"
    if backend in ("rtmpose", "coco", "openpose", "rtmlib"):
        return "coco"
    return "joint-centres"


def up_from_lines(run_dir: Path, cams, kp, rough_up_world, n_images: int = 6):
    """The vertical vanishing direction of a stationary camera's frames in RUN/frames, in world axes.

    Returns (up or None, VerticalEstimate or None): None when there are no frames or the lines do not
    agree (``artraj.core.vanishing``)."""
    import cv2
    import numpy as np

    from artraj.core.vanishing import vertical_from_images

    from .frames import list_frames

    frames_dir = Path(run_dir) / "frames"
    if not frames_dir.is_dir():
        return None, None
    listed = [(i, p) for i, p in list_frames(frames_dir) if 0 <= i < kp.n_frames and cams.valid[i]]
    if not listed:
        return None, None
    picks = [listed[k] for k in np.unique(np.linspace(0, len(listed) - 1, n_images).round().astype(int))]
    R = cams.T_cam_world[picks[0][0], :3, :3]
    images, boxes = [], []
    for i, p in picks:
        img = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
        if img is None:
            continue
        P = kp.points_px[i][np.isfinite(kp.points_px[i]).all(axis=-1)]
        if len(P):
            lo, hi = P.min(axis=0), P.max(axis=0)
            pad = 0.15 * (hi - lo) + 10
            boxes.append((*(lo - pad), *(hi + pad)))
        else:
            boxes.append(None)
        images.append(img)
    if not images:
        return None, None
    est = vertical_from_images(images, cams.intrinsics, R @ np.asarray(rough_up_world, dtype=float), boxes)
    return (None if est.up is None else R.T @ est.up), est


#: adult height when none is given: a population's mean and standard deviation (metres); the torso's
#: depth scales with it, so its relative uncertainty is the depth's
ASSUMED_HEIGHT_M, ASSUMED_HEIGHT_SD_M = DEFAULT_HEIGHT_M, 0.09


def _height_record(given, height_m: float, height_given: bool, skeleton_path: Path) -> dict:
    """Where the subject's size comes from, with its uncertainty; warns when the height and the given leg
    lengths disagree by more than 10% (the scale is then given twice)."""
    import numpy as np

    from artraj.core.skeleton import JOINTS, LENGTH_FRACTION_OF_HEIGHT

    torso = ("l_hip", "r_hip", "neck", "l_shoulder", "r_shoulder")
    has_torso = given is not None and all(np.isfinite(given[JOINTS.index(j)]) for j in torso)
    legs = None
    if given is not None:
        thigh, shank = given[JOINTS.index("l_knee")], given[JOINTS.index("l_ankle")]
        if np.isfinite(thigh) and np.isfinite(shank):
            legs = (thigh + shank) / (LENGTH_FRACTION_OF_HEIGHT["l_knee"] + LENGTH_FRACTION_OF_HEIGHT["l_ankle"])
    if height_given and legs is not None and abs(legs / height_m - 1) > 0.10:
        log.warning("root: the scale is given twice and disagrees: --height-m %.2f m, but the leg lengths in %s "
                    "are those of a %.2f m person (%+.0f%%); the torso uses %s", height_m, skeleton_path, legs,
                    100 * (legs / height_m - 1), "skeleton.json's lengths" if has_torso else "the height")
    if has_torso:
        return {"source": "skeleton.json", "value_m": None if legs is None else round(float(legs), 3)}
    if height_given:
        return {"source": "given", "value_m": round(float(height_m), 3)}
    log.info("root: no height and no torso lengths given: %.2f m assumed (+- %.2f m), so the torso's depth is "
             "uncertain by about %.0f%%; give --height-m if you know it", ASSUMED_HEIGHT_M, ASSUMED_HEIGHT_SD_M,
             100 * ASSUMED_HEIGHT_SD_M / ASSUMED_HEIGHT_M)
    return {"source": "assumed", "value_m": ASSUMED_HEIGHT_M, "sd_m": ASSUMED_HEIGHT_SD_M,
            "depth_uncertainty_pct": round(100 * ASSUMED_HEIGHT_SD_M / ASSUMED_HEIGHT_M, 1)}


def run_stage(config: Config, run_dir: Path) -> Path:
    """Run the root stage on a run folder; returns the root.json written. ``config.height_m`` None: not
    given (``ASSUMED_HEIGHT_M`` assumed, and said so with its uncertainty)."""
    height_m, floor, up, keypoints = config.height_m, config.floor, config.up, config.keypoints
    if not math.isfinite(config.lean_weight) or config.lean_weight < 0:
        from .errors import InputError

        raise InputError(f"option --lean-weight: {config.lean_weight}: expected a finite number >= 0")
    from .checks import root_stage

    height_given = height_m is not None
    height_m = ASSUMED_HEIGHT_M if height_m is None else height_m

    root_stage(run_dir, height_m)  # ranges and files that disagree (artraj/pipeline/checks.py), before anything is read
    import numpy as np

    from artraj.core.camera import CameraTrack
    from artraj.core.root import RootOptions, reconstruct_root
    from artraj.core.skeleton import Skeleton

    from .checks import posed_where_seen
    from .errors import InputError
    from .formats import (
        RunFolder,
        check_same_frames,
        read_cameras,
        read_keypoints2d,
        write_cameras,
        write_root,
        write_skeleton,
    )

    run = RunFolder(run_dir)
    cams_path = run.given_cameras()  # cameras.json (cameras_sfm.json in an old-layout folder)
    for path in (run.keypoints2d, cams_path):
        if not path.exists():
            raise InputError(f"{path}: missing (the root stage needs keypoints2d.json and cameras.json)")
    kp = read_keypoints2d(run.keypoints2d)
    missing = [j for j in ("pelvis", "l_hip", "r_hip", "neck", "l_shoulder", "r_shoulder") if j not in kp.joints]
    if missing:
        raise InputError(f"{run.keypoints2d}: joints: lacks the torso joints {missing}")

    cams = read_cameras(cams_path)
    check_same_frames(str(run.keypoints2d), kp.n_frames, str(cams_path), cams.n_frames)
    posed_where_seen(cams_path, cams, run.keypoints2d, kp)

    given, legacy = _given_lengths(run, cams_path)
    skeleton = Skeleton(lengths_m=given) if given is not None else None
    height_info = _height_record(given, height_m, height_given, run.skeleton)

    points = scene_points(run.root) if floor == "auto" else None
    pose_prior = None
    if config.lean_weight > 0:
        from .prior import load_prior

        pose_prior = load_prior(config.prior_file)
        if pose_prior.log_torso_up is None:
            log.warning("root: %s has no table of the torso's tilt (built before it was added): the tilt's prior "
                        "is off; rebuild it with `artraj prior build`", config.prior_file or "the prior")
            pose_prior = None
    t0 = time.perf_counter()
    try:
        definition = keypoint_definition(run.keypoints2d, keypoints)
        options = RootOptions(height_m=height_m, definition=definition,
                              rigid_sigma_m=0.0 if definition == "joint-centres" else 0.03,
                              fit_proportions=height_given, lean_weight=config.lean_weight,
                              **({"depth_turn_sigma_m": float("inf")} if config.no_depth_turn else {}))
        result = reconstruct_root(cams, kp, skeleton, options, scene_points=points, pose_prior=pose_prior)
    except ValueError as e:
        raise InputError(f"{run.keypoints2d}: {e}") from None
    diag = result.diagnostics
    diag["keypoint_definition"] = definition
    diag["height"] = height_info
    if diag.get("frontal_or_back_frames") == 0:
        log.warning("root: the torso is never seen from the front or the back (side views only): its turn "
                    "towards or away from the camera is uncertain, and may be mirrored")
    diag["up_source"] = ("given" if cams.up_world is not None else
                         "floor" if diag.get("floor_world") is not None else "spine")
    if cams.up_world is None and result.scale.method == "stationary" and up in ("auto", "lines"):
        result = _up_from_scene_lines(run, cams, kp, result, up)
        if pose_prior is not None and diag["up_source"] == "vanishing-point":
            # the up is known now: the torso again, with the prior on its tilt, its fitted lengths kept
            fitted = Skeleton(lengths_m=_given_or_fitted(given, result.lengths_m))
            up_lines = np.asarray(diag["up_world"], dtype=float)
            try:
                again = reconstruct_root(cams, kp, fitted, options, pose_prior=pose_prior, up_hint=up_lines)
            except ValueError as e:
                raise InputError(f"{run.keypoints2d}: {e}") from None
            keep = {k: diag[k] for k in ("up_world", "up_source", "up_lines", "torso_proportions")}
            refused = diag.get("shape_refused", [])
            result = replace(again, cameras=replace(again.cameras, up_world=up_lines))
            diag = result.diagnostics
            diag.update(keep)
            diag["shape_refused"] = refused + [n for n in diag.get("shape_refused", []) if n not in refused]
            diag["keypoint_definition"] = definition
            diag["height"] = height_info
    seconds = time.perf_counter() - t0

    diag["cameras_source"] = cams_path.name
    diag["config"] = config_to_dict(config)  # the [root] options as given
    diag["seconds"] = round(seconds, 3)
    diag["skeleton_given_m"] = None if given is None else [None if not np.isfinite(v) else float(v) for v in given]
    diag.update(legacy)

    # Outputs, each a file of this stage's own: the metric cameras, the fitted skeleton, then root.json.
    if cams.units != "m":
        metric = result.cameras
    elif cams.up_world is None:
        metric = CameraTrack(cams.intrinsics, cams.T_cam_world, "m", cams.K_per_frame, result.cameras.up_world)
    else:
        metric = cams
    write_cameras(run.cameras_metric, metric, diagnostics={
        "from": cams_path.name, "metres_per_unit": result.scale.scale, "scale_method": result.scale.method,
        "up_source": diag["up_source"]})
    write_skeleton(run.skeleton_fitted, Skeleton(lengths_m=_given_or_fitted(given, result.lengths_m)))
    out = write_root(run.root_json, result.motion)

    s = result.scale
    log.info("root: %d/%d frames posed, %d filled; reprojection %.2f px (inliers %.2f px)",
             diag["posed_frames"], kp.n_frames, len(diag["filled_frames"]), diag["reprojection_rms_px"] or 0,
             diag["reprojection_inlier_rms_px"] or 0)
    log.info("root: scale %.6g m per camera unit (+- %.2g, %s)", s.scale, s.sigma, s.method)
    if s.method == "trajectory-basis":
        log.warning("root: no floor plane was found, so the metric scale comes from the trajectory-basis search "
                    "alone, which is unreliable (tens of per cent off on synthetic scenes, see BENCHMARKS.md); "
                    "give cameras in metres or a skeleton.json with lengths if you can")
    log.info("wrote %s in %.1f s", out, seconds)
    return out


def _given_or_fitted(given, fitted: dict[str, float]):
    """(15,) skeleton.json's lengths (``given``, or None), with the root's fitted torso lengths where it
    gives none."""
    import numpy as np

    from artraj.core.skeleton import JOINTS

    lengths = np.full(len(JOINTS), np.nan) if given is None else given.copy()
    for j, v in fitted.items():
        i = JOINTS.index(j)
        if not np.isfinite(lengths[i]):
            lengths[i] = v
    return lengths


def _given_lengths(run, cams_path: Path):
    """(skeleton.json's lengths or None, the old layout's records to carry on) for the root stage.

    An old-layout folder's skeleton.json may be the old root stage's rewrite: its given lengths are in
    root.json then. Those records are carried on, so the files stay recognised on the next run.
    """
    import numpy as np

    from artraj.core.skeleton import JOINTS

    from .errors import InputError
    from .formats import read_skeleton, sha256_of

    old = run.old_root_record()
    legacy: dict[str, str] = {}
    if cams_path == run.cameras_sfm:
        legacy["cameras_written_sha256"] = old["cameras_written_sha256"]
    given = None
    if run.skeleton.exists():
        if old.get("skeleton_written_sha256") == sha256_of(run.skeleton):
            legacy["skeleton_written_sha256"] = old["skeleton_written_sha256"]
            g = old.get("skeleton_given_m")
            given = None if g is None else np.array([np.nan if v is None else v for v in g], dtype=float)
        else:
            skel_in = read_skeleton(run.skeleton)
            if skel_in.joints != JOINTS:
                raise InputError(f"{run.skeleton}: joints {list(skel_in.joints)}, expected the artraj15 tree")
            given = skel_in.lengths_m
    return given, legacy


def _up_from_scene_lines(run, cams, kp, result, up: str):
    """The result with up from the scene's vertical lines in RUN/frames (still camera, up not given);
    unchanged, with a warning, when none agree (an InputError with ``--up lines``)."""
    import numpy as np

    from .errors import InputError

    diag = result.diagnostics
    up_lines, est = up_from_lines(run.root, cams, kp, result.cameras.up_world)
    if up_lines is None:
        if up == "lines":
            raise InputError(f"{run.root / 'frames'}: --up lines: no consistent vertical lines found in the frames"
                             + ("" if est is None else f" ({est.segments} of {est.candidates} segments agree)"))
        log.warning("root: no vertical lines found in the frames; up is the mean spine direction, which "
                    "leans with the subject's posture")
        return result
    lean = float(np.degrees(np.arccos(np.clip(up_lines @ result.cameras.up_world, -1, 1))))
    result = replace(result, cameras=replace(result.cameras, up_world=up_lines))
    diag["up_world"] = [round(float(v), 6) for v in up_lines]
    diag["up_source"] = "vanishing-point"
    diag["up_lines"] = {"segments": est.segments, "candidates": est.candidates,
                        "spread_deg": round(est.spread_deg, 3), "spine_lean_deg": round(lean, 2)}
    log.info("root: up from %d vertical scene lines (spread %.2f deg; the mean spine leans %.1f deg "
             "from it)", est.segments, est.spread_deg, lean)
    return result


def run(args: argparse.Namespace) -> int:
    run_stage(config_from_args(Config, args), args.run)
    return 0
