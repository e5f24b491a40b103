"""``artraj prior build CORPUS --out PRIOR``: the learned pose prior, from a CMU motion-capture corpus.

The prior (:mod:`artraj.core.pose_prior`) is a small data file; the one artraj ships,
``artraj/core/data/pose_prior.npz``, is what ``artraj limbs --prior learned`` (the
default) uses, and this command rebuilds it (docs/prior.md says from what).
The corpus itself stays out of git: a folder of CMU clips, BVH or ASF/AMC,
with or without an ``index.tsv`` (:mod:`artraj.pipeline.corpus`).

File format: a NumPy ``.npz`` holding the lattices and tables as arrays and a
JSON header (``format``, the fitting settings, and the training clips and
subjects) as bytes. :func:`load_prior` refuses a file that is missing,
unreadable, of another format or version, or inconsistent, naming it.

    artraj prior build CORPUS --out PRIOR.npz [--fps 30] [--step 3] [--exclude-subjects 05,55]
    artraj prior show [PRIOR.npz]
"""

from __future__ import annotations

import argparse
import functools
import io
import json
import logging
import os
from pathlib import Path

HELP = "build (or show) the learned pose prior from a CMU motion-capture corpus"
log = logging.getLogger(__name__)

#: the prior shipped in the package, used by default
DEFAULT_PRIOR = Path(__file__).resolve().parents[1] / "core" / "data" / "pose_prior.npz"
#: frames kept per clip when fitting: every 3rd at 30 fps (near-duplicates add nothing)
DEFAULT_STEP = 3


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    b = sub.add_parser("build", help="fit the prior to a corpus folder")
    b.add_argument("corpus", type=Path, metavar="CORPUS", help="folder of CMU clips (BVH, ASF/AMC), optionally with index.tsv")
    b.add_argument("--out", type=Path, required=True, metavar="PRIOR", help="the .npz file to write")
    b.add_argument("--fps", type=float, default=30.0, help="frame rate the clips are resampled to (default 30)")
    b.add_argument("--step", type=int, default=DEFAULT_STEP, help="keep every N-th frame of each clip (default 3)")
    b.add_argument("--exclude-subjects", default="", metavar="S1,S2",
                   help="subjects left out of the training (e.g. to test on them)")
    b.add_argument("--cache", type=Path, default=None, help="folder for the converted clips (default: in CORPUS)")
    b.add_argument("--joint-map", type=Path, default=None, metavar="FILE.json",
                   help="artraj15 joint -> rig joint, for a corpus of a rig the names do not tell (docs/mocap.md)")
    b.add_argument("--mocap-units", "--units", dest="mocap_units", default="auto",
                   choices=["auto", "m", "cm", "mm", "cmu", "inch"],
                   help="length unit of the corpus files (default: auto, from each skeleton's height)")
    s = sub.add_parser("show", help="print what a prior file was built from")
    s.add_argument("prior", type=Path, nargs="?", default=DEFAULT_PRIOR, metavar="PRIOR")


def save_prior(prior, path: str | os.PathLike[str]) -> Path:
    """Write ``prior`` (a :class:`artraj.core.pose_prior.PosePrior`) as a compressed .npz, atomically."""
    import numpy as np

    from .atomic import write_bytes_atomic

    header, arrays = prior.to_arrays()
    buf = io.BytesIO()
    np.savez_compressed(buf, header=np.frombuffer(json.dumps(header).encode(), dtype=np.uint8), **arrays)
    return write_bytes_atomic(path, buf.getvalue())


@functools.cache
def _load_cached(path: str, mtime_ns: int, size: int):
    import zipfile

    import numpy as np

    from artraj.core.pose_prior import PosePrior

    from .errors import InputError

    try:
        with np.load(path, allow_pickle=False) as z:
            header = json.loads(bytes(z["header"]).decode())
            arrays = {k: z[k] for k in z.files if k != "header"}
    except FileNotFoundError:
        raise InputError(f"{path}: prior file not found") from None
    except (OSError, KeyError, ValueError, zipfile.BadZipFile, json.JSONDecodeError, UnicodeDecodeError) as e:
        raise InputError(f"{path}: not a pose prior file ({e.__class__.__name__}: {e})") from None
    if not isinstance(header, dict):
        raise InputError(f"{path}: header: {type(header).__name__}, expected an object")
    try:
        return PosePrior.from_arrays(header, arrays)
    except ValueError as e:
        raise InputError(f"{path}: {e}") from None


def load_prior(path: str | os.PathLike[str] | None = None):
    """The prior in ``path`` (default: the shipped one); InputError naming the file if it is not one."""
    from .errors import InputError

    p = Path(path) if path is not None else DEFAULT_PRIOR
    try:
        st = p.stat()
    except FileNotFoundError:
        raise InputError(f"{p}: prior file not found" + (" (the package's own prior is missing: reinstall, or "
                                                          "build one with `artraj prior build`)"
                                                          if path is None else "")) from None
    return _load_cached(str(p), st.st_mtime_ns, st.st_size)


def build(corpus_dir: Path, *, fps: float = 30.0, step: int = DEFAULT_STEP, exclude: set[str] = frozenset(),
          cache_dir: Path | None = None, joint_map: Path | None = None, units: str = "auto", **fit):
    """Load the corpus (:func:`artraj.pipeline.corpus.load_corpus`) and fit the prior; returns (prior, corpus)."""
    from artraj.core.pose_prior import PosePrior

    from .corpus import load_corpus
    from .errors import InputError

    if step < 1:
        raise InputError(f"--step {step}: expected a positive integer")
    corpus = load_corpus(corpus_dir, fps=fps, cache_dir=cache_dir, joint_map=joint_map, units=units)
    clips = [c for c in corpus.clips if c.subject not in exclude]
    if not clips:
        raise InputError(f"{corpus_dir}: no clips to train on" + (f" after leaving out {sorted(exclude)}"
                                                                   if exclude else ""))
    source = {
        "corpus": str(Path(corpus_dir).name), "fps": fps, "step": step,
        "clips": [c.name for c in clips], "n_clips": len(clips),
        "subjects": sorted({c.subject for c in clips}, key=lambda s: (len(s), s)),
        "families": {f: sum(c.family == f for c in clips) for f in sorted({c.family for c in clips})},
        "frames": int(sum(c.n_frames for c in clips)), "excluded_subjects": sorted(exclude),
        "failed_files": len(corpus.failures),
    }
    prior = PosePrior.fit([c.positions_world[::step] for c in clips], source=source, **fit)
    return prior, corpus


def run(args: argparse.Namespace) -> int:
    if args.action == "show":
        prior = load_prior(args.prior)
        src, st = prior.source, prior.settings
        print(f"{args.prior}: {src.get('n_clips', '?')} clips from {len(src.get('subjects', []))} subjects "
              f"({src.get('frames', '?')} frames at {src.get('fps', '?')} fps, one in {src.get('step', '?')} "
              f"fitted); families {src.get('families', {})}")
        print(f"subjects: {', '.join(src.get('subjects', []))}")
        print(f"settings: {st}")
        return 0
    exclude = {s.strip() for s in args.exclude_subjects.split(",") if s.strip()}
    prior, corpus = build(args.corpus, fps=args.fps, step=args.step, exclude=exclude, cache_dir=args.cache,
                          joint_map=args.joint_map, units=args.mocap_units)
    out = save_prior(prior, args.out)
    log.info("prior: %s; trained on %d clips from %d subjects; wrote %s (%.1f MB)", corpus.summary(),
             prior.source["n_clips"], len(prior.source["subjects"]), out, out.stat().st_size / 1e6)
    return 0
