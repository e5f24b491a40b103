"""``artraj limbs RUN``: the articulated-trajectory stage.

Reads keypoints2d.json, root.json and the latest cameras and skeleton
(cameras_metric.json and skeleton_fitted.json from the root stage, else
cameras.json and skeleton.json: :class:`pipeline.formats.RunFolder`) and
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
from pathlib import Path

HELP = "reconstruct the articulated joints (Park & Sheikh 2011)"
log = logging.getLogger(__name__)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("run", type=Path, help="run folder")
    p.add_argument("--prior", choices=["learned", "anatomical", "none"], default="learned",
                   help="learned: bone-direction densities from CMU motion capture (default, docs/prior.md); "
                        "anatomical: hand-set joint limits; none: the paper's pure method")
    p.add_argument("--prior-file", type=Path, default=None, metavar="PRIOR",
                   help="the learned prior (default: the one shipped, artraj/data/pose_prior.npz; "
                        "`artraj prior build` makes one)")
    p.add_argument("--program", choices=["segments", "frames"], default=None,
                   help="branch program: one sign per segment between grazes (default with the anatomical prior) "
                        "or per frame, eq. 10-12 (the paper's; default with --prior none)")
    p.add_argument("--basis-size", type=int, default=None, help="K for every limb (default: cross-validation)")
    p.add_argument("--height-m", type=float, default=1.70, help="subject height for unknown bone lengths")
    p.add_argument("--miss-policy", choices=["tangent", "radius"], default="tangent")
    p.add_argument("--no-refine", action="store_true", help="skip the reprojection refinement")
    p.add_argument("--length-percentile", type=float, default=None,
                   help="bone lengths not in skeleton.json measured from the rays (this percentile of the parent's "
                        "distance to them, bounded by the height's); 0 = from the height alone "
                        "(default 75, 0 with --prior none)")


def main(run_dir: Path, *, prior: str = "learned", basis_size: int | None = None, height_m: float = 1.70,
         miss_policy: str = "tangent", refine: bool = True, program: str | None = None,
         length_percentile: float | None = None, prior_file: Path | None = None) -> Path:
    """Run the limb stage on a run folder; returns the motion_limbs.json written."""
    import numpy as np
    from artraj.candidates import MissPolicy
    from artraj.limbs import Program, default_options, reconstruct_limbs
    from artraj.priors import PriorKind
    from artraj.skeleton import JOINTS, TORSO
    from . import checks
    from .errors import InputError
    from .formats import RunFolder, check_same_frames, read_cameras, read_keypoints2d, read_root, read_skeleton, write_motion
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
    kp = _reorder(kp)
    extra = {} if program is None else {"program": Program(program)}
    if prior == "learned":
        from .prior import load_prior

        extra["pose_prior"] = load_prior(prior_file)
    if length_percentile is not None:
        extra["length_percentile"] = length_percentile
    try:
        opts = default_options(PriorKind(prior), k=basis_size, miss_policy=MissPolicy(miss_policy), refine=refine,
                               **extra)
    except ValueError as e:
        raise InputError(f"option: {e}") from None
    t0 = time.perf_counter()
    motion, results = reconstruct_limbs(cams, kp, root, skel, opts, height_m=height_m)
    motion.diagnostics["seconds"] = round(time.perf_counter() - t0, 3)
    out = write_motion(run.motion_limbs, motion)
    for r in results:
        d = r.diagnostics()
        log.info("  %-10s K=%-3d eta=%-8.3g gap=%-9.3g switches=%-3d reproj=%.2f px%s", r.joint, r.k,
                 r.reconstructibility, d["optimality_gap"] or 0.0, d["branch_switches"], r.reprojection_rms_px,
                 "" if d["certified"] else " (not certified: fast mode)")
    log.info("wrote %s in %.1f s", out, motion.diagnostics["seconds"])
    return out


def _reorder(kp):
    import numpy as np
    from artraj.skeleton import JOINTS
    from artraj.tracks import Keypoints2D

    idx = [kp.joints.index(j) for j in JOINTS]
    return Keypoints2D(kp.points_px[:, idx], kp.scores[:, idx], kp.image_size, kp.fps, JOINTS)


def run(args: argparse.Namespace) -> int:
    main(args.run, prior=args.prior, basis_size=args.basis_size, height_m=args.height_m,
         miss_policy=args.miss_policy, refine=not args.no_refine, program=args.program,
         length_percentile=args.length_percentile, prior_file=args.prior_file)
    return 0
