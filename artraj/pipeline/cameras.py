"""``artraj cameras RUN``: camera poses by structure from motion (pycolmap) on the static scene.

Correspondences come from corners tracked through the video (``--features
tracks``, the default: :mod:`artraj.sfm.tracks`); COLMAP maps the keyframes and
every other frame is registered against that map (:mod:`artraj.sfm.track_sfm`).
``--features sift`` is COLMAP's SIFT, sequential matching and incremental
mapping over every frame (:mod:`artraj.sfm.colmap`): 7x the CPU time on 150 frames.

Reads the frames (``RUN/frames/``, or extracts them from ``RUN/video.*``
first, with ``--stride`` and ``--max-size``), ``keypoints2d.json`` when
present (for the person mask, and for the number of frames and the image
size) and ``intrinsics.json`` when present (fixed, or refined with
``--refine-intrinsics``; otherwise one shared camera is estimated from a
prior focal length). Writes ``cameras.json`` with ``units: "unknown"`` and
``RUN/sfm/``: the COLMAP model (``model/``: cameras.bin, images.bin,
points3D.bin) and the person masks (``masks/<frame>.png``, 0 on the person).

``--mode auto`` first checks whether the camera moves at all
(:mod:`artraj.sfm.stationary`), before any tracking or mapping; a stationary camera
gets one constant pose, the identity, for every frame. A camera judged
moving by a parallax within twice the threshold, whose structure from
motion then fails, is taken as stationary with a warning. ``--mode sfm`` / ``--mode stationary`` force either.

``cameras.json`` ``diagnostics``: ``mode`` ("sfm" or "stationary"),
``motion_check`` (``stationary``, ``motion_px``, ``parallax_px``,
``threshold_px``, ``parallax_threshold_px``, ``frames_checked``, ``reason``), ``intrinsics`` ("given", "refined",
"estimated" or "prior"), and for SfM: ``features`` ("tracks" or "sift"),
``keyframes`` (frame indices mapped, tracks only), ``registered`` (frames placed),
``interpolated`` (frame indices whose pose was interpolated: not registered,
or skipped by ``--stride``), ``mean_reprojection_error_px``,
``mean_track_length``, ``num_points3D``, ``model_sizes`` (registered images of
every model COLMAP made; the largest is kept), ``seconds``.
"""

from __future__ import annotations

import argparse
import logging
import shutil
import time
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path

from .options import add_dataclass_arguments, config_from_args, config_to_dict, option

HELP = "estimate camera poses by structure from motion (pycolmap)"
log = logging.getLogger(__name__)


class Mode(StrEnum):
    AUTO = "auto"  # detect a stationary camera
    SFM = "sfm"
    STATIONARY = "stationary"


class Features(StrEnum):
    TRACKS = "tracks"  # corners tracked through the video, keyframes mapped
    SIFT = "sift"  # COLMAP's SIFT on every frame


class Mapper(StrEnum):
    GLOBAL = "global"  # GLOMAP
    INCREMENTAL = "incremental"


@dataclass(frozen=True, kw_only=True)
class Config:
    """The camera stage's options: ``artraj cameras``'s flags, the ``[cameras]`` table of a configuration.

    None: the core's default (:class:`artraj.sfm.colmap.SfmOptions`, :class:`artraj.sfm.tracks.TrackOptions`,
    :class:`artraj.sfm.track_sfm.TrackSfmOptions`, :class:`artraj.sfm.stationary.StationaryOptions`).
    """

    mode: Mode = option(Mode.AUTO, "auto: detect a stationary camera (default); sfm / stationary: force either")
    stride: int = option(1, "use every N-th frame; the others are interpolated")
    max_size: int | None = option(None, "longer image side for extraction and SIFT, pixels (default: frames as they "
                                        "are, SIFT at <= 1600)")
    features: Features = option(Features.TRACKS, "tracks: corners tracked through the video, keyframes mapped "
                                                  "(default); sift: COLMAP's SIFT on every frame")
    mapper: Mapper = option(Mapper.GLOBAL, "COLMAP's mapper for the keyframes (tracks only): global (GLOMAP, "
                                           "default) or incremental")
    camera_model: str | None = option(None, "COLMAP camera model when estimated (default SIMPLE_RADIAL)")
    refine_intrinsics: bool = option(False, "refine intrinsics.json's values in bundle adjustment")
    max_features: int | None = option(None, "tracked corners per frame (default 1000), or SIFT features per frame "
                                            "(default 1024)")
    overlap: int | None = option(None, "keyframes matched with this many following keyframes (default 6), or SIFT "
                                       "frames with this many successors (default 4)")
    loop_detection: Path | None = option(None, "also match loop closures, with this COLMAP vocabulary tree file",
                                         metavar="VOCAB_TREE")
    stationary_parallax: float | None = option(None, "largest parallax of a stationary camera, fraction of the image "
                                                     "diagonal (default 0.015)")
    stationary_turn: float | None = option(None, "largest view motion (turn) of a stationary camera, fraction of the "
                                                 "image diagonal (default 0.15)")
    threads: int = option(-1, "COLMAP threads (default: all cores)")
    seed: int = option(0)
    keep_database: bool = option(False, "keep COLMAP's database.db in RUN/sfm/")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("run", type=Path, help="run folder")
    add_dataclass_arguments(p, Config)


def main(run_dir: Path, *, mode: str, stride: int, max_size: int | None, sfm_options=None, stationary_options=None,
         keep_database: bool, features: str, track_options=None, track_sfm_options=None, verbose: bool = False,
         progress: bool | None = None, config: Config | None = None) -> Path:
    """Run the camera stage on a run folder; returns the cameras.json written.

    ``features``: "tracks" (``track_options``: :class:`artraj.sfm.tracks.TrackOptions`,
    ``track_sfm_options``: :class:`artraj.sfm.track_sfm.TrackSfmOptions`, whose ``sfm``
    is replaced by ``sfm_options``) or "sift" (``sfm_options`` alone). ``config``, the stage's options
    these come from, is recorded in the diagnostics.
    """
    import numpy as np

    from artraj.core.camera import CameraTrack
    from artraj.sfm.colmap import SfmOptions
    from artraj.sfm.stationary import StationaryOptions

    from . import checks
    from .atomic import temp_path_for
    from .errors import InputError
    from .formats import RunFolder, write_cameras
    from .frames import _replace_dir

    t_start = time.perf_counter()
    sfm_options = sfm_options or SfmOptions()
    stationary_options = stationary_options or StationaryOptions()
    if mode not in ("auto", "sfm", "stationary"):
        raise InputError(f"--mode {mode!r}: expected auto, sfm or stationary")
    if features not in ("tracks", "sift"):
        raise InputError(f"--features {features!r}: expected tracks or sift")
    if stride < 1:
        raise InputError(f"--stride {stride}: expected a positive integer")
    if max_size is not None:
        sfm_options = _replace(sfm_options, max_image_size=max_size)
    run = RunFolder(run_dir)
    if not run.root.is_dir():
        raise InputError(f"{run.root}: no such run folder")
    kp, intr_given = _read_inputs(run)
    if kp is not None and intr_given is not None:
        checks.intrinsics_image(run.intrinsics, intr_given, run.keypoints2d, kp.image_size)
    frames = _frames(run, stride, max_size)
    n_frames = kp.n_frames if kp is not None else frames[-1][0] + 1
    beyond = [i for i, _ in frames if i >= n_frames]
    if beyond:
        raise InputError(f"{run.frames_dir}: frame {beyond[0]} but {run.keypoints2d} has {n_frames} frames (0..{n_frames - 1})")
    checks.frames_cover(run.frames_dir, [i for i, _ in frames], run.keypoints2d, n_frames)
    frame_size = _check_sizes(frames)
    out_size = kp.image_size if kp is not None else frame_size
    _check_aspect(frame_size, out_size, run)
    intr = _intrinsics_at(intr_given, out_size, run) if intr_given is not None else None

    tmp = temp_path_for(run.root / "sfm")
    tmp.mkdir(parents=True)
    try:
        mask_dir = _write_masks(tmp / "masks", frames, kp, frame_size) if kp is not None else None
        diagnostics: dict = {"mode": None}
        if mode == "auto":
            check = _motion_check(frames, mask_dir, stationary_options)
            diagnostics["motion_check"] = check
            mode = "stationary" if check["stationary"] else "sfm"
            log.info("cameras: %s camera (%s)", "stationary" if check["stationary"] else "moving", check["reason"])
        diagnostics["mode"] = mode
        if mode == "sfm" and "motion_check" in diagnostics:
            try:
                sfm_result = _structure_from_motion(run, tmp, frames, n_frames, mask_dir, intr, out_size, sfm_options,
                                                    (features, track_options, track_sfm_options), verbose, progress)
            except InputError as e:
                if not _barely_moves(diagnostics["motion_check"]):
                    raise
                # a camera held still next to near objects shows some parallax but gives SfM no baseline
                log.warning("cameras: structure from motion failed (%s); the parallax was only %.1f px: "
                            "taken as a stationary camera", str(e).split("failed: ", 1)[-1].split("; if the camera")[0],
                            check["parallax_px"])
                diagnostics["motion_check"]["reason"] += "; structure from motion found no baseline: stationary"
                mode = diagnostics["mode"] = "stationary"
                for leftover in [*tmp.glob("database.db*"), tmp / "pairs.txt", tmp / "model", tmp / "models"]:
                    shutil.rmtree(leftover, ignore_errors=True) if leftover.is_dir() else leftover.unlink(missing_ok=True)
        if mode == "stationary":
            intrinsics = intr if intr is not None else _prior_intrinsics(out_size, sfm_options.focal_length_factor)
            diagnostics["intrinsics"] = "given" if intr is not None else "prior"
            T = np.broadcast_to(np.eye(4), (n_frames, 4, 4)).copy()
            summary = f"stationary camera: one constant pose for all {n_frames} frames"
        else:
            if "motion_check" not in diagnostics:  # --mode sfm
                sfm_result = _structure_from_motion(run, tmp, frames, n_frames, mask_dir, intr, out_size, sfm_options,
                                                    (features, track_options, track_sfm_options), verbose, progress)
            intrinsics, T, more, summary = sfm_result
            diagnostics.update(more)
            for leftover in [*tmp.glob("database.db*"), tmp / "pairs.txt"]:
                if not keep_database or leftover.name == "pairs.txt":
                    leftover.unlink(missing_ok=True)
        diagnostics["seconds_total"] = round(time.perf_counter() - t_start, 2)
        if config is not None:
            diagnostics["config"] = config_to_dict(config)  # the [cameras] options as given
        cams = CameraTrack(intrinsics, T, units="unknown")
        _replace_dir(tmp, run.root / "sfm")
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    out = write_cameras(run.cameras, cams, diagnostics=diagnostics)
    log.info("cameras: %s; wrote %s in %.1f s", summary, out, time.perf_counter() - t_start)
    return out


def _structure_from_motion(run, tmp: Path, frames, n_frames: int, mask_dir, intr, out_size, options, front,
                           verbose: bool, progress):
    """SfM on the frames, then every frame's pose: (intrinsics, T_cam_world (N, 4, 4), diagnostics, summary)."""
    import numpy as np

    from artraj.sfm.colmap import SfmFailure, reconstruct
    from artraj.sfm.interpolate import fill_poses

    from .errors import InputError

    features, track_options, track_sfm_options = front
    names = [p.name for _, p in frames]
    try:
        if features == "tracks":
            res = _from_tracks(frames, tmp, mask_dir, intr, out_size, options, track_options, track_sfm_options,
                               verbose, progress)
        else:
            res = reconstruct(frames[0][1].parent, names, tmp, mask_dir=mask_dir, intrinsics=intr,
                              image_size=out_size, options=options, verbose=verbose, progress=progress)
    except SfmFailure as e:
        raise InputError(f"{run.frames_dir}: structure from motion failed: {e}; if the camera does not move, "
                         f"use --mode stationary; if its poses are known, put them in cameras.json "
                         f"(the stage is then skipped)") from None
    n_reg = int(res.registered.sum())
    lost = [i for (i, _), ok in zip(frames, res.registered) if not ok]
    if n_reg < 0.5 * len(frames):
        raise InputError(f"{run.frames_dir}: {n_reg} of {len(frames)} frames registered, expected at least half "
                         f"(not registered: {_ranges(lost)}); too little texture, overlap or camera motion? "
                         "see --mode stationary, --overlap, or give cameras.json")
    if lost:
        log.warning("cameras: %d frame(s) not registered, their poses interpolated: %s", len(lost), _ranges(lost))
    T_used = np.full((n_frames, 4, 4), np.nan)
    T_used[[i for i, _ in frames]] = res.T_cam_world
    T, filled = fill_poses(T_used)
    diagnostics = {
        "features": features,
        "intrinsics": ("refined" if options.refine_intrinsics else "given") if intr is not None else "estimated",
        "registered": n_reg, "frames_used": len(frames),
        "interpolated": np.flatnonzero(filled).tolist(),
        "not_registered": lost,
        "mean_reprojection_error_px": round(res.mean_reprojection_error_px, 4),
        "mean_track_length": round(res.mean_track_length, 3),
        "num_points3D": res.num_points3D, "model_sizes": res.model_sizes,
        "keypoints_per_frame_median": float(np.median(res.keypoints)),
        "seconds": {k: round(v, 2) for k, v in res.seconds.items()},
    }
    if res.keyframes is not None:
        diagnostics["keyframes"] = [frames[k][0] for k in res.keyframes]
        diagnostics["inliers_per_frame_median"] = float(np.median(res.inliers[res.registered]))
    kf = f" ({len(res.keyframes)} keyframes mapped)" if res.keyframes is not None else ""
    summary = (f"{n_reg}/{len(frames)} frames registered{kf}, {int(filled.sum())} interpolated, "
               f"mean reprojection error {res.mean_reprojection_error_px:.2f} px, "
               f"mean track length {res.mean_track_length:.1f}, {res.num_points3D} points")
    return res.intrinsics, T, diagnostics, summary


def _from_tracks(frames, tmp: Path, mask_dir, intr, out_size, options, track_options, track_sfm_options,
                 verbose: bool, progress):
    """Corners tracked through the frames, then :func:`artraj.sfm.track_sfm.reconstruct_tracks`."""
    import cv2
    from tqdm import tqdm

    from artraj.sfm.track_sfm import TrackSfmOptions, reconstruct_tracks
    from artraj.sfm.tracks import TrackOptions, track_video

    def load(k: int):
        path = frames[k][1]
        mask = None if mask_dir is None else cv2.imread(str(mask_dir / f"{path.name}.png"), cv2.IMREAD_GRAYSCALE)
        return cv2.imread(str(path), cv2.IMREAD_GRAYSCALE), mask

    t0 = time.perf_counter()
    disable = None if progress is None else not progress
    with tqdm(total=len(frames), desc="tracks", unit="frame", disable=disable) as bar:
        tracks = track_video(len(frames), load, track_options or TrackOptions(), progress=bar.update)
    seconds_tracks = time.perf_counter() - t0
    track_sfm_options = _replace(track_sfm_options or TrackSfmOptions(), sfm=options)
    res = reconstruct_tracks(tracks, frames[0][1].parent, [p.name for _, p in frames], tmp, intrinsics=intr,
                             image_size=out_size, options=track_sfm_options, verbose=verbose)
    return _replace(res, seconds={"tracks": seconds_tracks, **res.seconds})


def _ranges(frames: list[int]) -> str:
    """Frame indices as ranges: [3, 4, 5, 9] -> '3-5, 9'."""
    out, start = [], None
    for i, f in enumerate(frames):
        if start is None:
            start = f
        if i + 1 == len(frames) or frames[i + 1] != f + 1:
            out.append(f"{start}" if start == f else f"{start}-{f}")
            start = None
    return ", ".join(out)


def _barely_moves(check: dict) -> bool:
    """A moving verdict by parallax within twice its threshold (a still camera by near objects can show that)."""
    parallax, motion = check.get("parallax_px"), check.get("motion_px")
    return (parallax is not None and parallax == parallax and parallax < 2 * check["parallax_threshold_px"]
            and motion is not None and motion <= check["threshold_px"])


def _replace(options, **changes):
    import dataclasses

    return dataclasses.replace(options, **changes)


def _read_inputs(run):
    from .formats import read_intrinsics, read_keypoints2d

    kp = read_keypoints2d(run.keypoints2d) if run.keypoints2d.exists() else None
    if kp is None:
        log.warning("cameras: no %s: the person is not masked out of the features", run.keypoints2d)
    intr = read_intrinsics(run.intrinsics) if run.intrinsics.exists() else None
    return kp, intr


def _frames(run, stride: int, max_size: int | None) -> list:
    """(video frame index, path) of the frames to use."""
    from .errors import InputError
    from .frames import extract_frames, find_video, list_frames

    if run.frames_dir.is_dir():
        frames = list_frames(run.frames_dir)
        if not frames:
            raise InputError(f"{run.frames_dir}: no images named by frame index (000000.jpg, ...)")
        return frames[::stride]
    return extract_frames(find_video(run.root), run.frames_dir, stride=stride, max_size=max_size)


def _check_sizes(frames) -> tuple[int, int]:
    """The frames' common (width, height); InputError for an unreadable frame or mixed sizes."""
    import cv2

    from .errors import InputError

    size = None
    for _, path in frames:
        img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        if img is None:
            raise InputError(f"{path}: not a readable image")
        if size is None:
            size = (img.shape[1], img.shape[0])
        elif (img.shape[1], img.shape[0]) != size:
            raise InputError(f"{path}: {img.shape[1]}x{img.shape[0]} pixels, but {frames[0][1].name} is "
                             f"{size[0]}x{size[1]}; expected frames of one size")
    return size


def _check_aspect(frame_size, out_size, run) -> None:
    from .errors import InputError

    if abs(frame_size[0] * out_size[1] - frame_size[1] * out_size[0]) > 0.01 * frame_size[0] * out_size[1]:
        raise InputError(f"{run.keypoints2d}: image_size {out_size[0]}x{out_size[1]} has another aspect ratio "
                         f"than the frames ({frame_size[0]}x{frame_size[1]})")


def _intrinsics_at(intr, size, run):
    """``intr`` rescaled to ``size`` (the keypoints' resolution) when it was given for another."""
    import numpy as np

    from artraj.core.camera import Intrinsics
    from artraj.sfm.conventions import artraj_to_colmap, colmap_to_artraj

    from .errors import InputError

    if (intr.width, intr.height) == tuple(size):
        return intr
    try:
        model, params = artraj_to_colmap(intr)
        _, out = colmap_to_artraj(np.zeros((3, 4)), model, params, intr.width, intr.height, image_size=size)
    except ValueError as e:
        raise InputError(f"{run.intrinsics}: {e}") from None
    return Intrinsics(out.width, out.height, out.K, out.dist)


def _prior_intrinsics(size, factor: float):
    """COLMAP's prior without metadata: f = factor * max(width, height), centred principal point."""
    import numpy as np

    from artraj.core.camera import Intrinsics

    W, H = size
    f = factor * max(W, H)
    return Intrinsics(W, H, np.array([[f, 0, (W - 1) / 2], [0, f, (H - 1) / 2], [0, 0, 1.0]]))


def _write_masks(folder: Path, frames, kp, frame_size) -> Path:
    """COLMAP masks ``<image name>.png`` (0 on the person) for every frame used."""
    import cv2

    from artraj.sfm.mask import person_masks

    folder.mkdir(parents=True)
    masks = person_masks(kp, [index for index, _ in frames], frame_size)
    for (_, path), mask in zip(frames, masks):
        if not cv2.imwrite(str(folder / f"{path.name}.png"), mask):
            raise OSError(f"could not write {folder / f'{path.name}.png'}")
    return folder


def _motion_check(frames, mask_dir, options) -> dict:
    import cv2

    from artraj.sfm.stationary import check_stationary

    def load(k: int):
        path = frames[k][1]
        mask = None if mask_dir is None else cv2.imread(str(mask_dir / f"{path.name}.png"), cv2.IMREAD_GRAYSCALE)
        return cv2.imread(str(path), cv2.IMREAD_GRAYSCALE), mask

    c = check_stationary(len(frames), load, options)
    return {"stationary": c.stationary, "motion_px": round(c.motion_px, 2), "parallax_px": round(c.parallax_px, 3),
            "threshold_px": round(c.threshold_px, 2), "parallax_threshold_px": round(c.parallax_threshold_px, 2),
            "frames_checked": c.frames_checked, "reason": c.reason}


def run_stage(config: Config, run_dir: Path, *, verbose: bool = False) -> Path:
    """The camera stage with the core's options made from ``config``; returns the cameras.json written."""
    from artraj.sfm.colmap import SfmOptions
    from artraj.sfm.stationary import StationaryOptions
    from artraj.sfm.track_sfm import TrackSfmOptions
    from artraj.sfm.tracks import TrackOptions

    from .errors import InputError

    for flag, value in (("--max-features", config.max_features), ("--overlap", config.overlap)):
        if value is not None and value < 1:
            raise InputError(f"{flag} {value}: expected a positive integer")
    sfm = SfmOptions()
    tracking, track_sfm = TrackOptions(), TrackSfmOptions(mapper=config.mapper)
    changes = {}
    if config.camera_model is not None:
        changes["camera_model"] = config.camera_model.upper()
    if config.max_features is not None:
        changes["max_num_features"] = config.max_features
        tracking = _replace(tracking, max_corners=config.max_features)
    if config.overlap is not None:
        changes["overlap"] = config.overlap
        track_sfm = _replace(track_sfm, overlap=config.overlap)
    if config.loop_detection is not None:
        changes.update(loop_detection=True, vocab_tree_path=config.loop_detection)
    changes.update(refine_intrinsics=config.refine_intrinsics, num_threads=config.threads, seed=config.seed)
    stationary = StationaryOptions()
    if config.stationary_parallax is not None:
        stationary = _replace(stationary, max_parallax=config.stationary_parallax)
    if config.stationary_turn is not None:
        stationary = _replace(stationary, max_motion=config.stationary_turn)
    return main(run_dir, mode=config.mode, stride=config.stride, max_size=config.max_size,
                sfm_options=_replace(sfm, **changes), stationary_options=stationary, keep_database=config.keep_database,
                features=config.features, track_options=tracking, track_sfm_options=track_sfm, verbose=verbose,
                config=config)


def run(args: argparse.Namespace) -> int:
    run_stage(config_from_args(Config, args), args.run, verbose=getattr(args, "verbose", False))
    return 0
