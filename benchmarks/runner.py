"""``make bench``: every benchmark of the project, written to ``BENCHMARKS.md``.

Sections, in the order they appear:

1. ``figure3``: the paper's Figure 3 (a)-(d) on synthetic scenes from the CMU
   clips (:mod:`pipeline.bench_paper`), PNGs in ``docs/bench/``.
2. ``baselines``: one table of the paper's method, the default, the smoothed
   output and four alternatives on the limb benchmark's scenes
   (:mod:`pipeline.bench_paper`).
3. ``branch``: the binary program, ours against SCIP and ours alone
   (:mod:`pipeline.bench_branch`), with a plot of the time against F.
4. ``pipeline``: ``artraj run`` on the embedded samples, per-stage time, peak
   memory, W-MPJPE and PA-MPJPE against the rendered truth.
5. ``real``: the development check on real video (issue 18): Pose2Sim's four calibrated views,
   a multi-view reference, each view alone through ``artraj run``, PA-/WA-MPJPE beside the
   reference's mean pose held still (:mod:`pipeline.bench_real`); skipped without
   ``../shared/data/real``.
6. ``prior``: the limb stage's branch choice on CMU subjects the prior never saw
   (:mod:`pipeline.bench_prior`, ``--split report``; the corpus from ``$ARTRAJ_CORPUS``, else
   the shipped clips as a smoke set, which the section then says).
7. ``e2e``: the whole pipeline on rendered CMU clips that are not walks (jumps, spins, a kick,
   a one-legged balance, bending over) with every camera kind, per-stage errors
   (:mod:`pipeline.bench_e2e`; the corpus's clips from ``$ARTRAJ_CORPUS``, else the shipped
   jumps clip). About 90 s a run.

Each section is written to ``docs/bench/sections/<name>.md`` when it finishes
and ``BENCHMARKS.md`` is assembled from those files (atomically), so
``--only NAME`` re-runs one section and keeps the others' last results; every
section states the command, the seed and the settings it ran with.

The points of figure3, baselines and branch are independent (each carries its own seed) and run on
``--jobs`` worker processes (default 2); a parallel run writes the same records as a serial one.
``--out DIR`` writes ``BENCHMARKS.md``, ``docs/bench/*.png`` and ``docs/bench/sections/`` under DIR
instead of the repository (what the test suite's smoke check does with ``--quick``).

    python -m pipeline.bench_all [--quick] [--only figure3,baselines,branch,pipeline,real,prior,e2e] [--seed 0]
                                 [--jobs 2] [--out DIR]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # small matrices; the machine is shared

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import re  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from datetime import datetime, timezone  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from .atomic import write_bytes_atomic, write_text_atomic  # noqa: E402
from .bench_pool import default_jobs  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
SECTIONS = ("figure3", "baselines", "branch", "pipeline", "real", "prior", "e2e")
PRIOR_TITLE = "## 6. The learned prior, leave subjects out"
SAMPLES = ("walk_orbit90", "walk_tripod")
#: --quick runs the pipeline on the still-camera sample alone: about 10 s (the orbit's SfM takes 90 s)
QUICK_SAMPLES = ("walk_tripod",)

# where the run writes: the repository unless --out (set_out); image links are relative to OUT_ROOT
OUT_ROOT = ROOT
OUT_MD = ROOT / "BENCHMARKS.md"
PLOT_DIR = ROOT / "docs" / "bench"
SECTION_DIR = PLOT_DIR / "sections"


def set_out(root: Path) -> None:
    """Write BENCHMARKS.md, the plots and the sections under ``root`` (same layout as the repository)."""
    global OUT_ROOT, OUT_MD, PLOT_DIR, SECTION_DIR
    OUT_ROOT = Path(root).resolve()
    OUT_MD = OUT_ROOT / "BENCHMARKS.md"
    PLOT_DIR = OUT_ROOT / "docs" / "bench"
    SECTION_DIR = PLOT_DIR / "sections"


def default_samples(quick: bool) -> tuple[str, ...]:
    return QUICK_SAMPLES if quick else SAMPLES


def _command(quick: bool, seed: int, only: str | None = None, samples: tuple[str, ...] | None = None) -> str:
    cmd = "python -m pipeline.bench_all"
    if only == "pipeline" and samples is not None and tuple(samples) != default_samples(quick):
        cmd += f" --samples {','.join(samples)}"
    if quick:
        cmd += " --quick"
    if seed:
        cmd += f" --seed {seed}"
    if only:
        cmd += f" --only {only}"
    return cmd


def save_png(fig, name: str) -> str:
    """Write a matplotlib figure to docs/bench/NAME atomically; returns the path relative to OUT_ROOT
    (where BENCHMARKS.md is)."""
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    path = PLOT_DIR / name
    write_bytes_atomic(path, buf.getvalue())
    return path.relative_to(OUT_ROOT).as_posix()


# --- section 3: the binary program ------------------------------------------------------------


def parse_branch_tables(md: str) -> tuple[list[dict], list[dict]]:
    """Rows of bench_branch's two tables: (against SCIP, ours alone)."""
    scip, ours, table = [], [], ""
    for line in md.splitlines():
        if line.startswith("#"):
            table = line
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if not line.startswith("|") or not cells[0].isdigit():
            continue
        if "SCIP" in table:
            scip.append({"F": int(cells[0]), "K": int(cells[1]), "camera": cells[2], "equal": cells[6] == "yes",
                         "ours_s": float(cells[8]), "scip_s": float(cells[9])})
        elif "alone" in table:
            ours.append({"F": int(cells[0]), "K": int(cells[1]), "camera": cells[2], "s": float(cells[3]),
                         "gap": float(cells[4]), "certified": cells[6] == "True", "agree": float(cells[7]),
                         "e_truth_ratio": float(cells[8]),
                         # reports written before the node-cap column: the default cap throughout
                         "cap": int(cells[9]) if len(cells) > 9 else None})
    return scip, ours


def _branch_plot(md: str) -> str | None:
    """Plot time against F from the 'Against SCIP' and 'Ours alone' tables of bench_branch's report."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scip, ours = parse_branch_tables(md)
    if not ours:
        return None
    fig, ax = plt.subplots(figsize=(6, 4))
    for cam, marker in (("orbit", "o"), ("fixed", "s")):
        pts = sorted((r["F"], r["s"]) for r in ours if r["camera"] == cam)
        if pts:
            ax.plot(*zip(*pts), marker + "-", label=f"ours, {cam} camera")
        unc = [(r["F"], r["s"]) for r in ours if r["camera"] == cam and not r["certified"]]
        if unc:
            ax.plot(*zip(*unc), "x", color="red", ms=10, label=f"ours, {cam}: node cap hit (gap reported)")
        sp = sorted((r["F"], r["scip_s"]) for r in scip if r["camera"] == cam)
        if sp:
            ax.plot(*zip(*sp), marker + "--", label=f"SCIP, {cam} camera")
        op = sorted((r["F"], r["ours_s"]) for r in scip if r["camera"] == cam)
        if op:
            ax.plot(*zip(*op), marker + ":", color="grey", label=f"ours (SCIP instances), {cam}")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("frames F")
    ax.set_ylabel("wall time (s)")
    caps = sorted({r["cap"] for r in ours if r["cap"]})
    title = "Branch program (eq. 10-12): time against F"
    if len(caps) > 1:
        lows = [r["F"] for r in ours if r["cap"] == caps[0]]
        title += f"\n(ours: node cap {caps[0]} for F >= {min(lows)}, {caps[-1]} below)"
    ax.set_title(title, fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    path = save_png(fig, "branch_time.png")
    plt.close(fig)
    return path


def _branch_discussion(md: str) -> str:
    scip, ours = parse_branch_tables(md)
    parts = ["**What it shows.**"]
    if scip:
        ratios = [r["scip_s"] / max(r["ours_s"], 1e-9) for r in scip]
        n_eq = sum(r["equal"] for r in scip)
        parts.append(f"Against SCIP, {n_eq} of {len(scip)} instances reach the same optimum"
                     f"{'' if n_eq == len(scip) else ' (the others differ: see the table)'}; SCIP takes "
                     f"{min(ratios):.0f}x to {max(ratios):.0f}x longer (F = "
                     + " to ".join(str(f) for f in sorted({min(r['F'] for r in scip), max(r['F'] for r in scip)}))
                     + ").")
    if ours:
        cert = [r for r in ours if r["certified"]]
        unc = [r for r in ours if not r["certified"]]
        if cert:
            f_big = max(r["F"] for r in cert)
            at_big = [r for r in ours if r["F"] == f_big]
            ok = [r for r in at_big if r["certified"]]
            parts.append(f"Alone, ours certifies up to F = {f_big}: {len(ok)} of {len(at_big)} instances there, in "
                         f"{min(r['s'] for r in ok):.2f} to {max(r['s'] for r in ok):.2f} s "
                         f"({sum(r['s'] < 1.0 for r in ok)} under 1 s).")
        by_f = sorted(cert, key=lambda r: r["F"])
        if len(by_f) >= 2 and by_f[-1]["F"] > by_f[0]["F"]:
            slope = np.polyfit(np.log([r["F"] for r in by_f]), np.log([max(r["s"], 1e-6) for r in by_f]), 1)[0]
            parts.append(f"Over the certified instances the time grows about as F^{slope:.1f} (K grows with F "
                         "too, and the bound weakens with K).")
        if unc:
            parts.append("**Where it fails.** The node cap is hit (gap reported, not hidden) on "
                         + ", ".join(f"F = {r['F']}, K = {r['K']}, {r['camera']} (gap {r['gap']:.1e}, "
                                     f"{r['s']:.0f} s" + (f", cap {r['cap']}" if r["cap"] else "") + ")"
                                     for r in unc) + ".")
        else:
            parts.append("**Where it fails.** No instance hit the node cap here; the cost still grows quickly "
                         "with K.")
        wrong = [r for r in ours if r["agree"] < 0.9 and r["certified"]]
        if wrong:
            parts.append("The exact optimum is not the true branch sequence on "
                         + ", ".join(f"F = {r['F']}, K = {r['K']} {r['camera']} (agree {r['agree']:.2f})"
                                     for r in wrong)
                         + ": the energy is minimised exactly, but the mirror image of the limb fits the "
                         "basis about as well (low reconstructibility), which no solver can fix.")
        below = [r for r in ours if r["agree"] < 0.9 and not r["certified"] and r["e_truth_ratio"] > 1]
        if below:
            parts.append("Where the cap was hit, the best sequence found still has a lower energy than the "
                         "truth's and differs from it: "
                         + ", ".join(f"F = {r['F']}, K = {r['K']} {r['camera']} (agree {r['agree']:.2f}, "
                                     f"E(truth)/E {r['e_truth_ratio']:.2f})" for r in below)
                         + "; the exact optimum is at most that energy, so it is not the truth either: the "
                         "cap is not what puts those frames on the wrong branch.")
    return " ".join(parts)


def section_branch(quick: bool, seed: int, render_only: bool = False, jobs: int = 1) -> str:
    from .bench_branch import run as run_branch

    if render_only:
        # the section's stored text starts with bench_branch's own report; keep it, redo the rest
        old = (SECTION_DIR / "branch.md").read_text()
        md, rest = old.split("\nCommand: `", 1)
        m = re.search(r"Section time (\d+) s", rest)
        seconds = float(m.group(1)) if m else float("nan")
        quick = "--quick" in rest.split("`", 1)[0]
    else:
        t0 = time.perf_counter()
        md = run_branch(quick=quick, jobs=jobs)
        seconds = time.perf_counter() - t0
    md = md.rstrip().replace("# Branch program", "## 3. The binary program", 1)
    md = re.sub(r"^## (Against SCIP|Ours alone)", r"### \1", md, flags=re.M)
    plot = _branch_plot(md)
    lines = [
        md,
        "",
        f"Command: `{_command(quick, seed, 'branch')}` (calls `pipeline.bench_branch.run(quick={quick}, jobs=N)`; "
        f"its instances use their own fixed seed, stated above). Section time {seconds:.0f} s. Times are "
        "wall clock on the shared machine.",
        "",
    ]
    if plot:
        lines += [f"![time against F]({plot})", ""]
    lines += [_branch_discussion(md), ""]
    return "\n".join(lines)


# --- section 4: the pipeline on the embedded samples --------------------------------------------


def run_sample(sample: Path, out: Path) -> dict:
    """``artraj run SAMPLE --out OUT`` as a child process: wall time, peak RSS, exit code, log tail."""
    from .demo import SAMPLE_HEIGHT_M

    # both samples show CMU subject 131, whose height a user would give (see pipeline/demo.py)
    cmd = [sys.executable, "-m", "pipeline.cli", "run", str(sample), "--out", str(out), "--force",
           "--height-m", str(SAMPLE_HEIGHT_M)]
    t0 = time.perf_counter()
    with open(out.parent / f"{out.name}.log", "w") as log:
        proc = subprocess.Popen(cmd, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT)
        # wait4 gives the child's rusage, whose ru_maxrss covers the stage processes it waited for
        _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    wall = time.perf_counter() - t0
    tail = (out.parent / f"{out.name}.log").read_text(errors="replace").splitlines()[-5:]
    return {"code": proc.returncode, "wall_s": wall, "peak_rss_mb": usage.ru_maxrss / 1024,
            "cpu_s": usage.ru_utime + usage.ru_stime, "log_tail": tail}


def section_pipeline(quick: bool, seed: int, samples: tuple[str, ...] | None = None) -> str:
    """``artraj run`` on each sample, one after the other (each run's stage times and memory are its own)."""
    from .demo import compare_with_truth
    from .timings import read_timings

    samples = default_samples(quick) if samples is None else samples
    results: dict[str, dict] = {}
    with tempfile.TemporaryDirectory(prefix="artraj-bench-") as tmp:
        for name in samples:
            sample = ROOT / "data_samples" / name
            out = Path(tmp) / name
            r = run_sample(sample, out)
            r["timings"] = read_timings(out) if out.exists() else {}
            if r["code"] == 0 and (sample / "truth" / "motion.json").exists():
                r.update({k: float(v) for k, v in compare_with_truth(out, sample / "truth").items()})
            r["finished_utc"] = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
            results[name] = r
    # samples not run this time keep their last results (like sections), in the default order
    stored = SECTION_DIR / "pipeline.json"
    if stored.exists() and not quick:  # a quick run stands alone
        old = json.loads(stored.read_text())["results"]
        results = {n: results.get(n, old.get(n)) for n in dict.fromkeys(list(SAMPLES) + list(old) + list(results))
                   if n in results or n in old}
    data = {"quick": quick, "seed": seed, "samples": list(results), "results": results}
    write_text_atomic(SECTION_DIR / "pipeline.json", json.dumps(data, indent=1) + "\n")
    return render_pipeline(data)


def render_pipeline(data: dict) -> str:
    quick, seed, samples, results = data["quick"], data["seed"], tuple(data["samples"]), data["results"]
    lines = ["## 4. The pipeline on the embedded samples", ""]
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
                  f"`{_command(False, seed, 'pipeline')}` runs {', '.join(SAMPLES)})." if quick else "")
    lines += [
        f"Command: `{_command(quick, seed, 'pipeline', samples)}` (or `--samples NAME` to re-run one sample and keep "
        f"the others' last results; the sample column gives when each finished).{quick_note} For each sample, "
        "`python -m pipeline.cli run data_samples/SAMPLE --out TMP --force --height-m 1.53` as a child process "
        "(default configuration and the subject's height, as in `make demo`; the samples' keypoints and intrinsics, the stages' own seeds). "
        "Stage times from `TMP/timings.json` (wall clock); CPU s (user + system) and peak RSS (the "
        "largest resident set) are those of the run and of the stage processes it waited for (`os.wait4` "
        "rusage; a browser that a stage leaves to its own process group may not be counted). W-MPJPE: one similarity "
        "(Umeyama) aligns the whole sequence to the truth; PA-MPJPE: one similarity per frame; all 15 "
        "joints, mm (`pipeline.demo.compare_with_truth`). Camera scale: the similarity scale from the "
        "recovered to the true camera path (1 = metric right; NaN for a still camera).",
        "",
        *rows,
        "",
    ]
    for name, r in results.items():
        if r["code"] != 0:
            lines += [f"{name} failed (exit {r['code']}); last lines of its log:", "", "```",
                      *r["log_tail"], "```", ""]
    lines += [_pipeline_discussion(results), ""]
    return "\n".join(lines)


def _pipeline_discussion(results: dict) -> str:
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


# --- driver -------------------------------------------------------------------------------------


def run_section(name: str, quick: bool, seed: int, render_only: bool = False,
                samples: tuple[str, ...] | None = None, frames: int | None = None, jobs: int = 1) -> str:
    if name in ("figure3", "baselines"):
        from . import bench_paper

        compute, render = {"figure3": (bench_paper.compute_figure3, bench_paper.render_figure3),
                           "baselines": (bench_paper.compute_baselines, bench_paper.render_baselines)}[name]
        data_path = SECTION_DIR / f"{name}.json"
        if render_only:
            if not data_path.exists():
                raise SystemExit(f"{data_path}: no stored records; run the section without --render-only first")
            data = json.loads(data_path.read_text())
        else:
            cmd = _command(quick, seed, name)
            if name == "baselines" and frames:
                cmd += f" --frames {frames}"
                data = compute(quick=quick, seed=seed, command=cmd, frames=frames, jobs=jobs)
            else:
                data = compute(quick=quick, seed=seed, command=cmd, jobs=jobs)
            # the records behind the tables and plots, so the text can be re-rendered (--render-only)
            write_text_atomic(data_path, json.dumps(data, indent=0, default=float) + "\n")
        return render(data)
    if name == "branch":
        return section_branch(quick, seed, render_only, jobs)
    if name == "pipeline":
        if render_only:
            return render_pipeline(json.loads((SECTION_DIR / "pipeline.json").read_text()))
        return section_pipeline(quick, seed, samples)
    if name == "real":
        from . import bench_real

        data_path = SECTION_DIR / "real.json"
        if render_only:
            return bench_real.render(json.loads(data_path.read_text()), _command(quick, seed, name))
        data = bench_real.compute(quick=quick)
        write_text_atomic(data_path, json.dumps(data, indent=1) + "\n")
        return bench_real.render(data, _command(quick, seed, name))
    if name == "prior":
        from . import bench_prior

        body = bench_prior.run(quick=quick, seed=seed, jobs=jobs).split("\n", 1)[1]  # its own title replaced
        return (f"{PRIOR_TITLE}\n\nCommand: `{_command(quick, seed, name)}` with `ARTRAJ_CORPUS` set to the "
                f"corpus.\n{body}\n{_prior_discussion(body)}\n")
    if name == "e2e":
        from . import bench_e2e

        data_path = SECTION_DIR / "e2e.json"
        if render_only:
            return bench_e2e.render(json.loads(data_path.read_text()), _command(quick, seed, name))
        data = bench_e2e.compute(quick=quick, seed=seed)
        write_text_atomic(data_path, json.dumps(data, indent=1, default=float) + "\n")
        return bench_e2e.render(data, _command(quick, seed, name))
    raise ValueError(f"unknown section {name!r}; expected one of {', '.join(SECTIONS)}")


def _prior_discussion(body: str) -> str:
    """What the prior section shows and where it fails, from its own family table."""
    header = next((line for line in body.splitlines() if line.startswith("| family |")), "")
    cols = [c.strip() for c in header.strip("|").split("|")]
    rows = {}
    for line in body.splitlines():
        cells = [c.strip().strip("*") for c in line.strip("|").split("|")]
        if line.startswith("| ") and len(cells) == len(cols) and cells[0] not in ("family", "---"):
            rows.setdefault(cells[0], dict(zip(cols, cells)))
    parts = ["**What it shows.** The limb stage's branch choice on CMU subjects that neither the learned prior "
             "nor any setting was chosen on, with the true torso and cameras: the paper's method, the hand-set "
             "rules, the learned prior and the per-frame oracle side by side."]
    try:
        gaps = {f: float(r["learned mm"]) - float(r["oracle mm"]) for f, r in rows.items()
                if f not in ("all",) and "learned mm" in r and not f.startswith("limb benchmark")}
        parts.append("**Where it fails.** Families more than 12 mm above the oracle: "
                     + (", ".join(f"{f} ({g:.1f} mm)" for f, g in gaps.items() if g > 12) or "none")
                     + ". The corpus lacks real acrobatics (flips, cartwheels): that family is subject 01's "
                     "playground clips alone.")
    except (KeyError, ValueError):
        parts.append("**Where it fails.** The learned column is missing (see the note above).")
    return " ".join(parts)


def assemble(quick: bool, seed: int, timings: dict[str, float], jobs: int = 1) -> str:
    """BENCHMARKS.md from the stored sections (missing ones are named)."""
    now = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                                text=True, check=True).stdout.strip()
        # the benchmark measures the work tree: say so when its code differs from the commit
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "artraj", "pipeline", "sfm"], cwd=ROOT,
                               capture_output=True, text=True, check=True).stdout.split("\n")
        dirty = [ln[3:] for ln in dirty if ln.strip() and not ln[3:].startswith("pipeline/bench_")]
        if dirty:
            commit += f" + uncommitted {', '.join(sorted(dirty))}"
    except (OSError, subprocess.CalledProcessError):
        commit = "unknown"
    meta = {}
    meta_path = SECTION_DIR / "meta.json"
    if meta_path.exists():
        meta = json.loads(meta_path.read_text())
    for name, sec in timings.items():
        meta[name] = {"seconds": round(sec, 1), "quick": quick, "seed": seed, "finished_utc": now,
                      "commit": commit, "jobs": 1 if name == "pipeline" else jobs}
    write_text_atomic(meta_path, json.dumps(meta, indent=1) + "\n")
    lines = [
        "# artraj benchmarks",
        "",
        "Generated by `make bench` (`python -m pipeline.bench_all`); do not edit by hand. "
        f"Machine: {platform.machine()}, {os.cpu_count()} cores shared with other jobs (timings are wall "
        "clock unless marked CPU, and noisy; the benchmarks run under `nice -n 10`), Python "
        + platform.python_version() + f"; load average when this file was assembled: "
        + ", ".join(f"{x:.1f}" for x in os.getloadavg()) + " (1, 5, 15 min).",
        "",
        "| section | run | seed | worker processes | section time s | finished | commit |",
        "|---|---|---|---|---|---|---|",
    ]
    for name in SECTIONS:
        m = meta.get(name)
        if m:
            # sections stored before --jobs existed ran in one process
            lines.append(f"| {name} | {'--quick' if m['quick'] else 'full'} | {m['seed']} | {m.get('jobs', 1)} | "
                         f"{m['seconds']:.0f} | {m['finished_utc']} | {m['commit']} |")
        else:
            lines.append(f"| {name} | not run | | | | | |")
    lines.append("")
    for name in SECTIONS:
        path = SECTION_DIR / f"{name}.md"
        if path.exists():
            lines += [path.read_text().rstrip(), ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small subsets (a few minutes)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the synthetic scenes")
    parser.add_argument("--only", default=",".join(SECTIONS),
                        help=f"comma-separated sections to run (default all: {','.join(SECTIONS)})")
    parser.add_argument("--render-only", action="store_true",
                        help="figure3/baselines: re-render text and plots from the stored records (no re-run)")
    parser.add_argument("--samples", default=None,
                        help="pipeline section: comma-separated samples under data_samples/ (default "
                             f"{','.join(SAMPLES)}; with --quick {','.join(QUICK_SAMPLES)})")
    parser.add_argument("--frames", type=int, default=None,
                        help="baselines section: frames per scene (default 60 with --quick, else 150)")
    parser.add_argument("--jobs", type=int, default=default_jobs(),
                        help=f"worker processes for figure3, baselines and branch (default {default_jobs()}); "
                             "the records do not depend on it")
    parser.add_argument("--out", type=Path, default=None,
                        help="write BENCHMARKS.md, docs/bench/*.png and docs/bench/sections/ under this folder "
                             "(default: the repository)")
    args = parser.parse_args(argv)
    if args.jobs < 1:
        parser.error(f"--jobs {args.jobs}: expected 1 or more worker processes")
    if args.out is not None:
        set_out(args.out)
    samples = default_samples(args.quick) if args.samples is None else \
        tuple(s.strip() for s in args.samples.split(",") if s.strip())
    missing = [s for s in samples if not (ROOT / "data_samples" / s).is_dir()]
    if missing:
        parser.error(f"--samples {args.samples}: no folder {ROOT / 'data_samples' / missing[0]}")
    names = [s.strip() for s in args.only.split(",") if s.strip()]
    bad = [s for s in names if s not in SECTIONS]
    if bad:
        parser.error(f"--only {args.only}: unknown section(s) {bad}; expected some of {', '.join(SECTIONS)}")
    timings = {}
    for name in names:
        if args.render_only and name not in ("figure3", "baselines", "branch", "pipeline", "real"):
            continue  # nothing stored to re-render from: keep the section's last text
        t0 = time.perf_counter()
        print(f"bench_all: section {name} ...", file=sys.stderr, flush=True)
        md = run_section(name, args.quick, args.seed, args.render_only, samples, args.frames, args.jobs)
        if not args.render_only:
            timings[name] = time.perf_counter() - t0
        write_text_atomic(SECTION_DIR / f"{name}.md", md.rstrip() + "\n")
        print(f"bench_all: section {name} done in {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
    if not args.render_only and {"figure3", "baselines"} <= set(names):
        # figure3's text quotes the refined method from the baselines' records, which ran after it:
        # redraw it from its stored records so that it quotes this run's (a few seconds of plotting)
        md = run_section("figure3", args.quick, args.seed, render_only=True)
        write_text_atomic(SECTION_DIR / "figure3.md", md.rstrip() + "\n")
    write_text_atomic(OUT_MD, assemble(args.quick, args.seed, timings, args.jobs))
    print(f"wrote {OUT_MD}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    # run the importable module's main, not this __main__ copy: bench_paper reaches the output paths
    # (set_out) through ``pipeline.bench_all``, which would otherwise be a second module object
    from pipeline.bench_all import main as _main

    sys.exit(_main())
