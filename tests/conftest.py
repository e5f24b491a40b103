"""Fixtures shared by the test folders (``core``, ``sfm``, ``pipeline``, ``benchmarks``)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest

from tests.paths import WALK_CLIP


@pytest.fixture(scope="session")
def rendered_walk(tmp_path_factory) -> Path:
    """The CMU walk rendered once per session: 24 frames, 320x180, a hand-held orbit, with its truth.

    Read only: a module that changes its input folder works on a copy.
    """
    from artraj.pipeline.cli import main

    d = tmp_path_factory.mktemp("rendered_walk") / "input"
    assert main(["render", str(WALK_CLIP), "--camera", "orbit90", "--frames", "24", "--start", "60",
                 "--size", "320x180", "--out", str(d)]) == 0
    return d


@pytest.fixture()
def synth_run(tmp_path) -> Callable[..., Path]:
    """``synth_run(n_frames=None)``: a copy of the synthetic sample run folder, optionally cut short."""
    from tests.pipeline.synth_sample import copy_sample

    def make(n_frames: int | None = None, name: str = "run") -> Path:
        return copy_sample(tmp_path / name, n_frames)

    return make
