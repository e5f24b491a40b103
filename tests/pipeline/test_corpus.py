"""artraj.pipeline.corpus on the shipped clips of data_samples/mocap: scanned, indexed, cached, failing."""

from __future__ import annotations

import logging
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from artraj.core.synthetic import resample
from artraj.pipeline.corpus import REPO, clip_specs, default_cache_dir, family_of, load_corpus
from artraj.pipeline.errors import InputError
from artraj.pipeline.mocap import load_mocap
from tests.paths import MOCAP_CLIPS

DATA = MOCAP_CLIPS

INDEX_HEAD = "subject\ttrial\tfile\tformat\tfps\tdescription\tfamily\tprimary\n"


def test_scan_without_index(tmp_path: Path) -> None:
    c = load_corpus(DATA, cache_dir=tmp_path / "cache")
    assert not c.indexed and c.fps == 30.0 and not c.failures
    assert c.names() == ["01_01", "02_01", "131_01", "131_03"]  # one file per clip, by subject number
    assert c.subjects() == ["01", "02", "131"]
    by = {x.name: x for x in c.clips}
    assert by["01_01"].file == "cmu01_01_playground_jumps_mb.bvh"  # the BVH before the AMC
    assert by["01_01"].family == "acrobatics" and by["131_03"].family == "locomotion"
    assert by["131_01"].description == "walk bvh11"
    # 01_01: 2752 BVH frames at 120 fps, the T-pose frame 0 dropped: 2751 frames, 22.9 s -> 688 at 30 fps
    assert by["01_01"].n_frames == 688
    want = resample(load_mocap(DATA / "cmu01_01_playground_jumps_mb.bvh", drop_tpose=True), 30.0).positions_world
    np.testing.assert_array_equal(by["01_01"].positions_world, want)
    assert by["02_01"].n_frames == 86  # 171 frames at 60 fps
    for x in c.clips:
        assert x.positions_world.shape[1:] == (15, 3) and np.isfinite(x.positions_world).all()


def test_second_load_comes_from_the_cache(tmp_path: Path) -> None:
    first = load_corpus(DATA, cache_dir=tmp_path)
    assert first.from_cache == 0 and len(list(tmp_path.glob("*.npz"))) == 4
    again = load_corpus(DATA, cache_dir=tmp_path)
    assert again.from_cache == 4
    for a, b in zip(first.clips, again.clips):
        np.testing.assert_array_equal(a.positions_world, b.positions_world)
    assert load_corpus(DATA, cache_dir=tmp_path, fps=15.0).from_cache == 0  # another rate, other files


def _indexed_corpus(tmp_path: Path) -> Path:
    root = tmp_path / "corpus"
    (root / "131").mkdir(parents=True)
    (root / "02").mkdir()
    shutil.copy(DATA / "cmu131_03_hop_bvh11.bvh", root / "131" / "131_03.bvh")
    shutil.copy(DATA / "cmu02_01_walk_ccrig60.bvh", root / "02" / "02_01.bvh")
    (root / "02" / "02_02.bvh").write_text("HIERARCHY\nROOT A\n{\n")  # broken
    (root / "index.tsv").write_text(
        INDEX_HEAD
        + "131\t03\t131/131_03.bvh\tbvh\t120.0\tStart Hop Stop\tlocomotion\t1\n"
        + "131\t03\t131/131_03.amc\tamc\t120.0\tStart Hop Stop\tlocomotion\t0\n"  # not primary: ignored
        + "02\t01\t02/02_01.bvh\tbvh\t30.0\twalk\tlocomotion\t1\n"  # the capture rate overrides the header's 60
        + "02\t02\t02/02_02.bvh\tbvh\t120.0\twalk\tlocomotion\t1\n"
        + "02\t\t02/02.asf\tasf\t\t\t\t\n")
    return root


def test_index_rate_override_and_a_failing_file(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    root = _indexed_corpus(tmp_path)
    with caplog.at_level(logging.WARNING, logger="artraj.pipeline.corpus"):
        c = load_corpus(root, cache_dir=tmp_path / "cache")
    assert c.indexed and c.names() == ["131_03", "02_01"]
    assert [f for f, _ in c.failures] == ["02/02_02.bvh"] and "file ended inside HIERARCHY" in c.failures[0][1]
    assert "02/02_02.bvh skipped" in caplog.text
    walk = c.clips[1]
    assert walk.n_frames == 171  # read at 30 fps (the index), kept at 30: every frame
    np.testing.assert_allclose(walk.positions_world, load_mocap(root / "02" / "02_01.bvh").positions_world)
    assert c.clips[0].n_frames == 276  # 1102 frames at 120 fps -> 30


def test_changed_file_is_converted_again(tmp_path: Path) -> None:
    root = _indexed_corpus(tmp_path)
    cache = tmp_path / "cache"
    load_corpus(root, cache_dir=cache)
    f = root / "131" / "131_03.bvh"
    os.utime(f, ns=(f.stat().st_atime_ns, f.stat().st_mtime_ns + 10**9))
    assert load_corpus(root, cache_dir=cache).from_cache == 1  # 02_01 from the cache, 131_03 converted


def test_bad_index_and_cache_inside_the_repository(tmp_path: Path) -> None:
    (tmp_path / "index.tsv").write_text("subject\ttrial\tfile\n01\t01\t01/01_01.bvh\n")
    with pytest.raises(InputError, match=r"index.tsv: no column format, fps"):
        load_corpus(tmp_path)
    with pytest.raises(InputError, match="inside the repository"):
        load_corpus(DATA, cache_dir=REPO / ".artraj-cache")
    with pytest.raises(InputError, match="not a directory"):
        clip_specs(tmp_path / "missing")


def test_default_cache_dir_is_never_in_the_repository(tmp_path: Path) -> None:
    assert default_cache_dir(tmp_path) == tmp_path / ".artraj-cache"
    shipped = default_cache_dir(DATA)
    assert REPO not in shipped.resolve().parents


def test_family_rules() -> None:
    assert family_of("salsa dance") == "dance"
    assert family_of("playground - forward jumps") == "acrobatics"
    assert family_of("karate kick") == "sports_martial"
    assert family_of("sit on stool, stand up") == "everyday"
    assert family_of("walk") == "locomotion"
    assert family_of("unknown") == "other"


def _git(repo: Path, *args: str) -> str:
    import subprocess
    r = subprocess.run(["git", "-C", str(repo), *args], capture_output=True, text=True, check=True,
                       env={**os.environ, "GIT_AUTHOR_NAME": "t", "GIT_AUTHOR_EMAIL": "t@t", "GIT_COMMITTER_NAME": "t",
                            "GIT_COMMITTER_EMAIL": "t@t"})
    return r.stdout.strip()


def test_the_corpus_assembled_from_source_repositories_reads_as_the_originals(tmp_path: Path) -> None:
    """scripts/assemble_cmu_corpus.py on a source repository laid out as the table's (BVH, and AMC with its ASF)."""
    import subprocess
    import sys
    src = tmp_path / "src"
    (src / "Rotations" / "asf").mkdir(parents=True)
    (src / "Rotations" / "Training").mkdir()
    (src / "data" / "131").mkdir(parents=True)
    shutil.copy(DATA / "cmu01.asf", src / "Rotations" / "asf" / "01.asf")
    shutil.copy(DATA / "cmu01_01_playground_jumps.amc", src / "Rotations" / "Training" / "01_01 - jumps.amc")
    shutil.copy(DATA / "cmu131_01_walk_bvh11.bvh", src / "data" / "131" / "131_01.bvh")
    _git(src, "init", "-q")
    _git(src, "add", ".")
    _git(src, "commit", "-qm", "clips")
    commit = _git(src, "rev-parse", "HEAD")
    (src / "data" / "131" / "131_01.bvh").write_text("changed after the recorded commit")  # the commit's bytes count
    cols = "clip subject trial family format cmu_fps description source_repository source_commit source_path".split()
    rows = [("01_01", "01", "01", "acrobatics", "cmu_asf", "120.0", "playground - jumps", "o/r", commit,
             "Rotations/Training/01_01 - jumps.amc"),
            ("131_01", "131", "01", "locomotion", "cmu_bvh11", "120.0", "walk", "o/r", commit, "data/131/131_01.bvh")]
    table = tmp_path / "clips.tsv"
    table.write_text("# comment\n" + "\n".join("\t".join(r) for r in [cols, *rows]) + "\n")
    script = REPO / "scripts" / "assemble_cmu_corpus.py"
    out = tmp_path / "corpus"

    r = subprocess.run([sys.executable, str(script), str(out), "--table", str(table)], capture_output=True, text=True)
    assert r.returncode == 2 and "needs --source for o/r" in r.stderr and not out.exists()

    r = subprocess.run([sys.executable, str(script), str(out), "--table", str(table), "--source", f"o/r={src}"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "2 clips of 2 subjects" in r.stdout
    assert (out / "01" / "01.asf").is_file() and (out / "01" / "01_01.amc").is_file()
    c = load_corpus(out, cache_dir=tmp_path / "cache")
    assert c.indexed and c.names() == ["01_01", "131_01"] and not c.failures
    by = {x.name: x for x in c.clips}
    assert by["01_01"].family == "acrobatics" and by["131_01"].description == "walk"
    want = resample(load_mocap(DATA / "cmu131_01_walk_bvh11.bvh", drop_tpose=True), 30.0).positions_world
    np.testing.assert_array_equal(by["131_01"].positions_world, want)
    want = resample(load_mocap(DATA / "cmu01_01_playground_jumps.amc", drop_tpose=True), 30.0).positions_world
    np.testing.assert_allclose(by["01_01"].positions_world, want, atol=1e-9)

    r = subprocess.run([sys.executable, str(script), str(out), "--table", str(table), "--source", f"o/r={src}"],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "not empty" in r.stderr
