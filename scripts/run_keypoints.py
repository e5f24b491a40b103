#!/usr/bin/env python3
"""The keypoints stage alone, as `artraj keypoints`: python scripts/run_keypoints.py --help"""
import sys

from artraj.pipeline.cli import main

sys.exit(main(["keypoints", *sys.argv[1:]]))
