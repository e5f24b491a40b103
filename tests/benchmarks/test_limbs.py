"""``python -m benchmarks limbs`` and ``limbs-heldout`` (quick subsets): the table they print, with real numbers."""

from __future__ import annotations

import re

from benchmarks.runner import main


def test_heldout_limb_bench_prints_priors_far_better_than_the_paper(capsys, tmp_path):
    # one 60-frame window of the playground-jumps clip (not a clip the defaults were measured on),
    # two cameras: measured 99.6 mm for the paper's method, 30.9 mm default, 25.9 mm oracle
    assert main(["limbs-heldout", "--quick", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert (tmp_path / "benchmarks" / "records" / "limbs-heldout.json").is_file()
    assert not (tmp_path / "BENCHMARKS.md").exists()  # not in the default set
    assert "python -m benchmarks limbs-heldout --quick" in out and "cmu01_01_playground_jumps_mb.bvh" in out
    rows = [line for line in out.splitlines() if line.startswith("| cmu01")]
    assert len(rows) == 2 and all("| 9/9 |" in r for r in rows)  # every limb's program certified
    m = re.search(r"prior none ([\d.]+) mm, default ([\d.]+) mm, oracle ([\d.]+) mm", out)
    none, default, oracle = map(float, m.groups())
    assert oracle < default < 40.0
    assert default < 0.5 * none
