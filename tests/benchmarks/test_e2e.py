"""The end-to-end benchmark's two sets of clips: development subjects for choosing, the others for reporting."""

import pytest

from benchmarks import e2e
from benchmarks.prior import DEV_SUBJECTS


def _subjects(cases) -> set[str]:
    return {rel.split("/")[0] for rel, _, _ in cases}


def test_development_renders_are_of_development_subjects_and_the_report_of_none():
    assert _subjects(e2e.DEV_CASES) <= set(DEV_SUBJECTS)
    assert not _subjects(e2e.CORPUS_CASES) & set(DEV_SUBJECTS)
    assert len(e2e.DEV_CASES) * len(e2e.KINDS) == 36


def test_development_renders_without_the_corpus_say_what_is_missing(monkeypatch):
    monkeypatch.delenv("ARTRAJ_CORPUS", raising=False)
    with pytest.raises(SystemExit, match="ARTRAJ_CORPUS"):
        e2e.cases(quick=False, split="dev")
    # the report falls back to the shipped clip
    assert [label for _, _, label in e2e.cases(quick=True)] == ["jumps, turn around (shipped clip)"]
