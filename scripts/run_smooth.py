#!/usr/bin/env python3
"""The smooth stage alone, as `artraj smooth`: python scripts/run_smooth.py --help"""
import sys

from artraj.pipeline.cli import main

sys.exit(main(["smooth", *sys.argv[1:]]))
