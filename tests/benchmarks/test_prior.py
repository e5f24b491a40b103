"""``python -m benchmarks prior``: the subject split and the quick table on the shipped clips."""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from benchmarks import prior as bench_prior
from benchmarks.prior import (
    DEV_SUBJECTS,
    fold_subjects,
    make_folds,
    select_windows,
    window_starts,
)

#: the subjects of the CMU corpus gathered for issue 19
CORPUS_SUBJECTS = ["01", "02", "03", "05", "06", "07", "08", "09", "10", "12", "13", "14", "16", "49", "55",
                   "60", "61", "93", "94", "131", "135"]


def test_folds_are_deterministic_and_subject_disjoint() -> None:
    folds = fold_subjects(CORPUS_SUBJECTS, 4)
    assert folds == fold_subjects(list(reversed(CORPUS_SUBJECTS)), 4)  # the order given does not matter
    assert len(folds) == 4
    tested = [s for f in folds for s in f]
    assert len(tested) == len(set(tested))  # each subject in one fold
    assert set(tested) == set(CORPUS_SUBJECTS) - set(DEV_SUBJECTS)
    assert any({"60", "61"} <= set(f) for f in folds)  # the salsa partners together
    assert max(map(len, folds)) - min(map(len, folds)) <= 2
    for fold in make_folds(CORPUS_SUBJECTS, "report"):
        assert not set(fold.test) & set(fold.train)
        assert set(fold.test) | set(fold.train) == set(CORPUS_SUBJECTS)
        assert set(DEV_SUBJECTS) <= set(fold.train)
    (dev,) = make_folds(CORPUS_SUBJECTS, "dev")
    assert dev.test == ("05", "07", "13", "55", "131") and not set(dev.test) & set(dev.train)


def test_fewer_subjects_than_folds() -> None:
    assert fold_subjects(["01", "02", "131"], 4) == [("01",), ("02",)]


@dataclass(frozen=True)
class FakeClip:
    subject: str
    trial: str
    family: str
    n_frames: int

    @property
    def name(self) -> str:
        return f"{self.subject}_{self.trial}"


def test_windows_capped_per_family_and_spread_over_subjects() -> None:
    assert window_starts(149) == [] and window_starts(150) == [0] and window_starts(300) == [75]
    assert window_starts(600) == [125, 325]
    clips = [FakeClip("60", f"{t:02d}", "dance", 600) for t in range(1, 15)] + \
            [FakeClip("61", f"{t:02d}", "dance", 600) for t in range(1, 15)] + [FakeClip("13", "10", "everyday", 200)]
    wins = select_windows(clips, 150, cap=4)
    dance = [w for w in wins if w.family == "dance"]
    assert len(dance) == 4 and [w.subject for w in dance] == ["60", "61", "60", "61"]
    assert len({w.clip for w in dance}) == 4  # first windows of different clips before any second one
    assert [w.clip for w in wins if w.family == "everyday"] == ["13_10"]
    assert select_windows(clips, 150, cap=4) == wins


def test_quick_run_prints_every_method_with_finite_numbers(tmp_path, monkeypatch) -> None:
    monkeypatch.delenv(bench_prior.ENV_CORPUS, raising=False)
    data = bench_prior.measure(quick=True, jobs=1, cache_dir=tmp_path, methods=("none", "anatomical", "oracle"))
    text = bench_prior.render(data, "python -m benchmarks prior --quick")
    assert "a smoke set only" in text and data["split"] == "dev"
    header = next(line for line in text.splitlines() if line.startswith("| family |"))
    assert header.split("|")[2:5] == [" none mm ", " anatomical mm ", " oracle mm "]
    row = next(line for line in text.splitlines() if line.startswith("| **all** |"))
    none, anatomical, oracle = (float(x) for x in row.split("|")[2:5])
    assert all(np.isfinite([none, anatomical, oracle]))
    assert oracle < anatomical < none  # measured 17.5, 40.6, 234.1 mm
    assert "| stationary_far |" in text and "| orbit90 |" in text
    assert re.search(r"\| dev \| 131 \| 2 \|", text)  # one window of subject 131, two cameras
    assert "- 131: 01 03" in text  # the clips used


def test_learned_column_left_out_with_a_note_when_the_prior_is_missing(tmp_path, monkeypatch) -> None:
    monkeypatch.setattr(bench_prior, "learned_status", lambda: "artraj.core.pose_prior is not there yet")
    data = bench_prior.measure(quick=True, jobs=1, cache_dir=tmp_path, methods=("anatomical", "learned", "oracle"))
    text = bench_prior.render(data, "python -m benchmarks prior --quick")
    assert "Note: learned prior left out: artraj.core.pose_prior is not there yet." in text
    header = next(line for line in text.splitlines() if line.startswith("| family |"))
    assert "learned" not in header and "anatomical mm" in header


def test_command_line_writes_records_and_benchmarks_md(tmp_path, monkeypatch) -> None:
    import json

    from benchmarks.runner import main

    monkeypatch.delenv(bench_prior.ENV_CORPUS, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))  # the shipped clips' cache goes to the user cache
    out = tmp_path / "out"
    assert main(["prior", "--quick", "--jobs", "1", "--split", "dev", "--out", str(out)]) == 0
    doc = json.loads((out / "benchmarks" / "records" / "prior.json").read_text())
    assert doc["command"] == "python -m benchmarks prior --split dev --quick" and doc["records"]["split"] == "dev"
    md = (out / "BENCHMARKS.md").read_text()
    assert "Command: `python -m benchmarks prior --split dev --quick`" in md and "| **all** |" in md
    assert "**Where it fails.**" in md
    assert list(tmp_path.glob("artraj/corpus/*/*.npz"))


def test_diagnosis_with_the_oracle_signs(tmp_path) -> None:
    """``python -m benchmarks.prior_diag``'s scene: the program's signs replaced by the oracle's
    (everything downstream kept) give a smaller error than the program's own, every wrong frame is
    counted once, and the right share matches the counts."""
    import pickle

    from artraj.core.pose_prior import PosePrior
    from artraj.core.synthetic import CameraKind
    from artraj.pipeline.mocap import load_mocap
    from benchmarks import prior_diag
    from tests.paths import MOCAP_CLIPS

    train = load_mocap(MOCAP_CLIPS / "cmu131_01_walk_bvh11.bvh").positions_world
    path = tmp_path / "prior.pkl"
    path.write_bytes(pickle.dumps(PosePrior.fit([train[::4]], n_grid=300, n_parent=100, n_up=50)))
    X = load_mocap(MOCAP_CLIPS / "cmu01_01_playground_jumps_mb.bvh").positions_world[350:410]
    point = bench_prior.ScenePoint("dev", "acrobatics", "01_01", 350, CameraKind.STATIONARY_NEAR, X, 30.0, 60, 0,
                                   (0, 1), prior_diag.MODES, str(path))
    rec = prior_diag.run_diag(point)
    mm = {m: np.mean([rec["modes"][m][j]["mm"] for j in rec["oracle"]]) for m in prior_diag.MODES}
    # measured: learned 61.2, oracle signs 13.0, oracle upper only 16.9 mm (the right elbow mirrored
    # in all its 51 decisive frames, by its own prior's preference)
    assert mm["oracle_signs"] < mm["oracle_upper"] < mm["learned"]
    assert mm["oracle_signs"] < 0.3 * mm["learned"]
    elbow = rec["modes"]["learned"]["r_elbow"]
    assert elbow["wrong"] == elbow["dec"] == elbow["fault_prior"] > 40
    for r in rec["modes"]["learned"].values():
        assert r["whole"] + r["partial"] + r["scattered"] + r["outside"] == r["wrong"] <= r["dec"]
        assert r["fault_prior"] + r["fault_link"] <= r["wrong"]
    assert "learned: all" in prior_diag.summarize([rec])
