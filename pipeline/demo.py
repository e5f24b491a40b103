"""``artraj demo``: the most complete pipeline on the embedded sample.

Until the video stages exist this copies the synthetic run folder in
``data_samples/`` (made by ``artraj synth``; see its README) to ``--out`` and
runs the limb stage on it, then compares with the folder's ground truth.
"""

from __future__ import annotations

import argparse
import logging
import shutil
from pathlib import Path

HELP = "run the most complete pipeline on the embedded sample"
log = logging.getLogger(__name__)
SAMPLE = Path(__file__).resolve().parent.parent / "data_samples" / "walk_orbit90_synth"
#: written into every demo folder, so a re-run may replace it but never another folder
MARKER = ".artraj-demo"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", type=Path, default=Path("runs/demo"), help="run folder to create (default runs/demo)")
    p.add_argument("--sample", type=Path, default=SAMPLE, help="sample run folder to start from")


def run(args: argparse.Namespace) -> int:
    import numpy as np
    from artraj.skeleton import JOINTS, LIMB_JOINTS
    from . import limbs
    from .errors import InputError
    from .formats import RunFolder, read_motion

    if not args.sample.is_dir():
        raise InputError(f"{args.sample}: sample run folder not found")
    if args.out.resolve() == args.sample.resolve():
        raise InputError(f"--out {args.out}: must differ from the sample folder, which is never modified")
    if args.out.exists() and any(args.out.iterdir()):
        if not (args.out / MARKER).exists():
            raise InputError(f"--out {args.out}: exists and is not an earlier demo folder; choose a new path")
        shutil.rmtree(args.out)
    shutil.copytree(args.sample, args.out, ignore=shutil.ignore_patterns("README.md"), dirs_exist_ok=True)
    (args.out / MARKER).write_text("created by `artraj demo`; the next demo run may replace this folder\n")
    log.info("sample %s copied to %s", args.sample, args.out)
    motion_path = limbs.main(args.out)
    run_ = RunFolder(args.out)
    est, truth = read_motion(motion_path), read_motion(run_.truth_motion)
    idx = [JOINTS.index(j) for j in LIMB_JOINTS]
    err = np.linalg.norm(est.positions_world[:, idx] - truth.positions_world[:, idx], axis=-1)
    print(f"motion: {motion_path}")
    print(f"mean error of the reconstructed joints against the sample's ground truth: {1000 * np.nanmean(err):.1f} mm")
    return 0
