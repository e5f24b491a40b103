"""The camera benchmark: ``artraj cameras`` on videos rendered by ``artraj render``.

Cases: a shipped CMU walk and, with the CMU corpus (``$ARTRAJ_CORPUS``),
the lambada dance (55_02, a subject that turns and swings its hips in
place) and jumping jacks (14_06, arms and legs thrown wide, fast), each
seen by every camera kind: 150 frames at 960x540, hand-held jitter,
intrinsics.json given. The stage runs as a child process, as a user would
run it, and is compared with ``truth/cameras.json`` after the similarity
alignment of :mod:`artraj.sfm.evaluate`: median rotation error (degrees), median
camera-centre error (percent of the true path length), frames registered,
whether a stationary camera was reported as such.

Then: the time split of the stage per step, the same case with COLMAP's
SIFT front end and with the global mapper, and the stage's time and peak
resident memory on 150, 600 and 1,800 frames.

Times are wall clock on a shared 2-core machine; every figure carries the
1-minute load average at its end (``load``) and the CPU seconds of the
process (user + system), the steadier figure.

Targets (issue 24): 150 frames of a moving camera <= 30 s; 1,800 frames
<= 6 min and growing no faster than linearly; rotation <= 0.1 deg, centre
<= 0.5% of the path, >= 98% registered on every rendered case; peak memory
at 1,800 frames <= 3 GB.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from .output import Output
from .registry import Settings

ROOT = Path(__file__).resolve().parent.parent
WALK = ROOT / "data_samples" / "mocap" / "cmu131_01_walk_bvh11.bvh"
KINDS = ("orbit90", "walkby", "stationary_near", "stationary_far")
MOVING = ("orbit90", "walkby")
# corpus clips: (path under the corpus, extra render arguments)
CLIPS = {
    "walk": (None, ()),
    "lambada": ("55/55_02.amc", ()),
    "jacks": ("14/14_06.amc", ()),
}
# 14_06 is the corpus's longest clip (44.6 s); read at 89 instead of 120 fps it lasts 60.2 s: 1,800 frames at 30 fps
LONG = ("14/14_06.amc", ("--mocap-fps", "89"))


@dataclass
class Timed:
    code: int
    wall_s: float
    cpu_s: float
    peak_mb: float
    load: float
    stderr: str


def _child(argv: list[str]) -> Timed:
    """Run ``python -m artraj ARGV`` and measure it (os.wait4: the child's own CPU time and peak RSS)."""
    t0 = time.perf_counter()
    p = subprocess.Popen([sys.executable, "-m", "artraj", *argv], cwd=ROOT, stdout=subprocess.DEVNULL,
                         stderr=subprocess.PIPE, text=True)
    err = p.stderr.read()
    _, status, usage = os.wait4(p.pid, 0)
    p.returncode = os.waitstatus_to_exitcode(status)
    return Timed(p.returncode, time.perf_counter() - t0, usage.ru_utime + usage.ru_stime, usage.ru_maxrss / 1024,
                 os.getloadavg()[0], err)


def _clip(name: str, corpus: Path | None) -> tuple[Path, tuple[str, ...]] | None:
    rel, extra = CLIPS[name]
    if rel is None:
        return WALK, extra
    if corpus is None or not (corpus / rel).exists():
        return None
    return corpus / rel, extra


def _render(out: Path, clip: Path, extra, kind: str, frames: int, size: str, seed: int) -> None:
    if (out / "truth" / "cameras.json").exists():
        return
    r = _child(["render", str(clip), *extra, "--camera", kind, "--frames", str(frames), "--size", size,
                "--seed", str(seed), "--out", str(out)])
    if r.code != 0:
        raise RuntimeError(f"artraj render {clip.name} --camera {kind} failed (exit {r.code}): {r.stderr[-500:]}")


def bench_one(run: Path, extra: tuple[str, ...] = ()) -> dict:
    """Run the camera stage on a rendered run folder (a child process) and compare with its truth."""
    import numpy as np

    from artraj.pipeline.formats import read_cameras
    from artraj.sfm.evaluate import pose_errors

    (run / "cameras.json").unlink(missing_ok=True)
    t = _child(["cameras", str(run), *extra])
    row = {"wall_s": t.wall_s, "cpu_s": t.cpu_s, "peak_mb": t.peak_mb, "load": t.load, "code": t.code}
    if t.code != 0:
        row["error"] = t.stderr.strip().splitlines()[-1] if t.stderr.strip() else f"exit {t.code}"
        return row
    est, truth = read_cameras(run / "cameras.json"), read_cameras(run / "truth" / "cameras.json")
    diag = json.loads((run / "cameras.json").read_text())["diagnostics"]
    e = pose_errors(est, truth)
    row.update(mode=diag["mode"], rot_deg=e.median_rotation_deg, rot_p90_deg=float(np.nanpercentile(e.rotation_deg, 90)),
               center_pct=100 * e.median_center_rel, registered=diag.get("registered"), frames=est.n_frames,
               keyframes=len(diag["keyframes"]) if "keyframes" in diag else None,
               reproj_px=diag.get("mean_reprojection_error_px"), seconds=diag.get("seconds", {}),
               seconds_total=diag.get("seconds_total"))
    return row


def _f(v, fmt: str) -> str:
    return "-" if v is None or v != v else format(v, fmt)


def _accuracy_table(rows: list[tuple[str, str, dict]]) -> list[str]:
    out = ["| subject | camera | mode | registered | keyframes | rot. err. deg (median / p90) | "
           "centre err. % path | reproj. px | wall s (load) | CPU s | peak MB |",
           "|---|---|---|---|---|---|---|---|---|---|---|"]
    for subject, kind, r in rows:
        if r["code"] != 0:
            out.append(f"| {subject} | {kind} | failed: {r['error']} | | | | | | {r['wall_s']:.1f} ({r['load']:.1f}) | "
                       f"{r['cpu_s']:.1f} | {r['peak_mb']:.0f} |")
            continue
        expect = "sfm" if kind in MOVING else "stationary"
        mode = r["mode"] + ("" if r["mode"] == expect else f" (expected {expect})")
        reg = f"{r['registered']}/{r['frames']}" if r["registered"] is not None else "-"
        out.append(f"| {subject} | {kind} | {mode} | {reg} | {_f(r['keyframes'], 'd')} | "
                   f"{r['rot_deg']:.3f} / {r['rot_p90_deg']:.3f} | {_f(r['center_pct'], '.3f')} | "
                   f"{_f(r['reproj_px'], '.2f')} | {r['wall_s']:.1f} ({r['load']:.1f}) | {r['cpu_s']:.1f} | "
                   f"{r['peak_mb']:.0f} |")
    return out


STEPS = ("tracks", "features", "matching", "mapping", "bundle_adjustment", "registration")


def _profile_table(rows: list[tuple[str, dict]]) -> list[str]:
    """Seconds per step from the stage's diagnostics; 'other' is the rest (masks, motion check, reading, writing)."""
    out = ["| case | tracks / SIFT extraction s | matching s | mapping (registration, triangulation, local BA) s | "
           "global bundle adjustment s | frames registered against the map s | other s | stage s (load) |",
           "|---|---|---|---|---|---|---|---|"]
    for name, r in rows:
        if r["code"] != 0:
            out.append(f"| {name} | failed: {r['error']} | | | | | | |")
            continue
        s = r["seconds"]
        first = s.get("tracks", s.get("features"))
        steps = sum(s.get(k, 0.0) for k in STEPS)
        other = (r["seconds_total"] or r["wall_s"]) - steps
        out.append(f"| {name} | {_f(first, '.1f')} | {_f(s.get('matching'), '.1f')} | {_f(s.get('mapping'), '.1f')} | "
                   f"{_f(s.get('bundle_adjustment'), '.1f')} | "
                   f"{_f(s.get('registration'), '.1f') if 'registration' in s else '- (all mapped)'} | "
                   f"{other:.1f} | {r['seconds_total']:.1f} ({r['load']:.1f}) |")
    return out


def add_arguments(p) -> None:
    p.add_argument("--keep", type=Path, default=None, help="keep (and reuse) the rendered run folders here")
    p.add_argument("--corpus", type=Path, default=None, help="the CMU corpus (default $ARTRAJ_CORPUS)")
    p.add_argument("--no-scaling", action="store_true", help="leave out the 150/600/1,800-frame runs")


def compute(settings: Settings, out: Output) -> dict:
    o = settings.options
    return measure(settings.quick, settings.seed, keep=o.get("keep"), corpus=o.get("corpus"),
                   scaling=False if o.get("no_scaling") else None)


def measure(quick: bool = False, seed: int = 0, keep: Path | None = None, corpus: Path | None = None,
            scaling: bool | None = None) -> dict:
    """The benchmark's records: one per case, per alternative front end or mapper, per length.
    ``keep``: render into (and reuse renders from) this folder."""
    frames, size = (40, "480x270") if quick else (150, "960x540")
    corpus = corpus or (Path(os.environ["ARTRAJ_CORPUS"]) if os.environ.get("ARTRAJ_CORPUS") else None)
    scaling = (not quick) if scaling is None else scaling
    cases = [("walk", "orbit90"), ("walk", "stationary_near")] if quick else [
        (s, k) for s in ("walk", "lambada", "jacks") for k in KINDS]
    root = Path(tempfile.mkdtemp(prefix="artraj_bench_cameras_")) if keep is None else keep
    data = {"quick": quick, "seed": seed, "frames": frames, "size": size, "accuracy": [], "skipped": [],
            "alternatives": [], "scaling": None}
    try:
        for subject, kind in cases:
            clip = _clip(subject, corpus)
            if clip is None:
                data["skipped"].append(subject)
                continue
            run_dir = root / f"{subject}_{kind}_{frames}"
            _render(run_dir, *clip, kind, frames, size, seed)
            data["accuracy"].append([subject, kind, bench_one(run_dir)])
        if not quick:
            base = root / f"walk_orbit90_{frames}"
            for label, extra in (("walk orbit90, --features sift (COLMAP's SIFT on every frame)", ("--features", "sift")),
                                 ("walk orbit90, --mapper incremental", ("--mapper", "incremental"))):
                data["alternatives"].append([label, bench_one(base, extra)])
            bench_one(base)  # leave the default's cameras.json
        if scaling and corpus is not None and (corpus / LONG[0]).exists():
            data["scaling"] = _scaling(root, corpus / LONG[0], LONG[1], seed)
    finally:
        if keep is None:
            shutil.rmtree(root, ignore_errors=True)
    return data


def render(data: dict, command: str, out: Output | None = None) -> str:
    lines = [f"# Camera benchmark (`{command}`, seed {data['seed']})", "",
             f"{data['frames']} frames at {data['size']}, hand-held jitter, intrinsics.json given; walk = {WALK.name}, "
             f"lambada = CMU 55_02, jacks = CMU 14_06 (from $ARTRAJ_CORPUS). Load: 1-minute load average "
             f"of the 2-core machine at the end of each run.", ""]
    acc = [tuple(a) for a in data["accuracy"]]
    lines += ["## Accuracy", ""] + _accuracy_table(acc)
    if data["skipped"]:
        lines += ["", f"Not run (no corpus clip): {', '.join(sorted(set(data['skipped'])))}."]
    prof = [(f"{s} {k}", r) for s, k, r in acc if k in MOVING]
    for label, r in data["alternatives"]:
        prof.append((label, r))
        acc_line = _accuracy_table([("walk", "orbit90", r)])[-1].replace(
            "| orbit90 |", f"| orbit90, {label.split(', ', 1)[1]} |")
        lines += ["", acc_line] if r["code"] == 0 else []
    lines += ["", "## Where the time goes (seconds per step, from cameras.json diagnostics)", ""]
    lines += _profile_table(prof)
    if data["scaling"] is not None:
        lines += ["", "## Length: CMU 14_06 read at 89 fps, orbit90, 960x540", ""]
        lines += _scaling_table(data["scaling"])
    lines += ["", "Targets (issue 24): 150 frames of a moving camera <= 30 s; 1,800 frames <= 6 min, linear; "
              "rotation <= 0.1 deg, centre <= 0.5% of the path, >= 98% registered on every case; "
              "peak memory at 1,800 frames <= 3 GB; stationary cameras reported stationary."]
    return "\n".join(lines)


def _scaling(root: Path, clip: Path, extra, seed: int) -> list[list]:
    """[frames, record] of the camera stage on 150, 600 and 1,800 frames of ``clip``."""
    out = []
    for n in (150, 600, 1800):
        run_dir = root / f"long_{n}"
        _render(run_dir, clip, extra, "orbit90", n, "960x540", seed)
        out.append([n, bench_one(run_dir)])
    return out


def _scaling_table(rows: list[list]) -> list[str]:
    out = ["| frames | keyframes | registered | rot. err. deg | centre err. % | stage wall s (load) | "
           "ms per frame | CPU s | peak RSS MB | tracks s | matching s | mapping s | global BA s | registration s |",
           "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for n, r in rows:
        if r["code"] != 0:
            out.append(f"| {n} | failed: {r['error']} | | | | {r['wall_s']:.1f} ({r['load']:.1f}) | | | | | | | | |")
            continue
        s = r["seconds"]
        out.append(f"| {n} | {r['keyframes']} | {r['registered']}/{n} | {r['rot_deg']:.3f} | {r['center_pct']:.3f} | "
                   f"{r['wall_s']:.1f} ({r['load']:.1f}) | {1000 * r['wall_s'] / n:.0f} | {r['cpu_s']:.1f} | "
                   f"{r['peak_mb']:.0f} | {s.get('tracks', 0):.1f} | {s.get('matching', 0):.1f} | "
                   f"{s.get('mapping', 0):.1f} | {s.get('bundle_adjustment', 0):.1f} | {s.get('registration', 0):.1f} |")
    return out
