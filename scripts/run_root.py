#!/usr/bin/env python3
"""The root stage alone, as `artraj root`: python scripts/run_root.py --help"""
from _stage import run_stage

run_stage("root")
