"""Render a synthetic scene to frames, a video, person masks and detector keypoints.

One frame: the room and boxes (:func:`artraj.pipeline.rendering.scene.draw_scene`),
then the body ray-cast against the scene's depth
(:func:`artraj.pipeline.rendering.body.draw_body`), then the occlusion test of every
joint (:func:`artraj.pipeline.rendering.body.hidden_joints`).
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from artraj.core.synthetic import Scene as SyntheticScene

from .body import draw_body, hidden_joints
from .scene import Scene, build_scene, draw_scene

#: Direction towards the key light, world frame (Y-up): high, in front and to one side.
LIGHT_WORLD = np.array([0.4, 1.0, 0.3]) / np.linalg.norm([0.4, 1.0, 0.3])


@dataclass(frozen=True)
class Frame:
    """One rendered frame.

    Attributes:
        image: (H, W, 3) uint8 BGR.
        mask: (H, W) bool, the visible person.
        hidden: (15,) int8, why each joint is not seen (:data:`artraj.pipeline.rendering.body.SEEN` ...).
        uv_px: (15, 2) the true projection of the joints in this frame.
    """

    index: int
    image: np.ndarray
    mask: np.ndarray
    hidden: np.ndarray
    uv_px: np.ndarray


def room_for(synthetic: SyntheticScene, rng: np.random.Generator, n_boxes: int = 14, occluder: bool = False) -> Scene:
    """A room with boxes around the subject's and the camera's paths (``occluder``: see :func:`build_scene`)."""
    pelvis = synthetic.motion.joint("pelvis")
    cams = synthetic.cameras.centers_world()
    return build_scene(rng, pelvis[:, [0, 2]], cams[:, [0, 2]], n_boxes=n_boxes, occluder=occluder)


def render_frame(synthetic: SyntheticScene, room: Scene, f: int) -> Frame:
    """Render frame ``f`` of a synthetic scene inside ``room``."""
    cams = synthetic.cameras
    intr = cams.intrinsics
    if np.any(intr.dist):
        raise ValueError("the renderer draws pinhole images; lens distortion is not supported")
    T = cams.T_cam_world[f]
    K = cams.K()[f]
    view = draw_scene(room, T, K, intr.width, intr.height)
    X = synthetic.motion.positions_world[f]
    joints_cam = X @ T[:3, :3].T + T[:3, 3]
    body = draw_body(view.image, view, joints_cam, K, T[:3, :3] @ LIGHT_WORLD)
    mask = np.zeros((intr.height, intr.width), bool)
    if body is not None:
        x0, y0, x1, y1 = body.box
        mask[y0:y1, x0:x1] = body.visible
    with np.errstate(invalid="ignore", divide="ignore"):
        uv = joints_cam[:, :2] / joints_cam[:, 2:3] @ K[:2, :2].T + K[:2, 2]
    uv[~(joints_cam[:, 2] > 0)] = np.nan
    return Frame(f, view.image, mask, hidden_joints(body, view, joints_cam, uv), uv)


def render_frames(synthetic: SyntheticScene, room: Scene) -> Iterator[Frame]:
    for f in range(synthetic.cameras.n_frames):
        yield render_frame(synthetic, room, f)


@dataclass(frozen=True)
class RenderStats:
    """Counts and timings of a render; ``*_cpu_s`` is this process's CPU time (robust on a shared machine)."""

    n_frames: int
    render_s: float  # drawing only, wall clock
    render_cpu_s: float
    total_s: float  # drawing and encoding (JPEG, video, mask PNG), wall clock
    total_cpu_s: float
    hidden: np.ndarray  # (F, 15) int8: 0 seen, 1 hidden by the body, 2 by the scene


def write_frames(
    out: Path,
    synthetic: SyntheticScene,
    room: Scene,
    *,
    frames_dir: Path | None,
    video_path: Path | None,
    masks_dir: Path | None,
    jpeg_quality: int = 92,
    video_bitrate_kbps: int | None = None,
    progress=None,
) -> RenderStats:
    """Render every frame and write it: JPEG frames, an mp4v video, PNG person masks (0/255).

    ``out`` is only used for messages; each destination may be None to skip it.
    ``video_bitrate_kbps``: the mp4v bit rate (None: OpenCV's default, about
    9 Mbit/s for these frames at 960x540).
    Files are written in place: the caller renders into a fresh folder and
    moves it into place when everything has succeeded.
    """
    intr = synthetic.cameras.intrinsics
    size = (intr.width, intr.height)
    writer = None
    if video_path is not None:
        params = [] if video_bitrate_kbps is None else [cv2.VIDEOWRITER_PROP_BITRATE, int(video_bitrate_kbps) * 1000]
        writer = cv2.VideoWriter(str(video_path), cv2.CAP_FFMPEG, cv2.VideoWriter_fourcc(*"mp4v"),
                                 synthetic.motion.fps, size, params)
        if not writer.isOpened():
            raise RuntimeError(f"OpenCV cannot open a video writer for {video_path}")
    for d in (frames_dir, masks_dir):
        if d is not None:
            d.mkdir(parents=True, exist_ok=True)
    hidden = np.zeros((synthetic.cameras.n_frames, synthetic.motion.positions_world.shape[1]), np.int8)
    t_render = c_render = 0.0
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        for f in range(synthetic.cameras.n_frames):
            t1, c1 = time.perf_counter(), time.process_time()
            fr = render_frame(synthetic, room, f)
            t_render += time.perf_counter() - t1
            c_render += time.process_time() - c1
            hidden[f] = fr.hidden
            name = f"{f:06d}"
            if frames_dir is not None:
                ok = cv2.imwrite(str(frames_dir / f"{name}.jpg"), fr.image, [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality])
                if not ok:
                    raise RuntimeError(f"cannot write {frames_dir / name}.jpg")
            if writer is not None:
                writer.write(fr.image)
            if masks_dir is not None:
                cv2.imwrite(str(masks_dir / f"{name}.png"), fr.mask.astype(np.uint8) * 255,
                            [cv2.IMWRITE_PNG_COMPRESSION, 9, cv2.IMWRITE_PNG_BILEVEL, 1])
            if progress is not None:
                progress(f)
    finally:
        if writer is not None:
            writer.release()
    return RenderStats(synthetic.cameras.n_frames, t_render, c_render, time.perf_counter() - t0,
                       time.process_time() - c0, hidden)


def upright(cams):
    """Roll every camera whose image y axis points up by 180 degrees about its optical axis.

    A camera track whose image y axis points up the world would draw an
    upside-down picture (the geometry is the same, rotated by 180 degrees
    about the principal point). A rendered video must look like one from a
    real camera, so such cameras are flipped here. ``artraj.core.camera.look_at``
    builds upright cameras (it did not before), so for the synthetic camera
    paths this is now a no-op, kept for tracks from elsewhere.
    """
    from dataclasses import replace

    T = cams.T_cam_world.copy()
    up = np.array([0.0, 1.0, 0.0]) if cams.up_world is None else np.asarray(cams.up_world)
    flip = T[:, 1, :3] @ up > 0
    T[flip, :2, :] *= -1
    return replace(cams, T_cam_world=T)


def make_rendered_scene(motion, rng: np.random.Generator, options) -> SyntheticScene:
    """:func:`artraj.core.synthetic.make_scene` with upright cameras (see :func:`upright`)."""
    from artraj.core.skeleton import JOINTS
    from artraj.core.synthetic import camera_track, ground_motion, observe, resample

    missing = [j for j in JOINTS if j not in motion.joints]
    if missing:
        raise ValueError(f"the motion lacks artraj15 joints {missing}")
    m = ground_motion(resample(motion.subset(JOINTS), options.fps, options.n_frames, options.start_frame))
    cams = upright(camera_track(options.camera, m, rng, options))
    return SyntheticScene(m, cams, observe(m, cams, rng, options), options)
