#!/usr/bin/env python3
"""The whole pipeline, as `artraj run`: python scripts/run_all.py INPUT --out RUN"""
from _stage import run_stage

run_stage("run")
