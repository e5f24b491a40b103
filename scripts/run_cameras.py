#!/usr/bin/env python3
"""The cameras stage alone, as `artraj cameras`: python scripts/run_cameras.py --help"""
from _stage import run_stage

run_stage("cameras")
