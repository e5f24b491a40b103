"""``artraj config --print``: the resolved configuration of ``artraj run``, as TOML."""

from __future__ import annotations

import argparse

from .options import add_configuration_arguments

HELP = "show the resolved configuration"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--print", dest="print_", action="store_true", help="print the configuration (the default)")
    add_configuration_arguments(p)


def run(args: argparse.Namespace) -> int:
    from .runner import resolve_config, to_toml

    print(to_toml(resolve_config(args.config, args.set)), end="")
    return 0
