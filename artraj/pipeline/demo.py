"""``artraj demo``: the whole pipeline on the first embedded sample, compared with its truth.

Runs ``artraj run data_samples/walk_orbit90 --out RUN`` (a rendered video of a
CMU walk seen by a hand-held camera, with its 2D keypoints; see the sample's
README), then prints where the outputs are and the end-to-end error against
the sample's ground truth after a similarity alignment (W-MPJPE over the
whole sequence, PA-MPJPE per frame), and the recovered metric scale.
"""

from __future__ import annotations

import argparse
import logging
import shutil
from pathlib import Path

HELP = "run the most complete pipeline on the embedded sample"
log = logging.getLogger(__name__)
SAMPLE = Path(__file__).resolve().parents[2] / "data_samples" / "walk_orbit90"
#: The subject's height, given as a user would give theirs: CMU subject 131's
#: head joint (eye level) stands 1.43 m high, 0.936 of the height in Winter's
#: table (artraj.core.skeleton), so about 1.53 m. Without it the root stage assumes
#: 1.70 m and the metric scale comes out about 11% large.
SAMPLE_HEIGHT_M = 1.53
#: written into every demo folder, so a re-run may replace it but never another folder
MARKER = ".artraj-demo"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=Path, default=Path("runs/demo"), help="run folder to create (default runs/demo)")
    p.add_argument("--sample", type=Path, default=SAMPLE, help="input folder (video + keypoints) to run on")
    p.add_argument("--fresh", action="store_true", help="start from an empty run folder (default: resume)")
    p.add_argument("--height-m", type=float, default=SAMPLE_HEIGHT_M,
                   help=f"the subject's height (default {SAMPLE_HEIGHT_M}, the sample's)")


def compare_with_truth(run_dir: Path, truth_dir: Path) -> dict:
    """W-MPJPE, PA-MPJPE (mm; :mod:`artraj.core.metrics`, all joints) and the scale of the camera path
    against the truth."""
    from artraj.core.metrics import pa_mpjpe, w_mpjpe
    from artraj.sfm.evaluate import pose_errors

    from .formats import RunFolder, read_cameras, read_motion

    run = RunFolder(run_dir)
    est = read_motion(run.latest_motion())
    truth = read_motion(truth_dir / "motion.json").subset(est.joints)
    E, T = est.positions_world, truth.positions_world
    w = w_mpjpe(E, T)
    pa, _ = pa_mpjpe(E, T)
    # the camera path's scale as the camera benchmark measures it (rotation from the orientations, so a
    # straight path is fine too); NaN for a camera that does not travel
    cam_scale = pose_errors(read_cameras(run.latest_cameras()), read_cameras(truth_dir / "cameras.json")).scale
    return {"w_mpjpe_mm": 1000 * w, "pa_mpjpe_mm": 1000 * pa, "camera_scale": cam_scale}


def run(args: argparse.Namespace) -> int:
    from .cli import main as cli_main
    from .errors import InputError

    if not args.sample.is_dir():
        raise InputError(f"{args.sample}: sample folder not found")
    if args.out.resolve() == args.sample.resolve():
        raise InputError(f"--out {args.out}: must differ from the sample folder, which is never modified")
    if args.out.exists() and any(args.out.iterdir()):
        if not (args.out / MARKER).exists():
            raise InputError(f"--out {args.out}: exists and is not an earlier demo folder; choose a new path")
        if args.fresh:
            shutil.rmtree(args.out)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / MARKER).write_text("created by `artraj demo`; the next demo run may replace this folder\n")
    code = cli_main(["run", str(args.sample), "--out", str(args.out), "--height-m", str(args.height_m)])
    if code:
        return code
    truth = args.sample / "truth"
    if (truth / "motion.json").exists():
        r = compare_with_truth(args.out, truth)
        print(f"against the sample's ground truth: W-MPJPE {r['w_mpjpe_mm']:.0f} mm, "
              f"PA-MPJPE {r['pa_mpjpe_mm']:.0f} mm, camera path scale {r['camera_scale']:.3f} (1 = metric right)")
    print(f"motion: {args.out / 'motion.json'}; exports and report in {args.out / 'export'}")
    return 0
