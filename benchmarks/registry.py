"""The one list of the project's benchmarks: name, module, default set, what each measures.

``python -m benchmarks`` (``make bench``) runs the entries with ``default=True``, in this order,
and renders ``BENCHMARKS.md`` from their records; ``python -m benchmarks NAME`` runs one entry.

A benchmark module provides

- ``compute(settings: Settings, out: Output) -> dict``: the records, JSON-serialisable (plain
  dicts, lists, numbers, strings);
- ``render(records: dict, command: str, out: Output) -> str``: Markdown from those records alone
  (and the plots it draws into ``out``), never from earlier Markdown;
- optionally ``add_arguments(parser)``: its own options, which arrive in ``settings.options``.

``batch`` is the one exception (``text_only``): it times ``artraj batch`` against single runs as
child processes and prints as it goes; its module's ``main(argv)`` takes its own command line.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class Settings:
    """What one benchmark run is given: the common options and the benchmark's own."""

    quick: bool = False
    seed: int = 0
    jobs: int = 1
    options: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Benchmark:
    name: str
    module: str
    default: bool
    help: str
    text_only: bool = False


BENCHMARKS: tuple[Benchmark, ...] = (
    Benchmark("figure3", "benchmarks.figure3", True,
              "the paper's Figure 3 (a)-(d) on synthetic scenes from the CMU clips, with plots"),
    Benchmark("baselines", "benchmarks.baselines", True,
              "the paper's method, the default, smoothing and four baselines on the limb benchmark's scenes"),
    Benchmark("branch", "benchmarks.branch", True,
              "the exact branch program against SCIP and alone up to F = 1,000, with a plot"),
    Benchmark("pipeline", "benchmarks.samples", True,
              "`artraj run` on the embedded samples: stage times, memory, W-/PA-MPJPE"),
    Benchmark("real", "benchmarks.real", True,
              "real video: each Pose2Sim view alone against a four-view reference"),
    Benchmark("real-dev", "benchmarks.real_dev", False,
              "real video, the development clip (Pose2Sim's single-person demo, --data): where settings are chosen"),
    Benchmark("prior", "benchmarks.prior", True,
              "the limb stage on CMU subjects held out, by activity family: paper, rules, learned prior, oracle"),
    Benchmark("e2e", "benchmarks.e2e", True,
              "the whole pipeline on rendered CMU clips that are not walks, per-stage errors"),
    Benchmark("e2e-dev", "benchmarks.e2e_dev", False,
              "the whole pipeline on the development renders (subjects 05, 07, 13, 55): where settings are chosen"),
    Benchmark("limbs", "benchmarks.limbs", False,
              "limb accuracy per camera kind: prior none, default, per-frame oracle"),
    Benchmark("limbs-heldout", "benchmarks.limbs_heldout", False,
              "the limb table on windows of a clip the defaults were not tuned on"),
    Benchmark("root", "benchmarks.root", False, "torso accuracy and the metric scale"),
    Benchmark("smooth", "benchmarks.smooth", False,
              "smoothing: error and jitter against the limb stage, speed"),
    Benchmark("cameras", "benchmarks.cameras", False,
              "the camera stage on rendered videos against the true cameras"),
    Benchmark("render", "benchmarks.render", False, "renderer speed and texture"),
    Benchmark("keypoints", "benchmarks.keypoints", False,
              "keypoint import: following one person in a crowd"),
    Benchmark("detect", "benchmarks.detect", False,
              "the detect stage on real 1088x1920 video: frames/s, memory, person found"),
    Benchmark("batch", "benchmarks.batch", False,
              "`artraj batch` on local Ray against single runs (its own options: --inputs, --sample)",
              text_only=True),
)

BY_NAME: dict[str, Benchmark] = {b.name: b for b in BENCHMARKS}
DEFAULT: tuple[str, ...] = tuple(b.name for b in BENCHMARKS if b.default)


def get(name: str) -> Benchmark:
    try:
        return BY_NAME[name]
    except KeyError:
        raise KeyError(f"unknown benchmark {name!r}; expected one of {', '.join(BY_NAME)}") from None
