#!/usr/bin/env python3
"""The report stage alone, as `artraj report`: python scripts/run_report.py --help"""
from _stage import run_stage

run_stage("report")
