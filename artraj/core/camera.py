"""Pinhole cameras: intrinsics, per-frame poses, projection and rays.

Conventions (docs/formats.md): OpenCV axes (x right, y down, z forward), the centre
of the top-left pixel at (0, 0), ``X_cam = R X_world + t`` with
``T_cam_world = [[R, t], [0, 1]]``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


def check_rigid(T: np.ndarray, *, atol: float = 1e-6) -> str | None:
    """Why the (4, 4) matrix is not a rigid transform, or None if it is."""
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4):
        return f"shape {T.shape}, expected (4, 4)"
    if not np.all(np.isfinite(T)):
        return "non-finite entries"
    if not np.allclose(T[3], [0, 0, 0, 1], atol=atol):
        return f"last row {T[3].tolist()}, expected [0, 0, 0, 1]"
    R = T[:3, :3]
    err = np.abs(R @ R.T - np.eye(3)).max()
    if err > max(atol, 1e-5):
        return f"rotation part not orthonormal (max |R R^T - I| = {err:.2e})"
    if np.linalg.det(R) < 0:
        return "rotation part has determinant -1 (a reflection)"
    return None


def invert_rigid(T: np.ndarray) -> np.ndarray:
    """Inverse of (*, 4, 4) rigid transforms."""
    T = np.asarray(T, dtype=float)
    R = T[..., :3, :3]
    t = T[..., :3, 3]
    out = np.zeros_like(T)
    Rt = np.swapaxes(R, -1, -2)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, t)
    out[..., 3, 3] = 1.0
    return out


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics with OpenCV distortion (k1, k2, p1, p2, k3)."""

    width: int
    height: int
    K: np.ndarray
    dist: np.ndarray = field(default_factory=lambda: np.zeros(5))

    def __post_init__(self) -> None:
        K = np.asarray(self.K, dtype=float)
        dist = np.asarray(self.dist, dtype=float)
        if K.shape != (3, 3):
            raise ValueError(f"{K.shape=} but expected (3, 3)")
        if dist.shape != (5,):
            raise ValueError(f"{dist.shape=} but expected (5,) (k1, k2, p1, p2, k3)")
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"image size {self.width}x{self.height} must be positive")
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "dist", dist)

    @staticmethod
    def from_fov(width: int, height: int, hfov_deg: float = 60.0) -> Intrinsics:
        f = 0.5 * width / np.tan(np.radians(hfov_deg) / 2)
        K = np.array([[f, 0, (width - 1) / 2], [0, f, (height - 1) / 2], [0, 0, 1.0]])
        return Intrinsics(width, height, K)


@dataclass(frozen=True)
class CameraTrack:
    """One camera over F frames.

    Attributes:
        intrinsics: shared intrinsics.
        T_cam_world: (F, 4, 4); NaN for a frame the camera stage could not place.
        units: "m" or "unknown".
        K_per_frame: optional (F, 3, 3) per-frame K overriding the shared one.
        up_world: optional (3,) unit "up" in world coordinates.
    """

    intrinsics: Intrinsics
    T_cam_world: np.ndarray
    units: str = "m"
    K_per_frame: np.ndarray | None = None
    up_world: np.ndarray | None = None

    def __post_init__(self) -> None:
        T = np.asarray(self.T_cam_world, dtype=float)
        if T.ndim != 3 or T.shape[1:] != (4, 4):
            raise ValueError(f"{T.shape=} but expected (F, 4, 4)")
        object.__setattr__(self, "T_cam_world", T)
        if self.units not in ("m", "unknown"):
            raise ValueError(f"units {self.units!r}, expected 'm' or 'unknown'")

    @property
    def n_frames(self) -> int:
        return self.T_cam_world.shape[0]

    @property
    def valid(self) -> np.ndarray:
        """(F,) bool: frames with a pose."""
        return np.all(np.isfinite(self.T_cam_world.reshape(self.n_frames, -1)), axis=1)

    def K(self) -> np.ndarray:
        """(F, 3, 3) intrinsic matrix of every frame."""
        if self.K_per_frame is not None:
            return np.asarray(self.K_per_frame, dtype=float)
        return np.broadcast_to(self.intrinsics.K, (self.n_frames, 3, 3))

    def centers_world(self) -> np.ndarray:
        """(F, 3) camera centres in world coordinates (NaN where no pose)."""
        R = self.T_cam_world[:, :3, :3]
        t = self.T_cam_world[:, :3, 3]
        return -np.einsum("fji,fj->fi", R, t)

    def project(self, points_world: np.ndarray) -> np.ndarray:
        """Project (F, N, 3) world points to (F, N, 2) pixels (NaN behind the camera).

        Lens distortion is applied when present (OpenCV's model).
        """
        X = np.asarray(points_world, dtype=float)
        R = self.T_cam_world[:, None, :3, :3]
        t = self.T_cam_world[:, None, :3, 3]
        Xc = np.einsum("fnij,fnj->fni", R, X) + t
        z = Xc[..., 2]
        with np.errstate(invalid="ignore", divide="ignore"):
            xn = Xc[..., :2] / z[..., None]
        xn = distort(xn, self.intrinsics.dist)
        K = self.K()
        uv = np.einsum("fij,fnj->fni", K[:, :2, :2], xn) + K[:, None, :2, 2]
        uv[~(z > 0)] = np.nan
        return uv

    def normalized(self, points_px: np.ndarray) -> np.ndarray:
        """(F, N, 2) pixels to undistorted normalised image coordinates (z = 1), each frame by its K."""
        uv = np.asarray(points_px, dtype=float)
        Kinv = np.linalg.inv(self.K())
        xn = np.einsum("fij,fnj->fni", Kinv[:, :2, :2], uv) + Kinv[:, None, :2, 2]
        return undistort(xn, self.intrinsics.dist)

    def rays_world(self, keypoints_px: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Back-project (F, N, 2) pixels to rays: centres (F, 3) and unit directions (F, N, 3)."""
        xn = self.normalized(keypoints_px)
        rays_in_cam = np.concatenate([xn, np.ones_like(xn[..., :1])], axis=-1)
        R = self.T_cam_world[:, None, :3, :3]
        d = np.einsum("fnji,fnj->fni", R, rays_in_cam)
        d /= np.linalg.norm(d, axis=-1, keepdims=True)
        return self.centers_world(), d


def distort(xn: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """Apply OpenCV radial-tangential distortion to (*, 2) normalised points."""
    k1, k2, p1, p2, k3 = np.asarray(dist, dtype=float)
    if not np.any(dist):
        return xn
    x, y = xn[..., 0], xn[..., 1]
    r2 = x * x + y * y
    radial = 1 + k1 * r2 + k2 * r2**2 + k3 * r2**3
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return np.stack([xd, yd], axis=-1)


def undistort(xd: np.ndarray, dist: np.ndarray, iterations: int = 20) -> np.ndarray:
    """Invert :func:`distort` by fixed-point iteration (as OpenCV's undistortPoints)."""
    if not np.any(dist):
        return xd
    k1, k2, p1, p2, k3 = np.asarray(dist, dtype=float)
    x, y = xd[..., 0].copy(), xd[..., 1].copy()
    for _ in range(iterations):
        r2 = x * x + y * y
        radial = 1 + k1 * r2 + k2 * r2**2 + k3 * r2**3
        dx = 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        dy = p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        x = (xd[..., 0] - dx) / radial
        y = (xd[..., 1] - dy) / radial
    return np.stack([x, y], axis=-1)


def look_at(center_world: np.ndarray, target_world: np.ndarray, up_world: np.ndarray) -> np.ndarray:
    """(4, 4) T_cam_world of a camera at ``center`` looking at ``target`` (OpenCV axes).

    The image is upright: world ``up`` projects towards smaller image y
    (camera y points down), and x points to the right of the view.
    """
    c = np.asarray(center_world, dtype=float)
    z = np.asarray(target_world, dtype=float) - c
    z /= np.linalg.norm(z)
    x = np.cross(z, np.asarray(up_world, dtype=float))
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = -R @ c
    return T
