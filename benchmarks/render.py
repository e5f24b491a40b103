"""The renderer's benchmark: frames per second at 960x540 and texture for SIFT.

Renders the orbiting hand-held camera around CMU 131_01 (the walk of the
shipped sample) into a temporary folder and prints, per camera kind, the
rate of drawing alone and of drawing plus encoding (JPEG frames, mp4v video,
PNG masks), both in wall-clock time and in this process's CPU time (on a
shared machine the wall clock also counts other people's work; run it under
``taskset -c 0`` to hold it to one core), the time to build the room, and
the median number of OpenCV SIFT keypoints outside the person mask.

    python -m benchmarks render [--quick]
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

from .output import Output
from .registry import Settings

CLIP = Path(__file__).resolve().parents[1] / "data_samples" / "mocap" / "cmu131_01_walk_bvh11.bvh"


def _sift_outside(frames_dir: Path, masks_dir: Path, n_frames: int) -> float:
    import cv2
    import numpy as np

    sift = cv2.SIFT_create()
    counts = []
    for f in np.linspace(0, n_frames - 1, 5).astype(int):
        img = cv2.imread(str(frames_dir / f"{f:06d}.jpg"), cv2.IMREAD_GRAYSCALE)
        mask = cv2.imread(str(masks_dir / f"{f:06d}.png"), cv2.IMREAD_GRAYSCALE)
        counts.append(len(sift.detect(img, np.where(mask > 0, 0, 255).astype(np.uint8))))
    return float(np.median(counts))


def compute(settings: Settings, out: Output) -> dict:
    """One record per camera kind: room build, drawing and drawing + encoding times, SIFT, occlusion."""
    import numpy as np

    from artraj.core.synthetic import CameraKind, SceneOptions
    from artraj.pipeline.mocap import load_mocap
    from artraj.pipeline.rendering.renderer import make_rendered_scene, room_for, write_frames

    quick, seed = settings.quick, settings.seed
    n_frames = 30 if quick else 150
    kinds = [CameraKind.ORBIT90] if quick else [CameraKind.ORBIT90, CameraKind.STATIONARY_NEAR]
    motion = load_mocap(CLIP)
    rows = []
    for kind in kinds:
        rng_scene, rng_room = (np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(2))
        opts = SceneOptions(camera=kind, fps=30.0, n_frames=n_frames, start_frame=60, width=960, height=540)
        scene = make_rendered_scene(motion, rng_scene, opts)
        t0, c0 = time.perf_counter(), time.process_time()
        room = room_for(scene, rng_room)
        room_s, room_cpu = time.perf_counter() - t0, time.process_time() - c0
        with tempfile.TemporaryDirectory() as tmp:
            d = Path(tmp)
            st = write_frames(d, scene, room, frames_dir=d / "frames", video_path=d / "video.mp4",
                              masks_dir=d / "masks")
            sift = _sift_outside(d / "frames", d / "masks", n_frames)
        rows.append({"camera": kind.value, "frames": st.n_frames, "room_s": room_s, "room_cpu_s": room_cpu,
                     "render_s": st.render_s, "render_cpu_s": st.render_cpu_s, "total_s": st.total_s,
                     "total_cpu_s": st.total_cpu_s, "sift_outside": sift,
                     "occluded": float((st.hidden > 0).mean())})
    return {"quick": quick, "seed": seed, "frames": n_frames, "rows": rows}


def render(data: dict, command: str, out: Output | None = None) -> str:
    lines = [f"artraj render benchmark (`{command}`): CMU 131_01 walk, {data['frames']} frames from frame 60 at "
             "30 fps, 960x540",
             "",
             "| camera | room build s (CPU) | drawing frames/s (CPU) | drawing + encoding frames/s (CPU) "
             "| SIFT keypoints outside the person (median) | joints occluded |",
             "|---|---|---|---|---|---|"]
    for r in data["rows"]:
        F = r["frames"]
        lines.append(f"| {r['camera']} | {r['room_s']:.1f} ({r['room_cpu_s']:.1f}) | {F / r['render_s']:.1f} "
                     f"({F / r['render_cpu_s']:.1f}) | {F / r['total_s']:.1f} ({F / r['total_cpu_s']:.1f}) | "
                     f"{r['sift_outside']:.0f} | {100 * r['occluded']:.1f}% |")
    return "\n".join(lines)
