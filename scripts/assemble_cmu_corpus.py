"""Assemble the prior's CMU training corpus from the public repositories listed in docs/prior_clips.tsv.

    python scripts/assemble_cmu_corpus.py CORPUS --source OWNER/NAME=GITDIR [--source ...]

Each ``--source`` is a clone (or a bare git directory) of one repository of the table's
``source_repository`` column. Every clip is read out of the commit the table records (``git
show COMMIT:PATH``, so a clone at another commit still gives the same bytes) and written as
``CORPUS/SS/SS_TT.bvh`` or ``.amc`` beside its subject's ``SS.asf``, with an ``index.tsv``
carrying CMU's capture rate and the family per clip (artraj/pipeline/corpus.py reads it). Then

    artraj prior build CORPUS --out artraj/core/data/pose_prior.npz

rebuilds the shipped prior. The CMU data: mocap.cs.cmu.edu, created with funding from NSF
EIA-0196217. Written here because no tool assembles CMU subsets from several mirrors.
"""

from __future__ import annotations

import argparse
import csv
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
TABLE = REPO / "docs" / "prior_clips.tsv"
INDEX_COLUMNS = ("subject", "trial", "file", "format", "fps", "description", "family", "primary")


def read_table(path: Path) -> list[dict[str, str]]:
    with open(path, newline="", encoding="utf-8") as f:
        lines = [ln for ln in f if not ln.startswith("#")]
    return list(csv.DictReader(lines, delimiter="\t"))


def git_dir(path: Path) -> Path:
    return path / ".git" if (path / ".git").exists() else path


def git_show(gitdir: Path, commit: str, path: str) -> bytes:
    r = subprocess.run(["git", "--git-dir", str(gitdir), "show", f"{commit}:{path}"], capture_output=True)
    if r.returncode != 0:
        raise FileNotFoundError(f"{gitdir}: {commit[:7]}:{path}: {r.stderr.decode().strip()}")
    return r.stdout


def asf_path(amc_path: str, subject: str) -> str:
    """The subject's ASF in the repositories that carry AMC files (``.../asf/SS.asf`` beside ``.../Training``)."""
    root = amc_path.split("/")[0]
    return f"{root}/asf/{subject}.asf"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("corpus", type=Path, help="folder to write (created; must be empty or absent)")
    p.add_argument("--source", action="append", default=[], metavar="OWNER/NAME=GITDIR",
                   help="a clone of one source repository; repeat for each")
    p.add_argument("--table", type=Path, default=TABLE, help="the clip table (default: docs/prior_clips.tsv)")
    a = p.parse_args(argv)

    sources = {}
    for s in a.source:
        name, _, path = s.partition("=")
        if not path or not Path(path).is_dir():
            print(f"error: --source {s}: expected OWNER/NAME=GITDIR with an existing folder", file=sys.stderr)
            return 2
        sources[name] = git_dir(Path(path))
    rows = read_table(a.table)
    needed = sorted({r["source_repository"] for r in rows})
    missing = [n for n in needed if n not in sources]
    if missing:
        print(f"error: {a.table.name} needs --source for {', '.join(missing)}", file=sys.stderr)
        return 2
    if a.corpus.exists() and any(a.corpus.iterdir()):
        print(f"error: {a.corpus}: not empty; give a new folder", file=sys.stderr)
        return 2

    index, failed = [], []
    for i, r in enumerate(rows, 1):
        subject, trial, src = r["subject"], r["trial"], r["source_path"]
        ext = Path(src).suffix.lower()
        out = a.corpus / subject / f"{subject}_{trial}{ext}"
        try:
            data = git_show(sources[r["source_repository"]], r["source_commit"], src)
            if ext == ".amc":
                asf = a.corpus / subject / f"{subject}.asf"
                if not asf.exists():
                    asf_bytes = git_show(sources[r["source_repository"]], r["source_commit"], asf_path(src, subject))
                    asf.parent.mkdir(parents=True, exist_ok=True)
                    asf.write_bytes(asf_bytes)
        except FileNotFoundError as e:
            failed.append(str(e))
            continue
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_bytes(data)
        index.append({"subject": subject, "trial": trial, "file": str(out.relative_to(a.corpus)),
                      "format": ext[1:], "fps": r["cmu_fps"], "description": r["description"],
                      "family": r["family"], "primary": "1"})
        if i % 50 == 0:
            print(f"{i} of {len(rows)} clips", file=sys.stderr)
    with open(a.corpus / "index.tsv", "w", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, fieldnames=INDEX_COLUMNS, delimiter="\t")
        w.writeheader()
        w.writerows(index)
    for e in failed:
        print(f"warning: {e}", file=sys.stderr)
    print(f"{a.corpus}: {len(index)} clips of {len({r['subject'] for r in index})} subjects"
          f"{f', {len(failed)} failed' if failed else ''}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
