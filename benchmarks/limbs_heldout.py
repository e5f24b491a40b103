"""``artraj bench limbs-heldout``: the limb benchmark on windows of a clip outside it.

The limb stage's defaults (priors, soft bands, thresholds) were measured on
:data:`pipeline.bench_limbs.DEFAULT_CLIPS`. This runs the same table on four
150-frame windows of the CMU playground-jumps clip (another subject, another
activity; :data:`pipeline.bench_limbs.HELDOUT_CLIPS`), so a default that only
fits the benchmark's own clips shows here.
"""

from __future__ import annotations

from .bench_limbs import HELDOUT_CLIPS
from .bench_limbs import run as _run


def run(quick: bool = False, seed: int = 0) -> str:
    return _run(quick, seed, clips=HELDOUT_CLIPS, name="limbs-heldout", speed=False)
