"""``artraj config --print``: the resolved configuration of ``artraj run``, as TOML."""

from __future__ import annotations

import argparse
from pathlib import Path

HELP = "show the resolved configuration"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--print", dest="print_", action="store_true", help="print the configuration (the default)")
    p.add_argument("--config", type=Path, help="TOML file to apply over the defaults")
    p.add_argument("--set", action="append", default=[], metavar="STAGE.OPTION=VALUE", help="override one option")


def run(args: argparse.Namespace) -> int:
    from .runner import resolve_config, to_toml

    print(to_toml(resolve_config(args.config, args.set)), end="")
    return 0
