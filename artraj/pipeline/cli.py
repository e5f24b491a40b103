"""The ``artraj`` command: one subcommand per stage.

Each subcommand lives in its own module exposing ``add_arguments(parser)``
and ``run(args) -> int``; those modules keep their heavy imports inside
``run`` so that ``artraj --help`` stays fast. A stage's module also has its
options' ``Config`` and ``run_stage(config, RUN)``, which ``artraj run`` calls
(:mod:`artraj.pipeline.runner`).
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import logging
import os
import sys
from collections.abc import Callable
from typing import Any

# The math core works on many small matrices (30 x 30 and the like), where a
# threaded BLAS spends more time waking threads than computing (docs/tuning-log.md,
# "BLAS threads"). Set before numpy loads; a user's own setting wins.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from .errors import InputError

#: subcommand -> module (in pipeline order, then tools). Commands whose
#: module is not in this checkout are left out of the parser; a module that
#: exists but does not import, or lacks ``add_arguments``, is an error
#: (:func:`build_parser`). ``tests/pipeline/test_limbs_stage.py``
#: (``test_every_subcommand_has_help``) runs every command's ``--help``.
COMMANDS: dict[str, tuple[str, str]] = {
    "run": ("artraj.pipeline.run", "the whole pipeline: from a video folder to exported motion"),
    "batch": ("artraj.pipeline.batch", "the whole pipeline on every input of a folder, as Ray tasks (local or a cluster)"),
    "detect": ("artraj.pipeline.detect", "detect the person's 2D keypoints in RUN's video or frames (MediaPipe Pose, CPU)"),
    "frames": ("artraj.pipeline.frames", "extract video frames into RUN/frames"),
    "keypoints": ("artraj.pipeline.keypoints", "import 2D keypoints (OpenPose, COCO, MediaPipe, CSV) as keypoints2d.json"),
    "cameras": ("artraj.pipeline.cameras", "estimate camera poses by structure from motion (pycolmap)"),
    "root": ("artraj.pipeline.root", "reconstruct the torso and align it to the world, in metres"),
    "limbs": ("artraj.pipeline.limbs", "reconstruct the articulated joints (Park & Sheikh 2011)"),
    "smooth": ("artraj.pipeline.smooth", "smooth the 3D joints with a GTSAM factor graph"),
    "export": ("artraj.pipeline.export", "write BVH and glTF (GLB) files"),
    "report": ("artraj.pipeline.report", "write an HTML report of a run"),
    "config": ("artraj.pipeline.config", "show the resolved configuration"),
    "prior": ("artraj.pipeline.prior", "build (or show) the learned pose prior from a CMU motion-capture corpus"),
    "render": ("artraj.pipeline.render", "render a synthetic video with ground truth from motion capture"),
    "synth": ("artraj.pipeline.synth", "write a synthetic run folder (with ground truth) from motion capture"),
    "demo": ("artraj.pipeline.demo", "run the most complete pipeline on the embedded sample"),
}
#: commands that left the installed package, and where they went
MOVED: dict[str, str] = {
    "bench": "the benchmarks are not installed with artraj; from the repository root run "
             "`python -m benchmarks NAME [--quick]` (`python -m benchmarks --list` lists them, "
             "`make bench` runs the default set into BENCHMARKS.md)",
}


def available_commands() -> dict[str, tuple[str, str]]:
    """The entries of ``COMMANDS`` whose module exists in this checkout."""
    return {
        name: entry for name, entry in COMMANDS.items()
        if importlib.util.find_spec(entry[0]) is not None
    }


class BrokenCommand(ImportError):
    """A command's module is there but cannot be used: it fails to import, or has no ``add_arguments``."""


def build_parser() -> argparse.ArgumentParser:
    """The ``artraj`` parser with every available command; :class:`BrokenCommand` if one cannot be loaded."""
    parser = argparse.ArgumentParser(
        prog="artraj",
        description="3D articulated motion from a monocular video, by geometry.",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="more log output")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module, help_) in available_commands().items():
        try:
            mod = importlib.import_module(module)
        except Exception as e:  # any failure at import: say which command, keep the cause
            raise BrokenCommand(f"artraj {name}: module {module} does not import: {type(e).__name__}: {e}") from e
        if not hasattr(mod, "add_arguments") or not hasattr(mod, "run"):
            raise BrokenCommand(f"artraj {name}: module {module} has no add_arguments(parser) and run(args)")
        p = sub.add_parser(name, help=help_, description=help_)
        p.set_defaults(_module=module)
        mod.add_arguments(p)
    return parser


def main(argv: list[str] | None = None) -> int:
    given = sys.argv[1:] if argv is None else argv
    moved = next((a for a in given if not a.startswith("-")), None)
    if moved in MOVED:
        print(f"artraj {moved}: {MOVED[moved]}", file=sys.stderr)
        return 2
    try:
        parser = build_parser()
    except BrokenCommand as e:  # this checkout is broken: every command says so, not just the broken one
        print(f"artraj: error: {e}", file=sys.stderr)
        return 1
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(levelname)s %(name)s: %(message)s" if args.verbose else "%(message)s",
    )
    if args.command is None:
        parser.print_help()
        return 2
    return report_errors(args.command, _run_command, args)


def report_errors(command: str, fn: Callable[..., Any], *args: Any) -> int:
    """``fn(*args)``'s exit status, its expected failures printed as one line of ``artraj COMMAND``.

    ``fn`` returns its status, or anything not an int (None, the path a stage
    wrote) for 0. An InputError (bad input) is 2, Ctrl-C 130, an OSError (the
    system's fault: a full disk, a read-only folder) 1; anything else is a bug
    and propagates with its traceback.
    """
    try:
        status = fn(*args)
        return status if isinstance(status, int) else 0
    except InputError as e:
        print(f"artraj {command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"artraj {command}: interrupted", file=sys.stderr)
        return 130
    except OSError as e:
        print(f"artraj {command}: error: {os_error_line(e)}", file=sys.stderr)
        return 1
    except Exception as e:
        # Ctrl-C while an extension initialises (pycolmap's C++ core) comes back as that library's
        # ImportError or RuntimeError with the KeyboardInterrupt as its cause: still an interrupt
        if _caused_by_interrupt(e):
            print(f"artraj {command}: interrupted", file=sys.stderr)
            return 130
        raise


def _caused_by_interrupt(e: BaseException) -> bool:
    """Whether a KeyboardInterrupt is in ``e``'s chain of causes (``raise ... from`` or during handling)."""
    seen = set()
    while e is not None and id(e) not in seen:
        if isinstance(e, KeyboardInterrupt):
            return True
        seen.add(id(e))
        e = e.__cause__ or e.__context__
    return False


def _run_command(args: argparse.Namespace) -> int | None:
    """The command; a stage (a command with a RUN folder) under RUN's lock, its outputs one unit.

    Leftovers of a process killed in RUN are cleaned up first
    (:func:`artraj.pipeline.atomic.recover`); the stage's outputs are written all or
    none (:func:`artraj.pipeline.atomic.one_unit`).
    """
    from pathlib import Path

    module = importlib.import_module(args._module)
    run_dir = getattr(args, "run", None)
    if run_dir is None or not Path(run_dir).is_dir():
        return module.run(args)  # a stage says itself what is missing
    from .atomic import one_unit, recover
    from .lock import run_lock

    with run_lock(run_dir, create=False):
        recover(run_dir)
        with one_unit(run_dir):
            return module.run(args)


#: what to check when the system refuses a write, by errno
_OS_HINTS = {"EROFS": "a read-only file system", "EACCES": "no permission to write there",
             "EPERM": "no permission to write there", "ENOSPC": "the disk is full; outputs of the stage were not written",
             "EDQUOT": "the disk quota is used up; outputs of the stage were not written",
             "EEXIST": "something else is there", "ENOTDIR": "a file where a folder is expected"}


def os_error_line(e: OSError) -> str:
    """An OSError as one line: the path, the system's reason and what it means."""
    import errno

    name = errno.errorcode.get(e.errno or 0, "")
    where = ": ".join(str(f) for f in (e.filename, e.filename2) if f is not None)
    why = e.strerror or str(e)
    hint = _OS_HINTS.get(name)
    return f"{where + ': ' if where else ''}{why}{' (' + hint + ')' if hint else ''}"


if __name__ == "__main__":
    sys.exit(main())
