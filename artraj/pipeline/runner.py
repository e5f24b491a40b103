"""The pipeline runner behind ``artraj run``: stages in order, skipped when nothing changed.

Every stage is run through the same entry point as ``artraj STAGE RUN ...``:
its module's ``run_stage(config, RUN)`` with its ``Config`` (so nothing is
implemented twice and a stage behaves the same alone or chained). The runner:

- prepares RUN from INPUT (never modifying INPUT): copies the video or the
  image frames, intrinsics.json, skeleton.json and cameras.json when given,
  and converts the 2D keypoints found in INPUT to keypoints2d.json; when
  INPUT holds no keypoints, the ``detect`` stage makes them from the video;
- gives each stage a *stamp*: a hash of the stage's name, its resolved
  options, artraj's version and the previous stage's stamp (the first stamp hashes the INPUT
  files' contents). A stage whose stamp and outputs are recorded in
  ``RUN/.artraj/state.json`` is skipped; ``--from``, ``--only`` and
  ``--force`` override. The record is written only after the stage has
  finished, so a run killed part-way resumes with the stage it was in;
- stops at the first stage that fails, naming it; the stages' own atomic
  writes leave earlier outputs as they were;
- records each stage's seconds in ``RUN/timings.json`` (:mod:`artraj.pipeline.timings`) and writes
  ``RUN/config.toml`` (the configuration used).

Configuration: each stage's options and their defaults are the fields of its
``Config`` dataclass (one definition; the command-line flags are made from it,
:mod:`artraj.pipeline.options`); a TOML file has a table per stage with the long
option names as keys, e.g. ``[limbs] prior = "none"``; ``--set
limbs.prior=none`` and the run's own flags override the file.
"""

from __future__ import annotations

import functools
import hashlib
import importlib
import json
import logging
import math
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .atomic import write_text_atomic
from .errors import InputError
from .options import config_from_dict, config_to_dict
from .timings import record_stage

log = logging.getLogger(__name__)

VIDEO_SUFFIXES = (".mp4", ".mov", ".avi", ".mkv", ".m4v", ".webm")
IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp")
STATE = Path(".artraj") / "state.json"


@dataclass(frozen=True)
class Stage:
    """One stage: its ``artraj`` subcommand and the files that show it has run."""

    name: str
    #: files or folders that must exist for the stage to count as done
    outputs: tuple[str, ...]
    #: files only this stage writes: their hashes are recorded, and a file
    #: changed since (say, by running a stage by hand) makes the stage run again
    owned: tuple[str, ...] = ()


#: the stages in order; ``prepare`` is the runner's own (INPUT -> RUN).
STAGES: tuple[Stage, ...] = (
    Stage("prepare", ("keypoints2d.json",), ("keypoints2d.json",)),  # outputs nothing of these when detect runs
    Stage("detect", ("keypoints2d.json",), ("keypoints2d.json",)),
    Stage("frames", ("frames",)),
    Stage("cameras", ("cameras.json",), ("cameras.json",)),
    # root.json alone shows it ran (a run folder of the old layout has no cameras_metric.json)
    Stage("root", ("root.json",), ("root.json", "cameras_metric.json", "skeleton_fitted.json")),
    Stage("limbs", ("motion_limbs.json",), ("motion_limbs.json",)),
    Stage("smooth", ("motion.json",), ("motion.json",)),
    Stage("export", ("export/motion.bvh",), ("export/motion.bvh", "export/motion.glb")),
    Stage("report", ("export/report.html",), ("export/report.html",)),
)
STAGE_NAMES = tuple(s.name for s in STAGES)


# --- configuration ----------------------------------------------------------


#: {stage: its Config}: the resolved options of every stage but prepare
Configuration = dict[str, Any]


@functools.cache
def stage_modules() -> dict[str, Any]:
    """{stage: its module} (``artraj.pipeline.cli.COMMANDS``) for every stage but prepare in this checkout, imported once."""
    from .cli import available_commands

    commands = available_commands()
    return {stage: importlib.import_module(commands[stage][0]) for stage in STAGE_NAMES[1:] if stage in commands}


def stage_defaults() -> dict[str, dict[str, Any]]:
    """{stage: {option: default}}: each stage's ``Config()`` as its TOML table."""
    return {stage: config_to_dict(module.Config()) for stage, module in stage_modules().items()}


def resolve_config(toml_path: Path | None, overrides: list[str]) -> Configuration:
    """Defaults, then the TOML file, then ``stage.option=value`` overrides; unknown keys and bad values are errors."""
    import tomllib

    cfg = {stage: module.Config() for stage, module in stage_modules().items()}
    layers: list[tuple[str, dict]] = []
    if toml_path is not None:
        try:
            layers.append((str(toml_path), tomllib.loads(Path(toml_path).read_text())))
        except FileNotFoundError:
            raise InputError(f"{toml_path}: config file not found") from None
        except tomllib.TOMLDecodeError as e:
            raise InputError(f"{toml_path}: not valid TOML ({e})") from None
    flat: dict[str, dict] = {}
    for item in overrides:
        key, sep, value = item.partition("=")
        stage, dot, opt = key.partition(".")
        if not sep or not dot:
            raise InputError(f"--set {item!r}: expected STAGE.OPTION=VALUE, e.g. limbs.prior=none")
        flat.setdefault(stage, {})[opt] = _parse_value(value)
    if flat:
        layers.append(("--set", flat))
    for where, doc in layers:
        for stage, table in doc.items():
            if stage not in cfg:
                raise InputError(f"{where}: [{stage}]: unknown stage; expected one of {', '.join(cfg)}")
            if not isinstance(table, dict):
                raise InputError(f"{where}: {stage}: expected a table of options")
            cfg[stage] = config_from_dict(type(cfg[stage]), table, where=f"{where}: {stage}", base=cfg[stage])
    return cfg


def stage_options(cfg: Configuration, stage: str) -> dict[str, Any]:
    """A stage's resolved options as its TOML table ({} for prepare, which has none): what its stamp hashes."""
    return config_to_dict(cfg[stage]) if stage in cfg else {}


def _parse_value(text: str) -> Any:
    import tomllib

    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def to_toml(cfg: Configuration) -> str:
    """The configuration as TOML (options left at None are written as comments)."""
    lines = ["# artraj configuration (artraj config --print); one table per stage, long option names as keys"]
    for stage in cfg:
        lines += ["", f"[{stage}]"]
        for k, v in stage_options(cfg, stage).items():
            lines.append(f"# {k} = (unset)" if v is None else f"{k} = {json.dumps(v)}")
    return "\n".join(lines) + "\n"


def call_stage(stage: str, config: Any, run_dir: Path) -> int:
    """Run one stage on RUN with its Config, its outputs one unit; its exit status as ``artraj STAGE``'s.

    An input error, a refused write or Ctrl-C is printed as ``artraj STAGE``
    prints it (:func:`artraj.pipeline.cli.report_errors`) and is its status (2, 1, 130).
    """
    from .atomic import one_unit
    from .cli import report_errors

    def unit() -> None:
        with one_unit(run_dir):
            stage_modules()[stage].run_stage(config, run_dir)

    return report_errors(stage, unit)


# --- preparing RUN from INPUT ----------------------------------------------


def _digest(path: Path) -> str:
    """A file's SHA-256; a folder's, over its files' relative names and digests."""
    from .formats import sha256_of

    if not path.is_dir():
        return sha256_of(path)
    h = hashlib.sha256()
    for p in sorted(path.rglob("*")):
        if p.is_file():
            h.update(str(p.relative_to(path)).encode())
            h.update(sha256_of(p).encode())
    return h.hexdigest()


@dataclass
class InputFiles:
    """What INPUT holds, found once."""

    folder: Path
    video: Path | None = None
    frames: Path | None = None
    keypoints: tuple[Path, str] | None = None
    extras: dict[str, Path] = field(default_factory=dict)  # run-folder name -> file

    def digest(self) -> str:
        h = hashlib.sha256()
        for p in [self.video, self.frames, self.keypoints[0] if self.keypoints else None, *self.extras.values()]:
            if p is not None:
                h.update(p.name.encode())
                h.update(_digest(p).encode())
        return h.hexdigest()


def find_inputs(input_path: Path) -> InputFiles:
    from .keypoints import find_keypoints

    p = Path(input_path)
    if not p.exists():
        raise InputError(f"{p}: INPUT not found (expected a video file or a folder)")
    if p.is_file():
        if p.suffix.lower() not in VIDEO_SUFFIXES:
            raise InputError(f"{p}: not a video ({', '.join(VIDEO_SUFFIXES)}) nor a folder")
        found = InputFiles(p.parent, video=p)
    else:
        found = InputFiles(p)
        videos = sorted(q for q in p.iterdir() if q.is_file() and q.suffix.lower() in VIDEO_SUFFIXES)
        if len(videos) > 1:
            raise InputError(f"{p}: several videos ({', '.join(v.name for v in videos)}); keep one")
        found.video = videos[0] if videos else None
        frames = p / "frames"
        if frames.is_dir() and any(q.suffix.lower() in IMAGE_SUFFIXES for q in frames.iterdir()):
            found.frames = frames
    for name in ("intrinsics.json", "skeleton.json", "cameras.json"):
        if (found.folder / name).is_file():
            found.extras[name] = found.folder / name
    found.keypoints = find_keypoints(found.folder)
    if found.video is None and found.frames is None:
        raise InputError(f"{found.folder}: no video and no frames/ folder of images")
    return found  # without keypoints, the detect stage makes them


#: INPUT's run-folder files and their readers: a file is checked before it is copied
_EXTRA_READERS = {"intrinsics.json": "read_intrinsics", "skeleton.json": "read_skeleton",
                  "cameras.json": "read_cameras"}


def check_inputs(found: InputFiles) -> None:
    """Read INPUT's run-folder files (keypoints2d.json, intrinsics, skeleton, cameras) with their readers.

    A bad file is INPUT's error (exit 2), found before anything is copied, so
    prepare is never recorded as done on a file a stage would refuse.
    """
    from . import formats

    for name, src in found.extras.items():
        getattr(formats, _EXTRA_READERS[name])(src)
    if found.keypoints is not None and found.keypoints[1] == "artraj":
        formats.read_keypoints2d(found.keypoints[0])


def prepare(found: InputFiles, run_dir: Path) -> None:
    """Copy INPUT's files into RUN (INPUT is only read) and convert its keypoints, all or none."""
    from .atomic import one_unit

    check_inputs(found)
    run_dir.mkdir(parents=True, exist_ok=True)
    with one_unit(run_dir):
        _copy_inputs(found, run_dir)


def _copy_inputs(found: InputFiles, run_dir: Path) -> None:
    from .atomic import copy_atomic, replace_dir, temp_path_for
    from .cli import report_errors
    from .keypoints import import_into

    for name, src in found.extras.items():
        copy_atomic(src, run_dir / name)
    if found.frames is not None and not (run_dir / "frames").exists():
        tmp = temp_path_for(run_dir / "frames")
        try:
            shutil.copytree(found.frames, tmp)
            replace_dir(tmp, run_dir / "frames")
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
    if found.video is not None and found.frames is None:
        copy_atomic(found.video, run_dir / ("video" + found.video.suffix.lower()))
    if found.keypoints is None:
        return
    path, fmt = found.keypoints
    if fmt == "artraj":
        copy_atomic(path, run_dir / "keypoints2d.json")
    else:
        code = report_errors("keypoints", import_into, path, run_dir, fmt)
        if code:
            raise StageFailed("prepare", f"converting {path} ({fmt}) failed (exit {code})", code)


# --- running ----------------------------------------------------------------


class StageFailed(Exception):
    """A stage exited non-zero; ``code`` is its exit status (2: bad input)."""

    def __init__(self, stage: str, why: str, code: int = 1):
        super().__init__(f"stage {stage} failed: {why}")
        self.stage = stage
        self.code = code


def _version() -> str:
    """artraj's version: a new version runs every stage again."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("artraj")
    except PackageNotFoundError:
        return "unknown"


def _file_sha(path: Path) -> str | None:
    return _digest(path) if path.is_file() else None


def _stamp(*parts: Any) -> str:
    return hashlib.sha256(json.dumps(parts, sort_keys=True, default=str).encode()).hexdigest()


def _load_state(run_dir: Path) -> dict:
    p = run_dir / STATE
    if p.exists():
        try:
            return json.loads(p.read_text())
        except json.JSONDecodeError:
            log.warning("%s: unreadable, every stage will run again", p)
    return {}


def _save_state(run_dir: Path, state: dict) -> None:
    write_text_atomic(run_dir / STATE, json.dumps(state, indent=1) + "\n")


def applicable(stage: str, run_dir: Path, found: InputFiles) -> str | None:
    """None if the stage applies to this run, else why it is left out."""
    from .cli import available_commands

    if stage != "prepare" and stage not in available_commands():
        return "not in this version"
    if stage == "detect" and found.keypoints is not None:
        return "keypoints given"
    if stage == "frames" and (found.video is None or found.frames is not None):
        return "frames given"
    if stage == "cameras" and "cameras.json" in found.extras:
        return "cameras given"
    return None


def _is_current(stage: Stage, done: dict, stamp: str, run_dir: Path, found: InputFiles) -> bool:
    """Whether the stage's recorded stamp is ``stamp`` and its outputs are there, unchanged since."""
    outputs = () if stage.name == "prepare" and found.keypoints is None else stage.outputs  # detect writes them
    return done.get("stamp") == stamp and all((run_dir / o).exists() for o in outputs) and all(
        _file_sha(run_dir / o) == h for o, h in done.get("owned", {}).items())


def pending_stages(input_path: Path, run_dir: Path, cfg: Configuration) -> list[str]:
    """The stages ``artraj run INPUT --out RUN`` would run now; empty when RUN is up to date.

    The same stamps and checks as the run itself, read only (no lock, nothing
    written), so a batch can skip a finished run without starting it; an
    unusable INPUT raises :class:`InputError` as the run would.
    """
    run_dir = Path(run_dir)
    found = find_inputs(input_path)
    state = _load_state(run_dir) if run_dir.is_dir() else {}
    previous = _stamp("input", found.digest())
    pending = []
    for stage in STAGES:
        if applicable(stage.name, run_dir, found):
            continue
        previous = stamp = _stamp(stage.name, stage_options(cfg, stage.name), previous, _version())
        if not _is_current(stage, state.get(stage.name, {}), stamp, run_dir, found):
            pending.append(stage.name)
    return pending


def run_pipeline(input_path: Path, run_dir: Path, cfg: Configuration, *, from_stage: str | None = None,
                 only: str | None = None, force: bool = False) -> list[dict]:
    """Run the stages under RUN's lock; returns one row per stage {name, status, seconds}.

    A second run on the same RUN refuses at once (:mod:`artraj.pipeline.lock`);
    leftovers of a run killed in RUN are cleaned up first
    (:func:`artraj.pipeline.atomic.recover`).
    """
    from .atomic import recover
    from .lock import run_lock

    run_dir = Path(run_dir)
    if Path(input_path).resolve() == run_dir.resolve():
        raise InputError(f"--out {run_dir}: must differ from INPUT, which is never modified")
    if run_dir.exists() and not run_dir.is_dir():
        raise InputError(f"--out {run_dir}: a file, expected a run folder (new or existing)")
    found = find_inputs(input_path)
    run_dir.mkdir(parents=True, exist_ok=True)
    with run_lock(run_dir):
        cleaned = recover(run_dir)
        if cleaned:
            log.info("artraj run: cleaned up %d leftovers of a run killed in %s", len(cleaned), run_dir)
        return _run_stages(found, run_dir, cfg, from_stage, only, force)


def _run_stages(found: InputFiles, run_dir: Path, cfg: Configuration, from_stage: str | None,
                only: str | None, force: bool) -> list[dict]:
    write_text_atomic(run_dir / "config.toml", to_toml(cfg))
    state = _load_state(run_dir)
    rows: list[dict] = []
    previous = _stamp("input", found.digest())
    forced_from = STAGE_NAMES.index(from_stage) if from_stage else None
    for i, stage in enumerate(STAGES):
        why_not = applicable(stage.name, run_dir, found)
        if why_not:
            rows.append({"name": stage.name, "status": f"left out ({why_not})", "seconds": 0.0})
            continue
        stamp = _stamp(stage.name, stage_options(cfg, stage.name), previous, _version())
        previous = stamp
        owned = () if stage.name == "prepare" and found.keypoints is None else stage.owned
        wanted = (only is None or only == stage.name)
        if not wanted:
            rows.append({"name": stage.name, "status": "not asked", "seconds": 0.0})
            continue
        must = force or (forced_from is not None and i >= forced_from) or only == stage.name
        if not must and _is_current(stage, state.get(stage.name, {}), stamp, run_dir, found):
            rows.append({"name": stage.name, "status": "up to date", "seconds": 0.0})
            continue
        log.info("artraj run: stage %s", stage.name)
        t0 = time.perf_counter()
        state.pop(stage.name, None)
        _save_state(run_dir, state)
        if stage.name == "prepare":
            prepare(found, run_dir)
        else:
            code = call_stage(stage.name, cfg[stage.name], run_dir)
            if code:
                raise StageFailed(stage.name, f"exit {code} (its message is above); outputs of earlier stages "
                                              f"are kept in {run_dir}; fix it and run again to resume here", code)
        seconds = time.perf_counter() - t0
        state[stage.name] = {"stamp": stamp, "seconds": round(seconds, 3),
                             "owned": {o: _file_sha(run_dir / o) for o in owned}}
        _save_state(run_dir, state)
        record_stage(run_dir, stage.name, seconds)
        rows.append({"name": stage.name, "status": "ran", "seconds": seconds})
    return rows


def key_numbers(run_dir: Path) -> list[str]:
    """Summary lines: registered frames, reprojection errors, reconstructibility range."""
    import numpy as np

    from .formats import RunFolder

    out = []
    run_dir = Path(run_dir)
    run = RunFolder(run_dir)
    line = detector_summary(run_dir)
    if line:
        out.append(line)
    try:
        cams = json.loads(run.latest_cameras().read_text())
        n = len(cams["frames"])
        placed = sum(f["T_cam_world"] is not None for f in cams["frames"])
        out.append(f"cameras: {placed}/{n} frames placed, units {cams['units']}")
    except (OSError, KeyError, json.JSONDecodeError):
        pass
    line = focal_summary(run_dir)
    if line:
        out.append(line)
    try:
        d = json.loads((run_dir / "root.json").read_text())["diagnostics"]
        out.append(f"root: scale {d['scale']['value']:.4g} m per camera unit by {d['scale']['method']}, torso "
                   f"reprojection {d['reprojection_inlier_rms_px']:.2f} px without outliers "
                   f"({d['reprojection_rms_px']:.1f} px with)")
    except (OSError, KeyError, TypeError, json.JSONDecodeError):
        pass
    for path in (run.motion_limbs, run.motion):  # the limb result; the smoothed motion carries its diagnostics
        try:
            d = json.loads(path.read_text())["diagnostics"]
            limbs = d["limbs"]
            vals = limbs.values() if isinstance(limbs, dict) else limbs
            eta = [v["reconstructibility"] for v in vals if v.get("reconstructibility") is not None]
            rms = [v["reprojection_rms_px"] for v in vals if v.get("reprojection_rms_px") is not None]
            out.append(f"limbs: reconstructibility {min(eta):.3g} to {max(eta):.3g}, "
                       f"mean reprojection {np.mean(rms):.2f} px")
            break
        except (OSError, KeyError, TypeError, ValueError, json.JSONDecodeError):
            continue
    return out


def detector_summary(run_dir: Path) -> str | None:
    """What ``artraj detect`` found (keypoints2d.json's ``detector`` record), as one line; None if it did not run."""
    try:
        d = json.loads((Path(run_dir) / "keypoints2d.json").read_text()).get("detector")
        if not isinstance(d, dict):
            return None
        line = (f"detect: {d['backend']} ({d['model']}, person {d['person']}) found the person in "
                f"{d['frames_with_person']}/{d['frames']} frames")
        if d.get("frames_without_person"):
            line += f"; no person in frames {d['frames_without_person']}"
        if d.get("swaps_repaired") is not None:
            line += f"; left/right swaps repaired in {d['swaps_repaired']} frames"
        if d.get("jump_frames"):
            line += f"; the detector disagrees with itself (jumps) in frames {d['jump_frames']}"
        return line
    except (OSError, KeyError, TypeError, AttributeError, json.JSONDecodeError):
        return None


def focal_summary(run_dir: Path) -> str | None:
    """Where the focal length came from, when no intrinsics.json was given; None when it was given."""
    from .formats import RunFolder

    run_dir = Path(run_dir)
    if (run_dir / "intrinsics.json").is_file():
        return None
    try:
        cams = json.loads(RunFolder(run_dir).given_cameras().read_text())  # the camera stage's, with its diagnostics
        K = cams["intrinsics"]["K"]
        how = (cams.get("diagnostics") or {}).get("intrinsics")
        w, h = cams["intrinsics"]["width"], cams["intrinsics"]["height"]
    except (OSError, KeyError, TypeError, json.JSONDecodeError):
        return None
    f = float(K[0][0])
    if how == "estimated":
        return (f"focal length: no intrinsics.json, so estimated by structure from motion: {f:.0f} px "
                f"({f / max(w, h):.2f} x the longer side); give intrinsics.json if you know it")
    if how in ("prior", None):
        return (f"focal length: no intrinsics.json, so ASSUMED {f:.0f} px ({f / max(w, h):.2f} x the longer side, "
                f"about {2 * math.degrees(math.atan(w / 2 / f)):.0f} degrees across); a wrong focal length "
                f"scales depth: give intrinsics.json if you know it")
    return None
