"""A test scene for structure from motion: textured planes seen by a known camera path.

Until (and besides) ``artraj render``, the camera tests need frames whose
true cameras are known exactly. A few planes (a back wall, two boxes, a
floor patch) carry random, non-repeating texture; each is drawn by the
homography it induces, far planes first, so nearer ones occlude them.
Every plane stays in front of every camera, so no clipping is needed.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from artraj.core.camera import CameraTrack, Intrinsics, look_at

UP = np.array([0.0, 1.0, 0.0])


@dataclass(frozen=True)
class Plane:
    origin: np.ndarray  # (3,) world position of texture pixel (0, 0)
    u_axis: np.ndarray  # (3,) world extent of the texture's width
    v_axis: np.ndarray  # (3,) world extent of the texture's height
    texture: np.ndarray  # (h, w, 3) uint8


def texture(rng: np.random.Generator, size: int = 768) -> np.ndarray:
    """Random blobs, rectangles and lines over smooth noise: many distinct SIFT corners."""
    img = cv2.resize(rng.integers(0, 255, (size // 32, size // 32, 3), dtype=np.uint8), (size, size),
                     interpolation=cv2.INTER_CUBIC)
    for _ in range(400):
        colour = tuple(int(c) for c in rng.integers(0, 255, 3))
        x, y = (int(v) for v in rng.integers(0, size, 2))
        r = int(rng.integers(4, 40))
        kind = rng.integers(3)
        if kind == 0:
            cv2.circle(img, (x, y), r, colour, -1)
        elif kind == 1:
            cv2.rectangle(img, (x, y), (x + r, y + int(rng.integers(4, 40))), colour, -1)
        else:
            cv2.line(img, (x, y), (x + int(rng.integers(-60, 60)), y + int(rng.integers(-60, 60))), colour, 3)
    return img


def planes(rng: np.random.Generator) -> list[Plane]:
    """Back wall at z = 9 m, two boxes at 5-6 m, a floor patch: depth for parallax."""
    def plane(o, u, v):
        return Plane(np.array(o, float), np.array(u, float), np.array(v, float), texture(rng))
    return [
        plane([-7, 6, 9], [14, 0, 0], [0, -6, 0]),           # back wall
        plane([-6, 0, 3.5], [12, 0, 0], [0, 0, 5.5]),         # floor, from 3.5 m to 9 m
        plane([-2.5, 1.6, 6], [1.6, 0, 0], [0, -1.6, 0]),     # box front
        plane([1.0, 2.2, 5], [1.4, 0, -0.6], [0, -2.2, 0]),   # box front, turned
    ]


def camera_path(n_frames: int, width: int, height: int, *, moving: bool = True,
                hfov_deg: float = 60.0, slide_m: float = 1.2) -> CameraTrack:
    """A camera 1.5 m high sliding ``slide_m`` sideways (or standing still) and looking at the scene."""
    s = np.linspace(-0.5, 0.5, n_frames) if moving else np.zeros(n_frames)
    T = np.stack([look_at([slide_m * si, 1.5, -0.3 * si], [0.25 * slide_m * si, 1.0, 7.0], UP) for si in s])
    return CameraTrack(Intrinsics.from_fov(width, height, hfov_deg), T, units="m", up_world=UP)


def render(cams: CameraTrack, scene: list[Plane], f: int) -> np.ndarray:
    """(H, W, 3) uint8 image of frame f, far planes drawn first."""
    intr = cams.intrinsics
    R, t = cams.T_cam_world[f, :3, :3], cams.T_cam_world[f, :3, 3]
    img = np.full((intr.height, intr.width, 3), 90, np.uint8)
    depth = [float((R @ (p.origin + 0.5 * p.u_axis + 0.5 * p.v_axis) + t)[2]) for p in scene]
    for i in np.argsort(depth)[::-1]:
        p = scene[i]
        h, w = p.texture.shape[:2]
        # texture pixel (a, b) -> world origin + a/w u + b/h v -> image: one homography per plane
        H = intr.K @ np.column_stack([R @ p.u_axis / w, R @ p.v_axis / h, R @ p.origin + t])
        warped = cv2.warpPerspective(p.texture, H, (intr.width, intr.height), flags=cv2.INTER_LINEAR)
        cover = cv2.warpPerspective(np.full((h, w), 255, np.uint8), H, (intr.width, intr.height),
                                    flags=cv2.INTER_NEAREST)
        img[cover > 0] = warped[cover > 0]
    return img


def write_frames(folder: Path, cams: CameraTrack, scene: list[Plane]) -> list[Path]:
    """Render every frame as ``folder/000000.jpg ...``; returns the paths."""
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for f in range(cams.n_frames):
        path = folder / f"{f:06d}.jpg"
        cv2.imwrite(str(path), render(cams, scene, f), [cv2.IMWRITE_JPEG_QUALITY, 95])
        paths.append(path)
    return paths
