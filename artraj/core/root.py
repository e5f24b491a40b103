"""The root part: the torso as a rigid body, aligned to the world, in metres.

Following Park & Sheikh (2011, section 4), the torso (pelvis, hips, neck,
shoulders) is treated as one rigid object seen by the camera:

1. a template of the torso in its own body frame, from the bone lengths or an
   anthropometric table scaled to the subject's height;
2. its pose in every frame by PnP (OpenCV's IPPE for the planar template, both
   solutions kept, the sequence chosen by a Viterbi pass over the frames);
3. a bundle adjustment of the shape and all poses together (scipy's
   ``least_squares`` with a sparse Jacobian and a Huber loss), the shape kept
   near the template by a weak prior, which also fixes the metric scale;
4. the torso in the world: ``X_world(t) = R_c(t)^T X_cam(t) + lambda C(t)``
   where ``R_c``, ``C`` are the camera's rotation and centre in the structure-
   from-motion world and ``lambda`` converts its units to metres. The scale is
   the one that makes the torso's world trajectory best explained by a DCT
   trajectory basis (Park et al., ECCV 2010): a 1-D least-squares problem with
   a closed form, solved for several basis sizes and taken where it is most
   stable. When a floor plane is known, the pelvis height above it gives a
   second, independent estimate;
5. frames where the torso is not seen are filled from the trajectory basis.

Units: lengths in metres, pixels in pixels; rotations as 3x3 matrices.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field, replace

import cv2
import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import lil_matrix
from scipy.spatial.transform import Rotation

from .basis import dct_basis, outside_projector
from .camera import CameraTrack
from .skeleton import DEFAULT_HEIGHT_M, JOINTS, LENGTH_FRACTION_OF_HEIGHT, TORSO, Skeleton, anthropometric_lengths
from .tracks import Keypoints2D, Motion, json_number

log = logging.getLogger(__name__)

#: Torso joints in the order of this module (the rows of a template).
TORSO_JOINTS: tuple[str, ...] = TORSO


@dataclass(frozen=True, kw_only=True)
class RootTuning:
    """The root stage's tuned numbers (how they were set: docs/tuning-log.md, docs/root.md).

    Attributes:
        truncate_sigmas: the planar-flip choice's costs (reprojection, head, knee) are truncated at
            this many sigmas, so one bad keypoint cannot decide a frame.
        knee_ahead_m: how far in front of the pelvis the knee cost looks for the torso's facing in
            the image.
        bridge_gaps_frames: the torso's turn is kept smooth across gaps of up to this many frames.
        inlier_hubers: a residual within this many ``huber_px`` counts for the inlier RMS.
        floor_upright_deg, floor_min_upright_frames: the floor scale uses the frames whose spine is
            within ``floor_upright_deg`` of the floor's normal, when there are at least this many.
        proportions_percentile: the percentile of a bone's foreshortened lengths taken as its length.
        proportions_max_change: fitted proportions further than this from the table are refused.
        shape_max_ratio: a bundle-adjusted torso whose hip or shoulder width or spine is more than this
            times its template's (or less than its inverse) is refused, and the torso fitted again with
            the template's shape (:func:`shape_out_of_range`).
        proportions_facing_deg: the widths are measured on frames facing the camera (or turned away)
            within this angle.
        proportions_min_frames: a length needs this many frames, else the table's.
        facing_max_angle_deg: the diagnostics count frames facing (or turned away) within this angle.
        floor_bins: :func:`find_floor`'s height histogram has this many bins over the height span.
        floor_level_fraction: the floor is the lowest bin with at least this fraction of the fullest.
        floor_band_bins: the plane is fitted to the points within this many bins of that level.
        floor_inlier_bins: a point within this many bins of a plane is its inlier.
        floor_ransac_iterations: RANSAC samples of the floor plane.
        depth_outlier_ratio: a frame whose depth after the bundle adjustment is more than this times
            (or less than its inverse) its neighbours' median (:func:`depth_outliers`) is adjusted
            again from their pose, and left unposed and filled if it is still that far off.
    """

    truncate_sigmas: float = 3.0
    knee_ahead_m: float = 0.2
    bridge_gaps_frames: int = 3
    inlier_hubers: float = 3.0
    floor_upright_deg: float = 25.0
    floor_min_upright_frames: int = 10
    proportions_percentile: float = 90.0
    proportions_max_change: float = 0.25
    shape_max_ratio: float = 1.5
    proportions_facing_deg: float = 45.0
    proportions_min_frames: int = 10
    facing_max_angle_deg: float = 60.0
    floor_bins: int = 60
    floor_level_fraction: float = 0.3
    floor_band_bins: float = 12.0
    floor_inlier_bins: float = 0.5
    floor_ransac_iterations: int = 400
    depth_outlier_ratio: float = 3.0


#: the defaults, for the functions called outside :func:`reconstruct_root`
DEFAULT_ROOT_TUNING = RootTuning()


@dataclass(frozen=True, kw_only=True)
class RootOptions:
    """Options of the root stage.

    Attributes:
        height_m: subject height, for torso lengths not given.
        huber_px: Huber threshold of the reprojection residuals, pixels.
        shape_sigma_m: standard deviation of the weak prior keeping each
            template point near its anthropometric place, metres.
        shape_twist_sigma_m: the prior on the fitted shape's twist, metres: on
            half the difference of the left and right hip's (shoulder's)
            offsets out of the torso's plane (the template's z, its forward
            axis) from the template's.
        min_points: torso keypoints a frame needs for PnP (4).
        turn_sigma_rad: smoothness of the torso's turn, radians per frame.
        accel_sigma_m: smoothness of its position, metres per frame squared;
            off (inf) by default: it would also smooth away the camera's
            fast motion in D, which is what the trajectory-basis scale search
            reads (the exact static and moving-torso cases fail with it).
        scale_basis_sizes: basis sizes K tried in the scale search; None for
            2..max(3, F // 15).
        pelvis_height_fraction: pelvis height above the floor as a fraction of
            the leg length (hip to knee to ankle plus the ankle height) when a
            floor plane is used.
        definition: where the keypoints sit on the body (a key of
            :data:`DEFINITIONS`): "joint-centres" for motion capture and
            synthetic scenes, "mediapipe" or "coco" for detectors.
        head_sigma_m: spread of the head keypoint about its usual place in
            the torso frame, metres.
        fit_proportions: fit the torso's spine and widths to the subject from
            the sequence (:func:`subject_proportions`) where the skeleton does
            not give them. Worth it when ``height_m`` is the subject's own: with
            an assumed height it trades one error for another (from a camera
            above the subject the legs, farther away, also look shorter, and the
            torso comes out too far; docs/root.md), so the root stage turns it
            on only for a given height.
        knee_sigma_m: how far, in metres, a knee may seem bent backwards
            (detector noise, a straight leg) before the torso's facing that
            implies it is penalised in the choice of the planar-flip solution.
        stationary_accel_sigma_m: ``accel_sigma_m`` for a stationary camera,
            where the torso's offset from the camera is its world position and
            smoothing it cannot touch the camera's path: the depth then no
            longer follows each frame's foreshortening (docs/root.md).
        rigid_sigma_m: spread of the torso keypoints about the rigid template,
            metres, on top of one pixel of detector noise: 0 for motion
            capture's joint centres, a few centimetres for a detector's.
        lean_weight: weight of the learned prior on the torso's forward or
            backward lean from the world's up
            (:meth:`artraj.core.pose_prior.PosePrior.nll_torso_up` of the up's
            projection on the torso's sagittal plane, :func:`sagittal_up`), used
            where the up is known and a prior is given: its negative log
            likelihood times this in the planar-flip choice and the bundle
            adjustment. Seen from the front, a torso leaning towards the camera
            and one leaning away project alike; people stand upright more often
            than they lean back. 0 turns it off.
        depth_turn_sigma_m: where the keypoints carry the detector's depths
            (``Keypoints2D.depth_px``, MediaPipe's ``z``) and PnP's start has
            the camera in front of the torso within ``depth_turn_max_deg`` of
            its facing (the turn about the spine), the template's left hip
            (shoulder) less its right one, posed, is held to the detector's
            depth difference over this many metres. Seen from the front a
            turn of 12 degrees shortens the torso's widths by 2%, within a
            detector's noise, while it puts the two sides' depths 7 cm apart.
            The template's pair, not the fitted shape's: the rows turn the
            torso and do not reshape it. Not read from the back (there a first
            version turned one real view worse). inf turns it off.
        depth_turn_scales: the detector's depth differences (pixels, at the
            pelvis's distance) over the true ones, for the hips and the
            shoulders (MediaPipe's ``z`` is about 5 and 3.5 times too deep
            there: the least-squares slopes on the real development clip).
    """

    height_m: float = DEFAULT_HEIGHT_M
    huber_px: float = 3.0
    shape_sigma_m: float = 0.03
    shape_twist_sigma_m: float = 0.01
    min_points: int = 4
    turn_sigma_rad: float = 0.05
    accel_sigma_m: float = float("inf")
    scale_basis_sizes: tuple[int, ...] | None = None
    pelvis_height_fraction: float = 0.95
    definition: str = "joint-centres"
    head_sigma_m: float = 0.06
    rigid_sigma_m: float = 0.0
    knee_sigma_m: float = 0.03
    fit_proportions: bool = True
    stationary_accel_sigma_m: float = 0.01
    lean_weight: float = 1.0
    depth_turn_sigma_m: float = 0.025
    depth_turn_max_deg: float = 15.0
    depth_turn_scales: tuple[float, float] = (0.185, 0.29)
    tuning: RootTuning = field(default_factory=RootTuning)


@dataclass(frozen=True)
class KeypointDefinition:
    """Where a keypoint source puts the torso's points and the head, as fractions of the height.

    A 2D detector does not mark motion capture's joint centres: MediaPipe's
    hips sit wider and higher, and its "head" is the nose. The torso template
    (and so the torso's depth and turn) follows the source's own definition.

    Attributes:
        name: "joint-centres" (motion capture, synthetic scenes), "mediapipe"
            or "coco".
        hip_half, shoulder_half: half the hip and shoulder widths.
        spine: pelvis (mid-hips) to neck (mid-shoulders).
        head: the head keypoint from the neck in the body frame (x to the
            subject's left, y up the spine, z forward).
    """

    name: str
    hip_half: float
    shoulder_half: float
    spine: float
    head: tuple[float, float, float]


#: Motion capture's joint centres: the anthropometric table of artraj.core.skeleton; the head joint sits
#: about on the spine's line (CMU rigs put it 0-0.11 m forward, measured on the shipped clips).
JOINT_CENTRES = KeypointDefinition("joint-centres", LENGTH_FRACTION_OF_HEIGHT["l_hip"],
                                   LENGTH_FRACTION_OF_HEIGHT["l_shoulder"], LENGTH_FRACTION_OF_HEIGHT["neck"],
                                   (0.0, LENGTH_FRACTION_OF_HEIGHT["head"], 0.012))
#: MediaPipe BlazePose's own 3D landmarks (its ``pose_world_landmarks``, GHUM-based, metres) on the
#: 400 frames of Pose2Sim's single-person demo (docs/root.md), in units of its leg length (hip to knee
#: to ankle) taken as 0.491 of the height, as in the anthropometric table. Its spine is 23% longer
#: than the joint centres' and its hips 31% wider; the nose is 0.18 m in front of the shoulders.
MEDIAPIPE = KeypointDefinition("mediapipe", 0.0657, 0.1093, 0.3249, (0.0, 0.087, 0.116))
#: COCO-style detectors (RTMPose, OpenPose): not measured; their hips and shoulders are marked on the
#: body's outline like MediaPipe's, so MediaPipe's table stands in, with the nose as the head.
COCO = KeypointDefinition("coco", MEDIAPIPE.hip_half, MEDIAPIPE.shoulder_half, MEDIAPIPE.spine, MEDIAPIPE.head)
DEFINITIONS = {d.name: d for d in (JOINT_CENTRES, MEDIAPIPE, COCO)}


def torso_template(skeleton: Skeleton | None, height_m: float = DEFAULT_HEIGHT_M,
                   definition: KeypointDefinition = JOINT_CENTRES) -> np.ndarray:
    """(6, 3) torso points in the body frame: x to the subject's left, y up, z forward.

    The pelvis is the midpoint of the hips and the neck the midpoint of the
    shoulders (docs/formats.md), so with the spine at right angles to the hip and
    shoulder axes the lengths fix the template completely; it is planar. The
    bundle adjustment then moves the points out of the plane where the images
    say so. Lengths not in ``skeleton`` come from ``definition`` times the height.
    """
    d = definition
    lengths = np.array([{"l_hip": d.hip_half, "r_hip": d.hip_half, "neck": d.spine, "l_shoulder": d.shoulder_half,
                         "r_shoulder": d.shoulder_half}.get(j, np.nan) * height_m for j in JOINTS])
    if skeleton is not None:
        given = np.array([skeleton.length(j) if j in skeleton.joints else np.nan for j in JOINTS])
        lengths = np.where(np.isfinite(given), given, lengths)
    L = dict(zip(JOINTS, lengths))
    h = 0.5 * (L["l_hip"] + L["r_hip"])
    s = 0.5 * (L["l_shoulder"] + L["r_shoulder"])
    spine = L["neck"]
    pts = {
        "pelvis": (0.0, 0.0, 0.0),
        "l_hip": (h, 0.0, 0.0),
        "r_hip": (-h, 0.0, 0.0),
        "neck": (0.0, spine, 0.0),
        "l_shoulder": (s, spine, 0.0),
        "r_shoulder": (-s, spine, 0.0),
    }
    return np.array([pts[j] for j in TORSO_JOINTS])


def head_point(template: np.ndarray, definition: KeypointDefinition, height_m: float) -> np.ndarray:
    """(3,) the head keypoint's usual place in the body frame of ``template``."""
    return template[TORSO_JOINTS.index("neck")] + np.asarray(definition.head) * height_m


def normalized_keypoints(cams: CameraTrack, kp: Keypoints2D, joints: tuple[str, ...] = TORSO_JOINTS
                         ) -> tuple[np.ndarray, np.ndarray]:
    """Keypoints (the torso's by default) as undistorted normalised image coordinates.

    Returns (F, J, 2) coordinates (NaN where unseen) and (F,) the mean focal
    length in pixels, which turns normalised residuals back into pixels.
    """
    idx = [kp.joints.index(j) for j in joints]
    xn = cams.normalized(kp.points_px[:, idx])
    K = cams.K()
    focal = 0.5 * (K[:, 0, 0] + K[:, 1, 1])
    return xn, focal


def _project(X_cam: np.ndarray) -> np.ndarray:
    with np.errstate(invalid="ignore", divide="ignore"):
        return X_cam[..., :2] / X_cam[..., 2:3]


def sagittal_up(up_body: np.ndarray) -> np.ndarray:
    """The world's up in the torso frame (..., 3) with its sideways part dropped: what the tilt's prior
    reads. A detector's torso frame (its hips and shoulders on the body's outline) leans sideways by 10 to
    25 degrees where motion capture's joint centres stand upright (measured on Pose2Sim's single-person
    demo, docs/root.md), so the prior learned from the latter says nothing true about the side lean; the
    forward lean is what a frontal view cannot see, and that one it holds."""
    return np.asarray(up_body, dtype=float) * np.array([0.0, 1.0, 1.0])


def pnp_poses(template: np.ndarray, xn: np.ndarray, R_cam_world: np.ndarray | None = None, *,
              min_points: int = 4, focal_px: np.ndarray | float = 1000.0, head_body: np.ndarray | None = None,
              head_xn: np.ndarray | None = None, sigma_px: float = 5.0, head_sigma_m: float = 0.06,
              turn_sigma_rad: float = 0.05, rigid_sigma_m: float = 0.0, legs_xn: np.ndarray | None = None,
              knee_sigma_m: float = 0.03, up_world: np.ndarray | None = None, lean_nll=None,
              lean_weight: float = 1.0, tuning: RootTuning = DEFAULT_ROOT_TUNING
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-frame torso pose in camera coordinates from the 2D keypoints.

    A planar object seen in perspective has two PnP solutions that can both
    fit the points: the plane turned towards the camera one way or the other
    (the "planar flip"). Both are kept (OpenCV's IPPE) and a Viterbi pass
    picks the sequence with the least cost, a sum of negative log-likelihoods:

    - the torso's reprojection error over its spread, ``sigma_px`` and
      ``rigid_sigma_m`` at the torso's depth (truncated at ``tuning.truncate_sigmas``); on real
      detections both solutions usually fit within the noise;
    - where the head keypoint is seen (``head_xn``), its distance in metres
      from where ``head_body`` puts it, over ``head_sigma_m`` (truncated): the
      nose, or the head, is in front of the torso's plane, so it tells the two
      solutions apart even when the points cannot;
    - where a leg's hip, knee and ankle are seen (``legs_xn``, (F, 2, 3, 2)
      normalised, left and right), a knee bent backwards: the knee only
      bends forwards, so seen from the side it sticks out of the hip-to-ankle
      line towards where the torso faces. The cost is its offset against the
      facing direction over ``knee_sigma_m`` (truncated), weighted by how
      side-on the solution sees the torso and by how much the facing crosses
      the leg in the image (none from the front, nor from above, where the
      facing runs along the leg);
    - where the world's up is known (``up_world``) and ``lean_nll`` given (a
      function of the up in the torso frame, (n, 3) -> (n,) negative log
      likelihood), twice ``lean_weight`` times it (truncated): the torso's tilt;
    - between frames, the torso's turn in the world (the camera's own
      rotation ``R_cam_world`` taken out) over ``turn_sigma_rad`` per frame.

    Seen edge-on (a side view) the torso's points are nearly collinear and PnP
    has no solution in front of the camera; such frames are left for
    :func:`bundle_adjust` to start from their neighbours.

    Returns R (F, 3, 3), t (F, 3) and ok (F,) for frames with a solution;
    frames without are NaN.
    """
    F = xn.shape[0]
    seen = np.all(np.isfinite(xn), axis=-1)
    Rc = np.broadcast_to(np.eye(3), (F, 3, 3)) if R_cam_world is None else R_cam_world
    focal = np.broadcast_to(np.asarray(focal_px, dtype=float), (F,))
    use_head = head_body is not None and head_xn is not None
    cap = tuning.truncate_sigmas**2  # each cost truncated at this many sigmas
    # the world's up in each frame's camera axes, for the tilt's cost
    up_cam = None if up_world is None or lean_nll is None or lean_weight <= 0 else \
        np.einsum("fij,j->fi", Rc, np.asarray(up_world, dtype=float))
    sols_R = np.full((F, 2, 3, 3), np.nan)
    sols_t = np.full((F, 2, 3), np.nan)
    cost = np.full((F, 2), np.inf)
    for f in range(F):
        m = seen[f]
        if m.sum() < min_points:
            continue
        obj = template[m].astype(np.float64)
        img = xn[f, m].astype(np.float64)
        flags = cv2.SOLVEPNP_IPPE if np.ptp(obj[:, 2]) < 1e-9 else cv2.SOLVEPNP_SQPNP
        try:
            n, rvecs, tvecs, _ = cv2.solvePnPGeneric(obj, img, np.eye(3), None, flags=flags)
        except cv2.error:
            n = 0
        for k in range(min(n, 2)):
            R = cv2.Rodrigues(rvecs[k])[0]
            t = tvecs[k].ravel()
            Xc = obj @ R.T + t
            if np.any(Xc[:, 2] <= 0):
                continue
            sigma = np.hypot(sigma_px, rigid_sigma_m * focal[f] / t[2])
            r = (_project(Xc) - img) * focal[f] / sigma
            c = float(np.sum(np.minimum(np.sum(r**2, axis=-1), cap)))
            if use_head and np.all(np.isfinite(head_xn[f])):
                H = R @ head_body + t
                if H[2] > 0:
                    e_m = float(np.linalg.norm(_project(H) - head_xn[f])) * H[2]
                    c += min((e_m / head_sigma_m) ** 2, cap)
            if legs_xn is not None:
                c += _knee_cost(R, t, legs_xn[f], knee_sigma_m, tuning)
            if up_cam is not None:
                c += min(2.0 * lean_weight * float(lean_nll((R.T @ up_cam[f])[None])[0]), cap)
            sols_R[f, k], sols_t[f, k] = R, t
            cost[f, k] = c
    ok = np.isfinite(cost).any(axis=1)
    frames = np.flatnonzero(ok)
    R_out = np.full((F, 3, 3), np.nan)
    t_out = np.full((F, 3), np.nan)
    if len(frames) == 0:
        return R_out, t_out, ok
    Rw = np.einsum("fji,fkjl->fkil", Rc, np.nan_to_num(sols_R))  # body-to-world rotation of each solution
    acc = cost[frames[0]].copy()
    back = np.zeros((len(frames), 2), dtype=int)
    for i in range(1, len(frames)):
        a, b = frames[i - 1], frames[i]
        trans = np.full((2, 2), np.inf)
        for p in range(2):
            for q in range(2):
                if np.isfinite(cost[a, p]) and np.isfinite(cost[b, q]):
                    dR = Rw[a, p].T @ Rw[b, q]
                    angle = np.arccos(np.clip((np.trace(dR) - 1) / 2, -1, 1))
                    trans[p, q] = (angle / (turn_sigma_rad * max(b - a, 1))) ** 2
        tot = acc[:, None] + trans
        back[i] = np.argmin(tot, axis=0)
        acc = tot[back[i], [0, 1]] + cost[b]
    k = int(np.argmin(acc))
    for i in range(len(frames) - 1, -1, -1):
        f = frames[i]
        R_out[f], t_out[f] = sols_R[f, k], sols_t[f, k]
        k = back[i, k]
    return R_out, t_out, ok


def depth_outliers(t: np.ndarray, ratio: float, half_window: int = 7) -> np.ndarray:
    """(F,) frames whose depth ``t[:, 2]`` is more than ``ratio`` times (or less than 1/``ratio``) the
    median of the placed frames within ``half_window`` of it, or not in front of the camera at all: a torso
    does not jump in depth from one frame to the next, but a pose from nearly collinear points (seen edge-on)
    can be far off, and the Huber-weighted bundle adjustment, with nothing tying a frame's position to its
    neighbours' for a moving camera, may then carry it further (1e17 m, seen on a render of CMU 55_01
    orbiting), or behind the camera (a subject leaving the image)."""
    z = np.asarray(t, dtype=float)[:, 2]
    placed = np.isfinite(z) & (z > 0)
    out = np.isfinite(z) & ~placed  # posed at or behind the camera: off whatever its neighbours say
    idx = np.flatnonzero(placed)
    if len(idx) < 3:
        return out
    for f in idx:
        near = idx[(np.abs(idx - f) <= half_window) & (idx != f)]
        if len(near) < 2:
            continue
        m = float(np.median(z[near]))
        out[f] = not (m / ratio <= z[f] <= m * ratio)
    return out


def _knee_cost(R: np.ndarray, t: np.ndarray, legs: np.ndarray, sigma_m: float, tuning: RootTuning) -> float:
    """The cost of knees bent backwards for a torso pose (R, t): legs (2, 3, 2) hip, knee, ankle normalised."""
    ok = np.isfinite(legs).all(axis=(1, 2))
    if not ok.any():
        return 0.0
    z = max(float(t[2]), 1e-3)
    centre = t / z
    ahead = R[:, 2] * tuning.knee_ahead_m + t  # a point in front of the pelvis
    f_img = ahead[:2] / ahead[2] - centre[:2]
    side = float(np.linalg.norm(f_img)) * z / tuning.knee_ahead_m  # 1 seen side-on, 0 from the front or back
    if side < 1e-3:
        return 0.0
    fhat = f_img / np.linalg.norm(f_img)
    c = 0.0
    for hip, knee, ankle in legs[ok]:
        chord = ankle - hip
        n = np.linalg.norm(chord)
        if n < 1e-9:
            continue
        u = chord / n
        normal = np.array([-u[1], u[0]])
        across = float(fhat @ normal)  # how far the facing crosses the leg in the image: none when along it
        d = knee - hip
        backwards = max(0.0, -float(d @ normal) * np.sign(across)) * z  # metres at the torso's depth
        c += min(side * abs(across) * (backwards / sigma_m) ** 2, tuning.truncate_sigmas**2)
    return c


@dataclass(frozen=True)
class TorsoFit:
    """The torso in camera coordinates after bundle adjustment.

    Attributes:
        shape: (6, 3) torso points in the body frame, metres.
        R, t: (F, 3, 3), (F, 3) body-to-camera poses (NaN where not posed).
        posed: (F,) frames with a pose.
        rms_px: reprojection RMS in pixels over the seen points of posed frames.
        inlier_rms_px: the same without residuals beyond 3 Huber thresholds.
    """

    shape: np.ndarray
    R: np.ndarray
    t: np.ndarray
    posed: np.ndarray
    rms_px: float
    inlier_rms_px: float

    def points_cam(self) -> np.ndarray:
        """(F, 6, 3) torso points in camera coordinates."""
        return np.einsum("fij,nj->fni", self.R, self.shape) + self.t[:, None]


def _initial_poses(template: np.ndarray, xn: np.ndarray, Rc: np.ndarray, R0: np.ndarray, t0: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Start poses for the frames PnP could not place but that see 3 torso points or more.

    The torso's world orientation is taken from the nearest placed frame; its
    depth from the spine's image length (the spine is about perpendicular to
    the viewing ray for a camera at human height), else from that frame.
    """
    seen = np.all(np.isfinite(xn), axis=-1)
    posed = np.isfinite(R0).all(axis=(1, 2))
    R0, t0 = R0.copy(), t0.copy()
    idx = np.flatnonzero(posed)
    if len(idx) == 0:
        return R0, t0, posed
    spine = float(np.linalg.norm(template[3] - template[0]))
    for f in np.flatnonzero(~posed & (seen.sum(axis=1) >= 3)):
        near = idx[np.argmin(np.abs(idx - f))]
        Rw = Rc[near].T @ R0[near]
        R0[f] = Rc[f] @ Rw
        if seen[f, 0] and seen[f, 3]:
            z = spine / max(float(np.linalg.norm(xn[f, 3] - xn[f, 0])), 1e-6)
        else:
            z = float(t0[near, 2])
        centre = np.nanmean(xn[f, seen[f]], axis=0) if not seen[f, 0] else xn[f, 0]
        offset = R0[f] @ (template[seen[f]].mean(axis=0) if not seen[f, 0] else template[0])
        t0[f] = z * np.array([centre[0], centre[1], 1.0]) - offset
        posed[f] = True
    return R0, t0, posed


def _rodrigues(w: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotation matrices of (N, 3) rotation vectors (Rodrigues' formula, vectorised)."""
    theta = np.linalg.norm(w, axis=1)
    small = theta < 1e-8
    th = np.where(small, 1.0, theta)
    a = np.where(small, 1.0 - theta**2 / 6, np.sin(th) / th)
    b = np.where(small, 0.5 - theta**2 / 24, (1 - np.cos(th)) / th**2)
    Kx = np.zeros((len(w), 3, 3))
    Kx[:, 0, 1], Kx[:, 0, 2], Kx[:, 1, 2] = -w[:, 2], w[:, 1], -w[:, 0]
    Kx[:, 1, 0], Kx[:, 2, 0], Kx[:, 2, 1] = w[:, 2], -w[:, 1], w[:, 0]
    return np.eye(3) + a[:, None, None] * Kx + b[:, None, None] * (Kx @ Kx)


def bundle_adjust(template: np.ndarray, xn: np.ndarray, focal_px: np.ndarray, R0: np.ndarray, t0: np.ndarray,
                  options: RootOptions = RootOptions(), R_cam_world: np.ndarray | None = None, *,
                  head_body: np.ndarray | None = None, head_xn: np.ndarray | None = None,
                  up_world: np.ndarray | None = None, lean_nll=None, fix_shape: bool = False,
                  max_nfev: int = 50, depth_px: np.ndarray | None = None) -> TorsoFit:
    """Refine the torso shape and every pose together by minimising reprojection error.

    Residuals, all dimensionless or in pixels:

    - for each posed frame and seen torso point, the reprojection error in
      pixels (Huber loss);
    - for each template coordinate, (shape - template) / shape_sigma_m, the
      weak prior that also fixes the scale (which images alone cannot);
    - between consecutive frames, the torso's turn in the world (camera
      rotation taken out) over ``turn_sigma_rad`` per frame, and the second
      difference of its world-oriented offset from the camera over
      ``accel_sigma_m`` per frame squared: weak smoothness that carries the
      pose through side views, where the torso is seen edge-on and a single
      frame cannot fix its turn;
    - where the head keypoint is seen (``head_xn``), its distance from where
      ``head_body`` puts it in the torso frame, in metres at its depth, over
      ``options.head_sigma_m``: seen from the front the torso's own points
      hardly tell its turn (a width shrinks with the cosine of the turn),
      while the head, in front of them, moves sideways with its sine;
    - where the world's up is known (``up_world``) and ``lean_nll`` given (a
      smooth function of the up in the torso frame, (n, 3) -> (n,) negative
      log likelihood, 0 at its least), per posed frame
      ``sqrt(2 lean_weight nll)``: the learned prior on the torso's tilt;
    - where ``depth_px`` (F, 6, the torso joints' detected depths in pixels)
      gives the left hip's (shoulder's) less the right one's, in the frames whose start faces the
      camera (``options.depth_turn_max_deg``), the posed template pair's depth
      difference against it (in metres at the starting depth, times
      ``options.depth_turn_scales``) over ``options.depth_turn_sigma_m``.

    ``fix_shape``: the shape stays ``template`` (only the poses move).

    Frames PnP could not place start from :func:`_initial_poses`; frames
    with fewer than 3 torso points stay unposed.
    """
    F = xn.shape[0]
    Rc = np.broadcast_to(np.eye(3), (F, 3, 3)) if R_cam_world is None else R_cam_world
    seen = np.all(np.isfinite(xn), axis=-1)
    R0, t0, posed = _initial_poses(template, xn, Rc, R0, t0)
    frames = np.flatnonzero(posed)
    n = len(frames)
    if n == 0:
        nan = np.full((F, 3, 3), np.nan)
        return TorsoFit(template.copy(), nan, np.full((F, 3), np.nan), posed, float("nan"), float("nan"))
    # a torso point's spread: the detector's pixels and, in metres, how far the body's surface points
    # move about the rigid template (shrugs, breathing, the detector's drift on skin and cloth), at the
    # frame's starting depth
    z0 = np.maximum(t0[frames][:, 2], 1e-3)
    obs_f, obs_j = np.nonzero(seen[frames])
    if head_body is not None and head_xn is not None:
        head_f = np.flatnonzero(np.isfinite(head_xn[frames]).all(axis=-1))
        head_target = head_xn[frames][head_f]
        head_b = np.asarray(head_body, dtype=float)
        f_head = focal_px[frames][head_f]
        # only the head's offset across the image spine: it carries the turn, while its distance along
        # the spine would be one more cue to the depth, which the head's own size does not fix
        spine_img = xn[frames][head_f, TORSO_JOINTS.index("neck")] - xn[frames][head_f, TORSO_JOINTS.index("pelvis")]
        keep = np.isfinite(spine_img).all(axis=-1)
        head_f, head_target, f_head, spine_img = head_f[keep], head_target[keep], f_head[keep], spine_img[keep]
        spine_img = spine_img / np.maximum(np.linalg.norm(spine_img, axis=-1, keepdims=True), 1e-12)
        head_perp = np.stack([-spine_img[:, 1], spine_img[:, 0]], axis=-1)
        head_scale = (f_head / np.sqrt(1.0 + (options.head_sigma_m * f_head / z0[head_f]) ** 2))[:, None]
    else:
        head_f, head_target, head_b, head_scale = np.zeros(0, int), np.zeros((0, 2)), np.zeros(3), np.zeros((0, 1))
        head_perp = np.zeros((0, 2))
    target = xn[frames][obs_f, obs_j]
    f_obs = focal_px[frames][obs_f]
    sigma_obs = np.sqrt(1.0 + (options.rigid_sigma_m * f_obs / z0[obs_f]) ** 2)
    scale = (f_obs / sigma_obs)[:, None]
    n_obs = len(obs_f)
    n_shape = 0 if fix_shape else 18
    n_par = 6 * n + n_shape
    Rcf = np.ascontiguousarray(Rc[frames])
    gap = np.diff(frames).astype(float)
    pair = np.flatnonzero(gap <= options.tuning.bridge_gaps_frames)  # consecutive frames (small gaps bridged)
    trip = np.flatnonzero((gap[:-1] == 1) & (gap[1:] == 1)) if n > 2 else np.zeros(0, int)
    turn_w = 1.0 / (options.turn_sigma_rad * gap[pair])[:, None]
    acc_w = 1.0 / options.accel_sigma_m
    if not np.isfinite(options.accel_sigma_m):
        trip = trip[:0]
    use_lean = up_world is not None and lean_nll is not None and options.lean_weight > 0
    lean_f = np.arange(n) if use_lean else np.zeros(0, int)
    up_cam = np.einsum("fij,j->fi", Rcf, np.asarray(up_world, dtype=float)) if use_lean else np.zeros((0, 3))

    # the shape's twist: the left hip's (shoulder's) offset out of the torso's plane, its z, against the
    # right one's. One still camera hardly sees it (the points' depths), a detector's surface points that
    # move with the view turned the hips 40 degrees against the shoulders (docs/root.md), and a body is not
    # twisted on average over a sequence: a prior holds it near the template's
    pairs = np.array([(TORSO_JOINTS.index(a), TORSO_JOINTS.index(b)) for a, b in (("l_hip", "r_hip"),
                                                                                    ("l_shoulder", "r_shoulder"))])
    n_twist = 0 if fix_shape else len(pairs)

    # the detector's depth difference of each pair (hips, shoulders) where PnP's start sees the torso's front
    if depth_px is not None and np.isfinite(options.depth_turn_sigma_m):
        hint = depth_px[frames][:, pairs[:, 0]] - depth_px[frames][:, pairs[:, 1]]  # (n, 2) px
        los = np.einsum("fji,fj->fi", R0[frames], t0[frames])  # the line of sight in the torso frame
        yaw = np.degrees(np.arctan2(np.abs(los[:, 0]), np.abs(los[:, 2])))
        frontal = (yaw < options.depth_turn_max_deg) & (los[:, 2] < 0)  # the camera in front of the torso
        dh_f, dh_p = np.nonzero(np.isfinite(hint) & frontal[:, None])
        dh_target = hint[dh_f, dh_p] * z0[dh_f] / focal_px[frames][dh_f] * np.asarray(options.depth_turn_scales)[dh_p]
    else:
        dh_f, dh_p, dh_target = np.zeros(0, int), np.zeros(0, int), np.zeros(0)
    dh_w = 1.0 / options.depth_turn_sigma_m
    dh_ab = template[pairs[dh_p, 0]] - template[pairs[dh_p, 1]]

    def unpack(x):
        rv = x[: 3 * n].reshape(n, 3)
        tt = x[3 * n: 6 * n].reshape(n, 3)
        S = template if fix_shape else x[6 * n:].reshape(6, 3)
        return rv, tt, S

    def residuals(x):
        rv, tt, S = unpack(x)
        R = R_start @ _rodrigues(rv)
        Xc = np.einsum("fij,fj->fi", R[obs_f], S[obs_j]) + tt[obs_f]
        r = (_project(Xc) - target) * scale
        if fix_shape:
            prior = np.zeros(0)
        else:
            dz = S[:, 2] - template[:, 2]
            twist = 0.5 * (dz[pairs[:, 0]] - dz[pairs[:, 1]]) / options.shape_twist_sigma_m
            prior = np.concatenate([(S - template).ravel() / options.shape_sigma_m, twist])
        Rw = np.einsum("fji,fjk->fik", Rcf, R)
        M = np.einsum("fji,fjk->fik", Rw[pair], Rw[pair + 1])  # the turn between frames
        # sin(angle) times the axis: the rotation vector's first order, cheaper than its logarithm
        turn = 0.5 * np.stack([M[:, 2, 1] - M[:, 1, 2], M[:, 0, 2] - M[:, 2, 0], M[:, 1, 0] - M[:, 0, 1]], -1) * turn_w
        D = np.einsum("fji,fj->fi", Rcf, tt)
        acc = (D[trip] - 2 * D[trip + 1] + D[trip + 2]) * acc_w
        Hc = np.einsum("fij,j->fi", R[head_f], head_b) + tt[head_f]
        head = np.sum((_project(Hc) - head_target) * head_perp, axis=-1, keepdims=True) * head_scale
        if use_lean:
            lean = np.sqrt(2.0 * options.lean_weight * np.maximum(lean_nll(np.einsum("fji,fj->fi", R, up_cam)), 0.0)
                           + 1e-12)
        else:
            lean = np.zeros(0)
        dh = (np.einsum("fj,fj->f", R[dh_f, 2], dh_ab) - dh_target) * dh_w
        return np.concatenate([r.ravel(), prior, turn.ravel(), acc.ravel(), head.ravel(), lean, dh])

    n_rows = 2 * n_obs + n_shape + n_twist + 3 * len(pair) + 3 * len(trip) + len(head_f) + len(lean_f) + len(dh_f)
    sparsity = lil_matrix((n_rows, n_par), dtype=np.int8)
    rows = np.arange(n_obs)
    for c in range(3):
        for k in range(2):
            sparsity[2 * rows + k, 3 * obs_f + c] = 1
            sparsity[2 * rows + k, 3 * n + 3 * obs_f + c] = 1
            if not fix_shape:
                sparsity[2 * rows + k, 6 * n + 3 * obs_j + c] = 1
    for i in range(n_shape):
        sparsity[2 * n_obs + i, 6 * n + i] = 1
    for i, (a, b) in enumerate(pairs[:n_twist]):
        sparsity[2 * n_obs + n_shape + i, [6 * n + 3 * a + 2, 6 * n + 3 * b + 2]] = 1
    base = 2 * n_obs + n_shape + n_twist
    for i, f in enumerate(pair):
        for c in range(3):
            sparsity[base + 3 * i + c, 3 * f: 3 * f + 6] = 1
    base += 3 * len(pair)
    for i, f in enumerate(trip):
        for c in range(3):
            sparsity[base + 3 * i + c, 3 * n + 3 * f: 3 * n + 3 * f + 9] = 1
    base += 3 * len(trip)
    for i, f in enumerate(head_f):
        sparsity[base + i, 3 * f: 3 * f + 3] = 1
        sparsity[base + i, 3 * n + 3 * f: 3 * n + 3 * f + 3] = 1
    base += len(head_f)
    for i, f in enumerate(lean_f):
        sparsity[base + i, 3 * f: 3 * f + 3] = 1
    base += len(lean_f)
    for i, f in enumerate(dh_f):
        sparsity[base + i, 3 * f: 3 * f + 3] = 1
    # rotations as small turns from the start, R = R0 exp([w]x): a torso facing the camera is half a turn
    # from the camera's axes, where a rotation vector of the pose itself is singular and the solver stalls
    R_start = np.ascontiguousarray(R0[frames])
    x0 = np.concatenate([np.zeros(3 * n), t0[frames].ravel(), np.zeros(0) if fix_shape else template.ravel()])
    # Huber (in pixels) acts on every row; the prior and smoothness rows are
    # in units of their sigmas and stay well inside the threshold.
    # lsmr's default tolerances give steps too rough for this problem (it stalls, then stops on max_nfev);
    # tight ones converge in about 50 evaluations
    sol = least_squares(residuals, x0, jac_sparsity=sparsity.tocsr(), loss="huber", f_scale=options.huber_px,
                        method="trf", x_scale="jac", max_nfev=max_nfev, tr_options={"atol": 1e-10, "btol": 1e-10})
    rv, tt, S = unpack(sol.x)
    R = np.full((F, 3, 3), np.nan)
    t = np.full((F, 3), np.nan)
    R[frames] = R_start @ Rotation.from_rotvec(rv).as_matrix()
    t[frames] = tt
    r = sol.fun[: 2 * n_obs].reshape(-1, 2) * sigma_obs[:, None]  # back to pixels
    e = np.linalg.norm(r, axis=1)
    rms = float(np.sqrt(np.mean(e**2)))
    inl = e < options.tuning.inlier_hubers * options.huber_px
    inlier_rms = float(np.sqrt(np.mean(e[inl] ** 2))) if inl.any() else float("nan")
    return TorsoFit(S, R, t, posed, rms, inlier_rms)


def camera_offsets(fit: TorsoFit, cams: CameraTrack) -> tuple[np.ndarray, np.ndarray]:
    """World-oriented metric offsets of the torso from the camera, and the camera centres.

    Returns D (F, 6, 3) = R_c(t)^T X_cam(t) (metres, world axes) and C (F, 3)
    the camera centres in the cameras' own units; the torso in a world scaled
    by ``lam`` to metres is ``D + lam * C``.
    """
    Rc = cams.T_cam_world[:, :3, :3]
    D = np.einsum("fji,fnj->fni", Rc, fit.points_cam())
    return D, cams.centers_world()


@dataclass(frozen=True)
class ScaleEstimate:
    """Metres per camera unit, with how it was found.

    Attributes:
        scale: metres per unit of the cameras.
        sigma: its standard deviation (same units), NaN when not known.
        method: "given" (cameras already in metres), "stationary" (the camera
            does not move, so the scale is immaterial), "static-torso" (the
            torso does not move: the paper's similarity between the two camera
            tracks), "trajectory-basis" (the 1-D search) or "floor".
        basis_size: K used by the trajectory-basis search (0 otherwise).
        by_k: the estimate for every basis size tried {K: scale}.
    """

    scale: float
    sigma: float
    method: str
    basis_size: int = 0
    by_k: dict = field(default_factory=dict)


def scale_by_trajectory_basis(D: np.ndarray, C: np.ndarray, frames: np.ndarray,
                              basis_sizes: tuple[int, ...] | None = None) -> ScaleEstimate:
    """The scale that makes the torso's world trajectory best spanned by a DCT basis.

    For a basis size K and the residual maker P of the observed frames
    (:func:`artraj.core.basis.outside_projector`),
    ``sum_j || P (D_j + lam C) ||^2`` is quadratic in ``lam``, so
    ``lam_K = - sum_j <P C, P D_j> / (6 ||P C||^2)``, with standard deviation
    ``s_K / ||P C||`` where ``s_K`` is the residual RMS. A wrong scale adds a
    multiple of the camera's own path to the torso's; the estimate is good
    where the camera path has much energy outside the basis (``||P C||``
    large) and the torso little. Each K is scored by its standard deviation;
    the K with the smallest wins (a search rather than a fixed K, since which
    K separates the two depends on how the camera and the person move).
    """
    F = D.shape[0]
    n = len(frames)
    if basis_sizes is None:
        basis_sizes = tuple(range(2, max(3, n // 15) + 1))
    by_k: dict[int, float] = {}
    best: tuple[float, int, float] | None = None
    Cf = C[frames] - C[frames].mean(axis=0)
    Df = D[frames]
    for K in basis_sizes:
        if not 1 <= K < n - 2:
            continue
        P = outside_projector(dct_basis(F, K)[frames])
        PC = P @ Cf
        pc2 = float(np.sum(PC**2))
        if pc2 <= 1e-18:
            continue
        PD = np.einsum("ab,bnc->anc", P, Df)
        lam = -float(np.einsum("ac,anc->", PC, PD)) / (Df.shape[1] * pc2)
        res = PD + lam * PC[:, None, :]
        dof = max(Df.shape[1] * 3 * (n - K) - 1, 1)
        s = float(np.sqrt(np.sum(res**2) / dof))
        sigma = s / np.sqrt(Df.shape[1] * pc2)
        by_k[K] = lam
        if lam > 0 and (best is None or sigma < best[0]):
            best = (sigma, K, lam)
    if best is None:
        return ScaleEstimate(float("nan"), float("nan"), "trajectory-basis", 0, by_k)
    sigma, K, lam = best
    return ScaleEstimate(lam, sigma, "trajectory-basis", K, by_k)


def scale_static_torso(D: np.ndarray, C: np.ndarray, frames: np.ndarray) -> ScaleEstimate:
    """The paper's case: the torso does not move, so ``D + lam C`` is constant.

    Equivalent to the similarity transform between the torso-relative camera
    track and the structure-from-motion one (the rotations agree already, the
    scale is the ratio of the two tracks' spreads); the basis of size 1.
    """
    est = scale_by_trajectory_basis(D, C, frames, basis_sizes=(1,))
    return ScaleEstimate(est.scale, est.sigma, "static-torso", 1, est.by_k)


def scale_by_floor(D: np.ndarray, C: np.ndarray, frames: np.ndarray, floor: tuple[np.ndarray, float],
                   pelvis_height_m: float) -> ScaleEstimate:
    """Scale from a floor plane ``n . X = d`` in camera units and the pelvis height in metres.

    The pelvis height above the floor in the metric world is
    ``n . (D_pelvis + lam C) - lam d``; setting its median over frames to
    ``pelvis_height_m`` gives ``lam``. ``n`` must point up (towards the camera).
    """
    normal, d = floor
    p = D[frames, TORSO_JOINTS.index("pelvis")]
    a = p @ normal
    b = C[frames] @ normal - d
    good = np.abs(b) > 1e-9
    lam_f = (pelvis_height_m - a[good]) / b[good]
    if not len(lam_f):
        return ScaleEstimate(float("nan"), float("nan"), "floor")
    lam = float(np.median(lam_f))
    mad = float(np.median(np.abs(lam_f - lam))) * 1.4826
    return ScaleEstimate(lam, mad / np.sqrt(len(lam_f)), "floor")


def fill_from_basis(X: np.ndarray, known: np.ndarray, K: int | None = None) -> np.ndarray:
    """Fill the unknown frames of (F, N, 3) trajectories by a DCT basis fitted on the known ones.

    K defaults to a tenth of the known frames (at least 2). Frames before the
    first or after the last known frame are filled the same way (the basis
    extrapolates smoothly); known frames are returned unchanged.
    """
    F = X.shape[0]
    frames = np.flatnonzero(known)
    if len(frames) == 0 or known.all():
        return X.copy()
    if K is None:
        K = max(2, len(frames) // 10)
    K = max(1, min(K, len(frames)))
    B = dct_basis(F, K)
    coef, *_ = np.linalg.lstsq(B[frames], X[frames].reshape(len(frames), -1), rcond=None)
    out = X.copy()
    missing = ~known
    out[missing] = (B[missing] @ coef).reshape(-1, *X.shape[1:])
    return out


@dataclass(frozen=True)
class RootResult:
    """The root stage's result.

    Attributes:
        motion: the torso joints in world coordinates, metres, every frame.
        cameras: the cameras in metres (translations times the scale).
        scale: the scale used and how it was found.
        fit: the torso fit in camera coordinates.
        filled: (F,) frames filled from the trajectory basis.
        lengths_m: {joint: length} of the torso bones from the fitted shape.
        diagnostics: JSON-serialisable summary (documented in artraj/pipeline/root.py).
    """

    motion: Motion
    cameras: CameraTrack
    scale: ScaleEstimate
    fit: TorsoFit
    filled: np.ndarray
    lengths_m: dict
    diagnostics: dict


def _stationary(cams: CameraTrack) -> bool:
    T = cams.T_cam_world[cams.valid]
    return len(T) > 0 and bool(np.allclose(T, T[0], atol=1e-9))


def reconstruct_root(cams: CameraTrack, kp: Keypoints2D, skeleton: Skeleton | None = None,
                     options: RootOptions = RootOptions(), *, floor: tuple[np.ndarray, float] | None = None,
                     scene_points: np.ndarray | None = None, pose_prior=None,
                     up_hint: np.ndarray | None = None) -> RootResult:
    """Reconstruct the torso in the world in metres (see the module docstring).

    ``floor``: optional floor plane (normal, d) in the cameras' world and
    units, normal pointing up; or ``scene_points`` (N, 3), the structure-from-
    motion points, in which :func:`find_floor` looks for one. With cameras in
    unknown units, the scale comes from the floor and the pelvis height when a
    floor is known (measured to be the more reliable of the two, see
    BENCHMARKS.md), else from the trajectory-basis search; both are reported.

    ``pose_prior`` (:class:`artraj.core.pose_prior.PosePrior` with a torso
    table): the learned prior on the torso's tilt, used where the world's up
    is known: the cameras' own, ``up_hint`` (found elsewhere, say from the
    scene's vertical lines; world axes), or the floor's normal, in which case
    the first fit is bundle-adjusted again with it once the floor is found.
    """
    F = kp.n_frames
    tuning = options.tuning
    if options.definition not in DEFINITIONS:
        raise ValueError(f"definition {options.definition!r}: expected one of {sorted(DEFINITIONS)}")
    definition = DEFINITIONS[options.definition]
    template = torso_template(skeleton, options.height_m, definition)
    xn, focal = normalized_keypoints(cams, kp)
    xn[~cams.valid] = np.nan
    head_xn = normalized_keypoints(cams, kp, ("head",))[0][:, 0] if "head" in kp.joints else None
    torso_depth = None if kp.depth_px is None else kp.select(TORSO_JOINTS).depth_px  # (F, 6) px
    Rc = np.where(cams.valid[:, None, None], cams.T_cam_world[:, :3, :3], np.eye(3))
    head_body = head_point(template, definition, options.height_m)
    legs_xn = None
    if all(j in kp.joints for j in ("l_knee", "l_ankle", "r_knee", "r_ankle")):
        legs = normalized_keypoints(cams, kp, ("l_hip", "l_knee", "l_ankle", "r_hip", "r_knee", "r_ankle"))[0]
        legs_xn = legs.reshape(F, 2, 3, 2)
    use_lean = pose_prior is not None and options.lean_weight > 0 and \
        getattr(pose_prior, "log_torso_up", None) is not None
    ba_options = options
    if _stationary(cams) and not np.isfinite(options.accel_sigma_m):
        ba_options = replace(options, accel_sigma_m=options.stationary_accel_sigma_m)
    # the prior was learned on motion capture's joint centres: all of the lean for those; a detector's
    # torso frame leans sideways where they do not, so only its forward lean is read (sagittal_up)
    lean_part = (lambda u: u) if definition.name == "joint-centres" else sagittal_up

    def fit_torso(template, head_body, up, start=None, fix_shape=False):
        """PnP's choice (or ``start``'s poses) then the bundle adjustment; ``up``: for the tilt's prior."""
        lean = use_lean and up is not None
        if start is None:
            R0, t0, _ = pnp_poses(template, xn, Rc, min_points=options.min_points, focal_px=focal,
                                  head_body=head_body, head_xn=head_xn, legs_xn=legs_xn,
                                  knee_sigma_m=options.knee_sigma_m,
                                  head_sigma_m=options.head_sigma_m, turn_sigma_rad=options.turn_sigma_rad,
                                  rigid_sigma_m=options.rigid_sigma_m, up_world=up if lean else None,
                                  lean_nll=(lambda u: pose_prior.nll_torso_up(lean_part(u))) if lean else None,
                                  lean_weight=options.lean_weight, tuning=options.tuning)
        else:
            R0, t0 = start
        smooth = pose_prior.torso_up_smooth() if lean else None

        def adjust(R0, t0):
            fit = bundle_adjust(template, xn, focal, R0, t0, ba_options, Rc, head_body=head_body, head_xn=head_xn,
                                up_world=up if lean else None, fix_shape=fix_shape, depth_px=torso_depth,
                                lean_nll=(lambda u: smooth(lean_part(u))) if lean else None)
            return fit, depth_outliers(np.where(fit.posed[:, None], fit.t, np.nan), tuning.depth_outlier_ratio)

        def refused(fit) -> bool:
            """The guard on the fitted shape (:func:`shape_out_of_range`); records and logs what it refused."""
            wrong = {} if fix_shape else shape_out_of_range(fit.shape, template, tuning.shape_max_ratio)
            if wrong:
                log.warning("root: the fitted torso's %s came out %s times the template's: fitted again with the "
                            "template's shape", " and ".join(wrong), " and ".join(f"{q:.2f}" for q in wrong.values()))
                shape_refused.extend(w for w in wrong if w not in shape_refused)
            return bool(wrong)

        fit, far = adjust(R0, t0)
        if refused(fit):
            # its poses followed the wrong shape: PnP's choice again (or the given start) with the template's
            return fit_torso(template, head_body, up, start=start, fix_shape=True)
        if far.any():
            # a frame far off its neighbours' depth: adjusted again from its neighbours' pose (the bundle
            # adjustment starts unposed frames from the nearest posed one)
            fit, far = adjust(np.where(far[:, None, None], np.nan, fit.R), np.where(far[:, None], np.nan, fit.t))
            if refused(fit):
                # the first adjustment's shape was plausible and its poses with it: the poses as adjusted again
                # are kept, the shape held
                return fit_torso(template, head_body, up, start=(fit.R, fit.t), fix_shape=True)
        if far.any():
            # still far off: left unposed, filled from the others below
            log.info("root: %d frame(s) far off their neighbours' depth left unposed: %s", int(far.sum()),
                     np.flatnonzero(far).tolist())
            fit = replace(fit, R=np.where(far[:, None, None], np.nan, fit.R), t=np.where(far[:, None], np.nan, fit.t),
                          posed=fit.posed & ~far)
        return fit

    shape_refused: list[str] = []  # fit_torso's guard: the measures of a fitted shape it refused
    up_known = cams.up_world if cams.up_world is not None else up_hint
    lean_up_source = None if up_known is None or not use_lean else ("cameras" if cams.up_world is not None
                                                                     else "hint")
    fit = fit_torso(template, head_body, up_known)
    proportions = None
    if options.fit_proportions and not _torso_given(skeleton):
        proportions = subject_proportions(kp, cams, fit, definition, options.height_m, tuning)
        if proportions is not None:
            # the first fit's turns kept (its planar-flip choice), its depths scaled with the spine
            grow = proportions["template"][3, 1] / template[3, 1]
            template = proportions["template"]
            head_body = head_point(template, definition, options.height_m)
            fit = fit_torso(template, head_body, up_known, start=(fit.R, fit.t * grow))
    posed = fit.posed & cams.valid
    frames = np.flatnonzero(posed)
    if len(frames) < 2:
        raise ValueError(f"the torso could be posed in {len(frames)} of {F} frames; "
                         f"it needs at least {options.min_points} torso keypoints in two frames or more")
    D, C = camera_offsets(fit, cams)
    if floor is None and scene_points is not None and len(scene_points):
        floor = find_floor(scene_points, torso_up(fit, cams), C[frames], tuning=tuning)
    if floor is not None and up_known is None and use_lean:
        # the floor's normal is the up: the first fit refined with the lean's prior (its planar-flip choice
        # kept: choosing the twins again from PnP was worse on the development renders, docs/root.md)
        up_known, lean_up_source = np.asarray(floor[0], dtype=float), "floor"
        # the shape as fitted: the prior is on the poses (a per-frame prior would otherwise outweigh the
        # shape's one prior and squeeze a torso seen only side-on)
        fit = fit_torso(fit.shape, head_body, up_known, start=(fit.R, fit.t), fix_shape=True)
        posed = fit.posed & cams.valid
        frames = np.flatnonzero(posed)
        if len(frames) < 2:
            raise ValueError(f"the torso could be posed in {len(frames)} of {F} frames")
        D, C = camera_offsets(fit, cams)
    floor_est = None
    if floor is not None:
        leg = _leg_length(skeleton, options.height_m, None if proportions is None else proportions["legs"])
        # the pelvis stands at that height only when the torso is upright (not crouching, bending, lying):
        # those frames alone, when there are enough of them
        spine = D[frames, TORSO_JOINTS.index("neck")] - D[frames, TORSO_JOINTS.index("pelvis")]
        with np.errstate(invalid="ignore"):
            upright = (spine @ floor[0]) / np.linalg.norm(spine, axis=1) > np.cos(np.radians(tuning.floor_upright_deg))
        use = frames[upright] if upright.sum() >= tuning.floor_min_upright_frames else frames
        floor_est = scale_by_floor(D, C, use, floor, options.pelvis_height_fraction * leg)
    basis_est = None
    if _stationary(cams):
        scale = ScaleEstimate(1.0, 0.0, "stationary")
    elif cams.units == "m":
        scale = ScaleEstimate(1.0, 0.0, "given")
    else:
        static = scale_static_torso(D, C, frames)
        moving = scale_by_trajectory_basis(D, C, frames, options.scale_basis_sizes)
        basis_est = moving
        torso_path = D[frames, 0] + static.scale * C[frames]
        travel = float(np.percentile(np.linalg.norm(torso_path - np.median(torso_path, axis=0), axis=1), 90))
        if np.isfinite(static.scale) and static.scale > 0 and travel < 0.05:
            scale = static
        elif floor_est is not None and np.isfinite(floor_est.scale) and floor_est.scale > 0:
            scale = floor_est
        elif np.isfinite(moving.scale):
            scale = moving
        else:
            raise ValueError("the metric scale cannot be found: the camera path is explained by the trajectory "
                             "basis as well as the torso's and no floor plane is known; give cameras in metres")
    X = D + scale.scale * C[:, None, :]
    X[~posed] = np.nan
    filled = ~posed
    X = fill_from_basis(X, posed)
    T = cams.T_cam_world.copy()
    T[:, :3, 3] *= scale.scale
    up = cams.up_world
    if up is None and floor is not None:
        up = np.asarray(floor[0], dtype=float)  # the floor's normal: better than the leaning spine
    if up is None:
        spine = X[frames, TORSO_JOINTS.index("neck")] - X[frames, TORSO_JOINTS.index("pelvis")]
        up = np.mean(spine / np.linalg.norm(spine, axis=1, keepdims=True), axis=0)
        up = up / np.linalg.norm(up)
    metric = CameraTrack(cams.intrinsics, T, "m", cams.K_per_frame, up)
    S = fit.shape
    ji = {j: i for i, j in enumerate(TORSO_JOINTS)}
    lengths = {
        "l_hip": float(np.linalg.norm(S[ji["l_hip"]] - S[ji["pelvis"]])),
        "r_hip": float(np.linalg.norm(S[ji["r_hip"]] - S[ji["pelvis"]])),
        "neck": float(np.linalg.norm(S[ji["neck"]] - S[ji["pelvis"]])),
        "l_shoulder": float(np.linalg.norm(S[ji["l_shoulder"]] - S[ji["neck"]])),
        "r_shoulder": float(np.linalg.norm(S[ji["r_shoulder"]] - S[ji["neck"]])),
    }

    def r(x: float | None, decimals: int = 6) -> float | None:
        return json_number(x, decimals=decimals)

    diag = {
        "scale": {"value": r(scale.scale), "sigma": r(scale.sigma), "method": scale.method,
                  "basis_size": scale.basis_size, "by_basis_size": {str(k): r(v) for k, v in scale.by_k.items()}},
        "trajectory_basis_scale": None if basis_est is None else {
            "value": r(basis_est.scale), "sigma": r(basis_est.sigma), "basis_size": basis_est.basis_size},
        "floor_scale": None if floor_est is None else {"value": r(floor_est.scale), "sigma": r(floor_est.sigma)},
        "floor_world": None if floor is None else {"normal": [r(v) for v in floor[0]],
                                                   "d_m": r(floor[1] * scale.scale)},
        "reprojection_rms_px": r(fit.rms_px),
        "reprojection_inlier_rms_px": r(fit.inlier_rms_px),
        "posed_frames": int(posed.sum()),
        "filled_frames": [int(f) for f in np.flatnonzero(filled)],
        "shape_m": [[r(v) for v in p] for p in S],
        "torso_lengths_m": {k: r(v) for k, v in lengths.items()},
        "up_world": [r(v) for v in up],
        "lean_prior_up": lean_up_source,
        "depth_turn": torso_depth is not None and bool(np.isfinite(options.depth_turn_sigma_m)),
        "frontal_or_back_frames": _frontal_or_back(fit, posed, tuning.facing_max_angle_deg),
        "shape_refused": shape_refused,
        "torso_proportions": None if proportions is None else {
            **{k: r(v, 4) for k, v in zip(("spine", "hip_width", "shoulder_width"), proportions["ratio"])},
            "legs": r(proportions["legs"], 4)},
    }
    motion = Motion(X, kp.fps, TORSO_JOINTS, "m", diag)
    return RootResult(motion, metric, scale, fit, filled, lengths, diag)


def torso_measures(shape: np.ndarray) -> np.ndarray:
    """(3,) a torso shape's (6, 3) hip width, shoulder width and spine (pelvis to neck), metres."""
    ji = {j: i for i, j in enumerate(TORSO_JOINTS)}
    return np.array([np.linalg.norm(shape[ji[a]] - shape[ji[b]])
                     for a, b in (("l_hip", "r_hip"), ("l_shoulder", "r_shoulder"), ("neck", "pelvis"))])


def shape_out_of_range(shape: np.ndarray, template: np.ndarray, max_ratio: float) -> dict[str, float]:
    """The measures of ``shape`` (hip width, shoulder width, spine) more than ``max_ratio`` times its
    template's or less than its inverse, each with its ratio to the template's.

    One still camera cannot tell a torso's width from its turn (a wide torso turned away projects as a
    narrow one facing the camera), and a weak prior on the shape loses to a hundred frames of a
    detector's surface points: on a real back view the shoulders came out 0.73 m wide, twice the
    template's, with the torso turned 40 degrees too far (docs/root.md). No adult's torso is half or one
    and a half times what their height gives.
    """
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = torso_measures(shape) / torso_measures(template)
    names = ("hip width", "shoulder width", "spine")
    return {n: float(q) for n, q in zip(names, ratio) if not (1.0 / max_ratio <= q <= max_ratio)}


def _torso_given(skeleton: Skeleton | None) -> bool:
    if skeleton is None:
        return False
    return all(j in skeleton.joints and np.isfinite(skeleton.length(j)) for j in ("l_hip", "neck", "l_shoulder"))


def subject_proportions(kp: Keypoints2D, cams: CameraTrack, fit: TorsoFit, definition: KeypointDefinition,
                        height_m: float, tuning: RootTuning = DEFAULT_ROOT_TUNING) -> dict | None:
    """The subject's torso, fitted from the sequence: its spine and widths against its legs.

    Every bone's image length times the torso's depth is its length foreshortened; its
    ``tuning.proportions_percentile`` over the frames is about its length where it is seen side-on. The legs (hip to knee to ankle) and the
    spine (for joint centres, the pelvis to the head) together stand for a fixed fraction of the height,
    ``0.491 + definition.spine`` (plus the head's); the common factor that maps them onto it corrects the
    depth of the first fit, and the spine and the widths follow. A subject's torso varies about the table by several per cent (rigs and people differ), which
    a template from the height alone cannot follow. The widths are measured on the frames that face the
    camera or turn their back to it (the table's where there are too few, or where a width moves more
    than ``tuning.proportions_max_change`` from it: a torso seen mostly side-on). Returns {"template",
    "ratio" (each length over the table's), "legs" (thigh and shank over the table's, for the floor's
    scale; within about 20% of 1 whenever the spine is)}, or None when the legs or the spine are not seen
    or the spine moves more than ``tuning.proportions_max_change``.
    """
    need = ("pelvis", "l_hip", "r_hip", "neck", "l_shoulder", "r_shoulder", "l_knee", "r_knee", "l_ankle", "r_ankle")
    if not all(j in kp.joints for j in need):
        return None
    # the head as well where it is a joint centre, about on the spine's line: pelvis to head, the legs with it,
    # are 0.874 of the height in the table, not 0.756, so less of the height rests on the table's proportions
    # (legs and spine make 0.69 to 0.75 of the ankle-to-head height of CMU subjects). A detector's head is the nose,
    # whose image length follows where the face looks: left out
    joint_head = definition.name == "joint-centres" and "head" in kp.joints
    P = {j: normalized_keypoints(cams, kp, (j,))[0][:, 0] for j in need + (("head",) if joint_head else ())}
    z = fit.t[:, 2]

    # the widths are seen side-on only from the front or the back: those frames alone measure them
    with np.errstate(invalid="ignore"):
        ray = fit.t / np.linalg.norm(fit.t, axis=1, keepdims=True)
        facing = np.abs(np.sum(fit.R[:, :, 2] * ray, axis=1)) > np.cos(np.radians(tuning.proportions_facing_deg))

    def length(a: str, b: str, frames: np.ndarray | None = None) -> float:
        v = np.linalg.norm(P[a] - P[b], axis=-1) * z
        v = v[np.isfinite(v) & (True if frames is None else frames)]
        enough = len(v) >= tuning.proportions_min_frames
        return float(np.percentile(v, tuning.proportions_percentile)) if enough else float("nan")

    thigh = 0.5 * (length("l_hip", "l_knee") + length("r_hip", "r_knee"))
    shank = 0.5 * (length("l_knee", "l_ankle") + length("r_knee", "r_ankle"))
    spine = length("pelvis", "neck")
    hips, shoulders = length("l_hip", "r_hip", facing), length("l_shoulder", "r_shoulder", facing)
    if not np.all(np.isfinite([thigh, shank, spine])):
        return None
    leg_fraction = LENGTH_FRACTION_OF_HEIGHT["l_knee"] + LENGTH_FRACTION_OF_HEIGHT["l_ankle"]
    measured, fraction = thigh + shank + spine, leg_fraction + definition.spine
    # pelvis to head as one segment: 2 px of noise lengthen a short bone's high percentile (the head's alone
    # came out ~10% long against the spine's ~5% on the synthetic scenes)
    upper = length("pelvis", "head") if joint_head else float("nan")
    if np.isfinite(upper):
        measured, fraction = thigh + shank + upper, fraction + float(np.linalg.norm(definition.head))
    k = measured / (fraction * height_m)
    table = np.array([definition.spine, 2 * definition.hip_half, 2 * definition.shoulder_half]) * height_m
    ratio = np.array([spine, hips, shoulders]) / k / table
    ratio = np.where(np.isfinite(ratio), ratio, 1.0)  # widths never seen from the front: the table's
    implausible = np.abs(ratio - 1) > tuning.proportions_max_change
    if implausible[0]:
        log.info("root: the torso's proportions from the images (%s of the table) are implausible; the table's kept",
                 np.round(ratio, 2).tolist())
        return None
    if implausible[1:].any():
        # a width squeezed by a torso seen mostly side-on says nothing about the spine, which sets the depth
        log.info("root: the torso's %s from the images is implausible (%s of the table); the table's kept for it",
                 " and ".join(n for n, bad in zip(("hip width", "shoulder width"), implausible[1:]) if bad),
                 np.round(ratio, 2).tolist())
        ratio = np.where(implausible, 1.0, ratio)
    d = replace(definition, spine=definition.spine * ratio[0], hip_half=definition.hip_half * ratio[1],
                shoulder_half=definition.shoulder_half * ratio[2])
    legs = (thigh + shank) / k / (leg_fraction * height_m)
    return {"template": torso_template(None, height_m, d), "ratio": ratio, "legs": float(legs)}


def _frontal_or_back(fit: TorsoFit, posed: np.ndarray, max_angle_deg: float) -> int:
    """Posed frames whose torso faces the camera, or turns its back, within ``max_angle_deg``: the frames
    that fix its turn (seen edge-on, a torso's two planar solutions both fit)."""
    f = np.flatnonzero(posed)
    if len(f) == 0:
        return 0
    forward = fit.R[f][:, :, 2]
    ray = fit.t[f] / np.linalg.norm(fit.t[f], axis=1, keepdims=True)
    return int(np.sum(np.abs(np.sum(forward * ray, axis=1)) > np.cos(np.radians(max_angle_deg))))


def _leg_length(skeleton: Skeleton | None, height_m: float, fitted_ratio: float | None = None) -> float:
    """Hip to floor: the thigh and shank (given, else the table's, times the subject's fitted ratio of
    :func:`subject_proportions` where there is one) and the ankle's height."""
    L = dict(zip(JOINTS, anthropometric_lengths(height_m)))
    if fitted_ratio is not None and np.isfinite(fitted_ratio):
        L["l_knee"], L["l_ankle"] = L["l_knee"] * fitted_ratio, L["l_ankle"] * fitted_ratio
    if skeleton is not None:
        for j in ("l_knee", "l_ankle"):
            if j in skeleton.joints and np.isfinite(skeleton.length(j)):
                L[j] = skeleton.length(j)
    # Winter: ankle height 0.039 H
    return L["l_knee"] + L["l_ankle"] + 0.039 * height_m


def torso_up(fit: TorsoFit, cams: CameraTrack) -> np.ndarray:
    """Unit "up" in the cameras' world from the torso: the mean spine direction (scale-free)."""
    D, _ = camera_offsets(fit, cams)
    spine = D[:, TORSO_JOINTS.index("neck")] - D[:, TORSO_JOINTS.index("pelvis")]
    spine = spine[np.isfinite(spine).all(axis=1)]
    up = np.mean(spine / np.linalg.norm(spine, axis=1, keepdims=True), axis=0)
    return up / np.linalg.norm(up)


def find_floor(points: np.ndarray, up: np.ndarray, camera_centres: np.ndarray, *, max_tilt_deg: float = 25.0,
               min_points: int = 50, seed: int = 0, tuning: RootTuning = DEFAULT_ROOT_TUNING
               ) -> tuple[np.ndarray, float] | None:
    """The floor plane ``n . X = d`` among structure-from-motion points, or None.

    ``up`` need only be rough (the torso's mean spine direction leans with the
    walker's posture, about 10 degrees). The floor is looked for at the lowest
    well-populated level (at least 0.3 of the most populated) of the points'
    heights along ``up`` below the lowest camera (a hand-held or tripod camera is above the floor); a RANSAC plane
    (normal within ``max_tilt_deg`` of ``up``) is fitted to the points around
    that level and refined by least squares on its inliers. Works in the
    points' own (unknown) units: distances are fractions of the height span.
    """
    P = np.asarray(points, dtype=float)
    P = P[np.isfinite(P).all(axis=1)]
    if len(P) < min_points:
        return None
    h = P @ up
    top = float(np.nanmin(camera_centres[np.isfinite(camera_centres).all(axis=1)] @ up))
    below = h < top
    if below.sum() < min_points:
        return None
    span = top - np.percentile(h[below], 1)
    if span <= 0:
        return None
    width = span / tuning.floor_bins
    bins = np.arange(top - span, top + width, width)
    counts, edges = np.histogram(h[below], bins=bins)
    # the floor is the lowest of the well-populated levels: a camera passing close by sees more of a box's
    # or a table's top than of the floor, which is nonetheless below them
    k = int(np.flatnonzero(counts >= tuning.floor_level_fraction * counts.max())[0])
    level = 0.5 * (edges[k] + edges[k + 1])
    region = P[below & (np.abs(h - level) < tuning.floor_band_bins * width)]
    if len(region) < min_points:
        return None
    rng = np.random.default_rng(seed)
    cos_max = np.cos(np.radians(max_tilt_deg))
    tol = tuning.floor_inlier_bins * width
    best_n, best_d, best_count = None, 0.0, 0
    for _ in range(tuning.floor_ransac_iterations):
        a, b, c = region[rng.choice(len(region), 3, replace=False)]
        n = np.cross(b - a, c - a)
        norm = np.linalg.norm(n)
        if norm < 1e-12:
            continue
        n = n / norm
        if n @ up < 0:
            n = -n
        if n @ up < cos_max:
            continue
        d = float(n @ a)
        count = int(np.sum(np.abs(region @ n - d) < tol))
        if count > best_count:
            best_n, best_d, best_count = n, d, count
    if best_n is None or best_count < min_points:
        return None
    n, d = best_n, best_d
    for _ in range(3):
        inl = region[np.abs(region @ n - d) < tol]
        c = inl.mean(axis=0)
        _, _, Vt = np.linalg.svd(inl - c, full_matrices=False)
        n = Vt[2] if Vt[2] @ up > 0 else -Vt[2]
        d = float(n @ c)
    return n, d
