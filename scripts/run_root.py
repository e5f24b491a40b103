#!/usr/bin/env python3
"""The root stage alone, as `artraj root`: python scripts/run_root.py --help"""
import sys

from artraj.pipeline.cli import main

sys.exit(main(["root", *sys.argv[1:]]))
