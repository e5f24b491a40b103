"""How long COLMAP's mapper spent in global bundle adjustment, read from its own log.

``pycolmap.incremental_mapping`` runs registration, triangulation, local and
global bundle adjustment inside one call; only its glog lines, each with a
timestamp, say where the time went. While the mapper runs, file descriptor
2 is sent to a file with COLMAP's INFO lines on; afterwards the log is
parsed and its warnings and errors (everything, if ``verbose``) passed on
to the real stderr. A global bundle adjustment lasts from its line
("Global bundle adjustment", "Retriangulation and Global bundle
adjustment") to the next line.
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


def global_ba_seconds(lines: list[str]) -> float:
    """Seconds between each global bundle adjustment's log line and the line after it."""
    stamps = []
    for line in lines:
        m = _LINE.match(line)
        if m:
            stamps.append((datetime.strptime(m.group(2) + m.group(3), "%Y%m%d%H:%M:%S.%f"), m.group(4)))
    total = 0.0
    for (t, msg), (t_next, _) in zip(stamps, stamps[1:]):
        if "global bundle adjustment" in msg.lower():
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
