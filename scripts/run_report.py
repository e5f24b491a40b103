#!/usr/bin/env python3
"""The report stage alone, as `artraj report`: python scripts/run_report.py --help"""
import sys

from artraj.pipeline.cli import main

sys.exit(main(["report", *sys.argv[1:]]))
