"""The whole pipeline on rendered motion that is not a walk (issue 20, item 5): per-stage errors.

Each case is a CMU clip rendered by ``artraj render`` (shaded capsules in a
textured room, detector-like keypoints: 2 px noise, 3% missing, occluded
joints mostly dropped) seen by a camera kind, then run end to end by ``artraj
run INPUT --out RUN --height-m H`` (H, the subject's standing height, from the
true bone lengths: ankle-knee-hip-neck-head over its fraction in
``artraj.core.skeleton``'s table), in a child process. Per case:

- cameras: rotation error (median, degrees) and centre error (median, % of
  the path) after a similarity alignment (``artraj.sfm.evaluate``), frames placed;
- torso depth: the pelvis's distance from the camera, estimated (the run's
  metric cameras and root.json) against the truth, median |error| in % of the
  distance;
- torso orientation: the torso frame (hips, shoulders, spine) in the camera's
  axes against the truth's, median degrees and frames over 45 degrees off
  (the planar flip);
- up: the run's ``up_world`` against the truth's, in the camera's axes of
  frame 0, degrees, and where it came from;
- scale: the camera path's similarity scale to the truth (1 = metric right;
  NaN for a still camera);
- the final motion: W-MPJPE (one similarity for the sequence) and PA-MPJPE
  (one per frame), mm (``artraj.pipeline.demo.compare_with_truth``).

Clips: with the CMU corpus (``ARTRAJ_CORPUS``, see docs/prior.md), five clips
of subjects outside the prior's development split (none of 05, 07, 13, 55,
131): playground jumps with a turn, a lindy hop with spins, a soccer kick, a
dance balance on one bent leg, bending over to scoop. Without it, the shipped
playground-jumps clip alone. Settings were not chosen on these cases.

``python -m benchmarks e2e-dev`` (not in ``make bench``; ``benchmarks/e2e_dev.py``)
runs instead the development renders that settings are chosen on: twelve
clips of the development subjects 05, 07, 13 and 55 (:data:`DEV_CASES`), each
seen by the three cameras, 36 runs, ``--jobs`` at a time. Its records go to
``benchmarks/records/e2e-dev.json`` and it prints its table.

    python -m benchmarks e2e [--quick] [--keep DIR]
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from .output import Output
from .registry import Settings

ROOT = Path(__file__).resolve().parent.parent
SHIPPED = ROOT / "data_samples" / "mocap" / "cmu01_01_playground_jumps_mb.bvh"
#: (corpus file, start frame at 30 fps, label)
CORPUS_CASES = (("01/01_01.bvh", 0, "jumps, turn around"), ("93/93_06.amc", 0, "lindy hop, spins"),
                ("10/10_05.amc", 0, "soccer kick"), ("49/49_22.amc", 0, "dance, balance on a bent leg"),
                ("02/02_06.bvh", 0, "bend over, scoop up"))
#: the development renders (subjects of the prior's development split; settings are chosen on these)
DEV_CASES = (("05/05_03.bvh", 0, "dance, arabesque, turn"), ("05/05_12.bvh", 0, "dance, arms high, rotation"),
             ("07/07_01.bvh", 0, "walk"), ("13/13_10.bvh", 0, "jump up, reach, tiptoe"),
             ("13/13_31.amc", 0, "jumping jacks, twists, bend"), ("55/55_01.amc", 0, "dance, whirl"),
             ("05/05_05.bvh", 0, "dance, raised leg, jete"), ("05/05_16.bvh", 0, "dance, coupe, jete"),
             ("07/07_05.bvh", 0, "slow walk"), ("13/13_13.amc", 0, "forward jump"), ("13/13_40.amc", 0, "jump"),
             ("55/55_02.amc", 0, "lambada dance"))
KINDS = ("stationary_near", "orbit90", "walkby")
FRAMES = 150
SECTION_TITLE = "## 7. The whole pipeline on rendered motion that is not a walk"
DEV_TITLE = "## The whole pipeline on the development renders (settings are chosen here)"


def cases(quick: bool, split: str = "report") -> list[tuple[Path, int, str]]:
    corpus = os.environ.get("ARTRAJ_CORPUS")
    found = []
    if split == "dev" and not corpus:
        raise SystemExit("e2e-dev: the development renders need the CMU corpus; set ARTRAJ_CORPUS "
                         "(docs/prior.md, 'Rebuilding it')")
    if corpus:
        for rel, start, label in DEV_CASES if split == "dev" else CORPUS_CASES:
            p = Path(corpus) / rel
            if p.is_file():
                found.append((p, start, label))
    if not found:
        found = [(SHIPPED, 0, "jumps, turn around (shipped clip)")]
    return found[:1] if quick else found


def standing_height(skeleton_json: Path) -> float:
    from artraj.core.skeleton import JOINTS, LENGTH_FRACTION_OF_HEIGHT
    from artraj.pipeline.formats import read_skeleton

    L = read_skeleton(skeleton_json).lengths_m
    chain = ("l_knee", "l_ankle", "neck", "head")
    return float(sum(L[JOINTS.index(j)] for j in chain) / sum(LENGTH_FRACTION_OF_HEIGHT[j] for j in chain))


def stage_errors(run: Path, truth: Path) -> dict:
    """The per-stage figures of one finished run against its truth folder."""
    from artraj.core.skeleton import TORSO
    from artraj.pipeline.demo import compare_with_truth
    from artraj.pipeline.formats import RunFolder, read_cameras, read_motion
    from artraj.sfm.evaluate import pose_errors

    from .real import torso_axes

    cams = read_cameras(RunFolder(run).latest_cameras())  # metric: the root stage's
    tcams = read_cameras(truth / "cameras.json")
    pe = pose_errors(cams, tcams)
    root = read_motion(run / "root.json").subset(TORSO).positions_world
    true_torso = read_motion(truth / "motion.json").subset(TORSO).positions_world
    Re, Rt = cams.T_cam_world[:, :3, :3], tcams.T_cam_world[:, :3, :3]
    Xe = np.einsum("fij,fnj->fni", Re, root) + cams.T_cam_world[:, None, :3, 3]
    Xt = np.einsum("fij,fnj->fni", Rt, true_torso) + tcams.T_cam_world[:, None, :3, 3]
    with np.errstate(invalid="ignore"):
        depth = np.abs(np.linalg.norm(Xe[:, 0], axis=-1) / np.linalg.norm(Xt[:, 0], axis=-1) - 1)
        cos = (np.trace(np.einsum("fji,fjk->fik", torso_axes(Xe, TORSO), torso_axes(Xt, TORSO)), axis1=1,
                         axis2=2) - 1) / 2
    ang = np.degrees(np.arccos(np.clip(cos, -1, 1)))
    up = None
    if cams.up_world is not None and tcams.up_world is not None:
        a, b = Re[0] @ cams.up_world, Rt[0] @ tcams.up_world
        up = float(np.degrees(np.arccos(np.clip(a @ b, -1, 1))))
    diag = read_motion(run / "root.json").diagnostics
    out = {"rotation_deg": pe.median_rotation_deg, "centre_pct": 100 * float(np.nanmedian(pe.center_rel)),
           "placed": int(cams.valid.sum()), "frames": int(cams.n_frames),
           "depth_pct": 100 * float(np.nanmedian(depth)), "orientation_deg": float(np.nanmedian(ang)),
           "flipped": int(np.nansum(ang > 45)), "up_deg": up, "up_source": diag.get("up_source"),
           "scale_method": diag.get("scale", {}).get("method")}
    out.update({k: float(v) for k, v in compare_with_truth(run, truth).items()})
    return out


def run_case(clip: Path, start: int, kind: str, work: Path, seed: int = 0, max_frames: int = FRAMES) -> dict:
    from artraj.pipeline.mocap import load_mocap

    name = f"{clip.stem}_{kind}"
    inp, out = work / f"in_{name}", work / f"run_{name}"
    m = load_mocap(clip)
    frames = int(min(max_frames, np.floor((m.n_frames / m.fps - start / 30.0) * 30.0) - 1))
    log_path = work / f"{name}.log"
    t0 = time.perf_counter()
    with open(log_path, "w") as log:
        code = subprocess.run([sys.executable, "-m", "artraj", "render", str(clip), "--out", str(inp),
                               "--camera", kind, "--frames", str(frames), "--start", str(start),
                               "--seed", str(seed)], cwd=ROOT, stdout=log, stderr=subprocess.STDOUT).returncode
        r = {"clip": clip.name, "kind": kind, "frames": frames, "render_code": code}
        if code != 0:
            r["log_tail"] = log_path.read_text(errors="replace").splitlines()[-3:]
            return r
        height = standing_height(inp / "truth" / "skeleton.json")
        t1 = time.perf_counter()
        code = subprocess.run([sys.executable, "-m", "artraj", "run", str(inp), "--out", str(out), "--force",
                               "--height-m", f"{height:.3f}"], cwd=ROOT, stdout=log,
                              stderr=subprocess.STDOUT).returncode
    r.update({"code": code, "height_m": height, "render_s": t1 - t0, "run_s": time.perf_counter() - t1})
    if (out / "motion.json").is_file() and (out / "root.json").is_file():
        try:
            r.update(stage_errors(out, inp / "truth"))
        except Exception as e:  # a benchmark row, not a crash: the table says what failed
            r["error"] = f"{type(e).__name__}: {e}"
    else:
        r["log_tail"] = log_path.read_text(errors="replace").splitlines()[-3:]
    return r


def add_arguments(p) -> None:
    p.add_argument("--keep", type=Path, default=None, help="keep the rendered inputs and runs in this folder")


def compute(settings: Settings, out: Output) -> dict:
    """Every report case in turn, one at a time (the table times each run)."""
    return measure(settings.quick, settings.options.get("keep"), settings.seed)


def measure(quick: bool = False, keep: Path | None = None, seed: int = 0, split: str = "report",
            jobs: int = 1) -> dict:
    from concurrent.futures import ThreadPoolExecutor

    kinds = KINDS[:1] if quick else KINDS  # quick: the still camera alone (no structure from motion)
    todo = [(clip, start, label, kind) for clip, start, label in cases(quick, split) for kind in kinds]
    t0 = time.perf_counter()

    def one(case) -> dict:
        clip, start, label, kind = case
        r = run_case(clip, start, kind, work, seed, max_frames=60 if quick else FRAMES)
        r["label"] = label
        print(f"bench_e2e: {label} / {kind}: exit {r.get('code')}, "
              f"W/PA {r.get('w_mpjpe_mm', float('nan')):.0f}/{r.get('pa_mpjpe_mm', float('nan')):.0f} mm",
              file=sys.stderr, flush=True)
        return r

    with tempfile.TemporaryDirectory(prefix="artraj-e2e-") as tmp:
        work = Path(keep) if keep else Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        # threads suffice: each case waits on its own child processes; rows keep the cases' order
        with ThreadPoolExecutor(max(1, jobs)) as pool:
            rows = list(pool.map(one, todo))
    return {"quick": quick, "split": split, "jobs": jobs, "rows": rows, "seconds": time.perf_counter() - t0,
            "corpus": bool(os.environ.get("ARTRAJ_CORPUS"))}


def _f(v, fmt: str) -> str:
    return "-" if v is None or (isinstance(v, float) and not np.isfinite(v)) else format(v, fmt)


def render(data: dict, command: str, out: Output | None = None) -> str:
    n = 60 if data["quick"] else FRAMES
    dev = data.get("split") == "dev"
    lines = [DEV_TITLE if dev else SECTION_TITLE, "",
             f"Command: `{command}`. Each clip rendered by `artraj render` ({n} frames at 30 fps or the clip's "
             "length, 960x540, detector-like keypoints) and run by `artraj run --height-m H` with the subject's "
             "height given (`benchmarks/e2e.py` says how each figure is measured). "
             + ("Clips of the development subjects (05, 07, 13, 55), on which settings are chosen: not a result."
                if dev else "Clips from the CMU corpus (`ARTRAJ_CORPUS`), subjects outside the prior's development "
                "split." if data["corpus"] else "Without the CMU corpus: the shipped playground-jumps clip only."),
             "",
             "| clip | camera | exit | cam rot deg / centre % / placed | torso depth err | torso orientation deg "
             "/ flipped | up err deg (from) | scale | W-MPJPE mm | PA-MPJPE mm | run s |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in data["rows"]:
        if "w_mpjpe_mm" not in r:
            lines.append(f"| {r['label']} | {r['kind']} | {r.get('code', r.get('render_code'))} | - | - | - | - | - "
                         f"| - | - | {_f(r.get('run_s'), '.0f')} |")
            continue
        lines.append(
            f"| {r['label']} | {r['kind']} | {r['code']} | {_f(r['rotation_deg'], '.2f')} / "
            f"{_f(r['centre_pct'], '.2f')} / {r['placed']} of {r['frames']} | {r['depth_pct']:.1f}% | "
            f"{r['orientation_deg']:.0f} / {r['flipped']} | {_f(r['up_deg'], '.1f')} ({r['up_source']}) | "
            f"{_f(r['camera_scale'], '.3f')} | {r['w_mpjpe_mm']:.0f} | {r['pa_mpjpe_mm']:.0f} | {r['run_s']:.0f} |")
    done = [r for r in data["rows"] if "w_mpjpe_mm" in r]
    if done:
        w = [r["w_mpjpe_mm"] for r in done]
        lines += ["", f"Median over {len(done)} runs: W-MPJPE {np.median(w):.0f} mm, PA-MPJPE "
                  f"{np.median([r['pa_mpjpe_mm'] for r in done]):.0f} mm, torso depth error "
                  f"{np.median([r['depth_pct'] for r in done]):.1f}%, torso orientation "
                  f"{np.median([r['orientation_deg'] for r in done]):.0f} deg. "
                  f"Total {data['seconds'] / 60:.0f} min."]
    if done and dev:  # what a setting is compared by
        lines[-1] += (f" Sums: W-MPJPE {sum(w):.0f} mm, PA-MPJPE {sum(r['pa_mpjpe_mm'] for r in done):.0f} mm; "
                      f"flipped torso frames {sum(r['flipped'] for r in done)}.")
    if not dev:
        lines += ["", _discussion(data)]
    failed = [r for r in data["rows"] if "w_mpjpe_mm" not in r]
    for r in failed:
        lines += ["", f"{r['label']} / {r['kind']}: no result; log: `" + " / ".join(r.get("log_tail", [])) + "`"]
    lines.append("")
    return "\n".join(lines)


def _discussion(data: dict) -> str:
    done = [r for r in data["rows"] if "w_mpjpe_mm" in r]
    parts = ["**What it shows.** The pipeline end to end on motion unlike the walks it was first built on, "
             "stage by stage, so that an error can be traced to the stage that made it."]
    if done:
        still = [r for r in done if r["kind"].startswith("stationary")]
        moving = [r for r in done if not r["kind"].startswith("stationary")]
        if moving:
            scale = [abs(r["camera_scale"] - 1) for r in moving if np.isfinite(r["camera_scale"])]
            parts.append(f"Moving cameras: every frame placed in {sum(r['placed'] == r['frames'] for r in moving)} "
                         f"of {len(moving)} runs; camera path scale off by "
                         f"{100 * np.median(scale):.1f}% (median), at most {100 * max(scale):.0f}%."
                         if scale else "")
        if still:
            parts.append(f"Still cameras: up from {', '.join(sorted({str(r['up_source']) for r in still}))}.")
    parts.append("**Where it fails.** W-MPJPE follows the torso's depth (one similarity for the whole sequence "
                 "cannot undo a depth error that changes from frame to frame): a few per cent of a 4-5 m distance "
                 "is 10-30 cm. A torso far from upright (bending over, acrobatics) is where the planar flip and the "
                 "depth go wrong, and with them the floor-based scale; a rendered room has few straight lines, so a "
                 "still camera's up often falls back to the leaning spine.")
    return " ".join(p for p in parts if p)
