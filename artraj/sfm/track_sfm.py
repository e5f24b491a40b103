"""Structure from motion on a video's tracks: map the keyframes, then register every other frame.

1. The tracks of :mod:`artraj.sfm.tracks` are written into a COLMAP database as
   keypoints of the keyframes (:mod:`artraj.sfm.keyframes`); two keyframes that
   see the same tracks are a match, verified geometrically by COLMAP.
2. COLMAP maps the keyframes (incremental mapping, or global mapping).
3. Every other frame is registered against that map: its tracks that have
   a 3D point give 2D-3D matches, and COLMAP's absolute pose (P3P in
   LO-RANSAC, then a non-linear refinement) places it.

Pixel positions are OpenCV's (0 at the centre of the top-left pixel) in
:class:`artraj.sfm.tracks.Tracks` and COLMAP's (0.5 there) in the database.
"""

from __future__ import annotations

import shutil
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from artraj.core.camera import Intrinsics

from .colmap import SfmFailure, SfmOptions, SfmResult, _convert, _mapping_options, _open, set_colmap_logging
from .colmap_log import run_logged
from .conventions import artraj_to_colmap
from .keyframes import KeyframeOptions, select_keyframes
from .tracks import Tracks, refine_at_keyframes


@dataclass(frozen=True, kw_only=True)
class TrackSfmOptions:
    """How the keyframes are matched and mapped and the other frames registered."""

    keyframes: KeyframeOptions = field(default_factory=KeyframeOptions)
    overlap: int = 6  # each keyframe is matched with this many following keyframes (if they share tracks)
    min_shared: int = 30  # tracks two keyframes must share to be a pair
    mapper: str = "global"  # GLOMAP inside COLMAP 4, or "incremental" (faster on short clips, drifts more on long ones)
    global_tracks_per_view: int = 500  # global mapper: tracks kept per keyframe (0: all; all: 1.5-2x the mapping time)
    max_error_px: float = 3.0  # absolute pose RANSAC threshold
    min_inliers: int = 30  # 2D-3D inliers for a frame to count as registered
    min_tracks: int = 100  # median tracks per frame below this: too little texture
    refine_keyframes: bool = True  # re-find the keyframes' track positions keyframe to keyframe (less drift)
    sfm: SfmOptions = field(default_factory=SfmOptions)  # camera model, mapping and bundle adjustment settings


def reconstruct_tracks(
    tracks: Tracks,
    image_dir: Path,
    image_names: Sequence[str],
    work_dir: Path,
    *,
    intrinsics: Intrinsics | None = None,
    image_size: tuple[int, int] | None = None,
    options: TrackSfmOptions = TrackSfmOptions(),
    verbose: bool = False,
) -> SfmResult:
    """Poses of every frame from its tracks; writes ``work_dir/database.db`` and ``work_dir/model/`` (the keyframes).

    Args:
        tracks: one entry per name, in video order, at the images' own resolution.
        intrinsics: known intrinsics at ``image_size`` (kept fixed unless
            ``options.sfm.refine_intrinsics``); None: estimated on the keyframes.
        image_size: (width, height) of the intrinsics in and out; None: the images' own size.

    Raises:
        SfmFailure: too few tracks, or no model.
    """
    import pycolmap

    set_colmap_logging(verbose)
    if tracks.n_frames != len(image_names):
        raise ValueError(f"{tracks.n_frames=} but {len(image_names)} image names")
    counts = tracks.counts()
    if np.median(counts) < options.min_tracks:
        worst = image_names[int(np.argmin(counts))]
        raise SfmFailure(f"too little texture: median {np.median(counts):.0f} tracked corners per frame outside "
                         f"the person mask (fewest: {counts.min()} in {worst}), expected at least "
                         f"{options.min_tracks}")
    seconds: dict[str, float] = {}
    work_dir.mkdir(parents=True, exist_ok=True)
    db_path = work_dir / "database.db"
    db_path.unlink(missing_ok=True)

    t0 = time.perf_counter()
    keys = select_keyframes(tracks, options.keyframes)
    if options.refine_keyframes:
        import cv2

        tracks = refine_at_keyframes(tracks, keys, lambda k: cv2.imread(str(image_dir / image_names[k]),
                                                                        cv2.IMREAD_GRAYSCALE))
    pairs = _write_database(db_path, tracks, keys, image_dir, list(image_names), intrinsics, options)
    pairs_file = work_dir / "pairs.txt"
    pairs_file.write_text("".join(f"{image_names[a]} {image_names[b]}\n" for a, b in pairs))
    verify = pycolmap.TwoViewGeometryOptions()
    # tracks that passed the forward-backward check are nearly all inliers: 20 RANSAC trials find the model
    # (COLMAP's minimum of 100 took 2.4x the time on the walk orbit's 183 pairs)
    verify.ransac.min_num_trials, verify.ransac.max_num_trials = 20, 1000
    verify.ransac.random_seed = options.sfm.seed
    pycolmap.verify_matches(db_path, pairs_file, options=verify)
    seconds["matching"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    (rec, model_sizes), ba = run_logged(lambda _: _map(db_path, image_dir, work_dir, intrinsics is not None, options),
                                        verbose)
    seconds["mapping"] = time.perf_counter() - t0 - ba
    seconds["bundle_adjustment"] = ba  # the mapper's global ones; its local ones are in "mapping"

    t0 = time.perf_counter()
    M, inliers = _register_all(rec, tracks, keys, list(image_names), options)
    seconds["registration"] = time.perf_counter() - t0

    model_dir = work_dir / "model"
    shutil.rmtree(model_dir, ignore_errors=True)
    model_dir.mkdir()
    rec.write(model_dir)
    result = _convert(rec, list(image_names), counts, image_size, model_sizes, seconds, M=M)
    return _with_extras(result, keys, inliers)


def _write_database(db_path: Path, tracks: Tracks, keys: np.ndarray, image_dir: Path, names: list[str],
                    intrinsics: Intrinsics | None, options: TrackSfmOptions) -> list[tuple[int, int]]:
    """Keyframes, their tracks as keypoints, and shared tracks as matches; returns the pairs (frame indices)."""
    import pycolmap

    reader = pycolmap.ImageReaderOptions()
    if intrinsics is not None:
        import cv2

        img = cv2.imread(str(image_dir / names[keys[0]]), cv2.IMREAD_UNCHANGED)
        model, params = artraj_to_colmap(intrinsics, image_size=(img.shape[1], img.shape[0]))
        reader.camera_model = model
        reader.camera_params = ",".join(f"{v:.17g}" for v in params)
    else:
        reader.camera_model = options.sfm.camera_model
        reader.default_focal_length_factor = options.sfm.focal_length_factor
    pycolmap.Database.open(db_path).close()  # import_images wants the database to exist
    pycolmap.import_images(db_path, image_dir, camera_mode=pycolmap.CameraMode.SINGLE,
                           image_names=[names[k] for k in keys], options=reader)
    pairs = []
    with _open(db_path) as db:
        ids = {im.name: im.image_id for im in db.read_all_images()}
        for k in keys:
            db.write_keypoints(ids[names[k]], (tracks.xy_px[k] + 0.5).astype(np.float32))
        for i, a in enumerate(keys):
            for b in keys[i + 1:i + 1 + options.overlap]:
                ia, ib = tracks.common(a, b)
                if len(ia) < options.min_shared:
                    continue
                db.write_matches(ids[names[a]], ids[names[b]], np.stack([ia, ib], axis=1).astype(np.uint32))
                pairs.append((int(a), int(b)))
    return pairs


def _map(db_path: Path, image_dir: Path, work_dir: Path, intrinsics_given: bool, options: TrackSfmOptions):
    """COLMAP's model of the keyframes (the largest) and the registered images of every model, largest first."""
    import pycolmap

    models_dir = work_dir / "models"
    shutil.rmtree(models_dir, ignore_errors=True)
    models_dir.mkdir()
    if options.mapper == "global":
        g = pycolmap.GlobalPipelineOptions()
        g.num_threads = options.sfm.num_threads
        g.random_seed = options.sfm.seed
        if options.global_tracks_per_view > 0:
            g.mapper.track_required_tracks_per_view = options.global_tracks_per_view
        if intrinsics_given and not options.sfm.refine_intrinsics:
            ba = g.mapper.bundle_adjustment
            ba.refine_focal_length = ba.refine_principal_point = ba.refine_extra_params = False
        recs = pycolmap.global_mapping(db_path, image_dir, models_dir, options=g)
    elif options.mapper == "incremental":
        recs = pycolmap.incremental_mapping(db_path, image_dir, models_dir,
                                            options=_mapping_options(options.sfm, intrinsics_given))
    else:
        raise ValueError(f"mapper {options.mapper!r}, expected incremental or global")
    shutil.rmtree(models_dir, ignore_errors=True)
    if not recs:
        raise SfmFailure("COLMAP built no model: no two keyframes could start a reconstruction "
                         "(too little camera motion, texture or overlap)")
    ranked = sorted(recs.values(), key=lambda r: r.num_reg_images(), reverse=True)
    return ranked[0], [r.num_reg_images() for r in ranked]


def _register_all(rec, tracks: Tracks, keys: np.ndarray, names: list[str], options: TrackSfmOptions):
    """(F, 3, 4) cam_from_world of every frame (NaN where it fails) and (F,) 2D-3D inliers."""
    import pycolmap

    n_ids = max((int(i.max()) + 1 for i in tracks.ids if len(i)), default=0)
    point_of_track = np.full(n_ids, -1, np.int64)
    for k in keys:
        image = rec.find_image_with_name(names[k])
        if image is None or not image.has_pose:
            continue
        p3d = np.array([p.point3D_id if p.has_point3D() else -1 for p in image.points2D], np.int64)
        has = p3d >= 0
        point_of_track[tracks.ids[k][has]] = p3d[has]
    point_ids = np.array(list(rec.points3D.keys()), np.int64)
    xyz = np.full((int(point_ids.max(initial=-1)) + 1, 3), np.nan)  # indexed by point3D_id
    for i in point_ids:
        xyz[i] = rec.points3D[int(i)].xyz
    camera = next(iter(rec.cameras.values()))
    est = pycolmap.AbsolutePoseEstimationOptions()
    est.ransac.max_error = options.max_error_px
    est.ransac.random_seed = options.sfm.seed
    refine = pycolmap.AbsolutePoseRefinementOptions()
    M = np.full((tracks.n_frames, 3, 4), np.nan)
    inliers = np.zeros(tracks.n_frames, int)
    key_set = set(int(k) for k in keys)
    for f in range(tracks.n_frames):
        if f in key_set:
            image = rec.find_image_with_name(names[f])
            if image is not None and image.has_pose:
                M[f] = image.cam_from_world().matrix()
                inliers[f] = image.num_points3D
                continue
        pid = point_of_track[tracks.ids[f]]
        seen = pid >= 0
        if seen.sum() < options.min_inliers:
            continue
        answer = pycolmap.estimate_and_refine_absolute_pose(tracks.xy_px[f][seen] + 0.5, xyz[pid[seen]], camera,
                                                            est, refine)
        if answer is None or int(answer["num_inliers"]) < options.min_inliers:
            continue
        M[f] = answer["cam_from_world"].matrix()
        inliers[f] = int(answer["num_inliers"])
    return M, inliers


def _with_extras(result: SfmResult, keys: np.ndarray, inliers: np.ndarray) -> SfmResult:
    import dataclasses

    return dataclasses.replace(result, keyframes=keys, inliers=inliers)
