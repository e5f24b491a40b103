"""The pieces of the benchmark written in pipeline.bench_paper / bench_all (fast; no full benchmark run)."""

from __future__ import annotations

import numpy as np
import pytest

from artraj.basis import dct_basis
from artraj.candidates import Candidates, ray_sphere_candidates
from artraj.skeleton import JOINTS, LIMB_JOINTS
from artraj.synthetic import CameraKind
from pipeline import bench_all, bench_paper
from pipeline.bench_limbs import relative_error


def _orbit_rays(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Camera centres on a 90-degree orbit 4 m from the origin and unit rays to the points X (F, 3)."""
    phi = np.linspace(-np.pi / 4, np.pi / 4, len(X))
    C = np.stack([4 * np.sin(phi), 1.5 + 0 * phi, 4 * np.cos(phi)], axis=1)
    v = X - C
    return C, v / np.linalg.norm(v, axis=1, keepdims=True)


def test_trajectory_basis_recovers_a_trajectory_in_the_basis_exactly():
    F, K = 80, 6
    rng = np.random.default_rng(3)
    X = dct_basis(F, K) @ rng.normal(scale=0.3, size=(K, 3))
    C, v = _orbit_rays(X)
    v[[5, 6, 7, 40]] = np.nan  # missing frames are filled by the basis
    est = bench_paper.trajectory_basis_points(C, v, K)
    assert np.max(np.linalg.norm(est - X, axis=1)) < 1e-8
    # cross-validation picks a basis at least as large as the truth's and still recovers it
    est_cv, k, scores = bench_paper.trajectory_basis_cv(C, v, [2, 4, 6, 10])
    assert k >= K and scores[2] > 1e-3 and scores[k] < 1e-8
    assert np.max(np.linalg.norm(est_cv - X, axis=1)) < 1e-6


def test_trajectory_basis_fails_with_a_still_camera():
    """No camera motion: depth along the rays is unobservable for a smooth trajectory (ECCV 2010's limit)."""
    F, K = 80, 6
    X = dct_basis(F, K) @ np.random.default_rng(4).normal(scale=0.3, size=(K, 3))
    C = np.tile([0.0, 1.5, 4.0], (F, 1))
    v = X - C
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    est = bench_paper.trajectory_basis_points(C, v, K)
    # X' = C + lambda (X - C) lies in the basis too (C is constant): the estimate fits every ray
    # but sits at the wrong depth
    d = est - C
    cos = np.einsum("fi,fi->f", d, v) / np.linalg.norm(d, axis=1)
    assert np.max(np.arccos(np.clip(cos, -1, 1))) < 1e-6
    assert np.mean(np.linalg.norm(est - X, axis=1)) > 0.02


def test_jitter_of_a_cubic_is_six_times_its_coefficient():
    fps, a = 30.0, 0.7
    t = np.arange(50) / fps
    X = np.zeros((50, len(JOINTS), 3))
    X[:, :, 1] = a * t[:, None] ** 3  # third derivative 6a everywhere
    assert bench_paper.limb_jitter(X, fps) == pytest.approx(6 * a, rel=1e-9)
    X[:, 0, 1] += 5.0 * t**3  # the torso (pelvis) does not count
    assert bench_paper.limb_jitter(X, fps) == pytest.approx(6 * a, rel=1e-9)


def test_nearest_previous_follows_a_smooth_limb_and_jumps_at_a_crossing():
    F = 60
    t = np.linspace(0, 1, F)
    # limb of 0.3 m around a still parent at the origin, swinging in the x-z plane; camera on the -z side
    ang = 0.4 + 0.8 * t
    rel = 0.3 * np.stack([np.sin(ang), 0 * t, np.cos(ang)], axis=1)
    C = np.tile([0.2, 0.0, -4.0], (F, 1))
    v = rel - C
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    cand = ray_sphere_candidates(C, v, np.zeros((F, 3)), 0.3)
    truth = np.where(np.einsum("fi,fi->f", rel - cand.mid, cand.ray) >= 0, 1.0, -1.0)
    v_gap = v.copy()
    v_gap[10:14] = np.nan
    cand_gap = ray_sphere_candidates(C, v_gap, np.zeros((F, 3)), 0.3)
    sign = bench_paper.nearest_previous_signs(cand_gap)
    seen = cand_gap.observed
    assert np.all(sign[~seen] == 0)
    # both candidate chains are smooth here (the mirror image of a smooth swing is smooth), so the
    # greedy follows one of them through the gap without switching
    assert np.all(sign[seen] == truth[seen]) or np.all(sign[seen] == -truth[seen])
    # a limb passing through the grazing point (its two candidates meet, half = 0): greedy keeps the
    # side it was on, so after the crossing it is on the wrong branch, the baseline's known failure
    half = np.abs(np.linspace(-0.3, 0.3, 7))
    ray = np.tile([1.0, 0.0, 0.0], (7, 1))
    mid = np.tile([0.0, 0.1, 0.0], (7, 1))
    crossing = Candidates(mid, ray, half, np.ones(7, bool), np.zeros(7, bool), np.full(7, 0.1))
    assert list(bench_paper.nearest_previous_signs(crossing)) == [1, 1, 1, 1, 1, 1, 1]  # truth: +,+,+,., -,-,-


def test_metrics_on_a_real_scene_truth_and_oracle():
    spec = bench_paper.SceneSpec("cmu131_01_walk_bvh11.bvh", 60, CameraKind.ORBIT90, 0, 40)
    scene = bench_paper.build(spec)
    L = bench_paper.true_lengths(scene)
    T = scene.motion.positions_world
    m = bench_paper.metrics(T, scene, L)
    assert m["mm"] == 0 and m["rel"] == 0 and m["right"] == 1.0
    assert m["bone_mm"] < 1.0  # the clip's bones keep their lengths to within a millimetre
    assert bench_paper.limb_relative_errors(T + 0.0, T) == pytest.approx(np.zeros(len(LIMB_JOINTS)))
    orc = bench_paper.oracle_motion(scene, L)
    mo = bench_paper.metrics(orc, scene, L)
    assert mo["right"] == 1.0
    assert 1.0 < mo["mm"] < 60.0  # 2 px noise at ~4 m: centimetres, not decimetres
    # mirroring every limb onto the other candidate puts every decisive frame on the wrong side
    C, rays = scene.cameras.rays_world(scene.keypoints.points_px)
    flipped = T.copy()
    for i, p in zip(bench_paper.LIMB_IDX, bench_paper.PARENT_IDX):
        cand = ray_sphere_candidates(C, rays[:, i], T[:, p], L[i])
        d = T[:, i] - T[:, p]
        plus, minus = cand.points(np.ones(len(T))), cand.points(-np.ones(len(T)))
        far = np.linalg.norm(plus - d, axis=1) > np.linalg.norm(minus - d, axis=1)
        flipped[:, i] = T[:, p] + np.where(far[:, None], plus, minus)
    assert bench_paper.metrics(flipped, scene, L)["right"] < 0.05
    # nan-free input: the per-limb relative errors are bench_limbs.relative_error's terms
    noisy = T + np.random.default_rng(1).normal(scale=0.02, size=T.shape)
    assert np.mean(bench_paper.limb_relative_errors(noisy, T)) == pytest.approx(relative_error(noisy, T), rel=1e-12)


def test_branch_report_is_parsed_into_a_plot(tmp_path, monkeypatch):
    monkeypatch.setattr(bench_all, "PLOT_DIR", tmp_path)
    monkeypatch.setattr(bench_all, "OUT_ROOT", tmp_path)
    md = "\n".join([
        "## 3. The binary program", "### Against SCIP (K = 4)", "| F | K | camera | a | b | c | d | e | ours s | SCIP s | r |",
        "|---|", "| 20 | 4 | orbit | 1 | 1 | 1 | yes | True | 0.002 | 0.5 | 250x |",
        "### Ours alone", "| F | K | camera | s | gap | nodes | certified | agree | E |", "|---|",
        "| 100 | 5 | orbit | 0.01 | 0 | 3 | True | 1.00 | 1.0 |", "| 300 | 10 | orbit | 0.05 | 0 | 3 | True | 1.00 | 1.0 |",
    ])
    path = bench_all._branch_plot(md)
    assert path == "branch_time.png" and (tmp_path / path).stat().st_size > 1000
    text = bench_all._branch_discussion(md)
    # 0.01 s at F = 100 and 0.05 s at F = 300: exponent log 5 / log 3 = 1.46
    assert "F^1.5" in text and "1 of 1 instances reach the same optimum" in text and "250x" in text


def test_worker_processes_give_the_serial_records():
    """--jobs 2 schedules the points differently (longest first, two processes) but each point carries
    its own seed: the records are identical to a serial run's."""
    from pipeline.bench_pool import pool_map

    tasks = bench_paper.figure3_tasks(quick=True, seed=0)
    # a few cheap points of different panels (60 frames, the discrete stage), seeds 0 and 1
    pick = tasks["a"][:1] + tasks["b"][1:3] + tasks["d"][:1]
    pick += [bench_paper.Fig3Task("d", bench_paper.SceneSpec(t.spec.clip, t.spec.start, t.spec.camera, 1,
                                                             t.spec.frames, missing=t.x), t.x) for t in tasks["d"][:1]]
    serial = pool_map(bench_paper.run_figure3_task, pick, jobs=1)
    parallel = pool_map(bench_paper.run_figure3_task, pick, jobs=2, cost=bench_paper._fig3_cost)
    assert parallel == serial
    # and the seeds matter: seed 1's scene is not seed 0's
    assert serial[-1]["rel"] != serial[-2]["rel"] or serial[-1]["seen"] != serial[-2]["seen"]
    assert len(serial[0]) == 9 and all(np.isfinite(r["rel"]) for r in serial[0])
