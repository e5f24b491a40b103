"""Synthetic scenes from motion capture: camera paths, projection, noise, gaps.

Everything random goes through an explicit ``numpy.random.Generator``. The
world is the motion capture's: Y-up, metres, shifted so the floor is y = 0 and
the subject's mean ground position is the origin.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

import numpy as np
from scipy.ndimage import gaussian_filter1d
from scipy.spatial.transform import Rotation

from .camera import CameraTrack, Intrinsics, look_at
from .skeleton import JOINTS, TORSO
from .tracks import Keypoints2D, Motion

UP_WORLD = np.array([0.0, 1.0, 0.0])


class CameraKind(StrEnum):
    """Camera paths of the synthetic scenes (distances to the subject)."""

    STATIONARY_NEAR = "stationary_near"  # about 2.5 m, tripod
    STATIONARY_FAR = "stationary_far"  # about 5 m, tripod
    ORBIT90 = "orbit90"  # orbits 90 degrees around the subject at about 4 m
    WALKBY = "walkby"  # translates about 3 m beside the subject, at about 4 m

    @property
    def moving(self) -> bool:
        return self in (CameraKind.ORBIT90, CameraKind.WALKBY)


DISTANCE_M = {
    CameraKind.STATIONARY_NEAR: 2.5,
    CameraKind.STATIONARY_FAR: 5.0,
    CameraKind.ORBIT90: 4.0,
    CameraKind.WALKBY: 4.0,
}


@dataclass(frozen=True, kw_only=True)
class SceneOptions:
    """Options of a synthetic scene; distances in metres, angles in degrees."""

    camera: CameraKind = CameraKind.ORBIT90
    fps: float = 30.0
    n_frames: int | None = 150
    start_frame: int = 0
    width: int = 960
    height: int = 540
    hfov_deg: float | None = None  # None: chosen so the subject stays in view
    camera_height_m: float = 1.5
    jitter: bool = True
    jitter_rot_deg: float = 0.4
    jitter_pos_m: float = 0.01
    noise_px: float = 2.0
    missing: float = 0.05  # fraction of joint observations dropped
    burst_fraction: float = 0.5  # share of the missing ones that come in bursts
    burst_mean_frames: float = 6.0


@dataclass(frozen=True)
class Scene:
    """A synthetic scene: the truth and what a camera and a detector would give."""

    motion: Motion  # truth, all artraj15 joints, world frame
    cameras: CameraTrack  # truth, units "m"
    keypoints: Keypoints2D  # noisy detections with gaps
    options: SceneOptions


def resample(motion: Motion, fps: float, n_frames: int | None = None, start_frame: int = 0) -> Motion:
    """Resample joint positions to ``fps`` by linear interpolation in time.

    Args:
        motion: source motion (F, J, 3) at ``motion.fps``.
        fps: target frame rate.
        n_frames: number of output frames (None: as many as fit).
        start_frame: first output frame, counted at the target rate.
    """
    if fps <= 0:
        raise ValueError(f"{fps=} but expected a positive frame rate")
    t_src = np.arange(motion.n_frames) / motion.fps
    t_end = t_src[-1]
    n_fit = int(np.floor(t_end * fps + 1e-9)) + 1 - start_frame
    n = n_fit if n_frames is None else n_frames
    if n <= 1 or n > n_fit:
        raise ValueError(
            f"the clip holds {n_fit} frames at {fps} fps from frame {start_frame}, {n_frames} were asked for"
        )
    t = (start_frame + np.arange(n)) / fps
    pos = np.empty((n,) + motion.positions_world.shape[1:])
    flat = motion.positions_world.reshape(motion.n_frames, -1)
    for k in range(flat.shape[1]):
        pos.reshape(n, -1)[:, k] = np.interp(t, t_src, flat[:, k])
    return Motion(pos, fps, motion.joints, motion.units, dict(motion.diagnostics))


def ground_motion(motion: Motion) -> Motion:
    """Shift a Y-up motion so the floor is y = 0 and its mean ground position is the origin."""
    X = motion.positions_world.copy()
    ankles = X[:, [motion.joints.index("l_ankle"), motion.joints.index("r_ankle")]]
    floor_y = np.nanpercentile(ankles[..., 1], 2) - 0.07  # ankle joint centres sit ~7 cm above the floor
    pelvis = X[:, motion.joints.index("pelvis")]
    shift = np.array([np.nanmean(pelvis[:, 0]), floor_y, np.nanmean(pelvis[:, 2])])
    return Motion(X - shift, motion.fps, motion.joints, motion.units, dict(motion.diagnostics))


def _travel_frame(pelvis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit ground-plane direction of travel and its horizontal normal."""
    d = pelvis[-1] - pelvis[0]
    d[1] = 0
    if np.linalg.norm(d) < 0.3:  # nearly in place: use the facing-neutral x axis
        d = np.array([1.0, 0, 0])
    d /= np.linalg.norm(d)
    n = np.cross(UP_WORLD, d)
    return d, n


def camera_centers(kind: CameraKind, pelvis: np.ndarray, height_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(F, 3) camera centres and (F, 3) look-at targets for a camera path."""
    F = len(pelvis)
    dist = DISTANCE_M[kind]
    along, side = _travel_frame(pelvis)
    target = gaussian_filter1d(pelvis, sigma=max(F / 10, 1.0), axis=0, mode="nearest")
    target[:, 1] = pelvis[:, 1].mean()
    mid = pelvis.mean(axis=0)
    mid[1] = target[0, 1]
    s = np.linspace(-0.5, 0.5, F)[:, None]
    if kind in (CameraKind.STATIONARY_NEAR, CameraKind.STATIONARY_FAR):
        # 30 degrees off the perpendicular, so that depth changes along the walk
        a = np.radians(30)
        c = mid + dist * (np.cos(a) * side + np.sin(a) * along)
        c[1] = height_m
        return np.repeat(c[None], F, 0), np.repeat(mid[None], F, 0)
    if kind is CameraKind.ORBIT90:
        ang = np.radians(90) * (s[:, 0] + 0.5) - np.radians(45)
        dirs = np.cos(ang)[:, None] * side + np.sin(ang)[:, None] * along
        c = target + dist * dirs
        c[:, 1] = height_m
        return c, target
    if kind is CameraKind.WALKBY:
        c = mid + dist * side + 3.0 * s * along
        c[:, 1] = height_m
        return c, target
    raise ValueError(f"unknown camera kind {kind!r}")


def camera_track(
    kind: CameraKind,
    motion: Motion,
    rng: np.random.Generator,
    options: SceneOptions = SceneOptions(),
) -> CameraTrack:
    """The true camera of a synthetic scene, looking at the subject.

    Hand-held jitter is a smooth random rotation and translation (a random walk
    low-pass filtered over about 0.3 s) added to every pose.
    """
    pelvis = motion.joint("pelvis")
    centers, targets = camera_centers(kind, pelvis, options.camera_height_m)
    F = motion.n_frames
    T = np.stack([look_at(c, t, UP_WORLD) for c, t in zip(centers, targets)])
    if options.jitter:
        sig = 0.3 * options.fps
        rot = gaussian_filter1d(rng.normal(size=(F, 3)), sig, axis=0, mode="nearest")
        rot *= np.radians(options.jitter_rot_deg) / max(rot.std(), 1e-12)
        pos = gaussian_filter1d(rng.normal(size=(F, 3)), sig, axis=0, mode="nearest")
        pos *= options.jitter_pos_m / max(pos.std(), 1e-12)
        dR = Rotation.from_rotvec(rot).as_matrix()
        T[:, :3, :3] = dR @ T[:, :3, :3]
        c = centers + pos
        T[:, :3, 3] = -np.einsum("fij,fj->fi", T[:, :3, :3], c)
    hfov = options.hfov_deg
    if hfov is None:
        hfov = _fov_to_fit(T, motion.positions_world, options.width, options.height)
    intr = Intrinsics.from_fov(options.width, options.height, hfov)
    return CameraTrack(intr, T, units="m", up_world=UP_WORLD.copy())


def _fov_to_fit(T_cam_world: np.ndarray, points_world: np.ndarray, width: int, height: int) -> float:
    """Smallest horizontal FOV (40-100 degrees) that keeps 98% of the joints in view."""
    R, t = T_cam_world[:, None, :3, :3], T_cam_world[:, None, :3, 3]
    Xc = np.einsum("fnij,fnj->fni", R, points_world) + t
    xn = np.abs(Xc[..., :2] / Xc[..., 2:3])
    aspect = height / width
    need = np.maximum(xn[..., 0], xn[..., 1] / aspect)
    half = np.nanpercentile(need, 98) * 1.1
    return float(np.clip(np.degrees(2 * np.arctan(half)), 40.0, 100.0))


def missing_mask(shape: tuple[int, int], rng: np.random.Generator, options: SceneOptions) -> np.ndarray:
    """(F, J) bool, True where a detection is dropped: at random and in bursts."""
    F, J = shape
    p = options.missing
    if p <= 0:
        return np.zeros(shape, bool)
    n_burst = p * options.burst_fraction
    mask = rng.random(shape) < p * (1 - options.burst_fraction)
    # bursts: start with a rate chosen so bursts cover about n_burst of the frames
    start_rate = n_burst / options.burst_mean_frames
    starts = rng.random(shape) < start_rate
    for f, j in zip(*np.nonzero(starts)):
        length = rng.geometric(1.0 / options.burst_mean_frames)
        mask[f : f + length, j] = True
    return mask


def observe(
    motion: Motion, cameras: CameraTrack, rng: np.random.Generator, options: SceneOptions = SceneOptions()
) -> Keypoints2D:
    """What a 2D detector would give: projected joints, Gaussian noise, gaps.

    Points outside the image or behind the camera are dropped (NaN); scores
    fall with the noise drawn for the point.
    """
    uv = cameras.project(motion.positions_world)
    noise = rng.normal(scale=options.noise_px, size=uv.shape)
    uv = uv + noise
    W, H = options.width, options.height
    inside = (uv[..., 0] >= 0) & (uv[..., 0] <= W - 1) & (uv[..., 1] >= 0) & (uv[..., 1] <= H - 1)
    drop = ~inside | missing_mask(uv.shape[:2], rng, options)
    uv[drop] = np.nan
    err = np.linalg.norm(noise, axis=-1) / max(options.noise_px, 1e-9)
    scores = np.clip(1.0 - 0.1 * err - 0.1 * rng.random(err.shape), 0.05, 1.0)
    scores[drop] = np.nan
    return Keypoints2D(uv, scores, (W, H), motion.fps, motion.joints)


def make_scene(motion: Motion, rng: np.random.Generator, options: SceneOptions = SceneOptions()) -> Scene:
    """A complete synthetic scene from an artraj15 motion in metres, Y-up."""
    missing = [j for j in JOINTS if j not in motion.joints]
    if missing:
        raise ValueError(f"the motion lacks artraj15 joints {missing}")
    m = motion.subset(JOINTS)
    m = resample(m, options.fps, options.n_frames, options.start_frame)
    m = ground_motion(m)
    cams = camera_track(options.camera, m, rng, options)
    kp = observe(m, cams, rng, options)
    return Scene(m, cams, kp, options)


def root_motion(motion: Motion) -> Motion:
    """The torso joints (the rigid root part) of a motion, as in root.json."""
    return motion.subset(TORSO)
