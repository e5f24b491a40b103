"""``artraj bench``: benchmarks that print the project's measured figures."""

from __future__ import annotations

import argparse

HELP = "benchmarks that print the project's measured figures"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("what", choices=["limbs", "branch"], help="which benchmark")
    p.add_argument("--quick", action="store_true", help="a small subset (smoke check)")
    p.add_argument("--seed", type=int, default=0)


def run(args: argparse.Namespace) -> int:
    if args.what == "limbs":
        from .bench_limbs import run as run_limbs

        print(run_limbs(quick=args.quick, seed=args.seed))
    else:
        from .bench_branch import run as run_branch

        print(run_branch(quick=args.quick))
    return 0
