"""The synthetic sample run folder (``data_samples/walk_orbit90_synth``), copied for a test."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from tests.paths import SAMPLES

SAMPLE = SAMPLES / "walk_orbit90_synth"
#: the sample's files that hold one entry per frame
FRAME_FILES = ("keypoints2d.json", "cameras.json", "root.json", "truth/motion.json", "truth/cameras.json")


def shorten(run: Path, n: int) -> None:
    """Keep the first n frames of every per-frame file of a run folder (a quicker run)."""
    for name in FRAME_FILES:
        p = run / name
        doc = json.loads(p.read_text())
        doc["frames"] = doc["frames"][:n]
        p.write_text(json.dumps(doc))


def copy_sample(dest: Path, n_frames: int | None = None) -> Path:
    """Copy the sample to ``dest`` (a new folder), cut to its first ``n_frames`` frames if given."""
    shutil.copytree(SAMPLE, dest)
    if n_frames is not None:
        shorten(dest, n_frames)
    return dest
