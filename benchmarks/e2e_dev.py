"""The whole pipeline on the development renders: where the root and smoothing settings are chosen.

Twelve CMU clips of the development subjects 05, 07, 13 and 55
(:data:`benchmarks.e2e.DEV_CASES`: dance, walks, jumps, twists), each seen by
the three cameras of :data:`benchmarks.e2e.KINDS`, rendered and run exactly as
the report's clips (``benchmarks/e2e.py``). The report's clips are of other
subjects; a setting is compared here, then measured once there. Needs the CMU
corpus (``ARTRAJ_CORPUS``, docs/prior.md). About 10 minutes with ``--jobs 2``.

    ARTRAJ_CORPUS=DIR python -m benchmarks e2e-dev [--keep DIR] [--jobs N] [--quick]
"""

from __future__ import annotations

from pathlib import Path

from . import e2e
from .output import Output
from .registry import Settings


def add_arguments(p) -> None:
    p.add_argument("--keep", type=Path, default=None, help="keep the rendered inputs and runs in this folder")


def compute(settings: Settings, out: Output) -> dict:
    """Every development case, ``settings.jobs`` at a time (the run times then share the cores)."""
    return e2e.measure(settings.quick, settings.options.get("keep"), settings.seed, split="dev",
                       jobs=settings.jobs)


def render(data: dict, command: str, out: Output | None = None) -> str:
    return e2e.render(data, command, out)
