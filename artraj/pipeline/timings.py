"""``RUN/timings.json``: wall-clock seconds of each stage's last run.

```json
{"format": "artraj.timings/1",
 "stages": {"smooth": {"seconds": 2.61, "finished_utc": "2026-12-13T14:20:05Z"}}}
```

A stage records itself with :func:`record_stage` when it has written its
outputs; a later run of the same stage replaces its entry. The file is
optional: the report shows what it finds (and falls back to the ``seconds``
that a stage put in its own diagnostics).
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

from .atomic import write_text_atomic
from .errors import InputError

TIMINGS_FORMAT = "artraj.timings/1"
FILENAME = "timings.json"


def read_timings(run_dir: str | os.PathLike[str]) -> dict[str, dict]:
    """Stage name -> ``{"seconds": float, "finished_utc": str}``; empty if there is no file."""
    path = Path(run_dir) / FILENAME
    if not path.exists():
        return {}
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as e:
        raise InputError(f"{path}: not valid JSON ({e})") from None
    if not isinstance(doc, dict) or doc.get("format") != TIMINGS_FORMAT:
        raise InputError(f"{path}: format: {doc.get('format') if isinstance(doc, dict) else doc!r}, "
                         f"expected {TIMINGS_FORMAT!r}")
    stages = doc.get("stages", {})
    if not isinstance(stages, dict):
        raise InputError(f"{path}: stages: expected an object of stage name -> {{seconds}}")
    for name, entry in stages.items():
        seconds = entry.get("seconds") if isinstance(entry, dict) else None
        if not isinstance(seconds, (int, float)) or isinstance(seconds, bool) or not seconds >= 0:
            raise InputError(f"{path}: stages.{name}.seconds: {seconds!r}, expected a number of seconds >= 0")
    return stages


def record_stage(run_dir: str | os.PathLike[str], stage: str, seconds: float) -> Path:
    """Set ``stages[stage]`` in ``RUN/timings.json`` (created if missing), atomically."""
    stages = read_timings(run_dir)
    stages[stage] = {"seconds": round(float(seconds), 3),
                     "finished_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    doc = {"format": TIMINGS_FORMAT, "stages": stages}
    return write_text_atomic(Path(run_dir) / FILENAME, json.dumps(doc, indent=1) + "\n")
