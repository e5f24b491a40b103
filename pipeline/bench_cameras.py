"""The camera benchmark: ``artraj cameras`` on videos rendered by ``artraj render``.

For every camera kind, a 150-frame 960x540 video of a shipped CMU walk is
rendered (hand-held jitter), the camera stage is run on it as a user would
(frames, keypoints2d.json for the mask, intrinsics.json), and the result is
compared with ``truth/cameras.json`` after the similarity alignment of
:mod:`sfm.evaluate`: median rotation error (degrees), median camera-centre
error (percent of the true path length), frames registered by COLMAP itself,
whether a stationary camera was reported as such, and the stage's wall-clock
and CPU time (the machine is shared: CPU seconds are the steadier figure).

Targets (issue 5): rotation <= 0.3 deg, centre <= 1% of the path, >= 98% of
the frames registered, stationary cameras reported stationary, < 90 s on 2 cores.
"""

from __future__ import annotations

import json
import shutil
import tempfile
import time
from pathlib import Path

CLIP = Path(__file__).resolve().parent.parent / "data_samples" / "mocap" / "cmu131_01_walk_bvh11.bvh"
KINDS = ("orbit90", "walkby", "stationary_near", "stationary_far")


def _render(out: Path, kind: str, frames: int, size: str, seed: int) -> None:
    from .cli import main

    code = main(["render", str(CLIP), "--camera", kind, "--frames", str(frames), "--size", size,
                 "--seed", str(seed), "--out", str(out)])
    if code != 0:
        raise RuntimeError(f"artraj render failed for {kind} (exit {code})")


def bench_one(run: Path, kind: str) -> dict:
    """Run the camera stage on a rendered run folder and compare with its truth."""
    from sfm.evaluate import pose_errors
    from .cameras import main as cameras
    from .formats import read_cameras

    wall, cpu = time.perf_counter(), time.process_time()
    cameras(run, progress=False)
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    est, truth = read_cameras(run / "cameras.json"), read_cameras(run / "truth" / "cameras.json")
    diag = json.loads((run / "cameras.json").read_text())["diagnostics"]
    e = pose_errors(est, truth)
    row = {"camera": kind, "mode": diag["mode"], "rot_deg": e.median_rotation_deg,
           "center_pct": 100 * e.median_center_rel, "wall_s": wall, "cpu_s": cpu,
           "registered": diag.get("registered"), "frames": est.n_frames,
           "reproj_px": diag.get("mean_reprojection_error_px"), "motion_px": diag.get("motion_check", {}).get("motion_px")}
    return row


def run(quick: bool = False, seed: int = 0, keep: Path | None = None, kinds: tuple[str, ...] | None = None) -> str:
    """The benchmark table (markdown). ``keep``: render into (and reuse renders from) this folder."""
    frames, size = (40, "480x270") if quick else (150, "960x540")
    if kinds is None:
        kinds = ("orbit90", "stationary_near") if quick else KINDS
    lines = [f"# Camera benchmark (artraj bench cameras{' --quick' if quick else ''}, seed {seed})", "",
             f"{CLIP.name}, {frames} frames at {size}, hand-held jitter, intrinsics.json given.", "",
             "| camera | mode | registered by COLMAP | median rot. err. deg | median centre err. % path | "
             "reproj. px | wall s | CPU s |",
             "|---|---|---|---|---|---|---|---|"]
    root = Path(tempfile.mkdtemp(prefix="artraj_bench_cameras_")) if keep is None else keep
    try:
        for kind in kinds:
            run_dir = root / kind
            if not (run_dir / "truth" / "cameras.json").exists():
                _render(run_dir, kind, frames, size, seed)
            r = bench_one(run_dir, kind)
            moving = kind in ("orbit90", "walkby")
            reg = f"{r['registered']}/{r['frames']}" if r["registered"] is not None else "-"
            expect = "sfm" if moving else "stationary"
            mode = r["mode"] + ("" if r["mode"] == expect else f" (expected {expect})")
            centre = f"{r['center_pct']:.2f}" if r["center_pct"] == r["center_pct"] else "-"
            reproj = f"{r['reproj_px']:.2f}" if r["reproj_px"] is not None else "-"
            lines.append(f"| {kind} | {mode} | {reg} | {r['rot_deg']:.3f} | {centre} | {reproj} | "
                         f"{r['wall_s']:.1f} | {r['cpu_s']:.1f} |")
    finally:
        if keep is None:
            shutil.rmtree(root, ignore_errors=True)
    lines += ["", "Targets: rotation <= 0.3 deg, centre <= 1% of the path, >= 98% registered, "
              "stationary cameras reported stationary, < 90 s on 2 cores."]
    return "\n".join(lines)


if __name__ == "__main__":
    import argparse
    import logging

    p = argparse.ArgumentParser(prog="python -m pipeline.bench_cameras", description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="40 frames at 480x270, orbit90 and stationary_near")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--keep", type=Path, default=None, help="keep (and reuse) the rendered run folders here")
    p.add_argument("--kinds", nargs="+", choices=KINDS, default=None, help="camera kinds (default: all)")
    a = p.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    print(run(quick=a.quick, seed=a.seed, keep=a.keep, kinds=None if a.kinds is None else tuple(a.kinds)))
