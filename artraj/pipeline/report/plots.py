"""The report's figures, drawn with matplotlib (Agg, no display) into PNG files.

Every function takes the project's types, writes one PNG atomically and
returns its path.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from artraj.core.camera import CameraTrack
from artraj.core.skeleton import PARENTS
from artraj.core.tracks import Keypoints2D, Motion

from ..atomic import atomic_path


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> Path:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100, format="png")
    _pyplot().close(fig)
    return path


def horizontal_axes(up_world: np.ndarray) -> np.ndarray:
    """(2, 3) two unit vectors spanning the ground plane (right-handed with ``up``)."""
    up = np.asarray(up_world, dtype=float) / np.linalg.norm(up_world)
    helper = np.array([1.0, 0, 0]) if abs(up[0]) < 0.9 else np.array([0, 0, 1.0])
    a = np.cross(up, helper)
    a /= np.linalg.norm(a)
    return np.stack([a, np.cross(a, up)])


def camera_and_root(cameras: CameraTrack, motion: Motion, up_world: np.ndarray, path: Path) -> Path:
    """Top view of the camera centres (with viewing directions) and the pelvis, and heights over time."""
    plt = _pyplot()
    H = horizontal_axes(up_world)
    up = np.asarray(up_world, dtype=float) / np.linalg.norm(up_world)
    C = cameras.centers_world()
    root = motion.joint(motion.joints[0]) if "pelvis" not in motion.joints else motion.joint("pelvis")
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 4.6), gridspec_kw={"width_ratios": [1.2, 1]})
    c2, r2 = C @ H.T, root @ H.T
    ax.plot(c2[:, 0], c2[:, 1], "-", color="tab:blue", label="camera centre")
    ax.plot(r2[:, 0], r2[:, 1], "-", color="tab:red", label="root (pelvis)")
    for pts, colour in ((c2, "tab:blue"), (r2, "tab:red")):
        ok = np.flatnonzero(np.isfinite(pts).all(axis=1))
        if len(ok):
            ax.plot(*pts[ok[0]], "o", color=colour)
            ax.plot(*pts[ok[-1]], "s", color=colour)
    valid = np.flatnonzero(cameras.valid)
    if len(valid):
        step = max(1, len(valid) // 12)
        z = cameras.T_cam_world[valid[::step], 2, :3] @ H.T  # optical axis in the world
        span = max(np.ptp(np.concatenate([c2[valid], r2[np.isfinite(r2).all(axis=1)]]), axis=0).max(), 0.5)
        z = z / np.maximum(np.linalg.norm(z, axis=1, keepdims=True), 1e-9) * 0.08 * span
        ax.quiver(c2[valid[::step], 0], c2[valid[::step], 1], z[:, 0], z[:, 1], color="tab:blue", angles="xy",
                  scale_units="xy", scale=1, width=0.004)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("ground axis 1 (m)")
    ax.set_ylabel("ground axis 2 (m)")
    ax.set_title("top view (circle: first frame, square: last; arrows: viewing direction)")
    ax.legend(loc="best", fontsize=8)
    ax.grid(alpha=0.3)
    t = np.arange(motion.n_frames) / motion.fps
    bx.plot(t, C @ up, color="tab:blue", label="camera height")
    bx.plot(t, root @ up, color="tab:red", label="root height")
    bx.set_xlabel("time (s)")
    bx.set_ylabel("height along up (m)")
    bx.legend(loc="best", fontsize=8)
    bx.grid(alpha=0.3)
    fig.tight_layout()
    return _save(fig, path)


def sigma_over_time(motion: Motion, path: Path) -> Path:
    """Marginal standard deviation (mm) of every joint over time."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(11, 3.6))
    t = np.arange(motion.n_frames) / motion.fps
    for i, j in enumerate(motion.joints):
        ax.plot(t, 1000 * motion.sigma_m[:, i], lw=1, label=j)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("marginal std (mm)")
    ax.set_title("smoothing: marginal standard deviation per joint (least certain direction)")
    ax.legend(ncol=8, fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.22))
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return _save(fig, path)


def error_over_time(truth: Motion, curves: dict[str, Motion], path: Path) -> Path:
    """Mean joint error (mm) per frame of each motion against the truth."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(11, 3.2))
    t = np.arange(truth.n_frames) / truth.fps
    for name, m in curves.items():
        idx = [truth.joints.index(j) for j in m.joints]
        err = np.linalg.norm(m.positions_world - truth.positions_world[:, idx], axis=-1)
        ax.plot(t, 1000 * np.nanmean(err, axis=1), lw=1.2, label=f"{name} (mean {1000 * np.nanmean(err):.0f} mm)")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("mean joint error (mm)")
    ax.set_title("error against the synthetic ground truth (truth/motion.json)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return _save(fig, path)


def overlay(frame: int, image: np.ndarray | None, keypoints: Keypoints2D, motion: Motion, cameras: CameraTrack,
            path: Path) -> Path:
    """One frame with its 2D keypoints (dots) and the motion's reprojected skeleton (lines).

    ``image`` is (H, W, 3) RGB, or None for a grey canvas of the keypoints' image size.
    """
    plt = _pyplot()
    w, h = keypoints.image_size
    fig = plt.figure(figsize=(6.4, 6.4 * h / w))
    ax = fig.add_axes((0, 0, 1, 1))
    if image is not None:
        ax.imshow(image, extent=(-0.5, image.shape[1] - 0.5, image.shape[0] - 0.5, -0.5))
    else:
        fig.patch.set_facecolor("0.85")
    uv = cameras.project(motion.positions_world)[frame] if cameras.valid[frame] else None
    if uv is not None:
        for i, j in enumerate(motion.joints):
            p = PARENTS[j]
            if p in motion.joints:
                k = motion.joints.index(p)
                ax.plot(uv[[i, k], 0], uv[[i, k], 1], "-", color="yellow" if j.startswith("l_") else "cyan", lw=2)
    for i in range(len(keypoints.joints)):
        x, y = keypoints.points_px[frame, i]
        if np.isfinite(x):
            ax.plot(x, y, "o", ms=5, mfc="red", mec="white", mew=0.8)
    ax.set_xlim(-0.5, w - 0.5)
    ax.set_ylim(h - 0.5, -0.5)
    ax.text(8, 24, f"frame {frame}", color="white", fontsize=11, bbox={"facecolor": "black", "alpha": 0.5, "lw": 0})
    ax.set_axis_off()
    return _save(fig, path)
