#!/usr/bin/env python3
"""The export stage alone, as `artraj export`: python scripts/run_export.py --help"""
from _stage import run_stage

run_stage("export")
