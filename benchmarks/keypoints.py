"""Keypoint import benchmark: reading speed, and how well one person is followed in a crowd.

Synthetic crowds, written as OpenPose BODY_25 files (one per frame, people in
random order) and read back with ``import_keypoints``: P people walk across a
1280x720 image at random speeds (up to 8 px per frame) and heights, turning
back at the image's edges so that they cross each other, at random scales
(their distance to the camera), with arms and legs swinging, 2 px detector
noise, and each person missed in 10% of the frames; then the same with 6
people, 3 px noise and 25% missed. Every person of the
first frame is followed in turn (``person=r``), and is the true person
nearest to where the import starts. A frame counts as

- *right* when the imported pelvis is within 8 px of the followed person's
  true pelvis,
- *switched* when it is another person's,
- *lost* when it is null although the person was detected.

Prints the share of each over all frames where the followed person was
detected, and the import's CPU time per frame (reading the files included).
"""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path

import numpy as np

from artraj.core.skeleton import JOINTS
from artraj.pipeline.keypoints.convert import import_keypoints
from artraj.pipeline.keypoints.layouts import BODY_25

from .output import Output
from .registry import Settings

SIZE = (1280, 720)
#: joint offsets from the pelvis of a standing person 200 px tall, y down.
_TEMPLATE = {"pelvis": (0, 0), "l_hip": (12, 0), "r_hip": (-12, 0), "neck": (0, -70), "l_shoulder": (22, -70),
             "r_shoulder": (-22, -70), "head": (0, -100), "l_elbow": (30, -40), "r_elbow": (-30, -40),
             "l_wrist": (34, -10), "r_wrist": (-34, -10), "l_knee": (14, 50), "r_knee": (-14, 50),
             "l_ankle": (15, 100), "r_ankle": (-15, 100)}
_SWING = {"l_wrist": 1.0, "r_wrist": -1.0, "l_elbow": 0.5, "r_elbow": -0.5, "l_ankle": -1.0, "r_ankle": 1.0,
          "l_knee": -0.5, "r_knee": 0.5}
_BODY25_FROM = {"Nose": "head", "Neck": "neck", "MidHip": "pelvis"} | {
    f"{s.upper()}{p.capitalize()}": f"{s}_{p}" for s in "lr"
    for p in ("shoulder", "elbow", "wrist", "hip", "knee", "ankle")}
_NEAR = {"REye": "head", "LEye": "head", "REar": "head", "LEar": "head", "LBigToe": "l_ankle",
         "LSmallToe": "l_ankle", "LHeel": "l_ankle", "RBigToe": "r_ankle", "RSmallToe": "r_ankle",
         "RHeel": "r_ankle"}


def crowd(rng: np.random.Generator, n_people: int, n_frames: int) -> np.ndarray:
    """(P, F, 15, 2) true artraj15 pixels of people walking back and forth."""
    offsets = np.array([_TEMPLATE[j] for j in JOINTS], dtype=float)
    swing = np.array([_SWING.get(j, 0.0) for j in JOINTS])
    out = np.empty((n_people, n_frames, len(JOINTS), 2))
    lo, hi = 80.0, SIZE[0] - 80.0
    for p in range(n_people):
        x, v = rng.uniform(lo, hi), rng.choice([-1, 1]) * rng.uniform(2.0, 8.0)
        y, scale = rng.uniform(300, 480), rng.uniform(0.6, 1.4)
        phase = rng.uniform(0, 2 * np.pi)
        for f in range(n_frames):
            x += v
            if not lo <= x <= hi:  # turn back at the edge
                v, x = -v, float(np.clip(x, lo, hi))
            pose = offsets.copy()
            pose[:, 0] += 18 * swing * np.sin(phase + 0.3 * f)
            out[p, f] = (x, y) + scale * pose
    return out


def write_openpose(folder: Path, truth: np.ndarray, rng: np.random.Generator, noise_px: float = 2.0,
                   miss: float = 0.1) -> np.ndarray:
    """Write BODY_25 files; return (P, F) bool: detected."""
    P, F = truth.shape[:2]
    detected = rng.random((P, F)) >= miss
    for f in range(F):
        people = []
        for p in np.flatnonzero(detected[:, f]):
            pts = truth[p, f] + rng.normal(0, noise_px, truth.shape[2:])
            flat: list[float] = []
            for name in BODY_25.names:
                j = JOINTS.index(_BODY25_FROM.get(name) or _NEAR[name])
                xy = pts[j] + (0.0 if name in _BODY25_FROM else rng.normal(0, 3.0, 2))
                flat += [round(float(xy[0]), 3), round(float(xy[1]), 3), round(float(rng.uniform(0.4, 0.95)), 4)]
            people.append({"pose_keypoints_2d": flat})
        order = rng.permutation(len(people))
        doc = {"version": 1.3, "people": [people[i] for i in order]}
        (folder / f"crowd_{f:012d}_keypoints.json").write_text(json.dumps(doc))
    return detected


def score(imported: np.ndarray, truth: np.ndarray, detected: np.ndarray, p: int, tol_px: float = 8.0) -> np.ndarray:
    """(3,) counts of right, switched and lost frames among those where person p was detected."""
    pelvis = JOINTS.index("pelvis")
    got = imported[:, pelvis]  # (F, 2)
    d = np.linalg.norm(truth[:, :, pelvis] - got[None], axis=-1)  # (P, F)
    frames = detected[p]
    ok = np.isfinite(got[:, 0])
    right = frames & ok & (d[p] <= tol_px)
    lost = frames & ~ok
    return np.array([right.sum(), (frames & ok & ~right).sum(), lost.sum()])


#: (people, detector noise in px, share of people missed per frame)
SETTINGS = ((3, 2.0, 0.1), (6, 3.0, 0.25))


def compute(settings: Settings, out: Output) -> dict:
    """One record per setting of :data:`SETTINGS`: the per-crowd and total right/switched/lost counts."""
    n_scenes, n_frames = (2, 100) if settings.quick else (8, 300)
    rng = np.random.default_rng(settings.seed)
    settings_out = [_run_setting(rng, n_scenes, n_frames, n_people, noise_px, miss)
                    for n_people, noise_px, miss in SETTINGS]
    return {"quick": settings.quick, "seed": settings.seed, "scenes": n_scenes, "frames": n_frames,
            "settings": settings_out}


def _run_setting(rng: np.random.Generator, n_scenes: int, n_frames: int, n_people: int, noise_px: float,
                 miss: float) -> dict:
    crowds = []
    seconds, frames_read = 0.0, 0
    for _ in range(n_scenes):
        truth = crowd(rng, n_people, n_frames)
        with tempfile.TemporaryDirectory() as tmp:
            folder = Path(tmp)
            detected = write_openpose(folder, truth, rng, noise_px, miss)
            first = int(np.flatnonzero(detected.any(axis=0))[0])
            scene = np.zeros(3)
            for rank in range(int(detected[:, first].sum())):
                t0 = time.process_time()  # CPU time: the machine is shared, wall time is noisy
                kp = import_keypoints(folder, "openpose", image_size=SIZE, fps=30.0, n_frames=n_frames, person=rank)
                seconds += time.process_time() - t0
                frames_read += n_frames
                scene += score(kp.points_px, truth, detected, followed(kp.points_px, truth))
        crowds.append([int(c) for c in scene])  # right, switched, lost person-frames
    return {"people": n_people, "noise_px": noise_px, "missed": miss, "crowds": crowds,
            "cpu_ms_per_frame": 1e3 * seconds / frames_read}


def render(data: dict, command: str, out: Output | None = None) -> str:
    lines = [f"Keypoint import benchmark (`{command}`, seed {data['seed']})", ""]
    for st in data["settings"]:
        lines.append(f"keypoint import: {data['scenes']} crowds of {st['people']} people, {data['frames']} frames "
                     f"each, OpenPose BODY_25, {st['noise_px']:g} px noise, {st['missed']:.0%} missed")
        for s, scene in enumerate(st["crowds"]):
            n = sum(scene)
            lines.append(f"  crowd {s}: right {scene[0] / n:.1%}, switched {scene[1] / n:.1%}, lost {scene[2] / n:.1%}")
        counts = np.sum(st["crowds"], axis=0)
        total = counts.sum()
        lines.append(f"all: right {counts[0] / total:.2%}, switched {counts[1] / total:.2%}, lost "
                     f"{counts[2] / total:.2%} of {int(total)} person-frames; import {st['cpu_ms_per_frame']:.2f} ms "
                     f"CPU per frame ({st['people']} people per frame)")
    return "\n".join(lines)


def followed(imported: np.ndarray, truth: np.ndarray) -> int:
    """The true person nearest the imported pelvis in the first frame it has one."""
    pelvis = JOINTS.index("pelvis")
    f = int(np.flatnonzero(np.isfinite(imported[:, pelvis, 0]))[0])
    return int(np.argmin(np.linalg.norm(truth[:, f, pelvis] - imported[f, pelvis], axis=-1)))
