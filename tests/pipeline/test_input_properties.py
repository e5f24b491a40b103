"""Property-based: a perturbed run folder is refused by every stage's input checks (issue 22).

Valid run folders (the synthetic sample, 8 frames; for the smoothing and
export stages with the limb and smoothing stages' own outputs) get one
perturbation that makes them invalid by construction:

- an extreme finite number (|x| from 1e7 to 1e300) in place of any number:
  beyond every plausible range of :mod:`artraj.pipeline.ranges`, or breaking a
  rotation, a score, a frame index;
- null in place of a number that is part of a vector or a header field
  (nulls that mean "missing", whole keypoints, poses and lengths, are valid);
- a value of the wrong type (a string, a boolean, an object or a list) in place
  of any number or string;
- one entry more or fewer in a list of fixed length (a frame's keypoints, a
  point, a 4x4 row, K, dist, joints, ...).

Each perturbed folder goes through the stage's real command (``artraj STAGE
RUN``). The property: exit 2 (the project's :class:`InputError`, nothing
else, no traceback), one error line naming the perturbed file, and no file
of the folder changed.
"""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from artraj.pipeline.cli import main

from .synth_sample import copy_sample

pytestmark = pytest.mark.slow  # every stage on many perturbed inputs

N_FRAMES = 8

#: stage -> the files of its run folder that it reads (and the options it is run with)
STAGE_INPUTS: dict[str, tuple[str, ...]] = {
    "cameras": ("keypoints2d.json", "intrinsics.json"),
    "root": ("keypoints2d.json", "cameras.json", "skeleton.json"),
    "limbs": ("keypoints2d.json", "cameras.json", "root.json", "skeleton.json"),
    "smooth": ("motion_limbs.json", "keypoints2d.json", "cameras.json", "skeleton.json"),
    "export": ("motion.json", "skeleton.json", "cameras.json"),
}
#: free-form objects: any value there is valid
FREE_FORM = ("diagnostics", "detector")
#: numbers whose null is valid (an unknown bone length, an unknown sigma)
NULLABLE = ("length_m", "sigma_m")
#: lists whose length is free (frames; a skeleton's joints may be any subset, checked per stage)
FREE_LENGTH = ("frames",)


@pytest.fixture(scope="module")
def folders(tmp_path_factory) -> dict[str, Path]:
    """A valid run folder per stage: the sample, and for smooth/export the limb and smoothing stages' outputs."""
    base = tmp_path_factory.mktemp("properties")
    sample = copy_sample(base / "sample", N_FRAMES)
    smoothed = base / "smoothed"
    shutil.copytree(sample, smoothed)
    assert main(["limbs", str(smoothed), "--prior", "none"]) == 0
    assert main(["smooth", str(smoothed), "--no-marginals"]) == 0
    out = {}
    for stage in STAGE_INPUTS:
        out[stage] = base / stage
        shutil.copytree(smoothed if stage in ("smooth", "export") else sample, out[stage])
    return out


def snapshot(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def sites(node: Any, path: tuple = ()) -> list[tuple[tuple, Any]]:
    """Every (path, value) inside a document, free-form objects left out."""
    out = [(path, node)]
    if isinstance(node, dict):
        for key, value in node.items():
            if key not in FREE_FORM:
                out += sites(value, (*path, key))
    elif isinstance(node, list):
        for i, value in enumerate(node):
            out += sites(value, (*path, i))
    return out


def is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def perturbations(path: tuple, value: Any, skeleton: bool) -> list[str]:
    """The perturbations that make ``value`` at ``path`` invalid."""
    if is_number(value):
        kinds = ["extreme", "wrong type"]
        if not any(key in NULLABLE for key in path if isinstance(key, str)):
            kinds.append("null")
        return kinds
    if isinstance(value, str):
        return ["wrong type"]
    if isinstance(value, list) and path and path[-1] not in FREE_LENGTH and not (skeleton and path == ("joints",)):
        return ["longer", "shorter"] if value else ["longer"]
    return []


def set_at(doc: Any, path: tuple, value: Any) -> None:
    for key in path[:-1]:
        doc = doc[key]
    doc[path[-1]] = value


def get_at(doc: Any, path: tuple) -> Any:
    for key in path:
        doc = doc[key]
    return doc


@st.composite
def perturbed(draw, folders: dict[str, Path]):
    """(stage, file, description, perturbed document text)."""
    stage = draw(st.sampled_from(sorted(STAGE_INPUTS)))
    name = draw(st.sampled_from(STAGE_INPUTS[stage]))
    doc = json.loads((folders[stage] / name).read_text())
    skeleton = name == "skeleton.json"
    candidates = [(p, v, k) for p, v in sites(doc) for k in perturbations(p, v, skeleton)]
    path, value, kind = draw(st.sampled_from(candidates))
    if kind == "extreme":
        new = draw(st.sampled_from([-1.0, 1.0])) * 10.0 ** draw(st.floats(7, 300))
        set_at(doc, path, new)
    elif kind == "null":
        set_at(doc, path, None)
    elif kind == "wrong type":
        if isinstance(value, str):  # and a string that is not a known one (format, units, joint names)
            wrong = [7, True, None, {}, [value], value + "x"]
        else:
            wrong = ["1.5", True, {}, [1.0]]
        set_at(doc, path, draw(st.sampled_from(wrong)))
    elif kind == "longer":
        items = get_at(doc, path)
        items.append(items[-1] if items else 0.0)
    else:
        get_at(doc, path).pop(draw(st.integers(0, len(value) - 1)))
    return stage, name, f"{name}: {kind} at {list(path)}", json.dumps(doc)


@settings(max_examples=500, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                   HealthCheck.too_slow])
@given(data=st.data())
def test_every_stage_refuses_a_perturbed_input_with_exit_2_and_changes_nothing(folders, capsys, data):
    stage, name, what, text = data.draw(perturbed(folders))
    run = folders[stage]
    original = (run / name).read_bytes()
    (run / name).write_text(text)
    try:
        before = snapshot(run)
        capsys.readouterr()
        code = main([stage, str(run)])
        err = capsys.readouterr().err
        assert code == 2, f"{what}: exit {code}\n{err}"
        lines = [line for line in err.splitlines() if line.startswith(f"artraj {stage}: error: ")]
        assert len(lines) == 1 and "Traceback" not in err, f"{what}\n{err}"
        assert name in lines[0], f"{what}: the error does not name {name}: {lines[0]}"
        assert snapshot(run) == before, what
    finally:
        (run / name).write_bytes(original)
