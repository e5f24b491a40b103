"""Where the tests' data are: the repository's samples and ``tests/data`` (both shipped), ``../shared`` (optional)."""

from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
SAMPLES = REPO / "data_samples"
MOCAP_CLIPS = SAMPLES / "mocap"
#: the CMU walk most tests render or synthesise from
WALK_CLIP = MOCAP_CLIPS / "cmu131_01_walk_bvh11.bvh"
TEST_DATA = REPO / "tests" / "data"
#: the team's shared data beside the repository (absent on a clone alone: tests that need it skip)
SHARED = REPO.parent / "shared"
