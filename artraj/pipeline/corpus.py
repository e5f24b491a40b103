"""A motion-capture corpus as artraj15 clips: for training and testing the pose prior.

A corpus is a directory of CMU clips (BVH or ASF/AMC), with or without an ``index.tsv``:

- With an index (as ``/work/cmu_corpus`` has; columns ``subject, trial, file, format, fps,
  description, family, primary``, tab-separated): its ``primary = 1`` motion rows, one file
  per clip. ``fps`` is CMU's capture rate, which overrides the file's header (the salsa
  clips 60_*, 61_* say 1/120 s but were captured at 60 fps; 16_01's and 16_02's say 30 but
  16_02 has the AMC's frame count at 120).
- Without one: every ``.bvh`` and ``.amc`` below the directory, the subject and trial the
  first ``NN_TT`` of the file name (``cmu131_01_walk_bvh11.bvh``: subject 131, trial 01),
  one file per clip (BVH before AMC), the frame rate from the file, the description the
  rest of the name, and the family from it by :data:`FAMILY_RULES`.

Each clip is read by :func:`artraj.pipeline.mocap.load_mocap` (metres, Y-up, the converters' added
T-pose frame 0 dropped) and resampled to ``fps`` (default 30) by linear interpolation in
time. The arrays are cached, one ``.npz`` per clip, under ``cache_dir`` (default
``CORPUS/.artraj-cache``, or a user cache folder when the corpus is inside this repository
or not writable); a cached clip is used while its file, the frame rate and the readers'
source are unchanged, so a second load takes seconds. A file that fails to load is skipped
with a warning naming it and counted in :attr:`Corpus.failures`.
"""

from __future__ import annotations

import csv
import hashlib
import io
import logging
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from artraj.core.skeleton import JOINTS
from artraj.core.synthetic import resample

from .atomic import write_bytes_atomic
from .errors import InputError
from .mocap import load_mocap, read_joint_map

log = logging.getLogger(__name__)

REPO = Path(__file__).resolve().parents[2]
FAMILIES = ("locomotion", "dance", "sports_martial", "acrobatics", "everyday")
#: bumped when the conversion changes in a way the readers' source digest would not show
CACHE_VERSION = 1

#: family of a clip from its description, first match wins (the corpus's own rules,
#: /work/cmu_corpus/build_corpus.py); used when there is no index
FAMILY_RULES: tuple[tuple[str, str], ...] = (
    ("dance", r"danc|salsa|ballet|pirouette|arabesque|\bjete|glissade|rond de jambe|charleston|lindy|lambada|"
              r"waltz|tango|moonwalk|ballerina|cou-de-pied|\bcoupe|\bretire\b|\bpointe"),
    ("acrobatics", r"cartwheel|flip|somersault|summersult|handstand|hand spring|acrobat|gymnast|breakdance|"
                   r"tumbl|balance beam|helicopter|playground|hang on ropes"),
    ("sports_martial", r"\bbox|punch|kick|karate|martial|tai chi|sword|basketball|dribble|soccer|football|golf|"
                       r"baseball|frisbee|swim|\bstroke|\bthrow|\bcatch|strike|jumping jacks|squat|\bstretch|yoga|"
                       r"bassai|empi|gedanbarai|heian|mawashigeri|oiduki|syutouuke|yokogeri"),
    ("everyday", r"\bsit\b|\bsits\b|stand up|drink|soda|\bwash|sweep|\bmop\b|laugh|\bwave|traffic|reach|\bbend|"
                 r"\blift|scoop|pick up|carry|\bpush|\bpull|\beat|\bopen|ladder|climb|grab|tiptoe|hand signal|"
                 r"paint|fidget|chin|shake hands|gestur|conversation|\blean"),
    ("locomotion", r"walk|\brun|\bjog|jump|\bhop|leap|stride|march|navigate|veer|turn|\bstep|stair|skip|limp|"
                   r"creep|wander|\bstop"),
)
INDEX_COLUMNS = ("subject", "trial", "file", "format", "fps", "description", "family", "primary")


def family_of(description: str) -> str:
    """The family of a description by :data:`FAMILY_RULES`, or "other"."""
    text = description.lower()
    for family, rx in FAMILY_RULES:
        if re.search(rx, text):
            return family
    return "other"


@dataclass(frozen=True)
class ClipSpec:
    """One clip of a corpus before loading; ``file`` relative to the corpus root."""

    subject: str
    trial: str
    file: str
    family: str
    description: str
    fps: float | None  # the capture rate to read the file at; None: the file's own

    @property
    def name(self) -> str:
        return f"{self.subject}_{self.trial}"


@dataclass(frozen=True)
class Clip:
    """A loaded clip: artraj15 positions (F, 15, 3) in metres, Y up, at ``fps``."""

    subject: str
    trial: str
    family: str
    description: str
    file: str
    positions_world: np.ndarray
    fps: float

    def __post_init__(self) -> None:
        X = np.asarray(self.positions_world, dtype=float)
        if X.ndim != 3 or X.shape[1:] != (len(JOINTS), 3):
            raise ValueError(f"{X.shape=} but expected (F, {len(JOINTS)}, 3)")
        object.__setattr__(self, "positions_world", X)

    @property
    def name(self) -> str:
        return f"{self.subject}_{self.trial}"

    @property
    def n_frames(self) -> int:
        return int(self.positions_world.shape[0])


@dataclass(frozen=True)
class Corpus:
    """The loaded clips of a corpus directory, and the files that failed (file, error)."""

    root: Path
    fps: float
    clips: tuple[Clip, ...]
    failures: tuple[tuple[str, str], ...]
    cache_dir: Path
    from_cache: int
    indexed: bool

    def names(self) -> list[str]:
        """The clips used, ``subject_trial``, in corpus order."""
        return [c.name for c in self.clips]

    def subjects(self) -> list[str]:
        """Subjects, sorted by number."""
        return sorted({c.subject for c in self.clips}, key=subject_key)

    def summary(self) -> str:
        minutes = sum(c.n_frames for c in self.clips) / self.fps / 60
        return (f"{len(self.clips)} clips from {len(self.subjects())} subjects ({minutes:.1f} min at {self.fps:g} fps), "
                f"{len(self.failures)} failed to load, {self.from_cache} from the cache")


def subject_key(subject: str) -> tuple[int, str]:
    """Sort key of a subject id: by number ("2" < "10" < "131"), then by text."""
    m = re.match(r"\d+", subject)
    return (int(m.group()) if m else 1 << 30, subject)


def _read_index(root: Path) -> list[ClipSpec]:
    path = root / "index.tsv"
    with open(path, newline="", encoding="utf-8") as f:
        reader = csv.DictReader(f, delimiter="\t")
        missing = [c for c in INDEX_COLUMNS if c not in (reader.fieldnames or [])]
        if missing:
            raise InputError(f"{path}: no column {', '.join(missing)}; expected tab-separated columns "
                             f"{', '.join(INDEX_COLUMNS)}")
        rows = list(reader)
    specs, seen = [], {}
    for line, r in enumerate(rows, start=2):
        if r["format"] not in ("bvh", "amc") or r["primary"].strip() != "1":
            continue
        try:
            fps = float(r["fps"]) if r["fps"].strip() else None
        except ValueError:
            raise InputError(f"{path}:{line}: fps {r['fps']!r} but expected a frame rate") from None
        if fps is not None and not fps > 0:
            raise InputError(f"{path}:{line}: fps {fps} but expected a positive frame rate")
        spec = ClipSpec(r["subject"].strip(), r["trial"].strip(), r["file"].strip(), r["family"].strip() or "other",
                        r["description"].strip(), fps)
        if spec.name in seen:
            raise InputError(f"{path}:{line}: clip {spec.name} has a second primary row (first on line {seen[spec.name]})")
        seen[spec.name] = line
        specs.append(spec)
    return specs


_NAME = re.compile(r"(\d+)_(\d+)")


def _scan(root: Path) -> list[ClipSpec]:
    """One spec per NN_TT among the .bvh/.amc files below ``root`` (BVH first, then by path)."""
    files = sorted((p for p in root.rglob("*") if p.is_file() and p.suffix.lower() in (".bvh", ".amc")),
                   key=lambda p: (p.suffix.lower() != ".bvh", str(p)))
    specs: dict[str, ClipSpec] = {}
    for p in files:
        m = _NAME.search(p.stem)
        if m is None:
            log.warning("%s: no subject_trial (NN_TT) in the file name; skipped", p)
            continue
        subject, trial = f"{int(m.group(1)):02d}", m.group(2)
        description = re.sub(r"[_\s]+", " ", p.stem[m.end():]).strip()
        spec = ClipSpec(subject, trial, str(p.relative_to(root)), family_of(description), description, None)
        specs.setdefault(spec.name, spec)
    return sorted(specs.values(), key=lambda s: (subject_key(s.subject), s.trial))


def clip_specs(root: str | Path) -> list[ClipSpec]:
    """The clips of a corpus directory: from its ``index.tsv``, else by scanning (module docstring)."""
    root = Path(root)
    if not root.is_dir():
        raise InputError(f"corpus {root}: not a directory")
    return _read_index(root) if (root / "index.tsv").is_file() else _scan(root)


def _inside(path: Path, folder: Path) -> bool:
    try:
        path.resolve().relative_to(folder.resolve())
        return True
    except ValueError:
        return False


def default_cache_dir(root: str | Path) -> Path:
    """``CORPUS/.artraj-cache`` if the corpus is writable and outside this repository, else
    ``$XDG_CACHE_HOME/artraj/corpus/<digest of the corpus path>`` (``~/.cache`` by default)."""
    root = Path(root).resolve()
    if not _inside(root, REPO) and os.access(root, os.W_OK):
        return root / ".artraj-cache"
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "artraj" / "corpus" / hashlib.sha1(str(root).encode()).hexdigest()[:12]


def _readers_digest() -> str:
    """Digest of the source that converts a file (readers, mapping, resampling)."""
    h = hashlib.sha1(f"v{CACHE_VERSION}".encode())
    here = Path(__file__).resolve().parent  # artraj/pipeline
    files = sorted((here / "mocap").glob("*.py")) + [here.parent / "core" / "synthetic.py"]
    for p in files:
        h.update(p.name.encode())
        h.update(p.read_bytes())
    return h.hexdigest()[:16]


def _cache_key(path: Path, spec: ClipSpec, fps: float, digest: str, reading: str = "") -> str:
    st = path.stat()
    return f"{digest} fps={fps:g} source_fps={spec.fps} size={st.st_size} mtime_ns={st.st_mtime_ns}{reading}"


def _reading_key(joint_map: str | Path | None, units: str) -> str:
    """The reading options in a cache key: the units if given, the joint map's content if any."""
    key = "" if units == "auto" else f" units={units}"
    if joint_map is not None:
        try:
            key += f" joint_map={hashlib.sha1(Path(joint_map).read_bytes()).hexdigest()[:16]}"
        except OSError as e:
            raise InputError(f"--joint-map {joint_map}: cannot read: {e.strerror}") from None
    return key


def _cache_file(cache_dir: Path, spec: ClipSpec, fps: float) -> Path:
    fmt = Path(spec.file).suffix.lower().lstrip(".")
    return cache_dir / f"{spec.name}.{fmt}.{fps:g}fps.npz"


def _convert(path: Path, spec: ClipSpec, fps: float, joint_map: str | Path | None = None,
             units: str = "auto") -> np.ndarray:
    """(F, 15, 3) metres at ``fps``; InputError or ValueError for a file that cannot be used."""
    motion = load_mocap(path, fps=spec.fps, drop_tpose=True, joint_map=joint_map, units=units)
    X = resample(motion, fps).positions_world
    bad = ~np.isfinite(X).all(axis=(1, 2))
    if bad.any():
        raise InputError(f"{path}: non-finite joint positions in {int(bad.sum())} of {len(X)} frames")
    return X


def load_corpus(root: str | Path, *, fps: float = 30.0, cache_dir: str | Path | None = None,
                subjects: set[str] | None = None, joint_map: str | Path | None = None,
                units: str = "auto") -> Corpus:
    """Load a corpus directory's clips as artraj15 motion at ``fps`` (see the module docstring).

    Args:
        root: the corpus directory.
        fps: frame rate of the returned clips.
        cache_dir: where the converted clips are kept (default :func:`default_cache_dir`);
            not inside this repository.
        subjects: load only these subjects (None: all).
        joint_map, units: as :func:`artraj.pipeline.mocap.load_mocap` takes them, for every file (a
            corpus of one rig the names do not tell); both are part of the cache key.

    Raises:
        InputError for a missing directory or a malformed index, or a cache folder inside
        the repository. A clip file that fails is a warning and a :attr:`Corpus.failures` entry.
    """
    root = Path(root)
    if not fps > 0:
        raise ValueError(f"fps={fps} but expected a positive frame rate")
    specs = clip_specs(root)
    cache = Path(cache_dir) if cache_dir is not None else default_cache_dir(root)
    if _inside(cache, REPO):
        raise InputError(f"cache folder {cache} is inside the repository {REPO}; give one outside it")
    digest = _readers_digest()
    reading = _reading_key(joint_map, units)
    if joint_map is not None:  # a bad map is the user's error, not every clip's
        read_joint_map(joint_map)
    clips, failures, hits = [], [], 0
    for spec in specs:
        if subjects is not None and spec.subject not in subjects:
            continue
        path = root / spec.file
        try:
            key = _cache_key(path, spec, fps, digest, reading)
            cached = _cache_file(cache, spec, fps)
            X = _read_cached(cached, key)
            if X is None:
                X = _convert(path, spec, fps, joint_map, units)
                _write_cached(cached, key, X)
            else:
                hits += 1
        except (InputError, ValueError, OSError) as e:
            log.warning("corpus %s: %s skipped: %s", root, spec.file, e)
            failures.append((spec.file, str(e)))
            continue
        clips.append(Clip(spec.subject, spec.trial, spec.family, spec.description, spec.file, X, fps))
    return Corpus(root, fps, tuple(clips), tuple(failures), cache, hits, (root / "index.tsv").is_file())


def _read_cached(path: Path, key: str) -> np.ndarray | None:
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            if str(z["key"]) != key:
                return None
            return np.asarray(z["positions_world"], dtype=float)
    except (OSError, ValueError, KeyError) as e:  # a damaged cache file is converted again
        log.warning("corpus cache %s unreadable (%s); converting again", path, e)
        return None


def _write_cached(path: Path, key: str, X: np.ndarray) -> None:
    buf = io.BytesIO()
    np.savez(buf, positions_world=X, key=np.array(key))
    try:
        write_bytes_atomic(path, buf.getvalue())
    except OSError as e:  # the clip is still usable; the next load converts it again
        log.warning("corpus cache %s not written: %s", path, e)
