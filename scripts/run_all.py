#!/usr/bin/env python3
"""The whole pipeline, as `artraj run`: python scripts/run_all.py INPUT --out RUN"""
import sys

from artraj.pipeline.cli import main

sys.exit(main(["run", *sys.argv[1:]]))
