"""``artraj export RUN --format bvh,glb``: animation files from motion.json.

Reads ``RUN/motion.json`` (or ``--motion``) and ``RUN/skeleton.json`` (or
``--skeleton``) and writes ``RUN/export/motion.bvh`` and
``RUN/export/motion.glb`` (or into ``--out``). Joint names are the artraj15
names. The rest pose, the rotation solver, missing joints and stretch are
described in :mod:`artraj.core.retarget`; the file layouts in
:mod:`artraj.pipeline.export.bvh` and :mod:`artraj.pipeline.export.gltf`; how to import
them into Blender, Unity and Unreal in ``docs/export.md``.

Axes: the motion's world "up" (``--world-up``; by default cameras.json's
``up_world``, else +Y, as synthetic scenes are) is turned onto the file's up
axis by the smallest rotation. BVH: ``--up y`` (default, what Blender's
importer assumes) or ``z``, ``--units m`` (default, Blender's scale 1) or
``cm``. GLB: always Y-up metres (the glTF standard).
"""

from __future__ import annotations

import argparse
import logging
from dataclasses import dataclass
from pathlib import Path

from artraj.core.skeleton import DEFAULT_HEIGHT_M

from ..options import add_dataclass_arguments, config_from_args, option

HELP = "write BVH and glTF (GLB) files"
log = logging.getLogger(__name__)

FORMATS: tuple[str, ...] = ("bvh", "glb")
UNIT_SCALE: dict[str, float] = {"m": 1.0, "cm": 100.0}
AXES: dict[str, tuple[float, float, float]] = {
    "x": (1, 0, 0), "y": (0, 1, 0), "z": (0, 0, 1), "-x": (-1, 0, 0), "-y": (0, -1, 0), "-z": (0, 0, -1),
    "+x": (1, 0, 0), "+y": (0, 1, 0), "+z": (0, 0, 1),
}


@dataclass(frozen=True, kw_only=True)
class Config:
    """The export stage's options: ``artraj export``'s flags, the ``[export]`` table of a configuration."""

    format: str = option(",".join(FORMATS), "comma-separated list of bvh, glb (default: both)")
    motion: Path | None = option(None, "motion file to export (default: RUN/motion.json)")
    skeleton: Path | None = option(None, "skeleton file (default: RUN/skeleton.json)")
    units: str = option("m", "BVH length unit (default m)", choices=tuple(UNIT_SCALE))
    up: str = option("y", "BVH up axis (default y, Blender's importer default)", choices=("y", "z"))
    world_up: str = option("auto", "up in the motion's world: auto (cameras.json up_world, else +y), "
                                   "x, y, z, -x, -y, -z, or 'X,Y,Z'")
    stretch: bool = option(False, "solve the rotations from the positions and give joints whose distance to their "
                                  "parent varies per-frame translations (raw motion capture), even when motion.json "
                                  "has the smoothing stage's rigid skeleton (by default that is written as it is: "
                                  "fixed offsets, rotations only)")
    rigid: bool = option(False, "for a motion without a rigid skeleton: rotations only, never stretch translations "
                                "(joints whose distance to their parent varies are then placed at the skeleton's "
                                "bone length)")
    stretch_tol_mm: float = option(0.5, "a joint whose offset from its parent departs from the rest pose by more "
                                        "than this gets per-frame translations (default %(default)s mm)")
    height_m: float = option(DEFAULT_HEIGHT_M, "subject height for bone lengths known neither from skeleton.json "
                                               "nor from the motion")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("run", type=Path, help="run folder")
    add_dataclass_arguments(p, Config)
    p.add_argument("--out", type=Path, default=None, help="output folder (default: RUN/export)")


def _world_up(text: str, cameras_path: Path):
    import numpy as np

    from ..errors import InputError
    from ..formats import read_cameras

    if text == "auto":
        if cameras_path.exists():
            up = read_cameras(cameras_path).up_world
            if up is not None:
                return np.asarray(up, dtype=float), f"{cameras_path} up_world"
        return np.array([0.0, 1.0, 0.0]), "+y (default)"
    key = text.strip().lower()
    if key in AXES:
        return np.array(AXES[key], dtype=float), key
    try:
        v = np.array([float(s) for s in key.split(",")])
    except ValueError:
        v = np.zeros(0)
    if v.shape != (3,) or not np.all(np.isfinite(v)) or np.linalg.norm(v) == 0:
        raise InputError(f"--world-up {text!r}: expected auto, x, y, z, -x, -y, -z or three numbers 'X,Y,Z'")
    return v / np.linalg.norm(v), key


def _skeleton_lengths(skel, motion, height_m: float):
    """(15,) bone lengths in metres: skeleton.json's, else the motion's median, else anthropometric."""
    import numpy as np

    from artraj.core.skeleton import JOINTS, anthropometric_lengths, bone_lengths_from_positions

    X = np.full((motion.n_frames, len(JOINTS), 3), np.nan)
    for k, j in enumerate(motion.joints):
        X[:, JOINTS.index(j)] = motion.positions_world[:, k]
    lengths = np.array(skel.lengths_m, dtype=float)
    from_motion = bone_lengths_from_positions(X, JOINTS)
    lengths = np.where(np.isfinite(lengths), lengths, from_motion)
    lengths = np.where(np.isfinite(lengths), lengths, anthropometric_lengths(height_m, JOINTS))
    lengths[0] = np.nan
    return lengths, X


def run_stage(config: Config, run_dir: Path, *, out_dir: Path | None = None) -> dict[str, Path]:
    """Export a run's motion into ``out_dir`` (default RUN/export); returns {format: path written}."""
    formats = tuple(f.strip().lower() for f in config.format.split(",") if f.strip())
    motion_path, skeleton_path, units, up, world_up = config.motion, config.skeleton, config.units, config.up, \
        config.world_up
    rigid, stretch, stretch_tol_mm, height_m = config.rigid, config.stretch, config.stretch_tol_mm, config.height_m
    import numpy as np

    from artraj.core.kinematics import rotation_onto
    from artraj.core.retarget import exact_mask, rest_pose, solve_animation
    from artraj.core.skeleton import JOINTS, PARENTS

    from ..errors import InputError
    from ..formats import RunFolder, read_motion, read_motion_rig, read_skeleton
    from ..ranges import check_height_m
    from .bvh import write_bvh
    from .gltf import write_glb

    run = RunFolder(run_dir)
    motion_path = Path(motion_path) if motion_path is not None else run.latest_motion()
    skeleton_path = Path(skeleton_path) if skeleton_path is not None else run.latest_skeleton()
    out_dir = Path(out_dir) if out_dir is not None else run.export_dir
    bad = [f for f in formats if f not in FORMATS]
    if bad or not formats:
        raise InputError(f"--format {','.join(formats)!r}: expected a comma-separated list of {', '.join(FORMATS)}")
    if units not in UNIT_SCALE:
        raise InputError(f"--units {units!r}: expected one of {', '.join(UNIT_SCALE)}")
    if rigid and stretch:
        raise InputError("--rigid and --stretch: expected at most one of them")
    if not stretch_tol_mm > 0:
        raise InputError(f"--stretch-tol-mm {stretch_tol_mm}: expected a positive number of millimetres")
    check_height_m(height_m)
    for path, what in ((motion_path, "motion"), (skeleton_path, "skeleton")):
        if not path.exists():
            raise InputError(f"{path}: file not found (the export needs the {what})")
    motion = read_motion(motion_path)
    rig = None if stretch or rigid else read_motion_rig(motion_path)
    skel = read_skeleton(skeleton_path)
    if skel.joints != JOINTS or any(PARENTS[j] != p for j, p in zip(skel.joints, skel.parents)):
        raise InputError(f"{skeleton_path}: joints {list(skel.joints)} with parents {list(skel.parents)}: "
                         "expected the artraj15 tree (docs/formats.md)")
    if motion.n_frames == 0:
        raise InputError(f"{motion_path}: frames: empty, expected at least one frame")
    if motion.units != "m":
        log.warning("%s: units %r: exporting the numbers as metres", motion_path, motion.units)
    lengths_m, X_world = _skeleton_lengths(skel, motion, height_m)
    known = np.all(np.isfinite(X_world), axis=-1)
    if not known[:, 0].any():
        raise InputError(f"{motion_path}: positions_world: pelvis is null in every frame; the export needs the root "
                         "in at least one frame")
    up_world, up_source = _world_up(world_up, run.latest_cameras())
    n_missing = int((~known).sum())
    if rig is not None:
        log.info("export: the rigid skeleton of %s (fixed offsets, bone lengths %s mm), rotations only",
                 motion_path, "/".join(f"{1e3 * v:.0f}" for v in rig.lengths_m[1:]))
    log.info("export: %d frames at %g fps, %d of %d joint positions missing (interpolated); world up %s from %s",
             motion.n_frames, motion.fps, n_missing, known.size, np.round(up_world, 6).tolist(), up_source)

    tol = None if rigid else stretch_tol_mm * 1e-3
    out: dict[str, Path] = {}
    solved: dict[tuple[str, float], tuple] = {}  # BVH in m, Y up and GLB share one solution
    for fmt in formats:
        file_up, scale = (up, UNIT_SCALE[units]) if fmt == "bvh" else ("y", 1.0)
        if (file_up, scale) not in solved:
            R = rotation_onto(up_world, AXES[file_up])
            X = scale * np.einsum("ij,fkj->fki", R, X_world)
            if rig is not None:
                anim = rig_animation(rig, X_world[:, 0], R, file_up, scale)
            else:
                rest = rest_pose(JOINTS, skel.parents, scale * lengths_m, up=file_up, unit_scale=scale)
                anim = solve_animation(X, rest, None if tol is None else tol * scale)
            solved[file_up, scale] = X, anim
        X, anim = solved[file_up, scale]
        err = np.linalg.norm(anim.positions() - X, axis=-1) / scale
        ok = exact_mask(known, anim.solved, anim.rest.parents)
        stretched = [j for j, s in zip(JOINTS, anim.stretch) if s]
        if stretched:
            log.info("%s: stretch translations for %s (their offset from the parent varies by up to %s mm)",
                     fmt, ", ".join(stretched),
                     ", ".join(f"{1e3 * e / scale:.1f}" for e, s in zip(anim.max_rigid_error, anim.stretch) if s))
        log.info("%s: joint positions reproduced to %.3f mm (max over the %d of %d known positions whose chain "
                 "from the pelvis was solved in that frame)",
                 fmt, 1e3 * float(err[ok].max()) if ok.any() else float("nan"), int(ok.sum()), int(known.sum()))
        if (known & ~ok).any():
            log.info("%s: the other %d known positions, placed through interpolated rotations, are off by up to "
                     "%.1f mm", fmt, int((known & ~ok).sum()), 1e3 * float(err[known & ~ok].max()))
        if rigid and err[known].max() > 1e-3:
            worst = np.nanmax(np.where(known, err, np.nan), axis=0)
            log.info("%s: --rigid: largest error per joint (mm): %s", fmt,
                     ", ".join(f"{j} {1e3 * e:.1f}" for j, e in zip(JOINTS, worst) if np.isfinite(e)))
        path = out_dir / f"motion.{fmt}"
        if fmt == "bvh":
            write_bvh(path, anim, motion.fps)
        else:
            write_glb(path, anim, motion.fps)
        log.info("wrote %s", path)
        out[fmt] = path
    return out


def rig_animation(rig, root_world, R_file_world, up: str, scale: float):
    """The Animation of a rigid skeleton (:class:`artraj.core.rig.Rig`) in a file's axes and units.

    The rest pose is the rig's own (its offsets, body axes turned into the
    file's: x left, y up, z forward become ``rest.axes``); local rotations
    ``A R_world_p^T R_world_j A^T`` (``A`` = ``rest.axes``); the root's
    ``R_file_world R_world_pelvis A^T`` and its translation the pelvis' position
    (linear interpolation over unknown frames). No stretch.
    """
    import dataclasses

    import numpy as np

    from artraj.core.retarget import Animation, rest_pose
    from artraj.core.skeleton import JOINTS, PARENTS

    rest = rest_pose(JOINTS, tuple(PARENTS[j] for j in JOINTS), scale * rig.lengths_m, up=up, unit_scale=scale)
    A = rest.axes
    rest = dataclasses.replace(rest, offsets=scale * rig.offsets_m @ A.T)
    local = A @ rig.local_rotations() @ A.T
    local[:, 0] = R_file_world @ rig.rotations_world[:, 0] @ A.T
    root = np.asarray(root_world, dtype=float)
    t = np.arange(len(root))
    ok = np.all(np.isfinite(root), axis=1)
    root = np.stack([np.interp(t, t[ok], root[ok, k]) for k in range(3)], axis=1)
    trans = np.broadcast_to(rest.offsets, (rig.n_frames, len(JOINTS), 3)).copy()
    trans[:, 0] = scale * root @ R_file_world.T
    n = len(JOINTS)
    return Animation(rest, local, trans, np.zeros(n, dtype=bool), np.ones((rig.n_frames, n), dtype=bool),
                     np.zeros(n))


def run(args: argparse.Namespace) -> int:
    run_stage(config_from_args(Config, args), args.run, out_dir=args.out)
    return 0
