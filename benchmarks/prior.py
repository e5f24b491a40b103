"""``python -m benchmarks prior``: the limb stage's branch choice tested on subjects it never saw.

Issue 19, items 3 and 5. The corpus (:mod:`artraj.pipeline.corpus`; ``--corpus DIR``, default
``$ARTRAJ_CORPUS``, else the shipped ``data_samples/mocap``, a smoke set only) is split by
subject:

- ``--split dev``: the development subjects :data:`DEV_SUBJECTS` (05: dance and a walk, as
  MotionBuilder BVH; 07: walks; 13: everyday actions and sports, ASF/AMC and Daz BVH; 55:
  dance, ASF/AMC; 131: walk and hop, the subject of the limb benchmark's own clips) are the
  test set and every other subject trains. The learned prior's settings were chosen with
  05, 07, 13 and 55 held out (docs/prior.md). Settings may be
  chosen on this split, and only on it.
- ``--split report`` (the reported figure): the other subjects in ``--folds`` K folds
  (default 4), round robin in order of subject number, the salsa partners 60 and 61 (the
  same sessions) always in one fold; each fold is tested with a prior trained on every
  subject not in it, the development subjects included.

Test scenes are built exactly as ``python -m benchmarks limbs`` builds them (``make_scene`` with
:class:`artraj.core.synthetic.SceneOptions`): :data:`WINDOW_FRAMES` frames at 30 fps, every camera
kind, 2 px noise, 5% missing, true torso, cameras and bone lengths. Each test clip gives one
window (centred), or two (at a third and two thirds) when it holds 450 frames or more; at
most ``windows_per_family`` windows per family and fold are kept, taken round robin over
the fold's subjects and spread over each subject's clips. Clips shorter than a window only
train.

Methods: ``none`` (the paper's method, ``--prior none``), ``anatomical`` (the current
default rules), ``learned`` (:class:`artraj.core.pose_prior.PosePrior` fitted on the fold's
training clips as `artraj prior build` fits them, ``default_options(PriorKind.LEARNED, pose_prior=...)``;
fitted once per training set in a worker, pickled to a temporary file that the scene workers
load once each; left out with a note when that module is not there) and the per-frame ``oracle`` (the candidate nearest the truth,
:func:`benchmarks.limbs.oracle`). Error: mean 3D error of the limb joints (head, elbows,
wrists, knees, ankles), mm.

How the figures are averaged: a family's figure is the mean over the folds that test it of
the fold's mean over that family's scenes; ``all`` is the mean of the family figures (each
family weighs the same, whatever its number of scenes); a camera group's figure is the mean
over families of the same fold-averaged figure restricted to the group. The limb
benchmark's own clips (:data:`benchmarks.limbs.DEFAULT_CLIPS`, subject 131, read from
``data_samples/mocap`` with that benchmark's seeds) are one row beside the table, with the
learned prior trained on every subject but the development ones: a reference, not the target.

    python -m benchmarks prior [--split dev|report] [--corpus DIR] [--folds 4] [--jobs 2]
                               [--methods none,anatomical,learned,oracle] [--windows-per-family N] [--quick]
"""

from __future__ import annotations

import functools
import importlib
import importlib.util
import os
import pickle
import tempfile
import time
import zlib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from artraj.core.limbs import default_options, reconstruct_limbs
from artraj.core.metrics import mpjpe
from artraj.core.priors import PriorKind
from artraj.core.skeleton import (
    JOINTS,
    LIMB_JOINTS,
    TORSO,
    Skeleton,
    bone_lengths_from_positions,
)
from artraj.core.synthetic import CameraKind, SceneOptions, make_scene
from artraj.core.tracks import Motion
from artraj.pipeline.corpus import FAMILIES, Clip, Corpus, load_corpus, subject_key
from artraj.pipeline.errors import InputError
from artraj.pipeline.mocap import load_mocap

from .limbs import CLIPS as SHIPPED_CLIPS
from .limbs import DEFAULT_CLIPS, oracle
from .output import Output
from .pool import default_jobs, pool_map
from .registry import Settings

#: development subjects: settings may be chosen on these (``--split dev``), never on the others
DEV_SUBJECTS = ("05", "07", "13", "55", "131")
#: subjects that always share a fold: the salsa partners, captured dancing together
SUBJECT_GROUPS = (("60", "61"),)
K_FOLDS = 4
WINDOW_FRAMES = 150
QUICK_FRAMES = 60
#: a clip this long gives two windows (at a third and two thirds), shorter ones one (centred)
TWO_WINDOWS_FRAMES = 450
#: windows kept per family and fold. The report split (4 folds: 46 windows, 184 scenes, and the
#: 8 of the benchmark clips) took 13 min on the 2 cores with none, anatomical and oracle (CPU s:
#: none 601, anatomical 119; the machine shared); learned costs about what anatomical does a
#: scene, plus its five fits (about 40 s each, two at a time)
WINDOWS_PER_FAMILY = 4
METHODS = ("none", "anatomical", "learned", "oracle")
CAMERA_GROUPS: dict[str, tuple[CameraKind, ...]] = {
    "moving": (CameraKind.ORBIT90, CameraKind.WALKBY),
    "stationary": (CameraKind.STATIONARY_NEAR, CameraKind.STATIONARY_FAR),
}
QUICK_KINDS = (CameraKind.STATIONARY_FAR, CameraKind.ORBIT90)
ENV_CORPUS = "ARTRAJ_CORPUS"
TITLE = "## 6. The learned prior, leave subjects out"


# ---- the split ---------------------------------------------------------------------------------


def subject_units(subjects: Sequence[str]) -> list[tuple[str, ...]]:
    """The subjects as units that go to one fold together (:data:`SUBJECT_GROUPS`), in order of
    their first subject's number."""
    have = set(subjects)
    units, grouped = [], set()
    for group in SUBJECT_GROUPS:
        members = tuple(s for s in group if s in have)
        if members:
            units.append(members)
            grouped |= set(members)
    units += [(s,) for s in have - grouped]
    return sorted(units, key=lambda u: subject_key(u[0]))


def fold_subjects(subjects: Sequence[str], k: int = K_FOLDS,
                  dev: Sequence[str] = DEV_SUBJECTS) -> list[tuple[str, ...]]:
    """The report split's test folds: the non-development subjects' units, round robin by number.

    Deterministic (depends on the set of subjects only) and subject-disjoint; with fewer units
    than ``k``, one fold per unit.
    """
    if k < 1:
        raise ValueError(f"k={k} but expected >= 1 folds")
    units = subject_units([s for s in subjects if s not in set(dev)])
    if not units:
        raise InputError(f"no subjects outside the development set {', '.join(dev)} to test on")
    k = min(k, len(units))
    folds = [[] for _ in range(k)]
    for i, unit in enumerate(units):
        folds[i % k] += unit
    return [tuple(sorted(f, key=subject_key)) for f in folds]


@dataclass(frozen=True)
class Fold:
    """Test subjects and the subjects whose clips train the prior."""

    name: str
    test: tuple[str, ...]
    train: tuple[str, ...]


def make_folds(subjects: Sequence[str], split: str, k: int = K_FOLDS) -> list[Fold]:
    """The folds of ``split`` ("dev" or "report") over the corpus's subjects."""
    subjects = sorted(set(subjects), key=subject_key)
    if split == "dev":
        test = tuple(s for s in subjects if s in DEV_SUBJECTS)
        if not test:
            raise InputError(f"the corpus has none of the development subjects {', '.join(DEV_SUBJECTS)}")
        return [Fold("dev", test, tuple(s for s in subjects if s not in test))]
    if split == "report":
        out = []
        for i, test in enumerate(fold_subjects(subjects, k)):
            out.append(Fold(f"fold {i + 1}", test, tuple(s for s in subjects if s not in test)))
        return out
    raise ValueError(f"split={split!r} but expected 'dev' or 'report'")


# ---- test windows ------------------------------------------------------------------------------


def window_starts(n_frames: int, frames: int = WINDOW_FRAMES) -> list[int]:
    """Start frames of a clip's test windows (none if the clip is shorter than one)."""
    if n_frames < frames:
        return []
    if n_frames >= max(TWO_WINDOWS_FRAMES, 2 * frames):
        return [int(round(n_frames * q - frames / 2)) for q in (1 / 3, 2 / 3)]
    return [(n_frames - frames) // 2]


def _spread(n: int) -> list[int]:
    """0..n-1 in an order whose first picks spread over the range: 0, n/2, n/4, 3n/4, ...
    (the base-2 van der Corput sequence scaled to n, repeats skipped)."""
    order, seen, k = [], set(), 0
    while len(order) < n:
        x, denom, i = 0.0, 1.0, k
        while i:
            denom *= 2
            x += (i & 1) / denom
            i >>= 1
        j = int(x * n)
        if j not in seen:
            seen.add(j)
            order.append(j)
        k += 1
    return order


@dataclass(frozen=True)
class Window:
    clip: str
    subject: str
    family: str
    start: int


def select_windows(clips: Sequence[Clip], frames: int, cap: int | None) -> list[Window]:
    """Test windows of ``clips`` (one fold's), at most ``cap`` per family (None: all).

    Per family: round robin over subjects (by number); within a subject its windows (clips by
    trial, each clip's first window before any second one) in :func:`_spread` order.
    """
    out = []
    for family in sorted({c.family for c in clips}, key=_family_order):
        queues = []
        for subject in sorted({c.subject for c in clips if c.family == family}, key=subject_key):
            mine = sorted((c for c in clips if c.family == family and c.subject == subject), key=lambda c: c.trial)
            queue = []
            for k in range(2):  # every clip's first window, spread over the clips, then second ones
                wins = [(c, starts[k]) for c in mine if len(starts := window_starts(c.n_frames, frames)) > k]
                queue += [Window(wins[i][0].name, subject, family, wins[i][1]) for i in _spread(len(wins))]
            queues.append(queue)
        picked: list[Window] = []
        while any(queues) and (cap is None or len(picked) < cap):
            for q in queues:
                if q and (cap is None or len(picked) < cap):
                    picked.append(q.pop(0))
        out += picked
    return out


def _family_order(family: str) -> tuple[int, str]:
    return (FAMILIES.index(family) if family in FAMILIES else len(FAMILIES), family)


# ---- one scene ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class ScenePoint:
    """One scene to reconstruct: a window of motion, a camera kind, a seed, the methods."""

    fold: str
    family: str
    clip: str
    start: int  # the window's first frame in the clip, at 30 fps
    kind: CameraKind
    positions_world: np.ndarray  # the motion the scene is cut from, (F, 15, 3) m
    fps: float
    frames: int
    start_frame: int  # make_scene's, in positions_world (0 when it holds the window alone)
    seed: int | tuple[int, ...]
    methods: tuple[str, ...]
    prior_path: str | None  # pickled PosePrior for "learned"
    learned_options: tuple[tuple[str, object], ...] = ()  # LimbOptions fields for "learned" (--learned-option)


@functools.lru_cache(maxsize=8)
def _load_prior(path: str):
    with open(path, "rb") as f:
        return pickle.load(f)


def parse_learned_options(items: Sequence[str]) -> tuple[tuple[str, object], ...]:
    """``KEY=VALUE`` strings (``--learned-option``) as LimbOptions fields: a number where it is one."""
    from artraj.core.limbs import LimbOptions

    names = set(LimbOptions.__dataclass_fields__)
    out = []
    for item in items:
        key, sep, value = item.partition("=")
        key = key.strip().replace("-", "_")
        if not sep or key not in names:
            raise InputError(f"--learned-option {item!r}: expected FIELD=VALUE, FIELD a LimbOptions field")
        try:
            out.append((key, float(value)))
        except ValueError:
            out.append((key, value.strip()))
    return tuple(out)


def _options(method: str, prior_path: str | None, learned_options: tuple = ()):
    if method == "none":
        return default_options(PriorKind.NONE)
    if method == "anatomical":
        return default_options(PriorKind.ANATOMICAL)
    if method == "learned":
        return default_options(PriorKind("learned"), pose_prior=_load_prior(prior_path), **dict(learned_options))
    raise ValueError(f"method={method!r} but expected one of {', '.join(METHODS)}")


def scene_of(p: ScenePoint):
    """One point's scene, its true joints and bone lengths, the skeleton and the true torso."""
    rng = np.random.default_rng(p.seed)
    scene = make_scene(Motion(p.positions_world, p.fps), rng,
                       SceneOptions(camera=p.kind, n_frames=p.frames, start_frame=p.start_frame))
    truth = scene.motion.positions_world
    lengths = bone_lengths_from_positions(truth)
    return scene, truth, lengths, Skeleton(lengths_m=lengths), scene.motion.subset(TORSO)


def run_point(p: ScenePoint) -> dict:
    """Mean limb error (mm) and CPU seconds of every method on one scene."""
    scene, truth, lengths, skel, root = scene_of(p)
    li = [JOINTS.index(j) for j in LIMB_JOINTS]
    errors, seconds = {}, {}
    for method in p.methods:
        t0 = time.process_time()
        if method == "oracle":
            errors[method] = 1000 * float(np.nanmean(oracle(scene, lengths)[:, li]))
        else:
            est, _ = reconstruct_limbs(scene.cameras, scene.keypoints, root, skel, _options(method, p.prior_path, p.learned_options))
            errors[method] = 1000 * mpjpe(est.positions_world, truth, li)
        seconds[method] = time.process_time() - t0
    return {"fold": p.fold, "family": p.family, "clip": p.clip, "start": p.start, "kind": p.kind.value,
            "errors": errors, "seconds": seconds}


def _seed(seed: int, clip: str, start: int, kind: CameraKind) -> tuple[int, ...]:
    return (seed, zlib.crc32(clip.encode()), start, list(CameraKind).index(kind))


# ---- the learned prior -------------------------------------------------------------------------


def learned_status() -> str | None:
    """None when the learned prior can be used, else why not."""
    if importlib.util.find_spec("artraj.core.pose_prior") is None:
        return "artraj.core.pose_prior is not there yet"
    if "learned" not in {k.value for k in PriorKind}:
        return "PriorKind has no LEARNED yet"
    module = importlib.import_module("artraj.core.pose_prior")
    if not hasattr(module, "PosePrior") or not hasattr(module.PosePrior, "fit"):
        return "artraj.core.pose_prior has no PosePrior.fit yet"
    return None


def fit_prior(clips: Sequence[Clip]):
    """A PosePrior fitted on ``clips``' positions as ``artraj prior build`` fits it (one frame in
    :data:`artraj.pipeline.prior.DEFAULT_STEP`)."""
    from artraj.core.pose_prior import PosePrior
    from artraj.pipeline.prior import DEFAULT_STEP

    return PosePrior.fit([c.positions_world[::DEFAULT_STEP] for c in clips])


# ---- the run -----------------------------------------------------------------------------------


def _corpus_dir(corpus: str | Path | None) -> tuple[Path, str | None]:
    if corpus is not None:
        return Path(corpus), None
    env = os.environ.get(ENV_CORPUS)
    if env:
        return Path(env), None
    return SHIPPED_CLIPS, (f"no corpus given (--corpus or ${ENV_CORPUS}): the shipped clips of data_samples/mocap, "
                           f"a smoke set only (three subjects, no dance), not a measurement")


def measure(quick: bool = False, seed: int = 0, *, corpus: str | Path | None = None, split: str | None = None,
            folds: int = K_FOLDS, jobs: int | None = None, methods: Sequence[str] | None = None,
            windows_per_family: int | None = None, cache_dir: str | Path | None = None,
            learned_options: Sequence[str] = ()) -> dict:
    """The benchmark's records (module docstring): every scene's errors, with the split, folds,
    windows, prior fits and corpus they came from (JSON-serialisable; :func:`render` draws the tables).

    ``quick``: the first fold only, one 60-frame window, two cameras (stationary_far, orbit90),
    no benchmark-clips row; the split defaults to ``dev`` then (on the shipped clips: test 131,
    train 01 and 02), else to ``report``.
    """
    t_start = time.perf_counter()
    root, note = _corpus_dir(corpus)
    split = split or ("dev" if quick else "report")
    jobs = default_jobs() if jobs is None else jobs
    methods = tuple(methods or METHODS)
    bad = [m for m in methods if m not in METHODS]
    if bad:
        raise ValueError(f"methods {bad} but expected some of {', '.join(METHODS)}")
    notes = [note] if note else []
    learned_opts = parse_learned_options(learned_options)
    if learned_opts and "learned" in methods:
        notes.append("learned with " + ", ".join(f"{k}={v}" for k, v in learned_opts))
    if "learned" in methods:
        why = learned_status()
        if why:
            notes.append(f"learned prior left out: {why}")
            methods = tuple(m for m in methods if m != "learned")
    data = load_corpus(root, cache_dir=cache_dir)
    if not data.clips:
        raise InputError(f"corpus {root}: no clip could be loaded ({len(data.failures)} failed)")
    fold_list = make_folds(data.subjects(), split, folds)
    if quick:
        fold_list = fold_list[:1]
    frames = QUICK_FRAMES if quick else WINDOW_FRAMES
    kinds = QUICK_KINDS if quick else tuple(CameraKind)
    cap = 1 if quick else (WINDOWS_PER_FAMILY if windows_per_family is None else windows_per_family)
    by_name = {c.name: c for c in data.clips}
    windows = {}
    for fold in fold_list:
        wins = select_windows([c for c in data.clips if c.subject in fold.test], frames, cap)
        windows[fold.name] = wins[:1] if quick else wins
    # the training set of each fold, and of the benchmark clips' row (every non-development subject)
    trains = {fold.name: fold.train for fold in fold_list}
    if not quick:
        trains[BENCH_ROW] = tuple(s for s in data.subjects() if s not in DEV_SUBJECTS)
    with tempfile.TemporaryDirectory(prefix="artraj-bench-prior-") as tmp:
        fits = _fit_priors(data, trains, Path(tmp), jobs) if "learned" in methods else {}
        points = []
        for fold in fold_list:
            prior_path = fits[fold.name]["path"] if fits else None
            for w in windows[fold.name]:
                X = by_name[w.clip].positions_world[w.start:w.start + frames]
                for kind in kinds:
                    points.append(ScenePoint(fold.name, w.family, w.clip, w.start, kind, X, data.fps, frames, 0,
                                             _seed(seed, w.clip, w.start, kind), methods, prior_path, learned_opts))
        bench_points = [] if quick else _benchmark_points(methods, seed, fits[BENCH_ROW]["path"] if fits else None,
                                                          learned_opts)
        records = pool_map(run_point, points + bench_points, jobs, cost=lambda p: p.frames * len(p.methods))
    corpus_records, bench_records = records[:len(points)], records[len(points):]
    wall = time.perf_counter() - t_start
    return {
        "split": split, "quick": quick, "seed": seed, "jobs": jobs, "frames": frames, "cap": cap,
        "kinds": [k.value for k in kinds], "methods": list(methods), "notes": notes, "wall_s": wall,
        "corpus": {"root": str(data.root), "summary": data.summary(), "fps": data.fps,
                   "failures": [list(f) for f in data.failures], "n_clips": len(data.clips),
                   "trials": {s: [c.trial for c in data.clips if c.subject == s] for s in data.subjects()}},
        "folds": [{"name": f.name, "test": list(f.test)} for f in fold_list],
        "windows": {name: [f"{w.clip}@{w.start}" for w in ws] for name, ws in windows.items()},
        "fits": {name: {k: v for k, v in fit.items() if k != "path"} | {"prior": Path(fit["path"]).name}
                 for name, fit in fits.items()},
        "records": corpus_records, "bench": bench_records,
    }


def add_arguments(p) -> None:
    p.add_argument("--corpus", type=Path, default=None,
                   help=f"the motion-capture corpus (default ${ENV_CORPUS}, else the shipped clips, a smoke set)")
    p.add_argument("--split", choices=["dev", "report"], default=None,
                   help="the development subjects, or the folds over the others (default report; dev with --quick)")
    p.add_argument("--folds", type=int, default=K_FOLDS, help=f"folds of the report split (default {K_FOLDS})")
    p.add_argument("--methods", default=",".join(METHODS), help="comma-separated, of " + ", ".join(METHODS))
    p.add_argument("--windows-per-family", type=int, default=None,
                   help=f"windows per family and fold (default {WINDOWS_PER_FAMILY})")
    p.add_argument("--cache-dir", type=Path, default=None, help="the corpus's cache of loaded clips")
    p.add_argument("--learned-option", action="append", default=[], metavar="FIELD=VALUE",
                   help="a LimbOptions field for the learned method, e.g. pair_prior=two-pass (repeatable)")


def command_options(settings: Settings) -> list[str]:
    o = settings.options
    out = [f"--split {o['split']}"] if o.get("split") else []
    if o.get("folds", K_FOLDS) != K_FOLDS:
        out.append(f"--folds {o['folds']}")
    if o.get("methods", ",".join(METHODS)) != ",".join(METHODS):
        out.append(f"--methods {o['methods']}")
    if o.get("windows_per_family") is not None:
        out.append(f"--windows-per-family {o['windows_per_family']}")
    out += [f"--learned-option {x}" for x in o.get("learned_option") or []]
    return out


def compute(settings: Settings, out: Output) -> dict:
    o = settings.options
    return measure(settings.quick, settings.seed, corpus=o.get("corpus"), split=o.get("split"),
                   folds=o.get("folds", K_FOLDS), jobs=settings.jobs,
                   methods=[m for m in o.get("methods", ",".join(METHODS)).split(",") if m],
                   windows_per_family=o.get("windows_per_family"), cache_dir=o.get("cache_dir"),
                   learned_options=o.get("learned_option") or ())


BENCH_ROW = "benchmark clips"


@dataclass(frozen=True)
class FitJob:
    """Fit a prior on some subjects of a (cached) corpus and pickle it to ``path``."""

    root: Path
    cache_dir: Path
    fps: float
    train: tuple[str, ...]
    path: Path


def run_fit(job: FitJob) -> dict:
    """Worker: load the training clips (from the cache), fit, pickle; what it fitted on."""
    data = load_corpus(job.root, fps=job.fps, cache_dir=job.cache_dir, subjects=set(job.train))
    t0 = time.perf_counter()
    prior = fit_prior(data.clips)
    seconds = time.perf_counter() - t0
    job.path.write_bytes(pickle.dumps(prior))
    return {"path": str(job.path), "seconds": seconds, "clips": len(data.clips),
            "frames": sum(c.n_frames for c in data.clips), "bytes": job.path.stat().st_size}


def _fit_priors(data: Corpus, trains: dict[str, tuple[str, ...]], tmp: Path, jobs: int) -> dict[str, dict]:
    """name -> fit record (with ``path``), one fit per distinct training set, on ``jobs`` processes."""
    distinct = sorted({tuple(sorted(t, key=subject_key)) for t in trains.values()})
    fit_jobs = [FitJob(data.root, data.cache_dir, data.fps, t, tmp / f"prior{i}.pkl") for i, t in enumerate(distinct)]
    done = dict(zip(distinct, pool_map(run_fit, fit_jobs, jobs)))
    return {name: done[tuple(sorted(t, key=subject_key))] for name, t in trains.items()}


def _benchmark_points(methods: tuple[str, ...], seed: int, prior_path: str | None,
                      learned_options: tuple = ()) -> list[ScenePoint]:
    """The limb benchmark's own scenes (its clips, windows and seed), as ``python -m benchmarks limbs``."""
    out = []
    for clip, start in DEFAULT_CLIPS:
        motion = load_mocap(SHIPPED_CLIPS / clip)
        for kind in CameraKind:
            out.append(ScenePoint(BENCH_ROW, "benchmark", clip, start, kind, motion.positions_world,
                                  motion.fps, WINDOW_FRAMES, start, seed, methods, prior_path, learned_options))
    return out


# ---- the tables --------------------------------------------------------------------------------


def _fold_mean(records: list[dict], method: str, keep) -> float:
    per_fold = {}
    for r in records:
        if keep(r):
            per_fold.setdefault(r["fold"], []).append(r["errors"][method])
    return float(np.mean([np.mean(v) for v in per_fold.values()])) if per_fold else float("nan")


def _group_of(kind: str) -> str:
    return next(g for g, kinds in CAMERA_GROUPS.items() if CameraKind(kind) in kinds)


def figures(records: list[dict], methods: Sequence[str]) -> dict[str, dict[str, float]]:
    """row -> method -> mm: each family, ``all``, each camera group and kind (module docstring)."""
    families = sorted({r["family"] for r in records}, key=_family_order)
    out: dict[str, dict[str, float]] = {}
    for m in methods:
        fam = {f: _fold_mean(records, m, lambda r, f=f: r["family"] == f) for f in families}
        for f, v in fam.items():
            out.setdefault(f, {})[m] = v
        out.setdefault("all", {})[m] = float(np.mean(list(fam.values())))
        for label, test in [(g, lambda r, g=g: _group_of(r["kind"]) == g) for g in CAMERA_GROUPS] + \
                [(k.value, lambda r, k=k: r["kind"] == k.value) for k in CameraKind]:
            vals = [_fold_mean(records, m, lambda r, f=f, test=test: r["family"] == f and test(r)) for f in families]
            vals = [v for v in vals if np.isfinite(v)]
            out.setdefault(label, {})[m] = float(np.mean(vals)) if vals else float("nan")
    return out


def _cell(v: float) -> str:
    return f"{v:.1f}" if np.isfinite(v) else "-"


def render(data: dict, command: str, out: Output | None = None) -> str:
    """The Markdown report from :func:`measure`'s records."""
    records, bench, methods = data["records"], data["bench"], tuple(data["methods"])
    fits, corpus, jobs = data["fits"], data["corpus"], data["jobs"]
    kinds = [CameraKind(k) for k in data["kinds"]]
    fig = figures(records, methods)
    families = [f for f in sorted({r["family"] for r in records}, key=_family_order)]
    scenes = {f: sum(r["family"] == f for r in records) for f in families}
    lines = [TITLE, "", f"Command: `{command}` with `{ENV_CORPUS}` set to the corpus (seed {data['seed']}).", ""]
    lines += [f"Corpus `{corpus['root']}`: {corpus['summary']}."]
    lines += [f"Note: {n}." for n in data["notes"]]
    cap = data["cap"]
    lines += ["", f"{data['frames']} frames at {corpus['fps']:g} fps, cameras {', '.join(k.value for k in kinds)}, "
              f"2 px noise, 5% missing, true torso, cameras and bone lengths; at most {cap} window"
              f"{'s' if cap != 1 else ''} per family and fold. "
              f"Mean limb error (head, elbows, wrists, knees, ankles), mm; a family's figure is the mean over the folds "
              f"that test it, `all` the mean of the families.", ""]
    heads = " | ".join(f"{m} mm" for m in methods)
    lines += [f"| family | {heads} | scenes |", "|---|" + "---|" * len(methods) + "---|"]
    for f in families + ["all"]:
        n = scenes[f] if f in scenes else len(records)
        label = f"**{f}**" if f == "all" else f
        lines.append(f"| {label} | " + " | ".join(_cell(fig[f][m]) for m in methods) + f" | {n} |")
    if bench:
        lines.append("| limb benchmark's own clips (131_01, 131_03; reference, not the target) | "
                     + " | ".join(_cell(np.mean([r["errors"][m] for r in bench])) for m in methods)
                     + f" | {len(bench)} |")
    lines += ["", "By camera (families weighted equally):", "",
              f"| camera | {heads} |", "|---|" + "---|" * len(methods)]
    for g, ks in CAMERA_GROUPS.items():
        lines.append(f"| **{g}** | " + " | ".join(_cell(fig[g][m]) for m in methods) + " |")
        for k in ks:
            if k in kinds:
                lines.append(f"| {k.value} | " + " | ".join(_cell(fig[k.value][m]) for m in methods) + " |")
    if "oracle" in methods:
        others = [m for m in methods if m != "oracle"]
        lines += ["", "Gap to the per-frame oracle, mm (method minus oracle):", "",
                  "| family | " + " | ".join(others) + " |", "|---|" + "---|" * len(others)]
        for f in families + ["all", *CAMERA_GROUPS]:
            lines.append(f"| {f} | " + " | ".join(_cell(fig[f][m] - fig[f]["oracle"]) for m in others) + " |")
    lines += ["", "Folds:", "", f"| fold | test subjects | scenes | {heads} | prior fit s |",
              "|---|---|---|" + "---|" * len(methods) + "---|"]
    for fold in data["folds"]:
        rs = [r for r in records if r["fold"] == fold["name"]]
        means = " | ".join(_cell(np.mean([r["errors"][m] for r in rs]) if rs else np.nan) for m in methods)
        fit = fits.get(fold["name"])
        lines.append(f"| {fold['name']} | {' '.join(fold['test'])} | {len(rs)} | {means} | "
                     f"{_cell(fit['seconds']) if fit else '-'} |")
    cpu = {m: sum(r["seconds"][m] for r in records + bench) for m in methods}
    lines += ["", f"Time: {data['wall_s']:.0f} s wall on {jobs} worker process{'es' if jobs > 1 else ''} "
              f"({len(records) + len(bench)} scenes); CPU s per method: "
              + ", ".join(f"{m} {cpu[m]:.0f}" for m in methods) + "."]
    for prior in dict.fromkeys(f["prior"] for f in fits.values()):
        names = [n for n, f in fits.items() if f["prior"] == prior]
        fit = fits[names[0]]
        lines.append(f"Prior of {', '.join(names)}: {fit['clips']} clips, {fit['frames']} frames, fitted in "
                     f"{fit['seconds']:.1f} s, {fit['bytes'] / 1e6:.2f} MB pickled.")
    if corpus["failures"]:
        lines += ["", f"Files that failed to load ({len(corpus['failures'])}):"]
        lines += [f"- `{f}`: {e}" for f, e in corpus["failures"]]
    lines += ["", "Test windows (clip@start frame):"]
    for fold in data["folds"]:
        lines.append(f"- {fold['name']}: " + ", ".join(data["windows"][fold["name"]]))
    lines += ["", f"Clips used ({corpus['n_clips']}), by subject:"]
    for subject, trials in corpus["trials"].items():
        lines.append(f"- {subject}: " + " ".join(trials))
    lines += ["", _discussion(fig, families, methods), ""]
    return "\n".join(lines)


def _discussion(fig: dict[str, dict[str, float]], families: list[str], methods: Sequence[str]) -> str:
    """What the table shows and where the learned prior falls short of the oracle."""
    parts = ["**What it shows.** The limb stage's branch choice on CMU subjects that neither the learned prior "
             "nor any setting was chosen on, with the true torso and cameras: the paper's method, the hand-set "
             "rules, the learned prior and the per-frame oracle side by side."]
    if "learned" in methods and "oracle" in methods:
        gaps = {f: fig[f]["learned"] - fig[f]["oracle"] for f in families}
        parts.append("**Where it fails.** Families more than 12 mm above the oracle: "
                     + (", ".join(f"{f} ({g:.1f} mm)" for f, g in gaps.items() if g > 12) or "none")
                     + ". The corpus lacks real acrobatics (flips, cartwheels): that family is subject 01's "
                     "playground clips alone.")
    else:
        parts.append("**Where it fails.** The learned column is missing (see the note above).")
    return " ".join(parts)
