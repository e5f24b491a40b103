"""How long COLMAP's mapper spent in global bundle adjustment, read from its own log.

``pycolmap.incremental_mapping`` runs registration, triangulation, local and
global bundle adjustment inside one call; only its glog lines, each with a
timestamp, say where the time went. While the mapper runs, file descriptor
2 is sent to a file with COLMAP's INFO lines on; afterwards the log is
parsed and its warnings and errors (everything, if ``verbose``) passed on
to the real stderr. In the incremental mapper's log a global bundle
adjustment lasts from its line ("Global bundle adjustment",
"Retriangulation and Global bundle adjustment") to the next line; the
global mapper (GLOMAP) says how long its bundle adjustment and its
retriangulation with refinement took ("... done in 1.7 seconds").
"""

from __future__ import annotations

import os
import re
import sys
import tempfile
from collections.abc import Callable
from datetime import datetime
from typing import TypeVar

T = TypeVar("T")
_LINE = re.compile(r"^([IWEF])(\d{8}) (\d\d:\d\d:\d\d\.\d+) +\d+ [^\]]*\] (.*)$")
_GLOBAL_DONE = re.compile(r"^Iterative (bundle adjustment|retriangulation and refinement) done in ([\d.]+) seconds")


def global_ba_seconds(lines: list[str]) -> float:
    """Seconds of global bundle adjustment in a COLMAP mapper's log lines (either mapper)."""
    stamps = []
    for line in lines:
        m = _LINE.match(line)
        if m:
            stamps.append((datetime.strptime(m.group(2) + m.group(3), "%Y%m%d%H:%M:%S.%f"), m.group(4)))
    total = sum(float(m.group(2)) for _, msg in stamps if (m := _GLOBAL_DONE.match(msg)))
    for (t, msg), (t_next, _) in zip(stamps, stamps[1:]):
        if msg.lower().endswith("global bundle adjustment"):  # the incremental mapper's
            total += (t_next - t).total_seconds()
    return total


def run_logged(fn: Callable[[object], T], verbose: bool) -> tuple[T, float]:
    """``fn(progress_file)`` with COLMAP's log captured; returns its result and the global BA seconds.

    ``progress_file``: a text file on the real stderr, for progress bars while fd 2 is redirected.
    """
    import pycolmap

    from .colmap import set_colmap_logging

    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile("w+b") as log, os.fdopen(os.dup(saved), "w", closefd=True) as real_stderr:
        pycolmap.logging.logtostderr = True
        pycolmap.logging.minloglevel = 0
        pycolmap.logging.stderrthreshold = 0
        os.dup2(log.fileno(), 2)
        try:
            result = fn(real_stderr)
        finally:
            sys.stderr.flush()
            os.dup2(saved, 2)
            os.close(saved)
            set_colmap_logging(verbose)
        log.seek(0)
        lines = log.read().decode(errors="replace").splitlines()
    shown = lines if verbose else [line for line in lines if line[:1] in ("E", "F")]
    if shown:
        sys.stderr.write("\n".join(shown) + "\n")
    return result, global_ba_seconds(lines)
