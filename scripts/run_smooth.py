#!/usr/bin/env python3
"""The smooth stage alone, as `artraj smooth`: python scripts/run_smooth.py --help"""
from _stage import run_stage

run_stage("smooth")
