"""``artraj run`` on the embedded samples: per-stage time, CPU, peak memory, W-/PA-MPJPE.

For each sample under ``data_samples/``, ``python -m artraj run SAMPLE --out TMP --force
--height-m 1.53`` as a child process (the default configuration and the subject's height, as
in ``make demo``), then the run's errors against the rendered truth
(:func:`artraj.pipeline.demo.compare_with_truth`). ``--samples NAME`` re-runs some samples and keeps the
others' last records.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from datetime import UTC, datetime
from pathlib import Path

from .output import REPO, Output
from .registry import Settings

TITLE = "## 4. The pipeline on the embedded samples"
SAMPLES = ("walk_orbit90", "walk_tripod")
#: --quick runs the pipeline on the still-camera sample alone: about 10 s (the orbit's SfM takes 90 s)
QUICK_SAMPLES = ("walk_tripod",)


def add_arguments(p) -> None:
    p.add_argument("--samples", default=None,
                   help=f"comma-separated samples under data_samples/ (default {','.join(SAMPLES)}; "
                        f"with --quick {','.join(QUICK_SAMPLES)})")


def default_samples(quick: bool) -> tuple[str, ...]:
    return QUICK_SAMPLES if quick else SAMPLES


def _samples(settings: Settings) -> tuple[str, ...]:
    given = settings.options.get("samples")
    if given is None:
        return default_samples(settings.quick)
    return tuple(s.strip() for s in given.split(",") if s.strip())


def command_options(settings: Settings) -> list[str]:
    samples = _samples(settings)
    return [] if samples == default_samples(settings.quick) else [f"--samples {','.join(samples)}"]


def run_sample(sample: Path, out: Path) -> dict:
    """``artraj run SAMPLE --out OUT`` as a child process: wall time, peak RSS, exit code, log tail."""
    from artraj.pipeline.demo import SAMPLE_HEIGHT_M

    # both samples show CMU subject 131, whose height a user would give (see artraj/pipeline/demo.py)
    cmd = [sys.executable, "-m", "artraj", "run", str(sample), "--out", str(out), "--force",
           "--height-m", str(SAMPLE_HEIGHT_M)]
    t0 = time.perf_counter()
    with open(out.parent / f"{out.name}.log", "w") as log:
        proc = subprocess.Popen(cmd, cwd=REPO, stdout=log, stderr=subprocess.STDOUT)
        # wait4 gives the child's rusage, whose ru_maxrss covers the stage processes it waited for
        _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    wall = time.perf_counter() - t0
    tail = (out.parent / f"{out.name}.log").read_text(errors="replace").splitlines()[-5:]
    return {"code": proc.returncode, "wall_s": wall, "peak_rss_mb": usage.ru_maxrss / 1024,
            "cpu_s": usage.ru_utime + usage.ru_stime, "log_tail": tail}


def compute(settings: Settings, out: Output) -> dict:
    """Each sample one after the other (each run's stage times and memory are its own)."""
    from artraj.pipeline.demo import compare_with_truth
    from artraj.pipeline.timings import read_timings

    samples = _samples(settings)
    missing = [s for s in samples if not (REPO / "data_samples" / s).is_dir()]
    if missing:
        raise SystemExit(f"--samples: no folder {REPO / 'data_samples' / missing[0]}")
    results: dict[str, dict] = {}
    with tempfile.TemporaryDirectory(prefix="artraj-bench-") as tmp:
        for name in samples:
            sample = REPO / "data_samples" / name
            run_dir = Path(tmp) / name
            r = run_sample(sample, run_dir)
            r["timings"] = read_timings(run_dir) if run_dir.exists() else {}
            if r["code"] == 0 and (sample / "truth" / "motion.json").exists():
                r.update({k: float(v) for k, v in compare_with_truth(run_dir, sample / "truth").items()})
            r["finished_utc"] = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
            results[name] = r
    # samples not run this time keep their last results, in the default order (a quick run stands alone)
    stored = out.read_records("pipeline")
    if stored is not None and not settings.quick and not stored["quick"]:
        old = stored["records"]["results"]
        results = {n: results.get(n, old.get(n)) for n in dict.fromkeys(list(SAMPLES) + list(old) + list(results))
                   if n in results or n in old}
    return {"quick": settings.quick, "seed": settings.seed, "samples": list(samples), "results": results}


def render(data: dict, command: str, out: Output) -> str:
    quick, results = data["quick"], data["results"]
    lines = [TITLE, ""]
    stage_names: list[str] = []
    for r in results.values():
        for s in r["timings"]:
            if s not in stage_names:
                stage_names.append(s)
    head = "| sample | exit | " + " | ".join(f"{s} s" for s in stage_names) + \
        " | total wall s | CPU s | peak RSS MB | W-MPJPE mm | PA-MPJPE mm | camera scale |"
    rows = [head, "|" + "---|" * (head.count("|") - 1)]
    for name, r in results.items():
        st = " | ".join(f"{r['timings'][s]['seconds']:.1f}" if s in r["timings"] else "-" for s in stage_names)
        err = (f"{r['w_mpjpe_mm']:.0f} | {r['pa_mpjpe_mm']:.0f} | {r['camera_scale']:.3f}"
               if "w_mpjpe_mm" in r else "- | - | -")
        label = f"{name} ({r['finished_utc']})" if r.get("finished_utc") else name
        rows.append(f"| {label} | {r['code']} | {st} | {r['wall_s']:.0f} | {r['cpu_s']:.0f} | "
                    f"{r['peak_rss_mb']:.0f} | {err} |")
    quick_note = (f" `--quick` runs {', '.join(default_samples(True))} alone (the orbit's SfM takes about 90 s; "
                  f"`python -m benchmarks pipeline` runs {', '.join(SAMPLES)})." if quick else "")
    lines += [
        f"Command: `{command}` (or `--samples NAME` to re-run one sample and keep "
        f"the others' last results; the sample column gives when each finished).{quick_note} For each sample, "
        "`python -m artraj run data_samples/SAMPLE --out TMP --force --height-m 1.53` as a child process "
        "(default configuration and the subject's height, as in `make demo`; the samples' keypoints and intrinsics, the stages' own seeds). "
        "Stage times from `TMP/timings.json` (wall clock); CPU s (user + system) and peak RSS (the "
        "largest resident set) are those of the run and of the stage processes it waited for (`os.wait4` "
        "rusage; a browser that a stage leaves to its own process group may not be counted). W-MPJPE: one similarity "
        "(Umeyama) aligns the whole sequence to the truth; PA-MPJPE: one similarity per frame; all 15 "
        "joints, mm (`artraj.pipeline.demo.compare_with_truth`, `artraj.core.metrics`). Camera scale: the similarity scale from the "
        "recovered to the true camera path (1 = metric right; NaN for a still camera).",
        "",
        *rows,
        "",
    ]
    for name, r in results.items():
        if r["code"] != 0:
            lines += [f"{name} failed (exit {r['code']}); last lines of its log:", "", "```",
                      *r["log_tail"], "```", ""]
    lines += [_discussion(results), ""]
    return "\n".join(lines)


def _discussion(results: dict) -> str:
    ok = {n: r for n, r in results.items() if "w_mpjpe_mm" in r}
    parts = ["**What it shows.** The end-to-end error of the real pipeline (SfM cameras from the video, "
             "the torso, the limbs, smoothing) on rendered video, against the rendered truth."]
    if ok:
        parts.append(" ".join(f"{n}: W-MPJPE {r['w_mpjpe_mm']:.0f} mm, PA-MPJPE {r['pa_mpjpe_mm']:.0f} mm."
                              for n, r in ok.items()))
        slow = {n: max(r["timings"].items(), key=lambda kv: kv[1]["seconds"])[0] for n, r in ok.items()
                if r["timings"]}
        if slow:
            parts.append("Slowest stage: " + ", ".join(f"{s} ({n})" for n, s in slow.items()) + ".")
    if ok and all(r["w_mpjpe_mm"] > 1.5 * r["pa_mpjpe_mm"] for r in ok.values()):
        parts.append("W-MPJPE is much larger than PA-MPJPE: much of the error is in where the body is and how "
                     "big (the camera path, the torso's metric scale and depth), not in the pose.")
    parts.append(
        "**Where it fails.** The "
        "still tripod gives the limbs no camera motion to separate them from the parent (low "
        "reconstructibility), so branch errors (a knee or elbow mirrored towards or away from the camera) "
        "show in PA-MPJPE; the hand-held orbit depends on the SfM path, whose errors move the whole body. "
        "Times are wall clock on a 2-core machine shared with other jobs: read them as upper bounds."
    )
    return " ".join(parts)
