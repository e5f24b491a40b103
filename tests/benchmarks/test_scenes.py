"""Pieces of the paper benchmarks (fast; no benchmark run): scene metrics, the branch plot, workers."""

from __future__ import annotations

import numpy as np
import pytest

from artraj.core.baselines import oracle_motion
from artraj.core.candidates import ray_sphere_candidates
from artraj.core.metrics import LIMB_IDX, PARENT_IDX
from artraj.core.skeleton import JOINTS
from artraj.core.synthetic import CameraKind
from benchmarks import branch, figure3
from benchmarks.limbs import oracle
from benchmarks.output import Output
from benchmarks.scenes import SceneSpec, build, limb_jitter, metrics, true_lengths


def test_jitter_of_a_cubic_is_six_times_its_coefficient():
    fps, a = 30.0, 0.7
    t = np.arange(50) / fps
    X = np.zeros((50, len(JOINTS), 3))
    X[:, :, 1] = a * t[:, None] ** 3  # third derivative 6a everywhere
    assert limb_jitter(X, fps) == pytest.approx(6 * a, rel=1e-9)
    X[:, 0, 1] += 5.0 * t**3  # the torso (pelvis) does not count
    assert limb_jitter(X, fps) == pytest.approx(6 * a, rel=1e-9)


def test_metrics_on_a_real_scene_truth_and_oracle():
    spec = SceneSpec("cmu131_01_walk_bvh11.bvh", 60, CameraKind.ORBIT90, 0, 40)
    scene = build(spec)
    L = true_lengths(scene)
    T = scene.motion.positions_world
    m = metrics(T, scene, L)
    assert m["mm"] == 0 and m["rel"] == 0 and m["right"] == 1.0
    assert m["bone_mm"] < 1.0  # the clip's bones keep their lengths to within a millimetre
    C, rays = scene.cameras.rays_world(scene.keypoints.points_px)
    orc = oracle_motion(C, rays, T, L)
    mo = metrics(orc, scene, L)
    assert mo["right"] == 1.0
    assert 1.0 < mo["mm"] < 60.0  # 2 px noise at ~4 m: centimetres, not decimetres
    # mirroring every limb onto the other candidate puts every decisive frame on the wrong side
    flipped = T.copy()
    for i, p in zip(LIMB_IDX, PARENT_IDX):
        cand = ray_sphere_candidates(C, rays[:, i], T[:, p], L[i])
        d = T[:, i] - T[:, p]
        plus, minus = cand.points(np.ones(len(T))), cand.points(-np.ones(len(T)))
        far = np.linalg.norm(plus - d, axis=1) > np.linalg.norm(minus - d, axis=1)
        flipped[:, i] = T[:, p] + np.where(far[:, None], plus, minus)
    assert metrics(flipped, scene, L)["right"] < 0.05
    # the oracle as benchmarks.limbs scores it (the distance of the nearer candidate)
    err = oracle(scene, L)[:, list(LIMB_IDX)]
    assert np.allclose(err, np.linalg.norm(orc - T, axis=-1)[:, list(LIMB_IDX)], equal_nan=True)


def test_branch_plot_and_discussion_from_records(tmp_path):
    scip = [{"F": 20, "K": 4, "camera": "orbit", "ours_e": 1.0, "scip_e": 1.0, "scip_dual": 1.0, "equal": True,
             "certified": True, "ours_s": 0.002, "scip_s": 0.5}]
    ours = [{"F": F, "K": K, "camera": "orbit", "s": s, "gap": 0.0, "nodes": 3, "certified": True, "agree": 1.0,
             "e_truth_ratio": 1.0, "cap": 4096} for F, K, s in ((100, 5, 0.01), (300, 10, 0.05))]
    data = {"quick": True, "jobs": 1, "seed": 2011, "scip": scip, "ours": ours, "envelope": ours[:1],
            "envelope_of": [0], "seconds": 1.0}
    md = branch.render(data, "python -m benchmarks branch --quick", Output(tmp_path))
    assert (tmp_path / "docs" / "bench" / "branch_time.png").stat().st_size > 1000
    assert "![time against F](docs/bench/branch_time.png)" in md
    # 0.01 s at F = 100 and 0.05 s at F = 300: exponent log 5 / log 3 = 1.46
    assert "F^1.5" in md and "1 of 1 instances reach the same optimum" in md and "250x" in md
    assert "Certified: 1 of 1 with the envelope bound" in md


def test_worker_processes_give_the_serial_records():
    """--jobs 2 schedules the points differently (longest first, two processes) but each point carries
    its own seed: the records are identical to a serial run's."""
    from benchmarks.pool import pool_map

    tasks = figure3.figure3_tasks(quick=True, seed=0)
    # a few cheap points of different panels (60 frames, the discrete stage), seeds 0 and 1
    pick = tasks["a"][:1] + tasks["b"][1:3] + tasks["d"][:1]
    pick += [figure3.Fig3Task("d", figure3.SceneSpec(t.spec.clip, t.spec.start, t.spec.camera, 1,
                                                             t.spec.frames, missing=t.x), t.x) for t in tasks["d"][:1]]
    serial = pool_map(figure3.run_figure3_task, pick, jobs=1)
    parallel = pool_map(figure3.run_figure3_task, pick, jobs=2, cost=figure3.task_cost)
    assert parallel == serial
    # and the seeds matter: seed 1's scene is not seed 0's
    assert serial[-1]["rel"] != serial[-2]["rel"] or serial[-1]["seen"] != serial[-2]["seen"]
    assert len(serial[0]) == 9 and all(np.isfinite(r["rel"]) for r in serial[0])
