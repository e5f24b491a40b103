#!/usr/bin/env python3
"""The limbs stage alone, as `artraj limbs`: python scripts/run_limbs.py --help"""
from _stage import run_stage

run_stage("limbs")
