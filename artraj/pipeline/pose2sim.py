"""Calibrated multi-view data as Pose2Sim ships it: Qualisys calibration, weighted DLT triangulation.

The development check on real video (``benchmarks.real``) triangulates a
multi-view reference from the four calibrated views of Pose2Sim's demo. This
module reads their calibration and triangulates.

**The Qualisys ``.qca.txt`` calibration** (an XML file, one ``<camera>`` per
camera), read as Pose2Sim's ``read_qca`` and ``calib_qca_fun`` read it
(``Pose2Sim/calibration.py``, commit f7b39c7):

- ``intrinsic``: ``focalLengthU/V`` and ``centerPointU/V`` are in sensor units
  of 1/64 pixel, so divided by 64 (and by the binning factor, 1 unless the
  camera binned pixels); the centre is then shifted by the video window's
  ``fov_video`` ``left`` and ``top``. The image size is ``right - left + 1``
  by ``bottom - top + 1``. The distortion ``radialDistortion1/2/3``,
  ``tangentalDistortion1/2`` is OpenCV's ``k1, k2, k3, p1, p2`` on
  normalised coordinates, taken as stored. (Pose2Sim divides it by 64 too;
  on the demo the difference is immaterial: see ``DISTORTION_SCALE``.)
- ``transform``: ``x, y, z`` are the camera centre in the world, millimetres;
  ``r11 .. r33`` (row-major, ``M[i][j] = r{i+1}{j+1}``) is the camera's
  orientation in Qualisys's camera axes, which look along -z with y up.
  In OpenCV axes (x right, y down, z forward) this is a half turn about the
  camera's x axis: ``R_cam_world = diag(1, -1, -1) M`` and
  ``t_cam_world = -R_cam_world C``. Pose2Sim writes the same as
  ``world_to_camera_persp`` of ``M^T`` then ``rotate_cam(ang_x=pi)``.
- ``viewrotation`` and the image size: the demo's file is already the
  portrait calibration of the portrait videos (1088 x 1920, ``source=
  "calibration_qca_rotated"``, ``viewrotation="0"``), so pixels are the
  video's pixels as decoded. A file with ``viewrotation`` other than 0 is
  refused rather than guessed at.
- Pixel origin: Qualisys's sensor coordinates are taken to put the first
  pixel's centre at 0, as artraj does (the 1/64-pixel units leave at most
  half a pixel of doubt, well under a detector's noise).

The world is Qualisys's: z up, metres.

**Triangulation** is the linear (DLT) method of Hartley & Zisserman,
*Multiple View Geometry* (2nd ed.), sec. 12.2, on undistorted normalised
coordinates, each view's two equations weighted by the keypoint's score as
Pose2Sim's ``weighted_triangulation`` does.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from artraj.core.camera import Intrinsics, distort, undistort

from .errors import InputError

#: Qualisys stores focal length and principal point in 1/64 pixel.
SENSOR_UNITS_PER_PX = 64.0
#: What the stored distortion coefficients are divided by. Pose2Sim divides them by 64 like the
#: focal length; but they act on normalised coordinates, which have no unit to convert. On the
#: demo the choice is immaterial: the four-view DLT of MediaPipe's keypoints of the man (100
#: frames, every view, no outlier rejection) reprojects with a mean error of 40.80 px as stored
#: and 40.83 px divided by 64; in cam01 the stored coefficients move a point by
#: 3.6 px at the top-left image corner and 9 px at the bottom-right, under 1 px where the man stands.
DISTORTION_SCALE = 1.0
#: Qualisys camera axes (looking along -z, y up) to OpenCV's (z forward, y down)
QUALISYS_TO_OPENCV = np.diag([1.0, -1.0, -1.0])


@dataclass(frozen=True)
class CalibratedCamera:
    """One calibrated camera in OpenCV conventions.

    Attributes:
        name: the camera's serial as the file names it (``cam01``).
        intrinsics: image size, K (3, 3) in pixels, OpenCV distortion (5,).
        R_cam_world: (3, 3) world to camera rotation.
        t_cam_world: (3,) metres: ``X_cam = R_cam_world X_world + t_cam_world``.
        avg_residual: the calibration's own average residual, as stored (Qualisys: mm).
    """

    name: str
    intrinsics: Intrinsics
    R_cam_world: np.ndarray
    t_cam_world: np.ndarray
    avg_residual: float = float("nan")

    @property
    def T_cam_world(self) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = self.R_cam_world
        T[:3, 3] = self.t_cam_world
        return T

    @property
    def center_world(self) -> np.ndarray:
        return -self.R_cam_world.T @ self.t_cam_world

    def project(self, points_world: np.ndarray) -> np.ndarray:
        """(..., 3) world points in metres to (..., 2) pixels, with distortion; NaN behind the camera."""
        X = np.asarray(points_world, dtype=float)
        Xc = X @ self.R_cam_world.T + self.t_cam_world
        z = Xc[..., 2:3]
        with np.errstate(invalid="ignore", divide="ignore"):
            xn = np.where(z > 0, Xc[..., :2] / z, np.nan)
        xd = distort(xn, self.intrinsics.dist)
        K = self.intrinsics.K
        return xd @ K[:2, :2].T + K[:2, 2]

    def normalised(self, points_px: np.ndarray) -> np.ndarray:
        """(..., 2) pixels to undistorted normalised image coordinates (z = 1)."""
        K = self.intrinsics.K
        p = np.asarray(points_px, dtype=float)
        y = (p[..., 1] - K[1, 2]) / K[1, 1]
        x = (p[..., 0] - K[0, 2] - K[0, 1] * y) / K[0, 0]
        return undistort(np.stack([x, y], axis=-1), self.intrinsics.dist)


def _float(path: str, cam: int, elem: ET.Element, key: str) -> float:
    tag = elem.tag
    if key not in elem.attrib:
        raise InputError(f"{path}: cameras/camera[{cam}]/{tag}: no attribute {key!r}, expected a number")
    try:
        return float(elem.attrib[key])
    except ValueError:
        raise InputError(f"{path}: cameras/camera[{cam}]/{tag}@{key}: {elem.attrib[key]!r}, "
                         "expected a number") from None


def _child(path: str, cam: int, elem: ET.Element, tag: str) -> ET.Element:
    child = elem.find(tag)
    if child is None:
        raise InputError(f"{path}: cameras/camera[{cam}]: no <{tag}> element, expected one")
    return child


def read_qca(path: str | os.PathLike[str], binning_factor: int = 1) -> list[CalibratedCamera]:
    """Read a Qualisys ``.qca.txt`` calibration: one :class:`CalibratedCamera` per camera, file order.

    See the module's docstring for the conventions. Raises InputError naming
    the camera and attribute when the file is not such a calibration.
    """
    p = os.fspath(path)
    try:
        root = ET.parse(p).getroot()
    except FileNotFoundError:
        raise InputError(f"{p}: file not found") from None
    except ET.ParseError as e:
        raise InputError(f"{p}: not XML ({e}), expected a Qualisys .qca.txt calibration") from None
    cams = root.findall("cameras/camera")
    if not cams:
        raise InputError(f"{p}: no cameras/camera elements, expected a Qualisys .qca.txt calibration")
    out = []
    for i, cam in enumerate(cams):
        name = cam.attrib.get("serial", f"camera{i + 1}")
        rot = cam.attrib.get("viewrotation", "0")
        if rot not in ("0", "0.0", ""):
            raise InputError(f"{p}: cameras/camera[{i}]@viewrotation: {rot!r}, expected 0 (a rotated view's "
                             "pixels are not the stored calibration's; rotate the calibration first)")
        fov = _child(p, i, cam, "fov_video")
        left, top = _float(p, i, fov, "left"), _float(p, i, fov, "top")
        width = (_float(p, i, fov, "right") - left + 1) / binning_factor
        height = (_float(p, i, fov, "bottom") - top + 1) / binning_factor
        intr = _child(p, i, cam, "intrinsic")
        s = SENSOR_UNITS_PER_PX * binning_factor
        fx, fy = _float(p, i, intr, "focalLengthU") / s, _float(p, i, intr, "focalLengthV") / s
        cx = _float(p, i, intr, "centerPointU") / s - left
        cy = _float(p, i, intr, "centerPointV") / s - top
        skew = _float(p, i, intr, "skew") / s if "skew" in intr.attrib else 0.0
        K = np.array([[fx, skew, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
        k1, k2, k3 = (_float(p, i, intr, f"radialDistortion{n}") if f"radialDistortion{n}" in intr.attrib
                      else 0.0 for n in (1, 2, 3))
        p1, p2 = (_float(p, i, intr, f"tangentalDistortion{n}") for n in (1, 2))
        dist = np.array([k1, k2, p1, p2, k3]) / DISTORTION_SCALE
        tr = _child(p, i, cam, "transform")
        M = np.array([[_float(p, i, tr, f"r{a}{b}") for b in (1, 2, 3)] for a in (1, 2, 3)])
        if np.abs(M @ M.T - np.eye(3)).max() > 1e-5 or np.linalg.det(M) < 0:
            raise InputError(f"{p}: cameras/camera[{i}]/transform: r11..r33 not a rotation "
                             f"(max |M M^T - I| = {np.abs(M @ M.T - np.eye(3)).max():.1e}, det {np.linalg.det(M):.3f})")
        C_world_m = np.array([_float(p, i, tr, k) for k in "xyz"]) / 1000.0
        R = QUALISYS_TO_OPENCV @ M
        if not (width >= 1 and height >= 1 and width == int(width) and height == int(height)):
            raise InputError(f"{p}: cameras/camera[{i}]/fov_video: image size {width}x{height}, "
                             "expected positive whole pixels")
        if not (fx > 0 and fy > 0):
            raise InputError(f"{p}: cameras/camera[{i}]/intrinsic: focal lengths {fx:g}, {fy:g} px, expected positive")
        residual = float(cam.attrib.get("avg-residual", "nan"))
        out.append(CalibratedCamera(name, Intrinsics(int(width), int(height), K, dist), R, -R @ C_world_m,
                                    residual))
    return out


def write_intrinsics_json(path: str | os.PathLike[str], camera: CalibratedCamera) -> Path:
    """The camera's ``intrinsics.json`` (docs/formats.md)."""
    from .formats import write_intrinsics

    return write_intrinsics(path, camera.intrinsics)


def triangulate(cameras: list[CalibratedCamera], points_px: np.ndarray, weights: np.ndarray,
                min_views: int = 2) -> np.ndarray:
    """Weighted linear triangulation (DLT, H&Z sec. 12.2) of points seen in several calibrated views.

    Args:
        cameras: V cameras.
        points_px: (V, ..., 2) pixels in each view (distorted, as detected); NaN where not seen.
        weights: (V, ...) weight of each view's two equations (the detector's score); 0 or NaN
            drops the view.
        min_views: points seen (with weight > 0) in fewer views are NaN.
    Returns:
        (..., 3) world points, metres.
    """
    P = np.asarray(points_px, dtype=float)
    W = np.nan_to_num(np.asarray(weights, dtype=float), nan=0.0)
    V = len(cameras)
    if P.shape[0] != V or P.shape[-1] != 2 or W.shape != P.shape[:-1]:
        raise ValueError(f"{P.shape=}, {W.shape=} but expected (V, ..., 2) and (V, ...) with V = {V}")
    W = np.where(np.isfinite(P).all(-1), W, 0.0)
    xn = np.stack([c.normalised(np.nan_to_num(P[v])) for v, c in enumerate(cameras)])  # (V, ..., 2)
    Pm = np.stack([np.hstack([c.R_cam_world, c.t_cam_world[:, None]]) for c in cameras])  # (V, 3, 4)
    shape = P.shape[1:-1]
    xn = xn.reshape(V, -1, 2)
    w = W.reshape(V, -1)
    # rows w (x P3 - P1), w (y P3 - P2) of every view: (N, 2V, 4)
    rx = xn[..., 0, None] * Pm[:, None, 2] - Pm[:, None, 0]
    ry = xn[..., 1, None] * Pm[:, None, 2] - Pm[:, None, 1]
    A = np.concatenate([w[..., None] * rx, w[..., None] * ry], axis=0).transpose(1, 0, 2)
    _, _, Vt = np.linalg.svd(A)
    Xh = Vt[:, -1]
    with np.errstate(invalid="ignore", divide="ignore"):
        X = Xh[:, :3] / Xh[:, 3:]
    X[(w > 0).sum(0) < min_views] = np.nan
    return X.reshape(shape + (3,))


def reprojection_errors(cameras: list[CalibratedCamera], points_world: np.ndarray,
                        points_px: np.ndarray) -> np.ndarray:
    """(V, ...) pixel distance between each view's detection and the projected world point (NaN if either is)."""
    proj = np.stack([c.project(points_world) for c in cameras])
    return np.linalg.norm(proj - np.asarray(points_px, dtype=float), axis=-1)


def mirror_index(joints: tuple[str, ...]) -> np.ndarray:
    """(J,) index of each joint's left/right counterpart (itself for pelvis, neck, head)."""
    def other(j: str) -> str:
        return {"l_": "r_", "r_": "l_"}.get(j[:2], "") + j[2:] if j[:2] in ("l_", "r_") else j

    return np.array([joints.index(other(j)) if other(j) in joints else i for i, j in enumerate(joints)])


def repair_mirrored_views(cameras: list[CalibratedCamera], points_px: np.ndarray, weights: np.ndarray,
                          mirror: np.ndarray, min_gain: float = 0.25) -> np.ndarray:
    """Which views' detections are mirrored (left and right swapped for the whole body) in each frame.

    Per frame, every combination of mirrored and unmirrored views is triangulated and the one
    with the lowest median reprojection error kept, if it lowers that of the detections as given
    by more than ``min_gain`` (a fraction). A combination and its complement (every view
    flipped) fit equally well, the 3D skeleton mirrored with them: the one that flips fewer
    views is taken, since a detector is right more often than not.

    Args:
        points_px: (V, F, J, 2); weights: (V, F, J); mirror: (J,) from :func:`mirror_index`.
    Returns:
        (V, F) bool, True where that view's frame is to be mirrored.
    """
    import itertools

    V, F = points_px.shape[:2]
    combos = [np.array(c, bool) for c in itertools.product([False, True], repeat=V) if sum(c) <= V / 2]
    med = np.full((len(combos), F), np.inf)
    for k, c in enumerate(combos):
        P = np.where(c[:, None, None, None], points_px[:, :, mirror], points_px)
        W = np.where(c[:, None, None], weights[:, :, mirror], weights)
        X = triangulate(cameras, P, W)
        e = reprojection_errors(cameras, X, P)
        with np.errstate(invalid="ignore"):
            e = np.where(np.nan_to_num(W) > 0, e, np.nan)
        with np.errstate(all="ignore"):
            import warnings

            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                m = np.nanmedian(e.reshape(V, F, -1).transpose(1, 0, 2).reshape(F, -1), axis=1)
        med[k] = np.where(np.isfinite(m), m, np.inf)
    best = np.argmin(med, axis=0)  # ties: the first, which flips fewer views (combos come in that order)
    keep = med[best, np.arange(F)] >= (1 - min_gain) * med[0]
    best[keep] = 0  # combos[0] flips nothing
    return np.stack([combos[b] for b in best], axis=1)


def triangulate_robust(cameras: list[CalibratedCamera], points_px: np.ndarray, weights: np.ndarray,
                       max_error_px: float = 15.0, min_views: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Weighted DLT on the largest subset of views that agree, as Pose2Sim's triangulation does.

    For every point, subsets of the views that see it are tried from the largest down; the first
    size at which some subset reprojects within ``max_error_px`` in each of its views gives the
    point (the subset with the lowest mean error at that size). A point no pair of views agrees
    on is NaN.

    Args:
        points_px: (V, ..., 2) pixels; weights: (V, ...) scores (0 or NaN: not seen).
    Returns:
        (..., 3) world points in metres, and (V, ...) bool: the views used for each point.
    """
    import itertools

    P = np.asarray(points_px, dtype=float)
    W = np.nan_to_num(np.asarray(weights, dtype=float), nan=0.0)
    W = np.where(np.isfinite(P).all(-1), W, 0.0)
    V = len(cameras)
    seen = W > 0
    X_out = np.full(P.shape[1:-1] + (3,), np.nan)
    used = np.zeros(P.shape[:-1], bool)
    done = np.zeros(P.shape[1:-1], bool)
    for size in range(V, min_views - 1, -1):
        best_err = np.full(P.shape[1:-1], np.inf)
        best_X = np.full(P.shape[1:-1] + (3,), np.nan)
        best_use = np.zeros(P.shape[:-1], bool)
        for subset in itertools.combinations(range(V), size):
            mask = np.zeros(V, bool)
            mask[list(subset)] = True
            Ws = np.where(mask.reshape((V,) + (1,) * (W.ndim - 1)), W, 0.0)
            ok = (Ws > 0).sum(0) == size  # every view of the subset sees the point
            X = triangulate(cameras, P, Ws, min_views=size)
            e = reprojection_errors(cameras, X, P)
            e_sub = np.where(Ws > 0, e, np.nan)
            with np.errstate(invalid="ignore"):
                worst = np.where(ok, np.nanmax(np.where(Ws > 0, e, -np.inf), axis=0), np.inf)
                mean = np.where(ok, np.nansum(np.nan_to_num(e_sub), axis=0) / size, np.inf)
            better = ~done & ok & (worst <= max_error_px) & (mean < best_err)
            best_err[better] = mean[better]
            best_X[better] = X[better]
            best_use[:, better] = Ws[:, better] > 0
        new = np.isfinite(best_err)
        X_out[new] = best_X[new]
        used[:, new] = best_use[:, new]
        done |= new
    return X_out, used & seen
