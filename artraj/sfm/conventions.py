"""COLMAP's conventions -> this project's, in one place.

COLMAP and OpenCV share the camera axes (x right, y down, z forward), so a
pose needs no axis change: COLMAP's ``cam_from_world`` is ``X_cam = R X_world
+ t``, i.e. our ``T_cam_world`` without its last row. Pixels differ: COLMAP
puts the centre of the top-left pixel at (0.5, 0.5), OpenCV (and artraj) at
(0, 0), so a principal point loses 0.5 on the way in and gains it on the way
out. Images at another resolution scale about the image corner in COLMAP's
continuous coordinates: ``x_colmap' = s x_colmap``.

Camera models (COLMAP's names and parameter orders):

====================  ==========================================  ===================
model                 params                                      OpenCV dist
====================  ==========================================  ===================
SIMPLE_PINHOLE        f, cx, cy                                   0
PINHOLE               fx, fy, cx, cy                              0
SIMPLE_RADIAL         f, cx, cy, k                                (k, 0, 0, 0, 0)
RADIAL                f, cx, cy, k1, k2                           (k1, k2, 0, 0, 0)
OPENCV                fx, fy, cx, cy, k1, k2, p1, p2              (k1, k2, p1, p2, 0)
FULL_OPENCV           fx, fy, cx, cy, k1, k2, p1, p2, k3..k6      (k1, k2, p1, p2, k3) if k4..k6 = 0
====================  ==========================================  ===================
"""

from __future__ import annotations

import numpy as np

from artraj.core.camera import Intrinsics

#: COLMAP camera models this project reads: name -> (fx, fy, cx, cy, first distortion) parameter indices
_LAYOUT: dict[str, tuple[int, int, int, int, int]] = {
    "SIMPLE_PINHOLE": (0, 0, 1, 2, 3),
    "PINHOLE": (0, 1, 2, 3, 4),
    "SIMPLE_RADIAL": (0, 0, 1, 2, 3),
    "RADIAL": (0, 0, 1, 2, 3),
    "OPENCV": (0, 1, 2, 3, 4),
    "FULL_OPENCV": (0, 1, 2, 3, 4),
}
_N_PARAMS = {"SIMPLE_PINHOLE": 3, "PINHOLE": 4, "SIMPLE_RADIAL": 4, "RADIAL": 5, "OPENCV": 8, "FULL_OPENCV": 12}
MODELS: tuple[str, ...] = tuple(_LAYOUT)


def colmap_to_artraj(
    cam_from_world: np.ndarray,
    model: str,
    params: np.ndarray,
    width: int,
    height: int,
    image_size: tuple[int, int] | None = None,
) -> tuple[np.ndarray, Intrinsics]:
    """Convert COLMAP poses and a COLMAP camera to ``T_cam_world`` and :class:`Intrinsics`.

    Args:
        cam_from_world: (*, 3, 4) COLMAP ``cam_from_world`` matrices (NaN for unregistered images pass through).
        model: COLMAP camera model name (see the module docstring).
        params: the camera's parameters, in COLMAP's order and pixel convention.
        width, height: the COLMAP camera's image size in pixels.
        image_size: (width, height) the intrinsics are wanted for (e.g. the
            keypoints' resolution when SfM ran on smaller frames); same aspect
            ratio. None: the camera's own size.

    Returns:
        T_cam_world (*, 4, 4) and the intrinsics at ``image_size`` (OpenCV
        pixel convention, distortion (k1, k2, p1, p2, k3)).
    """
    if model not in _LAYOUT:
        raise ValueError(f"COLMAP camera model {model!r} is not supported, expected one of {', '.join(MODELS)}")
    p = np.asarray(params, dtype=float)
    if p.shape != (_N_PARAMS[model],):
        raise ValueError(f"{p.shape=} but expected ({_N_PARAMS[model]},) parameters for {model}")
    ifx, ify, icx, icy, idist = _LAYOUT[model]
    extra = p[idist:]
    dist = np.zeros(5)
    if model in ("SIMPLE_RADIAL", "RADIAL"):
        dist[: len(extra)] = extra
    elif model == "OPENCV":
        dist[:4] = extra
    elif model == "FULL_OPENCV":
        if np.any(extra[5:] != 0):
            raise ValueError(f"FULL_OPENCV with k4..k6 = {extra[5:].tolist()}: OpenCV's 5-parameter model cannot hold them")
        dist[:] = extra[:5]
    W, H = (width, height) if image_size is None else image_size
    sx, sy = W / width, H / height
    if abs(sx - sy) > 1e-3 * max(sx, sy):
        raise ValueError(f"image size {W}x{H} has another aspect ratio than the COLMAP camera's {width}x{height}")
    K = np.array([[p[ifx] * sx, 0.0, p[icx] * sx - 0.5],
                  [0.0, p[ify] * sy, p[icy] * sy - 0.5],
                  [0.0, 0.0, 1.0]])
    M = np.asarray(cam_from_world, dtype=float)
    if M.shape[-2:] != (3, 4):
        raise ValueError(f"{M.shape=} but expected (*, 3, 4) cam_from_world matrices")
    T = np.zeros(M.shape[:-2] + (4, 4))
    T[..., :3, :] = M
    T[..., 3, 3] = 1.0
    return T, Intrinsics(int(W), int(H), K, dist)


def artraj_to_colmap(intr: Intrinsics, image_size: tuple[int, int] | None = None) -> tuple[str, np.ndarray]:
    """The COLMAP camera model name and parameters equivalent to ``intr`` (the inverse conversion).

    ``image_size``: (width, height) of the images COLMAP will see, if not
    ``intr``'s own (same aspect ratio). PINHOLE without distortion, OPENCV
    when only (k1, k2, p1, p2) are set, FULL_OPENCV (k4..k6 = 0) when k3 is.
    A skewed K cannot be expressed.
    """
    K = intr.K
    if abs(K[0, 1]) > 1e-9 * K[0, 0]:
        raise ValueError(f"K has skew {K[0, 1]:g}; COLMAP camera models have none")
    W, H = (intr.width, intr.height) if image_size is None else image_size
    sx, sy = W / intr.width, H / intr.height
    if abs(sx - sy) > 1e-3 * max(sx, sy):
        raise ValueError(f"image size {W}x{H} has another aspect ratio than the intrinsics' {intr.width}x{intr.height}")
    fx, fy, cx, cy = K[0, 0] * sx, K[1, 1] * sy, (K[0, 2] + 0.5) * sx, (K[1, 2] + 0.5) * sy
    d = intr.dist
    if not np.any(d):
        return "PINHOLE", np.array([fx, fy, cx, cy])
    if d[4] == 0:
        return "OPENCV", np.array([fx, fy, cx, cy, *d[:4]])
    return "FULL_OPENCV", np.array([fx, fy, cx, cy, *d, 0.0, 0.0, 0.0])
