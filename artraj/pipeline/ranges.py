"""Plausible ranges of the numbers in run-folder files and stage options (``docs/reliability.md``).

The readers (:mod:`artraj.pipeline.formats`) and the stages' input checks
(:mod:`artraj.pipeline.checks`) refuse a number outside its range with an
:class:`~artraj.pipeline.errors.InputError` naming the file, the field and the frame.
The ranges are wide: they are there to stop values no camera or person can
produce (a keypoint at 1e300 px, a bone of 1e-300 m) from reaching the
numerical code, where they overflow or divide by zero, not to judge a
merely unusual input.
"""

from __future__ import annotations

from . import _json as J
from .errors import InputError

#: image width and height, pixels
IMAGE_SIDE_PX = (16, 65536)
#: frames per second
FPS = (0.1, 10000.0)
#: a keypoint may lie outside the image (a detector's guess at a hidden joint) by this many times
#: the image's longer side on each side
KEYPOINT_MARGIN = 1.0
#: focal length, as a multiple of the image's longer side (a 170-degree fisheye to a 2000 mm lens)
FOCAL_PER_SIDE = (0.05, 100.0)
#: principal point, as a multiple of the image side, measured from the image's top-left corner
PRINCIPAL_PER_SIDE = (-1.0, 2.0)
#: OpenCV distortion coefficients, each
DISTORTION_ABS = 100.0
#: camera translation and world positions, metres or the camera stage's units (COLMAP's scenes are of order 10)
POSITION_ABS = 1e5
#: a bone (the distance from a joint to its parent), metres: a hip offset of a child to an adult's thigh
BONE_LENGTH_M = (0.02, 1.5)
#: a person's height, metres
HEIGHT_M = (0.5, 2.5)
#: a joint's marginal standard deviation (``sigma_m``), metres
SIGMA_M_MAX = 1e3


def in_range(where: J.Where, value: float, field: str, lo: float, hi: float, unit: str = "") -> float:
    """``value`` if ``lo <= value <= hi``, else an error naming the field and the range."""
    if not lo <= value <= hi:
        raise where.error(field, f"{value:g}{unit}, expected {lo:g}{unit} to {hi:g}{unit}")
    return value


def check_height_m(value: float, option: str = "--height-m") -> float:
    """A person's height in metres, from a command-line option."""
    lo, hi = HEIGHT_M
    if not lo <= value <= hi:  # also refuses NaN
        raise InputError(f"{option} {value:g}: expected a person's height in metres, {lo:g} to {hi:g}")
    return value
