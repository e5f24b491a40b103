#!/usr/bin/env python3
"""The frames stage alone, as `artraj frames`: python scripts/run_frames.py --help"""
import sys

from artraj.pipeline.cli import main

sys.exit(main(["frames", *sys.argv[1:]]))
