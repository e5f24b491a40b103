"""The registry and the runner: every entry runs the same way, BENCHMARKS.md comes from the records."""

from __future__ import annotations

import importlib
import shutil

import pytest

from benchmarks.registry import BENCHMARKS, DEFAULT
from benchmarks.runner import main
from tests.paths import REPO

ROOT = REPO


def test_every_entry_names_a_module_that_computes_and_renders():
    assert len({b.name for b in BENCHMARKS}) == len(BENCHMARKS)
    assert DEFAULT == ("figure3", "baselines", "branch", "pipeline", "real", "prior", "e2e")
    for b in BENCHMARKS:
        module = importlib.import_module(b.module)
        if b.text_only:
            assert callable(module.main), b.name
        else:
            assert callable(module.compute) and callable(module.render), b.name
        assert b.help


def test_list_and_an_unknown_name(capsys):
    assert main(["--list"]) == 0
    out = capsys.readouterr().out
    lines = out.splitlines()
    assert [ln.split()[0] for ln in lines] == [b.name for b in BENCHMARKS]
    assert [ln.split()[0] for ln in lines if ln.split()[1] == "default"] == list(DEFAULT)
    with pytest.raises(SystemExit) as e:
        main(["no-such-benchmark"])
    assert e.value.code == 2
    assert "unknown benchmark 'no-such-benchmark'" in capsys.readouterr().err


def test_benchmarks_md_is_rendered_from_the_stored_records(tmp_path):
    """--render-only on the repository's records gives the repository's BENCHMARKS.md (the header's load
    average aside): every table of it comes from benchmarks/records/, none from earlier Markdown."""
    shutil.copytree(ROOT / "benchmarks" / "records", tmp_path / "benchmarks" / "records")
    assert main(["--render-only", "--out", str(tmp_path)]) == 0
    ours = (tmp_path / "BENCHMARKS.md").read_text().splitlines()
    repo = (ROOT / "BENCHMARKS.md").read_text().splitlines()
    assert len(ours) == len(repo)
    differ = [i for i, (a, b) in enumerate(zip(ours, repo)) if a != b]
    assert differ in ([], [2]), [ours[i] for i in differ]  # line 3: the load average when assembled
    for png in ("fig3a_reconstructibility.png", "fig3d_missing.png"):
        assert (tmp_path / "docs" / "bench" / png).stat().st_size > 1000
