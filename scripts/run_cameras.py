#!/usr/bin/env python3
"""The cameras stage alone, as `artraj cameras`: python scripts/run_cameras.py --help"""
import sys

from artraj.pipeline.cli import main

sys.exit(main(["cameras", *sys.argv[1:]]))
