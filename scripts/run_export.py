#!/usr/bin/env python3
"""The export stage alone, as `artraj export`: python scripts/run_export.py --help"""
import sys

from artraj.pipeline.cli import main

sys.exit(main(["export", *sys.argv[1:]]))
