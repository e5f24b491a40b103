"""``artraj report RUN``: an HTML report of a run folder, viewable offline.

Writes ``RUN/export/report.html`` and, next to it, ``RUN/export/report_files/``:
the three.js modules it needs (copied from ``tools/js/node_modules/three``,
which ``scripts/install_system_tools.sh`` installs), ``viewer.js`` and the
matplotlib figures. Nothing is fetched from the internet when it is viewed.

Contents: an interactive 3D view playing ``RUN/export/motion.glb`` (three.js
GLTFLoader + AnimationMixer) when it exists, else the joints of motion.json;
frames with the 2D keypoints and the reprojected skeleton (over the images of
``RUN/frames/`` when present, else on a grey canvas); the camera path and the
root trajectory; the limb stage's per-limb diagnostics; the smoothing
stage's figures and marginal standard deviations; per-stage timings from
``RUN/timings.json`` (see :mod:`artraj.pipeline.timings`) and the stages'
diagnostics; the error against ``truth/motion.json`` for synthetic runs.

Needs the motion: motion.json, else (smoothing not run yet) motion_limbs.json;
cameras are the latest (cameras_metric.json, else cameras.json). Every other
file is optional and its section says so when it is missing.
"""

from __future__ import annotations

import argparse
import logging
from dataclasses import dataclass
from pathlib import Path

from ..options import add_dataclass_arguments, config_from_args, option

HELP = "write an HTML report of a run"
log = logging.getLogger(__name__)

HERE = Path(__file__).resolve().parent
THREE_DIR = HERE.parents[2] / "tools" / "js" / "node_modules" / "three"
INSTALL_HINT = "scripts/install_system_tools.sh (run by `make test`; it runs `npm ci` in tools/js)"
#: file under report_files/three/ -> file in the three npm package
THREE_FILES: dict[str, str] = {
    "three.module.js": "build/three.module.js",
    "three.core.js": "build/three.core.js",
    "addons/controls/OrbitControls.js": "examples/jsm/controls/OrbitControls.js",
    "addons/loaders/GLTFLoader.js": "examples/jsm/loaders/GLTFLoader.js",
    "addons/utils/BufferGeometryUtils.js": "examples/jsm/utils/BufferGeometryUtils.js",
    "addons/utils/SkeletonUtils.js": "examples/jsm/utils/SkeletonUtils.js",
    "LICENSE": "LICENSE",
}
FILES_DIR = "report_files"


@dataclass(frozen=True, kw_only=True)
class Config:
    """The report stage's options: ``artraj report``'s flags, the ``[report]`` table of a configuration."""

    frames: int = option(6, "how many frames to show with keypoint overlays (default %(default)s)")
    three_dir: Path | None = option(None, f"the three npm package to copy from (default {THREE_DIR})")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("run", type=Path, help="run folder")
    add_dataclass_arguments(p, Config)


def check_three(three_dir: Path) -> None:
    """InputError naming the install command if a three.js file the report needs is missing."""
    from ..errors import InputError

    missing = [src for src in THREE_FILES.values() if not (three_dir / src).is_file()]
    if missing:
        raise InputError(f"{three_dir}: three.js files missing ({', '.join(missing)}); install them with {INSTALL_HINT}")


def run_stage(config: Config, run_dir: Path) -> Path:
    """Write ``RUN/export/report.html`` and its ``report_files/``; returns the HTML path."""
    n_overlays, three_dir = config.frames, config.three_dir
    import shutil

    from ..atomic import replace_dir, temp_path_for, write_text_atomic
    from ..errors import InputError
    from ..formats import RunFolder

    three_dir = Path(three_dir) if three_dir is not None else THREE_DIR
    check_three(three_dir)
    if n_overlays < 0:
        raise InputError(f"--frames {n_overlays}: expected a number of frames >= 0")
    run = RunFolder(run_dir)
    if not run.latest_motion().exists():
        raise InputError(f"{run.motion}: missing, and so is {run.motion_limbs.name} (the report shows the motion; "
                         "run `artraj limbs` first)")
    out_dir = run.export_dir
    out_dir.mkdir(parents=True, exist_ok=True)
    # Build report_files/ under a hidden name and swap it in whole, so a failure leaves the old report.
    staging = temp_path_for(out_dir / FILES_DIR)
    try:
        for dst, src in THREE_FILES.items():
            (staging / "three" / dst).parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(three_dir / src, staging / "three" / dst)
        shutil.copyfile(HERE / "viewer.js", staging / "viewer.js")
        html = _render(run, staging, n_overlays)
        replace_dir(staging, out_dir / FILES_DIR)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    path = write_text_atomic(out_dir / "report.html", html)
    log.info("wrote %s (view: python3 -m http.server -d %s 8000, then http://127.0.0.1:8000/report.html)",
             path, out_dir)
    return path


def run(args: argparse.Namespace) -> int:
    run_stage(config_from_args(Config, args), args.run)
    return 0


def _render(run, files: Path, n_overlays: int) -> str:
    """The HTML text; figures are written into ``files`` (the future report_files/)."""
    import html
    import json
    from string import Template

    import numpy as np

    from artraj.core.skeleton import PARENTS
    from artraj.core.tracks import json_number

    from ..formats import read_cameras, read_keypoints2d, read_motion
    from ..timings import read_timings
    from . import plots

    motion_path, cams_path = run.latest_motion(), run.latest_cameras()
    motion = read_motion(motion_path)
    cams = read_cameras(cams_path) if cams_path.exists() else None
    kp = read_keypoints2d(run.keypoints2d) if run.keypoints2d.exists() else None
    limbs = read_motion(run.motion_limbs) if run.motion_limbs.exists() else None
    truth = read_motion(run.truth_motion) if run.truth_motion.exists() else None
    up = cams.up_world if cams is not None and cams.up_world is not None else np.array([0.0, 1.0, 0.0])
    esc = html.escape
    fig = lambda name, alt: f'<img src="./{FILES_DIR}/{name}" alt="{esc(alt)}">'  # noqa: E731
    smoothed = "smoothing" in motion.diagnostics

    # 3D view data: joints rotated so that the world's up is +Y (as in the GLB).
    positions = [json_number(x, decimals=4) for x in viewer_positions(motion, up).reshape(-1)]
    glb = (run.export_dir / "motion.glb").exists()
    data = {"n_frames": motion.n_frames, "fps": motion.fps, "joints": list(motion.joints),
            "parents": [motion.joints.index(PARENTS[j]) if PARENTS[j] in motion.joints else -1 for j in motion.joints],
            "positions": positions, "glb": "./motion.glb" if glb else None}
    motion_data = json.dumps(data, separators=(",", ":")).replace("</", "<\\/")
    viewer_note = ("playing <code>motion.glb</code> (the export stage's skinned skeleton) with the joints of "
                   "motion.json as small spheres." if glb else
                   "the joints of motion.json (no <code>export/motion.glb</code> yet: run <code>artraj export</code>).")

    # Frames with keypoints and the reprojection.
    overlays, frames_note = [], ""
    if kp is None or cams is None:
        frames_note = "keypoints2d.json or cameras.json is missing, so there is nothing to overlay."
    elif kp.n_frames != motion.n_frames:
        frames_note = f"keypoints2d.json has {kp.n_frames} frames but motion.json {motion.n_frames}: not overlaid."
    else:
        images = _frame_images(run)
        frames_note = ("Over the images of frames/." if images else
                       "No frames/ folder: drawn on a grey canvas of the image size.")
        seen = np.flatnonzero(kp.seen.any(axis=1) & cams.valid)
        picks = seen[np.unique(np.linspace(0, len(seen) - 1, n_overlays).round().astype(int))] if len(seen) and n_overlays else []
        for f in picks:
            img = _load_image(images.get(int(f)), kp.image_size)
            name = f"frame_{int(f):06d}.png"
            plots.overlay(int(f), img, kp, motion, cams, files / name)
            overlays.append(fig(name, f"frame {f}"))

    camera_plot = ("<p>No cameras.json.</p>" if cams is None else
                   (plots.camera_and_root(cams, motion, up, files / "camera_root.png"), fig("camera_root.png", "camera path"))[1])

    limb_source = limbs if limbs is not None else motion
    limb_table = _limb_table(limb_source.diagnostics.get("limbs"), esc)

    smoothing = "<p>motion.json is not smoothed yet (run <code>artraj smooth</code>).</p>"
    if smoothed:
        smoothing = _smoothing_table(motion.diagnostics["smoothing"], esc)
        if motion.sigma_m is not None:
            plots.sigma_over_time(motion, files / "sigma.png")
            smoothing += fig("sigma.png", "marginal std")

    timings = _timings_table(read_timings(run.root), limbs if limbs is not None else (None if smoothed else motion),
                             motion.diagnostics.get("smoothing"), esc)

    truth_html = ""
    if truth is not None and truth.n_frames == motion.n_frames and set(motion.joints) <= set(truth.joints):
        curves = {"smoothed" if smoothed else motion_path.name: motion}
        if limbs is not None and smoothed:
            curves = {"limb stage": limbs, **curves}
        plots.error_over_time(truth, curves, files / "error.png")
        truth_html = f'<section><h2>Against the ground truth</h2>{fig("error.png", "error")}</section>'

    # What the user should know about the input: the detector's findings, an assumed focal length.
    from ..runner import detector_summary, focal_summary

    notes = [line for line in (detector_summary(run.root), focal_summary(run.root)) if line]
    inputs = ("" if not notes else
              "<section><h2>Inputs</h2><ul>" + "".join(f"<li>{esc(n)}</li>" for n in notes) + "</ul></section>")

    summary = (f"{motion.n_frames} frames at {motion.fps:g} fps, {len(motion.joints)} joints, units {motion.units}; "
               f"{'smoothed' if smoothed else 'not smoothed'}; {'motion.glb' if glb else 'no motion.glb'}")
    template = Template((HERE / "template.html").read_text(encoding="utf-8"))
    return template.substitute(
        title=esc(Path(run.root).resolve().name), summary=esc(summary), inputs=inputs, viewer_note=viewer_note,
        export_dir=esc(str(run.export_dir)), overlays="\n".join(overlays), frames_note=esc(frames_note),
        camera_plot=camera_plot, limb_table=limb_table, smoothing=smoothing, timings=timings, truth=truth_html,
        motion_data=motion_data)


def viewer_positions(motion, up_world):
    """(F, J, 3) the motion's joints turned so that ``up_world`` is +Y, as the export's motion.glb."""
    from artraj.core.kinematics import rotation_onto

    return motion.positions_world @ rotation_onto(up_world, (0.0, 1.0, 0.0)).T


def _frame_images(run) -> dict[int, Path]:
    if not run.frames_dir.is_dir():
        return {}
    from ..frames import list_frames

    return dict(list_frames(run.frames_dir))


def _load_image(path: Path | None, size: tuple[int, int]):
    """RGB image at the keypoints' image size, or None."""
    if path is None:
        return None
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        log.warning("%s: not a readable image; that frame is drawn without it", path)
        return None
    if (img.shape[1], img.shape[0]) != tuple(size):
        img = cv2.resize(img, tuple(size), interpolation=cv2.INTER_AREA)
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def _fmt(x, digits: int = 3) -> str:
    if x is None:
        return "&ndash;"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float):
        return f"{x:.{digits}g}"
    return str(x)


LIMB_COLUMNS = (("basis_size", "basis size K"), ("reconstructibility", "reconstructibility"),
                ("optimality_gap", "solver gap (m²)"), ("relative_gap", "relative gap"), ("certified", "certified"),
                ("branch_switches", "branch switches"), ("observed_frames", "observed frames"),
                ("reprojection_rms_px", "reprojection RMS (px)"))


def _limb_table(limbs: dict | None, esc) -> str:
    if not isinstance(limbs, dict) or not limbs:
        return "<p>No per-limb diagnostics in motion.json (they come from <code>artraj limbs</code>).</p>"
    head = "".join(f"<th>{esc(label)}</th>" for _, label in LIMB_COLUMNS)
    rows = []
    for name, d in limbs.items():
        d = d if isinstance(d, dict) else {}
        cells = "".join(f"<td>{_fmt(d.get(key))}</td>" for key, _ in LIMB_COLUMNS)
        rows.append(f"<tr><td>{esc(name)}</td>{cells}</tr>")
    return f"<table><tr><th>limb</th>{head}</tr>{''.join(rows)}</table>"


def _smoothing_table(d: dict, esc) -> str:
    rows = [("iterations (Levenberg-Marquardt)", d.get("iterations")),
            ("reprojection RMS before / after (px)",
             f"{_fmt(d.get('reprojection_rms_px_before'))} / {_fmt(d.get('reprojection_rms_px_after'))}"),
            ("jitter before / after (m/s³)", f"{_fmt(d.get('jitter_mps3_before'))} / {_fmt(d.get('jitter_mps3_after'))}"),
            ("frames bridged (no keypoint)", d.get("bridged_frames"))]
    rows += [(f"factors: {k}", v) for k, v in (d.get("factors") or {}).items()]
    rows += [(f"option {k}", v) for k, v in (d.get("options") or {}).items()]
    body = "".join(f"<tr><td>{esc(str(k))}</td><td>{_fmt(v) if not isinstance(v, str) else esc(v)}</td></tr>"
                   for k, v in rows)
    return f"<table>{body}</table>"


def _timings_table(recorded: dict, limbs, smoothing: dict | None, esc) -> str:
    rows = [(name, entry.get("seconds"), f"timings.json ({entry.get('finished_utc', '')})")
            for name, entry in recorded.items()]
    if "limbs" not in recorded and limbs is not None and isinstance(limbs.diagnostics.get("seconds"), (int, float)):
        rows.append(("limbs", limbs.diagnostics["seconds"], "limb diagnostics"))
    if "smooth" not in recorded and smoothing:
        rows.append(("smooth", (smoothing.get("seconds") or {}).get("total"), "smoothing diagnostics"))
    if not rows:
        return "<p>No timings recorded (RUN/timings.json is written by the stages that record themselves).</p>"
    body = "".join(f"<tr><td>{esc(n)}</td><td>{_fmt(s, 4)}</td><td>{esc(src)}</td></tr>" for n, s, src in rows)
    return f"<table><tr><th>stage</th><th>seconds</th><th>from</th></tr>{body}</table>"
