"""``artraj prior``: building the prior from a corpus folder, the shipped prior, and bad prior files."""

from __future__ import annotations

import io
import json
import shutil

import numpy as np
import pytest

from artraj.pipeline.cli import main
from artraj.pipeline.errors import InputError
from artraj.pipeline.prior import DEFAULT_PRIOR, load_prior, save_prior
from tests.paths import MOCAP_CLIPS

CLIPS = MOCAP_CLIPS


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """A prior built by the CLI from a corpus folder of two shipped clips (subjects 131 and 02)."""
    tmp = tmp_path_factory.mktemp("prior")
    corpus = tmp / "corpus"
    corpus.mkdir()
    for name in ("cmu131_01_walk_bvh11.bvh", "cmu02_01_walk_ccrig60.bvh"):
        shutil.copyfile(CLIPS / name, corpus / name)
    out = tmp / "prior.npz"
    assert main(["prior", "build", str(corpus), "--out", str(out), "--cache", str(tmp / "cache")]) == 0
    return out, corpus


def test_build_records_what_it_was_trained_on(built, capsys):
    out, corpus = built
    prior = load_prior(out)
    assert prior.source["clips"] == ["02_01", "131_01"]
    assert prior.source["subjects"] == ["02", "131"]
    assert prior.source["n_clips"] == 2 and prior.source["frames"] > 300  # 994 frames at 120 fps and 171 at 60, resampled to 30
    assert main(["prior", "show", str(out)]) == 0
    assert "2 clips from 2 subjects" in capsys.readouterr().out
    # leaving a subject out
    out2 = out.with_name("without131.npz")
    assert main(["prior", "build", str(corpus), "--out", str(out2), "--exclude-subjects", "131",
                 "--cache", str(out.parent / "cache")]) == 0
    assert load_prior(out2).source["subjects"] == ["02"]
    assert main(["prior", "build", str(corpus), "--out", str(out2), "--exclude-subjects", "131,02",
                 "--cache", str(out.parent / "cache")]) == 2
    assert "no clips to train on" in capsys.readouterr().err


def test_saved_prior_evaluates_as_built(built, tmp_path):
    prior = load_prior(built[0])
    again = tmp_path / "again.npz"
    save_prior(prior, again)
    v = np.random.default_rng(0).normal(size=(50, 3))
    np.testing.assert_allclose(load_prior(again).nll("r_ankle", v, v[::-1]), prior.nll("r_ankle", v, v[::-1]))


def test_the_shipped_prior(capsys):
    assert DEFAULT_PRIOR.stat().st_size <= 5e6  # the 5 MB
    prior = load_prior()
    src = prior.source
    assert src["n_clips"] >= 200 and len(src["subjects"]) >= 20 and len(src["clips"]) == src["n_clips"]
    assert set(src["families"]) >= {"locomotion", "dance", "sports_martial", "acrobatics", "everyday"}
    assert main(["prior", "show"]) == 0
    assert f"{src['n_clips']} clips" in capsys.readouterr().out


def _npz(header: dict, arrays: dict) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, header=np.frombuffer(json.dumps(header).encode(), dtype=np.uint8), **arrays)
    return buf.getvalue()


def test_bad_prior_files_are_refused_by_name(built, tmp_path):
    with pytest.raises(InputError, match="nosuch.npz: prior file not found"):
        load_prior(tmp_path / "nosuch.npz")
    corrupt = tmp_path / "corrupt.npz"
    corrupt.write_bytes(b"PK\x03\x04 not really a zip")
    with pytest.raises(InputError, match="corrupt.npz: not a pose prior file"):
        load_prior(corrupt)
    half = tmp_path / "half.npz"
    half.write_bytes(built[0].read_bytes()[:5000])
    with pytest.raises(InputError, match="half.npz: not a pose prior file"):
        load_prior(half)
    header, arrays = load_prior(built[0]).to_arrays()
    future = tmp_path / "future.npz"
    future.write_bytes(_npz({**header, "format": "artraj.pose_prior/9"}, arrays))
    with pytest.raises(InputError, match="future.npz: format 'artraj.pose_prior/9', expected"):
        load_prior(future)
    holes = tmp_path / "holes.npz"
    holes.write_bytes(_npz(header, {**arrays, "upper_thigh": np.full_like(arrays["upper_thigh"], np.nan)}))
    with pytest.raises(InputError, match="holes.npz: a table holds non-finite values"):
        load_prior(holes)


def test_limb_stage_names_a_bad_prior_file(tmp_path, capsys):
    from tests.pipeline.synth_sample import copy_sample

    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"nonsense")
    run = copy_sample(tmp_path / "run", n_frames=30)
    assert main(["limbs", str(run), "--prior-file", str(bad)]) == 2
    assert "bad.npz: not a pose prior file" in capsys.readouterr().err
