"""Smoke check of ``make bench``: ``python -m benchmarks --quick --out TMP`` end to end.

One run (about 30-60 s on 2 cores: every section on small subsets, the pipeline on walk_tripod),
then checks on what it wrote: every section with its command, tables that parse, relations between
the numbers that a broken method, solver or metric would break, and real plots. The repository's
own BENCHMARKS.md and docs/bench/ must not be touched.
"""

from __future__ import annotations

import hashlib
import json
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from artraj.pipeline.report import THREE_DIR
from benchmarks import baselines, figure3
from benchmarks.pool import default_jobs
from benchmarks.registry import DEFAULT
from benchmarks.runner import SERIAL
from tests.paths import REPO

pytestmark = pytest.mark.slow  # the whole quick benchmark set, every stage run

ROOT = REPO
SECTION_TITLES = {
    "figure3": "## 1. The paper's Figure 3",
    "baselines": "## 2. Baselines",
    "branch": "## 3. The binary program",
    "pipeline": "## 4. The pipeline on the embedded samples",
    "real": "## 5. Real video: Pose2Sim's four calibrated views",
    "prior": "## 6. The learned prior, leave subjects out",
    "e2e": "## 7. The whole pipeline on rendered motion that is not a walk",
}


def _repo_outputs() -> dict[str, str]:
    """Hashes of the committed benchmark outputs (which the --out run must leave alone)."""
    paths = [ROOT / "BENCHMARKS.md", *sorted((ROOT / "docs" / "bench").rglob("*")),
             *sorted((ROOT / "benchmarks" / "records").glob("*.json"))]
    return {str(p): hashlib.sha256(p.read_bytes()).hexdigest() for p in paths if p.is_file()}


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory) -> tuple[Path, float]:
    out = tmp_path_factory.mktemp("bench_quick")
    before = _repo_outputs()
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "benchmarks", "--quick", "--out", str(out)], cwd=ROOT,
                          capture_output=True, text=True, timeout=900)  # a hang guard, not a timing test
    wall = time.perf_counter() - t0
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert _repo_outputs() == before, "--out run changed the repository's BENCHMARKS.md, records or docs/bench/"
    print(f"python -m benchmarks --quick: {wall:.0f} s wall")
    return out, wall


def _records(out: Path, name: str, whole: bool = False) -> dict:
    """The stored records of benchmark ``name`` (or the whole stored document)."""
    doc = json.loads((out / "benchmarks" / "records" / f"{name}.json").read_text())
    return doc if whole else doc["records"]


def _table(md: str, header_start: str) -> list[list[str]]:
    """Body rows (cells) of the first markdown table whose header line starts with ``header_start``."""
    lines = md.splitlines()
    start = next(i for i, ln in enumerate(lines) if ln.startswith(header_start))
    rows = []
    for ln in lines[start + 2:]:
        if not ln.startswith("|"):
            break
        rows.append([c.strip() for c in ln.strip().strip("|").split("|")])
    return rows


def _section(md: str, name: str) -> str:
    start = md.index(SECTION_TITLES[name])
    later = [md.index(t) for t in SECTION_TITLES.values() if t in md and md.index(t) > start]
    return md[start:min(later, default=len(md))]


def test_every_section_is_there_with_its_command_and_timing(quick_run):
    out, _ = quick_run
    md = (out / "BENCHMARKS.md").read_text()
    header = {r[0]: r for r in _table(md, "| section | run | seed |")}
    assert list(header) == list(DEFAULT)
    for name, (_, run, seed, jobs, seconds, finished, commit) in header.items():
        assert run == "--quick" and seed == "0" and commit
        assert int(jobs) == (1 if name in SERIAL else default_jobs())  # real, e2e, pipeline: child processes
        assert 0 <= float(seconds) < 600 and finished.endswith("UTC")
        text = _section(md, name)
        assert f"Command: `python -m benchmarks {name} --quick`" in text
        assert "**What it shows.**" in text and "**Where" in text  # the discussion: what it shows, where it fails
        doc = _records(out, name, whole=True)
        assert doc["benchmark"] == name and doc["quick"] and doc["command"] == f"python -m benchmarks {name} --quick"


def test_figure3_records_and_tables(quick_run):
    out, _ = quick_run
    data = _records(out, "figure3")
    tasks = figure3.figure3_tasks(quick=True, seed=0)
    assert len(data["a"]) == 9 * len(tasks["a"])  # one record per limb and scene
    for panel in ("b", "c_fixed", "c_refined", "d"):
        assert len(data[panel]) == len(tasks[panel])
        assert [r["x"] for r in data[panel]] == [t.x for t in tasks[panel]]
    rel_a = np.array([r["rel"] for r in data["a"]])
    assert np.all(np.isfinite(rel_a)) and np.all(rel_a > 0)
    # fixed radius: too short a sphere leaves only tangent points (error -> 1), too long runs the
    # candidates out along the rays (error ~ scale); the true radius is far better than both
    for group in ("stationary", "moving"):
        fixed = {r["x"]: r["rel"] for r in data["c_fixed"] if r["group"] == group}
        at1 = fixed[min(fixed, key=lambda x: abs(np.log(x)))]
        assert at1 < 0.9
        assert fixed[min(fixed)] == pytest.approx(1.0, abs=0.05)
        assert fixed[max(fixed)] == pytest.approx(max(fixed), rel=0.1)
    # dropping keypoints: the share seen falls with the requested fraction, by about that fraction
    for r in data["d"]:
        assert r["seen"] == pytest.approx(1 - r["x"], abs=0.05)
    md = (out / "BENCHMARKS.md").read_text()
    rows = _table(md, "| root error / limb length |")
    assert len(rows) == len(tasks["b"])  # one scene per camera group and ratio in --quick
    for _x, group, n, med, mean, mm in rows:
        assert group in ("stationary", "moving") and int(n) == 1
        assert float(med) == pytest.approx(float(mean)) and 0 < float(med) < 2 and 10 < float(mm) < 1000
    # quoting this run's baselines (figure3 is redrawn once they exist)
    base = _records(out, "baselines")
    none = np.mean([r["none"]["rel"] for _, _, r in base["per_scene"]])
    assert f"gives {none:.3f} (`--prior none`)" in _section(md, "figure3").split("Against the paper", 1)[1]


def test_baselines_order_oracle_default_paper(quick_run):
    out, _ = quick_run
    md = (out / "BENCHMARKS.md").read_text()
    rows = {r[0]: [float(v) for v in r[1:]] for r in _table(md, "| method | error mm |")}
    by = {key: dict(zip(("mm", "rel", "right", "bone", "jitter", "s"), rows[label]))
          for key, label in baselines.METHODS}

    def mm(m):
        return by[m]["mm"]

    def rel(m):
        return by[m]["rel"]

    def right(m):
        return by[m]["right"]

    def bone(m):
        return by[m]["bone"]

    assert mm("truth") == 0 and rel("truth") == 0 and right("truth") == 1
    # the floor, then the anatomical priors, then the paper's method alone (mean of the quick scenes)
    assert mm("oracle") < mm("default") < mm("none")
    assert rel("oracle") < rel("default") < rel("none")
    assert right("oracle") == 1.0 and right("default") > right("none")
    # 2 px at ~4-8 m with every branch right: centimetres
    assert 5 < mm("oracle") < 50
    # the articulated methods keep the given lengths; the per-joint trajectory basis does not
    assert bone("none") < 1 and bone("default") < 1 and bone("nearest") < 1 and bone("dct") > 50
    # smoothing must not make things worse and must lower the jitter
    assert mm("smoothed") < 1.1 * mm("default") and by["smoothed"]["jitter"] < by["default"]["jitter"]
    data = _records(out, "baselines")
    assert data["frames"] == 60 and len(data["per_scene"]) == 2
    for _, _, r in data["per_scene"]:
        assert r["oracle"]["mm"] < r["default"]["mm"] < r["none"]["mm"]
        # the cross-check against benchmarks.limbs.oracle (seen frames only vs all frames)
        assert r["oracle"]["mm_bench_limbs"] == pytest.approx(r["oracle"]["mm"], rel=0.2)


def test_branch_ours_equals_scip_and_certified_optima_beat_the_truth(quick_run):
    out, _ = quick_run
    md = _section((out / "BENCHMARKS.md").read_text(), "branch")
    scip_rows = _table(md, "| F | K | camera | ours E |")
    assert [(int(r[0]), r[2]) for r in scip_rows] == [(20, "orbit"), (20, "fixed")]
    for r in scip_rows:
        ours_e, scip_e, dual = float(r[3]), float(r[4]), float(r[5])
        assert ours_e == pytest.approx(scip_e, rel=1e-6) and r[6] == "yes"
        assert dual <= scip_e * (1 + 1e-9) and r[7] == "True"
        assert float(r[9]) > float(r[8]) > 0  # ours is faster on every instance
    ours = _table(md, "| F | K | camera | s | gap |")
    assert 300 in {int(r[0]) for r in ours}
    for _F, _K, _cam, s, gap, nodes, certified, agree, e_ratio, cap in ours:
        assert float(s) > 0 and int(nodes) > 0 and 0 <= float(agree) <= 1 and int(cap) == 4096
        assert (certified == "True") == (float(gap) < 1e-6)
        if certified == "True":
            # a certified optimum is at most the energy of the true branch sequence
            assert float(e_ratio) >= 1 - 1e-4
    data = _records(out, "branch")
    assert len(data["scip"]) == 2 and len(data["ours"]) == len(ours)
    assert [r["F"] for r in data["ours"]] == [int(r[0]) for r in ours]


@pytest.mark.skipif(not (THREE_DIR / "build" / "three.module.js").is_file(),
                    reason="three.js missing: the report stage needs it (make test installs it with npm ci)")
def test_pipeline_on_walk_tripod(quick_run):
    out, _ = quick_run
    md = _section((out / "BENCHMARKS.md").read_text(), "pipeline")
    head = next(ln for ln in md.splitlines() if ln.startswith("| sample |"))
    cols = [c.strip() for c in head.strip().strip("|").split("|")]
    (row,) = _table(md, "| sample |")
    v = dict(zip(cols, row))
    assert v["sample"].startswith("walk_tripod") and v["exit"] == "0"
    w, pa = float(v["W-MPJPE mm"]), float(v["PA-MPJPE mm"])
    # per-frame alignment can only lower the error; a still camera, a person 4-5 m away: decimetres
    assert 0 < pa < w < 800 and pa < 300
    assert float(v["peak RSS MB"]) > 50 and float(v["total wall s"]) > 0
    stages = [c for c in cols if c.endswith(" s") and c not in ("total wall s", "CPU s")]
    assert {"cameras s", "root s", "limbs s", "smooth s"} <= set(stages)


def test_plots_are_real_images(quick_run):
    import matplotlib.image as mpimg

    out, _ = quick_run
    md = (out / "BENCHMARKS.md").read_text()
    links = re.findall(r"!\[[^\]]*\]\(([^)]+\.png)\)", md)
    assert sorted(Path(p).name for p in links) == sorted(
        ["fig3a_reconstructibility.png", "fig3b_root_error.png", "fig3c_radius_scale.png", "fig3d_missing.png",
         "branch_time.png"])
    for link in links:
        path = out / link  # links are relative to BENCHMARKS.md
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        img = mpimg.imread(path)
        assert img.shape[0] > 200 and img.shape[1] > 300
        rgb = img[..., :3].reshape(-1, 3)
        # a plot: mostly white background, but with axes, curves and text in other colours
        assert 0.02 < np.mean(np.any(rgb < 0.9, axis=1)) < 0.8
        assert len(np.unique((rgb * 255).astype(np.uint8), axis=0)) > 20
