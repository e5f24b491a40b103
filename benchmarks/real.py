"""The development check on real video (issue 18, item 5): Pose2Sim's four calibrated views.

Data: ``../shared/data/real/pose2sim_demo_multiperson/`` (four synchronised
1088 x 1920 videos at 60 fps, 100 frames, and their Qualisys calibration;
its README). The person of interest is the man on the treadmill (turquoise
cap); a woman stands close to him and a third person is in cam01's
background.

1. **Detection** in every view. With the detect stage (``artraj.pipeline.detect``):
   ``artraj detect DIR --person X,Y`` with X,Y a pixel on the man in the
   first frame (:data:`PERSON_PX`). Without it (or ``--detector mediapipe``):
   MediaPipe's legacy Pose (``model_complexity=1``, tracking mode) on a fixed
   crop around the man (:data:`CROP_BOX`), whose first frame is greyed outside
   a tighter box (:data:`FIRST_FRAME_BOX`) so that MediaPipe starts on him and
   then follows him; keypoints are translated back to the full frame. Both
   give artraj15 keypoints with the detector's scores.
2. **Reference**: the man's artraj15 joints triangulated from the four views
   (``artraj.pipeline.pose2sim``): views whose whole body is mirrored in a frame are
   flipped back (MediaPipe mirrors cam02 for about 20 frames), then every
   joint is triangulated by weighted DLT from the largest subset of views that
   reproject within 15 px, keypoints scoring below 0.3 left out, at least two
   views (the demo's own ``Config.toml``: ``reproj_error_threshold_triangulation
   = 15``, ``likelihood_threshold_triangulation = 0.3``,
   ``min_cameras_for_triangulation = 2``).
3. **Monocular runs**: per view, an input folder with the view's video, its
   ``intrinsics.json`` from the calibration and the view's ``keypoints2d.json``,
   run by ``artraj run INPUT --out RUN`` in a child process (default
   configuration; the subject's height is not given).
4. **Scores** against the reference, all 15 joints, in mm: PA-MPJPE (one
   similarity per frame) and WA-MPJPE (one similarity for the whole
   sequence), both by :func:`artraj.core.metrics.umeyama` (:func:`artraj.core.metrics.pa_mpjpe`, :func:`~artraj.core.metrics.w_mpjpe`); side by side with the
   trivial answer, the reference's own mean pose (pelvis-centred, each frame
   rotated onto it, averaged: a generalised Procrustes mean) held constant over
   the sequence and scored the same way, on the same frames and joints.

Without the data (a fresh clone without ``../shared``) or without MediaPipe
the check is skipped with a message.

    python -m benchmarks real [--quick] [--views cam01,cam02] [--detector auto|artraj|mediapipe]
                              [--keep DIR]
"""

from __future__ import annotations

import importlib.util
import shutil
import subprocess
import sys
import tempfile
import time
import warnings
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from artraj.core.metrics import pa_mpjpe, w_mpjpe
from artraj.core.skeleton import JOINTS, PARENTS
from artraj.core.tracks import Keypoints2D
from artraj.pipeline.limbs import DEPTH_WEIGHT as LIMBS_DEPTH_WEIGHT

from .output import Output
from .registry import Settings

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT.parent / "shared" / "data" / "real" / "pose2sim_demo_multiperson"
VIEWS = ("cam01", "cam02", "cam03", "cam04")
#: --quick reconstructs one view (the reference still needs all four): cam02, the man seen from the front
QUICK_VIEWS = ("cam02",)
#: a pixel on the man's torso in frame 0 of each view (the midpoint of MediaPipe's shoulders and hips)
PERSON_PX = {"cam01": (435, 620), "cam02": (570, 645), "cam03": (655, 760), "cam04": (340, 850)}
#: (x0, y0, x1, y1) pixels: the crop the MediaPipe fallback runs on, found by hand to hold the man
#: over the 100 frames (his keypoints span x 110-870, y 375-1400 across the views)
CROP_BOX = {"cam01": (0, 200, 1000, 1500), "cam02": (100, 250, 1000, 1400),
            "cam03": (80, 250, 1000, 1500), "cam04": (30, 250, 1000, 1600)}
#: (x0, y0, x1, y1): the first frame is greyed outside this box, which holds the man and not the woman
FIRST_FRAME_BOX = {"cam01": (120, 220, 700, 1300), "cam02": (280, 280, 900, 1250),
                   "cam03": (380, 300, 1088, 1450), "cam04": (30, 350, 820, 1550)}
SCORE_THRESHOLD = 0.3
MAX_ERROR_PX = 15.0
#: a reference joint whose bone to its parent is off the bone's median length by more than this fraction
#: is left out (two views always nearly agree, even on the wrong point)
MAX_BONE_DEVIATION = 0.25
#: frames whose per-frame alignment uses fewer joints than this are left out of PA-MPJPE
MIN_JOINTS_PA = 6
#: the limb stage's --depth-weight in the depth-hint column: its default where the keypoints carry depths
DEPTH_WEIGHT = LIMBS_DEPTH_WEIGHT
SECTION_TITLE = "## 5. Real video: Pose2Sim's four calibrated views"
DEV_TITLE = "## Real video, the development clip (settings are chosen here)"


@dataclass(frozen=True)
class Dataset:
    """A Pose2Sim demo folder: its calibration, the videos/camNN.mp4 of :data:`VIEWS`, and how to find the
    person of interest (a pixel on them in the first frame per view; None: the detector's most prominent
    person, for a clip where that is them)."""

    name: str
    calibration: Path
    videos: Path
    person_px: dict | None
    dev: bool = False

    def video(self, view: str) -> Path:
        return self.videos / f"{view}.mp4"


def report_dataset() -> Dataset:
    """The report clip: Pose2Sim's multi-person demo in :data:`DATA`, the man on the treadmill."""
    return Dataset("Pose2Sim's multi-person demo", DATA / "Calib.qca.txt", DATA / "videos", PERSON_PX)


def dev_dataset(folder: Path) -> Dataset:
    """The development clip: a Pose2Sim single-person demo folder (``Pose2Sim/Demo_SinglePerson`` of
    perfanalytics/pose2sim: ``calibration/Calib.qca.txt`` and ``videos/``). The man on the treadmill is the
    detector's most prominent person there (a woman stands well behind him)."""
    folder = Path(folder)
    calib = next((c for c in (folder / "calibration" / "Calib.qca.txt", folder / "Calib.qca.txt") if c.is_file()),
                 folder / "calibration" / "Calib.qca.txt")
    return Dataset(f"{folder.name} (development clip)", calib, folder / "videos", None, dev=True)


def skip_reason(data: Dataset | None = None) -> str | None:
    """Why the check cannot run here, or None."""
    data = data or report_dataset()
    if not data.calibration.is_file() or not all(data.video(v).is_file() for v in VIEWS):
        folder = data.calibration.parent
        return f"the data is absent ({folder.relative_to(ROOT.parent) if folder.is_relative_to(ROOT.parent) else folder} " \
               "with Calib.qca.txt and videos/cam01.mp4 ... cam04.mp4)"
    if importlib.util.find_spec("mediapipe") is None and importlib.util.find_spec("artraj.pipeline.detect") is None:
        return "no detector: neither MediaPipe nor the detect stage is installed"
    return None


# --- detection ----------------------------------------------------------------------------------


def detect_mediapipe(video: Path, crop: tuple[int, int, int, int], first_box: tuple[int, int, int, int],
                     max_frames: int | None = None) -> tuple[np.ndarray, float]:
    """MediaPipe Pose (legacy solution, model_complexity 1, tracking) on a fixed crop of every frame.

    Returns (F, 33, 3) ``[x_px, y_px, visibility]`` in the full frame (NaN where nobody was
    found) and the frames per second of the detection.
    """
    import cv2
    import mediapipe as mp

    x0, y0, x1, y1 = crop
    bx0, by0, bx1, by1 = first_box
    cap = cv2.VideoCapture(str(video))
    if not cap.isOpened():
        raise RuntimeError(f"{video}: cannot be opened")
    out = []
    t0 = time.perf_counter()
    with mp.solutions.pose.Pose(static_image_mode=False, model_complexity=1) as pose:
        while max_frames is None or len(out) < max_frames:
            ok, frame = cap.read()
            if not ok:
                break
            if not out:  # start MediaPipe on the man: grey out everything else in the first frame
                grey = np.full_like(frame, 128)
                grey[by0:by1, bx0:bx1] = frame[by0:by1, bx0:bx1]
                frame = grey
            img = np.ascontiguousarray(frame[y0:y1, x0:x1, ::-1])
            h, w = img.shape[:2]
            res = pose.process(img)
            if res.pose_landmarks is None:
                out.append(np.full((33, 3), np.nan))
                continue
            # MediaPipe's x, y are fractions of the crop from its edge; artraj's pixel 0 is the first
            # pixel's centre (artraj/pipeline/keypoints/mediapipe.py)
            out.append(np.array([[lm.x * w - 0.5 + x0, lm.y * h - 0.5 + y0, lm.visibility]
                                 for lm in res.pose_landmarks.landmark]))
    cap.release()
    return np.array(out), len(out) / max(time.perf_counter() - t0, 1e-9)


def keypoints_from_mediapipe(raw: np.ndarray, image_size: tuple[int, int], fps: float) -> Keypoints2D:
    from artraj.pipeline.keypoints.layouts import MEDIAPIPE_33
    from artraj.pipeline.keypoints.mapping import to_artraj15

    k = to_artraj15(MEDIAPIPE_33, raw, threshold=SCORE_THRESHOLD)
    return Keypoints2D(k[..., :2], k[..., 2], image_size, fps)


def detect_with_stage(video: Path, person_px: tuple[int, int] | None, work: Path) -> Keypoints2D:
    """``artraj detect DIR --person X,Y`` (``auto`` where ``person_px`` is None) on a folder holding the video;
    its keypoints2d.json."""
    from artraj.pipeline.formats import read_keypoints2d

    work.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(video, work / f"video{video.suffix}")
    cmd = [sys.executable, "-m", "artraj", "detect", str(work), "--person",
           "auto" if person_px is None else f"{person_px[0]},{person_px[1]}"]
    with open(work.parent / f"{work.name}.log", "w") as log:
        code = subprocess.run(cmd, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT).returncode
    if code != 0:
        tail = (work.parent / f"{work.name}.log").read_text(errors="replace").splitlines()[-3:]
        raise RuntimeError(f"artraj detect exit {code}: {' / '.join(tail)}")
    return read_keypoints2d(work / "keypoints2d.json")


@dataclass(frozen=True)
class ViewDetections:
    view: str
    keypoints: Keypoints2D
    detector: str
    seconds: float

    @property
    def frames_found(self) -> int:
        return int(np.isfinite(self.keypoints.points_px).all(-1).any(-1).sum())


def detect_view(view: str, detector: str, work: Path, fps: float = 60.0,
                data: Dataset | None = None) -> ViewDetections:
    """The view's artraj15 keypoints: ``detector`` is auto (the detect stage if present, else
    MediaPipe here), artraj or mediapipe (on the report clip's crops only)."""
    data = data or report_dataset()
    video = data.video(view)
    t0 = time.perf_counter()
    if detector in ("auto", "artraj") and importlib.util.find_spec("artraj.pipeline.detect") is not None:
        try:
            kp = detect_with_stage(video, None if data.person_px is None else data.person_px[view],
                                   work / f"detect_{view}")
            return ViewDetections(view, kp, "artraj detect", time.perf_counter() - t0)
        except RuntimeError as e:
            if detector == "artraj" or data.dev:
                raise
            print(f"bench_real: {view}: {e}; using MediaPipe here instead", file=sys.stderr)
    elif detector == "artraj":
        raise RuntimeError("--detector artraj: the detect stage (artraj/pipeline/detect.py) is not installed")
    if data.dev:
        raise RuntimeError(f"{data.name}: only the detect stage is set up for it (MediaPipe's crops here are the "
                           "report clip's)")
    raw, _ = detect_mediapipe(video, CROP_BOX[view], FIRST_FRAME_BOX[view])
    kp = keypoints_from_mediapipe(raw, (1088, 1920), fps)
    return ViewDetections(view, kp, "MediaPipe (crop)", time.perf_counter() - t0)


# --- the reference -------------------------------------------------------------------------------


@dataclass(frozen=True)
class Reference:
    """The multi-view reference: points_world (F, 15, 3) m, Qualisys world (z up); used (V, F, 15)
    the views each joint was triangulated from; mirrored (V, F) the views flipped left/right;
    errors_px (V, F, 15) the reprojection error of every detection (NaN where not detected)."""

    points_world: np.ndarray
    used: np.ndarray
    mirrored: np.ndarray
    errors_px: np.ndarray


def build_reference(cameras, detections: list[Keypoints2D]) -> Reference:
    from artraj.pipeline import pose2sim

    P = np.stack([k.points_px for k in detections])
    W = np.stack([np.where(k.scores >= SCORE_THRESHOLD, k.scores, 0.0) for k in detections])
    mirror = pose2sim.mirror_index(JOINTS)
    flip = pose2sim.repair_mirrored_views(cameras, P, W, mirror)
    P = np.where(flip[..., None, None], P[:, :, mirror], P)
    W = np.where(flip[..., None], W[:, :, mirror], W)
    # then one left/right pair at a time (MediaPipe also swaps just the arms or just the legs)
    for j in np.flatnonzero(mirror > np.arange(len(JOINTS))):
        pair = [j, mirror[j]]
        f = pose2sim.repair_mirrored_views(cameras, P[:, :, pair], W[:, :, pair], np.array([1, 0]))
        P[:, :, pair] = np.where(f[..., None, None], P[:, :, pair[::-1]], P[:, :, pair])
        W[:, :, pair] = np.where(f[..., None], W[:, :, pair[::-1]], W[:, :, pair])
    X, used = pose2sim.triangulate_robust(cameras, P, W, max_error_px=MAX_ERROR_PX)
    # two views always nearly agree, even on the wrong point: drop joints whose bone is far off its median
    for j, name in enumerate(JOINTS):
        if PARENTS[name] is not None:
            L = np.linalg.norm(X[:, j] - X[:, JOINTS.index(PARENTS[name])], axis=-1)
            bad = np.abs(L - np.nanmedian(L)) > MAX_BONE_DEVIATION * np.nanmedian(L)
            X[bad, j] = np.nan
            used[:, bad, j] = False
    err = pose2sim.reprojection_errors(cameras, X, P)
    return Reference(X, used, flip, np.where(np.nan_to_num(W) > 0, err, np.nan))


def bone_lengths(X: np.ndarray) -> dict[str, tuple[float, float]]:
    """Per bone (named by its child joint): mean and standard deviation of its length over the frames, m."""
    out = {}
    for j, name in enumerate(JOINTS):
        parent = PARENTS[name]
        if parent is not None:
            L = np.linalg.norm(X[:, j] - X[:, JOINTS.index(parent)], axis=-1)
            out[name] = (float(np.nanmean(L)), float(np.nanstd(L)))
    return out


# --- scores --------------------------------------------------------------------------------------


def mpjpe_mm(est: np.ndarray, ref: np.ndarray, mask: np.ndarray | None = None) -> dict:
    """PA-MPJPE (a similarity per frame) and WA-MPJPE (one for the sequence), mm, all joints.

    Args:
        est, ref: (F, J, 3) metres (any world frames: the alignment takes care of them).
        mask: (F, J) joints to score; default: where both are finite.
    """
    ok = np.isfinite(est).all(-1) & np.isfinite(ref).all(-1)
    if mask is not None:
        ok &= mask
    pa, frames = pa_mpjpe(est, ref, ok, min_joints=MIN_JOINTS_PA)
    return {"pa_mm": 1000 * pa, "wa_mm": 1000 * w_mpjpe(est, ref, ok), "frames_scored": frames,
            "joints_scored": int(ok.sum())}


def mean_pose(X: np.ndarray, iterations: int = 5) -> np.ndarray:
    """(J, 3): the generalised Procrustes mean of the pelvis-centred poses (rotations only, no scale)."""
    from artraj.core.metrics import umeyama

    ok = np.isfinite(X).all(-1).all(-1)
    Y = X[ok] - X[ok, :1]  # the pelvis is joint 0
    M = Y[0]
    for _ in range(iterations):
        aligned = []
        for y in Y:
            _, R, _ = umeyama(y, M)  # the similarity's rotation is the rigid fit's (scale does not change it)
            aligned.append((y - y.mean(0)) @ R.T)
        M = np.mean(aligned, axis=0)
        M = M - M[0]
    return M


# --- the limb stage alone ------------------------------------------------------------------------


def limbs_on_reference(camera, keypoints: Keypoints2D, ref: Reference, fps: float = 60.0,
                       depth_weight: float = DEPTH_WEIGHT) -> dict:
    """The limb stage alone on one view's detections, with the reference's torso and bone lengths and
    the calibrated camera (world up known): PA-/WA-MPJPE per prior. It tells the limb stage's branch
    choice (issue 19) apart from the root stage's torso (issue 20), which the full runs compound."""
    from artraj.core.camera import CameraTrack, Intrinsics
    from artraj.core.limbs import default_options, reconstruct_limbs
    from artraj.core.priors import PriorKind
    from artraj.core.skeleton import TORSO, Skeleton
    from artraj.core.tracks import Motion
    from artraj.pipeline.prior import load_prior

    X = ref.points_world
    F = X.shape[0]
    filled = X.copy()
    for j in range(X.shape[1]):  # the torso's gaps, bridged in time (the limb stage needs it every frame)
        for d in range(3):
            ok = np.isfinite(X[:, j, d])
            if ok.sum() >= 2:
                filled[:, j, d] = np.interp(np.arange(F), np.flatnonzero(ok), X[ok, j, d])
    lengths = np.array([np.nan if PARENTS[n] is None else
                        np.nanmedian(np.linalg.norm(X[:, j] - X[:, JOINTS.index(PARENTS[n])], axis=-1))
                        for j, n in enumerate(JOINTS)])
    K = camera.intrinsics.K
    und = camera.normalised(keypoints.points_px)  # the limb stage's camera is a pinhole
    px = np.stack([und[..., 0] * K[0, 0] + K[0, 1] * und[..., 1] + K[0, 2], und[..., 1] * K[1, 1] + K[1, 2]], -1)
    kp = Keypoints2D(px, keypoints.scores, keypoints.image_size, keypoints.fps, keypoints.joints,
                     keypoints.depth_px).select(JOINTS)
    cams = CameraTrack(Intrinsics(camera.intrinsics.width, camera.intrinsics.height, K),
                       np.broadcast_to(camera.T_cam_world, (F, 4, 4)).copy(), units="m",
                       up_world=np.array([0.0, 0.0, 1.0]))  # Qualisys: z up
    root = Motion(filled, fps, JOINTS, "m", {}).subset(TORSO)
    variants = [("learned", PriorKind.LEARNED, {}), ("anatomical", PriorKind.ANATOMICAL, {})]
    if kp.depth_px is not None and np.isfinite(kp.depth_px).any():
        variants.append(("learned_depth", PriorKind.LEARNED, {"depth_weight": depth_weight}))
    out = {}
    for name, prior, more in variants:
        extra = {"pose_prior": load_prior()} if prior is PriorKind.LEARNED else {}
        est, _ = reconstruct_limbs(cams, kp, root, Skeleton(lengths_m=lengths),
                                   default_options(prior, **extra, **more))
        out[name] = mpjpe_mm(est.positions_world, X)
    return out


# --- the root stage's torso ---------------------------------------------------------------------


def torso_axes(X: np.ndarray, names: tuple[str, ...]) -> np.ndarray:
    """(F, 3, 3) torso frames, columns x (to the subject's left), y (up the spine), z (forward)."""
    g = lambda n: X[:, names.index(n)]  # noqa: E731
    x = g("l_hip") - g("r_hip") + g("l_shoulder") - g("r_shoulder")
    y = g("neck") - g("pelvis")
    with np.errstate(invalid="ignore", divide="ignore"):
        x = x / np.linalg.norm(x, axis=-1, keepdims=True)
        y = y - np.sum(y * x, -1, keepdims=True) * x
        y = y / np.linalg.norm(y, axis=-1, keepdims=True)
    return np.stack([x, y, np.cross(x, y)], -1)


def root_figures(run_dir: Path, camera, ref: Reference) -> dict | None:
    """The root stage's torso against the reference (issue 20): depth error (% of the distance), its
    frame-to-frame jitter (mm), orientation error (degrees; a planar flip is an error over 45), the up
    direction's error (degrees) and where up came from; None when the run has no root.json."""
    from artraj.core.skeleton import TORSO
    from artraj.pipeline.formats import RunFolder, read_cameras, read_root

    run = Path(run_dir)
    cams_path = RunFolder(run).latest_cameras()  # metric: the root stage's
    if not (run / "root.json").is_file() or not cams_path.is_file():
        return None
    root = read_root(run / "root.json")
    cams = read_cameras(cams_path)
    # the monocular world is the camera's at frame 0 (a stationary camera: the identity); the reference in it
    T0 = cams.T_cam_world[0]
    est = root.subset(TORSO).positions_world @ T0[:3, :3].T + T0[:3, 3]
    T = (ref.points_world @ camera.R_cam_world.T + camera.t_cam_world)[:, [JOINTS.index(j) for j in TORSO]]
    with np.errstate(invalid="ignore"):
        depth = np.linalg.norm(est[:, 0], axis=-1) / np.linalg.norm(T[:, 0], axis=-1) - 1
        Ra, Rb = torso_axes(est, TORSO), torso_axes(T, TORSO)
        cos = (np.trace(np.einsum("fji,fjk->fik", Ra, Rb), axis1=1, axis2=2) - 1) / 2
        ang = np.degrees(np.arccos(np.clip(cos, -1, 1)))
    z = np.linalg.norm(est[:, 0], axis=-1)
    up_true = camera.R_cam_world @ np.array([0.0, 0.0, 1.0])  # Qualisys: z up
    up = None if cams.up_world is None else T0[:3, :3] @ cams.up_world
    diag = root.diagnostics
    ok = np.isfinite(ang)
    return {"depth_pct": 100 * float(np.nanmedian(depth)),
            "depth_jitter_mm": 1000 * float(np.nanmedian(np.abs(z[2:] - 2 * z[1:-1] + z[:-2]))),
            "orientation_median_deg": float(np.nanmedian(ang)), "orientation_p90_deg": float(np.nanpercentile(ang, 90)),
            "flipped_frames": int(np.sum(ang[ok] > 45)), "frames": int(ok.sum()),
            "up_deg": None if up is None else float(np.degrees(np.arccos(np.clip(up @ up_true, -1, 1)))),
            "up_source": diag.get("up_source"), "keypoint_definition": diag.get("keypoint_definition")}


# --- one view ----------------------------------------------------------------------------------


def run_view(view: str, camera, detections: ViewDetections, ref: Reference, work: Path, data: Dataset,
             run_set: tuple[str, ...] = ()) -> dict:
    """``artraj run`` on the view alone, scored against the reference and beside the constant pose;
    ``run_set``: ``STAGE.OPTION=VALUE`` overrides passed on as ``--set`` (settings compared on the
    development clip)."""
    from artraj.pipeline.formats import read_motion, write_keypoints2d
    from artraj.pipeline.pose2sim import write_intrinsics_json
    from artraj.pipeline.timings import read_timings

    inp, out = work / f"input_{view}", work / f"run_{view}"
    inp.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(data.video(view), inp / "video.mp4")
    w, h = detections.keypoints.image_size
    cw, ch = camera.intrinsics.width, camera.intrinsics.height
    if (w, h) != (cw, ch) and 0 <= cw - w <= 16 and 0 <= ch - h <= 16:
        # the single-person demo's cam01 and cam02 are calibrated at 1088 columns and encoded at 1080: the
        # encoder's macroblock padding, cut off the far edge (the same K)
        camera = replace(camera, intrinsics=replace(camera.intrinsics, width=w, height=h))
    write_intrinsics_json(inp / "intrinsics.json", camera)
    # both detectors here are MediaPipe's: recorded, so the root stage uses its keypoint definitions
    write_keypoints2d(inp / "keypoints2d.json", detections.keypoints, detector={"backend": "mediapipe"})
    cmd = [sys.executable, "-m", "artraj", "run", str(inp), "--out", str(out)]
    for item in run_set:
        cmd += ["--set", item]
    t0 = time.perf_counter()
    log_path = work / f"run_{view}.log"
    with open(log_path, "w") as log:
        code = subprocess.run(cmd, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT).returncode
    wall = time.perf_counter() - t0
    timings = read_timings(out) if out.exists() else {}
    r = {"view": view, "code": code, "run_s": wall, "detector": detections.detector,
         "detect_s": detections.seconds, "frames": detections.keypoints.n_frames,
         "frames_found": detections.frames_found,
         "mirrored_frames": int(ref.mirrored[VIEWS.index(view)].sum()),
         "stages_s": {k: v["seconds"] for k, v in timings.items()},
         "log_tail": log_path.read_text(errors="replace").splitlines()[-4:]}
    r["root"] = root_figures(out, camera, ref)
    # the report stage needs three.js (make test installs it); the motion is complete once smoothing ran
    if "smooth" not in timings or not (out / "motion.json").is_file():
        return r
    motion = read_motion(out / "motion.json").subset(JOINTS)
    E = motion.positions_world
    T = ref.points_world
    mask = np.isfinite(E).all(-1) & np.isfinite(T).all(-1)
    r["artraj"] = mpjpe_mm(E, T, mask)
    const = np.broadcast_to(mean_pose(T), T.shape)
    r["constant"] = mpjpe_mm(const, T, mask)
    return r


# --- the whole check ------------------------------------------------------------------------------


def measure(quick: bool = False, views: tuple[str, ...] | None = None, detector: str = "auto",
            keep: Path | None = None, data: Dataset | None = None, run_set: tuple[str, ...] = ()) -> dict:
    """Detect, triangulate, reconstruct and score; returns the records behind the table (``data``: the
    report clip by default; ``run_set``: ``--set`` overrides of the runs)."""
    from artraj.pipeline import pose2sim

    data = data or report_dataset()

    reason = skip_reason(data)
    if reason:
        return {"skipped": reason, "quick": quick, "dev": data.dev}
    views = views or (QUICK_VIEWS if quick else VIEWS)
    cameras = pose2sim.read_qca(data.calibration)
    by_name = {c.name: c for c in cameras}
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="artraj-real-") as tmp:
        work = Path(keep) if keep else Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        dets = [detect_view(v, detector, work, data=data) for v in VIEWS]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN slices of joints nobody saw
            ref = build_reference([by_name[v] for v in VIEWS], [d.keypoints for d in dets])
        results = [run_view(v, by_name[v], dets[VIEWS.index(v)], ref, work, data, run_set) for v in views]
        for r in results:
            r["limbs_alone"] = limbs_on_reference(by_name[r["view"]], dets[VIEWS.index(r["view"])].keypoints, ref)
    used = ref.used
    err_used = np.where(used, ref.errors_px, np.nan)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        per_view = {v: {"used_mean_px": float(np.nanmean(err_used[i])),
                        "used_median_px": float(np.nanmedian(err_used[i])),
                        "all_median_px": float(np.nanmedian(ref.errors_px[i])),
                        "used": int(used[i].sum()), "detected": int(np.isfinite(ref.errors_px[i]).sum()),
                        "mirrored_frames": int(ref.mirrored[i].sum()),
                        "frames_found": dets[i].frames_found, "detector": dets[i].detector,
                        "detect_s": dets[i].seconds}
                    for i, v in enumerate(VIEWS)}
    return {"quick": quick, "dev": data.dev, "data": data.name, "frames": int(dets[0].keypoints.n_frames),
            "views": list(views), "detector": detector, "run_set": list(run_set), "reference": {
        "per_view": per_view, "joints_triangulated": float(np.isfinite(ref.points_world).all(-1).mean()),
        "views_per_joint": float(used.sum(0)[np.isfinite(ref.points_world).all(-1)].mean()),
        "bones_m": bone_lengths(ref.points_world)}, "results": results,
        "seconds": time.perf_counter() - t0}


def add_arguments(p) -> None:
    p.add_argument("--views", default=None, help=f"comma-separated views to reconstruct (default {','.join(VIEWS)}; "
                                                 f"with --quick {','.join(QUICK_VIEWS)})")
    p.add_argument("--detector", choices=("auto", "artraj", "mediapipe"), default="auto",
                   help="auto: the detect stage if installed, else MediaPipe on a crop here")
    p.add_argument("--keep", type=Path, default=None, help="keep the input and run folders under this folder")
    p.add_argument("--set", dest="run_set", action="append", default=[], metavar="STAGE.OPTION=VALUE",
                   help="pass an override to every view's `artraj run` (repeatable)")


def _views(settings: Settings) -> tuple[str, ...] | None:
    given = settings.options.get("views")
    if not given:
        return None
    views = tuple(v.strip() for v in given.split(",") if v.strip())
    bad = [v for v in views if v not in VIEWS]
    if bad:
        raise SystemExit(f"--views {given}: unknown {bad}; expected some of {', '.join(VIEWS)}")
    return views


def command_options(settings: Settings) -> list[str]:
    views = _views(settings)
    out = []
    if views and views != (QUICK_VIEWS if settings.quick else VIEWS):
        out.append(f"--views {','.join(views)}")
    if settings.options.get("detector", "auto") != "auto":
        out.append(f"--detector {settings.options['detector']}")
    out += [f"--set {item}" for item in settings.options.get("run_set") or ()]
    return out


def compute(settings: Settings, out: Output, data: Dataset | None = None) -> dict:
    """Detect, triangulate, reconstruct and score (``settings.seed`` is unused: nothing here is random;
    ``data``: the report clip by default)."""
    return measure(settings.quick, _views(settings), settings.options.get("detector", "auto"),
                   settings.options.get("keep"), data, tuple(settings.options.get("run_set") or ()))


def render(data: dict, command: str, out: Output | None = None) -> str:
    """The section's Markdown: the reference's quality, then the per-view table and a discussion."""
    dev = data.get("dev", False)
    lines = [DEV_TITLE if dev else SECTION_TITLE, ""]
    if "skipped" in data:
        lines += [f"Command: `{command}`. Skipped: {data['skipped']}.", "",
                  "**What it shows.** Nothing on this machine: the check needs Pose2Sim's demo videos "
                  + ("in the folder given by `--data` (see `benchmarks/real_dev.py`)." if dev else
                     f"in `{DATA.name}` under `../shared/data/real/` (see `benchmarks/real.py`)."), "",
                  "**Where it fails.** Not run.", ""]
        return "\n".join(lines)
    ref = data["reference"]
    quick_note = (f" `--quick` reconstructs {', '.join(QUICK_VIEWS)} alone (the reference still uses all four "
                  "views)." if data["quick"] else "")
    lines += [
        f"Command: `{command}`.{quick_note} Data: "
        + (f"{data['data']}: four synchronised calibrated videos, {data.get('frames', '?')} frames, the man on "
           "the treadmill alone in front; settings are chosen here, not a result. " if dev else
           "Pose2Sim's multi-person demo (four synchronised calibrated 1088 x 1920 videos, 60 fps, 100 frames; "
           "the man on the treadmill). ")
        + "Detection per view: "
        + ", ".join(sorted({p['detector'] for p in ref['per_view'].values()}))
        + f". Reference: weighted DLT from the largest subset of views reprojecting within {MAX_ERROR_PX:.0f} px, "
        f"scores >= {SCORE_THRESHOLD}, at least 2 views, whole-body left/right mirrors of a view undone first "
        "(`artraj/pipeline/pose2sim.py`, `benchmarks/real.py`).",
        "",
        "| view | frames with the man | mirrored frames undone | detections used "
        "| reprojection px (used: mean / median) | all detections: median px |",
        "|---|---|---|---|---|---|",
    ]
    for v, p in ref["per_view"].items():
        lines.append(f"| {v} | {p['frames_found']} | {p['mirrored_frames']} | {p['used']} of {p['detected']} | "
                     f"{p['used_mean_px']:.1f} / {p['used_median_px']:.1f} | {p['all_median_px']:.1f} |")
    bones = ref["bones_m"]
    lines += ["", f"{100 * ref['joints_triangulated']:.1f}% of the joints triangulated, from "
              f"{ref['views_per_joint']:.2f} views on average. Bone lengths of the reference (mean +- sd over the "
              "frames, cm): " + ", ".join(f"{n} {100 * m:.1f} +- {100 * s:.1f}" for n, (m, s) in bones.items()) + ".",
              "",
              "| view | exit | PA-MPJPE mm | WA-MPJPE mm | constant pose PA-MPJPE mm | constant pose WA-MPJPE mm "
              "| ratio PA / WA | frames scored | detect s | run s |",
              "|---|---|---|---|---|---|---|---|---|---|"]
    for r in data["results"]:
        if "artraj" in r:
            a, c = r["artraj"], r["constant"]
            lines.append(f"| {r['view']} | {r['code']} | {a['pa_mm']:.0f} | {a['wa_mm']:.0f} | {c['pa_mm']:.0f} | "
                         f"{c['wa_mm']:.0f} | {a['pa_mm'] / c['pa_mm']:.2f} / {a['wa_mm'] / c['wa_mm']:.2f} | "
                         f"{a['frames_scored']} of {r['frames']} | {r['detect_s']:.0f} | {r['run_s']:.0f} |")
        else:
            lines.append(f"| {r['view']} | {r['code']} | - | - | - | - | - | - | {r['detect_s']:.0f} | "
                         f"{r['run_s']:.0f} |")
    lines += ["", "PA-MPJPE: one similarity (Umeyama, with scale) per frame; WA-MPJPE: one for the whole "
              "sequence; all 15 joints, on the frames and joints both the run and the reference have. The constant "
              "pose is the reference's own generalised-Procrustes mean pose (so it has the right bone lengths and "
              "the average posture: a strong trivial answer), held still. Ratio: artraj over the constant pose "
              "(below 1: better than standing still). The run's exit is non-zero when a stage after smoothing "
              "(the report needs three.js) failed; the motion is scored once smoothing finished.", ""]
    rooted = [r for r in data["results"] if r.get("root")]
    if rooted:
        lines += ["The root stage's torso per view, against the reference's (issue 20): the pelvis's distance from "
                  "the camera (median error, % of the distance; the subject's height is not given, 1.70 m is "
                  "assumed), its frame-to-frame jitter (median absolute second difference; the reference's own is "
                  "7-13 mm), the torso's orientation (median and 90th percentile of the rotation error; flipped: "
                  "frames over 45 degrees off, the planar flip), and the world's up.", "",
                  "| view | depth error | depth jitter mm | orientation median / p90 deg | flipped frames "
                  "| up error deg | up from | keypoints |", "|---|---|---|---|---|---|---|---|"]
        for r in rooted:
            g = r["root"]
            up = "-" if g["up_deg"] is None else f"{g['up_deg']:.1f}"
            lines.append(f"| {r['view']} | {g['depth_pct']:+.1f}% | {g['depth_jitter_mm']:.1f} | "
                         f"{g['orientation_median_deg']:.0f} / {g['orientation_p90_deg']:.0f} | "
                         f"{g['flipped_frames']} of {g['frames']} | {up} | {g['up_source']} | "
                         f"{g['keypoint_definition']} |")
        lines.append("")
    alone = [r for r in data["results"] if "limbs_alone" in r]
    if alone:
        lines += ["The limb stage alone, on the same detections, given the reference's torso and bone lengths and "
                  "the calibrated camera (world up known): what the branch choice does when the torso is right. "
                  "The torso joints are then the reference's own, so these figures flatter; compare the two priors. "
                  "The full runs above add the root stage's torso (its depth, tilt and up).", "",
                  f"The depth-hint column adds MediaPipe's z (`--depth-weight {DEPTH_WEIGHT:g}`, legs and head), "
                  "as the full runs above do by default; the learned prior's column is without it.", "",
                  "| view | learned prior, no hints PA / WA mm | learned + depth hints PA / WA mm "
                  "| anatomical rules PA / WA mm "
                  "| constant pose PA / WA mm |",
                  "|---|---|---|---|---|"]

        def pa_wa(d):
            return "-" if d is None else f"{d['pa_mm']:.0f} / {d['wa_mm']:.0f}"
        for r in alone:
            la = r["limbs_alone"]
            lines.append(f"| {r['view']} | {pa_wa(la['learned'])} | {pa_wa(la.get('learned_depth'))} | "
                         f"{pa_wa(la['anatomical'])} | {pa_wa(r.get('constant'))} |")
        lines.append("")
    for r in data["results"]:
        if "artraj" not in r:
            lines += [f"{r['view']}: no smoothed motion (exit {r['code']}); last lines of its log:", "", "```",
                      *r["log_tail"], "```", ""]
    lines += [_discussion(data), ""]
    return "\n".join(lines)


def _discussion(data: dict) -> str:
    scored = [r for r in data["results"] if "artraj" in r]
    parts = ["**What it shows.** artraj on real detections of real video, each view alone, against a "
             "four-view triangulation of the same detector's keypoints (so the detector's own errors are "
             "partly in the reference too)."]
    if scored:
        better_pa = [r["view"] for r in scored if r["artraj"]["pa_mm"] < r["constant"]["pa_mm"]]
        better_wa = [r["view"] for r in scored if r["artraj"]["wa_mm"] < r["constant"]["wa_mm"]]
        parts.append(f"artraj beats the constant mean pose in PA-MPJPE on {len(better_pa)} of {len(scored)} views"
                     + (f" ({', '.join(better_pa)})" if better_pa else "")
                     + f" and in WA-MPJPE on {len(better_wa)} of {len(scored)}"
                     + (f" ({', '.join(better_wa)})" if better_wa else "") + ".")
    stage = any(p["detector"] == "artraj detect" for p in data["reference"]["per_view"].values())
    swaps = ("the detect stage undoes them, for the runs and the reference alike; the reference undoes what is "
             "left" if stage else "undone for the reference, not in the monocular runs' keypoints")
    occluded = "" if data.get("dev") else "; the woman occludes him in cam03's last frames"
    parts.append("**Where it fails.** The man balances on a treadmill and swings his arms: "
                 "a still camera gives the limbs no parallax, so an elbow or knee mirrored towards or away from the "
                 "camera (a branch error) is not seen by the reprojection; MediaPipe mirrors whole bodies for "
                 "stretches of frames (" + swaps + ")" + occluded + ". The reference itself reprojects within the few-pixel band of the "
                 "detector's noise only on the views it kept per joint: MediaPipe's keypoints disagree between "
                 "views by 10-30 px (hips and shoulders are surface points that move with the viewpoint).")
    return " ".join(parts)
