"""Per-frame tracks of joints: 2D keypoints and 3D motion.

Missing values are NaN (with the masks below), never dropped and never zero.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .skeleton import JOINTS


def json_number(x: float | None, *, sig: int | None = None, decimals: int | None = None) -> float | None:
    """A number for the JSON diagnostics of a stage: None for None, NaN or infinity; else rounded
    to ``sig`` significant digits, then to ``decimals`` places (neither: as it is)."""
    if x is None or not math.isfinite(x):
        return None
    x = float(x)
    if sig is not None:
        x = float(f"{x:.{sig}g}")
    if decimals is not None:
        x = round(x, decimals)
    return x


@dataclass(frozen=True)
class Keypoints2D:
    """2D joints of one person over F frames.

    Attributes:
        joints: J joint names.
        points_px: (F, J, 2) pixels, OpenCV convention; NaN where not seen.
        scores: (F, J) detector confidence in [0, 1]; NaN where not seen.
        image_size: (width, height) in pixels.
        fps: frames per second.
        depth_px: optional (F, J) depth of each joint relative to the hips' midpoint as the detector
            guessed it (MediaPipe's ``z``), pixels at the image's scale, smaller = nearer the
            camera; NaN where not given. None when the detector gives none.
    """

    points_px: np.ndarray
    scores: np.ndarray
    image_size: tuple[int, int]
    fps: float
    joints: tuple[str, ...] = JOINTS
    depth_px: np.ndarray | None = None

    def __post_init__(self) -> None:
        p = np.asarray(self.points_px, dtype=float)
        s = np.asarray(self.scores, dtype=float)
        if p.ndim != 3 or p.shape[1:] != (len(self.joints), 2):
            raise ValueError(f"{p.shape=} but expected (F, {len(self.joints)}, 2)")
        if s.shape != p.shape[:2]:
            raise ValueError(f"{s.shape=} but expected {p.shape[:2]}")
        object.__setattr__(self, "points_px", p)
        object.__setattr__(self, "scores", s)
        object.__setattr__(self, "image_size", (int(self.image_size[0]), int(self.image_size[1])))
        if self.depth_px is not None:
            d = np.asarray(self.depth_px, dtype=float)
            if d.shape != p.shape[:2]:
                raise ValueError(f"depth_px shape {d.shape} but expected {p.shape[:2]}")
            object.__setattr__(self, "depth_px", d)

    def select(self, joints: tuple[str, ...]) -> Keypoints2D:
        """These keypoints (scores, depths) for ``joints``, in that order."""
        idx = [self.joints.index(j) for j in joints]
        depth = None if self.depth_px is None else self.depth_px[:, idx]
        return Keypoints2D(self.points_px[:, idx], self.scores[:, idx], self.image_size, self.fps, tuple(joints), depth)

    @property
    def n_frames(self) -> int:
        return self.points_px.shape[0]

    @property
    def seen(self) -> np.ndarray:
        """(F, J) bool: joints with a keypoint."""
        return np.all(np.isfinite(self.points_px), axis=-1)

    def joint(self, name: str) -> np.ndarray:
        """(F, 2) pixels of one joint."""
        return self.points_px[:, self.joints.index(name)]


@dataclass(frozen=True)
class Motion:
    """3D joint positions over F frames (root.json and motion.json).

    Attributes:
        joints: J joint names.
        positions_world: (F, J, 3) in world coordinates; NaN where unknown.
        fps: frames per second.
        units: "m" or "unknown".
        diagnostics: free-form, JSON-serialisable, documented by its writer.
        sigma_m: optional (F, J) marginal standard deviation in metres.
    """

    positions_world: np.ndarray
    fps: float
    joints: tuple[str, ...] = JOINTS
    units: str = "m"
    diagnostics: dict = field(default_factory=dict)
    sigma_m: np.ndarray | None = None

    def __post_init__(self) -> None:
        X = np.asarray(self.positions_world, dtype=float)
        if X.ndim != 3 or X.shape[1:] != (len(self.joints), 3):
            raise ValueError(f"{X.shape=} but expected (F, {len(self.joints)}, 3)")
        object.__setattr__(self, "positions_world", X)
        if self.sigma_m is not None:
            s = np.asarray(self.sigma_m, dtype=float)
            if s.shape != X.shape[:2]:
                raise ValueError(f"{s.shape=} but expected {X.shape[:2]}")
            object.__setattr__(self, "sigma_m", s)
        if self.units not in ("m", "unknown"):
            raise ValueError(f"units {self.units!r}, expected 'm' or 'unknown'")

    @property
    def n_frames(self) -> int:
        return self.positions_world.shape[0]

    def joint(self, name: str) -> np.ndarray:
        """(F, 3) positions of one joint."""
        return self.positions_world[:, self.joints.index(name)]

    def subset(self, joints: tuple[str, ...]) -> Motion:
        idx = [self.joints.index(j) for j in joints]
        sigma = None if self.sigma_m is None else self.sigma_m[:, idx]
        return Motion(self.positions_world[:, idx], self.fps, tuple(joints), self.units, dict(self.diagnostics), sigma)
