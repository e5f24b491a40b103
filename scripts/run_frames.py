#!/usr/bin/env python3
"""The frames stage alone, as `artraj frames`: python scripts/run_frames.py --help"""
from _stage import run_stage

run_stage("frames")
