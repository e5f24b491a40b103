"""Structure from motion with pycolmap: SIFT features, sequential matching, incremental mapping.

The one module that drives COLMAP. It reads images from a folder, writes
COLMAP's database and model into a work folder, and returns poses and
intrinsics already converted to this project's conventions
(:func:`artraj.sfm.conventions.colmap_to_artraj`).

COLMAP's own log goes through glog; it is kept to errors unless
``verbose``. Progress is shown by tqdm bars per step (features in chunks of
images, matching in chunks of image pairs, mapping per registered image).
"""

from __future__ import annotations

import logging
import shutil
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from artraj.core.camera import Intrinsics

from .colmap_log import run_logged
from .conventions import MODELS, artraj_to_colmap, colmap_to_artraj

log = logging.getLogger(__name__)


class SfmFailure(RuntimeError):
    """Structure from motion could not produce a model; the message says why."""


@dataclass(frozen=True, kw_only=True)
class SfmOptions:
    """What COLMAP is asked to do; defaults suit a video of a static scene at about 960x540."""

    # features
    max_num_features: int = 1024  # (up to ~1.5x as many keypoints: SIFT gives some two orientations)
    max_image_size: int = 1600  # longer side in pixels SIFT works at (COLMAP rescales keypoints back)
    first_octave: int = 0  # COLMAP's default -1 doubles the image first: 2.7x the time, for small images
    min_features: int = 100  # median keypoints per image below this: too little texture
    # matching
    overlap: int = 4  # each image is matched with this many successors ...
    quadratic_overlap: bool = True  # ... and with the successors 2^k frames away
    loop_detection: bool = False
    vocab_tree_path: Path | None = None  # needed for loop detection (a COLMAP vocabulary tree file)
    # mapping and camera
    camera_model: str = "SIMPLE_RADIAL"  # when the intrinsics are estimated
    focal_length_factor: float = 1.2  # prior focal length = factor * max(width, height) without metadata
    refine_intrinsics: bool = False  # when given: refine them in bundle adjustment (default: fixed)
    init_min_tri_angle_deg: float = 8.0  # COLMAP's default 16 is for photo collections, not videos
    ba_global_ratio: float = 1.4  # a global bundle adjustment each time the model grows by this factor
    ba_local_max_iterations: int = 15  # video frames start next to their optimum: few iterations suffice
    ba_local_max_refinements: int = 2  # local BA repeated after filtering outliers (COLMAP's default)
    ba_global_max_iterations: int = 30
    ba_global_max_refinements: int = 2
    num_threads: int = -1
    seed: int = 0
    pairs_per_step: int = 60  # matching progress granularity


@dataclass(frozen=True)
class SfmResult:
    """Poses of the images asked for (in that order) and the shared camera.

    Attributes:
        T_cam_world: (N, 4, 4); NaN for images COLMAP did not register.
        intrinsics: the shared camera, OpenCV convention, at the requested image size.
        keypoints: (N,) SIFT keypoints per image (outside the mask).
        mean_reprojection_error_px, mean_track_length, num_points3D: of the kept model.
        model_sizes: registered images of every model COLMAP made, largest first.
        seconds: time per step.
    """

    T_cam_world: np.ndarray
    intrinsics: Intrinsics
    keypoints: np.ndarray
    mean_reprojection_error_px: float
    mean_track_length: float
    num_points3D: int
    model_sizes: list[int]
    seconds: dict[str, float] = field(default_factory=dict)
    keyframes: np.ndarray | None = None  # frame indices COLMAP mapped (track front end); None: all
    inliers: np.ndarray | None = None  # (N,) 2D-3D inliers of each frame's pose (track front end)

    @property
    def registered(self) -> np.ndarray:
        return np.all(np.isfinite(self.T_cam_world.reshape(len(self.T_cam_world), -1)), axis=1)


def set_colmap_logging(verbose: bool) -> None:
    """COLMAP's glog output: everything if verbose, else errors only."""
    import pycolmap

    pycolmap.logging.logtostderr = True
    pycolmap.logging.minloglevel = 0 if verbose else 2
    pycolmap.logging.stderrthreshold = 0 if verbose else 2


def reconstruct(
    image_dir: Path,
    image_names: Sequence[str],
    work_dir: Path,
    *,
    mask_dir: Path | None = None,
    intrinsics: Intrinsics | None = None,
    image_size: tuple[int, int] | None = None,
    options: SfmOptions = SfmOptions(),
    verbose: bool = False,
    progress: bool | None = None,
) -> SfmResult:
    """Run SfM on ``image_dir/<name>`` for every name; write ``work_dir/database.db`` and ``work_dir/model/``.

    Args:
        image_names: images in video order (sequential matching follows it).
        mask_dir: COLMAP masks, ``mask_dir/<name>.png``, 0 where no features may be taken.
        intrinsics: known intrinsics at ``image_size`` (fixed unless
            ``options.refine_intrinsics``); None: estimated, one camera shared by all images.
        image_size: (width, height) of the intrinsics in and out (e.g. the
            keypoints' resolution); None: the images' own size.
        progress: tqdm bars (None: only on a terminal).

    Raises:
        SfmFailure: too few features, or no model.
    """
    import pycolmap

    set_colmap_logging(verbose)
    if options.camera_model not in MODELS:
        raise ValueError(f"camera model {options.camera_model!r}, expected one of {', '.join(MODELS)}")
    work_dir.mkdir(parents=True, exist_ok=True)
    db_path = work_dir / "database.db"
    db_path.unlink(missing_ok=True)
    seconds: dict[str, float] = {}
    device = pycolmap.Device.cpu
    disable = None if progress is None else not progress

    t0, c0 = time.perf_counter(), time.process_time()
    reader = pycolmap.ImageReaderOptions()
    if mask_dir is not None:
        reader.mask_path = str(mask_dir)
    first = str(image_dir / image_names[0])
    width, height = _image_size(first)
    if intrinsics is not None:
        model, params = artraj_to_colmap(intrinsics, image_size=(width, height))
        reader.camera_model = model
        reader.camera_params = ",".join(f"{v:.17g}" for v in params)
    else:
        reader.camera_model = options.camera_model
        reader.default_focal_length_factor = options.focal_length_factor
    extraction = pycolmap.FeatureExtractionOptions()
    extraction.num_threads = options.num_threads
    extraction.max_image_size = options.max_image_size
    extraction.sift.max_num_features = options.max_num_features
    extraction.sift.first_octave = options.first_octave
    names = list(image_names)
    with tqdm(total=len(names), desc="features", unit="img", disable=disable) as bar:
        for i in range(0, len(names), 10):
            chunk = names[i:i + 10]
            pycolmap.extract_features(db_path, image_dir, image_names=chunk, camera_mode=pycolmap.CameraMode.SINGLE,
                                      reader_options=reader, extraction_options=extraction, device=device)
            if i == 0:  # later chunks join the first chunk's camera: one camera for the video
                with _open(db_path) as db:
                    reader.existing_camera_id = db.read_all_cameras()[0].camera_id
            bar.update(len(chunk))
    with _open(db_path) as db:
        ids = {im.name: im.image_id for im in db.read_all_images()}
        missing = [n for n in names if n not in ids]
        if missing:
            raise SfmFailure(f"COLMAP could not read {len(missing)} image(s), the first {missing[0]}")
        keypoints = np.array([db.num_keypoints_for_image(ids[n]) for n in names])
        if db.num_cameras() != 1:
            raise SfmFailure(f"expected one shared camera, the database has {db.num_cameras()}")
    seconds["features"], seconds["features_cpu"] = time.perf_counter() - t0, time.process_time() - c0
    if np.median(keypoints) < options.min_features:
        worst = names[int(np.argmin(keypoints))]
        raise SfmFailure(f"too few features: median {np.median(keypoints):.0f} SIFT keypoints per frame outside "
                         f"the person mask (fewest: {keypoints.min()} in {worst}), expected at least "
                         f"{options.min_features}; the static scene needs more texture")

    t0, c0 = time.perf_counter(), time.process_time()
    _match(db_path, work_dir, names, options, disable)
    seconds["matching"], seconds["matching_cpu"] = time.perf_counter() - t0, time.process_time() - c0

    t0, c0 = time.perf_counter(), time.process_time()
    models_dir = work_dir / "models"
    shutil.rmtree(models_dir, ignore_errors=True)
    models_dir.mkdir()
    mapping = _mapping_options(options, intrinsics is not None)
    def mapper(stderr):
        with tqdm(total=len(names), desc="mapping", unit="img", disable=disable, file=stderr) as bar:
            return pycolmap.incremental_mapping(db_path, image_dir, models_dir, options=mapping,
                                                initial_image_pair_callback=lambda: bar.update(2),
                                                next_image_callback=lambda: bar.update(1))

    recs, ba = run_logged(mapper, verbose)
    seconds["mapping"], seconds["mapping_cpu"] = time.perf_counter() - t0 - ba, time.process_time() - c0
    seconds["bundle_adjustment"] = ba  # the mapper's global ones; its local ones are in "mapping"
    if not recs:
        raise SfmFailure("COLMAP built no model: no two frames could start a reconstruction "
                         "(too little camera motion, texture or overlap)")
    ranked = sorted(recs.values(), key=lambda r: r.num_reg_images(), reverse=True)
    rec = ranked[0]
    shutil.rmtree(models_dir)
    model_dir = work_dir / "model"
    shutil.rmtree(model_dir, ignore_errors=True)
    model_dir.mkdir()
    rec.write(model_dir)
    return _convert(rec, names, keypoints, image_size, [r.num_reg_images() for r in ranked], seconds)


def _match(db_path: Path, work_dir: Path, names: list[str], options: SfmOptions, disable: bool | None) -> None:
    """Sequential pairs (COLMAP's own generator, with its loop detection if asked), matched in chunks."""
    import pycolmap

    pairing = pycolmap.SequentialPairingOptions()
    pairing.overlap = options.overlap
    pairing.quadratic_overlap = options.quadratic_overlap
    if options.loop_detection:
        if options.vocab_tree_path is None:
            raise ValueError("loop detection needs a COLMAP vocabulary tree file (vocab_tree_path)")
        pairing.loop_detection = True
        pairing.vocab_tree_path = str(options.vocab_tree_path)
    pairing.num_threads = options.num_threads
    with _open(db_path) as db:
        id_to_name = {im.image_id: im.name for im in db.read_all_images()}
        pairs = pycolmap.SequentialPairGenerator(pairing, db).all_pairs()
    matching = pycolmap.FeatureMatchingOptions()
    matching.num_threads = options.num_threads
    pairs_file = work_dir / "pairs.txt"
    step = max(1, options.pairs_per_step)
    with tqdm(total=len(pairs), desc="matching", unit="pair", disable=disable) as bar:
        for i in range(0, len(pairs), step):
            chunk = pairs[i:i + step]
            pairs_file.write_text("".join(f"{id_to_name[a]} {id_to_name[b]}\n" for a, b in chunk))
            imported = pycolmap.ImportedPairingOptions()
            imported.match_list_path = str(pairs_file)
            pycolmap.match_image_pairs(db_path, matching_options=matching, pairing_options=imported,
                                       device=pycolmap.Device.cpu)
            bar.update(len(chunk))


def _mapping_options(options: SfmOptions, intrinsics_given: bool):
    import pycolmap

    m = pycolmap.IncrementalPipelineOptions()
    m.num_threads = options.num_threads
    m.random_seed = options.seed
    m.mapper.random_seed = options.seed
    m.extract_colors = False
    m.mapper.init_min_tri_angle = options.init_min_tri_angle_deg
    m.ba_global_frames_ratio = options.ba_global_ratio
    m.ba_global_points_ratio = options.ba_global_ratio
    m.ba_local_max_num_iterations = options.ba_local_max_iterations
    m.ba_local_max_refinements = options.ba_local_max_refinements
    m.ba_global_max_num_iterations = options.ba_global_max_iterations
    m.ba_global_max_refinements = options.ba_global_max_refinements
    if intrinsics_given and not options.refine_intrinsics:
        m.ba_refine_focal_length = False
        m.ba_refine_principal_point = False
        m.ba_refine_extra_params = False
        m.mapper.abs_pose_refine_focal_length = False
        m.mapper.abs_pose_refine_extra_params = False
    return m


def _convert(rec, names: list[str], keypoints: np.ndarray, image_size: tuple[int, int] | None,
             model_sizes: list[int], seconds: dict[str, float], M: np.ndarray | None = None) -> SfmResult:
    """The kept model in this project's conventions, one pose per name (NaN if unregistered).

    ``M``: (N, 3, 4) COLMAP cam_from_world per name, if not the model's own images' poses.
    """
    if M is None:
        M = np.full((len(names), 3, 4), np.nan)
        for i, name in enumerate(names):
            image = rec.find_image_with_name(name)
            if image is not None and image.has_pose:
                M[i] = image.cam_from_world().matrix()
    cams = list(rec.cameras.values())
    if len(cams) != 1:
        raise SfmFailure(f"expected one shared camera in the model, found {len(cams)}")
    cam = cams[0]
    T, intr = colmap_to_artraj(M, cam.model_name, np.asarray(cam.params), cam.width, cam.height, image_size)
    return SfmResult(T, intr, keypoints, float(rec.compute_mean_reprojection_error()),
                     float(rec.compute_mean_track_length()), int(rec.num_points3D()), model_sizes, seconds)


def _image_size(path: str) -> tuple[int, int]:
    import cv2

    img = cv2.imread(path, cv2.IMREAD_UNCHANGED)
    if img is None:
        raise SfmFailure(f"{path}: not a readable image")
    return img.shape[1], img.shape[0]


class _open:
    """``with _open(path) as db``: a COLMAP database closed on exit."""

    def __init__(self, path: Path) -> None:
        import pycolmap

        self.db = pycolmap.Database.open(path)

    def __enter__(self):
        return self.db

    def __exit__(self, *exc) -> None:
        self.db.close()


def scene_points(sfm_dir: Path) -> np.ndarray | None:
    """(N, 3) points, in the cameras' world and units, of the largest COLMAP model under ``sfm_dir``.

    None when there is no folder or no readable model. An unreadable model is
    skipped with a warning, not an error: its points only serve the root
    stage's floor, a cross-check of the scale.
    """
    sfm_dir = Path(sfm_dir)
    if not sfm_dir.is_dir():
        return None
    try:
        import pycolmap
    except ImportError as e:
        log.warning("%s: pycolmap is not installed (%s); no floor from the models", sfm_dir, e)
        return None
    dirs = sorted({p.parent for p in sfm_dir.rglob("points3D.*") if p.suffix in (".bin", ".txt")})
    best = None
    for d in dirs:
        try:
            rec = pycolmap.Reconstruction(str(d))
        except Exception as e:  # pycolmap raises plain RuntimeErrors (and others) for a broken model
            log.warning("%s: cannot read the COLMAP model (%s); no floor from it", d, e)
            continue
        pts = np.array([p.xyz for p in rec.points3D.values()], dtype=float).reshape(-1, 3)
        if best is None or len(pts) > len(best):
            best = pts
    return best
