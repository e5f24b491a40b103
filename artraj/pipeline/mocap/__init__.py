"""Motion-capture readers: BVH and ASF/AMC to artraj15 motion in metres, Y-up.

Public API:

- :func:`load_mocap` -- any supported file to an :class:`artraj.core.tracks.Motion`.
- :func:`read_bvh`, :func:`read_asf`, :func:`read_amc` -- the raw files, each
  with a ``positions()`` forward-kinematics method (all joints, file units).
- :func:`find_asf` -- the skeleton beside an ``.amc``.
- :func:`add_mocap_arguments` -- ``--asf``, ``--mocap-units``, ``--mocap-fps``
  for any command that takes a motion-capture file.

Skeletons (:func:`map_skeleton`): a file whose joints carry the names of one
of the named :data:`SCHEMES` is read by that scheme; any other rig by its
joint names (:mod:`artraj.pipeline.mocap.rigs`: Mixamo, LAFAN1, HumanIK, Bandai
Namco, SMPL, Unreal, ...), or by a joint map file. Then a bone of zero length
is refused, and a rig whose left side lies on the subject's right
(:mod:`artraj.pipeline.mocap.checks`) has its sides swapped with a warning (refused
when a joint map said so).

Units, rule of ``units="auto"``: an ASF with ``:units length L`` is in units
of ``1/L`` inch (CMU: 0.0254 / 0.45 = 0.056444 m). Otherwise the body height
is estimated in file units from the artraj15 bone lengths, ``H = (thigh +
shank + pelvis-neck + neck-head) / 0.897`` (Winter's fractions of height,
artraj.core.skeleton), median over frames, and the unit is the one of m, cmu,
inch, cm, mm that makes H closest to 1.7 m in ratio. The boundaries sit at
about 7, 45, 107 and 538 file units, so a subject of 1.7 m x/÷ 1.5 is read
right in any of them (an inch file of a subject under 1.2 m would be taken as
CMU units: give ``units=`` then). Bone lengths do not change with the pose,
so the rest pose, the first frame and the median agree on a rigid rig.

All the shipped clips are Y-up as stored (the CC rig's root turns its Z-up
rig to Y-up), so no axis change is applied.

A BVH with the cgspeed Daz figure (scheme ``daz``, :mod:`artraj.pipeline.mocap.daz`) is read in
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
import logging
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from artraj.core.skeleton import JOINTS
from artraj.core.tracks import Motion

from ..errors import InputError
from .artraj15 import SCHEMES, detect_scheme, find_scheme, map_positions, to_artraj15
from .asf_amc import AMC, ASF, read_amc, read_asf
from .bvh import BVH, looks_like_added_tpose, parse_bvh, read_bvh
from .checks import check_bone_lengths, check_sides, sample_frames, swap_sides
from .daz import prepare_daz
from .rigs import check_joint_map, joint_map_against_rig, match_by_name, read_joint_map, read_name

__all__ = [
    "AMC", "ASF", "BVH", "SCHEMES", "UNITS_M", "UNIT_SCALES_M", "add_mocap_arguments", "detect_scheme",
    "find_asf", "load_mocap", "load_mocap_from_args", "looks_like_added_tpose", "map_skeleton", "parse_bvh",
    "read_amc", "read_asf", "read_bvh", "read_joint_map", "read_name", "to_artraj15",
]

log = logging.getLogger(__name__)

#: metres per file length unit: the units ``units="auto"`` chooses from, and ``--units`` takes.
UNITS_M: dict[str, float] = {"m": 1.0, "cmu": 0.0254 / 0.45, "inch": 0.0254, "cm": 0.01, "mm": 0.001}
#: the same without mm (the table before mm was added, kept for its callers)
UNIT_SCALES_M: dict[str, float] = {k: v for k, v in UNITS_M.items() if k != "mm"}

#: AMC files store no frame rate; the CMU database was captured at 120 Hz.
AMC_DEFAULT_FPS = 120.0

_HEIGHT_FRACTION = 0.245 + 0.246 + 0.288 + 0.118
_TYPICAL_HEIGHT_M = 1.7
#: heights outside this (metres) are read but warned about
_PLAUSIBLE_HEIGHT_M = (1.0, 2.4)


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
        if units not in UNITS_M:
            raise InputError(f"units={units!r} but expected 'auto' or one of {', '.join(UNITS_M)}")
        return UNITS_M[units], units, "given"
    if daz_cm_per_unit is not None:
        name = "cm" if abs(daz_cm_per_unit - 1.0) < 1e-3 else f"{daz_cm_per_unit / 100:.4g} m"
        return 0.01 * daz_cm_per_unit, name, f"auto: the cgspeed Daz figure, {daz_cm_per_unit:.4g} cm per file unit"
    if asf is not None and asf.length_unit_inv_inch:
        scale = 0.0254 / asf.length_unit_inv_inch
        return scale, f"asf length {asf.length_unit_inv_inch:g}", f"ASF :units length {asf.length_unit_inv_inch:g}"
    h = _height_units(X)
    if not np.isfinite(h) or h <= 0:
        raise InputError(f"cannot tell the length unit: estimated height {h} in file units; give units=")
    name = min(UNITS_M, key=lambda k: abs(np.log(h * UNITS_M[k] / _TYPICAL_HEIGHT_M)))
    return UNITS_M[name], name, f"auto: estimated height {h:.4g} file units"


def _snap_fps(fps: float) -> float:
    """Frame times are written rounded (.0083333): snap to a whole rate within 1e-4."""
    r = round(fps)
    return float(r) if r > 0 and abs(fps - r) < 1e-4 * fps else float(fps)


JointMap = Mapping[str, "str | Sequence[str]"]


def _joint_map(joint_map: str | Path | JointMap | None) -> tuple[dict[str, tuple[str, ...]] | None, str]:
    """(validated map or None, where it came from)."""
    if joint_map is None:
        return None, ""
    if isinstance(joint_map, Mapping):
        return check_joint_map(dict(joint_map)), "joint map"
    return read_joint_map(joint_map), str(joint_map)


def _unmapped(source: str, names: Sequence[str], missing: Mapping[str, str], where: str) -> InputError:
    """The error for a rig that cannot be mapped: the joints still missing, why, the rig's names."""
    chain = sorted({why for why in missing.values() if "not below" in why})
    hints = [f"{j}: {why}" for j, why in missing.items() if why.startswith("no joint named")][:2]
    after = f" after the joint map {where}" if where else ""
    return InputError(
        f"{source}: cannot map the skeleton to artraj15{after}: missing {', '.join(missing)}"
        + (f" ({'; '.join(chain)})" if chain else "")
        + (f" ({'; '.join(hints)}; ...)" if hints and not chain else "")
        + f"; the skeleton's {len(names)} joints: {', '.join(names)}; known schemes: {', '.join(SCHEMES)} "
        f"and names like LeftUpLeg, UpperLeg_L, thigh_l, L_Hip; name the missing joints in a joint map: "
        f'--joint-map FILE.json with {{"{next(iter(missing))}": "<joint>", ...}} (docs/mocap.md)')


def map_skeleton(positions: np.ndarray, names: Sequence[str], parents: Sequence[int], source: str,
                 joint_map: str | Path | JointMap | None = None) -> tuple[np.ndarray, dict]:
    """A rig's joint positions as artraj15 positions, same unit, checked.

    Args:
        positions: (F, N, 3) positions of the rig's joints ``names``, file units.
        names: (N,) the rig's joint names, parents first.
        parents: (N,) parent indices, -1 for the root.
        source: the file, for messages.
        joint_map: a joint map file (:mod:`artraj.pipeline.mocap.rigs`) or mapping; its entries override
            the scheme's or the name matcher's.

    Returns:
        (F, 15, 3) positions and diagnostics: ``scheme`` (a key of SCHEMES, "by_name" or
        "joint_map"), ``joint_sources`` (artraj15 joint -> rig joints; pelvis and neck, unless
        mapped, are the hips' and shoulders' midpoints), ``joint_map`` (file or None),
        ``sides`` (the mirror check: ``cue``, ``frames``, ``mirrored_fraction``, ``swapped``).

    Raises:
        InputError for a rig that cannot be mapped (naming the missing joints and the rig's),
        a bad joint map (naming the key), a bone of zero length (naming it), or a joint map
        whose sides are mirrored.
    """
    P = np.asarray(positions, dtype=float)
    frames = sample_frames(P.shape[0])
    jmap, where = _joint_map(joint_map)
    named = find_scheme(names)
    missing: dict[str, str] = {}
    if named is not None:  # the named schemes first, so that their files read as before
        sources: dict[str, tuple[str, ...]] = dict(SCHEMES[named])
        scheme = named
    else:
        found = match_by_name(names, parents, P[frames])
        sources, missing, scheme = dict(found.sources), dict(found.missing), "by_name"
    if jmap is not None:  # its entries override; what it leaves out comes from the above
        joint_map_against_rig(jmap, names, where, source)
        sources |= jmap
        missing = {j: why for j, why in missing.items() if j not in jmap}
        scheme = "joint_map"
    if missing:
        raise _unmapped(source, names, missing, where)
    X = map_positions(P, names, sources)
    check_bone_lengths(X[frames], sources, source)
    sides = check_sides(X[frames], P[frames], names, parents, sources)
    swapped = False
    if sides.mirrored:
        pct = f"{100 * sides.mirrored_fraction:.0f}% of {sides.frames} frames"
        if jmap is not None:
            raise InputError(f"--joint-map {where}: its left joints lie on the subject's right in {pct} (judged by "
                             f"the {sides.cue}); swap the l_ and r_ entries")
        log.warning("%s: the left joints lie on the subject's right in %s (judged by the %s): read with the sides "
                    "swapped", source, pct, sides.cue)
        sources, swapped = swap_sides(sources), True
        X = map_positions(P, names, sources)
    elif sides.unclear:
        log.warning("%s: cannot tell left from right: the left joints lie on the subject's left in only %.0f%% of "
                    "%d frames; read as named", source, 100 * (1 - sides.mirrored_fraction), sides.frames)
    diag = {"scheme": scheme, "joint_sources": {j: list(sources[j]) for j in JOINTS if j in sources},
            "joint_map": where or None,
            "sides": {"cue": sides.cue, "frames": sides.frames, "swapped": swapped,
                      # None, not NaN, when no frame could tell: the diagnostics are written as JSON
                      "mirrored_fraction": sides.mirrored_fraction if sides.frames else None}}
    return X, diag


def load_mocap(path: str | Path, *, asf: str | Path | None = None, units: str = "auto",
               fps: float | None = None, drop_tpose: bool = False,
               joint_map: str | Path | JointMap | None = None) -> Motion:
    """Read a BVH or ASF/AMC file as artraj15 motion in metres, Y-up world.

    Args:
        path: a .bvh or .amc file.
        asf: the skeleton of an .amc; default :func:`find_asf`.
        units: "auto" (see the module docstring), "m", "cm", "mm", "cmu", "inch".
        fps: frame rate override; default the BVH frame time, 120 for AMC.
        drop_tpose: drop a BVH frame 0 that :func:`looks_like_added_tpose`
            (the cgspeed BVH, MotionBuilder- and Daz-friendly); a no-op for other files, recorded in the
            diagnostics either way.
        joint_map: a joint map file (or mapping) for a rig the names do not tell
            (:func:`map_skeleton`).

    Returns:
        Motion with (F, 15, 3) ``positions_world`` in metres. ``diagnostics``:
        ``source`` (file), ``asf`` (or None), ``format`` ("bvh", "amc"),
        ``scheme`` (a key of SCHEMES, "by_name" or "joint_map") and the other
        keys of :func:`map_skeleton`, ``unit`` and ``unit_scale_m`` (metres
        per file unit) and ``unit_rule``, ``height_m`` (estimate),
        ``fps_source``, ``frames_in_file``, ``tpose_frame0`` (suspected),
        ``tpose_dropped``, ``position_channels`` ("add to OFFSET" or "replace
        OFFSET", :mod:`artraj.pipeline.mocap.bvh`); for a Daz-named BVH also those of
        :func:`artraj.pipeline.mocap.daz.prepare_daz`.
    """
    p = Path(path)
    suffix = p.suffix.lower()
    skel: ASF | None = None
    diag: dict = {"source": str(p)}
    if suffix == ".bvh":
        bvh, daz = prepare_daz(read_bvh(p))
        X, mapped = map_skeleton(bvh.positions(), bvh.names, bvh.parents, p.name, joint_map)
        tpose = looks_like_added_tpose(bvh)
        if drop_tpose and tpose:
            X = X[1:]
        rate, fps_source = _snap_fps(bvh.fps), f"BVH Frame Time {bvh.frame_time_s:g} s"
        diag |= {"asf": None, "format": "bvh", "frames_in_file": bvh.n_frames,
                 "tpose_frame0": tpose, "tpose_dropped": bool(drop_tpose and tpose),
                 "position_channels": "replace OFFSET" if bvh.positions_replace else "add to OFFSET"} | daz
    elif suffix == ".amc":
        asf_path = Path(asf) if asf is not None else find_asf(p)
        skel = read_asf(asf_path)
        amc = read_amc(p, skel)
        X, mapped = map_skeleton(amc.positions(), skel.joint_names, list(skel.joint_parents()), asf_path.name,
                                 joint_map)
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
    height = _height_units(X)
    if not _PLAUSIBLE_HEIGHT_M[0] <= height <= _PLAUSIBLE_HEIGHT_M[1]:  # e.g. a giant Mixamo character in cm
        log.warning("%s: the skeleton is %.2f m tall read in %s (%s); give --units if that is not its unit",
                    p.name, height, unit, rule)
    diag |= mapped | {"unit": unit, "unit_scale_m": scale, "unit_rule": rule,
                      "height_m": height, "fps_source": fps_source}
    return Motion(X, rate, units="m", diagnostics=diag)


def add_mocap_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--asf``, ``--mocap-units`` (``--units``), ``--mocap-fps``, ``--drop-tpose``, ``--joint-map``."""
    parser.add_argument("--asf", type=Path, default=None,
                        help="skeleton of an .amc (default: same stem beside it, or the .asf whose stem prefixes it)")
    parser.add_argument("--mocap-units", "--units", dest="mocap_units", default="auto", choices=["auto", *UNITS_M],
                        help="length unit of the motion-capture file (default: auto, from the skeleton's height)")
    parser.add_argument("--mocap-fps", type=float, default=None,
                        help="frame rate override (default: from the BVH; 120 for AMC)")
    parser.add_argument("--drop-tpose", action="store_true",
                        help="drop a converter-added T-pose frame 0 of a BVH (CMU 01_01)")
    parser.add_argument("--joint-map", type=Path, default=None, metavar="FILE.json",
                        help='artraj15 joint -> rig joint, e.g. {"l_hip": "Thigh_L", ...}, for a rig the joint names '
                             "do not tell (docs/mocap.md)")


def load_mocap_from_args(path: str | Path, args: argparse.Namespace) -> Motion:
    """:func:`load_mocap` with the options of :func:`add_mocap_arguments`."""
    return load_mocap(path, asf=getattr(args, "asf", None), units=getattr(args, "mocap_units", "auto"),
                      fps=getattr(args, "mocap_fps", None), drop_tpose=getattr(args, "drop_tpose", False),
                      joint_map=getattr(args, "joint_map", None))
