#!/usr/bin/env python3
"""The keypoints stage alone, as `artraj keypoints`: python scripts/run_keypoints.py --help"""
from _stage import run_stage

run_stage("keypoints")
