"""Global bundle adjustment time from COLMAP's log lines (artraj.sfm.colmap_log), both mappers."""

import pytest

from artraj.sfm.colmap_log import global_ba_seconds

INCREMENTAL = """\
I20261216 22:58:47.415315 139943135153024 incremental_pipeline.cc:465] Finding good initial image pair
I20261216 22:58:47.626444 139943135153024 incremental_pipeline.cc:492] Registering initial image pair #12 and #7
I20261216 22:58:47.631881 139943135153024 incremental_pipeline.cc:510] Global bundle adjustment
I20261216 22:58:47.636698 139943135153024 incremental_pipeline.cc:620] Registering image #8 (num_reg_frames=2)
I20261216 22:58:49.028321 139943135153024 incremental_pipeline.cc:88] Retriangulation and Global bundle adjustment
I20261216 22:58:49.207060 139943135153024 incremental_pipeline.cc:88] Retriangulation and Global bundle adjustment
I20261216 22:58:49.275530 139943135153024 incremental_pipeline.cc:826] Keeping successful reconstruction
"""

GLOBAL = """\
I20261216 23:36:58.499791 1 global_mapper.cc:1] Global positioning done in 11.1003 seconds
I20261216 23:36:58.507030 1 global_mapper.cc:1] === Running iterative bundle adjustment ===
I20261216 23:36:59.303480 1 global_mapper.cc:1] Global bundle adjustment iteration 1 / 3, fixed-rotation stage finished
I20261216 23:37:00.193419 1 global_mapper.cc:1] Iterative bundle adjustment done in 1.68637 seconds
I20261216 23:37:02.546466 1 global_mapper.cc:1] Iterative retriangulation and refinement done in 2.35303 seconds
"""


def test_incremental_mapper_log():
    # 47.631881 -> 47.636698, 49.028321 -> 49.207060, 49.207060 -> 49.275530
    assert global_ba_seconds(INCREMENTAL.splitlines()) == pytest.approx(0.004817 + 0.178739 + 0.06847, abs=1e-6)


def test_global_mapper_log():
    assert global_ba_seconds(GLOBAL.splitlines()) == pytest.approx(1.68637 + 2.35303, abs=1e-9)


def test_other_lines_count_nothing():
    assert global_ba_seconds(["some tqdm bar 50%", "", "E20261216 garbled"]) == 0.0
