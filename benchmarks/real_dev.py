"""Real video, the development clip: where settings for real detections are chosen.

The same check as ``benchmarks/real.py`` (detect every view, triangulate a
four-view reference, run each view alone, score it beside the constant pose)
on Pose2Sim's single-person demo: the same lab, cameras and man as the report
clip (the multi-person demo of ``../shared/data/real``), another take, the
man alone in front (a woman stands well behind him). A setting for real
detections is compared here, then measured once on the report clip. Its
cam01 and cam02 are calibrated at 1088 columns and encoded at 1080 (the
intrinsics are cut to the video). The folder is ``Pose2Sim/Demo_SinglePerson`` of
perfanalytics/pose2sim (BSD 3-Clause; commit f7b39c7 was used), given by
``--data`` or ``ARTRAJ_REAL_DEV``; it is not shipped.

    python -m benchmarks real-dev --data DIR [--views cam01,cam02] [--keep DIR] [--set STAGE.OPTION=VALUE]
"""

from __future__ import annotations

import os
from pathlib import Path

from . import real
from .output import Output
from .registry import Settings


def add_arguments(p) -> None:
    real.add_arguments(p)
    p.add_argument("--data", type=Path, default=None,
                   help="the Pose2Sim Demo_SinglePerson folder (default: $ARTRAJ_REAL_DEV)")


def compute(settings: Settings, out: Output) -> dict:
    folder = settings.options.get("data") or os.environ.get("ARTRAJ_REAL_DEV")
    if not folder:
        raise SystemExit("real-dev: give the development clip's folder, --data DIR or ARTRAJ_REAL_DEV "
                         "(Pose2Sim/Demo_SinglePerson of perfanalytics/pose2sim; benchmarks/real_dev.py)")
    return real.compute(settings, out, real.dev_dataset(Path(folder)))


def render(data: dict, command: str, out: Output | None = None) -> str:
    return real.render(data, command, out)


def command_options(settings: Settings) -> list[str]:
    return real.command_options(settings)
