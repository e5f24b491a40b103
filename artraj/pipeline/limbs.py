"""``artraj limbs RUN``: the articulated-trajectory stage.

Reads keypoints2d.json, root.json and the latest cameras and skeleton
(cameras_metric.json and skeleton_fitted.json from the root stage, else
cameras.json and skeleton.json: :class:`artraj.pipeline.formats.RunFolder`) and
writes motion_limbs.json with all artraj15 joints: the limb result, which the
smoothing stage reads and only this stage writes. ``diagnostics.limbs`` holds, per limb:
``basis_size``, ``reconstructibility`` (eta_a), ``program_value`` and
``program_lower_bound`` (the branch program's certificate, m^2),
``optimality_gap``, ``certified``, ``branch_switches``,
``reprojection_rms_px``, ``prior``, ``missed_rays`` with ``miss_policy``,
``length_m`` and whether it was refined.
"""

from __future__ import annotations

import argparse
import logging
import time
from dataclasses import dataclass
from pathlib import Path

from artraj.core.candidates import MissPolicy
from artraj.core.limbs import PairMode, Program
from artraj.core.priors import PriorKind
from artraj.core.skeleton import DEFAULT_HEIGHT_M

from .options import add_dataclass_arguments, config_from_args, config_to_dict, option

HELP = "reconstruct the articulated joints (Park & Sheikh 2011)"
#: the depth hints' weight where keypoints2d.json carries depths: chosen on the real development clip
#: (Pose2Sim's single-person demo; a plateau from 3 to 10), then measured once on the report clip
#: (docs/prior.md, "Depth hints")
DEPTH_WEIGHT = 3.0
log = logging.getLogger(__name__)


@dataclass(frozen=True, kw_only=True)
class Config:
    """The limb stage's options: ``artraj limbs``'s flags, the ``[limbs]`` table of a configuration."""

    prior: PriorKind = option(PriorKind.LEARNED,
                              "learned: bone-direction densities from CMU motion capture (default, docs/prior.md); "
                              "anatomical: hand-set joint limits; none: the paper's pure method",
                              choices=(PriorKind.LEARNED, PriorKind.ANATOMICAL, PriorKind.NONE))
    prior_file: Path | None = option(None, "the learned prior (default: the one shipped, "
                                           "artraj/core/data/pose_prior.npz; `artraj prior build` makes one)",
                                     metavar="PRIOR")
    pair_prior: PairMode = option(PairMode.TWO_PASS, "with the learned prior, each upper arm's cost also given the "
                                                     "other arm's choice: solved again given it (two-pass, default), "
                                                     "the second arm given the first (sequential), or off "
                                                     "(docs/prior.md)")
    depth_weight: float | None = option(None, "how much the detector's depths (MediaPipe's z, in keypoints2d.json's "
                                              "frames[i].depth) count in the legs' and head's mirror choice, against "
                                              f"the learned prior; 0 = not used (default: {DEPTH_WEIGHT:g} where the "
                                              "keypoints carry depths, else 0; docs/prior.md)")
    program: Program | None = option(None, "branch program: one sign per segment between grazes (default with the "
                                           "anatomical prior) or per frame, eq. 10-12 (the paper's; default with "
                                           "--prior none)")
    basis_size: int | None = option(None, "K for every limb (default: cross-validation)")
    height_m: float = option(DEFAULT_HEIGHT_M, "subject height for unknown bone lengths")
    miss_policy: MissPolicy = option(MissPolicy.TANGENT)
    no_refine: bool = option(False, "skip the reprojection refinement")
    length_percentile: float | None = option(None, "bone lengths not in skeleton.json measured from the rays (this "
                                                   "percentile of the parent's distance to them, bounded by the "
                                                   "height's); 0 = from the height alone (default 75, 0 with "
                                                   "--prior none)")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("run", type=Path, help="run folder")
    add_dataclass_arguments(p, Config)


def run_stage(config: Config, run_dir: Path) -> Path:
    """Run the limb stage on a run folder; returns the motion_limbs.json written."""
    prior, basis_size, height_m, program = config.prior, config.basis_size, config.height_m, config.program
    length_percentile = config.length_percentile
    import numpy as np

    from artraj.core.limbs import default_options, reconstruct_limbs
    from artraj.core.skeleton import JOINTS, TORSO

    from . import checks
    from .errors import InputError
    from .formats import (
        RunFolder,
        check_same_frames,
        read_cameras,
        read_keypoints2d,
        read_root,
        read_skeleton,
        write_motion,
    )
    from .ranges import check_height_m

    run = RunFolder(run_dir)
    check_height_m(height_m)
    if length_percentile is not None and not 0 <= length_percentile <= 100:
        raise InputError(f"--length-percentile {length_percentile:g}: expected a percentile, 0 to 100")
    cams_path, skel_path = run.latest_cameras(), run.latest_skeleton()
    for path in (run.keypoints2d, cams_path, run.root_json, skel_path):
        if not path.exists():
            raise InputError(f"{path}: missing (the limb stage needs keypoints2d, cameras, root and skeleton)")
    kp = read_keypoints2d(run.keypoints2d)
    cams = read_cameras(cams_path)
    root = read_root(run.root_json)
    skel = read_skeleton(skel_path)
    check_same_frames(str(run.keypoints2d), kp.n_frames, str(cams_path), cams.n_frames)
    check_same_frames(str(run.keypoints2d), kp.n_frames, str(run.root_json), root.n_frames)
    if basis_size is not None and not 1 <= basis_size <= kp.n_frames:
        raise InputError(f"--basis-size {basis_size}: expected 1..{kp.n_frames} (the number of frames)")
    if skel.joints != JOINTS:
        raise InputError(f"{skel_path}: joints {list(skel.joints)}, expected the artraj15 tree {list(JOINTS)}")
    missing = [j for j in TORSO if j not in root.joints]
    if missing:
        raise InputError(f"{run.root_json}: joints: the root part lacks {missing} (needed as parents)")
    for j in TORSO:
        bad = np.flatnonzero(~np.all(np.isfinite(root.joint(j)), axis=1))
        if len(bad):
            raise InputError(f"{run.root_json}: frames[{bad[0]}].positions_world ({j}): null; the root must be known in every frame")
    checks.posed_where_seen(cams_path, cams, run.keypoints2d, kp)
    unposed = np.flatnonzero(~cams.valid)
    if len(unposed):
        raise InputError(f"{cams_path}: frames[{unposed[0]}].T_cam_world: null; the limb stage needs every frame posed")
    missing_kp = [j for j in JOINTS if j not in kp.joints]
    if missing_kp:
        raise InputError(f"{run.keypoints2d}: joints: lacks {missing_kp}")
    checks.limb_inputs(run, kp, cams, root, tuple(j for j in JOINTS if j not in TORSO), cams_path)
    kp = kp.select(JOINTS)
    extra = {} if program is None else {"program": Program(program)}
    if prior == "learned":
        from .prior import load_prior

        extra["pose_prior"] = load_prior(config.prior_file)
        extra["pair_prior"] = config.pair_prior
    if length_percentile is not None:
        extra["length_percentile"] = length_percentile
    depth_weight = config.depth_weight
    if depth_weight is None:
        depth_weight = DEPTH_WEIGHT if kp.depth_px is not None else 0.0
    elif not depth_weight >= 0:
        raise InputError(f"--depth-weight {depth_weight:g}: expected >= 0 (0 = off)")
    elif depth_weight > 0 and kp.depth_px is None:
        log.warning("limbs: --depth-weight %g, but %s has no depths (frames[i].depth: `artraj detect` with "
                    "MediaPipe writes them); the mirror choice uses none", depth_weight, run.keypoints2d)
    extra["depth_weight"] = depth_weight
    try:
        opts = default_options(prior, k=basis_size, miss_policy=config.miss_policy, refine=not config.no_refine,
                               **extra)
    except ValueError as e:
        raise InputError(f"option: {e}") from None
    t0 = time.perf_counter()
    motion, results = reconstruct_limbs(cams, kp, root, skel, opts, height_m=height_m)
    motion.diagnostics["config"] = config_to_dict(config)  # the [limbs] options as given (options: the core's)
    motion.diagnostics["seconds"] = round(time.perf_counter() - t0, 3)
    out = write_motion(run.motion_limbs, motion)
    for r in results:
        d = r.diagnostics()
        log.info("  %-10s K=%-3d eta=%-8.3g gap=%-9.3g switches=%-3d reproj=%.2f px%s", r.joint, r.k,
                 r.reconstructibility, d["optimality_gap"] or 0.0, d["branch_switches"], r.reprojection_rms_px,
                 "" if d["certified"] else " (not certified: fast mode)")
    log.info("wrote %s in %.1f s", out, motion.diagnostics["seconds"])
    return out


def run(args: argparse.Namespace) -> int:
    run_stage(config_from_args(Config, args), args.run)
    return 0
