"""``artraj bench``: benchmarks that print the project's measured figures.

``artraj bench WHAT [--quick]`` runs one benchmark module's ``run`` and prints
its table; ``make bench`` (``python -m pipeline.bench_all``) runs them all
into BENCHMARKS.md. ``artraj bench prior`` also takes ``--corpus DIR`` (default
``$ARTRAJ_CORPUS``), ``--split dev|report`` and ``--jobs N``.
"""

from __future__ import annotations

import argparse
import importlib
from pathlib import Path

HELP = "benchmarks that print the project's measured figures"

#: benchmark -> (module, what it measures)
BENCHMARKS: dict[str, tuple[str, str]] = {
    "limbs": ("pipeline.bench_limbs", "limb accuracy per camera kind: prior none, default, per-frame oracle"),
    "limbs-heldout": ("pipeline.bench_limbs_heldout", "the limb table on windows of a clip the defaults were not tuned on"),
    "prior": ("pipeline.bench_prior", "the limb stage on CMU subjects held out, by activity family: paper, "
                                      "current rules, learned prior, oracle"),
    "branch": ("pipeline.bench_branch", "the exact branch program against SCIP and alone up to F = 1,000"),
    "root": ("pipeline.bench_root", "torso accuracy and the metric scale"),
    "smooth": ("pipeline.bench_smooth", "smoothing: error and jitter against the limb stage, speed"),
    "cameras": ("pipeline.bench_cameras", "the camera stage on rendered videos against the true cameras"),
    "render": ("pipeline.bench_render", "renderer speed and texture"),
    "keypoints": ("pipeline.bench_keypoints", "keypoint import: following one person in a crowd"),
    "real": ("pipeline.bench_real", "real video: each Pose2Sim view alone against a four-view reference"),
    "detect": ("pipeline.bench_detect", "the detect stage on real 1088x1920 video: frames/s, memory, person found"),
}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("what", choices=list(BENCHMARKS), help="; ".join(f"{k}: {v[1]}" for k, v in BENCHMARKS.items()))
    p.add_argument("--quick", action="store_true", help="a small subset (smoke check)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--corpus", type=Path, default=None,
                   help="prior: the motion-capture corpus (default $ARTRAJ_CORPUS, else the shipped clips, a smoke set)")
    p.add_argument("--split", choices=["dev", "report"], default=None,
                   help="prior: the development subjects, or the folds over the others (default report; dev with --quick)")
    p.add_argument("--jobs", type=int, default=None, help="prior: worker processes (default 2)")


def run(args: argparse.Namespace) -> int:
    module = importlib.import_module(BENCHMARKS[args.what][0])
    if args.what == "branch":
        print(module.run(quick=args.quick))
    elif args.what == "prior":
        print(module.run(quick=args.quick, seed=args.seed, corpus=args.corpus, split=args.split, jobs=args.jobs))
    else:
        print(module.run(quick=args.quick, seed=args.seed))
    return 0
