"""``python -m benchmarks limbs-heldout``: the limb benchmark on windows of a clip outside it.

The limb stage's defaults (priors, soft bands, thresholds) were measured on
:data:`benchmarks.limbs.DEFAULT_CLIPS`. This runs the same table on four
150-frame windows of the CMU playground-jumps clip (another subject, another
activity; :data:`benchmarks.limbs.HELDOUT_CLIPS`), so a default that only
fits the benchmark's own clips shows here.
"""

from __future__ import annotations

from .limbs import HELDOUT_CLIPS, measure
from .limbs import render as render  # the same table
from .output import Output
from .registry import Settings


def compute(settings: Settings, out: Output) -> dict:
    return measure(settings.quick, settings.seed, clips=HELDOUT_CLIPS, speed=False)
