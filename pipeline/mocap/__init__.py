"""Motion-capture readers: BVH and ASF/AMC to artraj15 motion in metres, Y-up.

Public API:

- :func:`load_mocap` -- any supported file to an :class:`artraj.tracks.Motion`.
- :func:`read_bvh`, :func:`read_asf`, :func:`read_amc` -- the raw files, each
  with a ``positions()`` forward-kinematics method (all joints, file units).
- :func:`find_asf` -- the skeleton beside an ``.amc``.
- :func:`add_mocap_arguments` -- ``--asf``, ``--mocap-units``, ``--mocap-fps``
  for any command that takes a motion-capture file.

Units, rule of ``units="auto"``: an ASF with ``:units length L`` is in units
of ``1/L`` inch (CMU: 0.0254 / 0.45 = 0.056444 m). Otherwise the body height
is estimated in file units from the artraj15 bone lengths, ``H = (thigh +
shank + pelvis-neck + neck-head) / 0.897`` (Winter's fractions of height,
artraj.skeleton), median over frames, and the unit is the one of m, cmu,
inch, cm that makes H closest to 1.7 m in ratio. The boundaries sit at about
7, 45 and 107 file units, so a subject of 1.7 m x/÷ 1.5 is read right in any
of them (an inch file of a subject under 1.2 m would be taken as CMU units:
give ``units=`` then).

All the shipped clips are Y-up as stored (the CC rig's root turns its Z-up
rig to Y-up), so no axis change is applied.

A BVH with the cgspeed Daz figure (scheme ``daz``, :mod:`pipeline.mocap.daz`) is read in
centimetres whatever it was rescaled by (the figure is recognised), and its limbs are re-aimed
to the subject's directions.

Clip 01_01: the BVH (cgspeed) has an added T-pose frame 0 (``drop_tpose``).
After it, the BVH and the AMC agree on hips, knees and ankles to 0.005 mm;
the BVH conversion leaves out the length of the ASF ``thorax`` bone (its neck
and clavicles start at the thorax's start), so its shoulders, elbows, wrists
and head sit 2.0649 CMU units (116.6 mm) lower along the thorax than the
ASF/AMC ones, with the same rotations.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from artraj.skeleton import JOINTS
from artraj.tracks import Motion

from ..errors import InputError
from .artraj15 import SCHEMES, detect_scheme, to_artraj15
from .asf_amc import AMC, ASF, read_amc, read_asf
from .bvh import BVH, looks_like_added_tpose, parse_bvh, read_bvh
from .daz import prepare_daz

__all__ = [
    "AMC", "ASF", "BVH", "SCHEMES", "UNIT_SCALES_M", "add_mocap_arguments", "detect_scheme", "find_asf",
    "load_mocap", "load_mocap_from_args", "looks_like_added_tpose", "parse_bvh", "read_amc", "read_asf",
    "read_bvh", "to_artraj15",
]

#: metres per file length unit.
UNIT_SCALES_M: dict[str, float] = {"m": 1.0, "cmu": 0.0254 / 0.45, "inch": 0.0254, "cm": 0.01}

#: AMC files store no frame rate; the CMU database was captured at 120 Hz.
AMC_DEFAULT_FPS = 120.0

_HEIGHT_FRACTION = 0.245 + 0.246 + 0.288 + 0.118
_TYPICAL_HEIGHT_M = 1.7


def find_asf(amc_path: str | Path) -> Path:
    """The ASF of an AMC: same stem beside it, else the longest .asf stem that prefixes it.

    ``cmu01_01_playground_jumps.amc`` finds ``cmu01_01_playground_jumps.asf``
    if present, else ``cmu01.asf``. InputError if there is none or a tie.
    """
    amc = Path(amc_path)
    same = amc.with_suffix(".asf")
    if same.is_file():
        return same
    candidates = [p for p in amc.parent.glob("*") if p.suffix.lower() == ".asf" and amc.stem.startswith(p.stem)]
    if not candidates:
        raise InputError(f"{amc}: no skeleton found: expected {same.name} or an .asf whose name starts "
                         f"{amc.stem} (e.g. {amc.stem.split('_')[0]}.asf) beside it; give --asf")
    longest = max(len(p.stem) for p in candidates)
    best = sorted(p for p in candidates if len(p.stem) == longest)
    if len(best) > 1:
        raise InputError(f"{amc}: several skeletons fit: {[p.name for p in best]}; give --asf")
    return best[0]


def _height_units(X: np.ndarray) -> float:
    """Median over frames of the body height estimated from artraj15 (F, 15, 3) positions, same unit."""
    def d(a: str, b: str) -> np.ndarray:
        return np.linalg.norm(X[:, JOINTS.index(a)] - X[:, JOINTS.index(b)], axis=-1)

    legs = 0.5 * (d("l_hip", "l_knee") + d("l_knee", "l_ankle") + d("r_hip", "r_knee") + d("r_knee", "r_ankle"))
    return float(np.median(legs + d("pelvis", "neck") + d("neck", "head")) / _HEIGHT_FRACTION)


def _unit_scale(units: str, X: np.ndarray, asf: ASF | None, daz_cm_per_unit: float | None = None,
                ) -> tuple[float, str, str]:
    """(metres per unit, unit name, how it was chosen)."""
    if units != "auto":
        if units not in UNIT_SCALES_M:
            raise InputError(f"units={units!r} but expected 'auto' or one of {', '.join(UNIT_SCALES_M)}")
        return UNIT_SCALES_M[units], units, "given"
    if daz_cm_per_unit is not None:
        name = "cm" if abs(daz_cm_per_unit - 1.0) < 1e-3 else f"{daz_cm_per_unit / 100:.4g} m"
        return 0.01 * daz_cm_per_unit, name, f"auto: the cgspeed Daz figure, {daz_cm_per_unit:.4g} cm per file unit"
    if asf is not None and asf.length_unit_inv_inch:
        scale = 0.0254 / asf.length_unit_inv_inch
        return scale, f"asf length {asf.length_unit_inv_inch:g}", f"ASF :units length {asf.length_unit_inv_inch:g}"
    h = _height_units(X)
    if not np.isfinite(h) or h <= 0:
        raise InputError(f"cannot tell the length unit: estimated height {h} in file units; give units=")
    name = min(UNIT_SCALES_M, key=lambda k: abs(np.log(h * UNIT_SCALES_M[k] / _TYPICAL_HEIGHT_M)))
    return UNIT_SCALES_M[name], name, f"auto: estimated height {h:.4g} file units"


def _snap_fps(fps: float) -> float:
    """Frame times are written rounded (.0083333): snap to a whole rate within 1e-4."""
    r = round(fps)
    return float(r) if r > 0 and abs(fps - r) < 1e-4 * fps else float(fps)


def load_mocap(path: str | Path, *, asf: str | Path | None = None, units: str = "auto",
               fps: float | None = None, drop_tpose: bool = False) -> Motion:
    """Read a BVH or ASF/AMC file as artraj15 motion in metres, Y-up world.

    Args:
        path: a .bvh or .amc file.
        asf: the skeleton of an .amc; default :func:`find_asf`.
        units: "auto" (see the module docstring), "m", "cm", "cmu", "inch".
        fps: frame rate override; default the BVH frame time, 120 for AMC.
        drop_tpose: drop a BVH frame 0 that :func:`looks_like_added_tpose`
            (the cgspeed BVH, MotionBuilder- and Daz-friendly); a no-op for other files, recorded in the
            diagnostics either way.

    Returns:
        Motion with (F, 15, 3) ``positions_world`` in metres. ``diagnostics``:
        ``source`` (file), ``asf`` (or None), ``format`` ("bvh", "amc"),
        ``scheme`` (a key of SCHEMES), ``unit`` and ``unit_scale_m`` (metres
        per file unit) and ``unit_rule``, ``height_m`` (estimate),
        ``fps_source``, ``frames_in_file``, ``tpose_frame0`` (suspected),
        ``tpose_dropped``; for a Daz-named BVH also those of
        :func:`pipeline.mocap.daz.prepare_daz`.
    """
    p = Path(path)
    suffix = p.suffix.lower()
    skel: ASF | None = None
    diag: dict = {"source": str(p)}
    if suffix == ".bvh":
        bvh, daz = prepare_daz(read_bvh(p))
        scheme = detect_scheme(bvh.names, p.name)
        X = to_artraj15(bvh.positions(), bvh.names, scheme)
        tpose = looks_like_added_tpose(bvh)
        if drop_tpose and tpose:
            X = X[1:]
        rate, fps_source = _snap_fps(bvh.fps), f"BVH Frame Time {bvh.frame_time_s:g} s"
        diag |= {"asf": None, "format": "bvh", "frames_in_file": bvh.n_frames,
                 "tpose_frame0": tpose, "tpose_dropped": bool(drop_tpose and tpose)} | daz
    elif suffix == ".amc":
        asf_path = Path(asf) if asf is not None else find_asf(p)
        skel = read_asf(asf_path)
        amc = read_amc(p, skel)
        names = skel.joint_names
        scheme = detect_scheme(names, asf_path.name)
        X = to_artraj15(amc.positions(), names, scheme)
        rate, fps_source = AMC_DEFAULT_FPS, f"default {AMC_DEFAULT_FPS:g} (AMC stores no rate)"
        diag |= {"asf": str(asf_path), "format": "amc", "frames_in_file": amc.n_frames,
                 "tpose_frame0": False, "tpose_dropped": False}
    else:
        raise InputError(f"{p}: unknown motion-capture file type {p.suffix!r}, expected .bvh or .amc")
    if fps is not None:
        if not fps > 0:
            raise InputError(f"fps={fps} but expected a positive frame rate")
        rate, fps_source = float(fps), "given"
    scale, unit, rule = _unit_scale(units, X, skel, diag.get("daz_cm_per_unit"))
    X = X * scale
    diag |= {"scheme": scheme, "unit": unit, "unit_scale_m": scale, "unit_rule": rule,
             "height_m": _height_units(X), "fps_source": fps_source}
    return Motion(X, rate, units="m", diagnostics=diag)


def add_mocap_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--asf``, ``--mocap-units``, ``--mocap-fps``, ``--drop-tpose`` to a command's parser."""
    parser.add_argument("--asf", type=Path, default=None,
                        help="skeleton of an .amc (default: same stem beside it, or the .asf whose stem prefixes it)")
    parser.add_argument("--mocap-units", default="auto", choices=["auto", *UNIT_SCALES_M],
                        help="length unit of the motion-capture file (default: auto)")
    parser.add_argument("--mocap-fps", type=float, default=None,
                        help="frame rate override (default: from the BVH; 120 for AMC)")
    parser.add_argument("--drop-tpose", action="store_true",
                        help="drop a converter-added T-pose frame 0 of a BVH (CMU 01_01)")


def load_mocap_from_args(path: str | Path, args: argparse.Namespace) -> Motion:
    """:func:`load_mocap` with the options of :func:`add_mocap_arguments`."""
    return load_mocap(path, asf=getattr(args, "asf", None), units=getattr(args, "mocap_units", "auto"),
                      fps=getattr(args, "mocap_fps", None), drop_tpose=getattr(args, "drop_tpose", False))
