#!/usr/bin/env python3
"""The limbs stage alone, as `artraj limbs`: python scripts/run_limbs.py --help"""
import sys

from artraj.pipeline.cli import main

sys.exit(main(["limbs", *sys.argv[1:]]))
