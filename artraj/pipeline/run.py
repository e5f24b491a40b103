"""``artraj run INPUT --out RUN``: the whole pipeline, from a video folder to exported motion.

See :mod:`artraj.pipeline.runner` for what is skipped, resumed and recorded.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from .options import add_configuration_arguments

HELP = "the whole pipeline: from a video folder to exported motion"
log = logging.getLogger(__name__)


def add_arguments(p: argparse.ArgumentParser) -> None:
    from .runner import STAGE_NAMES

    p.add_argument("input", type=Path, metavar="INPUT",
                   help="a video file, or a folder with a video or frames/ and 2D keypoints (never modified)")
    p.add_argument("--out", type=Path, required=True, metavar="RUN", help="run folder to write")
    add_configuration_arguments(p)
    p.add_argument("--height-m", type=float, help="subject height in metres (root, limbs and export)")
    p.add_argument("--from", dest="from_stage", choices=STAGE_NAMES, help="run again from this stage on")
    p.add_argument("--only", choices=STAGE_NAMES, help="run just this stage")
    p.add_argument("--force", action="store_true", help="run every stage even if nothing changed")


def run(args: argparse.Namespace) -> int:
    import time

    from .runner import StageFailed, key_numbers, resolve_config, run_pipeline

    sets = list(args.set)
    if args.height_m is not None:
        sets += [f"{stage}.height-m={args.height_m}" for stage in ("root", "limbs", "export")]
    cfg = resolve_config(args.config, sets)
    t0 = time.perf_counter()
    try:
        rows = run_pipeline(args.input, args.out, cfg, from_stage=args.from_stage, only=args.only, force=args.force)
    except StageFailed as e:
        print(f"artraj run: {e}", file=sys.stderr)
        # a stage's bad input is the run's bad input (2), its Ctrl-C the run's (130)
        return e.code if e.code in (2, 130) else 1
    print(f"\n{'stage':<10} {'status':<28} {'seconds':>8}")
    for r in rows:
        print(f"{r['name']:<10} {r['status']:<28} {r['seconds']:>8.1f}")
    print(f"{'total':<10} {'':<28} {time.perf_counter() - t0:>8.1f}")
    for line in key_numbers(args.out):
        print(line)
    print(f"outputs in {args.out} (motion.json; export/ when the export stage exists)")
    return 0
