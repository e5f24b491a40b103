"""Where a benchmark run writes: ``BENCHMARKS.md``, its records and its plots, under one root folder.

The layout under the root is the repository's own, so that the image links in
``BENCHMARKS.md`` (relative to it) work in both:

- ``BENCHMARKS.md``: the Markdown of the default set, rendered from the records;
- ``benchmarks/records/NAME.json``: one benchmark's last run (:class:`Output.write_records`);
- ``docs/bench/*.png``: the plots.

The root is the repository by default; ``--out DIR`` puts all three under DIR (what the
test suite's quick run does). Benchmarks get an :class:`Output` as an argument.
"""

from __future__ import annotations

import io
import json
from dataclasses import dataclass
from pathlib import Path

from artraj.pipeline.atomic import write_bytes_atomic, write_text_atomic

REPO = Path(__file__).resolve().parent.parent


@dataclass(frozen=True)
class Output:
    """The folder a run writes under (absolute)."""

    root: Path = REPO

    @property
    def markdown(self) -> Path:
        return self.root / "BENCHMARKS.md"

    @property
    def records_dir(self) -> Path:
        return self.root / "benchmarks" / "records"

    @property
    def plot_dir(self) -> Path:
        return self.root / "docs" / "bench"

    def records_path(self, name: str) -> Path:
        return self.records_dir / f"{name}.json"

    def read_records(self, name: str) -> dict | None:
        """The stored document of benchmark ``name`` (see :func:`benchmarks.runner.run_one`), or None."""
        path = self.records_path(name)
        return json.loads(path.read_text()) if path.exists() else None

    def write_records(self, name: str, document: dict) -> Path:
        path = self.records_path(name)
        # NaN and inf are written as JSON's non-standard NaN/Infinity, which json.loads reads back
        write_text_atomic(path, json.dumps(document, indent=1, default=float) + "\n")
        return path

    def save_png(self, fig, name: str) -> str:
        """Write a matplotlib figure to ``docs/bench/NAME`` atomically; the path relative to the root
        (where BENCHMARKS.md is), for a Markdown image link."""
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
        path = self.plot_dir / name
        write_bytes_atomic(path, buf.getvalue())
        return path.relative_to(self.root).as_posix()
