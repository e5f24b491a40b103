"""Shared by the stage scripts: run one ``artraj`` subcommand with this script's arguments.

The scripts are for people who prefer ``python scripts/run_cameras.py RUN`` to
``artraj cameras RUN``; they call the same entry point (``pipeline.cli.main``),
so every option, message and exit status is the command's own.
"""

from __future__ import annotations

import sys
from pathlib import Path


def run_stage(name: str) -> None:
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # a checkout without `pip install -e .`
    from pipeline.cli import main

    sys.exit(main([name, *sys.argv[1:]]))
